//! DeepMind Control Suite tasks (ports of dm_control 1.0.50 on MuJoCo 3.17.0).
//!
//! [`DmcTask`] reproduces `dm_control.rl.control.Environment` around a suite task:
//!
//! - `reset`: `mj_resetData` and `mj_forward` with actuation disabled (`Physics.reset`), the
//!   task's `initialize_episode` (with our seeded [`Rng`]: the same distributions as dm_control,
//!   not NumPy's stream), then `mj_forward` with actuation disabled again
//!   (`Physics.after_reset`);
//! - `step`: the action is copied into `ctrl` unclipped (`Task.before_step` →
//!   `Physics.set_control`; MuJoCo clamps limited controls when it computes forces, while the
//!   rewards see the raw `ctrl` as dm_control's do), then dm_control's legacy physics step of
//!   `n_sub_steps` (`mj_step2`, `n_sub_steps − 1` × `mj_step`, `mj_step1`, so that position-
//!   and velocity-dependent fields are current for the observation; RK4 models use
//!   `n_sub_steps` × `mj_step` then `mj_step1`), then reward and observation;
//! - episodes end at dm_control's step limit, `time_limit / (timestep · n_sub_steps)` control
//!   steps (1000 for these tasks), as truncation; the suite's locomotion tasks never terminate.
//!
//! Observations are the task's `OrderedDict` flattened in its key order
//! (`control.flatten_observation`). Action bounds are the actuators' `ctrlrange` (±∞ where a
//! control is not limited), as `mujoco.action_spec`.
#![allow(unsafe_code)] // see the SAFETY comments on each block

pub mod hopper;
pub mod humanoid;
pub mod tolerance;
pub mod walker;

use mujoco_rs::mujoco_c::{mjtDisableBit, mjtIntegrator};
use mujoco_rs::prelude::{MjData, MjModel, MjtJoint, MjtObjBase};
use thiserror::Error;

use crate::dynamics::{Dynamics, ModelShift};
use crate::joints::{read_floating_base, read_joints, read_sensors};
use crate::mujoco::{load_model, MujocoError};
use crate::task_id::{self, DmcId, TaskId};
use egtqc_core::env::{
    BaseReadout, Env, EnvError, EnvSpec, JointReadout, SensorReadout, SimState, StepResult,
};
use egtqc_core::rng::Rng;

/// The task names [`make`] knows: the suite names of [`DmcId::ALL`] (the registry knows them
/// as `dmc:<name>`, see [`crate::task_id`]).
pub const TASKS: &[&str] = &DmcId::SUITE_NAMES;

/// Errors of building a task.
#[derive(Debug, Error)]
pub enum DmcError {
    /// Not one of [`TASKS`].
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The model could not be loaded (e.g. assets not provisioned).
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
}

/// Builds a task by name (one of [`TASKS`]; a `dmc:` prefix is accepted).
///
/// # Errors
/// [`EnvError::UnknownTask`] for an unknown name; [`EnvError::Model`] when the model assets
/// are missing or do not load (the message says to run `cargo xtask provision`).
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match DmcTask::new(name) {
        Ok(task) => Ok(Box::new(task)),
        Err(DmcError::Env(e)) => Err(e),
        Err(DmcError::Mujoco(e)) => Err(EnvError::Model(e.to_string())),
    }
}

/// dm_control's `mujoco.Physics`, as far as these tasks use it.
#[derive(Debug)]
pub struct Physics {
    data: MjData<Box<MjModel>>,
}

impl Physics {
    /// Loads a model (a relative path is taken below the assets folder).
    ///
    /// # Errors
    /// A missing or invalid model.
    pub fn load(path: &str) -> Result<Self, MujocoError> {
        let model = Box::new(load_model(path)?);
        Ok(Self {
            data: MjData::new(model),
        })
    }

    /// [`Physics::load`] with `shift` applied to the model before its data is made (see
    /// [`crate::dynamics`]).
    ///
    /// # Errors
    /// A missing or invalid model.
    pub fn load_shifted(path: &str, shift: &ModelShift) -> Result<Self, MujocoError> {
        let mut model = Box::new(load_model(path)?);
        shift.apply(&mut model);
        Ok(Self {
            data: MjData::new(model),
        })
    }

    /// The model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The data.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The data, mutably.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// The physics timestep.
    pub fn timestep(&self) -> f64 {
        self.data.model_opt().timestep
    }

