//! Online learning through a robot file: the zoo walker served on sim_bridge's standard
//! interfaces (`/joint_states`, `/tf`, `/sensors/*`, `/reward`, commands on
//! `/effort_controller/commands`), learning. Every transition the node hands its learner
//! (read back from its write-ahead log) carries the reward of the step the bridge took,
//! exactly, and ends in the observation the bridge published after it, also while the bridge
//! free-runs before the node's first command; the learner updates.
//!
//! Needs the workspace binaries (`cargo build --release -p egtqc_node -p sim_bridge -p
//! egtqc_cli --bins`; `cargo xtask test` builds them all).

use std::path::Path;
use std::time::Duration;

use egtqc_bag::BagReader;
use egtqc_core::checkpoint;
use egtqc_msgs::Observation;
use egtqc_node::online::wal::{Logged, WalFolder};
use egtqc_ros::topics;
use egtqc_tests::nodes::{robot_config, scratch, NodeProcess};
use egtqc_tests::test_domain_id;

const SECONDS: &str = "25";
/// How long the bridge runs before the node starts.
const FREE_RUN: Duration = Duration::from_secs(3);
/// Bridge steps after the node's first command within which the flood of the free run may
/// still cost a step its messages (see the walk below).
const SETTLE_STEPS: usize = 50;

#[test]
fn a_robot_file_with_a_reward_term_learns_the_bridges_rewards() {
    let tmp = scratch("robot-learning");
    let dir = tmp.path();
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/walker-walk");
    let robot = dir.join("robot.yaml");
    robot_config(&zoo, &robot);
    assert!(std::fs::read_to_string(&robot)
        .unwrap()
        .contains("reward: [task_reward]"));

    let domain = test_domain_id(93);
    let record = dir.join("bags");
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "dmc:walker-walk",
            "--fast",
            "--seed",
            "2",
            "--interfaces",
            "standard",
            "--record",
            record.to_str().unwrap(),
            "--duration",
            SECONDS,
        ],
        domain,
        dir,
    );
    // The robot is already running when the node comes up: until the node's first command
    // reaches it the bridge free-runs, publishing steps faster than the node takes them, and
    // no step's observation may mix two steps' messages.
    std::thread::sleep(FREE_RUN);
    let checkpoint = zoo.join("checkpoint");
    let autosave = dir.join("autosave");
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            checkpoint.to_str().unwrap(),
            "--duration",
            SECONDS,
            "--ros-args",
            "--params-file",
            robot.to_str().unwrap(),
            // The autosave (never due here) and its write-ahead log, and the exit save, go
            // to the scratch folder, never beside the zoo's checkpoint.
            "-p",
            &format!("autosave_dir:={}", autosave.display()),
            "-p",
            "autosave_seconds:=1000.0",
            "-p",
            &format!("save_directory:={}", dir.join("online").display()),
        ],
        domain,
        dir,
    );
    let bridge_exit = bridge.wait(Duration::from_secs(90));
    let node_exit = node.wait(Duration::from_secs(120));
    assert!(bridge_exit.status.success(), "{bridge_exit:?}");
    assert!(node_exit.status.success(), "{node_exit:?}");
    let summary = node_exit.policy_summary();
    assert!(summary.learner.updates > 0, "it learned: {summary:?}");

    // What the bridge published: each observation with the reward of the step before it,
    // and where its closed loop began (the first step after the node's first command; the
    // steps before it the bridge took on its own).
    let bag = BagReader::open(record.join("sim_bridge")).unwrap();
    let (mut published, mut closed_from) = (Vec::<Observation>::new(), None);
    for m in bag.messages(&[topics::OBSERVATION, topics::COMMANDS]) {
        if m.topic.name == topics::COMMANDS {
            closed_from.get_or_insert(published.len());
        } else {
            published.push(m.decode().unwrap());
        }
    }
    let closed_from = closed_from.expect("the node commanded the bridge");
    let origin = checkpoint::load_meta(&checkpoint).unwrap().model_checksum;
    let logged = WalFolder::of_autosave(&autosave).read(&origin).unwrap();
    let transitions: Vec<_> = logged.iter().filter_map(Logged::transition).collect();
    assert_eq!(transitions.len() as u64, summary.learner.transitions);
    let saved = summary.saved_checkpoint.clone().expect("the exit save");
    let online = checkpoint::load_meta(&saved).unwrap().online.unwrap();
    assert_eq!(
        online.transitions, summary.learner.transitions,
        "the summary counts the save"
    );
    assert!(transitions.len() > 500, "{} transitions", transitions.len());
    // Both streams are in time order: walk the bridge's along the learner's. The node's first
    // transitions can fall in the bridge's free run, which outpaces it: its publishers fail
    // fast once their windows are full of samples the node has not taken, and a step whose
    // `/reward` or `/tf` was dropped is assembled from the node's latest one, which is not
    // the step's (counted as torn). That lasts into the first steps of the closed loop,
    // until the windows drain; from then on every transition is exact.
    let settled_from = closed_from + SETTLE_STEPS;
    let (mut cursor, mut nonzero, mut free_run, mut torn) = (0, 0, 0, 0);
    for (i, t) in transitions.iter().enumerate() {
        let close = |o: &Observation| {
            o.observation.len() == t.next_obs.len()
                && o.observation
                    .iter()
                    .zip(&t.next_obs)
                    .all(|(a, b)| (*a as f32 - b).abs() <= 1e-6)
        };
        let found = published[cursor..]
            .iter()
            .position(close)
            .map(|at| cursor + at);
        let in_free_run = found.map_or(cursor < settled_from, |at| at < settled_from);
        let exact = found.filter(|at| t.reward == published[*at].reward as f32);
        match (exact, in_free_run) {
            (Some(at), _) => {
                free_run += usize::from(in_free_run);
                nonzero += usize::from(t.reward != 0.0);
                cursor = at + 1;
            }
            (None, true) => {
                torn += 1;
                cursor = found.map_or(cursor, |at| at + 1);
            }
            (None, false) => match found {
                Some(at) => panic!(
                    "transition {i}: reward {} where the bridge's step {:?} has {}",
                    t.reward, published[at], published[at].reward
                ),
                None => panic!("transition {i}: no bridge step ends in {t:?}"),
            },
        }
    }
    assert!(
        free_run + torn <= 2 * SETTLE_STEPS,
        "{free_run} transitions before the loop settled, {torn} torn"
    );
    assert!(
        nonzero * 2 > transitions.len(),
        "walker rewards are mostly > 0"
    );
    eprintln!(
        "robot file learning: {} transitions ({free_run} before the loop settled, {torn} torn \
         there), every other reward the bridge's ({nonzero} non-zero), {} updates, {} bridge \
         observations ({closed_from} before the first command)",
        transitions.len(),
        summary.learner.updates,
        published.len()
    );
}
