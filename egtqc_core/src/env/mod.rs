//! Tasks as the learner sees them: the [`Env`] and [`GoalEnv`] traits the trainer drives, the
//! [`TaskRegistry`] that builds tasks by name, and Gymnasium's Pendulum-v1 ([`pendulum`]).
//!
//! The MuJoCo tasks (`dmc:*`, `fetch:*`) live in the `egtqc_tasks` crate, the only one that
//! links MuJoCo; it implements [`TaskRegistry`] for every task. This crate knows only
//! [`BuiltinTasks`] (Pendulum), so the learner builds and tests without libmujoco.

/// The read-only readouts of a task wrapper that does not change them (`joint_states`,
/// `sensors`, `floating_base`, `snapshot`), forwarded to its field `$inner`: written once for
/// egtqc_core's wrappers, which change the observation and so implement [`Env`] themselves
/// (`egtqc_tasks::wrapper::Wrapped` forwards for the wrappers that do not).
macro_rules! forward_readouts {
    ($inner:ident) => {
        fn joint_states(&self) -> $crate::env::JointReadout {
            self.$inner.joint_states()
        }

        fn sensors(&self) -> Vec<$crate::env::SensorReadout> {
            self.$inner.sensors()
        }

        fn floating_base(&self) -> Option<$crate::env::BaseReadout> {
            self.$inner.floating_base()
        }

        fn snapshot(&self) -> Option<$crate::env::SimState> {
            self.$inner.snapshot()
        }
    };
}

pub mod action_repeat;
pub mod dynamics;
pub mod history;
pub mod pendulum;
pub mod time_feature;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Errors of environments.
#[derive(Debug, Error, PartialEq)]
pub enum EnvError {
    /// The action has the wrong number of components.
    #[error("action has {got} components, the task expects {expected}")]
    ActionDimension {
        /// Given.
        got: usize,
        /// Expected.
        expected: usize,
    },
    /// NaN or infinite action.
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction {
        /// Component.
        index: usize,
        /// Value.
        value: f64,
    },
    /// `step` after the episode ended, without `reset`.
    #[error("the episode has ended; call reset first")]
    NeedsReset,
    /// A state that does not fit the task.
    #[error("invalid state for this task: {0}")]
    State(String),
    /// The task cannot be restored to a given state.
    #[error("task {0} does not support setting its state")]
    StateUnsupported(String),
    /// A MuJoCo model that does not load.
    #[error("cannot load the task's model: {0}")]
    Model(String),
    /// No task of that name.
    #[error("unknown task {name:?}; known tasks: {known}")]
    UnknownTask {
        /// Requested name.
        name: String,
        /// Comma-separated known names.
        known: String,
    },
    /// A dynamics shift this registry cannot apply to the task.
    #[error("task {task} cannot be shifted by `{dynamics}`: {reason}")]
    Unshiftable {
        /// Task name.
        task: String,
        /// The shift, as `KEY=VALUE,…`.
        dynamics: String,
        /// Why not.
        reason: String,
    },
    /// A run-file wrapper (`train.action_repeat`, …) that does not apply to the task.
    #[error("task {task} cannot be trained with {key}: {reason}")]
    Unwrappable {
        /// Task name.
        task: String,
        /// The run-file key and its value, as `train.KEY = VALUE`.
        key: String,
        /// Why not.
        reason: String,
    },
}

/// Names and per-joint position, velocity and effort, in model joint order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointReadout {
    /// Joint names (MJCF `name`, or `joint<i>` for unnamed joints).
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Actuator forces or torques on the joint.
    pub effort: Vec<f64>,
}

/// One sensor of the model as its driver would publish it: the sensor's name and its values
/// (a touch sensor's normal force, a subtree velocity's three components, ...).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorReadout {
    /// MJCF `name` (or `sensor<i>` when unnamed).
    pub name: String,
    /// Its `sensordata` entries.
    pub values: Vec<f64>,
}

/// The floating base of a model (the body of its free joint) as a state estimator reports it
/// in `nav_msgs/Odometry`: MuJoCo keeps the linear velocity of a free joint in world axes and
/// the angular one in body axes, and both are given as MuJoCo has them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BaseReadout {
    /// The body's name.
    pub body: String,
    /// Position in the world, m.
    pub position: [f64; 3],
    /// Orientation in the world, `w, x, y, z` (MuJoCo's order).
    pub quaternion_wxyz: [f64; 4],
    /// Linear velocity in world axes (`qvel[0..3]` of the free joint), m/s.
    pub linear_velocity_world: [f64; 3],
    /// Angular velocity in body axes (`qvel[3..6]`), rad/s.
    pub angular_velocity_body: [f64; 3],
}

