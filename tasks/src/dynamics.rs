//! Dynamics shifts applied to the tasks: [`crate::make_shifted`] builds a task whose physics
//! or signals differ from the original's as a [`Dynamics`] says (`sim_bridge --dynamics`),
//! with the pieces defined here.
//!
//! The shift has two halves, applied in two places:
//!
//! - **The model** (`mass`, `friction`, `actuator_gain`), by [`ModelShift::apply`] on the
//!   loaded `mjModel` before any `mjData` is made from it, so the task (Fetch's 200 setup
//!   steps included) only ever runs the shifted physics. `mass` scales every body's mass and
//!   its rotational inertia (the same shapes in a denser material), `friction` every geom's
//!   (and explicit contact pair's) friction coefficients, and `actuator_gain` what a command
//!   does: for the DeepMind Control tasks the actuators' `gear` (all of them are `<motor>`s,
//!   whose joint torque is `gear · ctrl`, so this scales the torque of every command); for
//!   Fetch, whose arm follows a mocap target, the Cartesian step per unit action
//!   ([`crate::fetch::MOCAP_STEP`], Gymnasium-Robotics' `0.05`), leaving the gripper's
//!   position targets alone. Then `mj_setConst` recomputes the model's derived constants
//!   (subtree masses, inverse weights, `actuator_acc0`, ...), as compiling the scaled model
//!   would.
//! - **The signals** (`action_delay`, `obs_noise`), by the [`ShiftedEnv`] wrapper around any
//!   [`Env`] (Pendulum too; a [`Wrapped`] task behind the [`SignalShift`] layer). They sit on
//!   the task's side of the interface, like a robot's actuation latency and sensor noise: the
//!   caller (sim_bridge) still reports the command it passed in as the step's applied action,
//!   and the learner is not told that it takes effect later or that what it sees is noisy.
//!   Rewards, goals and joint states stay exact.
//!
//! [`Dynamics::default`] is never applied: [`crate::make_shifted`] returns the plain
//! [`crate::make`] task for it, and the tasks' own constructors take the unshifted path.
//!
//! This module knows no task: the registry ([`crate::make_shifted`]) picks the task and
//! the DMC and Fetch modules apply [`ModelShift`] to their models, so they depend on it and
//! not it on them.

use std::collections::VecDeque;

use mujoco_rs::prelude::MjData;
use thiserror::Error;

use crate::mujoco::MjModel;
use crate::wrapper::{Layer, Wrapped};
use egtqc_core::env::{Env, EnvError, EnvSpec, SimState, StepResult};
use egtqc_core::rng::Rng;

pub use egtqc_core::env::dynamics::{Dynamics, DynamicsError};

/// Why a shifted task could not be built ([`crate::make_shifted`]).
#[derive(Debug, Error)]
pub enum ShiftError {
    /// The task itself: an unknown name, or a model that does not load.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A value out of range (fields set directly rather than parsed).
    #[error(transparent)]
    Invalid(#[from] DynamicsError),
    /// A model shift asked of a task without a MuJoCo model.
    #[error(
        "task {task} has no MuJoCo model, so `{key}` cannot shift it (only action_delay and \
         obs_noise apply to it)"
    )]
    Unsupported {
        /// Task name.
        task: String,
        /// The first model key that was given.
        key: &'static str,
    },
}

/// The scale factors [`ModelShift::apply`] multiplies into a loaded model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelShift {
    /// Every body's mass and diagonal inertia.
    pub mass: f64,
    /// Every geom's and contact pair's friction coefficients.
    pub friction: f64,
    /// Every actuator's `gear` (the DeepMind Control tasks' `actuator_gain`).
    pub actuator_gear: f64,
}

impl ModelShift {
    /// The model part of `dynamics` for a DeepMind Control task (`actuator_gain` scales the
    /// motors' gear).
    pub fn dmc(dynamics: &Dynamics) -> Self {
        Self {
            mass: dynamics.mass,
            friction: dynamics.friction,
            actuator_gear: dynamics.actuator_gain,
        }
    }

    /// The model part of `dynamics` for a Fetch task: `actuator_gain` is not a model change
    /// there (it scales the mocap step), so the gear stays.
    pub fn fetch(dynamics: &Dynamics) -> Self {
        Self {
            mass: dynamics.mass,
            friction: dynamics.friction,
            actuator_gear: 1.0,
        }
    }

    /// Whether every factor is 1.
    pub fn is_identity(&self) -> bool {
        self.mass == 1.0 && self.friction == 1.0 && self.actuator_gear == 1.0
    }

    /// Scales the model's fields, then recomputes its derived constants (`mj_setConst`) when
    /// masses or gears changed. Does nothing for the identity.
    pub fn apply(&self, model: &mut MjModel) {
        if self.is_identity() {
            return;
        }
        if self.mass != 1.0 {
            for m in model.body_mass_mut() {
                *m *= self.mass;
            }
            for inertia in model.body_inertia_mut() {
                for i in inertia {
                    *i *= self.mass;
                }
            }
        }
        if self.friction != 1.0 {
            for f in model.geom_friction_mut().iter_mut().flatten() {
                *f *= self.friction;
            }
            for f in model.pair_friction_mut().iter_mut().flatten() {
                *f *= self.friction;
            }
        }
        if self.actuator_gear != 1.0 {
            for g in model.actuator_gear_mut().iter_mut().flatten() {
                *g *= self.actuator_gear;
            }
        }
        if self.mass != 1.0 || self.actuator_gear != 1.0 {
            // A scratch mjData: mj_setConst needs one, and the task makes its own afterwards.
            MjData::new(&mut *model).set_const();
        }
    }
}

