//! A Fetch task's commands as a real Fetch takes them, without I/O (`--interfaces standard`):
//! the gripper's Cartesian motion as a `geometry_msgs/TwistStamped` on MoveIt Servo's input
//! ([`egtqc_tasks::robot_file::SERVO_TOPIC`]) and the fingers as a one-value
//! `std_msgs/Float64MultiArray` on a forward command controller
//! (`/gripper_controller/commands`). [`CartesianCommand`] turns the two back into the task's
//! 4-d action, which the [`Bridge`](crate::bridge::Bridge) then takes like any command
//! (clipped to [−1, 1] and counted, watchdog).
//!
//! **Units.** The twist's linear velocity is m/s in the world's axes; one unit of action moves
//! the gripper's mocap target `MOCAP_STEP` (0.05 m) per control period, so the action is
//! `v · period / 0.05` ([`egtqc_tasks::robot_file::fetch_speed_per_action`], 1.25 m/s per unit
//! at Fetch's 0.04 s). A shifted `actuator_gain` scales what the task does with it, as it
//! would a real arm's response. The task holds the gripper's orientation fixed, so the
//! angular part is not used, and the frame is taken as the world (Servo's command frame in
//! the robot file `egtqc robot-config` writes); the finger value is the action's unit.
//!
//! **Pacing.** One step's command is two messages on two topics, and DDS orders messages per
//! topic only. A command is complete when both parts have arrived since the last one was
//! handed on, or when one part has waited [`PAIR_WINDOW`] for the other (a controller that
//! drives only the arm, or only the fingers): then the other part keeps its latest value
//! (zero before any). A part that arrives again before the pair is complete replaces its
//! earlier value. So in lockstep the bridge steps once per pair, with the two values the
//! policy sent together, and never waits more than the window for a part that does not come.
//!
//! **Bad input.** A twist with a value that is not finite, or a finger command of another
//! length than one or not finite, is refused with the [`CommandError`] the bridge counts (as
//! on the DeepMind Control path), and the held values stay.

use std::time::{Duration, Instant};

use egtqc_msgs::robot::TwistStamped;

use crate::bridge::CommandError;

/// How long one part of a command waits for the other before it is used alone: longer than a
/// controller needs between its two back-to-back messages on a loaded host, short next to
/// Fetch's 40 ms control period.
pub const PAIR_WINDOW: Duration = Duration::from_millis(10);

/// Which parts of the next command arrived, and when the first of them did.
#[derive(Clone, Copy, Debug)]
struct Pending {
    since: Instant,
    twist: bool,
    gripper: bool,
}

/// The latest arm and finger commands, paired into actions (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct CartesianCommand {
    /// Linear velocity of the last twist taken, m/s.
    linear: [f64; 3],
    /// The last finger command.
    gripper: f64,
    pending: Option<Pending>,
}

impl CartesianCommand {
    /// No command yet: zero velocity, zero finger command.
    pub fn new() -> Self {
        Self::default()
    }

    fn arrived(&mut self, now: Instant) -> &mut Pending {
        self.pending.get_or_insert(Pending {
            since: now,
            twist: false,
            gripper: false,
        })
    }

