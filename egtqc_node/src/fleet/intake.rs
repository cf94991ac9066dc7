//! The fleet learner's intake, without I/O: the `egtqc_msgs/Experience` streams of many
//! robots become one stream of learner events in which each robot's episodes stay whole.
//!
//! Per robot (its `robot` id) the intake follows the edge's numbering: a hole in it (lost
//! messages) breaks that robot's episode in progress (a gap, and the missing count), a number
//! seen before is a duplicate (dropped), and a stream that starts again at 1 is the edge
//! restarted (a gap: no transition spans the restart). A message that does not fit the
//! learner (sizes, a non-finite number) is refused and counted, and breaks the episode too.
//!
//! For goal tasks the learner's hindsight memory takes an episode's transitions in one run
//! (`her.rs` relabels within an episode), so each robot's transitions are held until its
//! episode ends (terminated, truncated or a gap) and then handed over together; for other
//! tasks they go straight through. Nothing else is per robot: the learner's replay, its
//! normalization statistics and its updates are the fleet's.

use std::collections::BTreeMap;

use egtqc_core::env::EnvSpec;
use egtqc_msgs::Experience;
use egtqc_summary::RobotCounts;

use crate::online::wal::Logged;
use crate::transitions::{Event, Transition};

/// One robot's stream as the intake follows it.
#[derive(Default)]
struct Stream {
    /// The last number taken (0: none yet).
    last: u64,
    /// Transitions of the episode in progress, for goal tasks.
    held: Vec<Transition>,
    counts: RobotCounts,
}

/// The learner's intake of every robot's experience.
pub struct Intake {
    spec: EnvSpec,
    goal_dim: usize,
    streams: BTreeMap<String, Stream>,
}

/// What the intake hands the learner: a robot's events, in order.
pub type Handed = (String, Vec<Event>);

impl Intake {
    /// For a learner of `spec` (`goal_dim` 0 for tasks without goals).
    pub fn new(spec: EnvSpec, goal_dim: usize) -> Self {
        Self {
            spec,
            goal_dim,
            streams: BTreeMap::new(),
        }
    }

    /// The counts per robot, by id.
    pub fn counts(&self) -> BTreeMap<String, RobotCounts> {
        self.streams
            .iter()
            .map(|(id, s)| {
                let mut c = s.counts.clone();
                c.held = s.held.len() as u64;
                (id.clone(), c)
            })
            .collect()
    }

    /// Takes one message; returns the events to hand the learner now (for its robot).
    pub fn offer(&mut self, msg: Experience) -> Handed {
        let robot = msg.robot.clone();
        let goal_task = self.goal_dim > 0;
        let fits = self.fits(&msg);
        let stream = self.streams.entry(robot.clone()).or_default();
        stream.counts.received += 1;
        let mut out = Vec::new();
        let sequence = msg.sequence;
        // A 1 again is the edge started anew (its writer restarted); any other number seen
        // before is a duplicate.
        if sequence == 0 || (sequence <= stream.last && sequence != 1) {
            stream.counts.duplicates += 1;
            return (robot, out);
        }
        if sequence == 1 && stream.last > 0 {
            stream.counts.restarts += 1;
            break_episode(stream, &mut out);
        } else if sequence > stream.last + 1 {
            stream.counts.missing += sequence - stream.last - 1;
            break_episode(stream, &mut out);
        }
        stream.last = sequence;
        if !fits {
            stream.counts.refused += 1;
            break_episode(stream, &mut out);
            return (robot, out);
        }
        match Logged::from_message(msg).event {
            Event::Transition(t) => {
                let ends = t.terminated || t.truncated;
                if goal_task {
                    stream.held.push(t);
                    if ends {
                        out.extend(stream.held.drain(..).map(Event::Transition));
                    }
                } else {
                    out.push(Event::Transition(t));
                }
            }
            Event::Gap => {
                stream.counts.gaps += 1;
                break_episode(stream, &mut out);
            }
            Event::Start => {}
        }
        (robot, out)
    }

    /// The learner took (`stored`) or had no room for one transition of `robot`.
    pub fn handed(&mut self, robot: &str, stored: bool) {
        if let Some(s) = self.streams.get_mut(robot) {
            if stored {
                s.counts.stored += 1;
            } else {
                s.counts.dropped += 1;
            }
        }
    }

    /// Whether a message fits the learner: its sizes, finite numbers.
    fn fits(&self, m: &Experience) -> bool {
        if m.gap {
            return true;
        }
        let (o, a, g) = (self.spec.obs_dim, self.spec.act_dim(), self.goal_dim);
        let goals = [&m.achieved_goal, &m.desired_goal, &m.next_achieved_goal];
        let sizes = m.observation.len() == o
            && m.next_observation.len() == o
            && m.action.len() == a
            && goals.iter().all(|v| v.len() == g);
        let finite = m
            .observation
            .iter()
            .chain(&m.next_observation)
            .chain(goals.into_iter().flatten())
            .chain(std::iter::once(&m.reward))
            .all(|x| x.is_finite());
        let in_bounds = m.action.iter().all(|x| x.is_finite() && x.abs() <= 1.0);
        sizes && finite && in_bounds
    }
}

