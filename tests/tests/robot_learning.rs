//! Online learning through a robot file: the zoo walker served on sim_bridge's standard
//! interfaces (`/joint_states`, `/tf`, `/sensors/*`, `/reward`, commands on
//! `/effort_controller/commands`), learning. Every transition the node hands its learner
//! (read back from its write-ahead log) carries the reward of the step the bridge took,
//! exactly, and ends in the observation the bridge published after it; the learner updates.
//!
//! Needs the workspace binaries (`cargo build --release -p egtqc_node -p sim_bridge -p
//! egtqc_cli --bins`; `cargo xtask test` builds them all).

use std::path::Path;
use std::time::Duration;

use egtqc_bag::BagReader;
use egtqc_core::checkpoint;
use egtqc_msgs::Observation;
use egtqc_node::online::wal::{Logged, WalFolder};
use egtqc_tests::nodes::{robot_config, scratch, NodeProcess};
use egtqc_tests::test_domain_id;

const SECONDS: &str = "25";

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

    // What the bridge published: each observation with the reward of the step before it.
    let bag = BagReader::open(record.join("sim_bridge")).unwrap();
    let published: Vec<Observation> = bag
        .messages(&["/sim_bridge/observation"])
        .map(|m| m.decode().unwrap())
        .collect();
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
    // Both streams are in time order: walk the bridge's along the learner's.
    let (mut cursor, mut nonzero) = (0, 0);
    for (i, t) in transitions.iter().enumerate() {
        let close = |o: &Observation| {
            o.observation.len() == t.next_obs.len()
                && o.observation
                    .iter()
                    .zip(&t.next_obs)
                    .all(|(a, b)| (*a as f32 - b).abs() <= 1e-6)
        };
        let at = published[cursor..]
            .iter()
            .position(close)
            .unwrap_or_else(|| panic!("transition {i}: no bridge step ends in {t:?}"));
        cursor += at;
        let step = &published[cursor];
        assert_eq!(
            t.reward, step.reward as f32,
            "transition {i} (bridge step {step:?})"
        );
        nonzero += usize::from(t.reward != 0.0);
        cursor += 1;
    }
    assert!(
        nonzero * 2 > transitions.len(),
        "walker rewards are mostly > 0"
    );
    eprintln!(
        "robot file learning: {} transitions, every reward the bridge's ({nonzero} non-zero), \
         {} updates, {} bridge observations",
        transitions.len(),
        summary.learner.updates,
        published.len()
    );
}
