//! A policy trained with `train.time_feature` and `train.action_repeat = 2`, served by
//! egtqc_policy to sim_bridge over DDS, on egtqc's own messages and through a robot file on
//! standard interfaces: the bridge runs the plain task and knows nothing of either, the node
//! appends the time left to each policy step's observation and holds each action for two
//! robot steps (`egtqc_node::policy_steps`). So the bridge is commanded on every step it
//! takes, the node rejects none of its observations (they have the robot's size, one less
//! than the policy's input), and the learner takes one transition per two robot steps.
//!
//! Needs `cargo xtask provision` and the workspace binaries, as `nodes.rs`.

use std::time::Duration;

use std::path::{Path, PathBuf};

use egtqc_summary::{BridgeSummary, PolicySummary};
use egtqc_tests::nodes::{bag_eval_json, robot_config, scratch, train_checkpoint, NodeProcess};
use egtqc_tests::test_domain_id;

/// `task` trained 300 steps with the time feature and action repeat 2 into `dir/train`.
fn wrapped(task: &str, dir: &Path) -> PathBuf {
    let run = dir.join("run.toml");
    std::fs::write(
        &run,
        format!(
            "[train]\ntask = \"{task}\"\nsteps = 300\nseed = 1\nlearning_starts = 100\n\
             time_feature = true\naction_repeat = 2\n"
        ),
    )
    .unwrap();
    let args = [std::ffi::OsStr::new("--config"), run.as_os_str()];
    train_checkpoint(&dir.join("train"), &args)
}

#[test]
fn a_time_feature_and_action_repeat_policy_is_served_to_the_bridge() {
    let tmp = scratch("wrappers");
    let dir = tmp.path();
    let checkpoint = wrapped("pendulum", dir);
    let (b, n) = serve("pendulum", &checkpoint, &[], &[], 107, dir);
    check(&b, &n, 200);
}

/// The bridge's recording of the policy served deterministically with learning off, judged
/// by `bag eval --policy`: on its policy steps (one per two recorded steps), where the
/// recorded commands are the checkpoint's own. Only steps before the node was up differ (the
/// bridge's watchdog zeros, and the blocks of the episode then in progress, which the node
/// began where it came in): each differs by at most 4 (the torque's range).
#[test]
fn a_served_time_feature_and_action_repeat_session_is_judged_on_its_policy_steps() {
    let tmp = scratch("wrappers-bag-eval");
    let dir = tmp.path();
    let checkpoint = wrapped("pendulum", dir);
    let record = dir.join("session");
    let (b, n) = serve(
        "pendulum",
        &checkpoint,
        &["--record", record.to_str().unwrap()],
        &[
            "--ros-args",
            "-p",
            "deterministic:=true",
            "-p",
            "learning:=false",
        ],
        111,
        dir,
    );
    assert_eq!(n.counters.rejected_observations, 0, "{n:?}");
    let json = bag_eval_json(
        &record.join("sim_bridge"),
        &["--policy", checkpoint.to_str().unwrap()],
    );
    let d = &json["policy"]["divergence"];
    let samples = d["samples"].as_u64().unwrap();
    let recorded: u64 = json["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["length"].as_u64().unwrap())
        .sum();
    // One sample per two recorded transitions, but for blocks an episode or the recording
    // ended inside, and the pairs split where the node came in.
    assert!(
        samples * 2 <= recorded && samples * 2 + 2 * b.episodes + 4 >= recorded,
        "{samples} policy steps of {recorded} recorded transitions: {b:?}"
    );
    assert!(samples >= 1000, "{samples}");
    let differing = d["overall"].as_f64().unwrap() * samples as f64;
    let before_node = (b.watchdog_steps + 100) as f64;
    eprintln!(
        "{samples} policy steps of {recorded} recorded transitions; Σ|served − policy| \
         {differing:.6}; {} watchdog steps",
        b.watchdog_steps
    );
    assert!(
        differing <= 4.0 * before_node,
        "Σ|served − policy| {differing} over {samples} policy steps ({b:?})"
    );
}

#[test]
fn a_time_feature_and_action_repeat_policy_is_served_through_a_robot_file() {
    let tmp = scratch("wrappers-robot-file");
    let dir = tmp.path();
    let checkpoint = wrapped("dmc:hopper-stand", dir);
    // The file is the hopper's own: its observation terms add up to the robot's 15 values.
    let robot = robot_config(&checkpoint, &dir.join("robot.yaml"));
    let robot = robot.to_str().unwrap();
    let (b, n) = serve(
        "dmc:hopper-stand",
        &checkpoint,
        &["--interfaces", "standard"],
        &["--ros-args", "--params-file", robot],
        109,
        dir,
    );
    check(&b, &n, 1000);
}

/// Serves `checkpoint` of `task` for 15 s to a lockstep bridge (`bridge_args` added), the
/// node with `node_args` added; both summaries.
fn serve(
    task: &str,
    checkpoint: &Path,
    bridge_args: &[&str],
    node_args: &[&str],
    salt: u16,
    dir: &Path,
) -> (BridgeSummary, PolicySummary) {
    let domain = test_domain_id(salt);
    let ckpt = checkpoint.to_str().unwrap();
    // Lockstep: the bridge steps once commanded, or after its watchdog's timeout with zeros
    // (before the node is up); so steps the node failed to answer (holds it missed) would
    // show as watchdog steps.
    let mut args = vec!["--task", task, "--fast", "--duration", "15"];
    args.extend_from_slice(bridge_args);
    let bridge = NodeProcess::spawn("sim_bridge", &args, domain, dir);
    let mut args = vec!["--checkpoint", ckpt, "--duration", "15"];
    args.extend_from_slice(node_args);
    let node = NodeProcess::spawn("egtqc_node", &args, domain, dir);
    let bridge = bridge.wait(Duration::from_secs(40));
    let node = node.wait(Duration::from_secs(40));
    assert!(
        bridge.status.success() && node.status.success(),
        "{bridge:?}\n{node:?}"
    );
    (bridge.bridge_summary(), node.policy_summary())
}

/// Every step commanded once the node was up, none refused, one transition per two steps of
/// episodes of `length` steps.
fn check(b: &BridgeSummary, n: &PolicySummary, length: u64) {
    // Whole episodes went by, every step commanded once the node was up.
    assert!(b.steps >= 2 * length && b.episodes >= 2, "{b:?}");
    assert!(
        b.commands_accepted + b.watchdog_steps + 2 >= b.steps,
        "{b:?}"
    );
    assert!(b.watchdog_steps * 10 < b.steps, "{b:?}");
    assert_eq!(n.counters.rejected_observations, 0, "{n:?}");
    assert!(
        n.counters.commands + b.watchdog_steps + 2 >= b.steps,
        "{n:?}\n{b:?}"
    );
    // One transition per two robot steps, whatever the learner kept or dropped.
    let learned = n.learner.transitions + n.learner.dropped_transitions;
    let seen = n.counters.observations;
    assert!(
        learned * 2 <= seen && learned * 2 + 2 * b.episodes + 4 >= seen,
        "{learned} transitions of {seen} observations: {n:?}"
    );
}
