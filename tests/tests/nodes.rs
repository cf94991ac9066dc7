//! The two nodes as a ROS 2 user meets them: rclpy (standing in for `ros2 topic`, `ros2
//! service`, `ros2 param`) sees them with the right names and types, reads `/joint_states`,
//! drives the simulator with commands, calls `get_action`, sets parameters; and the two nodes
//! together run episodes while the policy keeps learning.
//!
//! Needs `cargo xtask provision` (rclpy venv, egtqc_msgs build) and the workspace binaries
//! (`cargo build --release --workspace --bins`); `cargo xtask test` does both.

use std::path::Path;
use std::time::Duration;

use egtqc_tests::nodes::{scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::{test_domain_id, RosPeer};
use serde_json::{json, Value};

const DISCOVERY: Duration = Duration::from_secs(20);

fn diagnostic_value(array: &Value, key: &str) -> Option<String> {
    array["status"].as_array()?.iter().find_map(|s| {
        s["values"].as_array()?.iter().find_map(|kv| {
            (kv["key"] == key).then(|| kv["value"].as_str().unwrap_or_default().to_string())
        })
    })
}

#[test]
fn sim_bridge_behaves_like_a_robot_driver() {
    let domain = test_domain_id(11);
    let tmp = scratch("nodes-bridge");
    let dir = tmp.path();
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &["--task", "pendulum", "--duration", "90"],
        domain,
        dir,
    );
    let peer = RosPeer::for_test(domain);

    bridge_graph(&peer, &bridge);
    bridge_joint_states(&peer);
    bridge_applies_commands(&peer);
    bridge_rejects_wrong_lengths(&peer);
    bridge_parameters(&peer);
    bridge_reset(&peer);

    // SIGTERM: a clean exit with the run summary.
    let exit = bridge.terminate(Duration::from_secs(10));
    assert!(exit.status.success(), "{exit:?}");
    let summary = exit.bridge_summary();
    assert!(summary.commands_accepted >= 30, "{summary:?}");
    assert!(summary.commands_rejected >= 1, "{summary:?}");
    assert!(
        summary.episodes >= 1,
        "the reset started an episode: {summary:?}"
    );
}

/// `ros2 node list`, `ros2 topic list -t`, `ros2 service list -t` against the bridge.
fn bridge_graph(peer: &RosPeer, bridge: &NodeProcess) {
    let graph = peer
        .graph(
            &["/sim_bridge"],
            &[
                "/joint_states:sensor_msgs/msg/JointState",
                "/sim_bridge/observation:egtqc_msgs/msg/Observation",
                "/clock:rosgraph_msgs/msg/Clock",
                "/sim_bridge/commands:std_msgs/msg/Float64MultiArray",
                "/diagnostics:diagnostic_msgs/msg/DiagnosticArray",
            ],
            &["/sim_bridge/reset:std_srvs/srv/Trigger"],
            DISCOVERY,
        )
        .unwrap_or_else(|e| panic!("{e}\nbridge log:\n{}", bridge.logs()));
    assert!(graph["nodes"].to_string().contains("sim_bridge"), "{graph}");
}

/// `ros2 topic echo /joint_states`: the pendulum's one joint, at the control rate.
fn bridge_joint_states(peer: &RosPeer) {
    let echo = peer
        .start_echo("/joint_states", "sensor_msgs/msg/JointState", 3, DISCOVERY)
        .unwrap();
    let joints = RosPeer::messages(echo, DISCOVERY * 2).unwrap();
    assert_eq!(joints.len(), 3);
    assert_eq!(joints[0]["name"], json!(["pendulum"]));
    assert_eq!(joints[0]["position"].as_array().unwrap().len(), 1);
}