    /// `mj_forward` with actuation disabled (`Physics.after_reset`).
    pub fn forward_without_actuation(&mut self) {
        let flag = mjtDisableBit::mjDSBL_ACTUATION as i32;
        let saved = self.data.model_opt().disableflags;
        self.data.model_opt_mut().disableflags = saved | flag;
        self.data.forward();
        self.data.model_opt_mut().disableflags = saved;
    }

    /// `Physics.reset()`: `mj_resetData`, then [`Self::forward_without_actuation`].
    pub fn reset(&mut self) {
        self.data.reset();
        self.forward_without_actuation();
    }

    /// dm_control's legacy `Physics.step(n)`, which keeps position- and velocity-dependent
    /// fields current: it assumes `mj_step1` already ran for the current state.
    pub fn step(&mut self, n: usize) {
        if self.data.model_opt().integrator != mjtIntegrator::mjINT_RK4 as i32 {
            self.data.step2();
            for _ in 1..n {
                self.data.step();
            }
        } else {
            for _ in 0..n {
                self.data.step();
            }
        }
        self.data.step1();
    }

    /// Id of a named body.
    ///
    /// # Panics
    /// When there is no such body.
    pub fn body_id(&self, name: &str) -> usize {
        self.model()
            .name_to_id(MjtObjBase::mjOBJ_BODY, name)
            .unwrap_or_else(|| panic!("model has no body {name:?}"))
    }

    /// Address in `sensordata` of a named sensor.
    ///
    /// # Panics
    /// When there is no such sensor.
    pub fn sensor_adr(&self, name: &str) -> usize {
        let id = self
            .model()
            .name_to_id(MjtObjBase::mjOBJ_SENSOR, name)
            .unwrap_or_else(|| panic!("model has no sensor {name:?}"));
        self.model().sensor_adr()[id] as usize
    }

    /// `randomizers.randomize_limited_and_rotational_joints`: limited hinges and slides
    /// uniform in their range, unlimited hinges uniform in [−π, π], unlimited ball joints a
    /// uniform random unit quaternion (normalised Gaussian), free joints' orientation a
    /// normalised uniform-[0, 1)⁴ quaternion (dm_control's own quirk), limited ball joints a
    /// rotation about a uniform random axis by an angle uniform in [0, range_max).
    pub fn randomize_limited_and_rotational_joints(&mut self, rng: &mut Rng) {
        let njnt = self.model().ffi().njnt as usize;
        for j in 0..njnt {
            let (kind, limited, range, adr) = {
                let m = self.model();
                (
                    m.jnt_type()[j],
                    m.jnt_limited()[j],
                    m.jnt_range()[j],
                    m.jnt_qposadr()[j] as usize,
                )
            };
            let qpos = self.data.qpos_mut();
            match (kind, limited) {
                (MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE, true) => {
                    qpos[adr] = rng.uniform_range(range[0], range[1]);
                }
                (MjtJoint::mjJNT_BALL, true) => {
                    let mut axis = [rng.normal(), rng.normal(), rng.normal()];
                    let norm = axis.iter().map(|a| a * a).sum::<f64>().sqrt();
                    axis.iter_mut().for_each(|a| *a /= norm);
                    let angle = rng.uniform() * range[1];
                    // mju_axisAngle2Quat.
                    let (s, c) = (angle / 2.0).sin_cos();
                    qpos[adr..adr + 4].copy_from_slice(&[c, axis[0] * s, axis[1] * s, axis[2] * s]);
                }
                (MjtJoint::mjJNT_HINGE, false) => {
                    qpos[adr] = rng.uniform_range(-std::f64::consts::PI, std::f64::consts::PI);
                }
                (MjtJoint::mjJNT_BALL, false) => {
                    let q = normalized([rng.normal(), rng.normal(), rng.normal(), rng.normal()]);
                    qpos[adr..adr + 4].copy_from_slice(&q);
                }
                (MjtJoint::mjJNT_FREE, _) => {
                    let q =
                        normalized([rng.uniform(), rng.uniform(), rng.uniform(), rng.uniform()]);
                    qpos[adr + 3..adr + 7].copy_from_slice(&q);
                }
                _ => {}
            }
        }
    }
}

fn normalized(mut q: [f64; 4]) -> [f64; 4] {
    let norm = q.iter().map(|a| a * a).sum::<f64>().sqrt();
    q.iter_mut().for_each(|a| *a /= norm);
    q
}

/// A suite task's logic (dm_control's `base.Task` subclasses).
pub trait Task: Send + std::fmt::Debug {
    /// Model file below the assets folder.
    fn model_path(&self) -> &'static str;

