//! The Gymnasium-Robotics 1.4.2 Fetch v4 tasks (MuJoCo bindings version), ported exactly:
//! `fetch:reach`, `fetch:push`, `fetch:pick-and-place`, `fetch:slide`
//! (`FetchReach-v4`, `FetchPush-v4`, `FetchPickAndPlace-v4`, `FetchSlide-v4`, sparse reward).
//!
//! The port follows `gymnasium_robotics/envs/fetch/fetch_env.py` (`MujocoFetchEnv`),
//! `envs/robot_env.py` (`MujocoRobotEnv`), `utils/mujoco_utils.py` and `utils/rotations.py`:
//!
//! - Construction is `_initialize_simulation` + `_env_setup`: the welds' `eq_data[:7]` are reset
//!   to `[0, 0, 0, 0, 0, 0, 1]`, the initial joint positions are set, the mocap target is put at
//!   `[-0.498, 0.005, -0.431 + gripper_extra_height] + grip` with quaternion `[1, 0, 1, 0]`, and
//!   10 × `n_substeps` (= 200) `mj_step`s move the gripper there. The resulting `time`, `qpos`,
//!   `qvel`, the `robot0:grip` site position (`initial_gripper_xpos`) and the `object0` site height
//!   (`height_offset`) are kept.
//! - [`Env::reset`] is `_reset_sim` + `_sample_goal`: `mj_resetData`, restore time/qpos/qvel, for
//!   the object tasks draw the object's x, y uniformly within `obj_range` of the gripper, rejecting
//!   draws closer than 0.1, then `mj_forward`; the goal is drawn with the seeded
//!   [`egtqc_core::rng::Rng`] (distribution-equal to NumPy's, not draw-identical).
//! - [`Env::step`] clips the action to [−1, 1]^4, moves the mocap to the welded body's pose plus
//!   `0.05 · action[..3]` ([`MOCAP_STEP`]; a dynamics shift's `actuator_gain` scales it, see
//!   [`make_shifted`]) with the quaternion plus `[1, 0, 1, 0]` (not normalised, as upstream),
//!   sets the gripper position actuators to `qpos + action[3]` (zero for the blocked-gripper
//!   tasks), runs `n_substeps` = 20 `mj_step`s, and for blocked grippers zeroes the finger joints
//!   and calls `mj_forward`. Episodes are truncated after 50 steps and never terminate.
//! - [`StepResult::obs`] is the `observation` entry of the goal dictionary (10 values for reach,
//!   25 for the object tasks); [`FetchTask::achieved_goal`] and [`FetchTask::desired_goal`] give
//!   the other two. The reward is sparse: −1 when `‖achieved − desired‖ > 0.05`, else 0.
//!
//! Parity with the Python reference is checked by `tasks/tests/fetch_parity.rs` against
//! fixtures written by `tools/parity/fetch/reference.py`.
#![allow(unsafe_code)] // see the SAFETY comments on each block

use std::sync::Arc;

use mujoco_rs::mujoco_c::{_mjtObjBase, mjtBias, mjtEq};
use thiserror::Error;

use crate::dynamics::{Dynamics, ModelShift};
use crate::joints::{read_floating_base, read_joints, read_sensors};
use crate::mujoco::{load_model, MjData, MjModel, MujocoError};
use crate::task_id::FetchId;
use egtqc_core::env::{
    BaseReadout, Env, EnvError, EnvSpec, GoalEnv, GoalReward, GoalRewardKind, GoalRule,
    JointReadout, SensorReadout, SimState, StepResult,
};
use egtqc_core::rng::Rng;

/// Registry names of the Fetch tasks [`make`] builds (those of [`FetchId::ALL`], see
/// [`crate::task_id`]).
pub const TASKS: &[&str] = &FetchId::REGISTRY_NAMES;

/// Size of achieved and desired goals (a Cartesian position).
pub const GOAL_DIM: usize = 3;

/// Action size: Cartesian gripper displacement and gripper opening.
pub const ACT_DIM: usize = 4;

/// Steps after which an episode is truncated (Gymnasium's `max_episode_steps`).
pub const MAX_EPISODE_STEPS: usize = 50;

/// MuJoCo steps per environment step.
pub const N_SUBSTEPS: usize = 20;

/// Cartesian step of the mocap target per unit of action (`pos_ctrl *= 0.05` in
/// `_set_action`).
pub const MOCAP_STEP: f64 = 0.05;

