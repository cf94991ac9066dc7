//! The simulated robot: holds the latest valid command, steps the task, and turns its state
//! into `Observation`, `JointState` and `Clock` messages.
//!
//! Commands are in the task's own action units, like a ros2_control forward command
//! controller's. A command of the wrong length or with a non-finite entry is refused (and
//! counted) and the previous one is kept; one outside the bounds is clipped (and counted).
//! When no valid command arrived for longer than the watchdog timeout, the bridge applies
//! zeros: the neutral action of every task here (no torque, no end-effector motion).

use std::time::{Duration, Instant};

use egtqc_core::env::{Env, EnvError};
use egtqc_msgs::{Clock, Header, JointState, Observation, Time};
use thiserror::Error;

/// Why a command was refused.
#[derive(Debug, Error, PartialEq)]
pub enum CommandError {
    /// The command has the wrong number of values.
    #[error("command has {got} values, task {task} takes {expected}")]
    Length {
        /// Task name.
        task: String,
        /// Given.
        got: usize,
        /// The task's action size.
        expected: usize,
    },
    /// NaN or infinite value.
    #[error("command value {index} is not finite ({value})")]
    NonFinite {
        /// Position of the value.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// What happened so far, for `/diagnostics`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Control steps taken.
    pub steps: u64,
    /// Episodes started after the first.
    pub episodes: u64,
    /// Valid commands taken.
    pub commands_accepted: u64,
    /// Commands of the wrong length.
    pub commands_wrong_length: u64,
    /// Commands with NaN or infinite values.
    pub commands_non_finite: u64,
    /// Accepted commands that were clipped to the action bounds.
    pub commands_clipped: u64,
    /// Steps that applied the zero command because the last valid one was too old.
    pub watchdog_steps: u64,
    /// Messages on the command topic that did not even deserialise.
    pub malformed: u64,
    /// Commands taken while the bridge held an episode's end (`episode_end:=hold`): kept as
    /// the held command, not stepped with.
    pub held_commands: u64,
}

/// What a bridge that holds at an episode's end (`episode_end:=hold`) waits for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Waiting {
    /// Stepping as usual.
    No,
    /// The episode ended: its last state stands until `~/reset`.
    Reset,
    /// Reset: the new episode's first state stands until a command arrives.
    Command,
}

/// The simulator state machine.
pub struct Bridge {
    env: Box<dyn Env>,
    seed: u64,
    /// Observation of the current state (returned by the last reset or step).
    obs: Vec<f64>,
    episode: u32,
    step: u32,
    sim_time: f64,
    command: Vec<f64>,
    command_at: Option<Instant>,
    fresh_command: bool,
    frame_id: String,
    counters: Counters,
    /// Hold at an episode's end instead of resetting (`episode_end:=hold`).
    hold: bool,
    waiting: Waiting,
}

impl Bridge {
    /// Resets `env` with `seed` (episode k uses `seed + k`).
    pub fn new(mut env: Box<dyn Env>, seed: u64) -> Self {
        let obs = env.reset(seed);
        let act_dim = env.spec().act_dim();
        Self {
            env,
            seed,
            obs,
            episode: 0,
            step: 0,
            sim_time: 0.0,
            command: vec![0.0; act_dim],
            command_at: None,
            fresh_command: false,
            frame_id: "world".into(),
            counters: Counters::default(),
            hold: false,
            waiting: Waiting::No,
        }
    }

    /// Holds at every episode's end until [`Bridge::reset`] instead of resetting at once
    /// (`episode_end:=hold`); `false` is the default behaviour.
    pub fn set_hold(&mut self, hold: bool) {
        self.hold = hold;
        if !hold {
            self.waiting = Waiting::No;
        }
    }

    /// What the bridge waits for before it steps again (always [`Waiting::No`] unless it
    /// holds at episodes' ends).
    pub fn waiting(&self) -> Waiting {
        self.waiting
    }

    /// The task.
    pub fn env(&self) -> &dyn Env {
        self.env.as_ref()
    }

    /// Counters for diagnostics.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Counts a message that could not be decoded.
    pub fn count_malformed(&mut self) {
        self.counters.malformed += 1;
    }

    /// Counts a command refused before it came here (a part of a Fetch command through
    /// standard interfaces, [`crate::cartesian`]), as [`Bridge::offer_command`] counts its own.
    pub fn count_refused(&mut self, error: &CommandError) {
        match error {
            CommandError::Length { .. } => self.counters.commands_wrong_length += 1,
            CommandError::NonFinite { .. } => self.counters.commands_non_finite += 1,
        }
    }

    /// Simulated seconds since the bridge started (all episodes).
    pub fn sim_time(&self) -> f64 {
        self.sim_time
    }

    /// Whether a command arrived since the last step.
    pub fn has_fresh_command(&self) -> bool {
        self.fresh_command
    }

