//! The parameters of `egtqc_policy`, declared once and held as one typed value: read from the
//! declared (possibly overridden) values at start, updated when `ros2 param set` changes one,
//! never looked up by name in the loop.

use std::path::{Path, PathBuf};
use std::time::Duration;

use egtqc_core::replay::RecentMix;
use egtqc_ros::params::{self, ParamSpec, TypedParams};
use egtqc_summary::RunDir;
use ros2_client::ParameterValue;

/// Most learner updates per stored transition `updates_per_step` accepts, and the most
/// `adaptive_updates` runs per transition.
pub const MAX_UPDATES_PER_STEP: i64 = 64;
/// Longest `rollback_window` (episodes) accepted.
pub const MAX_ROLLBACK_WINDOW: i64 = 10_000;
/// Largest `recent_window` (transitions) accepted: the replay capacity of the shipped run files.
pub const MAX_RECENT_WINDOW: i64 = 1_000_000;
/// `autosave_seconds` by default: once a minute (see [`crate::online::autosave`] for what a
/// save costs the learner; serving never waits on it).
pub const DEFAULT_AUTOSAVE_SECONDS: f64 = 60.0;
/// Longest `autosave_seconds` accepted: a week.
pub const MAX_AUTOSAVE_SECONDS: f64 = 7.0 * 24.0 * 3600.0;
/// Largest `action_filter` accepted, just below 1: at 1 the command would never move again.
pub const MAX_ACTION_FILTER: f64 = 0.999;
/// Why `recent_fraction` cannot be set on a goal task.
pub const RECENT_MIX_HER: &str =
    "recent_fraction must stay 0 on a goal task: hindsight replay samples whole episodes";

/// The node's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyParams {
    /// The checkpoint `configure` loads; settable only while unconfigured (the node locks
    /// it while one is loaded, see [`CHECKPOINT_LOCKED`]).
    pub checkpoint: String,
    /// Configure and activate at start (lifecycle); read-only.
    pub autostart: bool,
    /// Stamp messages and run the watchdog and the status and diagnostics periods on the
    /// simulated time of `/clock` (ros2-client's own parameter: the node reads it).
    pub use_sim_time: bool,
    /// Act with the mean action instead of sampling.
    pub deterministic: bool,
    /// Whether the learner runs updates (transitions are stored either way).
    pub learning: bool,
    /// Learner updates per stored transition.
    pub updates_per_step: u64,
    /// Without a fresh observation for this long the node commands zeros.
    pub watchdog_timeout: Duration,
    /// Commands are clipped to `[action_low, action_high]` when both fit the action.
    pub action_low: Vec<f64>,
    /// See [`PolicyParams::action_low`].
    pub action_high: Vec<f64>,
    /// Where `save_checkpoint` and the save on exit write (`None`: next to the checkpoint).
    pub save_directory: Option<PathBuf>,
    /// Save the online checkpoint on a clean shutdown (when the learner made updates).
    pub save_on_exit: bool,
    /// The autosave's folder (`None`: [`default_autosave_dir`], beside the checkpoint); live.
    pub autosave_dir: Option<PathBuf>,
    /// Autosave every this many stored transitions; 0 is off; live.
    pub autosave_transitions: u64,
    /// Autosave every this many seconds (when something changed); 0 is off; live.
    pub autosave_seconds: f64,
    /// `configure` continues from the autosave when it holds one of this checkpoint's online
    /// session, else from `checkpoint` (see [`crate::load::resume`]).
    pub resume: bool,
    /// Roll back to the best policy served so far when the current one falls behind it
    /// (see [`crate::safety`]).
    pub rollback: bool,
    /// Roll back when the current moving mean falls below this fraction of the best's, in
    /// [0, 1] (the rule for negative returns is in [`crate::safety`]).
    pub rollback_fraction: f64,
    /// Episodes in a moving mean, ≥ 1.
    pub rollback_window: usize,
    /// Most a command component moves from the previous command in one control step, in
    /// action units; 0 is off.
    pub max_action_rate: f64,
    /// The first-order low-pass on the commands, in [0, [`MAX_ACTION_FILTER`]]: the weight of
    /// the previous command, `u_t = a·u_{t−1} + (1 − a)·π_t` (see [`crate::safety::low_pass`]
    /// for why a per-step weight rather than a time constant); 0 (the default) is off, and
    /// leaves the commands bit for bit as without it.
    pub action_filter: f64,
    /// A human's command on `~/intervention` replaces the policy's for this long after it
    /// arrived (see [`crate::safety::Intervention`]).
    pub intervention_timeout: Duration,
    /// Run extra updates while the learner would otherwise wait for the next transition, up
    /// to [`MAX_UPDATES_PER_STEP`] per transition.
    pub adaptive_updates: bool,
    /// Fraction of every learner minibatch drawn from the newest `recent_window` transitions,
    /// in [0, 1]; 0 (the default) samples the whole buffer uniformly. What lets the robot's
    /// new data outweigh the simulator data the checkpoint brought along.
    pub recent_fraction: f64,
    /// How many of the newest transitions `recent_fraction` draws from, ≥ 1.
    pub recent_window: u64,
    /// Keep the observation-normalization statistics as they are (checkpoints trained with
    /// `[train.normalize]`): stored transitions no longer update them, while served and
    /// learned-on inputs are still normalized with them. Lets a robot that sees a narrow
    /// or shifted slice of the state space adapt its weights without dragging the input
    /// scale the policy was trained with along; no effect on checkpoints without statistics.
    pub freeze_normalization: bool,
}

