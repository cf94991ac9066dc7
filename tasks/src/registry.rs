//! The registry: task names to tasks, plain ([`make`]) or on a shifted robot
//! ([`make_shifted`]), and [`Registry`], the [`TaskRegistry`] the trainer takes.
//!
//! This is the one module that picks a task's family: a name is parsed into a [`TaskId`] and
//! each family's module builds it by id. The families' modules (`dmc`, `fetch`) and the shift
//! pieces (`dynamics`) sit below it and do not know each other.

use egtqc_core::env::dynamics::Dynamics;
use egtqc_core::env::{BuiltinTasks, Env, EnvError, TaskRegistry};

use crate::dmc::{DmcError, DmcTask};
use crate::dynamics::{ShiftError, ShiftedEnv};
use crate::fetch::{self, FetchError};
use crate::task_id::TaskId;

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

    fn make_shifted(&self, name: &str, dynamics: &Dynamics) -> Result<Box<dyn Env>, EnvError> {
        make_shifted(name, dynamics).map_err(|e| match e {
            ShiftError::Env(e) => e,
            other => EnvError::Unshiftable {
                task: name.to_string(),
                dynamics: dynamics.to_string(),
                reason: other.to_string(),
            },
        })
    }
}

/// Names of the tasks [`make`] knows: `pendulum`, the DeepMind Control tasks as
/// `dmc:<domain>-<task>`, and the Fetch tasks as `fetch:<task>` ([`TaskId::all`]'s).
pub fn task_names() -> Vec<String> {
    TaskId::all().map(|id| id.to_string()).collect()
}

/// Builds a task by registry name.
///
/// # Errors
/// [`EnvError::UnknownTask`] listing the known names, or [`EnvError::Model`] when a MuJoCo
/// task's model cannot be loaded (assets not provisioned, say).
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    let plain = Dynamics::default();
    Ok(match TaskId::parse(name)? {
        // `name`, not the id: BuiltinTasks reads both of Pendulum's spellings itself.
        TaskId::Pendulum => BuiltinTasks.make(name)?,
        TaskId::Dmc(id) => Box::new(DmcTask::build(id, &plain).map_err(dmc_error)?),
        TaskId::Fetch(id) => Box::new(fetch::build(id, &plain).map_err(fetch_error)?),
    })
}

/// Builds the task `name` with `dynamics` applied (see [`crate::dynamics`]); the identity
/// gives exactly [`make`]'s task.
///
/// # Errors
/// [`ShiftError::Invalid`] for a value out of range, [`ShiftError::Env`] when the task is
/// unknown or its model does not load, [`ShiftError::Unsupported`] for a model shift of
/// Pendulum.
pub fn make_shifted(name: &str, dynamics: &Dynamics) -> Result<Box<dyn Env>, ShiftError> {
    dynamics.validate()?;
    if dynamics.is_identity() {
        return Ok(make(name)?);
    }
    let env: Box<dyn Env> = if dynamics.shifts_model() {
        match TaskId::parse(name)? {
            TaskId::Dmc(id) => Box::new(DmcTask::build(id, dynamics).map_err(dmc_error)?),
            TaskId::Fetch(id) => Box::new(fetch::build(id, dynamics).map_err(fetch_error)?),
            TaskId::Pendulum => {
                return Err(ShiftError::Unsupported {
                    task: name.to_string(),
                    key: first_model_key(dynamics),
                })
            }
        }
    } else {
        make(name)?
    };
    Ok(if dynamics.shifts_signals() {
        Box::new(ShiftedEnv::new(env, dynamics))
    } else {
        env
    })
}

fn first_model_key(d: &Dynamics) -> &'static str {
    if d.actuator_gain != 1.0 {
        "actuator_gain"
    } else if d.mass != 1.0 {
        "mass"
    } else {
        "friction"
    }
}

/// A DMC task's error as the registry reports it: a model that does not load is
/// [`EnvError::Model`] with the loader's message.
fn dmc_error(e: DmcError) -> EnvError {
    match e {
        DmcError::Env(e) => e,
        DmcError::Mujoco(e) => EnvError::Model(e.to_string()),
    }
}

/// A Fetch task's error as the registry reports it (see [`dmc_error`]; a model without the
/// names the task needs is a model error too).
fn fetch_error(e: FetchError) -> EnvError {
    match e {
        FetchError::Env(e) => e,
        e => EnvError::Model(e.to_string()),
    }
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

    #[test]
    fn every_registered_task_reports_its_registry_name() {
        for name in task_names() {
            assert_eq!(make(&name).unwrap().spec().name, name);
        }
        assert_eq!(make("Pendulum-v1").unwrap().spec().name, "pendulum");
    }
}