/// Success radius of all four tasks (`distance_threshold`).
pub const DISTANCE_THRESHOLD: f64 = 0.05;

/// The goal rule of all four tasks: sparse rewards, [`DISTANCE_THRESHOLD`].
pub const GOAL_RULE: GoalRule = GoalRule {
    goal_dim: GOAL_DIM,
    distance_threshold: DISTANCE_THRESHOLD,
    reward: GoalRewardKind::Sparse,
};

/// Fixed end-effector rotation, added to the mocap quaternion every step.
const ROT_CTRL: [f64; 4] = [1.0, 0.0, 1.0, 0.0];

/// `4 · f64::EPSILON`, the gimbal-lock threshold of `rotations.mat2euler`.
const EPS4: f64 = f64::EPSILON * 4.0;

/// Errors of building a Fetch task.
#[derive(Debug, Error)]
pub enum FetchError {
    /// Not a Fetch task name.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The model could not be loaded (e.g. assets not provisioned).
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    /// The model lacks a body, site or joint the task needs.
    #[error("the Fetch model lacks {kind} {name:?}")]
    MissingName {
        /// `body`, `site` or `joint`.
        kind: &'static str,
        /// The missing name.
        name: &'static str,
    },
}

/// Errors of [`FetchTask::set_state`].
#[derive(Debug, Error, PartialEq)]
#[error("{what} has {got} values, the model needs {expected}")]
pub struct StateError {
    /// Which array.
    pub what: &'static str,
    /// Given length.
    pub got: usize,
    /// Needed length.
    pub expected: usize,
}

/// The constructor arguments of one task (`reach.py`, `push.py`, ...).
#[derive(Debug)]
struct TaskConfig {
    id: FetchId,
    xml: &'static str,
    has_object: bool,
    block_gripper: bool,
    gripper_extra_height: f64,
    target_in_the_air: bool,
    target_offset: [f64; 3],
    obj_range: f64,
    target_range: f64,
    initial_qpos: &'static [(&'static str, &'static [f64])],
}

const OBJECT_QPOS: &[f64] = &[1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0];

const REACH: TaskConfig = TaskConfig {
    id: FetchId::Reach,
    xml: "gymnasium_robotics/envs/assets/fetch/reach.xml",
    has_object: false,
    block_gripper: true,
    gripper_extra_height: 0.2,
    target_in_the_air: true,
    target_offset: [0.0; 3],
    obj_range: 0.15,
    target_range: 0.15,
    initial_qpos: &[
        ("robot0:slide0", &[0.4049]),
        ("robot0:slide1", &[0.48]),
        ("robot0:slide2", &[0.0]),
    ],
};

const PUSH: TaskConfig = TaskConfig {
    id: FetchId::Push,
    xml: "gymnasium_robotics/envs/assets/fetch/push.xml",
    has_object: true,
    block_gripper: true,
    gripper_extra_height: 0.0,
    target_in_the_air: false,
    target_offset: [0.0; 3],
    obj_range: 0.15,
    target_range: 0.15,
    initial_qpos: &[
        ("robot0:slide0", &[0.405]),
        ("robot0:slide1", &[0.48]),
        ("robot0:slide2", &[0.0]),
        ("object0:joint", OBJECT_QPOS),
    ],
};

const PICK_AND_PLACE: TaskConfig = TaskConfig {
    id: FetchId::PickAndPlace,
    xml: "gymnasium_robotics/envs/assets/fetch/pick_and_place.xml",
    has_object: true,
    block_gripper: false,
    gripper_extra_height: 0.2,
    target_in_the_air: true,
    target_offset: [0.0; 3],
    obj_range: 0.15,
    target_range: 0.15,
    initial_qpos: &[
        ("robot0:slide0", &[0.405]),
        ("robot0:slide1", &[0.48]),
        ("robot0:slide2", &[0.0]),
        ("object0:joint", OBJECT_QPOS),
    ],
};

const SLIDE: TaskConfig = TaskConfig {
    id: FetchId::Slide,
    xml: "gymnasium_robotics/envs/assets/fetch/slide.xml",
    has_object: true,
    block_gripper: true,
    gripper_extra_height: -0.02,
    target_in_the_air: false,
    target_offset: [0.4, 0.0, 0.0],
    obj_range: 0.1,
    target_range: 0.3,
    initial_qpos: &[
        ("robot0:slide0", &[0.05]),
        ("robot0:slide1", &[0.48]),
        ("robot0:slide2", &[0.0]),
        ("object0:joint", &[1.7, 1.1, 0.41, 1.0, 0.0, 0.0, 0.0]),
    ],
};