impl Default for PolicyParams {
    fn default() -> Self {
        Self {
            checkpoint: String::new(),
            autostart: true,
            use_sim_time: false,
            deterministic: false,
            learning: true,
            updates_per_step: 1,
            watchdog_timeout: Duration::from_millis(500),
            action_low: Vec::new(),
            action_high: Vec::new(),
            save_directory: None,
            save_on_exit: true,
            autosave_dir: None,
            autosave_transitions: 0,
            autosave_seconds: DEFAULT_AUTOSAVE_SECONDS,
            resume: false,
            rollback: false,
            rollback_fraction: 0.8,
            rollback_window: 10,
            max_action_rate: 0.0,
            action_filter: 0.0,
            intervention_timeout: Duration::from_millis(500),
            adaptive_updates: false,
            recent_fraction: 0.0,
            recent_window: 20_000,
            freeze_normalization: false,
        }
    }
}

/// Why `checkpoint` refuses changes while a checkpoint is loaded.
pub const CHECKPOINT_LOCKED: &str =
    "read-only while a checkpoint is loaded: `cleanup` the node (lifecycle), set it, then `configure`";
/// Why `autostart` refuses changes once the node runs.
pub const AUTOSTART_LOCKED: &str = "read-only: it applies at start-up only";

fn updates_range(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Integer(i) if (0..=MAX_UPDATES_PER_STEP).contains(i) => Ok(()),
        other => Err(format!(
            "must be an integer in 0..={MAX_UPDATES_PER_STEP}, got {other:?}"
        )),
    }
}

fn fraction_range(value: &ParameterValue) -> Result<(), String> {
    match params::as_f64(value) {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(()),
        Ok(x) => Err(format!("must be a fraction in [0, 1], got {x}")),
        Err(e) => Err(e),
    }
}

fn window_range(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Integer(i) if (1..=MAX_ROLLBACK_WINDOW).contains(i) => Ok(()),
        other => Err(format!(
            "must be a number of episodes in 1..={MAX_ROLLBACK_WINDOW}, got {other:?}"
        )),
    }
}

fn recent_window_range(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Integer(i) if (1..=MAX_RECENT_WINDOW).contains(i) => Ok(()),
        other => Err(format!(
            "must be a number of transitions in 1..={MAX_RECENT_WINDOW}, got {other:?}"
        )),
    }
}

fn autosave_transitions_range(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Integer(i) if *i >= 0 => Ok(()),
        other => Err(format!(
            "must be a number of transitions ≥ 0 (0 turns it off), got {other:?}"
        )),
    }
}