    /// Takes a command received at `now`.
    ///
    /// # Errors
    /// Wrong length or a non-finite value; the held command is unchanged.
    pub fn offer_command(&mut self, data: &[f64], now: Instant) -> Result<(), CommandError> {
        let spec = self.env.spec();
        if data.len() != spec.act_dim() {
            self.counters.commands_wrong_length += 1;
            return Err(CommandError::Length {
                task: spec.name.clone(),
                got: data.len(),
                expected: spec.act_dim(),
            });
        }
        if let Some((index, &value)) = data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            self.counters.commands_non_finite += 1;
            return Err(CommandError::NonFinite { index, value });
        }
        let mut clipped = false;
        for ((c, &v), (&lo, &hi)) in self
            .command
            .iter_mut()
            .zip(data)
            .zip(spec.action_low.iter().zip(&spec.action_high))
        {
            *c = v.clamp(lo, hi);
            clipped |= *c != v;
        }
        self.counters.commands_clipped += u64::from(clipped);
        self.counters.commands_accepted += 1;
        self.counters.held_commands += u64::from(self.waiting == Waiting::Reset);
        if self.waiting == Waiting::Command {
            self.waiting = Waiting::No;
        }
        self.command_at = Some(now);
        self.fresh_command = true;
        Ok(())
    }

    /// The observation message of the current state, as after a reset.
    pub fn observation(&self) -> Observation {
        self.message(Vec::new(), 0.0, false, false)
    }

    /// One control step at `now` with the held command, or zeros if it is older than
    /// `timeout`. Returns the step's observation and, when the episode ended, the first
    /// observation of the next one (holding at episodes' ends: none; the bridge then waits
    /// for [`Bridge::reset`]).
    ///
    /// # Errors
    /// The task rejected the step (it cannot with a validated command; kept for safety).
    pub fn step(&mut self, now: Instant, timeout: Duration) -> Result<Vec<Observation>, EnvError> {
        if self.waiting != Waiting::No {
            return Ok(Vec::new());
        }
        let stale = self
            .command_at
            .is_none_or(|t| now.duration_since(t) > timeout);
        let action = if stale {
            self.counters.watchdog_steps += 1;
            vec![0.0; self.command.len()]
        } else {
            self.command.clone()
        };
        self.fresh_command = false;
        let result = self.env.step(&action)?;
        self.counters.steps += 1;
        self.step += 1;
        self.sim_time += self.env.control_timestep();
        self.obs = result.obs;
        let mut out =
            vec![self.message(action, result.reward, result.terminated, result.truncated)];
        if result.terminated || result.truncated {
            if self.hold {
                self.waiting = Waiting::Reset;
            } else {
                out.push(self.reset());
            }
        }
        Ok(out)
    }

    /// Starts the next episode; returns its first observation. Holding at episodes' ends,
    /// the bridge then waits for a command sent after this reset (one taken before it says
    /// nothing of the new episode) before it steps again.
    pub fn reset(&mut self) -> Observation {
        if self.hold {
            self.waiting = Waiting::Command;
            self.fresh_command = false;
            self.command_at = None;
        }
        self.episode += 1;
        self.counters.episodes += 1;
        self.step = 0;
        self.obs = self
            .env
            .reset(self.seed.wrapping_add(u64::from(self.episode)));
        self.observation()
    }

    /// `/joint_states` now.
    pub fn joint_state(&self) -> JointState {
        let j = self.env.joint_states();
        JointState {
            header: Header::new(self.stamp(), ""),
            name: j.name,
            position: j.position,
            velocity: j.velocity,
            effort: j.effort,
        }
    }

    /// `/clock` now (simulated time).
    pub fn clock(&self) -> Clock {
        Clock {
            clock: self.stamp(),
        }
    }

    fn stamp(&self) -> Time {
        Time::from_nanos((self.sim_time * 1e9).round() as u64)
    }

    fn message(
        &self,
        applied_action: Vec<f64>,
        reward: f64,
        terminated: bool,
        truncated: bool,
    ) -> Observation {
        let (achieved_goal, desired_goal) = match self.env.as_goal_env() {
            Some(g) => (g.achieved_goal().to_vec(), g.desired_goal().to_vec()),
            None => (Vec::new(), Vec::new()),
        };
        Observation {
            header: Header::new(self.stamp(), self.frame_id.clone()),
            observation: self.obs.clone(),
            achieved_goal,
            desired_goal,
            applied_action,
            reward,
            terminated,
            truncated,
            episode: self.episode,
            step: self.step,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_tasks::make;

    fn bridge(task: &str) -> Bridge {
        Bridge::new(make(task).unwrap(), 7)
    }

    #[test]
    fn refuses_bad_commands_and_keeps_the_last_good_one() {
        let mut b = bridge("pendulum");
        let t0 = Instant::now();
        b.offer_command(&[1.5], t0).unwrap();
        assert!(matches!(
            b.offer_command(&[1.0, 2.0], t0),
            Err(CommandError::Length {
                got: 2,
                expected: 1,
                ..
            })
        ));
        assert!(matches!(
            b.offer_command(&[f64::NAN], t0),
            Err(CommandError::NonFinite { index: 0, .. })
        ));
        let obs = b.step(t0, Duration::from_secs(1)).unwrap();
        assert_eq!(obs[0].applied_action, [1.5]);
        let c = b.counters();
        assert_eq!(
            (
                c.commands_accepted,
                c.commands_wrong_length,
                c.commands_non_finite
            ),
            (1, 1, 1)
        );
    }

    #[test]
    fn clips_to_the_action_bounds() {
        let mut b = bridge("pendulum");
        let t0 = Instant::now();
        b.offer_command(&[10.0], t0).unwrap();
        let obs = b.step(t0, Duration::from_secs(1)).unwrap();
        assert_eq!(obs[0].applied_action, [2.0], "Pendulum torque bound is 2");
        assert_eq!(b.counters().commands_clipped, 1);
    }

    #[test]
    fn watchdog_applies_zeros_to_a_stale_command() {
        let mut b = bridge("pendulum");
        let t0 = Instant::now();
        b.offer_command(&[1.0], t0).unwrap();
        let later = t0 + Duration::from_millis(600);
        let obs = b.step(later, Duration::from_millis(500)).unwrap();
        assert_eq!(obs[0].applied_action, [0.0]);
        assert_eq!(b.counters().watchdog_steps, 1);
        let obs = b
            .step(t0 + Duration::from_millis(100), Duration::from_millis(500))
            .unwrap();
        assert_eq!(obs[0].applied_action, [1.0]);
    }

    #[test]
    fn episodes_roll_over_with_a_fresh_first_observation() {
        let mut b = bridge("pendulum");
        let t0 = Instant::now();
        let first = b.observation();
        assert_eq!((first.episode, first.step), (0, 0));
        let mut last = Vec::new();
        for _ in 0..200 {
            last = b.step(t0, Duration::from_secs(1)).unwrap();
        }
        assert_eq!(last.len(), 2, "final observation + next episode's first");
        assert!(last[0].truncated && last[0].step == 200 && last[0].episode == 0);
        assert_eq!((last[1].episode, last[1].step), (1, 0));
        assert!(last[1].applied_action.is_empty());
        assert!((b.sim_time() - 200.0 * 0.05).abs() < 1e-9);
        assert_eq!(
            b.clock().clock,
            Time {
                sec: 10,
                nanosec: 0
            }
        );
    }

    /// `episode_end:=hold`: the episode's last state stands (no step, commands kept but not
    /// stepped with) until a reset, after which a command sent after the reset is awaited; the
    /// episodes are the ones the self-resetting bridge runs.
    #[test]
    fn holding_bridges_wait_for_a_reset_then_for_a_command() {
        let mut held = bridge("pendulum");
        held.set_hold(true);
        let mut plain = bridge("pendulum");
        let t0 = Instant::now();
        let timeout = Duration::from_secs(1);
        let mut last = Vec::new();
        for _ in 0..200 {
            held.offer_command(&[0.5], t0).unwrap();
            plain.offer_command(&[0.5], t0).unwrap();
            last = held.step(t0, timeout).unwrap();
            plain.step(t0, timeout).unwrap();
        }
        assert_eq!(last.len(), 1, "the final observation only");
        assert!(last[0].truncated && last[0].step == 200);
        assert_eq!(held.waiting(), Waiting::Reset);
        held.offer_command(&[1.0], t0).unwrap();
        assert!(
            held.step(t0, timeout).unwrap().is_empty(),
            "no step while held"
        );
        assert_eq!(held.counters().held_commands, 1);
        assert_eq!(held.counters().steps, 200);
        let first = held.reset();
        assert_eq!((first.episode, first.step), (1, 0));
        assert_eq!(first.observation, plain.observation().observation);
        assert_eq!(held.waiting(), Waiting::Command);
        assert!(
            !held.has_fresh_command(),
            "a command before the reset is not one"
        );
        assert!(held.step(t0, timeout).unwrap().is_empty());
        held.offer_command(&[0.25], t0).unwrap();
        plain.offer_command(&[0.25], t0).unwrap();
        assert_eq!(held.waiting(), Waiting::No);
        let a = held.step(t0, timeout).unwrap();
        let b = plain.step(t0, timeout).unwrap();
        assert_eq!(a[0].observation, b[0].observation);
        assert_eq!((a[0].episode, a[0].step), (1, 1));
    }

    #[test]
    fn goal_tasks_publish_their_goals_and_joint_names() {
        let b = bridge("fetch:reach");
        let obs = b.observation();
        assert_eq!(obs.observation.len(), 10);
        assert_eq!((obs.achieved_goal.len(), obs.desired_goal.len()), (3, 3));
        let joints = b.joint_state();
        assert!(
            joints.name.iter().any(|n| n == "robot0:shoulder_pan_joint"),
            "{:?}",
            joints.name
        );
        assert_eq!(joints.name.len(), joints.position.len());
    }
}
