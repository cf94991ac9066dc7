//! `scripted_human`: a stand-in for a person who takes over a Fetch arm for the first episodes
//! of a session, through the policy node's `/egtqc_policy/intervention`.
//!
//! ```text
//! scripted_human [--episodes K] [--gain G] [--step M] [--duration S] [--network loopback]
//! ```
//!
//! It subscribes to sim_bridge's `/sim_bridge/observation` and, for every observation of the
//! bridge's episodes `0 … K−1` (its own counter, so the same episodes in every session
//! whenever this program was discovered), publishes the action a proportional controller
//! toward the goal gives: `clip(G · (desired_goal − grip) / M, −1, 1)` for x, y and z, where
//! `grip` is the gripper's position (the observation's first three values in every Fetch task)
//! and `M` the Cartesian step per unit action the person believes in (Fetch's nominal 0.05 m;
//! a dynamics shift's `actuator_gain` scales what the arm really does, which the person does
//! not know, so the shift makes them imperfect), and 0 for the gripper. The final observation
//! of an episode gets nothing (the bridge resets), and from episode K on nothing is sent, so
//! the policy commands again once the last message's `intervention_timeout` has passed; the
//! program then exits. The node applies each message from the next control step it serves
//! (the observation reaches both at once, and the node answers first), so the person acts one
//! step late, as a real one would: keep `G · actuator_gain` below 1 or the arm oscillates.
//!
//! Why a binary of the test harness: it is a scripted peer of the two nodes, like the rclpy
//! "human" of `tests/tests/intervention.rs` and the harness binaries beside it (`ros_bench`,
//! `lossy_bench`), built by `cargo build --release --workspace --bins` into the same folder as
//! the nodes; it is no part of what a user of `egtqc` needs (a real take-over is `ros2 topic
//! pub` or a joystick node), so it stays out of the `egtqc` CLI, which links no DDS.
//! `docs/adaptation/human.sh` runs it beside `launch_configs/adaptation.launch.yaml`.
//!
//! DDS stays on loopback unless `--network` opens more, on the domain of `ROS_DOMAIN_ID`, as
//! the nodes. Observations it cannot use (too short, no goal, not finite, undecodable) are
//! skipped and counted, with a rate-limited warning; it logs each episode it drove (the
//! distance left at its end, success) and a summary when it exits.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use egtqc_msgs::{Float64MultiArray, Observation};
use egtqc_ros::qos::default_profile;
use egtqc_ros::{topics, NodeSetup, RosNode, Stop, Throttle};
use rustdds::mio1::{Events, Interest, Poll, Token};

/// Fetch's success radius (`distance_threshold`): for the log's success count only.
const SUCCESS_RADIUS: f64 = 0.05;
/// Fetch's action: x, y, z and the gripper.
const ACTION_LEN: usize = 4;

/// A scripted "human" who drives a Fetch arm toward its goal for the first episodes of a
/// session, through `/egtqc_policy/intervention`.
#[derive(Parser, Debug)]
#[command(name = "scripted_human")]
struct Args {
    /// Drive the bridge's episodes 0 … K−1, then hand back to the policy and exit.
    #[arg(long, default_value_t = 10)]
    episodes: u32,
    /// Proportional gain: the fraction of the distance to the goal asked for per step, in
    /// the units the person believes in (`--step`).
    #[arg(long, default_value_t = 0.3)]
    gain: f64,
    /// Metres per unit action the person believes the arm moves (Fetch's nominal 0.05).
    #[arg(long, default_value_t = 0.05)]
    step: f64,
    /// Exit after this many seconds even if the K episodes are not over (0: no limit).
    #[arg(long, default_value_t = 0.0)]
    duration: f64,
    /// DDS interfaces: `loopback` (default), `all`, or comma-separated addresses.
    #[arg(long, default_value = "loopback")]
    network: String,
}