fn autosave_seconds_range(value: &ParameterValue) -> Result<(), String> {
    match params::as_f64(value) {
        Ok(x) if (0.0..=MAX_AUTOSAVE_SECONDS).contains(&x) => Ok(()),
        Ok(x) => Err(format!(
            "must be a number of seconds in [0, {MAX_AUTOSAVE_SECONDS}] (0 turns it off), got {x}"
        )),
        Err(e) => Err(e),
    }
}

fn rate_range(value: &ParameterValue) -> Result<(), String> {
    params::non_negative(value)
        .map_err(|e| format!("{e} (action units per control step; 0 turns the limit off)"))
}

fn filter_range(value: &ParameterValue) -> Result<(), String> {
    match params::as_f64(value) {
        Ok(x) if (0.0..=MAX_ACTION_FILTER).contains(&x) => Ok(()),
        Ok(x) => Err(format!(
            "must be a weight in [0, {MAX_ACTION_FILTER}] (of the previous command per \
             control step; 0 turns the filter off), got {x}"
        )),
        Err(e) => Err(e),
    }
}

impl PolicyParams {
    /// The parameters `ros2 param` sees, with their defaults. Empty action bounds stand for
    /// the task's: `configure` fills them in from the checkpoint (and `cleanup` empties
    /// them again), so `ros2 param get` shows what clips the commands.
    pub fn declare(checkpoint: &str, action_low: &[f64], action_high: &[f64]) -> Vec<ParamSpec> {
        let mut specs = Self::declare_serving(checkpoint, action_low, action_high);
        specs.extend(Self::declare_autosave());
        specs.extend(Self::declare_safety());
        specs.extend(Self::declare_learner_mix());
        specs
    }

    /// The checkpoint, the lifecycle, how actions are served and learned from, and saving.
    fn declare_serving(checkpoint: &str, low: &[f64], high: &[f64]) -> Vec<ParamSpec> {
        use egtqc_ros::params::Settable;
        let d = Self::default();
        vec![
            ParamSpec::new("checkpoint", ParameterValue::String(checkpoint.into()))
                .describe("The checkpoint folder `configure` loads (default: `--checkpoint`).")
                .settable(Settable::WhileUnconfigured),
            ParamSpec::new(
                egtqc_ros::lifecycle::AUTOSTART,
                ParameterValue::Boolean(d.autostart),
            )
            .describe(
                "true: configure and activate at start; false: wait unconfigured for a \
                 lifecycle manager (`ros2 lifecycle set`).",
            )
            .settable(Settable::AtStart),
            ParamSpec::new(
                egtqc_ros::clock::USE_SIM_TIME,
                ParameterValue::Boolean(d.use_sim_time),
            )
            .describe(
                "true: stamps, the watchdog and the status and diagnostics periods follow the \
                 simulated time of /clock.",
            ),
            ParamSpec::new("deterministic", ParameterValue::Boolean(d.deterministic))
                .describe("Act with the mean action instead of sampling."),
            ParamSpec::new("learning", ParameterValue::Boolean(d.learning))
                .describe("Run learner updates (transitions are stored either way)."),
            ParamSpec::new(
                "updates_per_step",
                ParameterValue::Integer(d.updates_per_step as i64),
            )
            .with_range(updates_range, format!("0 ..= {MAX_UPDATES_PER_STEP}"))
            .describe("Learner updates per stored transition."),
            ParamSpec::new(
                "watchdog_timeout",
                ParameterValue::Double(d.watchdog_timeout.as_secs_f64()),
            )
            .with_range(params::duration_secs, "seconds > 0")
            .describe("Seconds without an observation before the node commands zeros."),
            ParamSpec::new("action_low", ParameterValue::DoubleArray(low.to_vec())).describe(
                "Lower command bounds, one per action component (empty: the checkpoint's, \
                     filled in by `configure`).",
            ),
            ParamSpec::new("action_high", ParameterValue::DoubleArray(high.to_vec()))
                .describe("Upper command bounds; see `action_low`."),
            ParamSpec::new("save_directory", ParameterValue::String(String::new())).describe(
                "Where `~/save_checkpoint` and the exit save write (empty: CHECKPOINT-online \
                 beside the checkpoint).",
            ),
            ParamSpec::new("save_on_exit", ParameterValue::Boolean(d.save_on_exit)).describe(
                "Save the online checkpoint on a clean exit and at `cleanup` (when the learner \
                 made updates).",
            ),
        ]
    }

