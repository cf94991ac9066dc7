//! dm_control's `suite/humanoid.py`: `humanoid-stand`, `humanoid-walk` and `humanoid-run`
//! (the egocentric-feature observation, `pure_state=False`).
//!
//! Observation (67): `joint_angles` = `qpos[7:]` (21, all but the free root joint),
//! `head_height` = head `z` (1), `extremities` = the positions of the left hand, left foot,
//! right hand and right foot relative to the torso, in the torso's frame (`(xpos − torso
//! xpos) · torso xmat`, 12), `torso_vertical` = the torso `xmat`'s `zx`, `zy`, `zz` (3),
//! `com_velocity` = the `torso_subtreelinvel` sensor (3), `velocity` = `qvel` (27).
//!
//! Reward: `small_control · standing · upright · move` with `standing = tolerance(head
//! height, (1.4, ∞), margin=0.35)`, `upright = tolerance(torso zz, (0.9, ∞), margin=1.9,
//! value_at_margin=0, linear)`, `small_control = (4 + mean(tolerance(ctrl, margin=1,
//! value_at_margin=0, quadratic))) / 5`; stand: `move = mean(tolerance(com velocity x and y,
//! margin=2))`; walk and run (speed `v`): `move = (5 · tolerance(‖com velocity xy‖, (v, ∞),
//! margin=v, value_at_margin=0, linear) + 1) / 6`.
//!
//! `initialize_episode` draws [`Physics::randomize_limited_and_rotational_joints`] and runs
//! `mj_forward` without actuation (`Physics.after_reset`) until the pose has no contacts.

use super::tolerance::{tolerance, Sigmoid, DEFAULT_VALUE_AT_MARGIN};
use super::{Physics, Task};
use egtqc_core::rng::Rng;

/// Head height above which the stand reward is 1.
pub const STAND_HEIGHT: f64 = 1.4;
/// `humanoid-walk`'s target speed.
pub const WALK_SPEED: f64 = 1.0;
/// `humanoid-run`'s target speed.
pub const RUN_SPEED: f64 = 10.0;

/// The humanoid (`move_speed` 0: stand still).
#[derive(Debug)]
pub struct Humanoid {
    move_speed: f64,
    ids: Option<Ids>,
}

#[derive(Clone, Copy, Debug)]
struct Ids {
    torso: usize,
    head: usize,
    /// Left hand, left foot, right hand, right foot (dm_control's order).
    extremities: [usize; 4],
    subtreelinvel: usize,
}

impl Humanoid {
    /// A humanoid task.
    pub fn new(move_speed: f64) -> Self {
        Self {
            move_speed,
            ids: None,
        }
    }

    fn ids(&self, physics: &Physics) -> Ids {
        self.ids.unwrap_or_else(|| Ids {
            torso: physics.body_id("torso"),
            head: physics.body_id("head"),
            extremities: [
                physics.body_id("left_hand"),
                physics.body_id("left_foot"),
                physics.body_id("right_hand"),
                physics.body_id("right_foot"),
            ],
            subtreelinvel: physics.sensor_adr("torso_subtreelinvel"),
        })
    }

    /// Torso `xmat` `zz`: the projection of its z axis on the world's.
    pub fn torso_upright(&self, physics: &Physics) -> f64 {
        physics.data().xmat()[self.ids(physics).torso][8]
    }

    /// Head `z`.
    pub fn head_height(&self, physics: &Physics) -> f64 {
        physics.data().xpos()[self.ids(physics).head][2]
    }

    /// Velocity of the torso subtree's centre of mass.
    pub fn center_of_mass_velocity(&self, physics: &Physics) -> [f64; 3] {
        let adr = self.ids(physics).subtreelinvel;
        let s = physics.data().sensordata();
        [s[adr], s[adr + 1], s[adr + 2]]
    }
}

impl Task for Humanoid {
    fn model_path(&self) -> &'static str {
        "dm_control/suite/humanoid.xml"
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
        // Find a collision-free random initial configuration.
        loop {
            physics.randomize_limited_and_rotational_joints(rng);
            physics.forward_without_actuation();
            if physics.data().ncon() == 0 {
                break;
            }
        }
    }

    fn observation(&self, physics: &Physics, out: &mut Vec<f64>) {
        let ids = self.ids(physics);
        let data = physics.data();
        out.extend_from_slice(&data.qpos()[7..]);
        out.push(self.head_height(physics));
        let frame = &data.xmat()[ids.torso];
        let origin = data.xpos()[ids.torso];
        for &body in &ids.extremities {
            let p = data.xpos()[body];
            let v = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
            for j in 0..3 {
                out.push(v[0] * frame[j] + v[1] * frame[3 + j] + v[2] * frame[6 + j]);
            }
        }
        out.extend_from_slice(&frame[6..9]);
        out.extend_from_slice(&self.center_of_mass_velocity(physics));
        out.extend_from_slice(data.qvel());
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let standing = tolerance(
            self.head_height(physics),
            (STAND_HEIGHT, f64::INFINITY),
            STAND_HEIGHT / 4.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let upright = tolerance(
            self.torso_upright(physics),
            (0.9, f64::INFINITY),
            1.9,
            Sigmoid::Linear,
            0.0,
        );
        let stand_reward = standing * upright;
        let ctrl = physics.data().ctrl();
        let sum: f64 = ctrl
            .iter()
            .map(|&u| tolerance(u, (0.0, 0.0), 1.0, Sigmoid::Quadratic, 0.0))
            .sum();
        let small_control = (4.0 + sum / ctrl.len() as f64) / 5.0;
        let [vx, vy, _] = self.center_of_mass_velocity(physics);
        if self.move_speed == 0.0 {
            let dont_move = [vx, vy]
                .iter()
                .map(|&v| {
                    tolerance(
                        v,
                        (0.0, 0.0),
                        2.0,
                        Sigmoid::Gaussian,
                        DEFAULT_VALUE_AT_MARGIN,
                    )
                })
                .sum::<f64>()
                / 2.0;
            small_control * stand_reward * dont_move
        } else {
            // np.linalg.norm.
            let speed = (vx * vx + vy * vy).sqrt();
            let mv = tolerance(
                speed,
                (self.move_speed, f64::INFINITY),
                self.move_speed,
                Sigmoid::Linear,
                0.0,
            );
            let mv = (5.0 * mv + 1.0) / 6.0;
            small_control * stand_reward * mv
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::DmcTask;
    use egtqc_core::env::Env;

    #[test]
    fn resets_are_collision_free_and_seeded() {
        let mut t = DmcTask::new("humanoid-stand").unwrap_or_else(|e| panic!("{e}"));
        let a = t.reset(11);
        assert_eq!(a, t.reset(11));
        assert_ne!(a, t.reset(12));
        for seed in 0..10 {
            t.reset(seed);
            let data = t.physics().data();
            assert_eq!(data.ncon(), 0, "seed {seed}");
            // The root position stays at the model's, only its orientation is drawn.
            assert_eq!(&data.qpos()[..3], &[0.0, 0.0, 1.5]);
            let m = t.physics().model();
            for j in 1..m.ffi().njnt as usize {
                let q = data.qpos()[m.jnt_qposadr()[j] as usize];
                let r = m.jnt_range()[j];
                assert!(m.jnt_limited()[j] && r[0] <= q && q <= r[1]);
            }
        }
    }
}