/// `ros2 topic pub /sim_bridge/commands ...`: the command shows up as the applied action.
fn bridge_applies_commands(peer: &RosPeer) {
    let echo = peer
        .start_echo(
            "/sim_bridge/observation",
            "egtqc_msgs/msg/Observation",
            30,
            DISCOVERY,
        )
        .unwrap();
    peer.publish(
        "/sim_bridge/commands",
        "std_msgs/msg/Float64MultiArray",
        &json!({"data": [1.25]}),
        20.0,
        30,
        DISCOVERY,
    )
    .unwrap();
    let observations = RosPeer::messages(echo, DISCOVERY * 2).unwrap();
    assert!(
        observations
            .iter()
            .any(|o| o["applied_action"] == json!([1.25])),
        "no observation applied the published command: {:?}",
        observations
            .iter()
            .map(|o| &o["applied_action"])
            .collect::<Vec<_>>()
    );
    assert!(observations
        .iter()
        .all(|o| o["observation"].as_array().unwrap().len() == 3));
}

/// Wrong-length commands are rejected and counted in /diagnostics.
fn bridge_rejects_wrong_lengths(peer: &RosPeer) {
    peer.publish(
        "/sim_bridge/commands",
        "std_msgs/msg/Float64MultiArray",
        &json!({"data": [1.0, 2.0]}),
        20.0,
        3,
        DISCOVERY,
    )
    .unwrap();
    let echo = peer
        .start_echo(
            "/diagnostics",
            "diagnostic_msgs/msg/DiagnosticArray",
            2,
            DISCOVERY,
        )
        .unwrap();
    let diagnostics = RosPeer::messages(echo, DISCOVERY * 2).unwrap();
    let last = diagnostics.last().unwrap();
    let rejected: u64 = diagnostic_value(last, "commands_wrong_length")
        .unwrap()
        .parse()
        .unwrap();
    assert!(rejected >= 1, "{last}");
    // `byte` fields come through rclpy as one-byte `bytes`, which the peer prints as [n].
    let level = &last["status"][0]["level"];
    assert!(
        *level == json!([1]) || *level == json!(1),
        "WARN after rejected commands: {last}"
    );
}