/// Static facts about a task.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Registry name, e.g. `pendulum`.
    pub name: String,
    /// Flat observation size.
    pub obs_dim: usize,
    /// Lower action bounds (the policy's [−1, 1] maps onto [low, high]).
    pub action_low: Vec<f64>,
    /// Upper action bounds.
    pub action_high: Vec<f64>,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: usize,
}

impl EnvSpec {
    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.action_low.len()
    }

    /// Maps a policy action in [−1, 1] onto the task's bounds (as Gymnasium wrappers and
    /// Stable-Baselines3 do): `low + (a + 1)/2 · (high − low)`.
    pub fn scale_action(&self, unit: &[f32], out: &mut [f64]) {
        for (((o, &u), &lo), &hi) in out
            .iter_mut()
            .zip(unit)
            .zip(&self.action_low)
            .zip(&self.action_high)
        {
            *o = lo + 0.5 * (u as f64 + 1.0) * (hi - lo);
        }
    }

    /// The inverse of [`EnvSpec::scale_action`], clamped to [−1, 1]: what a learner stores
    /// for an action that was applied in task units (a recorded or bridged command).
    pub fn unscale_action(&self, action: &[f64], out: &mut [f32]) {
        unscale_action(action, &self.action_low, &self.action_high, out);
    }

    /// Checks an action's length and finiteness.
    ///
    /// # Errors
    /// [`EnvError::ActionDimension`] or [`EnvError::NonFiniteAction`].
    pub fn check_action(&self, action: &[f64]) -> Result<(), EnvError> {
        if action.len() != self.act_dim() {
            return Err(EnvError::ActionDimension {
                got: action.len(),
                expected: self.act_dim(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::NonFiniteAction { index, value });
        }
        Ok(())
    }
}

/// [`EnvSpec::unscale_action`] for bounds given apart from a spec; a zero-width bound maps to 0.
pub fn unscale_action(action: &[f64], low: &[f64], high: &[f64], out: &mut [f32]) {
    for (((o, &a), &lo), &hi) in out.iter_mut().zip(action).zip(low).zip(high) {
        let width = hi - lo;
        *o = if width > 0.0 {
            (2.0 * (a - lo) / width - 1.0).clamp(-1.0, 1.0) as f32
        } else {
            0.0
        };
    }
}

/// How a goal task scores a goal: the reward hindsight relabelling recomputes and the success
/// test, as data, so a policy node can relabel and judge goals without the simulator.
///
/// `Sparse` is Gymnasium-Robotics' Fetch rule: −1 while ‖achieved − desired‖ > threshold,
/// else 0; `Dense` is −‖achieved − desired‖. Success is ‖achieved − desired‖ < threshold.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalRule {
    /// Size of a goal.
    pub goal_dim: usize,
    /// Success radius (`distance_threshold`).
    pub distance_threshold: f64,
    /// `sparse` or `dense`.
    pub reward: GoalRewardKind,
}

/// The two reward types of Gymnasium-Robotics' goal tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalRewardKind {
    /// −1 outside the success radius, 0 inside.
    Sparse,
    /// Minus the distance.
    Dense,
}

impl GoalRule {
    /// Euclidean distance between two goals.
    pub fn distance(achieved: &[f64], desired: &[f64]) -> f64 {
        achieved
            .iter()
            .zip(desired)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    }

    /// Whether `achieved` reaches `desired`.
    pub fn is_success(&self, achieved: &[f64], desired: &[f64]) -> bool {
        Self::distance(achieved, desired) < self.distance_threshold
    }
}

impl GoalReward for GoalRule {
    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> f64 {
        let d = Self::distance(achieved, desired);
        match self.reward {
            GoalRewardKind::Sparse if d > self.distance_threshold => -1.0,
            GoalRewardKind::Sparse => 0.0,
            GoalRewardKind::Dense => -d,
        }
    }
}

/// The reward of reaching `achieved` when `desired` is wanted, independent of any state: what
/// hindsight replay relabels with. A live [`GoalEnv`] provides it, and so does a
/// [`GoalRule`] read from a checkpoint.
pub trait GoalReward: Sync {
    /// The reward of reaching `achieved` when `desired` is wanted.
    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> f64;
}