/// What the person does with one observation.
#[derive(Debug, PartialEq)]
enum Decision {
    /// Publish this action.
    Act(Vec<f64>),
    /// The episode's last observation (the bridge resets next): nothing to send.
    EpisodeEnd {
        /// Distance from the gripper to the goal at the end.
        distance: f64,
    },
    /// Episode K or later: the policy's turn.
    Done,
    /// An observation the controller cannot use.
    Skip(&'static str),
}

/// The controller, without I/O.
#[derive(Debug, Clone, Copy)]
struct Controller {
    episodes: u32,
    gain: f64,
    step: f64,
}

impl Controller {
    fn decide(&self, obs: &Observation) -> Decision {
        if obs.episode >= self.episodes {
            return Decision::Done;
        }
        let (Some(grip), Some(goal)) = (obs.observation.get(..3), obs.desired_goal.get(..3)) else {
            return Decision::Skip("no gripper position or goal (not a Fetch task?)");
        };
        if !grip.iter().chain(goal).all(|v| v.is_finite()) {
            return Decision::Skip("a position that is not finite");
        }
        let delta: Vec<f64> = goal.iter().zip(grip).map(|(g, p)| g - p).collect();
        if obs.terminated || obs.truncated {
            let distance = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
            return Decision::EpisodeEnd { distance };
        }
        let mut action: Vec<f64> = delta
            .iter()
            .map(|d| (self.gain * d / self.step).clamp(-1.0, 1.0))
            .collect();
        action.resize(ACTION_LEN, 0.0);
        Decision::Act(action)
    }
}

/// What the person did, for the log.
#[derive(Debug, Default)]
struct Tally {
    published: u64,
    failed: u64,
    skipped: u64,
    undecodable: u64,
    episodes: u32,
    successes: u32,
}

fn main() -> std::process::ExitCode {
    egtqc_ros::cli::init_logging();
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.gain.is_finite() && args.gain > 0.0,
        "--gain must be a positive number, not {}",
        args.gain
    );
    anyhow::ensure!(
        args.step.is_finite() && args.step > 0.0,
        "--step must be a positive number of metres, not {}",
        args.step
    );
    anyhow::ensure!(
        args.duration.is_finite() && args.duration >= 0.0,
        "--duration must be 0 or a positive number of seconds, not {}",
        args.duration
    );
    let controller = Controller {
        episodes: args.episodes,
        gain: args.gain,
        step: args.step,
    };
    let network: egtqc_ros::Network = args.network.parse().context("--network")?;
    let domain = egtqc_ros::domain_id_from_env().context("reading ROS_DOMAIN_ID")?;
    let stop = Stop::install((args.duration > 0.0).then(|| Duration::from_secs_f64(args.duration)))
        .context("installing the signal handlers")?;
    let context = egtqc_ros::open_context(domain, &network)
        .with_context(|| format!("opening DDS on domain {domain}"))?;
    let setup = NodeSetup {
        name: "scripted_human".into(),
        namespace: "/".into(),
        remaps: Vec::new(),
        params: Vec::new(),
    };
    let intervention = format!("/{}/intervention", topics::POLICY_NODE);
    // Declared before the node: dropped first (see `RosNode`).
    let (mut observations, publisher, mut node);
    node = RosNode::create(&context, setup).context("creating the node")?;
    observations = node
        .subscription::<Observation>(topics::OBSERVATION, default_profile())
        .with_context(|| format!("subscribing to {}", topics::OBSERVATION))?;
    // Best effort, as a joystick publishes; the policy node reads the topic best effort.
    publisher = node
        .publisher::<Float64MultiArray>(&intervention, default_profile().reliability_best_effort())
        .with_context(|| format!("publishing on {intervention}"))?;
    node.start_spinner().context("starting the ROS spinner")?;
    let mut poll = Poll::new().context("creating the DDS poll")?;
    poll.registry()
        .register(&mut observations, Token(0), Interest::READABLE)
        .context("registering the observation subscription")?;
    tracing::info!(
        "scripted human on domain {domain}: driving episodes 0…{} of {} toward the goal \
         (gain {}, {} m per unit action) on {intervention}",
        args.episodes.saturating_sub(1),
        topics::OBSERVATION,
        args.gain,
        args.step
    );