fn config(id: FetchId) -> &'static TaskConfig {
    match id {
        FetchId::Reach => &REACH,
        FetchId::Push => &PUSH,
        FetchId::PickAndPlace => &PICK_AND_PLACE,
        FetchId::Slide => &SLIDE,
    }
}

/// The task of a name the constructors take (`fetch:reach` or `FetchReach-v4`, and so on).
///
/// # Errors
/// [`EnvError::UnknownTask`] listing [`TASKS`] for other names.
fn fetch_id(name: &str) -> Result<FetchId, FetchError> {
    FetchId::from_name(name).ok_or_else(|| {
        EnvError::UnknownTask {
            name: name.to_string(),
            known: TASKS.join(", "),
        }
        .into()
    })
}

/// The model file (below the assets folder) of a Fetch task. What [`crate::mujoco::scene`]
/// loads.
pub fn model_path(id: FetchId) -> &'static str {
    config(id).xml
}

/// Builds a Fetch task by name (`fetch:reach` or `FetchReach-v4`, and so on).
///
/// # Errors
/// [`FetchError::Env`] with [`EnvError::UnknownTask`] for other names; [`FetchError::Mujoco`]
/// when the model cannot be loaded.
pub fn make(name: &str) -> Result<FetchTask, FetchError> {
    build(fetch_id(name)?, &Dynamics::default())
}

/// [`make`] with the Fetch part of `dynamics`: `mass` and `friction` scale the model after
/// loading, before the setup steps ([`ModelShift::fetch`]), and `actuator_gain` scales the
/// mocap step per action ([`MOCAP_STEP`]) — the arm's response to a command — leaving the
/// gripper's position targets alone. Its `action_delay` and `obs_noise` are
/// [`crate::dynamics::ShiftedEnv`]'s. The identity builds exactly [`make`]'s task.
///
/// # Errors
/// As [`make`].
pub fn make_shifted(name: &str, dynamics: &Dynamics) -> Result<FetchTask, FetchError> {
    build(fetch_id(name)?, dynamics)
}

/// The task `id` with the Fetch part of `dynamics` (see [`make_shifted`]; the identity is
/// [`make`]'s task): what the registry builds.
///
/// # Errors
/// [`FetchError::Mujoco`] when the model cannot be loaded, [`FetchError::MissingName`] when
/// it lacks what the task needs.
pub fn build(id: FetchId, dynamics: &Dynamics) -> Result<FetchTask, FetchError> {
    FetchTask::new(config(id), dynamics)
}

/// The sparse Fetch reward: −1 when `‖achieved − desired‖ > 0.05`, else 0 ([`GOAL_RULE`], the
/// rule a checkpoint stores, so the two cannot drift apart).
pub fn compute_reward(achieved: &[f64], desired: &[f64]) -> f64 {
    GOAL_RULE.compute_reward(achieved, desired)
}

/// [`compute_reward`] of each row: `achieved` and `desired` hold rows of [`GOAL_DIM`] values.
///
/// # Panics
/// When the lengths differ or are not a multiple of [`GOAL_DIM`].
pub fn compute_rewards(achieved: &[f64], desired: &[f64]) -> Vec<f64> {
    assert_eq!(achieved.len(), desired.len(), "goal batches differ in size");
    assert_eq!(
        achieved.len() % GOAL_DIM,
        0,
        "goal rows have {GOAL_DIM} values"
    );
    achieved
        .chunks_exact(GOAL_DIM)
        .zip(desired.chunks_exact(GOAL_DIM))
        .map(|(a, d)| compute_reward(a, d))
        .collect()
}

/// `_is_success`: the distance is below 0.05 ([`GOAL_RULE`]).
pub fn is_success(achieved: &[f64], desired: &[f64]) -> bool {
    GOAL_RULE.is_success(achieved, desired)
}

