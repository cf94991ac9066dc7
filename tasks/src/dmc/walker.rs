//! dm_control's `suite/walker.py`: `walker-stand`, `walker-walk` and `walker-run`.
//!
//! Observation (24): `orientations` = the `xx` and `xz` entries of every body's `xmat` but
//! the world's (14), `height` = torso `z` (1), `velocity` = `qvel` (9).
//!
//! Reward: `stand = (3 · tolerance(height, (1.2, ∞), margin=0.6) + (1 + torso zz) / 2) / 4`;
//! with a move speed `v > 0`: `stand · (5 · tolerance(x velocity of the torso subtree, (v, ∞),
//! margin=v/2, value_at_margin=0.5, linear) + 1) / 6`.

use super::tolerance::{tolerance, Sigmoid, DEFAULT_VALUE_AT_MARGIN};
use super::{Physics, Task};
use egtqc_core::rng::Rng;

/// Torso height above which the stand reward is 1.
pub const STAND_HEIGHT: f64 = 1.2;
/// `walker-walk`'s target speed.
pub const WALK_SPEED: f64 = 1.0;
/// `walker-run`'s target speed.
pub const RUN_SPEED: f64 = 8.0;

/// The planar walker (`move_speed` 0: stand).
#[derive(Debug)]
pub struct PlanarWalker {
    move_speed: f64,
    ids: Option<(usize, usize)>,
}

impl PlanarWalker {
    /// A walker task.
    pub fn new(move_speed: f64) -> Self {
        Self {
            move_speed,
            ids: None,
        }
    }

    /// (torso body id, address of the torso subtree linear velocity sensor).
    fn ids(&self, physics: &Physics) -> (usize, usize) {
        self.ids.unwrap_or_else(|| {
            (
                physics.body_id("torso"),
                physics.sensor_adr("torso_subtreelinvel"),
            )
        })
    }

    /// Torso `xmat` `zz`: the projection of its z axis on the world's.
    pub fn torso_upright(&self, physics: &Physics) -> f64 {
        physics.data().xmat()[self.ids(physics).0][8]
    }

    /// Torso `z`.
    pub fn torso_height(&self, physics: &Physics) -> f64 {
        physics.data().xpos()[self.ids(physics).0][2]
    }

    /// Horizontal velocity of the torso subtree's centre of mass.
    pub fn horizontal_velocity(&self, physics: &Physics) -> f64 {
        physics.data().sensordata()[self.ids(physics).1]
    }
}

impl Task for PlanarWalker {
    fn model_path(&self) -> &'static str {
        "dm_control/suite/walker.xml"
    }

    fn control_timestep(&self) -> f64 {
        0.025
    }

    fn time_limit(&self) -> f64 {
        25.0
    }

    fn bind(&mut self, physics: &Physics) {
        self.ids = Some(self.ids(physics));
    }

    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut Rng) {
        physics.randomize_limited_and_rotational_joints(rng);
    }

    fn observation(&self, physics: &Physics, out: &mut Vec<f64>) {
        let data = physics.data();
        for m in &data.xmat()[1..] {
            out.push(m[0]);
            out.push(m[2]);
        }
        out.push(self.torso_height(physics));
        out.extend_from_slice(data.qvel());
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let standing = tolerance(
            self.torso_height(physics),
            (STAND_HEIGHT, f64::INFINITY),
            STAND_HEIGHT / 2.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let upright = (1.0 + self.torso_upright(physics)) / 2.0;
        let stand_reward = (3.0 * standing + upright) / 4.0;
        if self.move_speed == 0.0 {
            stand_reward
        } else {
            let move_reward = tolerance(
                self.horizontal_velocity(physics),
                (self.move_speed, f64::INFINITY),
                self.move_speed / 2.0,
                Sigmoid::Linear,
                0.5,
            );
            stand_reward * (5.0 * move_reward + 1.0) / 6.0
        }
    }
}