/// What a policy needs to know of its task, stored in every checkpoint: sizes, action
/// scaling, the control period, and for goal tasks the goal rule. With it a checkpoint runs,
/// keeps learning and is evaluated without the simulator that trained it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskInterface {
    /// Registry name of the task.
    pub name: String,
    /// Flat observation size (without the goal).
    pub obs_dim: usize,
    /// Lower action bounds; `null` in JSON for −∞ (a control without limits).
    #[serde(with = "bounds")]
    pub action_low: Vec<f64>,
    /// Upper action bounds; `null` in JSON for +∞.
    #[serde(with = "bounds")]
    pub action_high: Vec<f64>,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: usize,
    /// Seconds of simulated time per step.
    pub control_timestep: f64,
    /// The goal rule of a goal task; absent for plain tasks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<GoalRule>,
}

impl TaskInterface {
    /// The interface of a live task.
    pub fn of(env: &dyn Env) -> Self {
        let spec = env.spec();
        Self {
            name: spec.name.clone(),
            obs_dim: spec.obs_dim,
            action_low: spec.action_low.clone(),
            action_high: spec.action_high.clone(),
            max_episode_steps: spec.max_episode_steps,
            control_timestep: env.control_timestep(),
            goal: env.as_goal_env().map(|g| g.goal_rule()),
        }
    }

    /// The task's static facts.
    pub fn spec(&self) -> EnvSpec {
        EnvSpec {
            name: self.name.clone(),
            obs_dim: self.obs_dim,
            action_low: self.action_low.clone(),
            action_high: self.action_high.clone(),
            max_episode_steps: self.max_episode_steps,
        }
    }

    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.action_low.len()
    }

    /// Goal size (`None` for plain tasks).
    pub fn goal_dim(&self) -> Option<usize> {
        self.goal.map(|g| g.goal_dim)
    }

    /// What the policy sees: the observation followed by the desired goal.
    pub fn policy_input_dim(&self) -> usize {
        self.obs_dim + self.goal_dim().unwrap_or(0)
    }
}

/// Serde of action bounds: JSON has no infinities, so an unlimited control's bound is the
/// string `"inf"` or `"-inf"`; finite bounds are plain numbers.
mod bounds {
    use serde::{Deserialize, Deserializer, Serializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Bound {
        Finite(f64),
        Infinite(String),
    }

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(v.len()))?;
        for &x in v {
            if x.is_finite() {
                seq.serialize_element(&x)?;
            } else if x > 0.0 {
                seq.serialize_element("inf")?;
            } else if x < 0.0 {
                seq.serialize_element("-inf")?;
            } else {
                return Err(serde::ser::Error::custom("an action bound is NaN"));
            }
        }
        seq.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<Bound>::deserialize(d)?
            .into_iter()
            .map(|b| match b {
                Bound::Finite(x) => Ok(x),
                Bound::Infinite(s) if s == "inf" => Ok(f64::INFINITY),
                Bound::Infinite(s) if s == "-inf" => Ok(f64::NEG_INFINITY),
                Bound::Infinite(s) => Err(serde::de::Error::custom(format!(
                    "action bound {s:?} is neither a number, \"inf\" nor \"-inf\""
                ))),
            })
            .collect()
    }
}

/// The result of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// Observation after the step.
    pub obs: Vec<f64>,
    /// Reward of the step.
    pub reward: f64,
    /// The task reached a terminal state (no bootstrapping past it).
    pub terminated: bool,
    /// The episode was cut by the time limit (bootstrapping continues).
    pub truncated: bool,
}

/// A restartable simulator state: what `egtqc env reset-state` prints and
/// `egtqc env rollout --init-state` reads. Setting it is followed by `mj_forward` (or the
/// task's equivalent), so the observation is a function of this state alone.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimState {
    /// Generalised positions (Pendulum: `[θ]`).
    pub qpos: Vec<f64>,
    /// Generalised velocities (Pendulum: `[θ̇]`).
    pub qvel: Vec<f64>,
    /// Desired goal of goal-conditioned tasks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Vec<f64>>,
    /// Mocap body positions, where the task has mocap bodies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mocap_pos: Option<Vec<f64>>,
    /// Mocap body orientations (w, x, y, z per body).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mocap_quat: Option<Vec<f64>>,
    /// Simulation time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f64>,
}

