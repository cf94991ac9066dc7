//! A gamepad takes over through the robot file: `robot.intervention` maps `sensor_msgs/Joy`
//! axes to the action, with an enable button as deadman switch. The zoo walker runs through
//! standard interfaces (`sim_bridge --interfaces standard`, the file `egtqc robot-config`
//! writes, plus the mapping); an rclpy "joy driver" publishes with the button held, then
//! released, then messages too short for the mapping. While the button is held the node
//! commands the mapped action (recorded as its take-over messages, counted as interventions);
//! released, the policy commands again; the short ones are refused and counted.
//!
//! Needs `cargo xtask provision` (rclpy venv) and the workspace binaries
//! (`cargo build --release --workspace --bins`).

use std::path::Path;
use std::time::Duration;

use egtqc_bag::BagReader;
use egtqc_msgs::Float64MultiArray;
use egtqc_tests::nodes::{robot_config, scratch, NodeProcess};
use egtqc_tests::{test_domain_id, RosPeer};
use serde_json::json;

const DISCOVERY: Duration = Duration::from_secs(20);
const JOY: &str = "sensor_msgs/msg/Joy";
/// The gamepad's axes: one per walker actuator (six), and a seventh nobody maps.
const AXES: [f64; 7] = [0.5, -0.5, 1.0, 0.0, 0.25, -1.0, 0.75];
/// `robot.intervention.scale`: the action is half the stick.
const SCALE: f64 = 0.5;

#[test]
fn a_gamepad_mapped_in_the_robot_file_takes_over_while_its_button_is_held() {
    let domain = test_domain_id(43);
    let tmp = scratch("joy-intervention");
    let dir = tmp.path();
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/walker-walk");
    let robot = robot_config(&zoo, &dir.join("robot.yaml"));
    let mut text = std::fs::read_to_string(&robot).unwrap();
    text.push_str(&format!(
        "      intervention: {{topic: /joy, axes: [0, 1, 2, 3, 4, 5], scale: {SCALE}, \
         enable_button: 2}}\n"
    ));
    std::fs::write(&robot, text).unwrap();
    let record = dir.join("session");
    let rec = record.to_str().unwrap();
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "dmc:walker-walk",
            "--interfaces",
            "standard",
            "--duration",
            "25",
        ],
        domain,
        dir,
    );
    let checkpoint = zoo.join("checkpoint");
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            checkpoint.to_str().unwrap(),
            "--duration",
            "25",
            "--record",
            rec,
            "--ros-args",
            "--params-file",
            robot.to_str().unwrap(),
            "-p",
            "learning:=false",
            "-p",
            "deterministic:=true",
            "-p",
            "save_on_exit:=false",
            "-p",
            "autosave_seconds:=0",
            "-p",
            "intervention_timeout:=0.3",
        ],
        domain,
        dir,
    );
    let peer = RosPeer::for_test(domain);
    let pad = |buttons: [i32; 3], axes: &[f64]| json!({ "axes": axes, "buttons": buttons });
    let publish = |msg: &serde_json::Value, count: usize| {
        peer.publish("/joy", JOY, msg, 20.0, count, DISCOVERY)
            .unwrap_or_else(|e| panic!("{e}\nnode log:\n{}", node.logs()));
    };
    publish(&pad([0, 0, 1], &AXES), 40);
    publish(&pad([0, 0, 0], &AXES), 20);
    publish(&pad([0, 0, 1], &AXES[..3]), 5);
    let bridge = bridge.wait(Duration::from_secs(60));
    let node = node.wait(Duration::from_secs(60));
    assert!(
        bridge.status.success() && node.status.success(),
        "{bridge:?}\n{node:?}"
    );
    let c = node.policy_summary().counters;
    eprintln!("{c:?}");
    assert!(c.interventions >= 10, "{c:?}\n{}", node.stderr);
    assert!(c.rejected_interventions >= 1, "the short messages: {c:?}");
    assert!(
        c.commands > c.interventions,
        "the policy commanded too: {c:?}"
    );
    assert!(
        node.stderr.contains("a human took over the commands"),
        "{}",
        node.stderr
    );
    // The node's bag holds the take-over as the mapped action: the first six axes, halved;
    // nothing of the released button's messages or the short ones.
    let mapped: Vec<f64> = AXES[..6].iter().map(|a| a * SCALE).collect();
    let bag = BagReader::open(record.join("egtqc_policy")).unwrap();
    let taken: Vec<Float64MultiArray> = bag
        .messages(&["/egtqc_policy/intervention"])
        .map(|m| m.decode::<Float64MultiArray>().unwrap())
        .collect();
    assert!(
        !taken.is_empty() && taken.len() <= 40,
        "{} taken",
        taken.len()
    );
    assert!(taken.iter().all(|m| m.data == mapped), "{:?}", taken[0]);
    // And it sent the commands for them (recorded in task units, whatever the outputs).
    let human_commands = bag
        .messages(&["/sim_bridge/commands"])
        .map(|m| m.decode::<Float64MultiArray>().unwrap())
        .filter(|m| m.data == mapped)
        .count() as u64;
    assert!(human_commands >= c.interventions, "{human_commands} {c:?}");
}