    /// The learner's autosave, and resuming from it.
    fn declare_autosave() -> Vec<ParamSpec> {
        let d = Self::default();
        vec![
            ParamSpec::new("autosave_dir", ParameterValue::String(String::new())).describe(
                "Where the learner checkpoints itself (empty: CHECKPOINT-autosave beside the \
                 checkpoint).",
            ),
            ParamSpec::new(
                "autosave_transitions",
                ParameterValue::Integer(d.autosave_transitions as i64),
            )
            .with_range(autosave_transitions_range, "≥ 0 (0: off)")
            .describe("Autosave every this many stored transitions."),
            ParamSpec::new(
                "autosave_seconds",
                ParameterValue::Double(d.autosave_seconds),
            )
            .with_range(
                autosave_seconds_range,
                format!("[0, {MAX_AUTOSAVE_SECONDS}] (0: off)"),
            )
            .describe("Autosave every this many seconds, when something changed."),
            ParamSpec::new("resume", ParameterValue::Boolean(d.resume)).describe(
                "`configure` continues from the autosave of this checkpoint's online session, \
                 when it holds a valid one (else from `checkpoint`).",
            ),
        ]
    }

    /// What guards the robot while the policy learns (see [`crate::safety`]).
    fn declare_safety() -> Vec<ParamSpec> {
        let d = Self::default();
        vec![
            ParamSpec::new("rollback", ParameterValue::Boolean(d.rollback)).describe(
                "Return to the best policy served so far when the current one falls behind it.",
            ),
            ParamSpec::new(
                "rollback_fraction",
                ParameterValue::Double(d.rollback_fraction),
            )
            .with_range(fraction_range, "[0, 1]")
            .describe(
                "Roll back when the current moving mean return falls below this fraction of \
                 the best's.",
            ),
            ParamSpec::new(
                "rollback_window",
                ParameterValue::Integer(d.rollback_window as i64),
            )
            .with_range(window_range, format!("1 ..= {MAX_ROLLBACK_WINDOW}"))
            .describe("Episodes in each moving mean of the rollback rule."),
            ParamSpec::new("max_action_rate", ParameterValue::Double(d.max_action_rate))
                .with_range(rate_range, "≥ 0 (0: off)")
                .describe(
                    "Largest change of a command component in one control step, in action \
                     units.",
                ),
            ParamSpec::new("action_filter", ParameterValue::Double(d.action_filter))
                .with_range(filter_range, format!("[0, {MAX_ACTION_FILTER}] (0: off)"))
                .describe(
                    "Low-pass on the commands: the weight a of the previous command, \
                     u = a·u_prev + (1 − a)·action, restarted each episode.",
                ),
            ParamSpec::new(
                "intervention_timeout",
                ParameterValue::Double(d.intervention_timeout.as_secs_f64()),
            )
            .with_range(params::duration_secs, "seconds > 0")
            .describe(
                "Seconds a `~/intervention` message (task units) replaces the policy's command \
                 after it arrived.",
            ),
        ]
    }