    /// Control timestep in seconds.
    fn control_timestep(&self) -> f64;

    /// Episode length in seconds.
    fn time_limit(&self) -> f64;

    /// Looks up what the task needs in the model (names to ids); called once, by
    /// [`DmcTask::with_task`].
    fn bind(&mut self, _physics: &Physics) {}

    /// Sets the initial state (after `mj_resetData`; dm_control runs `mj_forward` after it).
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut Rng);

    /// Appends the flattened observation to `out`.
    fn observation(&self, physics: &Physics, out: &mut Vec<f64>);

    /// The reward of the current state.
    fn reward(&self, physics: &Physics) -> f64;

    /// `Some(discount)` when the current state is terminal (dm_control's `get_termination`).
    fn termination(&self, _physics: &Physics) -> Option<f64> {
        None
    }
}

/// `control.Environment` around a suite [`Task`].
#[derive(Debug)]
pub struct DmcTask {
    spec: EnvSpec,
    physics: Physics,
    task: Box<dyn Task>,
    n_sub_steps: usize,
    step_limit: f64,
    step_count: usize,
    needs_reset: bool,
}

/// The suite task of a name (one of [`TASKS`]; a `dmc:` prefix is accepted).
///
/// # Errors
/// [`EnvError::UnknownTask`] listing [`TASKS`] (the suite names: this is the `dmc` module's
/// own list, not the registry's) for other names.
fn dmc_id(name: &str) -> Result<DmcId, DmcError> {
    DmcId::from_name(name).ok_or_else(|| {
        EnvError::UnknownTask {
            name: name.to_string(),
            known: TASKS.join(", "),
        }
        .into()
    })
}

/// The logic of a suite task, as dm_control's `suite.load` picks it.
fn suite_task(id: DmcId) -> Box<dyn Task> {
    match id {
        DmcId::HopperStand => Box::new(hopper::Hopper::new(false)),
        DmcId::HopperHop => Box::new(hopper::Hopper::new(true)),
        DmcId::WalkerStand => Box::new(walker::PlanarWalker::new(0.0)),
        DmcId::WalkerWalk => Box::new(walker::PlanarWalker::new(walker::WALK_SPEED)),
        DmcId::WalkerRun => Box::new(walker::PlanarWalker::new(walker::RUN_SPEED)),
        DmcId::HumanoidStand => Box::new(humanoid::Humanoid::new(0.0)),
        DmcId::HumanoidWalk => Box::new(humanoid::Humanoid::new(humanoid::WALK_SPEED)),
        DmcId::HumanoidRun => Box::new(humanoid::Humanoid::new(humanoid::RUN_SPEED)),
    }
}

/// The model file (below the assets folder) of a suite task. What [`crate::mujoco::scene`]
/// loads.
pub fn model_path(id: DmcId) -> &'static str {
    suite_task(id).model_path()
}

/// dm_control's `control.compute_n_steps`.
fn compute_n_steps(control_timestep: f64, physics_timestep: f64) -> usize {
    assert!(
        control_timestep >= physics_timestep,
        "control timestep {control_timestep} < physics timestep {physics_timestep}"
    );
    let ratio = control_timestep / physics_timestep;
    assert!(
        (ratio - ratio.round()).abs() <= 1e-8,
        "control timestep {control_timestep} is not a multiple of {physics_timestep}"
    );
    ratio.round() as usize
}

impl DmcTask {
    /// Builds a task by name (one of [`TASKS`]; a `dmc:` prefix is accepted).
    ///
    /// # Errors
    /// Unknown name, or the model does not load.
    pub fn new(name: &str) -> Result<Self, DmcError> {
        Self::build(dmc_id(name)?, &Dynamics::default())
    }

    /// [`DmcTask::new`] with the model half of `dynamics` applied after loading
    /// ([`ModelShift::dmc`]: `actuator_gain` scales the motors' gear); its `action_delay` and
    /// `obs_noise` are [`crate::dynamics::ShiftedEnv`]'s. An identity model shift loads the
    /// model exactly as [`DmcTask::new`] does.
    ///
    /// # Errors
    /// Unknown name, or the model does not load.
    pub fn new_shifted(name: &str, dynamics: &Dynamics) -> Result<Self, DmcError> {
        Self::build(dmc_id(name)?, dynamics)
    }

