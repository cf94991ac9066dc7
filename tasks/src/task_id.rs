//! Registry task names, parsed once: [`TaskId`] is a task the registry builds, by family,
//! and the only place that knows how a name spells its family (`pendulum`, `dmc:<task>`,
//! `fetch:<task>`).
//!
//! Before it, the `dmc:` and `fetch:` prefixes were split by hand wherever a name was looked
//! at (the registry, the dynamics shifts, the DMC constructors, the scene, the CLI), each copy
//! with its own idea of which spellings count. Now a name is parsed at the edge and the
//! modules match on [`TaskId`], [`DmcId`] and [`FetchId`]: the compiler checks that every task
//! is handled, and the list of names exists once.
//!
//! Three spellings exist, each accepted only where it always was:
//!
//! - **Registry names** ([`TaskId::parse`], [`TaskId`]'s `Display` and `FromStr`): what run
//!   files, checkpoints, `--task` and the nodes use. DMC tasks need their `dmc:` prefix.
//!   Pendulum is also read as Gymnasium's `Pendulum-v1` (as `egtqc_core`'s `BuiltinTasks`
//!   reads it) and written `pendulum`.
//! - **DeepMind Control suite names** (`walker-walk`, [`DmcId::suite_name`]): dm_control's own,
//!   as the parity fixtures and the checkpoints saved before interfaces carried the registry
//!   name record them. [`DmcId::from_name`] takes either spelling, as the `dmc` module's
//!   constructors always have.
//! - **Gymnasium ids** of the Fetch tasks (`FetchReach-v4`, [`FetchId::gym_id`]), which the
//!   `fetch` module's constructors also take ([`FetchId::from_name`]); the registry does not.
//!
//! This module imports nothing else of the crate, so every module can depend on it without a
//! cycle.

use std::fmt;
use std::str::FromStr;

use egtqc_core::env::EnvError;

/// The prefix of the DeepMind Control tasks' registry names.
const DMC_PREFIX: &str = "dmc:";

/// The family part of [`DMC_PREFIX`] (the text before the `:`).
const DMC_FAMILY: &str = "dmc";

/// The family part of the Fetch tasks' registry names (`fetch:reach`).
const FETCH_FAMILY: &str = "fetch";

/// Pendulum's registry name (`egtqc_core`'s `BuiltinTasks::names`).
const PENDULUM: &str = "pendulum";

/// Gymnasium's id of Pendulum, which `BuiltinTasks` (so the registry) also accepts.
const PENDULUM_GYM_ID: &str = "Pendulum-v1";

/// A task the registry builds. `Display` writes its registry name and [`TaskId::parse`]
/// (or `FromStr`) reads it back: `dmc:walker-walk`, `fetch:reach`, `pendulum`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TaskId {
    /// Gymnasium's Pendulum-v1, built by `egtqc_core` (no simulator library).
    Pendulum,
    /// A DeepMind Control suite task (`dmc:<domain>-<task>`).
    Dmc(DmcId),
    /// A Gymnasium-Robotics Fetch task (`fetch:<task>`).
    Fetch(FetchId),
}

impl TaskId {
    /// Every registered task, in the order the registry lists them (Pendulum, then the DMC
    /// tasks, then the Fetch tasks): the order of [`crate::task_names`] and of the known
    /// names an unknown one is answered with.
    pub fn all() -> impl Iterator<Item = TaskId> {
        std::iter::once(TaskId::Pendulum)
            .chain(DmcId::ALL.into_iter().map(TaskId::Dmc))
            .chain(FetchId::ALL.into_iter().map(TaskId::Fetch))
    }

    /// The task of a registry name.
    ///
    /// # Errors
    /// [`EnvError::UnknownTask`] listing every registry name (comma-separated, in
    /// [`TaskId::all`]'s order), for any other name: a DMC suite name without its `dmc:`
    /// prefix and a Fetch task's Gymnasium id included.
    pub fn parse(name: &str) -> Result<Self, EnvError> {
        Self::lookup(name).ok_or_else(|| EnvError::UnknownTask {
            name: name.to_string(),
            known: Self::all()
                .map(|id| id.to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    /// [`TaskId::parse`] without the error: the one place a name's family prefix is split.
    fn lookup(name: &str) -> Option<Self> {
        match name.split_once(':') {
            None => (name == PENDULUM || name == PENDULUM_GYM_ID).then_some(TaskId::Pendulum),
            Some((DMC_FAMILY, suite)) => DmcId::from_suite_name(suite).map(TaskId::Dmc),
            Some((FETCH_FAMILY, _)) => FetchId::ALL
                .into_iter()
                .find(|id| id.registry_name() == name)
                .map(TaskId::Fetch),
            Some(_) => None,
        }
    }
}

impl fmt::Display for TaskId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TaskId::Pendulum => f.write_str(PENDULUM),
            TaskId::Dmc(id) => write!(f, "{DMC_PREFIX}{}", id.suite_name()),
            TaskId::Fetch(id) => f.write_str(id.registry_name()),
        }
    }
}

impl FromStr for TaskId {
    type Err = EnvError;