/// `rotations.mat2euler` of a row-major 3 × 3 matrix.
pub fn mat2euler(m: &[f64; 9]) -> [f64; 3] {
    let at = |r: usize, c: usize| m[3 * r + c];
    let cy = (at(2, 2) * at(2, 2) + at(1, 2) * at(1, 2)).sqrt();
    if cy > EPS4 {
        [
            -at(1, 2).atan2(at(2, 2)),
            -(-at(0, 2)).atan2(cy),
            -at(0, 1).atan2(at(0, 0)),
        ]
    } else {
        [0.0, -(-at(0, 2)).atan2(cy), -(-at(1, 0)).atan2(at(1, 1))]
    }
}

/// Model indices the task reads and writes.
#[derive(Clone, Debug)]
struct Ids {
    grip_site: usize,
    object_site: Option<usize>,
    /// qpos address of `object0:joint` (free joint).
    object_qpos: Option<usize>,
    /// qpos addresses of the two finger joints zeroed for blocked grippers.
    finger_qpos: [usize; 2],
    /// qpos and dof addresses of the last two `robot*` joints (`robot_get_obs(...)[-2:]`).
    gripper_qpos: [usize; 2],
    gripper_dof: [usize; 2],
    mocap: usize,
    /// `(mocap id, welded body)` of each weld (`reset_mocap2body_xpos`).
    welds: Vec<(usize, usize)>,
    /// `(qpos address of the joint, or None for a bias-free actuator)` per actuator.
    actuators: Vec<Option<usize>>,
}

/// One Fetch task: the MuJoCo simulation and the episode state.
pub struct FetchTask {
    cfg: &'static TaskConfig,
    spec: EnvSpec,
    data: MjData<Arc<MjModel>>,
    ids: Ids,
    dt: f64,
    /// Mocap displacement per unit action: [`MOCAP_STEP`] × the shift's `actuator_gain`.
    mocap_step: f64,
    rng: Rng,
    initial_time: f64,
    initial_qpos: Vec<f64>,
    initial_qvel: Vec<f64>,
    initial_gripper_xpos: [f64; 3],
    height_offset: f64,
    goal: [f64; 3],
    achieved: [f64; 3],
    obs: Vec<f64>,
    steps: usize,
    done: bool,
}

impl std::fmt::Debug for FetchTask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FetchTask")
            .field("name", &self.cfg.id.registry_name())
            .field("steps", &self.steps)
            .field("goal", &self.goal)
            .finish_non_exhaustive()
    }
}

fn lookup(
    model: &MjModel,
    ty: _mjtObjBase,
    kind: &'static str,
    name: &'static str,
) -> Result<usize, FetchError> {
    model
        .name_to_id(ty, name)
        .ok_or(FetchError::MissingName { kind, name })
}

impl FetchTask {
    fn new(cfg: &'static TaskConfig, dynamics: &Dynamics) -> Result<Self, FetchError> {
        let mut model = load_model(cfg.xml)?;
        let shift = ModelShift::fetch(dynamics);
        if !shift.is_identity() {
            // Before the welds' reset below, so that mj_setConst cannot undo that edit.
            shift.apply(&mut model);
        }
        let mocap_step = if dynamics.actuator_gain == 1.0 {
            MOCAP_STEP
        } else {
            MOCAP_STEP * dynamics.actuator_gain
        };
        // reset_mocap_welds: the welds' relative pose becomes the identity.
        let neq = model.ffi().neq as usize;
        if model.ffi().nmocap > 0 {
            for i in 0..neq {
                if model.eq_type()[i] == mjtEq::mjEQ_WELD {
                    // SAFETY: eq_data has neq rows of mjNEQDATA values; only values change.
                    let row = unsafe { &mut model.eq_data_mut()[i] };
                    row[..7].copy_from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
                }
            }
        }
        let ids = Self::ids(&model, cfg)?;
        let dt = model.ffi().opt.timestep * N_SUBSTEPS as f64;
        let model = Arc::new(model);
        let mut data = MjData::new(model.clone());

        // _env_setup.
        for &(name, value) in cfg.initial_qpos {
            let j = lookup(&model, _mjtObjBase::mjOBJ_JOINT, "joint", name)?;
            let adr = model.jnt_qposadr()[j] as usize;
            data.qpos_mut()[adr..adr + value.len()].copy_from_slice(value);
        }
        data.forward(); // in reset_mocap_welds
        data.forward();
        let grip = data.site_xpos()[ids.grip_site];
        let target = [
            -0.498 + grip[0],
            0.005 + grip[1],
            -0.431 + cfg.gripper_extra_height + grip[2],
        ];
        data.mocap_pos_mut()[ids.mocap] = target;
        data.mocap_quat_mut()[ids.mocap] = [1.0, 0.0, 1.0, 0.0];
        for _ in 0..10 * N_SUBSTEPS {
            data.step();
        }
        let initial_gripper_xpos = data.site_xpos()[ids.grip_site];
        let height_offset = ids.object_site.map_or(0.0, |s| data.site_xpos()[s][2]);
        let initial_time = data.ffi().time;
        let initial_qpos = data.qpos().to_vec();
        let initial_qvel = data.qvel().to_vec();

        let obs_dim = if cfg.has_object { 25 } else { 10 };
        let spec = EnvSpec {
            name: cfg.id.registry_name().to_string(),
            obs_dim,
            action_low: vec![-1.0; ACT_DIM],
            action_high: vec![1.0; ACT_DIM],
            max_episode_steps: MAX_EPISODE_STEPS,
        };
        let mut task = Self {
            cfg,
            spec,
            data,
            ids,
            dt,
            mocap_step,
            rng: Rng::seed_from_u64(0),
            initial_time,
            initial_qpos,
            initial_qvel,
            initial_gripper_xpos,
            height_offset,
            goal: [0.0; 3],
            achieved: [0.0; 3],
            obs: Vec::with_capacity(obs_dim),
            steps: 0,
            done: true,
        };
        task.reset_sim_state();
        task.data.forward();
        task.observe();
        Ok(task)
    }

