//! `egtqc sweep --status`: where the runs of a grid stand, read from their folders wherever
//! they were trained (a local pool or Slurm array tasks on other hosts), with an estimate of
//! the time left. [`summarize`] counts the runs without I/O; [`print`] probes the folders and
//! prints.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use super::grid::{BaseRunFile, Grid};
use super::layout::{probe_run, RunProbe, RunState};
use super::live::Liveness;
use super::record::Records;
use super::slurm;

/// One run in a [`SweepStatus`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunStatus {
    /// Run name (`<task>/<variant>/seed<k>`).
    pub name: String,
    /// `done`, `running`, `resume` or `new`.
    pub state: String,
    /// Steps done.
    pub step: u64,
    /// Steps the grid asks for.
    pub target: u64,
    /// While running: the host of its training process, when the marker names one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
    /// While running under Slurm: its job (`<array job>_<task>`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
}

/// Where a sweep stands, with an estimate of the time left.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepStatus {
    /// Runs in the grid.
    pub total: usize,
    /// Finished runs.
    pub done: usize,
    /// Runs being trained now.
    pub running: usize,
    /// Runs not finished and not running (`resumable` of them from a checkpoint).
    pub left: usize,
    /// Of `left`, runs with a checkpoint.
    pub resumable: usize,
    /// Environment steps done, over all runs.
    pub steps_done: u64,
    /// Environment steps of the whole grid.
    pub steps_total: u64,
    /// Median over the runs with metrics of their last window's steps/s (one run's speed).
    pub steps_per_s: Option<f64>,
    /// Seconds left: steps left ÷ (`steps_per_s` × max(running, 1)).
    pub eta_s: Option<f64>,
    /// Every run, in grid order.
    pub runs: Vec<RunStatus>,
}

/// The median of finite values (None when there are none).
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Aggregates runs `(name, probe, target steps)` into a [`SweepStatus`]; a run whose state
/// cannot be told counts as left.
pub fn summarize(runs: &[(String, RunProbe, u64)]) -> SweepStatus {
    let mut status = SweepStatus {
        total: runs.len(),
        done: 0,
        running: 0,
        left: 0,
        resumable: 0,
        steps_done: 0,
        steps_total: 0,
        steps_per_s: median(runs.iter().filter_map(|r| r.1.steps_per_s).collect()),
        eta_s: None,
        runs: Vec::with_capacity(runs.len()),
    };
    for (name, probe, target) in runs {
        let state = probe.state(*target).unwrap_or(RunState::New);
        match state {
            RunState::Done => status.done += 1,
            RunState::Running => status.running += 1,
            RunState::Resume { .. } => {
                status.left += 1;
                status.resumable += 1;
            }
            RunState::New => status.left += 1,
        }
        let step = probe.progress(state, *target);
        status.steps_done += step;
        status.steps_total += target;
        let marker = probe
            .running
            .as_ref()
            .filter(|_| state == RunState::Running);
        status.runs.push(RunStatus {
            name: name.clone(),
            state: state.label().to_string(),
            step,
            target: *target,
            host: marker.and_then(|m| m.host.clone()),
            slurm_job: marker.and_then(|m| m.slurm_job.clone()),
        });
    }
    let remaining = status.steps_total - status.steps_done;
    status.eta_s = match status.steps_per_s {
        _ if remaining == 0 => Some(0.0),
        Some(rate) if rate > 0.0 => Some(remaining as f64 / (rate * status.running.max(1) as f64)),
        _ => None,
    };
    status
}

/// Prints how many runs of `grid` are done, running and left in `out` (text, or one JSON
/// object), a run that `records` holds counting as done; `threads` is the sweep's
/// `--threads` (it does not change a run's steps).
pub fn print(
    grid: &Grid,
    base: &BaseRunFile,
    out: &Path,
    records: &Records,
    threads: usize,
    json: bool,
) -> Result<()> {
    let live = Liveness::here();
    let runs = grid
        .points()
        .into_iter()
        .map(|point| {
            let target = grid.config(base, &point, threads)?.train.steps;
            let mut probe = probe_run(&out.join(point.rel_dir()), |m, d| live.alive(m, d));
            probe.recorded =
                records.hold(&point, threads, |t| Ok(grid.config(base, &point, t)?))?;
            Ok((point.name(), probe, target))
        })
        .collect::<Result<Vec<_>>>()?;
    let status = summarize(&runs);
    let queue = slurm::Queue::of(out);
    if json {
        let mut value = serde_json::to_value(&status)?;
        if let Some(q) = &queue {
            value["slurm"] = serde_json::json!({
                "jobs": q.jobs,
                "active_tasks": q.active.as_ref().map(|a| a.len()),
            });
        }
        println!("{value}");
        return Ok(());
    }
    print!("{}", text(out, &status));
    if let Some(q) = &queue {
        println!("{}", q.describe());
    }
    Ok(())
}