impl SimState {
    /// Checks the lengths of `qpos`/`qvel` and that every value is finite.
    ///
    /// # Errors
    /// [`EnvError::State`] naming the problem.
    pub fn check(&self, nq: usize, nv: usize) -> Result<(), EnvError> {
        if self.qpos.len() != nq || self.qvel.len() != nv {
            return Err(EnvError::State(format!(
                "qpos/qvel have lengths {}/{}, the task needs {nq}/{nv}",
                self.qpos.len(),
                self.qvel.len()
            )));
        }
        let extra = [&self.goal, &self.mocap_pos, &self.mocap_quat];
        let finite = self.qpos.iter().chain(&self.qvel).all(|x| x.is_finite())
            && extra
                .iter()
                .all(|v| v.as_ref().is_none_or(|v| v.iter().all(|x| x.is_finite())))
            && self.time.is_none_or(f64::is_finite);
        if !finite {
            return Err(EnvError::State("non-finite value".into()));
        }
        Ok(())
    }
}

/// An episodic control task with a continuous, box-bounded action space.
///
/// Episodes end by termination or by truncation at `max_episode_steps`; either way the next
/// call must be `reset`.
pub trait Env: Send {
    /// Facts about the task.
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode from the seeded initial-state distribution; returns the observation.
    fn reset(&mut self, seed: u64) -> Vec<f64>;

    /// Applies an action in the task's own units.
    ///
    /// # Errors
    /// Wrong dimension, non-finite components, or a finished episode; the state is unchanged.
    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError>;

    /// The goal-conditioned view of the task (Fetch), `None` for plain tasks. The policy of a
    /// goal task sees the observation followed by the desired goal, and HER relabels goals
    /// with [`GoalEnv::compute_reward`].
    fn as_goal_env(&self) -> Option<&dyn GoalEnv> {
        None
    }

    /// Seconds of simulated time per step: the control period a real-time bridge paces at.
    fn control_timestep(&self) -> f64;

    /// The scalar joints' positions, velocities and efforts, as a robot driver would publish
    /// them.
    fn joint_states(&self) -> JointReadout;

    /// Every sensor of the model, in model order (none for tasks without a model).
    fn sensors(&self) -> Vec<SensorReadout> {
        Vec::new()
    }

    /// The floating base, for models whose root moves freely (none otherwise).
    fn floating_base(&self) -> Option<BaseReadout> {
        None
    }

    /// The current state, where the task can be restored to it.
    fn snapshot(&self) -> Option<SimState> {
        None
    }

    /// Starts an episode from `state` and returns the observation.
    ///
    /// # Errors
    /// A state that does not fit the task, or a task without state support.
    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        let _ = state;
        Err(EnvError::StateUnsupported(self.spec().name.clone()))
    }
}

/// A goal-conditioned task in the sense of Gymnasium's `GoalEnv`: the achieved and desired
/// goals next to the observation, and a reward that can be recomputed for substituted goals
/// (what hindsight experience replay needs).
pub trait GoalEnv: Env + GoalReward {
    /// The goal the current state achieves (after the last `reset`/`step`).
    fn achieved_goal(&self) -> &[f64];
    /// The goal of the episode.
    fn desired_goal(&self) -> &[f64];
    /// The task's goal rule; [`GoalReward::compute_reward`] and [`GoalEnv::is_success`] must
    /// agree with it bit for bit (a checkpoint stores it for use without the task).
    fn goal_rule(&self) -> GoalRule;
    /// Whether `achieved` counts as reaching `desired` (Gymnasium-Robotics' `is_success`).
    fn is_success(&self, achieved: &[f64], desired: &[f64]) -> bool {
        self.goal_rule().is_success(achieved, desired)
    }
    /// Size of a goal.
    fn goal_dim(&self) -> usize {
        self.goal_rule().goal_dim
    }
}

/// Builds tasks by registry name. The trainer, the collector and evaluation take one, so
/// the learner does not depend on any simulator: `egtqc_tasks::Registry` knows every task,
/// [`BuiltinTasks`] only Pendulum.
pub trait TaskRegistry: Sync {
    /// Builds a fresh copy of the task `name`.
    ///
    /// # Errors
    /// [`EnvError::UnknownTask`] listing the known names, or [`EnvError::Model`] when the
    /// task's model cannot be loaded.
    fn make(&self, name: &str) -> Result<Box<dyn Env>, EnvError>;

