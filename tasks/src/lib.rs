//! # egtqc_tasks
//!
//! The MuJoCo tasks of egtqc, ported step-exactly from their Python originals and checked
//! against them by the parity tests: DeepMind Control hopper, walker and humanoid
//! (`dm_control` 1.0.50, [`dmc`]) and the Gymnasium-Robotics Fetch tasks (1.4.2, [`fetch`]),
//! on MuJoCo 3.17.0 through `mujoco-rs` ([`mujoco`]). [`Registry`] builds any of them, and
//! Pendulum, by name; [`dynamics::make_shifted`] builds one with its physics or signals
//! shifted. This is the only crate of the workspace that links MuJoCo.

pub mod dmc;
pub mod dynamics;
pub mod fetch;
pub mod joints;
pub mod mujoco;

use egtqc_core::env::{BuiltinTasks, Env, EnvError, TaskRegistry};

/// Every task egtqc knows: `pendulum`, the DeepMind Control tasks as `dmc:<domain>-<task>`
/// and the Fetch tasks as `fetch:<task>`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Registry;

impl TaskRegistry for Registry {
    fn make(&self, name: &str) -> Result<Box<dyn Env>, EnvError> {
        make(name)
    }

    fn names(&self) -> Vec<String> {
        task_names()
    }

    fn make_shifted(
        &self,
        name: &str,
        dynamics: &egtqc_core::env::dynamics::Dynamics,
    ) -> Result<Box<dyn Env>, EnvError> {
        dynamics::make_shifted(name, dynamics).map_err(|e| match e {
            dynamics::ShiftError::Env(e) => e,
            other => EnvError::Unshiftable {
                task: name.to_string(),
                dynamics: dynamics.to_string(),
                reason: other.to_string(),
            },
        })
    }
}

/// Names of the tasks [`make`] knows: `pendulum`, the DeepMind Control tasks as
/// `dmc:<domain>-<task>`, and the Fetch tasks as `fetch:<task>`.
pub fn task_names() -> Vec<String> {
    BuiltinTasks
        .names()
        .into_iter()
        .chain(dmc::TASKS.iter().map(|t| format!("dmc:{t}")))
        .chain(fetch::TASKS.iter().map(|t| t.to_string()))
        .collect()
}

/// Builds a task by registry name.
///
/// # Errors
/// [`EnvError::UnknownTask`] listing the known names, or [`EnvError::Model`] when a MuJoCo
/// task's model cannot be loaded (assets not provisioned, say).
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    if let Ok(task) = BuiltinTasks.make(name) {
        return Ok(task);
    }
    if let Some(task) = name.strip_prefix("dmc:") {
        if dmc::TASKS.contains(&task) {
            return dmc::make(task);
        }
    }
    if fetch::TASKS.contains(&name) {
        return match fetch::make(name) {
            Ok(task) => Ok(Box::new(task)),
            Err(fetch::FetchError::Env(e)) => Err(e),
            Err(e) => Err(EnvError::Model(e.to_string())),
        };
    }
    Err(EnvError::UnknownTask {
        name: name.to_string(),
        known: task_names().join(", "),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_tasks_list_the_known_ones() {
        let err = make("dmc:walker-fly").err().unwrap();
        let msg = err.to_string();
        assert!(
            msg.contains("pendulum") && msg.contains("dmc:walker-walk"),
            "{msg}"
        );
        assert!(
            make("walker-walk").is_err(),
            "DMC names need their dmc: prefix"
        );
    }
}
