//! Robot files (`robot.…` parameters in a params file): mutated files must load or be refused
//! with an error, and whatever loads must build an assembler of its own sizes, assemble (or
//! say what is missing) and map an action to commands, without panicking.
//!
//! Seeds: the robot files `egtqc robot-config` writes for the DMC tasks (one per family) and
//! a Fetch task, and a file with every term and output type and a gamepad mapping.

use egtqc_fuzz::Campaign;
use egtqc_msgs::robot::Joy;
use egtqc_msgs::{JointState, Time};
use egtqc_robot::{commands, Assembler, RobotFile};

const EVERY_TYPE: &str = r#"
egtqc_policy:
  ros__parameters:
    robot:
      max_age: 0.5
      observation: [q, dq, e, o, g, w, a, r, p, rq, eu, v, av, rel, relv, op, oo, ol, oa, arr, last]
      achieved_goal: [hand]
      desired_goal: [goal]
      outputs: [fwd, traj, twist]
      intervention: {topic: /joy, axes: [0, 1, 2, 3, 4], scale: [0.5], enable_button: 1}
      reset: {service: /sim_bridge/reset, timeout: 2.0}
      q: {type: joint_position, joints: [a, b], offset: [0.1, 0.2], scale: 2.0}
      dq: {type: joint_velocity, joints: [a], topic: /js2}
      e: {type: joint_effort, joints: [b]}
      o: {type: imu_orientation, indices: [0, 4, 8]}
      g: {type: imu_gravity}
      w: {type: imu_angular_velocity}
      a: {type: imu_linear_acceleration}
      r: {type: tf_rotation, frame: torso, indices: [0, 2]}
      p: {type: tf_position, frame: torso, parent: base}
      rq: {type: tf_quaternion, frame: torso}
      eu: {type: tf_euler, frame: torso}
      v: {type: tf_linear_velocity, frame: torso}
      av: {type: tf_angular_velocity, frame: torso}
      rel: {type: tf_offset, frame: torso, origin: base}
      relv: {type: tf_offset_velocity, frame: torso, origin: base, parent: base}
      op: {type: odom_position}
      oo: {type: odom_orientation}
      ol: {type: odom_linear_velocity, expressed_in: parent}
      oa: {type: odom_angular_velocity}
      arr: {type: array, topic: /sensors/touch, size: 2, function: log1p}
      last: {type: action_history, length: 2}
      hand: {type: tf_position, frame: hand}
      goal: {type: point, topic: /goal}
      fwd: {type: forward_command, controller: c, joints: [a, b], controller_joints: [b, a]}
      traj: {type: joint_trajectory, controller: t, joints: [c], interface: velocity}
      twist: {type: twist, topic: /servo, axes: [linear.x, angular.z], frame_id: base}
"#;

fn seeds() -> Vec<Vec<u8>> {
    let mut seeds = vec![EVERY_TYPE.as_bytes().to_vec()];
    for task in [
        "dmc:hopper-hop",
        "dmc:walker-walk",
        "dmc:humanoid-run",
        "fetch:pick-and-place",
    ] {
        seeds.push(
            egtqc_tasks::robot_file::robot_file(task)
                .unwrap()
                .into_bytes(),
        );
    }
    seeds
}

#[test]
fn robot_file() {
    let dir = crate::scratch("robot");
    let path = dir.path().join("robot.yaml");
    // The every-type seed itself loads, gamepad and all, so its mutants start from a valid file.
    std::fs::write(&path, EVERY_TYPE).unwrap();
    let every = RobotFile::load(&path, "/egtqc_policy").expect("the every-type seed loads");
    assert!(every.intervention.is_some() && every.observation.len() == 21);
    assert!(every.reset.is_some());
    Campaign::new("robot/robot-file", seeds())
        .text()
        .run(|input| {
            std::fs::write(&path, input).unwrap();
            let Ok(file) = RobotFile::load(&path, "/egtqc_policy") else {
                return false;
            };
            // Sizes from the file itself (a policy it fits): 1 to 3 action components.
            let action = file
                .outputs
                .iter()
                .map(|o| o.width())
                .sum::<usize>()
                .clamp(1, 3);
            let width = |terms: &[egtqc_robot::file::Term]| {
                terms.iter().map(|t| t.width(action)).sum::<usize>()
            };
            let obs = width(&file.observation);
            let goal = width(&file.desired_goal);
            let loaded = file.clone();
            if let Ok(mut asm) = Assembler::new(file, obs, goal, action, 0.02) {
                asm.on_joint_state(
                    "/joint_states",
                    JointState {
                        name: vec!["a".into(), "b".into()],
                        position: vec![0.5, -0.5],
                        velocity: vec![1.0, 2.0],
                        effort: vec![0.0, 0.0],
                        ..Default::default()
                    },
                );
                let _ = asm.sent(&vec![0.25; action]);
                let _ = asm.assemble(Time::default());
                let _ = asm.caught_up(Time::default());
            }
            let _ = commands(&loaded, &vec![0.5; action], Time::default(), 0.02);
            if let Some(pad) = &loaded.intervention {
                let _ = pad.action(&Joy {
                    axes: vec![0.5, -1.0, f32::NAN],
                    buttons: vec![0, 1],
                    ..Default::default()
                });
            }
            true
        });
}
