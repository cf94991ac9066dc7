//! The edge role: a policy node that serves its robot as always, but hands what it learns
//! from to the fleet learner over DDS instead of a learner thread of its own, and serves the
//! weights the learner publishes.
//!
//! [`Outbox`] (no I/O) numbers the node's learner events as the robot's stream: sequence
//! from 1, the episode and the step in it. [`EdgeLink`] publishes them on
//! [`EXPERIENCE`](super::EXPERIENCE) and joins the chunks of [`POLICY`](super::POLICY) into
//! the newest version ([`super::weights`]).

use egtqc_msgs::{Experience, PolicyWeights};
use egtqc_ros::{RosError, RosNode, Throttle};
use egtqc_summary::EdgeTotals;
use ros2_client::{Publisher, Subscription};
use std::time::{Duration, Instant};

use super::weights::{self, Reassembler};
use super::{experience_profile, policy_profile, EXPERIENCE, POLICY};
use crate::online::wal;
use crate::serving::Serving;
use crate::transitions::Event;

/// Numbers an edge's events as its robot's stream.
#[derive(Debug)]
pub struct Outbox {
    robot: String,
    next: u64,
    episode: u32,
    step: u32,
}

impl Outbox {
    /// The stream of robot `robot`, from its first event.
    pub fn new(robot: &str) -> Self {
        Self {
            robot: robot.to_string(),
            next: 1,
            episode: 0,
            step: 0,
        }
    }

    /// The message of `event`, numbered (`None` for an episode's start, which carries
    /// nothing to learn from).
    pub fn message(&mut self, event: &Event) -> Option<Experience> {
        let mut m = wal::experience(event, true)?;
        m.robot.clone_from(&self.robot);
        m.sequence = self.next;
        m.episode = self.episode;
        m.step = self.step;
        self.next += 1;
        let ends = m.gap || m.terminated || m.truncated;
        if ends {
            self.episode += u32::from(!m.gap || self.step > 0);
            self.step = 0;
        } else {
            self.step += 1;
        }
        Some(m)
    }
}

/// An edge's DDS side.
pub struct EdgeLink {
    outbox: Outbox,
    publisher: Publisher<Experience>,
    /// Made once the served policy is known: its history holds a whole version, whose chunk
    /// count follows from the networks' sizes ([`weights::chunks_per_version`]).
    weights: Option<Subscription<PolicyWeights>>,
    reassembler: Option<Reassembler>,
    totals: EdgeTotals,
    warn: Throttle,
}

impl EdgeLink {
    /// The publisher of robot `robot`'s experience and the subscription to the fleet's
    /// weights.
    ///
    /// # Errors
    /// [`RosError`] when an entity cannot be created.
    pub fn create(node: &mut RosNode, robot: &str) -> Result<Self, RosError> {
        Ok(Self {
            outbox: Outbox::new(robot),
            publisher: node.publisher(EXPERIENCE, experience_profile())?,
            weights: None,
            reassembler: None,
            totals: EdgeTotals {
                robot: robot.to_string(),
                ..EdgeTotals::default()
            },
            warn: Throttle::new(Duration::from_secs(1)),
        })
    }

    /// Publishes one learner event; never blocks (the experience publisher fails fast).
    pub fn send(&mut self, event: &Event) {
        let Some(m) = self.outbox.message(event) else {
            return;
        };
        match self.publisher.publish(m) {
            Ok(()) => self.totals.sent_events += 1,
            Err(e) => {
                self.totals.unsent_events += 1;
                if let Some(n) = self.warn.allow(Instant::now()) {
                    tracing::warn!(
                        "experience not sent to the fleet learner ({n} more suppressed): {e:?}"
                    );
                }
            }
        }
    }

    /// Takes the weight chunks that arrived; serves each version they complete. The first
    /// call subscribes (on `node`), sized for the served policy.
    pub fn take_weights(&mut self, serving: &mut Serving, node: &mut RosNode) {
        if self.weights.is_none() {
            let chunks = weights::chunks_per_version(serving.served(), weights::chunk_bytes());
            match node.subscription(POLICY, policy_profile(chunks)) {
                Ok(sub) => self.weights = Some(sub),
                Err(e) => {
                    if let Some(n) = self.warn.allow(Instant::now()) {
                        tracing::error!(
                            "cannot subscribe to the fleet's weights ({n} more suppressed): {e}"
                        );
                    }
                    return;
                }
            }
        }
        let Some(subscription) = &self.weights else {
            return;
        };
        while let Ok(Some((chunk, _))) = subscription.take() {
            let served = serving.served();
            let reassembler = self
                .reassembler
                .get_or_insert_with(|| Reassembler::new(serving.task(), served.version));
            match reassembler.offer(chunk, served) {
                Ok(Some(snapshot)) => {
                    tracing::info!(
                        "serving the fleet learner's policy version {}",
                        snapshot.version
                    );
                    self.totals.versions_received += 1;
                    serving.fleet_weights(snapshot);
                }
                Ok(None) => {}
                Err(e) => {
                    self.totals.weights_refused += 1;
                    if let Some(n) = self.warn.allow(Instant::now()) {
                        tracing::warn!("fleet weights refused ({n} more suppressed): {e}");
                    }
                }
            }
        }
    }

    /// What it streamed and was served so far.
    pub fn totals(&self) -> EdgeTotals {
        self.totals.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transitions::Transition;

    fn step(ends: bool) -> Event {
        Event::Transition(Transition {
            obs: vec![0.0],
            action: vec![0.5],
            reward: 1.0,
            next_obs: vec![1.0],
            terminated: false,
            truncated: ends,
            goals: None,
        })
    }

    #[test]
    fn the_outbox_numbers_events_episodes_and_steps() {
        let mut o = Outbox::new("r1");
        assert_eq!(o.message(&Event::Start), None, "a start carries nothing");
        let numbered: Vec<(u64, u32, u32, bool)> = [
            step(false),
            step(true),
            step(false),
            Event::Gap,
            Event::Gap,
            step(false),
        ]
        .iter()
        .map(|e| {
            let m = o.message(e).unwrap();
            assert_eq!(m.robot, "r1");
            (m.sequence, m.episode, m.step, m.gap)
        })
        .collect();
        assert_eq!(
            numbered,
            [
                (1, 0, 0, false),
                (2, 0, 1, false),
                // The truncation ended episode 0.
                (3, 1, 0, false),
                // A gap ends the episode in progress; a second one opens no empty episode.
                (4, 1, 1, true),
                (5, 2, 0, true),
                (6, 2, 0, false),
            ]
        );
    }
}