/// Seconds as `1h 02m`, `3m 05s` or `12 s`.
fn duration(s: f64) -> String {
    let s = s.round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{}m {:02}s", s / 60, s % 60),
        _ => format!("{}h {:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// The text of `--status`.
fn text(out: &Path, s: &SweepStatus) -> String {
    let mut text = format!(
        "{}: {} runs: {} done, {} running, {} left ({} resumable)\n",
        out.display(),
        s.total,
        s.done,
        s.running,
        s.left,
        s.resumable
    );
    let pct = 100.0 * s.steps_done as f64 / s.steps_total.max(1) as f64;
    text += &format!("steps: {}/{} ({pct:.1} %)", s.steps_done, s.steps_total);
    match (s.steps_per_s, s.eta_s) {
        (_, Some(eta)) if s.left + s.running == 0 => text += &format!("; ETA {}", duration(eta)),
        (Some(rate), Some(eta)) => {
            text += &format!(
                "; {rate:.0} steps/s per run × {} running; ETA {}",
                s.running.max(1),
                duration(eta)
            )
        }
        _ => text += "; ETA unknown (no run has logged its speed yet)",
    }
    text.push('\n');
    for r in s.runs.iter().filter(|r| r.state == "running") {
        let place = match (&r.host, &r.slurm_job) {
            (Some(h), Some(j)) => format!("  (on {h}, Slurm job {j})"),
            (Some(h), None) => format!("  (on {h})"),
            (None, Some(j)) => format!("  (Slurm job {j})"),
            (None, None) => String::new(),
        };
        text += &format!("running  {}  {}/{}{place}\n", r.name, r.step, r.target);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::layout::RunMarker;

    #[test]
    fn durations_read_naturally() {
        assert_eq!(duration(12.4), "12 s");
        assert_eq!(duration(185.0), "3m 05s");
        assert_eq!(duration(3720.0), "1h 02m");
    }

    #[test]
    fn running_runs_say_where_they_run() {
        let running = |host: Option<&str>, job: Option<&str>| RunProbe {
            running: Some(RunMarker {
                pid: 7,
                host: host.map(Into::into),
                slurm_job: job.map(Into::into),
            }),
            latest_step: Some(50),
            ..RunProbe::default()
        };
        let runs = vec![
            (
                "a".to_string(),
                running(Some("node07"), Some("4711_0")),
                100,
            ),
            ("b".to_string(), running(None, None), 100),
        ];
        let t = text(Path::new("out"), &summarize(&runs));
        assert!(
            t.starts_with("out: 2 runs: 0 done, 2 running, 0 left"),
            "{t}"
        );
        assert!(
            t.contains("running  a  50/100  (on node07, Slurm job 4711_0)\n"),
            "{t}"
        );
        assert!(t.contains("running  b  50/100\n"), "{t}");
    }

    #[test]
    fn status_counts_runs_and_estimates_the_time_left() {
        let p = |summary, ckpt, pid: Option<u32>, latest, rate| RunProbe {
            summary_steps: summary,
            checkpoint_step: ckpt,
            running: pid.map(|pid| RunMarker {
                pid,
                host: Some("node07".into()),
                slurm_job: Some("4711_3".into()),
            }),
            latest_step: latest,
            steps_per_s: rate,
            run_file: None,
            recorded: false,
        };
        let runs = vec![
            (
                "a".into(),
                p(Some(100), Some(100), None, Some(100), Some(10.0)),
                100,
            ),
            (
                "b".into(),
                p(None, Some(40), Some(9), Some(60), Some(30.0)),
                100,
            ),
            (
                "c".into(),
                p(None, Some(20), None, Some(30), Some(20.0)),
                100,
            ),
            ("d".into(), p(None, None, None, None, None), 100),
        ];
        let s = summarize(&runs);
        assert_eq!(
            (s.total, s.done, s.running, s.left, s.resumable),
            (4, 1, 1, 2, 1)
        );
        assert_eq!((s.steps_done, s.steps_total), (100 + 60 + 20, 400));
        assert_eq!(s.steps_per_s, Some(20.0));
        // 220 steps left at 20 steps/s on one running run.
        assert_eq!(s.eta_s, Some(11.0));
        assert_eq!(s.runs[2].state, "resume");
        assert_eq!(
            (s.runs[1].host.as_deref(), s.runs[1].slurm_job.as_deref()),
            (Some("node07"), Some("4711_3"))
        );
        assert_eq!((&s.runs[2].host, &s.runs[2].slurm_job), (&None, &None));
        assert_eq!(summarize(&runs[..1]).eta_s, Some(0.0));
    }
}
