//! The assembled input from standard messages, and the controllers' messages from an action.

use std::collections::BTreeMap;

use egtqc_launch::ParamValue;
use egtqc_msgs::robot::{Imu, PointStamped};
use egtqc_msgs::scene::{Point, Quaternion, TFMessage, Transform, TransformStamped, Vector3};
use egtqc_msgs::{Header, JointState, Time};
use egtqc_robot::{commands, Assembler, Command, RobotError, RobotFile};

fn file(yaml_like: &[(&str, ParamValue)]) -> RobotFile {
    let map: BTreeMap<String, ParamValue> = yaml_like
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    RobotFile::from_params(&map).unwrap()
}

fn s(v: &str) -> ParamValue {
    ParamValue::String(v.into())
}

fn list(v: &[&str]) -> ParamValue {
    ParamValue::StringArray(v.iter().map(|x| x.to_string()).collect())
}

fn at(sec: i32, nanosec: u32) -> Time {
    Time { sec, nanosec }
}

fn joints(stamp: Time, names: &[&str], position: &[f64], velocity: &[f64]) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: names.iter().map(|n| n.to_string()).collect(),
        position: position.to_vec(),
        velocity: velocity.to_vec(),
        effort: vec![],
    }
}

fn tf(stamp: Time, parent: &str, child: &str, xyz: [f64; 3], yaw: f64) -> TFMessage {
    TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(stamp, parent),
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3::new(xyz[0], xyz[1], xyz[2]),
                rotation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: (yaw / 2.0).sin(),
                    w: (yaw / 2.0).cos(),
                },
            },
        }],
    }
}

fn leg() -> RobotFile {
    file(&[
        (
            "robot.observation",
            list(&["q", "dq", "up", "torso", "v", "last"]),
        ),
        ("robot.q.type", s("joint_position")),
        ("robot.q.joints", list(&["knee", "hip"])),
        ("robot.q.offset", ParamValue::DoubleArray(vec![0.5, 0.0])),
        ("robot.dq.type", s("joint_velocity")),
        ("robot.dq.joints", list(&["hip"])),
        ("robot.dq.scale", ParamValue::Double(0.1)),
        ("robot.up.type", s("imu_gravity")),
        ("robot.torso.type", s("tf_rotation")),
        ("robot.torso.frame", s("torso")),
        ("robot.torso.indices", ParamValue::IntegerArray(vec![0, 2])),
        ("robot.v.type", s("tf_linear_velocity")),
        ("robot.v.frame", s("torso")),
        ("robot.last.type", s("action_history")),
        ("robot.last.length", ParamValue::Integer(2)),
        ("robot.outputs", list(&["legs"])),
        ("robot.legs.type", s("forward_command")),
        ("robot.legs.controller", s("leg_controller")),
        ("robot.legs.joints", list(&["hip", "knee"])),
        ("robot.legs.controller_joints", list(&["knee", "hip"])),
        ("robot.legs.scale", ParamValue::DoubleArray(vec![2.0, 3.0])),
        ("robot.legs.offset", ParamValue::Double(1.0)),
    ])
}