    /// The online learner's extra updates and minibatch mix, and the input statistics.
    fn declare_learner_mix() -> Vec<ParamSpec> {
        let d = Self::default();
        vec![
            ParamSpec::new(
                "adaptive_updates",
                ParameterValue::Boolean(d.adaptive_updates),
            )
            .describe(
                "Run extra updates while the learner would otherwise wait for the next \
                 transition, up to `MAX_UPDATES_PER_STEP` per transition.",
            ),
            ParamSpec::new("recent_fraction", ParameterValue::Double(d.recent_fraction))
                .with_range(fraction_range, "[0, 1]")
                .describe(
                    "Part of every minibatch drawn from the newest `recent_window` transitions \
                     (0: uniform over the whole buffer); must stay 0 on a goal task.",
                ),
            ParamSpec::new(
                "recent_window",
                ParameterValue::Integer(d.recent_window as i64),
            )
            .with_range(recent_window_range, format!("1 ..= {MAX_RECENT_WINDOW}"))
            .describe("How many of the newest transitions `recent_fraction` draws from."),
            ParamSpec::new(
                "freeze_normalization",
                ParameterValue::Boolean(d.freeze_normalization),
            )
            .describe(
                "Stop updating the input statistics of a checkpoint trained with \
                 `[train.normalize]` (inputs stay normalized with them).",
            ),
        ]
    }

    /// Clips `action` to `[action_low, action_high]` when both have its length; a pair with
    /// `low > high` leaves that component alone.
    pub fn clip(&self, mut action: Vec<f64>) -> Vec<f64> {
        let (low, high) = (&self.action_low, &self.action_high);
        if low.len() == action.len() && high.len() == action.len() {
            for ((a, &lo), &hi) in action.iter_mut().zip(low).zip(high) {
                if lo <= hi {
                    *a = a.clamp(lo, hi);
                }
            }
        }
        action
    }

    /// The learner's minibatch mix: `None` while `recent_fraction` is 0.
    pub fn recent_mix(&self) -> Option<RecentMix> {
        (self.recent_fraction > 0.0).then_some(RecentMix {
            fraction: self.recent_fraction,
            window: self.recent_window as usize,
        })
    }

    /// Where a checkpoint save writes: `save_directory`, else next to `checkpoint`.
    pub fn save_dir(&self, checkpoint: &Path) -> PathBuf {
        self.save_directory
            .clone()
            .unwrap_or_else(|| default_save_dir(checkpoint))
    }

    /// Where the autosave is: `autosave_dir`, else next to `checkpoint`.
    pub fn autosave_folder(&self, checkpoint: &Path) -> PathBuf {
        self.autosave_dir
            .clone()
            .unwrap_or_else(|| default_autosave_dir(checkpoint))
    }

    /// `autosave_seconds` as a period (`None`: off).
    pub fn autosave_period(&self) -> Option<Duration> {
        (self.autosave_seconds > 0.0)
            .then(|| Duration::try_from_secs_f64(self.autosave_seconds).ok())
            .flatten()
    }
}

impl TypedParams for PolicyParams {
    fn set(&mut self, name: &str, value: &ParameterValue) -> Result<(), String> {
        match name {
            "checkpoint" => self.checkpoint = params::as_string(value)?,
            "autostart" => self.autostart = params::as_bool(value)?,
            "use_sim_time" => self.use_sim_time = params::as_bool(value)?,
            "deterministic" => self.deterministic = params::as_bool(value)?,
            "learning" => self.learning = params::as_bool(value)?,
            "updates_per_step" => {
                updates_range(value)?;
                self.updates_per_step = params::as_u64(value)?;
            }
            "watchdog_timeout" => self.watchdog_timeout = params::as_duration(value)?,
            "action_low" => self.action_low = params::as_f64_array(value)?,
            "action_high" => self.action_high = params::as_f64_array(value)?,
            "save_directory" => {
                let dir = params::as_string(value)?;
                self.save_directory = (!dir.is_empty()).then(|| PathBuf::from(dir));
            }
            "save_on_exit" => self.save_on_exit = params::as_bool(value)?,
            "autosave_dir" => {
                let dir = params::as_string(value)?;
                self.autosave_dir = (!dir.is_empty()).then(|| PathBuf::from(dir));
            }
            "autosave_transitions" => {
                autosave_transitions_range(value)?;
                self.autosave_transitions = params::as_u64(value)?;
            }
            "autosave_seconds" => {
                autosave_seconds_range(value)?;
                self.autosave_seconds = params::as_f64(value)?;
            }
            "resume" => self.resume = params::as_bool(value)?,
            "rollback" => self.rollback = params::as_bool(value)?,
            "rollback_fraction" => {
                fraction_range(value)?;
                self.rollback_fraction = params::as_f64(value)?;
            }
            "rollback_window" => {
                window_range(value)?;
                self.rollback_window = params::as_u64(value)? as usize;
            }
            "max_action_rate" => {
                rate_range(value)?;
                self.max_action_rate = params::as_f64(value)?;
            }
            "action_filter" => {
                filter_range(value)?;
                self.action_filter = params::as_f64(value)?;
            }
            "intervention_timeout" => self.intervention_timeout = params::as_duration(value)?,
            "adaptive_updates" => self.adaptive_updates = params::as_bool(value)?,
            "recent_fraction" => {
                fraction_range(value)?;
                self.recent_fraction = params::as_f64(value)?;
            }
            "recent_window" => {
                recent_window_range(value)?;
                self.recent_window = params::as_u64(value)?;
            }
            "freeze_normalization" => self.freeze_normalization = params::as_bool(value)?,
            other => return Err(format!("`{other}` is not a parameter of egtqc_policy")),
        }
        Ok(())
    }
}