    /// A twist received at `now`.
    ///
    /// # Errors
    /// [`CommandError::NonFinite`] (index 0–5: linear x, y, z, angular x, y, z) when a value
    /// is NaN or infinite; the held twist stays.
    pub fn on_twist(&mut self, msg: &TwistStamped, now: Instant) -> Result<(), CommandError> {
        let (l, a) = (&msg.twist.linear, &msg.twist.angular);
        let values = [l.x, l.y, l.z, a.x, a.y, a.z];
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(CommandError::NonFinite { index, value });
        }
        self.linear = [l.x, l.y, l.z];
        self.arrived(now).twist = true;
        Ok(())
    }

    /// A finger command received at `now` (`task` names the task in errors).
    ///
    /// # Errors
    /// [`CommandError::Length`] for other than one value, [`CommandError::NonFinite`] for a
    /// value that is not finite; the held command stays.
    pub fn on_gripper(
        &mut self,
        data: &[f64],
        task: &str,
        now: Instant,
    ) -> Result<(), CommandError> {
        let &[value] = data else {
            return Err(CommandError::Length {
                task: task.to_string(),
                got: data.len(),
                expected: 1,
            });
        };
        if !value.is_finite() {
            return Err(CommandError::NonFinite { index: 0, value });
        }
        self.gripper = value;
        self.arrived(now).gripper = true;
        Ok(())
    }

    /// Whether a part arrived that is not yet handed on.
    pub fn is_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// The task's action once the command is complete at `now` (both parts, or one part
    /// [`PAIR_WINDOW`] old), for a gripper that moves `speed_per_action` m/s per unit of
    /// action; `None` while it waits or when nothing arrived.
    pub fn ready(&mut self, now: Instant, speed_per_action: f64) -> Option<[f64; 4]> {
        let p = self.pending?;
        let complete = p.twist && p.gripper;
        if !complete && now.saturating_duration_since(p.since) < PAIR_WINDOW {
            return None;
        }
        self.pending = None;
        let [x, y, z] = self.linear.map(|v| v / speed_per_action);
        Some([x, y, z, self.gripper])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_msgs::robot::Twist;
    use egtqc_msgs::scene::Vector3;
    use egtqc_msgs::Header;

    fn twist(x: f64, y: f64, z: f64) -> TwistStamped {
        TwistStamped {
            header: Header::default(),
            twist: Twist {
                linear: Vector3::new(x, y, z),
                angular: Vector3::new(0.0, 0.0, 0.0),
            },
        }
    }

    const SPEED: f64 = 1.25;

    #[test]
    fn a_twist_and_a_finger_command_make_one_action() {
        let mut c = CartesianCommand::new();
        let t0 = Instant::now();
        assert_eq!(c.ready(t0, SPEED), None, "nothing arrived");
        c.on_twist(&twist(1.25, -0.625, 0.0), t0).unwrap();
        assert_eq!(
            c.ready(t0, SPEED),
            None,
            "the fingers are still on their way"
        );
        c.on_gripper(&[0.3], "fetch:push", t0).unwrap();
        assert_eq!(c.ready(t0, SPEED), Some([1.0, -0.5, 0.0, 0.3]));
        assert!(!c.is_pending());
        assert_eq!(c.ready(t0, SPEED), None, "handed on once");
    }

    #[test]
    fn a_part_alone_is_used_after_the_window_with_the_others_latest_value() {
        let mut c = CartesianCommand::new();
        let t0 = Instant::now();
        c.on_gripper(&[-1.0], "fetch:pick-and-place", t0).unwrap();
        c.on_twist(&twist(0.0, 0.0, 0.5), t0).unwrap();
        assert!(c.ready(t0, SPEED).is_some());
        // Only twists from now on: each waits the window, then goes with the fingers' -1.
        c.on_twist(&twist(0.125, 0.0, 0.0), t0).unwrap();
        c.on_twist(&twist(0.25, 0.0, 0.0), t0 + Duration::from_millis(3))
            .unwrap();
        assert_eq!(c.ready(t0 + Duration::from_millis(9), SPEED), None);
        assert_eq!(
            c.ready(t0 + PAIR_WINDOW, SPEED),
            Some([0.2, 0.0, 0.0, -1.0]),
            "the newest twist, the held finger command"
        );
    }

    #[test]
    fn bad_parts_are_refused_and_the_held_values_stay() {
        let mut c = CartesianCommand::new();
        let t0 = Instant::now();
        c.on_twist(&twist(0.5, 0.0, 0.0), t0).unwrap();
        c.on_gripper(&[0.2], "fetch:push", t0).unwrap();
        c.ready(t0, SPEED).unwrap();
        let mut bad = twist(0.0, 0.0, 0.0);
        bad.twist.angular.z = f64::NAN;
        assert!(matches!(
            c.on_twist(&bad, t0),
            Err(CommandError::NonFinite { index: 5, .. })
        ));
        assert!(matches!(
            c.on_gripper(&[0.1, 0.2], "fetch:push", t0),
            Err(CommandError::Length {
                got: 2,
                expected: 1,
                ..
            })
        ));
        assert!(matches!(
            c.on_gripper(&[f64::INFINITY], "fetch:push", t0),
            Err(CommandError::NonFinite { index: 0, .. })
        ));
        assert!(!c.is_pending(), "refused parts start no command");
        c.on_twist(&twist(0.0, 1.25, 0.0), t0).unwrap();
        let action = c.ready(t0 + PAIR_WINDOW, SPEED).unwrap();
        assert_eq!(action, [0.0, 1.0, 0.0, 0.2]);
    }
}