#[test]
fn joints_by_name_imu_frames_and_history_in_the_files_order() {
    // 2 + 1 + 3 + 2 + 3 + 2 × 2 = 15 inputs, 2 actions.
    let mut asm = Assembler::new(leg(), 15, 0, 2, 0.02).unwrap();
    let err = asm.assemble(at(0, 0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "term `q`: no JointState received on `/joint_states`"
    );
    // The message's order (hip, knee, ankle) is not the term's (knee, hip).
    asm.on_joint_state(
        "/joint_states",
        joints(
            at(1, 0),
            &["hip", "knee", "ankle"],
            &[0.1, 0.7, 0.3],
            &[2.0, 4.0, 6.0],
        ),
    );
    // IMU turned 90° about x: gravity (−z of the world) is −y... in the IMU frame it is +y
    // rotated back: Rᵀ·(0, 0, −1) with R = Rx(90°) gives (0, −1, 0).
    let half = std::f64::consts::FRAC_PI_4;
    asm.on_imu(
        "/imu",
        Imu {
            header: Header::new(at(1, 0), "imu"),
            orientation: Quaternion {
                x: half.sin(),
                y: 0.0,
                z: 0.0,
                w: half.cos(),
            },
            ..Default::default()
        },
    );
    let err = asm.assemble(at(1, 0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "term `torso`: frame `torso` has not appeared in /tf"
    );
    asm.on_tf(&tf(at(1, 0), "world", "torso", [1.0, 0.0, 1.2], 0.0), false);
    let first = asm.assemble(at(1, 0)).unwrap().observation;
    let expected_first = [
        0.7 - 0.5, // knee - offset
        0.1,       // hip
        0.2,       // hip velocity × 0.1
        0.0,
        -1.0,
        0.0, // gravity in the IMU frame
        1.0,
        0.0, // rotation entries xx, xz of the identity
        0.0,
        0.0,
        0.0, // no previous pose: zero velocity
        0.0,
        0.0,
        0.0,
        0.0, // empty history
    ];
    for (got, want) in first.iter().zip(expected_first) {
        assert!((got - want).abs() < 1e-12, "{first:?}");
    }
    asm.sent(&[0.25, -0.5]).unwrap();
    asm.on_tf(
        &tf(at(1, 20_000_000), "world", "torso", [1.01, 0.0, 1.2], 0.0),
        false,
    );
    let second = asm.assemble(at(1, 20_000_000)).unwrap().observation;
    assert!(
        (second[8] - 0.5).abs() < 1e-9,
        "0.01 m in 0.02 s: {second:?}"
    );
    assert_eq!(&second[11..15], &[0.25, -0.5, 0.0, 0.0]);
    asm.sent(&[1.0, 1.0]).unwrap();
    asm.sent(&[0.0, 0.5]).unwrap();
    let third = asm.assemble(at(1, 40_000_000)).unwrap().observation;
    assert_eq!(
        &third[11..15],
        &[0.0, 0.5, 1.0, 1.0],
        "newest first, two kept"
    );
    assert_eq!(third[8], 0.0, "the pose did not move since the last step");
    asm.reset();
    let after_reset = asm.assemble(at(1, 60_000_000)).unwrap().observation;
    assert_eq!(&after_reset[11..15], &[0.0; 4]);
}

#[test]
fn late_and_malformed_messages_are_counted_and_the_held_one_stays() {
    let mut asm = Assembler::new(leg(), 15, 0, 2, 0.02).unwrap();
    assert!(asm.on_joint_state(
        "/joint_states",
        joints(at(5, 0), &["hip", "knee"], &[1.0, 2.0], &[0.0, 0.0])
    ));
    assert!(!asm.on_joint_state(
        "/joint_states",
        joints(at(4, 0), &["hip", "knee"], &[9.0, 9.0], &[0.0, 0.0])
    ));
    assert!(!asm.on_joint_state(
        "/joint_states",
        joints(at(6, 0), &["hip", "knee"], &[9.0], &[])
    ));
    asm.on_tf(&tf(at(5, 0), "world", "torso", [0.0; 3], 0.0), false);
    asm.on_tf(&tf(at(3, 0), "world", "torso", [5.0; 3], 0.0), false);
    let refused = asm.refused();
    assert_eq!((refused.out_of_order, refused.invalid), (2, 1));
    asm.on_imu("/imu", Imu::default());
    let obs = asm.assemble(at(5, 0)).unwrap().observation;
    assert_eq!(&obs[..2], &[2.0 - 0.5, 1.0]);
}

#[test]
fn stale_inputs_are_refused_when_max_age_is_set() {
    let robot = file(&[
        ("robot.max_age", ParamValue::Double(0.1)),
        ("robot.observation", list(&["q"])),
        ("robot.q.type", s("joint_position")),
        ("robot.q.joints", list(&["a"])),
        ("robot.desired_goal", list(&["goal"])),
        ("robot.achieved_goal", list(&["hand"])),
        ("robot.goal.type", s("point")),
        ("robot.hand.type", s("tf_offset")),
        ("robot.hand.frame", s("hand")),
        ("robot.hand.origin", s("base")),
    ]);
    let mut asm = Assembler::new(robot, 1, 3, 1, 0.04).unwrap();
    asm.on_joint_state("/joint_states", joints(at(10, 0), &["a"], &[0.3], &[]));
    asm.on_point(
        "/goal",
        PointStamped {
            header: Header::new(at(10, 0), "world"),
            point: Point {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
        },
    );
    asm.on_tf(&tf(at(10, 0), "world", "base", [1.0, 1.0, 0.0], 1.0), false);
    asm.on_tf(&tf(at(10, 0), "world", "hand", [1.5, 1.0, 0.2], 0.0), false);
    let inputs = asm.assemble(at(10, 50_000_000)).unwrap();
    assert_eq!(inputs.desired_goal, [1.0, 2.0, 3.0]);
    for (got, want) in inputs.achieved_goal.iter().zip([0.5, 0.0, 0.2]) {
        assert!(
            (got - want).abs() < 1e-12,
            "world axes: {:?}",
            inputs.achieved_goal
        );
    }
    let err = asm.assemble(at(10, 200_000_000)).unwrap_err();
    assert!(
        matches!(err, RobotError::Stale { ref term, .. } if term == "q"),
        "{err}"
    );
}

#[test]
fn actions_become_controller_messages_in_the_controllers_joint_order() {
    let robot = leg();
    let out = commands(&robot, &[0.5, -1.0], at(2, 0), 0.02).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].topic, "/leg_controller/commands");
    // hip = 0.5 × 2 + 1 = 2, knee = −1 × 3 + 1 = −2; the controller's order is knee, hip.
    let Command::Forward(msg) = &out[0].command else {
        panic!("{out:?}")
    };
    assert_eq!(msg.data, [-2.0, 2.0]);
    assert!(commands(&robot, &[0.5], at(2, 0), 0.02).is_err());
    let err = commands(&robot, &[0.5, f64::NAN], at(2, 0), 0.02).unwrap_err();
    assert_eq!(err.to_string(), "action: component 1 is NaN");
}

#[test]
fn trajectory_and_twist_outputs_split_the_action() {
    let robot = file(&[
        ("robot.observation", list(&["last"])),
        ("robot.last.type", s("action_history")),
        ("robot.last.length", ParamValue::Integer(1)),
        ("robot.outputs", list(&["arm", "base"])),
        ("robot.arm.type", s("joint_trajectory")),
        ("robot.arm.controller", s("arm_controller")),
        ("robot.arm.joints", list(&["shoulder", "elbow"])),
        ("robot.base.type", s("twist")),
        ("robot.base.topic", s("/cmd")),
        ("robot.base.axes", list(&["angular.z"])),
    ]);
    let out = commands(&robot, &[0.1, 0.2, 0.3], at(3, 0), 0.025).unwrap();
    let Command::Trajectory(traj) = &out[0].command else {
        panic!()
    };
    assert_eq!(out[0].topic, "/arm_controller/joint_trajectory");
    assert_eq!(traj.joint_names, ["shoulder", "elbow"]);
    assert_eq!(traj.points[0].positions, [0.1, 0.2]);
    assert_eq!(traj.points[0].time_from_start.nanosec, 25_000_000);
    let Command::Twist(twist) = &out[1].command else {
        panic!()
    };
    assert_eq!(twist.twist.angular.z, 0.3);
    assert_eq!(twist.twist.linear.x, 0.0);
}

#[test]
fn a_step_is_caught_up_once_every_stamped_source_has_reached_it() {
    let mut asm = Assembler::new(leg(), 15, 0, 2, 0.02).unwrap();
    let t = at(7, 0);
    asm.on_joint_state(
        "/joint_states",
        joints(t, &["hip", "knee"], &[0.0, 0.0], &[0.0, 0.0]),
    );
    asm.on_imu(
        "/imu",
        Imu {
            header: Header::new(t, "imu"),
            ..Default::default()
        },
    );
    assert!(!asm.caught_up(t), "no tf yet");
    asm.on_tf(&tf(at(6, 0), "world", "torso", [0.0; 3], 0.0), false);
    assert!(!asm.caught_up(t), "tf of the step before");
    asm.on_tf(&tf(t, "world", "torso", [0.0; 3], 0.0), false);
    assert!(asm.caught_up(t));
}

/// `tf_offset_velocity` is the change of `tf_offset`'s vector over the control period, in the
/// parent's axes: zero at an episode's first step (and after a reset), then the relative
/// velocity of the two frames (Fetch's `object_velp − grip_velp`, with `scale` the period).
#[test]
fn an_offset_velocity_is_the_offsets_change_over_the_period() {
    let robot = file(&[
        ("robot.observation", list(&["q", "rel", "rel_v"])),
        ("robot.q.type", s("joint_position")),
        ("robot.q.joints", list(&["a"])),
        ("robot.rel.type", s("tf_offset")),
        ("robot.rel.frame", s("object")),
        ("robot.rel.origin", s("hand")),
        ("robot.rel_v.type", s("tf_offset_velocity")),
        ("robot.rel_v.frame", s("object")),
        ("robot.rel_v.origin", s("hand")),
        ("robot.rel_v.scale", ParamValue::Double(0.04)),
    ]);
    let mut asm = Assembler::new(robot, 7, 0, 1, 0.04).unwrap();
    let step = |asm: &mut Assembler, k: u32, hand: [f64; 3], object: [f64; 3]| {
        let stamp = at(0, k * 40_000_000);
        asm.on_joint_state("/joint_states", joints(stamp, &["a"], &[0.0], &[]));
        // The hand is turned: the offset stays in world axes all the same.
        asm.on_tf(&tf(stamp, "world", "hand", hand, 0.7 * f64::from(k)), false);
        asm.on_tf(&tf(stamp, "world", "object", object, 0.0), false);
        asm.assemble(stamp).unwrap().observation
    };
    let close =
        |got: &[f64], want: [f64; 3]| got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12);
    let obs = step(&mut asm, 0, [1.0, 0.0, 0.0], [1.5, 0.0, 0.0]);
    assert!(close(&obs[1..4], [0.5, 0.0, 0.0]), "{obs:?}");
    assert!(close(&obs[4..], [0.0; 3]), "no previous step: {obs:?}");
    // The hand moves 1 cm along x, the object 3 cm along y: the offset changes by (-1, 3) cm.
    let obs = step(&mut asm, 1, [1.01, 0.0, 0.0], [1.5, 0.03, 0.0]);
    assert!(close(&obs[1..4], [0.49, 0.03, 0.0]), "{obs:?}");
    assert!(close(&obs[4..], [-0.01, 0.03, 0.0]), "{obs:?}");
    asm.reset();
    let obs = step(&mut asm, 2, [2.0, 0.0, 0.0], [1.5, 0.0, 0.0]);
    assert!(close(&obs[4..], [0.0; 3]), "after a reset: {obs:?}");
}
