//! From the observation stream to replay transitions.
//!
//! The bridge stamps every observation with its episode and step and the action that was
//! actually applied to produce it, so a transition is (previous observation, this
//! `applied_action`, this reward, this observation). Using the applied action rather than the
//! one this node sent keeps the data honest when the bridge clipped a command, held an old
//! one, or its watchdog substituted zeros. A gap in the step counter (a lost message) breaks
//! the episode: nothing is stored across it, and goal episodes in progress are abandoned.
//!
//! **A bridge that restarts** (killed and started again, its counters back at episode 0,
//! step 0) breaks the episode in progress too: a step 0 of any episode but the next one
//! while an episode is in progress is a [`Event::Gap`], not a [`Event::Start`], so the
//! memory abandons the unfinished episode instead of letting the new one continue it
//! (hindsight relabelling would otherwise mix the two). The next episode's step 0 is a
//! start as before: a robot read through a robot file resets on its time limit without
//! reporting the end ([`crate::robot`]), and so does sim_bridge's `reset` service. Numbers
//! going back or jumping mid-episode are gaps already, and the same episode number coming
//! again after a restart cannot pair up unless its step follows the last one seen. A stream
//! that went silent is cut by the caller ([`TransitionBuilder::interrupt`], when the
//! watchdog finds it stale), so no transition spans the silence, whatever the numbers after
//! it say.

use egtqc_core::env::EnvSpec;
use egtqc_msgs::Observation;
use thiserror::Error;

/// An observation message that does not fit the task.
#[derive(Debug, Error, PartialEq)]
pub enum ObservationError {
    /// A field has the wrong length.
    #[error("{field} has {got} values, the task needs {expected}")]
    Length {
        /// Field name.
        field: &'static str,
        /// Given.
        got: usize,
        /// What the task needs.
        expected: usize,
    },
    /// A field holds NaN or infinity.
    #[error("{field}[{index}] is not finite")]
    NonFinite {
        /// Field name.
        field: &'static str,
        /// Position of the value.
        index: usize,
    },
    /// NaN or infinite reward.
    #[error("reward is not finite")]
    Reward,
}

/// One transition, in learner units (f32; actions in [−1, 1]).
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    /// Observation before the step.
    pub obs: Vec<f32>,
    /// The applied action, in [−1, 1].
    pub action: Vec<f32>,
    /// The step's reward.
    pub reward: f32,
    /// Observation after the step.
    pub next_obs: Vec<f32>,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode was cut off (time limit).
    pub truncated: bool,
    /// Goal tasks: achieved goal before, desired goal, achieved goal after.
    pub goals: Option<[Vec<f32>; 3]>,
}

/// What one observation meant for the replay buffer.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A complete transition.
    Transition(Transition),
    /// The stream skipped steps, restarted, or went silent: the episode in progress is
    /// broken.
    Gap,
    /// Nothing to store: the first observation of an episode, or the first after a cut
    /// already reported as a gap ([`TransitionBuilder::interrupt`]).
    Start,
}

/// Pairs consecutive observations of an episode.
pub struct TransitionBuilder {
    spec: EnvSpec,
    goal_dim: usize,
    prev: Option<Observation>,
    /// An episode in progress was cut by [`TransitionBuilder::interrupt`] and reported as a
    /// gap: the next observation starts afresh without counting the same break again.
    interrupted: bool,
    unit: Vec<f32>,
}

fn to32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

impl TransitionBuilder {
    /// A builder for a task with `spec` and goals of `goal_dim` values (0: plain task).
    pub fn new(spec: EnvSpec, goal_dim: usize) -> Self {
        let unit = vec![0.0; spec.act_dim()];
        Self {
            spec,
            goal_dim,
            prev: None,
            interrupted: false,
            unit,
        }
    }

    /// Checks an observation against the task.
    ///
    /// # Errors
    /// Wrong lengths or non-finite values.
    pub fn check(&self, msg: &Observation) -> Result<(), ObservationError> {
        let a = self.spec.act_dim();
        let fields: [(&'static str, &[f64], &[usize]); 4] = [
            ("observation", &msg.observation, &[self.spec.obs_dim]),
            ("achieved_goal", &msg.achieved_goal, &[self.goal_dim]),
            ("desired_goal", &msg.desired_goal, &[self.goal_dim]),
            ("applied_action", &msg.applied_action, &[0, a]),
        ];
        for (field, values, allowed) in fields {
            if !allowed.contains(&values.len()) {
                return Err(ObservationError::Length {
                    field,
                    got: values.len(),
                    expected: allowed[allowed.len() - 1],
                });
            }
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(ObservationError::NonFinite { field, index });
            }
        }
        if !msg.reward.is_finite() {
            return Err(ObservationError::Reward);
        }
        Ok(())
    }

