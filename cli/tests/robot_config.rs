//! `egtqc robot-config`: the file it writes for a zoo checkpoint loads as the node will load
//! it and adds up to the checkpoint's sizes; a task without standard-interface terms is
//! refused with a message, not a broken file.

use std::path::Path;
use std::process::Command;

use egtqc_robot::RobotFile;

fn egtqc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_egtqc"))
}

#[test]
fn a_zoo_checkpoint_gets_a_robot_file_that_fits_it() {
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/walker-walk");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walker.yaml");
    let status = egtqc()
        .args(["robot-config", "--checkpoint"])
        .arg(&zoo)
        .arg("-o")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let robot = RobotFile::load(&out, "/egtqc_policy").unwrap();
    // 7 bodies × (xx, xz) + height + 9 joint velocities = the walker's 24; 6 actuated joints.
    robot.check_sizes(24, 0, 6).unwrap();
    assert_eq!(robot.outputs[0].topic, "/effort_controller/commands");
}

#[test]
fn a_task_without_terms_is_refused_by_name() {
    let out = egtqc()
        .args(["robot-config", "--task", "pendulum"])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no robot file for `pendulum` yet"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn the_zoo_pick_and_place_gets_its_goals_and_fetchs_two_controllers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("robot.yaml");
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/fetch-pick-and-place");
    let status = egtqc()
        .args(["robot-config", "--checkpoint"])
        .arg(&zoo)
        .arg("-o")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let robot = RobotFile::load(&out, "/egtqc_policy").unwrap();
    // 25 observation values, 3-d goals, 3 twist axes + 1 finger command; no reward term.
    robot.check_sizes(25, 3, 4).unwrap();
    assert!(robot.reward.is_empty());
    let topics: Vec<&str> = robot.outputs.iter().map(|o| o.topic.as_str()).collect();
    assert_eq!(
        topics,
        [
            "/servo_node/delta_twist_cmds",
            "/gripper_controller/commands"
        ]
    );
}
