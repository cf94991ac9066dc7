//! A human takes over egtqc_policy through `~/intervention`: a scripted "human" (rclpy,
//! standing in for `ros2 topic pub` or a joystick node) publishes an action while the two
//! nodes run a pendulum, plus a few malformed messages. The human's action is what the robot
//! applies while it arrives, the steps are counted in the node's summary, the malformed ones
//! refused and counted, and the node's bag records the interventions beside the commands.
//!
//! Needs `cargo xtask provision` (rclpy venv, egtqc_msgs build) and the workspace binaries
//! (`cargo build --release --workspace --bins`).

use std::time::Duration;

use egtqc_bag::BagReader;
use egtqc_msgs::{Float64MultiArray, Observation};
use egtqc_tests::nodes::{scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::{test_domain_id, RosPeer};
use serde_json::json;

const DISCOVERY: Duration = Duration::from_secs(20);
/// The human's action: inside the pendulum's bounds (±2), so it goes out unchanged.
const HUMAN: f64 = 1.75;
const INTERVENTION: &str = "/egtqc_policy/intervention";
const ARRAY: &str = "std_msgs/msg/Float64MultiArray";

#[test]
fn a_scripted_human_takes_over_and_is_counted_and_recorded() {
    let domain = test_domain_id(41);
    let tmp = scratch("intervention");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    let record = dir.join("session");
    let (rec, ckpt) = (record.to_str().unwrap(), checkpoint.to_str().unwrap());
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
            "--ros-args",
            "-p",
            "deterministic:=true",
            "-p",
            "intervention_timeout:=0.3",
        ],
        domain,
        dir,
    );
    let peer = RosPeer::for_test(domain);
    // Malformed first: two values for a one-dimensional action (NaN cannot be written in the
    // peer's JSON; the core's unit tests refuse it).
    peer.publish(
        INTERVENTION,
        ARRAY,
        &json!({"data": [1.0, 2.0]}),
        20.0,
        10,
        DISCOVERY,
    )
    .unwrap_or_else(|e| panic!("{e}\nnode log:\n{}", node.logs()));
    peer.publish(
        INTERVENTION,
        ARRAY,
        &json!({ "data": [HUMAN] }),
        20.0,
        40,
        DISCOVERY,
    )
    .unwrap_or_else(|e| panic!("{e}\nnode log:\n{}", node.logs()));
    let bridge = bridge.wait(Duration::from_secs(40));
    let node = node.wait(Duration::from_secs(40));
    assert!(
        bridge.status.success() && node.status.success(),
        "{bridge:?}\n{node:?}"
    );
    let n = node.policy_summary();
    let c = n.counters;
    eprintln!("{c:?}");
    // Counted: steps commanded by the human, and the refused messages.
    assert!(c.interventions >= 10, "{c:?}\n{}", node.stderr);
    assert!(c.rejected_interventions >= 1, "{c:?}");
    assert!(
        c.commands > c.interventions,
        "the policy commanded too: {c:?}"
    );
    // The transitions were stored as usual.
    assert!(n.learner.transitions > c.interventions, "{n:?}");
    assert!(
        node.stderr.contains("a human took over the commands"),
        "{}",
        node.stderr
    );

    // The node's bag: the interventions it took, and the commands it sent for them.
    let bag = BagReader::open(record.join("egtqc_policy")).unwrap();
    let taken: Vec<Float64MultiArray> = bag
        .messages(&[INTERVENTION])
        .map(|m| m.decode::<Float64MultiArray>().unwrap())
        .collect();
    assert!(!taken.is_empty() && taken.len() <= 40, "{}", taken.len());
    assert!(taken.iter().all(|m| m.data == [HUMAN]), "only good ones");
    let human_commands = bag
        .messages(&["/sim_bridge/commands"])
        .map(|m| m.decode::<Float64MultiArray>().unwrap())
        .filter(|m| m.data == [HUMAN])
        .count() as u64;
    assert!(human_commands >= c.interventions, "{human_commands} {c:?}");

    // The robot applied the human's action (what the learner learns from).
    let bag = BagReader::open(record.join("sim_bridge")).unwrap();
    let applied = bag
        .messages(&["/sim_bridge/observation"])
        .map(|m| m.decode::<Observation>().unwrap())
        .filter(|o| o.applied_action == [HUMAN])
        .count();
    assert!(
        applied >= 10,
        "{applied} observations applied the human's action"
    );

    // `bag eval` of the session counts the human's steps per episode from the recorded
    // take-over messages and the node's timeout (0.3 s here): the node's own count, up to the
    // steps at a take-over's edge, whose observation and message reached the two recorders
    // in the other order than they reached the node.
    let json = egtqc_tests::nodes::bag_eval_json(
        &record,
        &["--task", "pendulum", "--intervention-timeout", "0.3"],
    );
    let per_episode: Vec<u64> = json["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            e["interventions"]
                .as_u64()
                .expect("the session recorded the topic")
        })
        .collect();
    let counted: u64 = per_episode.iter().sum();
    eprintln!(
        "bag eval: {counted} human steps over {} episodes {per_episode:?}; the node counted {}",
        per_episode.len(),
        c.interventions
    );
    assert!(
        counted.abs_diff(c.interventions) <= 2,
        "bag eval {counted}, node {}",
        c.interventions
    );
}