    fn ids(model: &MjModel, cfg: &TaskConfig) -> Result<Ids, FetchError> {
        use _mjtObjBase::{mjOBJ_BODY, mjOBJ_JOINT, mjOBJ_SITE};
        let grip_site = lookup(model, mjOBJ_SITE, "site", "robot0:grip")?;
        let (object_site, object_qpos) = if cfg.has_object {
            let s = lookup(model, mjOBJ_SITE, "site", "object0")?;
            let j = lookup(model, mjOBJ_JOINT, "joint", "object0:joint")?;
            (Some(s), Some(model.jnt_qposadr()[j] as usize))
        } else {
            (None, None)
        };
        let qadr = |name: &'static str| -> Result<usize, FetchError> {
            let j = lookup(model, mjOBJ_JOINT, "joint", name)?;
            Ok(model.jnt_qposadr()[j] as usize)
        };
        let finger_qpos = [
            qadr("robot0:l_gripper_finger_joint")?,
            qadr("robot0:r_gripper_finger_joint")?,
        ];
        let robot: Vec<usize> = (0..model.ffi().njnt as usize)
            .filter(|&j| {
                model
                    .id_to_name(mjOBJ_JOINT, j)
                    .is_some_and(|n| n.starts_with("robot"))
            })
            .collect();
        let (a, b) = match robot[..] {
            [.., a, b] => (a, b),
            _ => {
                return Err(FetchError::MissingName {
                    kind: "joint",
                    name: "robot*",
                })
            }
        };
        let gripper_qpos = [
            model.jnt_qposadr()[a] as usize,
            model.jnt_qposadr()[b] as usize,
        ];
        let gripper_dof = [
            model.jnt_dofadr()[a] as usize,
            model.jnt_dofadr()[b] as usize,
        ];
        let mocap_body = lookup(model, mjOBJ_BODY, "body", "robot0:mocap")?;
        let mocap = model.body_mocapid()[mocap_body];
        if mocap < 0 {
            return Err(FetchError::MissingName {
                kind: "body",
                name: "robot0:mocap",
            });
        }
        let mocapid = model.body_mocapid();
        let mut welds = Vec::new();
        for i in 0..model.ffi().neq as usize {
            if model.eq_type()[i] != mjtEq::mjEQ_WELD {
                continue;
            }
            let (o1, o2) = (model.eq_obj1id()[i] as usize, model.eq_obj2id()[i] as usize);
            let pair = if mocapid[o1] != -1 {
                (mocapid[o1] as usize, o2)
            } else {
                (mocapid[o2] as usize, o1)
            };
            welds.push(pair);
        }
        let actuators = (0..model.ffi().nu as usize)
            .map(|i| {
                if model.actuator_biastype()[i] == mjtBias::mjBIAS_NONE {
                    None
                } else {
                    Some(model.jnt_qposadr()[model.actuator_trnid()[i][0] as usize] as usize)
                }
            })
            .collect();
        Ok(Ids {
            grip_site,
            object_site,
            object_qpos,
            finger_qpos,
            gripper_qpos,
            gripper_dof,
            mocap: mocap as usize,
            welds,
            actuators,
        })
    }

    /// The registry name (`fetch:reach`, ...).
    pub fn name(&self) -> &'static str {
        self.cfg.id.registry_name()
    }

    /// Seconds per step: `n_substeps · timestep` (0.04).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The goal the current state achieves: the gripper position (reach) or the object position.
    pub fn achieved_goal(&self) -> &[f64] {
        &self.achieved
    }

    /// The episode's goal.
    pub fn desired_goal(&self) -> &[f64] {
        &self.goal
    }

    /// The current `observation` (as in the last [`StepResult::obs`]).
    pub fn observation(&self) -> &[f64] {
        &self.obs
    }

    /// `info["is_success"]` of the current state.
    pub fn is_success(&self) -> bool {
        is_success(&self.achieved, &self.goal)
    }

    /// The `robot0:grip` site position after setup, around which goals are drawn.
    pub fn initial_gripper_xpos(&self) -> [f64; 3] {
        self.initial_gripper_xpos
    }

    /// The object's height after setup (the goal height on the table); 0 for reach.
    pub fn height_offset(&self) -> f64 {
        self.height_offset
    }

    /// The `(time, qpos, qvel)` every reset starts from (before the object is placed).
    pub fn initial_state(&self) -> (f64, &[f64], &[f64]) {
        (self.initial_time, &self.initial_qpos, &self.initial_qvel)
    }

    /// The simulation data (read only).
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// Puts the simulation in a given state, as a reset would leave it: `mj_resetData`, then
    /// `qpos`, `qvel`, the mocap pose (`mocap_pos`, `mocap_quat`: `nmocap` rows of 3 and 4) and
    /// `time`, then `mj_forward`; `goal` becomes the desired goal and a new episode starts.
    /// Returns the observation.
    ///
    /// # Errors
    /// When an array's length does not fit the model; nothing changes then.
    pub fn set_state(
        &mut self,
        qpos: &[f64],
        qvel: &[f64],
        goal: &[f64],
        mocap_pos: &[f64],
        mocap_quat: &[f64],
        time: f64,
    ) -> Result<Vec<f64>, StateError> {
        let m = self.data.model().ffi();
        let nmocap = m.nmocap as usize;
        for (what, got, expected) in [
            ("qpos", qpos.len(), m.nq as usize),
            ("qvel", qvel.len(), m.nv as usize),
            ("goal", goal.len(), GOAL_DIM),
            ("mocap_pos", mocap_pos.len(), 3 * nmocap),
            ("mocap_quat", mocap_quat.len(), 4 * nmocap),
        ] {
            if got != expected {
                return Err(StateError {
                    what,
                    got,
                    expected,
                });
            }
        }
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        for (row, v) in self
            .data
            .mocap_pos_mut()
            .iter_mut()
            .zip(mocap_pos.chunks_exact(3))
        {
            row.copy_from_slice(v);
        }
        for (row, v) in self
            .data
            .mocap_quat_mut()
            .iter_mut()
            .zip(mocap_quat.chunks_exact(4))
        {
            row.copy_from_slice(v);
        }
        self.set_time(time);
        self.data.forward();
        self.goal.copy_from_slice(goal);
        self.steps = 0;
        self.done = false;
        self.observe();
        Ok(self.obs.clone())
    }

    fn set_time(&mut self, time: f64) {
        // SAFETY: a plain scalar field of mjData.
        unsafe { self.data.ffi_mut().time = time };
    }

    /// `MujocoRobotEnv._reset_sim` up to the object placement.
    fn reset_sim_state(&mut self) {
        self.data.reset();
        self.set_time(self.initial_time);
        self.data.qpos_mut().copy_from_slice(&self.initial_qpos);
        self.data.qvel_mut().copy_from_slice(&self.initial_qvel);
    }

    /// `_sample_goal`.
    fn sample_goal(&mut self) -> [f64; 3] {
        let r = self.cfg.target_range;
        let mut goal = self.initial_gripper_xpos;
        for g in &mut goal {
            *g += self.rng.uniform_range(-r, r);
        }
        if self.cfg.has_object {
            for (g, o) in goal.iter_mut().zip(self.cfg.target_offset) {
                *g += o;
            }
            goal[2] = self.height_offset;
            if self.cfg.target_in_the_air && self.rng.uniform() < 0.5 {
                goal[2] += self.rng.uniform_range(0.0, 0.45);
            }
        }
        goal
    }

    /// `jac @ qvel` for one 3 × nv Jacobian.
    fn jac_times_qvel(&self, jac: &[f64]) -> [f64; 3] {
        let qvel = self.data.qvel();
        let mut out = [0.0; 3];
        for (o, row) in out.iter_mut().zip(jac.chunks_exact(qvel.len())) {
            *o = row.iter().zip(qvel).map(|(j, v)| j * v).sum();
        }
        out
    }

    /// `_get_obs`: fills the observation and the achieved goal.
    fn observe(&mut self) {
        let dt = self.dt;
        let grip_pos = self.data.site_xpos()[self.ids.grip_site];
        let (jacp, _) = self.data.jac_site(true, false, self.ids.grip_site);
        let grip_velp = self.jac_times_qvel(&jacp).map(|v| v * dt);
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let gripper_state = self.ids.gripper_qpos.map(|a| qpos[a]);
        let gripper_vel = self.ids.gripper_dof.map(|a| qvel[a] * dt);

        let mut obs = std::mem::take(&mut self.obs);
        obs.clear();
        obs.extend_from_slice(&grip_pos);
        if let Some(site) = self.ids.object_site {
            let object_pos = self.data.site_xpos()[site];
            let object_rot = mat2euler(&self.data.site_xmat()[site]);
            let (jacp, jacr) = self.data.jac_site(true, true, site);
            let mut object_velp = self.jac_times_qvel(&jacp).map(|v| v * dt);
            let object_velr = self.jac_times_qvel(&jacr).map(|v| v * dt);
            let rel: [f64; 3] = std::array::from_fn(|i| object_pos[i] - grip_pos[i]);
            for (v, g) in object_velp.iter_mut().zip(grip_velp) {
                *v -= g;
            }
            obs.extend_from_slice(&object_pos);
            obs.extend_from_slice(&rel);
            obs.extend_from_slice(&gripper_state);
            obs.extend_from_slice(&object_rot);
            obs.extend_from_slice(&object_velp);
            obs.extend_from_slice(&object_velr);
            self.achieved = object_pos;
        } else {
            obs.extend_from_slice(&gripper_state);
            self.achieved = grip_pos;
        }
        obs.extend_from_slice(&grip_velp);
        obs.extend_from_slice(&gripper_vel);
        self.obs = obs;
    }

    /// `_set_action` (`ctrl_set_action` and `mocap_set_action`) of a clipped action.
    fn set_action(&mut self, action: &[f64; ACT_DIM]) {
        let g = if self.cfg.block_gripper {
            0.0
        } else {
            action[3]
        };
        for i in 0..self.ids.actuators.len().min(2) {
            let ctrl = match self.ids.actuators[i] {
                None => g,
                Some(adr) => self.data.qpos()[adr] + g,
            };
            self.data.ctrl_mut()[i] = ctrl;
        }
        // reset_mocap2body_xpos, then add the deltas to every mocap.
        for k in 0..self.ids.welds.len() {
            let (mocap, body) = self.ids.welds[k];
            let pos = self.data.xpos()[body];
            let quat = self.data.xquat()[body];
            self.data.mocap_pos_mut()[mocap] = pos;
            self.data.mocap_quat_mut()[mocap] = quat;
        }
        for p in self.data.mocap_pos_mut() {
            for (x, a) in p.iter_mut().zip(&action[..3]) {
                *x += a * self.mocap_step;
            }
        }
        for q in self.data.mocap_quat_mut() {
            for (x, r) in q.iter_mut().zip(ROT_CTRL) {
                *x += r;
            }
        }
    }
}