    fn from_str(name: &str) -> Result<Self, EnvError> {
        Self::parse(name)
    }
}

/// A DeepMind Control suite task (dm_control 1.0.50's `suite.load(domain, task)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DmcId {
    /// `hopper-stand`.
    HopperStand,
    /// `hopper-hop`.
    HopperHop,
    /// `walker-stand`.
    WalkerStand,
    /// `walker-walk`.
    WalkerWalk,
    /// `walker-run`.
    WalkerRun,
    /// `humanoid-stand`.
    HumanoidStand,
    /// `humanoid-walk`.
    HumanoidWalk,
    /// `humanoid-run`.
    HumanoidRun,
}

impl DmcId {
    /// Every suite task egtqc ports, in the registry's order.
    pub const ALL: [DmcId; 8] = [
        DmcId::HopperStand,
        DmcId::HopperHop,
        DmcId::WalkerStand,
        DmcId::WalkerWalk,
        DmcId::WalkerRun,
        DmcId::HumanoidStand,
        DmcId::HumanoidWalk,
        DmcId::HumanoidRun,
    ];

    /// [`DmcId::ALL`]'s suite names, what `crate::dmc::TASKS` lists. Computed from
    /// [`DmcId::suite_name`] so that the names are written once.
    pub const SUITE_NAMES: [&'static str; 8] = {
        let mut names = [""; 8];
        let mut i = 0;
        while i < names.len() {
            names[i] = Self::ALL[i].suite_name();
            i += 1;
        }
        names
    };

    /// dm_control's `<domain>-<task>` (`walker-walk`), without the registry's `dmc:`.
    pub const fn suite_name(self) -> &'static str {
        match self {
            DmcId::HopperStand => "hopper-stand",
            DmcId::HopperHop => "hopper-hop",
            DmcId::WalkerStand => "walker-stand",
            DmcId::WalkerWalk => "walker-walk",
            DmcId::WalkerRun => "walker-run",
            DmcId::HumanoidStand => "humanoid-stand",
            DmcId::HumanoidWalk => "humanoid-walk",
            DmcId::HumanoidRun => "humanoid-run",
        }
    }

    /// The task of a suite name (`walker-walk`; no prefix).
    pub fn from_suite_name(suite: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|id| id.suite_name() == suite)
    }

    /// The task of a registry name (`dmc:walker-walk`) or a suite name (`walker-walk`): the
    /// two spellings the `dmc` module's constructors take.
    pub fn from_name(name: &str) -> Option<Self> {
        match TaskId::lookup(name) {
            Some(TaskId::Dmc(id)) => Some(id),
            _ => Self::from_suite_name(name),
        }
    }
}

/// The registry spelling (`dmc:<name>`) of a suite task that need not be a [`DmcId`] (a task
/// given to `DmcTask::with_task`), given with or without its prefix.
pub(crate) fn dmc_registry_name(name: &str) -> String {
    if name.starts_with(DMC_PREFIX) {
        name.to_string()
    } else {
        format!("{DMC_PREFIX}{name}")
    }
}

/// A Gymnasium-Robotics 1.4.2 Fetch task (the sparse-reward v4 tasks).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FetchId {
    /// `fetch:reach` (`FetchReach-v4`).
    Reach,
    /// `fetch:push` (`FetchPush-v4`).
    Push,
    /// `fetch:pick-and-place` (`FetchPickAndPlace-v4`).
    PickAndPlace,
    /// `fetch:slide` (`FetchSlide-v4`).
    Slide,
}

impl FetchId {
    /// Every Fetch task, in the registry's order.
    pub const ALL: [FetchId; 4] = [
        FetchId::Reach,
        FetchId::Push,
        FetchId::PickAndPlace,
        FetchId::Slide,
    ];

    /// [`FetchId::ALL`]'s registry names, what `crate::fetch::TASKS` lists.
    pub const REGISTRY_NAMES: [&'static str; 4] = {
        let mut names = [""; 4];
        let mut i = 0;
        while i < names.len() {
            names[i] = Self::ALL[i].registry_name();
            i += 1;
        }
        names
    };