    /// The task `id` with the model half of `dynamics` applied (see [`DmcTask::new_shifted`];
    /// the identity is [`DmcTask::new`]'s task): what the registry builds.
    ///
    /// # Errors
    /// The model does not load.
    pub fn build(id: DmcId, dynamics: &Dynamics) -> Result<Self, DmcError> {
        let task = suite_task(id);
        let shift = ModelShift::dmc(dynamics);
        let physics = if shift.is_identity() {
            Physics::load(task.model_path())?
        } else {
            Physics::load_shifted(task.model_path(), &shift)?
        };
        Self::with_physics(TaskId::Dmc(id).to_string(), task, physics)
    }

    /// Wraps a task, which reports itself as `dmc:<name>` (`name` given with or without the
    /// prefix).
    ///
    /// # Errors
    /// The task's model does not load.
    pub fn with_task(name: &str, task: Box<dyn Task>) -> Result<Self, DmcError> {
        let physics = Physics::load(task.model_path())?;
        Self::with_physics(task_id::dmc_registry_name(name), task, physics)
    }

    /// Wraps a task around its loaded physics; `name` is the registry's name of it, which
    /// checkpoints record and nodes check `--task` against.
    fn with_physics(
        name: String,
        mut task: Box<dyn Task>,
        mut physics: Physics,
    ) -> Result<Self, DmcError> {
        task.bind(&physics);
        let n_sub_steps = compute_n_steps(task.control_timestep(), physics.timestep());
        let step_limit = task.time_limit() / (physics.timestep() * n_sub_steps as f64);
        let (action_low, action_high) = {
            let m = physics.model();
            m.actuator_ctrlrange()
                .iter()
                .zip(m.actuator_ctrllimited())
                .map(|(r, &lim)| {
                    if lim {
                        (r[0], r[1])
                    } else {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    }
                })
                .unzip()
        };
        physics.reset();
        let mut obs = Vec::new();
        task.observation(&physics, &mut obs);
        let spec = EnvSpec {
            name,
            obs_dim: obs.len(),
            action_low,
            action_high,
            max_episode_steps: step_limit.ceil() as usize,
        };
        Ok(Self {
            spec,
            physics,
            task,
            n_sub_steps,
            step_limit,
            step_count: 0,
            needs_reset: true,
        })
    }

    /// Physics steps per control step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    /// The physics.
    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// Starts an episode from a given state instead of the random one: `mj_resetData`, then
    /// `qpos`, `qvel` and `time`, then `mj_forward` with actuation disabled — the state
    /// dm_control has after `reset`. Returns the observation.
    ///
    /// # Panics
    /// When the lengths are not the model's `nq` and `nv`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64], time: f64) -> Vec<f64> {
        self.physics.reset();
        let data = self.physics.data_mut();
        data.qpos_mut().copy_from_slice(qpos);
        data.qvel_mut().copy_from_slice(qvel);
        // SAFETY: writing a plain f64 field of mjData.
        unsafe { data.ffi_mut() }.time = time;
        self.physics.forward_without_actuation();
        self.begin_episode()
    }

    fn begin_episode(&mut self) -> Vec<f64> {
        self.step_count = 0;
        self.needs_reset = false;
        self.observation()
    }

    fn observation(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(self.spec.obs_dim);
        self.task.observation(&self.physics, &mut obs);
        obs
    }
}

impl Env for DmcTask {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn control_timestep(&self) -> f64 {
        self.physics.timestep() * self.n_sub_steps as f64
    }

    fn joint_states(&self) -> JointReadout {
        let d = self.physics.data();
        read_joints(d.model(), d.qpos(), d.qvel(), d.qfrc_actuator())
    }

    fn sensors(&self) -> Vec<SensorReadout> {
        let d = self.physics.data();
        read_sensors(d.model(), d.sensordata())
    }