/// `ros2 param get/set`, a value of the wrong type refused.
fn bridge_parameters(peer: &RosPeer) {
    let realtime = peer
        .param_get("/sim_bridge", "realtime", DISCOVERY)
        .unwrap();
    assert_eq!(realtime["value"], json!(true), "{realtime}");
    let set = peer
        .param_set(
            "/sim_bridge",
            "command_timeout",
            &json!(2.0),
            None,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(set["successful"], json!(true), "{set}");
    let bad = peer
        .param_set(
            "/sim_bridge",
            "command_timeout",
            &json!("soon"),
            None,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(
        bad["successful"],
        json!(false),
        "a string for a double parameter: {bad}"
    );
    let got = peer
        .param_get("/sim_bridge", "command_timeout", DISCOVERY)
        .unwrap();
    assert_eq!(got["value"], json!(2.0), "{got}");
}

/// `ros2 service call /sim_bridge/reset std_srvs/srv/Trigger`.
fn bridge_reset(peer: &RosPeer) {
    let reset = peer
        .call(
            "/sim_bridge/reset",
            "std_srvs/srv/Trigger",
            &json!({}),
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(reset["data"]["success"], json!(true), "{reset}");
    assert!(
        reset["data"]["message"]
            .as_str()
            .unwrap()
            .contains("episode"),
        "{reset}"
    );
}

#[test]
fn policy_node_serves_actions_and_parameters() {
    let domain = test_domain_id(12);
    let tmp = scratch("nodes-policy");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    let ckpt = checkpoint.to_str().unwrap();
    let record = dir.join("session");
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            ckpt,
            "--duration",
            "90",
            "--record",
            record.to_str().unwrap(),
        ],
        domain,
        dir,
    );
    let peer = RosPeer::for_test(domain);

    policy_graph(&peer, &node);
    policy_get_action(&peer);
    policy_parameters(&peer);
    policy_saves_checkpoint(&peer, &checkpoint);

    let exit = node.terminate(Duration::from_secs(10));
    assert!(exit.status.success(), "{exit:?}");
    let summary = exit.policy_summary().counters;
    assert_eq!(summary.rejected_requests, 1, "{summary:?}");
    // No simulator was running: the watchdog noticed and commanded zeros, and the bag holds
    // every one of them (a bag shows each command the robot was sent, the policy's or not).
    assert!(summary.watchdog_events >= 1, "{summary:?}");
    let zeros = summary.safe_commands;
    assert!(zeros >= 1, "{summary:?}");
    assert_eq!(summary.commands, 0, "{summary:?}");
    let bag = egtqc_bag::BagReader::open(record.join("egtqc_policy")).unwrap();
    let recorded = bag
        .topic("/sim_bridge/commands")
        .map_or(0, |t| t.message_count);
    assert_eq!(recorded, zeros, "{summary:?}");
}

/// The node's topics and services as `ros2 topic list -t` / `ros2 service list -t` show them.
fn policy_graph(peer: &RosPeer, node: &NodeProcess) {
    peer.graph(
        &["/egtqc_policy"],
        &[
            "/egtqc_policy/status:egtqc_msgs/msg/LearnerStatus",
            "/sim_bridge/commands:std_msgs/msg/Float64MultiArray",
            "/sim_bridge/observation:egtqc_msgs/msg/Observation",
            "/diagnostics:diagnostic_msgs/msg/DiagnosticArray",
        ],
        &[
            "/egtqc_policy/get_action:egtqc_msgs/srv/GetAction",
            "/egtqc_policy/save_checkpoint:std_srvs/srv/Trigger",
        ],
        DISCOVERY,
    )
    .unwrap_or_else(|e| panic!("{e}\nnode log:\n{}", node.logs()));
}

/// `get_action`: a valid request gets an action inside Pendulum's torque bounds and the
/// truncated return distribution (N·(M − d) = 2·(25 − 2) = 46 atoms with the default learner),
/// sorted; deterministic twice gives the same action; a malformed request gets an error
/// response, and the node keeps serving.
fn policy_get_action(peer: &RosPeer) {
    let request =
        json!({"observation": [1.0, 0.0, 0.0], "desired_goal": [], "deterministic": true});
    let r = peer
        .call(
            "/egtqc_policy/get_action",
            "egtqc_msgs/srv/GetAction",
            &request,
            DISCOVERY,
        )
        .unwrap();
    let data = &r["data"];
    assert_eq!(data["success"], json!(true), "{r}");
    let action = data["action"].as_array().unwrap();
    assert_eq!(action.len(), 1);
    assert!(action[0].as_f64().unwrap().abs() <= 2.0);
    let atoms: Vec<f64> = data["return_atoms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_f64().unwrap())
        .collect();
    assert_eq!(atoms.len(), 46);
    assert!(atoms.windows(2).all(|w| w[0] <= w[1]));
    let mean = atoms.iter().sum::<f64>() / atoms.len() as f64;
    assert!((data["return_mean"].as_f64().unwrap() - mean).abs() < 1e-6 * mean.abs().max(1.0));
    assert_eq!(data["policy_version"], json!(1));

    // Deterministic twice gives the same action.
    let again = peer
        .call(
            "/egtqc_policy/get_action",
            "egtqc_msgs/srv/GetAction",
            &request,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(again["data"]["action"], data["action"]);

    // A malformed request gets an error response, and the node keeps serving.
    let bad = json!({"observation": [1.0], "desired_goal": [], "deterministic": true});
    let r = peer
        .call(
            "/egtqc_policy/get_action",
            "egtqc_msgs/srv/GetAction",
            &bad,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(r["data"]["success"], json!(false), "{r}");
    assert!(
        r["data"]["message"].as_str().unwrap().contains("expects 3"),
        "{r}"
    );
}

/// Parameters: learning can be switched (and the pause shows in status); the checkpoint path
/// is read-only; a fraction above 1 is refused; every parameter is listed.
fn policy_parameters(peer: &RosPeer) {
    let set = peer
        .param_set("/egtqc_policy", "learning", &json!(false), None, DISCOVERY)
        .unwrap();
    assert_eq!(set["successful"], json!(true), "{set}");
    let ro = peer
        .param_set(
            "/egtqc_policy",
            "checkpoint",
            &json!("/elsewhere"),
            None,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(ro["successful"], json!(false), "{ro}");
    let bad = peer
        .param_set(
            "/egtqc_policy",
            "rollback_fraction",
            &json!(1.5),
            None,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(bad["successful"], json!(false), "a fraction above 1: {bad}");
    let names = peer.param_list("/egtqc_policy", DISCOVERY).unwrap();
    for p in [
        "checkpoint",
        "deterministic",
        "learning",
        "updates_per_step",
        "watchdog_timeout",
        "action_low",
        "action_high",
        "rollback",
        "rollback_fraction",
        "rollback_window",
        "max_action_rate",
        "adaptive_updates",
        "recent_fraction",
        "recent_window",
        "freeze_normalization",
    ] {
        assert!(names.iter().any(|n| n == p), "{p} missing from {names:?}");
    }
    let echo = peer
        .start_echo(
            "/egtqc_policy/status",
            "egtqc_msgs/msg/LearnerStatus",
            2,
            DISCOVERY,
        )
        .unwrap();
    let status = RosPeer::messages(echo, DISCOVERY * 2).unwrap();
    assert_eq!(
        status.last().unwrap()["learning"],
        json!(false),
        "{status:?}"
    );
    // The pause is counted in status, next to the learner's backlog.
    assert_eq!(status.last().unwrap()["pauses"], json!(1), "{status:?}");
    assert_eq!(
        status.last().unwrap()["update_backlog"],
        json!(0),
        "{status:?}"
    );
}

/// `save_checkpoint` writes a loadable checkpoint next to the served one.
fn policy_saves_checkpoint(peer: &RosPeer, checkpoint: &Path) {
    let saved = peer
        .call(
            "/egtqc_policy/save_checkpoint",
            "std_srvs/srv/Trigger",
            &json!({}),
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(saved["data"]["success"], json!(true), "{saved}");
    let online = checkpoint.with_file_name("checkpoint-online");
    assert!(online.join("meta.json").is_file() && online.join("model.safetensors").is_file());
}

#[test]
fn closed_loop_learns_online_and_records() {
    let domain = test_domain_id(13);
    let tmp = scratch("nodes-loop");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    let record = dir.join("session");
    let rec = record.to_str().unwrap();
    let ckpt = checkpoint.to_str().unwrap();
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "pendulum",
            "--duration",
            "25",
            "--record",
            rec,
            "--ros-args",
            "-p",
            "real_time_factor:=4.0",
        ],
        domain,
        dir,
    );
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            ckpt,
            "--duration",
            "25",
            "--record",
            rec,
            "--sync-interval",
            "20",
        ],
        domain,
        dir,
    );
    let peer = RosPeer::for_test(domain);
    let echo = peer
        .start_echo(
            "/egtqc_policy/status",
            "egtqc_msgs/msg/LearnerStatus",
            40,
            Duration::from_secs(40),
        )
        .unwrap();
    let status = RosPeer::messages(echo, Duration::from_secs(60)).unwrap();
    let bridge = bridge.wait(Duration::from_secs(30));
    let node = node.wait(Duration::from_secs(30));
    assert!(
        bridge.status.success() && node.status.success(),
        "{bridge:?}\n{node:?}"
    );
    let (b, n) = (bridge.bridge_summary(), node.policy_summary());

    // Actions kept flowing: the bridge applied the node's commands on most steps.
    let steps = b.steps;
    assert!(steps > 200, "{b:?}");
    assert!(b.commands_accepted * 2 > steps, "{b:?}");
    // And the learner learned from them: updates grew while serving, new weights went live.
    let updates: Vec<u64> = status
        .iter()
        .map(|s| s["updates"].as_u64().unwrap())
        .collect();
    assert!(
        updates.last() > updates.first(),
        "updates did not grow: {updates:?}"
    );
    assert!(n.policy_version > 1, "{n:?}");
    // The node scored the episodes it saw, from the observation stream.
    let episodes = status.last().unwrap()["episodes"].as_u64().unwrap();
    assert!(episodes >= 1, "{:?}", status.last());
    assert!(n.learner.transitions > 100, "{n:?}");

    // Both sessions were recorded into bags in the record folder.
    assert!(b.recorded_messages > steps, "{b:?}");
    assert!(n.recorded_messages > 10, "{n:?}");
    for sub in ["sim_bridge", "egtqc_policy"] {
        assert!(
            record.join(sub).join("metadata.yaml").is_file(),
            "{sub} bag not finished"
        );
    }
}