/// Ends `stream`'s episode in progress as its edge would have: what it held (a partial
/// episode, whole as far as it goes), then a gap.
fn break_episode(stream: &mut Stream, out: &mut Vec<Event>) {
    out.extend(stream.held.drain(..).map(Event::Transition));
    out.push(Event::Gap);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fleet::edge::Outbox;

    fn spec() -> EnvSpec {
        EnvSpec {
            name: "test".into(),
            obs_dim: 1,
            action_low: vec![-1.0],
            action_high: vec![1.0],
            max_episode_steps: 3,
        }
    }

    /// Transition `i` of a robot (goals when `goal`), ending the episode when `ends`.
    fn transition(i: u32, ends: bool, goal: bool) -> Event {
        Event::Transition(Transition {
            obs: vec![i as f32],
            action: vec![0.5],
            reward: i as f32,
            next_obs: vec![i as f32 + 1.0],
            terminated: false,
            truncated: ends,
            goals: goal.then(|| [vec![0.0], vec![1.0], vec![0.5]]),
        })
    }

    fn rewards(events: &[Event]) -> Vec<String> {
        events
            .iter()
            .map(|e| match e {
                Event::Transition(t) => t.reward.to_string(),
                Event::Gap => "gap".into(),
                Event::Start => "start".into(),
            })
            .collect()
    }

    #[test]
    fn holes_duplicates_and_restarts_break_only_that_robots_episode() {
        let mut intake = Intake::new(spec(), 0);
        let mut a = Outbox::new("a");
        let mut b = Outbox::new("b");
        let msgs: Vec<Experience> = (0..4)
            .map(|i| a.message(&transition(i, false, false)).unwrap())
            .collect();
        let b0 = b.message(&transition(10, false, false)).unwrap();
        let mut got = Vec::new();
        got.extend(intake.offer(msgs[0].clone()).1);
        got.extend(intake.offer(b0.clone()).1);
        got.extend(intake.offer(msgs[1].clone()).1);
        got.extend(intake.offer(msgs[1].clone()).1); // twice
        got.extend(intake.offer(msgs[3].clone()).1); // one lost
        got.extend(intake.offer(b0).1); // b restarted: its 1 again
        assert_eq!(rewards(&got), ["0", "10", "1", "gap", "3", "gap", "10"]);
        let counts = intake.counts();
        let (ca, cb) = (&counts["a"], &counts["b"]);
        assert_eq!(
            (ca.received, ca.duplicates, ca.missing, ca.restarts),
            (4, 1, 1, 0)
        );
        assert_eq!((cb.received, cb.restarts), (2, 1));
    }

    #[test]
    fn hindsight_episodes_reach_the_learner_whole_per_robot() {
        let mut intake = Intake::new(spec(), 1);
        let mut outboxes = [Outbox::new("a"), Outbox::new("b")];
        let mut got = Vec::new();
        // Interleaved: a's episode 0..2, b's 10..12; b is cut by a gap after 11.
        let plan = [
            (0, transition(0, false, true)),
            (1, transition(10, false, true)),
            (0, transition(1, false, true)),
            (1, transition(11, false, true)),
            (1, Event::Gap),
            (0, transition(2, true, true)),
        ];
        for (robot, event) in plan {
            let m = outboxes[robot].message(&event).unwrap();
            got.extend(intake.offer(m).1);
        }
        assert_eq!(rewards(&got), ["10", "11", "gap", "0", "1", "2"]);
        assert_eq!(intake.counts()["a"].held, 0);
    }

    #[test]
    fn what_does_not_fit_is_refused_and_breaks_the_episode() {
        let mut intake = Intake::new(spec(), 0);
        let mut a = Outbox::new("a");
        let mut wide = a.message(&transition(0, false, false)).unwrap();
        wide.observation = vec![0.0, 1.0];
        let mut nan = a.message(&transition(1, false, false)).unwrap();
        nan.reward = f32::NAN;
        let mut big = a.message(&transition(2, false, false)).unwrap();
        big.action = vec![1.5];
        let ok = a.message(&transition(3, false, false)).unwrap();
        let mut got = Vec::new();
        for m in [wide, nan, big, ok] {
            got.extend(intake.offer(m).1);
        }
        assert_eq!(rewards(&got), ["gap", "gap", "gap", "3"]);
        assert_eq!(intake.counts()["a"].refused, 3);
    }
}