    let mut tally = Tally::default();
    let mut warn = Throttle::new(Duration::from_secs(5));
    let mut events = Events::with_capacity(16);
    let mut driving = false;
    'outer: while !stop.should_stop() {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(50))) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("waiting for observations");
            }
        }
        loop {
            let obs = match observations.take() {
                Ok(Some((obs, _))) => obs,
                Ok(None) => break,
                Err(e) => {
                    tally.undecodable += 1;
                    if let Some(k) = warn.allow(Instant::now()) {
                        tracing::warn!("undecodable observation ({k} more suppressed): {e:?}");
                    }
                    break;
                }
            };
            match controller.decide(&obs) {
                Decision::Act(action) => {
                    if !driving {
                        driving = true;
                        tracing::info!("taking over at episode {} step {}", obs.episode, obs.step);
                    }
                    match publisher.publish(Float64MultiArray::from_vec(action)) {
                        Ok(()) => tally.published += 1,
                        Err(e) => {
                            tally.failed += 1;
                            if let Some(k) = warn.allow(Instant::now()) {
                                tracing::warn!(
                                    "intervention not sent ({k} more suppressed): {e:?}"
                                );
                            }
                        }
                    }
                }
                Decision::EpisodeEnd { distance } => {
                    let success = distance <= SUCCESS_RADIUS;
                    tally.episodes += 1;
                    tally.successes += u32::from(success);
                    tracing::info!(
                        "episode {} driven: {:.3} m from the goal at its end ({})",
                        obs.episode,
                        distance,
                        if success { "success" } else { "failure" }
                    );
                }
                Decision::Done => {
                    tracing::info!("episode {}: handing back to the policy", obs.episode);
                    break 'outer;
                }
                Decision::Skip(why) => {
                    tally.skipped += 1;
                    if let Some(k) = warn.allow(Instant::now()) {
                        tracing::warn!("observation skipped ({k} more suppressed): {why}");
                    }
                }
            }
        }
    }
    tracing::info!(
        "scripted human done: {} interventions sent ({} failed), {} episodes driven to their \
         end, {} successes; {} observations skipped, {} undecodable",
        tally.published,
        tally.failed,
        tally.episodes,
        tally.successes,
        tally.skipped,
        tally.undecodable
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(episode: u32, grip: [f64; 3], goal: [f64; 3]) -> Observation {
        let mut observation = grip.to_vec();
        observation.extend([0.0; 7]);
        Observation {
            observation,
            achieved_goal: grip.to_vec(),
            desired_goal: goal.to_vec(),
            episode,
            step: 3,
            ..Observation::default()
        }
    }

    const C: Controller = Controller {
        episodes: 2,
        gain: 0.5,
        step: 0.05,
    };

    #[test]
    fn drives_toward_the_goal_clipped_for_the_first_episodes_only() {
        let o = obs(1, [1.0, 0.5, 0.4], [1.02, 0.3, 0.4]);
        let Decision::Act(a) = C.decide(&o) else {
            panic!("{:?}", C.decide(&o))
        };
        assert_eq!(a.len(), ACTION_LEN);
        assert!((a[0] - 0.2).abs() < 1e-9, "{a:?}");
        assert_eq!(&a[1..], &[-1.0, 0.0, 0.0]);
        assert_eq!(C.decide(&obs(2, [1.0; 3], [1.0; 3])), Decision::Done);
        let mut end = obs(0, [1.0, 0.0, 0.0], [1.0, 0.03, 0.04]);
        end.truncated = true;
        let Decision::EpisodeEnd { distance } = C.decide(&end) else {
            panic!()
        };
        assert!((distance - 0.05).abs() < 1e-9);
    }

    #[test]
    fn unusable_observations_are_skipped() {
        let mut o = obs(0, [1.0; 3], [1.0; 3]);
        o.desired_goal.clear();
        assert!(matches!(C.decide(&o), Decision::Skip(_)));
        let o = obs(0, [f64::NAN, 0.0, 0.0], [1.0; 3]);
        assert!(matches!(C.decide(&o), Decision::Skip(_)));
    }
}