    fn floating_base(&self) -> Option<BaseReadout> {
        let d = self.physics.data();
        read_floating_base(d.model(), d.qpos(), d.qvel())
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        let mut rng = Rng::seed_from_u64(seed);
        self.physics.reset();
        self.task.initialize_episode(&mut self.physics, &mut rng);
        self.physics.forward_without_actuation();
        self.begin_episode()
    }

    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset);
        }
        self.spec.check_action(action)?;
        self.physics.data_mut().ctrl_mut().copy_from_slice(action);
        self.physics.step(self.n_sub_steps);
        let reward = self.task.reward(&self.physics);
        let obs = self.observation();
        self.step_count += 1;
        let truncated = self.step_count as f64 >= self.step_limit;
        let terminated = !truncated && self.task.termination(&self.physics).is_some();
        self.needs_reset = truncated || terminated;
        Ok(StepResult {
            obs,
            reward,
            terminated,
            truncated,
        })
    }

    fn snapshot(&self) -> Option<SimState> {
        let data = self.physics.data();
        Some(SimState {
            qpos: data.qpos().to_vec(),
            qvel: data.qvel().to_vec(),
            time: Some(data.ffi().time),
            ..SimState::default()
        })
    }

    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        let (nq, nv) = {
            let data = self.physics.data();
            (data.qpos().len(), data.qvel().len())
        };
        state.check(nq, nv)?;
        if state.goal.is_some() || state.mocap_pos.is_some() || state.mocap_quat.is_some() {
            return Err(EnvError::State(
                "DeepMind Control tasks have no goal or mocap state".into(),
            ));
        }
        Ok(self.set_state(&state.qpos, &state.qvel, state.time.unwrap_or(0.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str) -> DmcTask {
        DmcTask::new(name).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn specs_are_dm_controls() {
        let expected = [
            ("hopper-stand", 15, 4, 4),
            ("hopper-hop", 15, 4, 4),
            ("walker-stand", 24, 6, 10),
            ("walker-walk", 24, 6, 10),
            ("walker-run", 24, 6, 10),
            ("humanoid-stand", 67, 21, 5),
            ("humanoid-walk", 67, 21, 5),
            ("humanoid-run", 67, 21, 5),
        ];
        for (name, obs_dim, act_dim, n_sub) in expected {
            let t = task(name);
            let s = t.spec();
            assert_eq!(
                (s.obs_dim, s.act_dim(), s.max_episode_steps),
                (obs_dim, act_dim, 1000)
            );
            assert_eq!(t.n_sub_steps(), n_sub, "{name}");
            // The registry's name: what a checkpoint records and a node's --task is checked by.
            assert_eq!(s.name, format!("dmc:{name}"));
            assert!(s.action_low.iter().all(|&l| l == -1.0), "{name}");
            assert!(s.action_high.iter().all(|&h| h == 1.0), "{name}");
        }
        assert!(make("dmc:walker-walk").is_ok());
    }

    #[test]
    fn unknown_names_list_the_tasks() {
        let err = make("walker-fly").err().unwrap();
        assert!(err.to_string().contains("hopper-hop"), "{err}");
    }

    #[test]
    fn bad_actions_and_finished_episodes_are_errors() {
        let mut t = task("hopper-stand");
        assert_eq!(t.step(&[0.0; 4]), Err(EnvError::NeedsReset));
        t.reset(1);
        assert!(matches!(
            t.step(&[0.0; 3]),
            Err(EnvError::ActionDimension {
                got: 3,
                expected: 4
            })
        ));
        assert!(matches!(
            t.step(&[0.0, f64::NAN, 0.0, 0.0]),
            Err(EnvError::NonFiniteAction { index: 1, .. })
        ));
    }

    #[test]
    fn episodes_truncate_after_1000_steps() {
        let mut t = task("walker-walk");
        t.reset(3);
        for i in 0..1000 {
            let r = t.step(&[0.1, -0.2, 0.3, 0.0, 0.5, -1.0]).unwrap();
            assert!(!r.terminated);
            assert_eq!(r.truncated, i == 999, "step {i}");
            assert!(r.obs.iter().all(|x| x.is_finite()));
            assert!((0.0..=1.0).contains(&r.reward));
        }
        assert_eq!(t.step(&[0.0; 6]), Err(EnvError::NeedsReset));
    }

    #[test]
    fn resets_are_seeded_and_randomize_the_joints() {
        let mut t = task("walker-stand");
        let a = t.reset(5);
        let b = t.reset(5);
        let c = t.reset(6);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut h = task("hopper-hop");
        // Limited joints stay within their ranges; the unlimited root hinge is in [−π, π].
        for seed in 0..20 {
            h.reset(seed);
            let m = h.physics().model();
            let qpos = h.physics().data().qpos();
            for j in 0..m.ffi().njnt as usize {
                let q = qpos[m.jnt_qposadr()[j] as usize];
                let r = m.jnt_range()[j];
                if m.jnt_limited()[j] {
                    assert!(r[0] <= q && q <= r[1]);
                } else if m.jnt_type()[j] == MjtJoint::mjJNT_HINGE {
                    assert!(q.abs() <= std::f64::consts::PI);
                } else {
                    assert_eq!(q, 0.0, "unlimited slides are not randomised");
                }
            }
        }
    }
}