    /// The names [`TaskRegistry::make`] accepts.
    fn names(&self) -> Vec<String>;

    /// Builds the task `name` on a shifted robot (`train.dynamics`). The identity is
    /// [`TaskRegistry::make`]; a registry that cannot shift its tasks refuses anything else,
    /// which is what this default does.
    ///
    /// # Errors
    /// Those of `make`, and [`EnvError::Unshiftable`].
    fn make_shifted(
        &self,
        name: &str,
        dynamics: &dynamics::Dynamics,
    ) -> Result<Box<dyn Env>, EnvError> {
        if dynamics.is_identity() {
            return self.make(name);
        }
        self.make(name)?;
        Err(EnvError::Unshiftable {
            task: name.to_string(),
            dynamics: dynamics.to_string(),
            reason: "this task registry applies no dynamics shifts".into(),
        })
    }
}

/// A registry whose every task is built as a run file says: with its dynamics shift
/// (`train.dynamics`), its action repeat (`train.action_repeat`), the last actions appended to
/// its observation (`train.action_history`) and the time feature (`train.time_feature`). What
/// the trainer steps and evaluates, and what `egtqc eval` rebuilds from a checkpoint's run
/// file. With every key at its default it builds the registry's task itself, no wrapper.
///
/// The order, innermost first, is shift → action repeat → action history → time feature:
/// - the shift is the robot, so everything else is what a controller in front of it does;
/// - action repeat next, so the history holds the policy's actions (one per decision, not
///   each repetition) and the time feature counts the policy's steps against the repeated
///   task's limit `⌈T / k⌉`, reaching 0 at its last step;
/// - the time feature last, as sb3-contrib's `TimeFeatureWrapper` appends it at the very end
///   of the observation, after anything another wrapper appended.
pub struct ShiftedTasks<'a> {
    /// The registry that builds (and shifts) the tasks.
    pub inner: &'a dyn TaskRegistry,
    /// The shift.
    pub dynamics: dynamics::Dynamics,
    /// Actions appended to the observation ([`history::ActionHistory`]; 0: none). Applied
    /// outside the shift, so the history holds the actions sent, not the delayed ones the
    /// shifted robot applies (what a robot file's `action_history` term sees).
    pub action_history: usize,
    /// Task steps per action ([`action_repeat::ActionRepeat`]; 1: none).
    pub action_repeat: usize,
    /// The time left in the episode appended last ([`time_feature::TimeFeature`]).
    pub time_feature: bool,
}

impl<'a> ShiftedTasks<'a> {
    /// The tasks of a run with the settings `train`: its shift and its wrappers.
    pub fn for_run(inner: &'a dyn TaskRegistry, train: &crate::run_config::TrainConfig) -> Self {
        Self {
            inner,
            dynamics: train.dynamics,
            action_history: train.action_history,
            action_repeat: train.action_repeat,
            time_feature: train.time_feature,
        }
    }
}

impl TaskRegistry for ShiftedTasks<'_> {
    fn make(&self, name: &str) -> Result<Box<dyn Env>, EnvError> {
        let env = self.inner.make_shifted(name, &self.dynamics)?;
        let env = action_repeat::ActionRepeat::wrap(env, self.action_repeat)?;
        let env = history::ActionHistory::wrap(env, self.action_history);
        Ok(time_feature::TimeFeature::wrap(env, self.time_feature))
    }

    fn names(&self) -> Vec<String> {
        self.inner.names()
    }
}

/// The tasks that need no simulator library: `pendulum` (also spelled `Pendulum-v1`).
#[derive(Clone, Copy, Debug, Default)]
pub struct BuiltinTasks;

impl TaskRegistry for BuiltinTasks {
    fn make(&self, name: &str) -> Result<Box<dyn Env>, EnvError> {
        if name == "pendulum" || name == "Pendulum-v1" {
            return Ok(Box::new(pendulum::Pendulum::new()));
        }
        Err(EnvError::UnknownTask {
            name: name.to_string(),
            known: self.names().join(", "),
        })
    }