impl Env for FetchTask {
    fn as_goal_env(&self) -> Option<&dyn GoalEnv> {
        Some(self)
    }

    fn control_timestep(&self) -> f64 {
        self.dt
    }

    fn joint_states(&self) -> JointReadout {
        let d = &self.data;
        read_joints(d.model(), d.qpos(), d.qvel(), d.qfrc_actuator())
    }

    fn sensors(&self) -> Vec<SensorReadout> {
        read_sensors(self.data.model(), self.data.sensordata())
    }

    fn floating_base(&self) -> Option<BaseReadout> {
        let d = &self.data;
        read_floating_base(d.model(), d.qpos(), d.qvel())
    }

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.rng = Rng::seed_from_u64(seed);
        self.reset_sim_state();
        if let Some(adr) = self.ids.object_qpos {
            let init = [self.initial_gripper_xpos[0], self.initial_gripper_xpos[1]];
            let mut xy = init;
            while ((xy[0] - init[0]).powi(2) + (xy[1] - init[1]).powi(2)).sqrt() < 0.1 {
                let r = self.cfg.obj_range;
                xy = [
                    init[0] + self.rng.uniform_range(-r, r),
                    init[1] + self.rng.uniform_range(-r, r),
                ];
            }
            self.data.qpos_mut()[adr..adr + 2].copy_from_slice(&xy);
        }
        self.data.forward();
        self.goal = self.sample_goal();
        self.steps = 0;
        self.done = false;
        self.observe();
        self.obs.clone()
    }

    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        self.spec.check_action(action)?;
        if self.done {
            return Err(EnvError::NeedsReset);
        }
        let clipped: [f64; ACT_DIM] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.set_action(&clipped);
        for _ in 0..N_SUBSTEPS {
            self.data.step();
        }
        if self.cfg.block_gripper {
            let [l, r] = self.ids.finger_qpos;
            self.data.qpos_mut()[l] = 0.0;
            self.data.qpos_mut()[r] = 0.0;
            self.data.forward();
        }
        self.observe();
        self.steps += 1;
        let truncated = self.steps >= MAX_EPISODE_STEPS;
        self.done = truncated;
        Ok(StepResult {
            obs: self.obs.clone(),
            reward: compute_reward(&self.achieved, &self.goal),
            terminated: false,
            truncated,
        })
    }

    /// qpos, qvel, the desired goal, the mocap pose and the time. Restoring it right after a
    /// reset reproduces the episode exactly; restoring it mid-episode starts from MuJoCo's
    /// reset buffers (no solver warm start), as [`FetchTask::set_state`] does.
    fn snapshot(&self) -> Option<SimState> {
        Some(SimState {
            qpos: self.data.qpos().to_vec(),
            qvel: self.data.qvel().to_vec(),
            goal: Some(self.goal.to_vec()),
            mocap_pos: Some(self.data.mocap_pos().as_flattened().to_vec()),
            mocap_quat: Some(self.data.mocap_quat().as_flattened().to_vec()),
            time: Some(self.data.ffi().time),
        })
    }

    /// [`FetchTask::set_state`]; a missing goal keeps the current one, a missing mocap pose or
    /// time takes what a reset leaves (the model's mocap body pose, the setup's end time).
    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        let m = self.data.model().ffi();
        state.check(m.nq as usize, m.nv as usize)?;
        let nmocap = m.nmocap as usize;
        let model = self.data.model();
        let default_pos: Vec<f64> = (0..nmocap)
            .flat_map(|k| {
                let body = (0..m.nbody as usize)
                    .find(|&b| model.body_mocapid()[b] == k as i32)
                    .unwrap_or(0);
                model.body_pos()[body]
            })
            .collect();
        let default_quat: Vec<f64> = (0..nmocap)
            .flat_map(|k| {
                let body = (0..m.nbody as usize)
                    .find(|&b| model.body_mocapid()[b] == k as i32)
                    .unwrap_or(0);
                model.body_quat()[body]
            })
            .collect();
        let goal = state.goal.clone().unwrap_or_else(|| self.goal.to_vec());
        let mocap_pos = state.mocap_pos.clone().unwrap_or(default_pos);
        let mocap_quat = state.mocap_quat.clone().unwrap_or(default_quat);
        let time = state.time.unwrap_or(self.initial_time);
        self.set_state(
            &state.qpos,
            &state.qvel,
            &goal,
            &mocap_pos,
            &mocap_quat,
            time,
        )
        .map_err(|e| EnvError::State(e.to_string()))
    }
}

impl GoalReward for FetchTask {
    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> f64 {
        compute_reward(achieved, desired)
    }
}

impl GoalEnv for FetchTask {
    fn achieved_goal(&self) -> &[f64] {
        &self.achieved
    }

    fn desired_goal(&self) -> &[f64] {
        &self.goal
    }

    fn goal_rule(&self) -> GoalRule {
        GOAL_RULE
    }

    fn is_success(&self, achieved: &[f64], desired: &[f64]) -> bool {
        is_success(achieved, desired)
    }
}

#[cfg(test)]
mod tests;