/// Stream constant mixed into an episode's seed for the observation noise, so the noise is
/// independent of the draws the task makes from the same seed for its initial state.
const NOISE_STREAM: u64 = 0x6f62_735f_6e6f_6973; // "obs_nois"

/// An [`Env`] whose commands take effect `action_delay` control steps late and whose
/// observations carry Gaussian noise of standard deviation `obs_noise` (the signal half of a
/// [`Dynamics`]; its model half is ignored here, see [`crate::make_shifted`]): the task
/// behind a [`SignalShift`], which says how.
pub type ShiftedEnv = Wrapped<SignalShift>;

/// The [`Layer`] of a [`ShiftedEnv`]:
///
/// - **Delay**: a queue of `action_delay` pending commands, filled at every episode start
///   with the neutral command (zeros, clamped into the bounds); each step applies the oldest
///   and queues the new one, so with a delay of 2 the first two steps of an episode apply
///   zeros and the third applies the first command. Commands still queued when an episode
///   ends are dropped. A command is checked (size, finiteness) when it is given; a step that
///   fails leaves the queue as it was.
/// - **Noise**: every value of every observation (after a reset, a restore or a step) gets
///   `obs_noise · N(0, 1)` added, drawn from a generator reseeded at each reset from the
///   episode's seed: the same seeds give the same noise. Goals, rewards, joint states and the
///   snapshot (which holds no queued commands) are the task's own.
pub struct SignalShift {
    delay: usize,
    noise: f64,
    neutral: Vec<f64>,
    pending: VecDeque<Vec<f64>>,
    rng: Rng,
}

impl std::fmt::Debug for ShiftedEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShiftedEnv")
            .field("task", &self.inner().spec().name)
            .field("action_delay", &self.layer().delay)
            .field("obs_noise", &self.layer().noise)
            .finish_non_exhaustive()
    }
}

impl ShiftedEnv {
    /// Wraps `inner` with the `action_delay` and `obs_noise` of `dynamics`.
    pub fn new(inner: Box<dyn Env>, dynamics: &Dynamics) -> Self {
        let layer = SignalShift::new(inner.spec(), dynamics);
        Self::around(inner, layer)
    }

    /// The commands waiting to take effect, oldest first.
    pub fn pending(&self) -> impl Iterator<Item = &[f64]> {
        self.layer().pending.iter().map(Vec::as_slice)
    }
}

impl SignalShift {
    /// The signal half of `dynamics` for a task of `spec`, its queue filled as at an episode
    /// start.
    fn new(spec: &EnvSpec, dynamics: &Dynamics) -> Self {
        let neutral = spec
            .action_low
            .iter()
            .zip(&spec.action_high)
            .map(|(&lo, &hi)| 0.0f64.clamp(lo, hi))
            .collect();
        let mut shift = Self {
            delay: dynamics.action_delay as usize,
            noise: dynamics.obs_noise,
            neutral,
            pending: VecDeque::new(),
            rng: Rng::seed_from_u64(NOISE_STREAM),
        };
        shift.refill();
        shift
    }

    fn refill(&mut self) {
        self.pending.clear();
        self.pending
            .extend(std::iter::repeat_n(self.neutral.clone(), self.delay));
    }

    fn add_noise(&mut self, obs: &mut [f64]) {
        if self.noise > 0.0 {
            for x in obs {
                *x += self.noise * self.rng.normal();
            }
        }
    }
}

/// Everything reachable through a shared reference (goals, rewards, joint states, the
/// snapshot) is the wrapped task's own, exact: the noise is on the observations only.
impl Layer for SignalShift {
    fn reset(&mut self, inner: &mut dyn Env, seed: u64) -> Vec<f64> {
        let mut obs = inner.reset(seed);
        self.rng = Rng::seed_from_u64(seed ^ NOISE_STREAM);
        self.refill();
        self.add_noise(&mut obs);
        obs
    }

    fn step(&mut self, inner: &mut dyn Env, action: &[f64]) -> Result<StepResult, EnvError> {
        inner.spec().check_action(action)?;
        let mut result = match self.pending.front() {
            None => inner.step(action)?,
            Some(oldest) => {
                let result = inner.step(oldest)?;
                self.pending.pop_front();
                self.pending.push_back(action.to_vec());
                result
            }
        };
        self.add_noise(&mut result.obs);
        Ok(result)
    }

    /// Restores the task, starts the delay queue afresh and adds noise to the observation
    /// (from the generator as it stands: a restore does not reseed it).
    fn restore(&mut self, inner: &mut dyn Env, state: &SimState) -> Result<Vec<f64>, EnvError> {
        let mut obs = inner.restore(state)?;
        self.refill();
        self.add_noise(&mut obs);
        Ok(obs)
    }
}