    fn names(&self) -> Vec<String> {
        vec!["pendulum".to_string()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_interfaces_round_trip_through_json_with_unlimited_bounds() {
        let interface = TaskInterface {
            name: "t".into(),
            obs_dim: 2,
            action_low: vec![f64::NEG_INFINITY, -1.5],
            action_high: vec![f64::INFINITY, 0.25],
            max_episode_steps: 10,
            control_timestep: 0.02,
            goal: Some(GoalRule {
                goal_dim: 3,
                distance_threshold: 0.05,
                reward: GoalRewardKind::Sparse,
            }),
        };
        let json = serde_json::to_string(&interface).unwrap();
        assert!(json.contains(r#"["-inf",-1.5]"#), "{json}");
        let back: TaskInterface = serde_json::from_str(&json).unwrap();
        assert_eq!(back, interface);
        let bad = json.replace("\"-inf\"", "\"minus\"");
        assert!(serde_json::from_str::<TaskInterface>(&bad).is_err());
    }

    #[test]
    fn shifted_tasks_apply_repeat_then_history_then_time_feature() {
        let mut config =
            crate::run_config::RunConfig::parse(crate::run_config::PENDULUM_TOML, "p.toml")
                .unwrap()
                .train;
        let plain = ShiftedTasks::for_run(&BuiltinTasks, &config)
            .make("pendulum")
            .unwrap();
        assert_eq!(plain.spec(), BuiltinTasks.make("pendulum").unwrap().spec());
        config.action_repeat = 2;
        config.action_history = 1;
        config.time_feature = true;
        let mut env = ShiftedTasks::for_run(&BuiltinTasks, &config)
            .make("pendulum")
            .unwrap();
        let mut task = pendulum::Pendulum::new();
        assert_eq!(env.spec().obs_dim, 3 + 1 + 1);
        assert_eq!(env.spec().max_episode_steps, 100);
        assert_eq!(env.control_timestep(), 2.0 * task.control_timestep());
        assert_eq!(env.reset(4), [task.reset(4), vec![0.0, 1.0]].concat());
        for t in 1..=100 {
            let a = 0.01 * t as f64;
            let got = env.step(&[a]).unwrap();
            let r = task.step(&[a]).unwrap().reward;
            let want = task.step(&[a]).unwrap();
            // The history holds the policy's action once; the time feature counts its steps.
            let tail = vec![a, 1.0 - t as f64 / 100.0];
            assert_eq!(got.obs, [want.obs, tail].concat(), "step {t}");
            assert_eq!(got.reward.to_bits(), (r + want.reward).to_bits());
            assert_eq!(got.truncated, t == 100);
        }
    }

    #[test]
    fn the_sparse_goal_rule_is_fetchs() {
        let rule = GoalRule {
            goal_dim: 3,
            distance_threshold: 0.05,
            reward: GoalRewardKind::Sparse,
        };
        assert_eq!(
            rule.compute_reward(&[0.0, 0.0, 0.0], &[0.03, 0.0, 0.04]),
            0.0
        );
        assert_eq!(
            rule.compute_reward(&[0.0, 0.0, 0.0], &[0.03, 0.0, 0.0401]),
            -1.0
        );
        assert!(rule.is_success(&[0.0; 3], &[0.0, 0.049, 0.0]));
        assert!(!rule.is_success(&[0.0; 3], &[0.0, 0.05, 0.0]));
    }

    #[test]
    fn builtin_tasks_know_pendulum_only() {
        assert_eq!(BuiltinTasks.make("Pendulum-v1").unwrap().spec().obs_dim, 3);
        let msg = BuiltinTasks
            .make("dmc:walker-walk")
            .err()
            .unwrap()
            .to_string();
        assert!(msg.contains("known tasks: pendulum"), "{msg}");
    }

    #[test]
    fn actions_are_scaled_onto_the_bounds() {
        let spec = EnvSpec {
            name: "t".into(),
            obs_dim: 1,
            action_low: vec![-2.0, 0.0],
            action_high: vec![2.0, 10.0],
            max_episode_steps: 1,
        };
        let mut out = [0.0; 2];
        spec.scale_action(&[1.0, -1.0], &mut out);
        assert_eq!(out, [2.0, 0.0]);
        spec.scale_action(&[0.0, 0.5], &mut out);
        assert_eq!(out, [0.0, 7.5]);
        let mut back = [0.0f32; 2];
        spec.unscale_action(&out, &mut back);
        assert_eq!(back, [0.0, 0.5]);
        spec.unscale_action(&[5.0, -3.0], &mut back);
        assert_eq!(back, [1.0, -1.0], "clamped");
    }
}
