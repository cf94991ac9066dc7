//! Does online learning earn its keep? Sessions of one policy on three robots, compared:
//!
//! - **nominal**: the robot the policy was trained for (learning off), the level to get back to;
//! - **shifted**: a robot that differs (a dynamics shift), learning off, the control;
//! - **adapted**: the same shifted robot with the node learning online;
//! - **frozen** (optional): the policy an adapted session ended with, served with learning off
//!   on the shifted robot — what was recovered by the end of the budget, without the lag of a
//!   moving mean over episodes that were served while the policy was still changing.
//!
//! The shift's cost is `loss = nominal − shifted` (means over each group's complete episodes).
//! An adapted session has recovered the fraction `(m − shifted) / loss` where `m` is the mean
//! of its last `window` complete episodes that ended within the first `budget` transitions.
//! The same number for each control session (its own last window against the shifted mean)
//! shows that without learning nothing comes back. The score is the success rate for goal
//! tasks (every episode has a success flag) and the episode return otherwise.
//!
//! All of this is computed from [`EvalReport`]s of recorded bags, without I/O; `egtqc bag
//! adaptation` reads the bags, prints the table and writes the figure.

use serde::Serialize;

use crate::eval::{EpisodeRow, EvalReport};
use crate::plot::{Figure, Mark, Series, XyPanel, YAxis};
use crate::stats::{mean, trailing_mean};

/// [`Adaptation::score`] of goal tasks: a rate, drawn on [0, 1].
pub const SUCCESS_SCORE: &str = "success rate";

/// Folders a session keeps its nodes' bags in (`RECORD/<node>`): not the session's name.
const NODE_FOLDERS: [&str; 2] = ["egtqc_policy", "sim_bridge"];

/// Which of the three kinds a session is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Unshifted robot, learning off.
    Nominal,
    /// Shifted robot, learning off (the control).
    Shifted,
    /// Shifted robot, learning online.
    Adapted,
    /// Shifted robot, learning off, serving the policy an adapted session ended with.
    Frozen,
}

impl Role {
    /// The role's name in tables and legends.
    pub fn name(self) -> &'static str {
        match self {
            Role::Nominal => "nominal",
            Role::Shifted => "shifted (learning off)",
            Role::Adapted => "adapted (learning on)",
            Role::Frozen => "adapted, then frozen (learning off)",
        }
    }
}

/// What the comparison scores and over which stretch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Episodes in a moving mean (and in the final window).
    pub window: usize,
    /// Only episodes that ended within this many transitions of the session's start count.
    pub budget: usize,
    /// The fraction of the loss that counts as recovered (for "transitions to recover").
    pub target: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            window: 10,
            budget: 20_000,
            target: 0.8,
        }
    }
}

/// One session's complete episodes within the budget, as (transitions at the episode's end,
/// score).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve {
    /// The session (bag path).
    pub bag: String,
    /// Its role.
    pub role: Role,
    /// (transitions since the session's start at the episode's end, score), in order.
    pub episodes: Vec<(usize, f64)>,
}

impl Curve {
    /// Reads a session's episodes: `success` scores success (0/1), otherwise returns.
    pub fn of(report: &EvalReport, role: Role, success: bool, budget: usize) -> Self {
        let mut transitions = 0;
        let mut episodes = Vec::new();
        for e in &report.episodes {
            transitions += e.length;
            if transitions > budget {
                break;
            }
            if e.end != "cut" {
                episodes.push((transitions, score(e, success)));
            }
        }
        Self {
            bag: report.bag.clone(),
            role,
            episodes,
        }
    }

    /// The session's name in a legend: the last component of its bag's path that is not a
    /// node's own folder (`runs/adapt/learn-s1/egtqc_policy` → `learn-s1`).
    pub fn name(&self) -> Option<String> {
        std::path::Path::new(&self.bag)
            .components()
            .rev()
            .filter_map(|c| c.as_os_str().to_str())
            .find(|c| !NODE_FOLDERS.contains(c) && !c.is_empty() && *c != "." && *c != "..")
            .map(str::to_string)
    }

    fn scores(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.1).collect()
    }

    /// The moving mean of the score against transitions.
    pub fn moving(&self, window: usize) -> Vec<(f64, f64)> {
        let means = trailing_mean(&self.scores(), window);
        let at = self.episodes.iter().map(|e| e.0 as f64);
        at.zip(means).collect()
    }

    /// Mean of the last `window` episodes (NaN without episodes).
    pub fn last(&self, window: usize) -> f64 {
        let s = self.scores();
        mean(&s[s.len().saturating_sub(window)..])
    }
}

fn score(e: &EpisodeRow, success: bool) -> f64 {
    if success {
        f64::from(u8::from(e.success == Some(true)))
    } else {
        e.ret
    }
}

