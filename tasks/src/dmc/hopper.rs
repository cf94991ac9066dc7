//! dm_control's `suite/hopper.py`: `hopper-stand` and `hopper-hop`.
//!
//! Observation (15): `position` = `qpos[1:]` (6, all but the horizontal root position),
//! `velocity` = `qvel` (7), `touch` = `log1p` of the `touch_toe` and `touch_heel` sensors (2).
//!
//! Reward: `standing = tolerance(height, (0.6, 2))` (an indicator), height = torso minus foot
//! centre-of-mass `z`; stand: `standing · (mean(tolerance(ctrl, margin=1, value_at_margin=0,
//! quadratic)) + 4) / 5`; hop: `standing · tolerance(speed, (2, ∞), margin=1,
//! value_at_margin=0.5, linear)` with speed the torso subtree's linear velocity `x`.

use super::tolerance::{tolerance, Sigmoid, DEFAULT_VALUE_AT_MARGIN};
use super::{Physics, Task};
use egtqc_core::rng::Rng;

/// Torso height over the foot above which the stand reward is 1.
pub const STAND_HEIGHT: f64 = 0.6;
/// Hopping speed above which the hop reward is 1.
pub const HOP_SPEED: f64 = 2.0;

/// The hopper task (`hopping`: hop forwards, else balance upright).
#[derive(Debug)]
pub struct Hopper {
    hopping: bool,
    ids: Option<Ids>,
}

#[derive(Clone, Copy, Debug)]
struct Ids {
    torso: usize,
    foot: usize,
    subtreelinvel: usize,
    touch_toe: usize,
    touch_heel: usize,
}

impl Hopper {
    /// A hopper task.
    pub fn new(hopping: bool) -> Self {
        Self { hopping, ids: None }
    }

    fn ids(&self, physics: &Physics) -> Ids {
        self.ids.unwrap_or_else(|| Ids {
            torso: physics.body_id("torso"),
            foot: physics.body_id("foot"),
            subtreelinvel: physics.sensor_adr("torso_subtreelinvel"),
            touch_toe: physics.sensor_adr("touch_toe"),
            touch_heel: physics.sensor_adr("touch_heel"),
        })
    }

    /// Height of the torso over the foot (centres of mass).
    pub fn height(&self, physics: &Physics) -> f64 {
        let ids = self.ids(physics);
        let xipos = physics.data().xipos();
        xipos[ids.torso][2] - xipos[ids.foot][2]
    }

    /// Horizontal speed of the torso subtree's centre of mass.
    pub fn speed(&self, physics: &Physics) -> f64 {
        physics.data().sensordata()[self.ids(physics).subtreelinvel]
    }
}

impl Task for Hopper {
    fn model_path(&self) -> &'static str {
        "dm_control/suite/hopper.xml"
    }

    fn control_timestep(&self) -> f64 {
        0.02
    }

    fn time_limit(&self) -> f64 {
        20.0
    }

    fn bind(&mut self, physics: &Physics) {
        self.ids = Some(self.ids(physics));
    }

    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut Rng) {
        physics.randomize_limited_and_rotational_joints(rng);
    }

    fn observation(&self, physics: &Physics, out: &mut Vec<f64>) {
        let ids = self.ids(physics);
        let data = physics.data();
        out.extend_from_slice(&data.qpos()[1..]);
        out.extend_from_slice(data.qvel());
        let s = data.sensordata();
        out.push(s[ids.touch_toe].ln_1p());
        out.push(s[ids.touch_heel].ln_1p());
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let standing = tolerance(
            self.height(physics),
            (STAND_HEIGHT, 2.0),
            0.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        if self.hopping {
            let hopping = tolerance(
                self.speed(physics),
                (HOP_SPEED, f64::INFINITY),
                HOP_SPEED / 2.0,
                Sigmoid::Linear,
                0.5,
            );
            standing * hopping
        } else {
            let ctrl = physics.data().ctrl();
            let sum: f64 = ctrl
                .iter()
                .map(|&u| tolerance(u, (0.0, 0.0), 1.0, Sigmoid::Quadratic, 0.0))
                .sum();
            let small_control = sum / ctrl.len() as f64;
            standing * ((small_control + 4.0) / 5.0)
        }
    }
}