    /// Forgets the episode in progress: the next observation starts afresh (a `Start` at
    /// step 0, else a `Gap`), as after a pause in which observations were not fed.
    pub fn forget(&mut self) {
        self.prev = None;
        self.interrupted = false;
    }

    /// The stream stopped (no observation for the watchdog's timeout: the bridge may have
    /// died, and what comes next may be a restarted one): the episode in progress, if any,
    /// ends here. Returns whether one did, in which case the caller reports the break as one
    /// [`Event::Gap`]; the next observation then starts afresh as a [`Event::Start`] whatever
    /// its step, since that break is counted already.
    pub fn interrupt(&mut self) -> bool {
        let cut = self.prev.take().is_some();
        self.interrupted |= cut;
        cut
    }

    /// Feeds the next observation.
    ///
    /// # Errors
    /// A malformed observation; the builder then forgets the episode in progress.
    pub fn observe(&mut self, msg: &Observation) -> Result<Event, ObservationError> {
        if let Err(e) = self.check(msg) {
            self.prev = None;
            return Err(e);
        }
        let ended = msg.terminated || msg.truncated;
        let event = match self.prev.take() {
            Some(prev)
                if prev.episode == msg.episode
                    && msg.step == prev.step + 1
                    && !msg.applied_action.is_empty() =>
            {
                self.spec
                    .unscale_action(&msg.applied_action, &mut self.unit);
                Event::Transition(Transition {
                    obs: to32(&prev.observation),
                    action: self.unit.clone(),
                    reward: msg.reward as f32,
                    next_obs: to32(&msg.observation),
                    terminated: msg.terminated,
                    truncated: msg.truncated,
                    goals: (self.goal_dim > 0).then(|| {
                        [
                            to32(&prev.achieved_goal),
                            to32(&prev.desired_goal),
                            to32(&msg.achieved_goal),
                        ]
                    }),
                })
            }
            // A step 0 while an episode is in progress: the next episode begins (its
            // predecessor ended unreported: a reset, a robot file's time limit), the same
            // step 0 is announced again (the bridge's `activate`), or the bridge restarted.
            Some(prev) if msg.step == 0 => {
                let next = msg.episode == prev.episode.wrapping_add(1);
                let again = msg.episode == prev.episode && prev.step == 0;
                if next || again {
                    Event::Start
                } else {
                    Event::Gap
                }
            }
            Some(_) => Event::Gap,
            None if msg.step == 0 || self.interrupted => Event::Start,
            None => Event::Gap,
        };
        self.interrupted = false;
        if !ended {
            self.prev = Some(msg.clone());
        }
        Ok(event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EnvSpec {
        EnvSpec {
            name: "t".into(),
            obs_dim: 2,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 3,
        }
    }

    fn obs(episode: u32, step: u32, x: f64, action: &[f64], truncated: bool) -> Observation {
        Observation {
            observation: vec![x, -x],
            applied_action: action.to_vec(),
            reward: -x,
            truncated,
            episode,
            step,
            ..Observation::default()
        }
    }

    #[test]
    fn consecutive_steps_pair_up_and_episodes_do_not_cross() {
        let mut b = TransitionBuilder::new(spec(), 0);
        assert_eq!(
            b.observe(&obs(0, 0, 0.0, &[], false)).unwrap(),
            Event::Start
        );
        let Event::Transition(t) = b.observe(&obs(0, 1, 1.0, &[1.0], false)).unwrap() else {
            panic!()
        };
        assert_eq!(
            (t.obs.as_slice(), t.next_obs.as_slice()),
            (&[0.0, 0.0][..], &[1.0, -1.0][..])
        );
        assert_eq!((t.action[0], t.reward), (0.5, -1.0));
        let Event::Transition(t) = b.observe(&obs(0, 2, 2.0, &[-2.0], true)).unwrap() else {
            panic!()
        };
        assert!(t.truncated && t.action[0] == -1.0);
        // The next episode starts fresh, even though its step would follow the old one's.
        assert_eq!(
            b.observe(&obs(1, 0, 5.0, &[], false)).unwrap(),
            Event::Start
        );
    }

    #[test]
    fn lost_messages_break_the_episode() {
        let mut b = TransitionBuilder::new(spec(), 0);
        b.observe(&obs(0, 0, 0.0, &[], false)).unwrap();
        assert_eq!(
            b.observe(&obs(0, 2, 2.0, &[1.0], false)).unwrap(),
            Event::Gap
        );
        assert!(matches!(
            b.observe(&obs(0, 3, 3.0, &[1.0], false)).unwrap(),
            Event::Transition(_)
        ));
        // Joining mid-episode: no previous observation.
        let mut late = TransitionBuilder::new(spec(), 0);
        assert_eq!(
            late.observe(&obs(4, 7, 0.0, &[0.0], false)).unwrap(),
            Event::Gap
        );
    }

    /// Feeds `stream` and names each event: `T` a transition, `G` a gap, `S` a start.
    fn events(b: &mut TransitionBuilder, stream: &[(u32, u32)]) -> String {
        stream
            .iter()
            .map(|&(episode, step)| {
                let action: &[f64] = if step == 0 { &[] } else { &[0.5] };
                match b.observe(&obs(episode, step, 0.1, action, false)).unwrap() {
                    Event::Transition(_) => 'T',
                    Event::Gap => 'G',
                    Event::Start => 'S',
                }
            })
            .collect()
    }

    #[test]
    fn a_bridge_restarted_mid_episode_breaks_the_episode_whatever_its_numbers() {
        let spec = EnvSpec {
            max_episode_steps: 200,
            ..spec()
        };
        // Killed at episode 0, step 2; the restarted bridge counts from episode 0, step 0
        // again: no transition links the two, the unfinished episode is a gap, and the new
        // one pairs up from its first step.
        let mut b = TransitionBuilder::new(spec.clone(), 0);
        assert_eq!(events(&mut b, &[(0, 0), (0, 1), (0, 2)]), "STT");
        assert_eq!(events(&mut b, &[(0, 0), (0, 1), (0, 2)]), "GTT");
        // The same from a later episode, and a restart whose first steps were missed.
        let mut b = TransitionBuilder::new(spec.clone(), 0);
        assert_eq!(events(&mut b, &[(3, 0), (3, 1), (3, 2)]), "STT");
        assert_eq!(events(&mut b, &[(0, 0)]), "G");
        assert_eq!(events(&mut b, &[(0, 5), (0, 6)]), "GT");
        // Numbers that happen to follow the last ones seen still pair up: that is why the
        // watchdog cuts a silent stream (below), which no numbers can undo.
        let mut b = TransitionBuilder::new(spec.clone(), 0);
        assert_eq!(events(&mut b, &[(0, 0), (0, 1)]), "ST");
        assert!(b.interrupt(), "an episode was in progress");
        assert!(!b.interrupt(), "nothing left to cut");
        assert_eq!(
            events(&mut b, &[(0, 2), (0, 3)]),
            "ST",
            "counted once, at the cut"
        );
        assert!(b.interrupt());
        assert_eq!(events(&mut b, &[(0, 0), (0, 1)]), "ST");
        // Without an episode in progress there is nothing to cut: a later join is a gap.
        let mut b = TransitionBuilder::new(spec.clone(), 0);
        assert!(!b.interrupt());
        assert_eq!(events(&mut b, &[(0, 7), (0, 8)]), "GT");
        // An episode's step 0 announced again (the bridge's `activate`) breaks nothing, nor
        // does the next episode beginning without the last one's end reported (a reset, a
        // robot file's time limit); an episode number jumping mid-episode does.
        let mut b = TransitionBuilder::new(spec, 0);
        assert_eq!(events(&mut b, &[(2, 0), (2, 0), (2, 1)]), "SST");
        assert_eq!(events(&mut b, &[(3, 0), (3, 1)]), "ST");
        assert_eq!(events(&mut b, &[(5, 0), (5, 1)]), "GT");
    }

    #[test]
    fn malformed_observations_are_refused() {
        let mut b = TransitionBuilder::new(spec(), 0);
        let mut m = obs(0, 0, 0.0, &[], false);
        m.observation.push(1.0);
        assert!(matches!(
            b.observe(&m),
            Err(ObservationError::Length {
                field: "observation",
                ..
            })
        ));
        let mut m = obs(0, 1, 0.0, &[f64::NAN], false);
        assert!(matches!(
            b.observe(&m),
            Err(ObservationError::NonFinite {
                field: "applied_action",
                ..
            })
        ));
        m.applied_action = vec![0.0];
        m.reward = f64::INFINITY;
        assert_eq!(b.observe(&m), Err(ObservationError::Reward));
    }
}