/// One session's line of the result table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SessionResult {
    /// The session.
    pub bag: String,
    /// Its role.
    pub role: Role,
    /// Complete episodes within the budget.
    pub episodes: usize,
    /// Mean score over them.
    pub mean: f64,
    /// Mean of the first `window`.
    pub first: f64,
    /// Mean of the last `window`.
    pub last: f64,
    /// `(last − shifted) / loss` (shifted and adapted sessions).
    pub recovered: Option<f64>,
    /// Transitions until the moving mean first reached `shifted + target × loss`.
    pub transitions_to_target: Option<usize>,
}

/// The comparison.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Adaptation {
    /// "success rate" or "return".
    pub score: &'static str,
    /// Window, budget and target used.
    pub window: usize,
    /// See [`Settings::budget`].
    pub budget: usize,
    /// See [`Settings::target`].
    pub target: f64,
    /// Mean score of the nominal sessions' episodes.
    pub nominal: f64,
    /// Mean score of the shifted (control) sessions' episodes.
    pub shifted: f64,
    /// `nominal − shifted`.
    pub loss: f64,
    /// `loss` as a fraction of `|nominal|`.
    pub loss_fraction: f64,
    /// Mean over the adapted sessions of their recovered fraction.
    pub adapted_recovered: f64,
    /// Mean over the control sessions of theirs.
    pub control_recovered: f64,
    /// Mean over the frozen sessions of theirs, if there are any.
    pub frozen_recovered: Option<f64>,
    /// Every session.
    pub sessions: Vec<SessionResult>,
    /// The curves behind the figure.
    #[serde(skip)]
    pub curves: Vec<Curve>,
}

/// Compares the sessions (see the module docs). `success` scores success rates.
pub fn compare(curves: Vec<Curve>, success: bool, settings: Settings) -> Adaptation {
    let pooled = |role| -> f64 {
        let all: Vec<f64> = curves
            .iter()
            .filter(|c| c.role == role)
            .flat_map(Curve::scores)
            .collect();
        mean(&all)
    };
    let (nominal, shifted) = (pooled(Role::Nominal), pooled(Role::Shifted));
    let loss = nominal - shifted;
    let w = settings.window;
    let sessions: Vec<SessionResult> = curves
        .iter()
        .map(|c| {
            let recovered = (c.role != Role::Nominal).then(|| (c.last(w) - shifted) / loss);
            let threshold = shifted + settings.target * loss;
            // A frozen session does not learn: there is nothing to reach over its transitions.
            let transitions_to_target = matches!(c.role, Role::Shifted | Role::Adapted)
                .then(|| {
                    let moving = c.moving(w);
                    // A full window is needed: one lucky episode is not a recovery.
                    moving
                        .iter()
                        .skip(w.saturating_sub(1))
                        .find(|p| p.1 >= threshold)
                        .map(|p| p.0 as usize)
                })
                .flatten();
            let s = c.scores();
            SessionResult {
                bag: c.bag.clone(),
                role: c.role,
                episodes: s.len(),
                mean: mean(&s),
                first: mean(&s[..s.len().min(w)]),
                last: c.last(w),
                recovered,
                transitions_to_target,
            }
        })
        .collect();
    let recovered_mean = |role| {
        let v: Vec<f64> = sessions
            .iter()
            .filter(|s| s.role == role)
            .filter_map(|s| s.recovered)
            .collect();
        mean(&v)
    };
    Adaptation {
        score: if success { SUCCESS_SCORE } else { "return" },
        window: w,
        budget: settings.budget,
        target: settings.target,
        nominal,
        shifted,
        loss,
        loss_fraction: loss / nominal.abs(),
        adapted_recovered: recovered_mean(Role::Adapted),
        control_recovered: recovered_mean(Role::Shifted),
        frozen_recovered: sessions
            .iter()
            .any(|s| s.role == Role::Frozen)
            .then(|| recovered_mean(Role::Frozen)),
        sessions,
        curves,
    }
}