/// Where the autosave goes by default: next to the served checkpoint, never over it (a run's
/// `checkpoint/` autosaves to `checkpoint-autosave/` beside it, next to the exit save's
/// `checkpoint-online/`, so an autosave never replaces what `save_checkpoint` wrote).
pub fn default_autosave_dir(checkpoint: &Path) -> PathBuf {
    let name = checkpoint
        .file_name()
        .map_or(RunDir::CHECKPOINT.into(), |n| {
            n.to_string_lossy().into_owned()
        });
    checkpoint.with_file_name(format!("{name}-autosave"))
}

/// Where `save_checkpoint` writes by default: next to the served checkpoint, never over it
/// (a run's `checkpoint/` saves to `checkpoint-online/` beside it).
pub fn default_save_dir(checkpoint: &Path) -> PathBuf {
    let name = checkpoint
        .file_name()
        .map_or(RunDir::CHECKPOINT.into(), |n| {
            n.to_string_lossy().into_owned()
        });
    checkpoint.with_file_name(format!("{name}-online"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_is_described_and_each_check_has_its_range() {
        for spec in PolicyParams::declare("", &[], &[]) {
            assert!(
                !spec.description.is_empty(),
                "{} has no description",
                spec.name
            );
            assert_eq!(
                spec.check.is_some(),
                spec.range.is_some(),
                "{}: a check and its range in words go together",
                spec.name
            );
        }
    }

    fn declared() -> PolicyParams {
        PolicyParams::from_specs(&PolicyParams::declare("runs/x/checkpoint", &[-2.0], &[2.0]))
            .unwrap()
    }

    #[test]
    fn declared_values_parse_into_the_defaults() {
        let p = declared();
        assert_eq!(
            p,
            PolicyParams {
                checkpoint: "runs/x/checkpoint".into(),
                action_low: vec![-2.0],
                action_high: vec![2.0],
                ..PolicyParams::default()
            }
        );
    }

    #[test]
    fn changes_are_typed_and_checked() {
        let mut p = declared();
        p.set("updates_per_step", &ParameterValue::Integer(4))
            .unwrap();
        assert_eq!(p.updates_per_step, 4);
        assert!(p
            .set("updates_per_step", &ParameterValue::Integer(-1))
            .is_err());
        assert!(p
            .set("updates_per_step", &ParameterValue::Integer(65))
            .is_err());
        assert_eq!(p.updates_per_step, 4, "a refused value changes nothing");
        p.set("watchdog_timeout", &ParameterValue::Integer(2))
            .unwrap();
        assert_eq!(p.watchdog_timeout, Duration::from_secs(2));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e300] {
            assert!(
                p.set("watchdog_timeout", &ParameterValue::Double(bad))
                    .is_err(),
                "{bad}"
            );
        }
        assert!(p.set("learning", &ParameterValue::Integer(1)).is_err());
        assert!(p.set("no_such", &ParameterValue::Boolean(true)).is_err());
        p.set("save_directory", &ParameterValue::String("/tmp/s".into()))
            .unwrap();
        assert_eq!(p.save_dir(Path::new("a/ck")), PathBuf::from("/tmp/s"));
        p.set("save_directory", &ParameterValue::String(String::new()))
            .unwrap();
        assert_eq!(p.save_dir(Path::new("a/ck")), PathBuf::from("a/ck-online"));
    }

    /// `freeze_normalization` is off unless asked for, takes booleans only, and is declared,
    /// so it can be set at launch (`-p`) and with `ros2 param set`.
    #[test]
    fn freeze_normalization_is_a_boolean_off_by_default() {
        let mut p = declared();
        assert!(!p.freeze_normalization);
        p.set("freeze_normalization", &ParameterValue::Boolean(true))
            .unwrap();
        assert!(p.freeze_normalization);
        assert!(p
            .set("freeze_normalization", &ParameterValue::Integer(0))
            .is_err());
        assert!(p.freeze_normalization, "a refused value changes nothing");
        let mut specs = PolicyParams::declare("ck", &[], &[]);
        let spec = specs
            .iter_mut()
            .find(|s| s.name == "freeze_normalization")
            .expect("declared");
        spec.value = ParameterValue::Boolean(true);
        assert!(
            PolicyParams::from_specs(&specs)
                .unwrap()
                .freeze_normalization
        );
    }

    /// The autosave parameters: on once a minute by default, beside the checkpoint; checked
    /// ranges; `resume` off unless asked for.
    #[test]
    fn autosave_parameters_are_checked_and_default_beside_the_checkpoint() {
        let mut p = declared();
        assert_eq!(p.autosave_period(), Some(Duration::from_secs(60)));
        assert_eq!((p.autosave_transitions, p.resume), (0, false));
        assert_eq!(
            p.autosave_folder(Path::new("runs/x/checkpoint")),
            PathBuf::from("runs/x/checkpoint-autosave")
        );
        p.set("autosave_dir", &ParameterValue::String("/tmp/a".into()))
            .unwrap();
        p.set("autosave_transitions", &ParameterValue::Integer(500))
            .unwrap();
        p.set("autosave_seconds", &ParameterValue::Double(0.0))
            .unwrap();
        p.set("resume", &ParameterValue::Boolean(true)).unwrap();
        assert_eq!(p.autosave_folder(Path::new("x")), PathBuf::from("/tmp/a"));
        assert_eq!((p.autosave_transitions, p.autosave_period()), (500, None));
        assert!(p.resume);
        let specs = PolicyParams::declare("ck", &[], &[]);
        for (name, value) in [
            ("autosave_transitions", ParameterValue::Integer(-1)),
            ("autosave_seconds", ParameterValue::Double(-1.0)),
            ("autosave_seconds", ParameterValue::Double(f64::NAN)),
            ("autosave_seconds", ParameterValue::Double(1e300)),
            ("resume", ParameterValue::Integer(1)),
        ] {
            assert!(p.set(name, &value).is_err(), "{name}={value:?}");
            let spec = specs.iter().find(|s| s.name == name).unwrap();
            assert!(spec.validate(&value).is_err(), "{name}={value:?}");
        }
        assert_eq!((p.autosave_transitions, p.autosave_period()), (500, None));
    }

    #[test]
    fn clipping_and_save_dirs() {
        let p = PolicyParams {
            action_low: vec![-1.0, 0.0],
            action_high: vec![1.0, 0.5],
            ..PolicyParams::default()
        };
        assert_eq!(p.clip(vec![2.0, 0.7]), [1.0, 0.5]);
        assert_eq!(
            p.clip(vec![2.0]),
            [2.0],
            "limits of another size are ignored"
        );
        assert_eq!(
            default_save_dir(Path::new("runs/demo/checkpoint")),
            PathBuf::from("runs/demo/checkpoint-online")
        );
    }

    #[test]
    fn safety_parameters_are_checked_with_reasons() {
        let mut p = declared();
        assert!(!p.rollback && !p.adaptive_updates, "off by default");
        assert_eq!((p.rollback_fraction, p.rollback_window), (0.8, 10));
        assert_eq!(p.max_action_rate, 0.0, "no rate limit by default");
        assert_eq!(p.action_filter, 0.0, "no filter by default");
        assert_eq!(p.intervention_timeout, Duration::from_millis(500));
        p.set("action_filter", &ParameterValue::Double(0.7))
            .unwrap();
        p.set("intervention_timeout", &ParameterValue::Double(0.25))
            .unwrap();
        assert_eq!(
            (p.action_filter, p.intervention_timeout),
            (0.7, Duration::from_millis(250))
        );
        p.set("rollback", &ParameterValue::Boolean(true)).unwrap();
        p.set("rollback_fraction", &ParameterValue::Double(0.5))
            .unwrap();
        p.set("rollback_window", &ParameterValue::Integer(3))
            .unwrap();
        p.set("max_action_rate", &ParameterValue::Double(0.05))
            .unwrap();
        p.set("adaptive_updates", &ParameterValue::Boolean(true))
            .unwrap();
        assert!(p.rollback && p.adaptive_updates);
        assert_eq!(p.recent_mix(), None, "uniform minibatches by default");
        p.set("recent_fraction", &ParameterValue::Double(0.5))
            .unwrap();
        p.set("recent_window", &ParameterValue::Integer(5000))
            .unwrap();
        assert_eq!(
            p.recent_mix(),
            Some(RecentMix {
                fraction: 0.5,
                window: 5000
            })
        );
        assert_eq!(
            (p.rollback_fraction, p.rollback_window, p.max_action_rate),
            (0.5, 3, 0.05)
        );
        let refused = [
            ("rollback_fraction", ParameterValue::Double(1.5), "[0, 1]"),
            ("rollback_fraction", ParameterValue::Double(-0.1), "[0, 1]"),
            (
                "rollback_fraction",
                ParameterValue::Double(f64::NAN),
                "[0, 1]",
            ),
            ("rollback_window", ParameterValue::Integer(0), "1..=10000"),
            (
                "rollback_window",
                ParameterValue::Integer(10_001),
                "1..=10000",
            ),
            ("max_action_rate", ParameterValue::Double(-1.0), "0 turns"),
            (
                "max_action_rate",
                ParameterValue::Double(f64::INFINITY),
                "0 turns",
            ),
            ("rollback", ParameterValue::Integer(1), "bool"),
            ("recent_fraction", ParameterValue::Double(1.01), "[0, 1]"),
            ("recent_window", ParameterValue::Integer(0), "1..=1000000"),
            (
                "action_filter",
                ParameterValue::Double(1.0),
                "turns the filter off",
            ),
            (
                "action_filter",
                ParameterValue::Double(-0.1),
                "turns the filter off",
            ),
            (
                "action_filter",
                ParameterValue::Double(f64::NAN),
                "turns the filter off",
            ),
            ("intervention_timeout", ParameterValue::Double(0.0), "> 0"),
            (
                "intervention_timeout",
                ParameterValue::Double(f64::INFINITY),
                "> 0",
            ),
        ];
        let specs = PolicyParams::declare("ck", &[-1.0], &[1.0]);
        for (name, value, reason) in refused {
            let e = p.set(name, &value).unwrap_err();
            assert!(e.contains(reason), "{name}={value:?}: {e}");
            // `ros2 param set` is refused with the same reason before it reaches the node.
            let spec = specs.iter().find(|s| s.name == name).unwrap();
            assert!(spec.validate(&value).is_err(), "{name}={value:?}");
        }
        assert_eq!(
            (p.rollback_fraction, p.rollback_window, p.max_action_rate),
            (0.5, 3, 0.05),
            "refused values change nothing"
        );
        assert_eq!(
            (p.action_filter, p.intervention_timeout),
            (0.7, Duration::from_millis(250))
        );
    }
}
