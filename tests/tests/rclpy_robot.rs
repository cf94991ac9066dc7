//! A robot driver that is not ours: an rclpy peer (Fast DDS, the Kilted wheels) publishes
//! `sensor_msgs/JointState` and `sensor_msgs/Imu` as a ros2_control robot's drivers would,
//! and the policy node, reading it through a robot file, sends its commands back on the
//! forward command controller's topic, which the peer receives. (No `/tf` here: the Kilted
//! wheels have no `tf2_msgs`.) Needs `cargo xtask provision` and the workspace binaries.

use std::time::Duration;

use egtqc_tests::nodes::{scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::{test_domain_id, RosPeer};
use serde_json::json;

/// A Pendulum policy's three inputs from two joints and one IMU rate: the wiring a real
/// robot's file has, whatever the values mean to this checkpoint.
const ROBOT_FILE: &str = "egtqc_policy:
  ros__parameters:
    robot:
      observation: [arm, rate]
      outputs: [effort]
      arm: {type: joint_position, joints: [shoulder, elbow]}
      rate: {type: imu_angular_velocity, topic: /imu, indices: [2]}
      effort: {type: forward_command, controller: effort_controller, joints: [shoulder]}
";

const STEPS: usize = 60;

#[test]
fn an_rclpy_robot_driver_gets_the_policys_commands_back() {
    let tmp = scratch("rclpy-robot");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("run"));
    let robot = dir.join("robot.yaml");
    std::fs::write(&robot, ROBOT_FILE).unwrap();
    let domain = test_domain_id(95);
    let peer = RosPeer::for_test(domain);
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            checkpoint.to_str().unwrap(),
            "--duration",
            "60",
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
            "autosave_seconds:=0.0",
        ],
        domain,
        dir,
    );
    let limit = Duration::from_secs(40);
    let echo = peer
        .start_echo(
            "/effort_controller/commands",
            "std_msgs/msg/Float64MultiArray",
            STEPS / 2,
            limit,
        )
        .unwrap();
    let imu = json!({
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "imu_link"},
        "orientation": {"w": 1.0},
        "angular_velocity": {"z": 0.3},
    });
    let imu = peer
        .spawn(&[
            "pub",
            "/imu",
            "sensor_msgs/msg/Imu",
            &imu.to_string(),
            "--rate",
            "50",
            "--count",
            &(STEPS * 3).to_string(),
            "--timeout",
            "30",
        ])
        .unwrap();
    let joints = json!({
        "header": {"stamp": {"sec": 0, "nanosec": 0}},
        "name": ["elbow", "shoulder"],
        "position": [-0.2, 0.1],
        "velocity": [0.0, 0.0],
        "effort": [0.0, 0.0],
    });
    peer.publish(
        "/joint_states",
        "sensor_msgs/msg/JointState",
        &joints,
        20.0,
        STEPS,
        Duration::from_secs(30),
    )
    .unwrap();
    let commands = RosPeer::messages(echo, limit).unwrap();
    let _ = imu.wait(limit);
    let exit = node.terminate(Duration::from_secs(30));
    assert!(exit.status.success(), "{exit:?}");
    let summary = exit.policy_summary();

    assert!(
        commands.len() >= STEPS / 2,
        "{} commands heard",
        commands.len()
    );
    // Before the first joint state the watchdog holds the robot with zeros; then the same
    // input every step and a deterministic policy: the same command each time.
    let values: Vec<f64> = commands
        .iter()
        .map(|c| {
            let data = c["data"].as_array().unwrap_or_else(|| panic!("{c}"));
            assert_eq!(data.len(), 1, "one joint: {c}");
            data[0].as_f64().unwrap()
        })
        .collect();
    let policy: Vec<f64> = values.iter().copied().skip_while(|u| *u == 0.0).collect();
    assert!(policy.len() >= STEPS / 3, "{values:?}");
    let first = policy[0];
    assert!(
        first.is_finite() && first.abs() <= 2.0,
        "within Pendulum's bounds"
    );
    assert!(policy.iter().all(|u| *u == first), "{values:?}");
    assert!(
        summary.counters.commands >= policy.len() as u64,
        "{summary:?}"
    );
    assert_eq!(summary.counters.rejected_observations, 0);
    eprintln!(
        "rclpy robot driver: {} of {STEPS} joint states answered, command {first}, {} of the \
         peer's {} messages from the policy ({} watchdog zeros before)",
        summary.counters.commands,
        policy.len(),
        values.len(),
        values.len() - policy.len()
    );
}