impl Adaptation {
    /// The result as Markdown: the levels, then one row per session.
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let mut md = String::new();
        let _ = writeln!(
            md,
            "score: {} (moving mean over {} episodes; episodes ending within {} transitions)\n",
            self.score, self.window, self.budget
        );
        let (frozen_head, frozen_rule, frozen_cell) = match self.frozen_recovered {
            Some(r) => (
                " then frozen: recovered (mean) |",
                "---|",
                format!(" {:.0} % |", 100.0 * r),
            ),
            None => ("", "", String::new()),
        };
        let _ = writeln!(
            md,
            "| nominal | shifted | loss | adapted: recovered (mean) | control: recovered (mean) |{frozen_head}\n|---|---|---|---|---|{frozen_rule}\n| {:.3} | {:.3} | {:.3} ({:.0} %) | {:.0} % | {:.0} % |{frozen_cell}\n",
            self.nominal,
            self.shifted,
            self.loss,
            100.0 * self.loss_fraction,
            100.0 * self.adapted_recovered,
            100.0 * self.control_recovered
        );
        let _ = writeln!(
            md,
            "| session | role | episodes | mean | first {w} | last {w} | recovered | transitions to {:.0} % |\n|---|---|---|---|---|---|---|---|",
            100.0 * self.target,
            w = self.window
        );
        for s in &self.sessions {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} |",
                s.bag,
                s.role.name(),
                s.episodes,
                s.mean,
                s.first,
                s.last,
                s.recovered
                    .map_or("–".into(), |r| format!("{:.0} %", 100.0 * r)),
                s.transitions_to_target
                    .map_or("–".into(), |t| t.to_string()),
            );
        }
        md
    }

    /// Moving means against transitions in two panels, the control sessions (learning off)
    /// and the adapted ones (learning on), each with the nominal level and the recovery
    /// target as flat lines, the adapted panel with the frozen sessions' level (if any) too.
    /// One panel per role keeps each panel's colours distinct for up to seven sessions.
    pub fn figure(&self, title: &str) -> Figure {
        let end = self
            .curves
            .iter()
            .filter_map(|c| c.episodes.last().map(|e| e.0 as f64))
            .fold(0.0, f64::max);
        let flat = |label: String, y: f64| Series {
            label,
            points: vec![(0.0, y), (end, y)],
            mark: Mark::Line,
        };
        // The frozen line sits where `frozen_recovered` is measured (the mean of each frozen
        // session's last window), so that the figure and the table agree.
        let frozen: Vec<f64> = self
            .sessions
            .iter()
            .filter(|s| s.role == Role::Frozen)
            .map(|s| s.last)
            .collect();
        let panel = |role: Role| {
            // The flat lines first, so that they have the same colours in both panels.
            let mut series = vec![
                flat("nominal level".into(), self.nominal),
                flat(
                    format!("{:.0} % recovered", 100.0 * self.target),
                    self.shifted + self.target * self.loss,
                ),
            ];
            if role == Role::Adapted && !frozen.is_empty() {
                let label = format!("adapted policy, frozen: last {} episodes", self.window);
                series.push(flat(label, mean(&frozen)));
            }
            let of_role = self.curves.iter().filter(|c| c.role == role);
            series.extend(of_role.enumerate().map(|(i, c)| Series {
                label: c.name().unwrap_or_else(|| format!("session #{}", i + 1)),
                points: c.moving(self.window),
                mark: Mark::Line,
            }));
            XyPanel {
                title: role.name().into(),
                xlabel: "transitions on the shifted robot".into(),
                ylabel: format!("{} (moving mean of {} episodes)", self.score, self.window),
                series,
                diagonal: false,
                y_axis: if self.score == SUCCESS_SCORE {
                    YAxis::Rate
                } else {
                    YAxis::Values
                },
            }
        };
        Figure {
            title: title.into(),
            panels: vec![panel(Role::Shifted), panel(Role::Adapted)],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(role: Role, scores: &[f64]) -> Curve {
        Curve {
            bag: format!("{role:?}"),
            role,
            episodes: scores
                .iter()
                .enumerate()
                .map(|(i, &s)| ((i + 1) * 50, s))
                .collect(),
        }
    }

    /// Moving means of two episodes, everything within the budget, the usual 80 % target.
    const WINDOW_2: Settings = Settings {
        window: 2,
        budget: 1000,
        target: 0.8,
    };

    #[test]
    fn recovery_is_measured_against_the_shifts_loss() {
        let a = compare(
            vec![
                curve(Role::Nominal, &[1.0, 1.0, 1.0, 1.0]),
                curve(Role::Shifted, &[0.5, 0.5, 0.5, 0.5]),
                curve(Role::Adapted, &[0.5, 0.5, 1.0, 0.9]),
            ],
            true,
            WINDOW_2,
        );
        assert_eq!((a.nominal, a.shifted, a.loss), (1.0, 0.5, 0.5));
        assert!((a.loss_fraction - 0.5).abs() < 1e-12);
        let adapted = &a.sessions[2];
        // Last two: (1.0 + 0.9) / 2 = 0.95, i.e. (0.95 − 0.5) / 0.5 = 90 % recovered.
        assert!((adapted.recovered.unwrap() - 0.9).abs() < 1e-12);
        // Moving means 0.5, 0.5, 0.75, 0.95: the threshold 0.9 is first met at episode 4.
        assert_eq!(adapted.transitions_to_target, Some(200));
        assert_eq!(a.sessions[1].recovered, Some(0.0));
        assert_eq!(a.sessions[0].recovered, None);
        assert!((a.adapted_recovered - 0.9).abs() < 1e-12);
        let md = a.markdown();
        assert!(
            md.contains("| 1.000 | 0.500 | 0.500 (50 %) | 90 % | 0 % |"),
            "{md}"
        );
        assert!(a.figure("t").svg().unwrap().contains("80 % recovered"));
        assert_eq!(a.frozen_recovered, None);
        assert!(!md.contains("frozen"), "{md}");
    }

    #[test]
    fn a_frozen_session_scores_the_policy_adaptation_ended_with() {
        let a = compare(
            vec![
                curve(Role::Nominal, &[1.0, 1.0]),
                curve(Role::Shifted, &[0.5, 0.5]),
                curve(Role::Adapted, &[0.5, 0.5, 0.75, 0.85]),
                curve(Role::Frozen, &[0.95, 0.95, 0.9, 0.9]),
            ],
            true,
            WINDOW_2,
        );
        // The frozen session's last two, (0.9 + 0.9) / 2, are (0.9 − 0.5) / 0.5 = 80 %
        // recovered; the adapted session's moving mean only got to 60 %.
        assert!((a.frozen_recovered.unwrap() - 0.8).abs() < 1e-12);
        assert!((a.adapted_recovered - 0.6).abs() < 1e-12);
        // Frozen sessions do not enter the control's or the adapted mean.
        assert_eq!(a.control_recovered, 0.0);
        let md = a.markdown();
        assert!(md.contains("| 60 % | 0 % | 80 % |"), "{md}");
        assert!(md.contains("adapted, then frozen (learning off)"), "{md}");
        // Its line is at that last window's 0.9, not at the mean of all four episodes (0.925).
        let figure = a.figure("t");
        assert_eq!(figure.panels.len(), 2, "control and adapted panels");
        let control = &figure.panels[0].series;
        assert!(control.iter().all(|s| !s.label.contains("frozen")));
        // Sessions are named by their bags, not numbered.
        assert_eq!(control.iter().filter(|s| s.label == "Shifted").count(), 1);
        // A success rate is drawn on [0, 1].
        assert_eq!(figure.panels[0].y_axis, YAxis::Rate);
        let series = &figure.panels[1].series;
        let frozen = series
            .iter()
            .find(|s| s.label.starts_with("adapted policy, frozen"));
        assert_eq!(frozen.unwrap().points[0].1, 0.9);
        assert!(figure
            .svg()
            .unwrap()
            .contains("adapted policy, frozen: last 2 episodes"));
    }

    #[test]
    fn a_session_is_named_by_its_bag_folder() {
        let named = |bag: &str| {
            Curve {
                bag: bag.into(),
                role: Role::Adapted,
                episodes: Vec::new(),
            }
            .name()
        };
        assert_eq!(
            named("runs/adapt/learn-s1/egtqc_policy").as_deref(),
            Some("learn-s1")
        );
        assert_eq!(
            named("fetch-reach-gain3/control-s0").as_deref(),
            Some("control-s0")
        );
        assert_eq!(named(""), None);
    }

    #[test]
    fn the_budget_and_cut_episodes_bound_what_counts() {
        use crate::eval::Summary;
        let row = |length: usize, ret: f64, end: &'static str| EpisodeRow {
            episode: 0,
            first_step: 0,
            start_s: 0.0,
            updates_at_start: None,
            policy_version_at_start: None,
            length,
            ret,
            discounted_return: None,
            success: None,
            end,
            interventions: None,
        };
        let report = EvalReport {
            bag: "b".into(),
            bags: Vec::new(),
            task: None,
            success_rule: String::new(),
            gamma: None,
            summary: Summary {
                observations: 0,
                episodes: 4,
                complete_episodes: 3,
                transitions: 180,
                mean_return: 0.0,
                std_return: 0.0,
                mean_length: 0.0,
                success_rate: None,
                status_messages: 0,
            },
            episodes: vec![
                row(30, 1.0, "cut"),
                row(50, 2.0, "truncated"),
                row(50, 3.0, "terminated"),
                row(50, 4.0, "truncated"),
            ],
            actions: Vec::new(),
            status_summary: None,
            status: Vec::new(),
            policy: None,
            warnings: Vec::new(),
        };
        let c = Curve::of(&report, Role::Adapted, false, 130);
        // The cut first episode is left out but its transitions count; the fourth ends at 180.
        assert_eq!(c.episodes, [(80, 2.0), (130, 3.0)]);
    }
}
