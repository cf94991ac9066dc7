//! Building the bridge's task, and the bridge's error: [`make_task`] builds the task a
//! `--task` and `dynamics` name, [`BridgeError`] is why the bridge could not run.
//!
//! Both sit apart from the DDS shell ([`crate::node`]) because the lifecycle
//! ([`crate::managed`], DDS-free) builds the task in `configure` and keeps the error for
//! `/diagnostics`: importing them from the shell made the sans-IO side depend on it. This
//! module opens nothing; [`BridgeError`] only names the shell's error types
//! ([`RosError`], [`RecordingError`]) among its variants, so that one type covers a run.

use egtqc_core::env::{Env, EnvError};
use egtqc_ros::{RecordingError, RosError};
use egtqc_tasks::dynamics::{Dynamics, ShiftError};
use egtqc_tasks::make_shifted;
use thiserror::Error;

/// Why the bridge could not run.
#[derive(Debug, Error)]
pub enum BridgeError {
    /// The task cannot be built. (The cause is the error's source, which `{:#}` prints after
    /// this message: naming it here too printed it twice.)
    #[error("task {task}")]
    Task {
        /// Task name.
        task: String,
        /// Why.
        #[source]
        source: EnvError,
    },
    /// The dynamics shift does not fit the task (a model shift of Pendulum, say).
    #[error("dynamics {dynamics} on task {task}")]
    Dynamics {
        /// Task name.
        task: String,
        /// The shift asked for.
        dynamics: Dynamics,
        /// Why.
        #[source]
        source: Box<ShiftError>,
    },
    /// The task's control period is not a usable duration.
    #[error("task {task} has control period {seconds} s")]
    Period {
        /// Task name.
        task: String,
        /// The period it reports.
        seconds: f64,
    },
    /// DDS, names, parameters or signals.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The session bag.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// `autostart` could not activate the bridge.
    #[error("autostart could not activate sim_bridge")]
    Activate,
}

/// Builds `task` with the dynamics shift `dynamics` applied (none for the identity).
///
/// # Errors
/// [`BridgeError::Task`] when the task cannot be built, [`BridgeError::Dynamics`] when the
/// shift does not apply to it.
pub fn make_task(task: &str, dynamics: &Dynamics) -> Result<Box<dyn Env>, BridgeError> {
    make_shifted(task, dynamics).map_err(|e| match e {
        ShiftError::Env(source) => BridgeError::Task {
            task: task.to_string(),
            source,
        },
        source => BridgeError::Dynamics {
            task: task.to_string(),
            dynamics: *dynamics,
            source: Box::new(source),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_are_built_with_their_shift_and_bad_shifts_are_named() {
        let d: Dynamics = "action_delay=1".parse().unwrap();
        assert!(make_task("pendulum", &d).is_ok());
        let err = make_task("pendulum", &"mass=2".parse().unwrap())
            .err()
            .unwrap();
        assert!(matches!(err, BridgeError::Dynamics { .. }), "{err}");
        let msg = err.to_string();
        assert!(msg.contains("mass") && msg.contains("pendulum"), "{msg}");
        assert!(matches!(
            make_task("walker-fly", &d).err().unwrap(),
            BridgeError::Task { .. }
        ));
    }
}