    /// The registry name (`fetch:reach`), which is also the name the task reports in its
    /// spec (a Fetch task has no other egtqc name).
    pub const fn registry_name(self) -> &'static str {
        match self {
            FetchId::Reach => "fetch:reach",
            FetchId::Push => "fetch:push",
            FetchId::PickAndPlace => "fetch:pick-and-place",
            FetchId::Slide => "fetch:slide",
        }
    }

    /// Gymnasium-Robotics' id (`FetchReach-v4`).
    pub const fn gym_id(self) -> &'static str {
        match self {
            FetchId::Reach => "FetchReach-v4",
            FetchId::Push => "FetchPush-v4",
            FetchId::PickAndPlace => "FetchPickAndPlace-v4",
            FetchId::Slide => "FetchSlide-v4",
        }
    }

    /// The task of a registry name (`fetch:reach`) or a Gymnasium id (`FetchReach-v4`): the
    /// two spellings the `fetch` module's constructors take.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|id| id.registry_name() == name || id.gym_id() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::env::{BuiltinTasks, TaskRegistry};

    /// The known-name list of an unknown task, exactly as the registry printed it before
    /// `TaskId`: `BuiltinTasks`' names, then `dmc:` + each suite task, then the Fetch tasks.
    const KNOWN: &str = "pendulum, dmc:hopper-stand, dmc:hopper-hop, dmc:walker-stand, \
                         dmc:walker-walk, dmc:walker-run, dmc:humanoid-stand, dmc:humanoid-walk, \
                         dmc:humanoid-run, fetch:reach, fetch:push, fetch:pick-and-place, \
                         fetch:slide";

    fn unknown(name: &str) -> String {
        format!("unknown task {name:?}; known tasks: {KNOWN}")
    }

    #[test]
    fn every_registered_name_round_trips() {
        let names: Vec<String> = TaskId::all().map(|id| id.to_string()).collect();
        assert_eq!(names.join(", "), KNOWN);
        for (id, name) in TaskId::all().zip(&names) {
            assert_eq!(TaskId::parse(name), Ok(id), "{name}");
            assert_eq!(name.parse::<TaskId>(), Ok(id), "{name}");
        }
        assert_eq!(names, crate::task_names());
    }

    #[test]
    fn unknown_names_give_the_registrys_error_text() {
        for name in [
            "dmc:walker-fly",
            "fetch:fly",
            "cartpole",
            "",
            ":",
            "dmc:",
            "dmc:dmc:walker-walk",
            "dmc:walker-walk:x",
            "Dmc:walker-walk",
            "fetch:FetchReach-v4",
        ] {
            let err = TaskId::parse(name).unwrap_err();
            assert_eq!(err.to_string(), unknown(name), "{name}");
            assert!(matches!(err, EnvError::UnknownTask { .. }));
        }
    }

    #[test]
    fn dmc_names_need_their_prefix_and_gym_ids_are_not_registry_names() {
        for id in DmcId::ALL {
            let suite = id.suite_name();
            assert_eq!(
                TaskId::parse(suite).unwrap_err().to_string(),
                unknown(suite)
            );
            assert_eq!(DmcId::from_name(suite), Some(id));
            assert_eq!(DmcId::from_name(&TaskId::Dmc(id).to_string()), Some(id));
        }
        for id in FetchId::ALL {
            let gym = id.gym_id();
            assert_eq!(TaskId::parse(gym).unwrap_err().to_string(), unknown(gym));
            assert_eq!(FetchId::from_name(gym), Some(id));
            assert_eq!(FetchId::from_name(id.registry_name()), Some(id));
        }
        assert_eq!(DmcId::from_name("fetch:reach"), None);
        assert_eq!(FetchId::from_name("reach"), None);
    }

    #[test]
    fn pendulum_is_spelt_as_builtin_tasks_spell_it() {
        assert_eq!(BuiltinTasks.names(), [TaskId::Pendulum.to_string()]);
        for name in [PENDULUM, PENDULUM_GYM_ID] {
            assert_eq!(TaskId::parse(name), Ok(TaskId::Pendulum));
            assert!(BuiltinTasks.make(name).is_ok(), "{name}");
        }
        assert!(TaskId::parse("pendulum-v1").is_err());
    }

    #[test]
    fn the_name_tables_follow_the_ids() {
        assert_eq!(
            DmcId::SUITE_NAMES.map(DmcId::from_suite_name),
            DmcId::ALL.map(Some)
        );
        assert_eq!(
            FetchId::REGISTRY_NAMES.map(FetchId::from_name),
            FetchId::ALL.map(Some)
        );
        assert_eq!(dmc_registry_name("walker-walk"), "dmc:walker-walk");
        assert_eq!(dmc_registry_name("dmc:walker-walk"), "dmc:walker-walk");
    }
}
