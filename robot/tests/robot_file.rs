//! The robot file read from a real params file, and its errors: each names the key to fix.

use std::collections::BTreeMap;

use egtqc_launch::ParamValue;
use egtqc_robot::file::{FrameQuantity, JointField, OutputKind, Source, TwistAxis};
use egtqc_robot::{RobotError, RobotFile};

const FETCH_LIKE: &str = r#"
/**:
  ros__parameters:
    control_period: 0.04
egtqc_policy:
  ros__parameters:
    robot:
      max_age: 0.5
      observation: [grip, fingers, last]
      achieved_goal: [object]
      desired_goal: [target]
      outputs: [arm, gripper]
      grip: {type: tf_position, frame: gripper_link, parent: base_link}
      fingers:
        type: joint_position
        joints: [r_finger, l_finger]
        scale: [2.0, 2.0]
      last: {type: action_history, length: 2}
      object: {type: tf_position, frame: object0}
      target: {type: point, topic: /goal}
      arm:
        type: twist
        topic: /servo_node/delta_twist_cmds
        axes: [linear.x, linear.y, linear.z]
        frame_id: base_link
        scale: 0.05
      gripper:
        type: forward_command
        controller: gripper_controller
        joints: [l_finger]
"#;

fn write(text: &str) -> tempfile::NamedTempFile {
    let mut file = tempfile::Builder::new().suffix(".yaml").tempfile().unwrap();
    std::io::Write::write_all(&mut file, text.as_bytes()).unwrap();
    file
}

#[test]
fn a_params_file_reads_as_terms_and_outputs() {
    let file = write(FETCH_LIKE);
    let robot = RobotFile::load(file.path(), "/egtqc_policy").unwrap();
    let names: Vec<&str> = robot.observation.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["grip", "fingers", "last"]);
    assert_eq!(
        robot.observation[0].source,
        Source::Frame {
            frame: "gripper_link".into(),
            parent: "base_link".into(),
            quantity: FrameQuantity::Position
        }
    );
    assert!(matches!(
        &robot.observation[1].source,
        Source::Joints { topic, field: JointField::Position, joints } if topic == "/joint_states" && joints.len() == 2
    ));
    assert_eq!(robot.observation[1].scale, [2.0, 2.0]);
    assert_eq!(robot.max_age, Some(0.5));
    assert_eq!(robot.outputs[0].topic, "/servo_node/delta_twist_cmds");
    assert!(matches!(
        &robot.outputs[0].kind,
        OutputKind::Twist { axes, frame_id } if axes == &[TwistAxis::LinearX, TwistAxis::LinearY, TwistAxis::LinearZ] && frame_id == "base_link"
    ));
    assert_eq!(robot.outputs[1].topic, "/gripper_controller/commands");
    // 3 + 2 + 2 × 4 actions = 13; goals 3; action 3 + 1 = 4.
    robot.check_sizes(13, 3, 4).unwrap();
    // Another node name does not get the file's `egtqc_policy` entries.
    assert!(matches!(
        RobotFile::load(file.path(), "/other"),
        Err(RobotError::Missing { key, .. }) if key == "robot.observation"
    ));
}

#[test]
fn sizes_that_do_not_add_up_name_every_term() {
    let file = write(FETCH_LIKE);
    let robot = RobotFile::load(file.path(), "/egtqc_policy").unwrap();
    let err = robot.check_sizes(25, 3, 4).unwrap_err();
    assert_eq!(
        err.to_string(),
        "the observation terms give 13 values, the policy's observation has 25: grip (3), \
         fingers (2), last (8)"
    );
    let err = robot.check_sizes(13, 3, 5).unwrap_err().to_string();
    assert!(err.contains("grip (3), fingers (2), last (10)"), "{err}");
    let err = robot.check_sizes(15, 3, 5).unwrap_err().to_string();
    assert_eq!(
        err,
        "the action terms give 4 values, the policy's action has 5: arm (3), gripper (1)"
    );
}

fn params(entries: &[(&str, ParamValue)]) -> BTreeMap<String, ParamValue> {
    entries
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

fn s(v: &str) -> ParamValue {
    ParamValue::String(v.into())
}

fn list(v: &[&str]) -> ParamValue {
    ParamValue::StringArray(v.iter().map(|x| x.to_string()).collect())
}

#[test]
fn mistakes_are_refused_naming_the_key() {
    let base = || {
        vec![
            ("robot.observation", list(&["q"])),
            ("robot.q.type", s("joint_position")),
            ("robot.q.joints", list(&["a", "b"])),
        ]
    };
    let check = |extra: Vec<(&str, ParamValue)>, expected: &str| {
        let mut entries = base();
        for (k, v) in extra {
            entries.retain(|(key, _)| *key != k);
            entries.push((k, v));
        }
        let err = RobotFile::from_params(&params(&entries)).unwrap_err();
        assert_eq!(err.to_string(), expected);
    };
    check(
        vec![("robot.q.jionts", list(&["a"]))],
        "`robot.q.jionts` is not a key of the robot file (`jionts`; this table reads function, indices, \
         joints, offset, scale, topic, type)",
    );
    check(
        vec![("robot.q.type", s("joint_angle"))],
        "`robot.q.type`: unknown term type `joint_angle`; one of joint_position, \
         joint_velocity, joint_effort, imu_orientation, imu_gravity, imu_angular_velocity, \
         imu_linear_acceleration, tf_position, tf_rotation, tf_quaternion, tf_euler, \
         tf_linear_velocity, tf_angular_velocity, tf_offset, tf_offset_velocity, odom_position, \
         odom_orientation, odom_linear_velocity, odom_angular_velocity, point, array, \
         action_history",
    );
    check(
        vec![("robot.q.scale", s("big"))],
        "`robot.q.scale` must be a number or a number array, found string",
    );
    check(
        vec![("robot.q.indices", ParamValue::IntegerArray(vec![0, 2]))],
        "`robot.q.indices`: 2 is past the 2 values of a joint_position term",
    );
    check(
        vec![("robot.observation", list(&["q", "w"]))],
        "`robot.w.type` is missing: one of joint_position, joint_velocity, joint_effort, \
         imu_orientation, imu_gravity, imu_angular_velocity, imu_linear_acceleration, \
         tf_position, tf_rotation, tf_quaternion, tf_euler, tf_linear_velocity, \
         tf_angular_velocity, tf_offset, tf_offset_velocity, odom_position, odom_orientation, \
         odom_linear_velocity, odom_angular_velocity, point, array, action_history",
    );
    check(
        vec![
            ("robot.outputs", list(&["o"])),
            ("robot.o.type", s("forward_command")),
            ("robot.o.joints", list(&["a", "b"])),
            ("robot.o.controller_joints", list(&["a", "c"])),
        ],
        "`robot.o.controller_joints`: must name the same joints as `joints`, each once, in the \
         controller's order",
    );
    check(
        vec![
            ("robot.outputs", list(&["o"])),
            ("robot.o.type", s("joint_trajectory")),
            ("robot.o.joints", list(&["a"])),
        ],
        "`robot.o.controller` is missing (or `topic`): where the commands go",
    );
    check(
        vec![
            ("robot.q.type", s("tf_offset_velocity")),
            ("robot.q.frame", s("object")),
            ("robot.q.origin", s("hand")),
            ("robot.q.joints", list(&["a"])),
        ],
        "`robot.q.joints` is not a key of the robot file (`joints`; this table reads frame, \
         function, indices, offset, origin, parent, scale, type)",
    );
    // Keys outside `robot.` belong to the node.
    let mut entries = base();
    entries.push(("control_period", ParamValue::Double(0.02)));
    RobotFile::from_params(&params(&entries)).unwrap();
}

#[test]
fn the_example_in_the_module_docs_is_a_working_file() {
    let source = include_str!("../src/file.rs");
    let yaml: String = source
        .lines()
        .filter_map(|l| l.strip_prefix("//!"))
        .skip_while(|l| l.trim() != "```yaml")
        .skip(1)
        .take_while(|l| l.trim() != "```")
        .map(|l| format!("{}\n", l.strip_prefix(' ').unwrap_or(l)))
        .collect();
    let file = write(&yaml);
    let robot = RobotFile::load(file.path(), "/egtqc_policy").unwrap();
    // joint_pos 3, joint_vel 3, gravity 3, two past actions of 3: 15 inputs, 3 actions.
    robot.check_sizes(15, 0, 3).unwrap();
}

/// A reward term: at most one, of one value; read back by the assembler.
#[test]
fn a_reward_is_one_term_of_one_value() {
    let mut entries = vec![
        ("robot.observation", list(&["q"])),
        ("robot.q.type", s("joint_position")),
        ("robot.q.joints", list(&["a", "b"])),
        ("robot.reward", list(&["r"])),
        ("robot.r.type", s("array")),
        ("robot.r.topic", s("/reward")),
        ("robot.r.size", ParamValue::Integer(1)),
    ];
    let file = RobotFile::from_params(&params(&entries)).unwrap();
    assert_eq!(file.reward.len(), 1);
    file.check_sizes(2, 0, 1).unwrap();
    let mut asm = egtqc_robot::Assembler::new(file, 2, 0, 1, 0.02).unwrap();
    asm.on_joint_state(
        "/joint_states",
        egtqc_msgs::JointState {
            name: vec!["a".into(), "b".into()],
            position: vec![0.5, -0.5],
            ..Default::default()
        },
    );
    asm.on_array(
        "/reward",
        egtqc_msgs::Float64MultiArray::from_vec(vec![0.75]),
    );
    let inputs = asm.assemble(egtqc_msgs::Time::default()).unwrap();
    assert_eq!(
        (inputs.observation, inputs.reward),
        (vec![0.5, -0.5], Some(0.75))
    );

    entries.retain(|(k, _)| *k != "robot.r.size");
    entries.push(("robot.r.size", ParamValue::Integer(2)));
    let file = RobotFile::from_params(&params(&entries)).unwrap();
    let err = file.check_sizes(2, 0, 1).unwrap_err().to_string();
    assert!(err.contains("reward") && err.contains("r (2)"), "{err}");
    entries.retain(|(k, _)| *k != "robot.reward");
    entries.push(("robot.reward", list(&["r", "q"])));
    let err = RobotFile::from_params(&params(&entries))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("one term gives the reward, 2 are listed"),
        "{err}"
    );
}

/// A gamepad mapped to the action (`robot.intervention`): read with its defaults, checked
/// against the action's size, and every mistake named by its key.
#[test]
fn a_joy_intervention_reads_and_its_mistakes_are_named() {
    let with = |table: &str| {
        let text = FETCH_LIKE.replace(
            "      max_age: 0.5\n",
            &format!("      max_age: 0.5\n      intervention: {table}\n"),
        );
        RobotFile::load(write(&text).path(), "/egtqc_policy")
    };
    let robot = with("{axes: [1, 0, 4, 3], scale: 0.8, enable_button: 5}").unwrap();
    let joy = robot.intervention.as_ref().unwrap();
    assert_eq!(joy.topic, "/joy");
    assert_eq!(joy.axes, [1, 0, 4, 3]);
    assert_eq!(
        (joy.scale.as_slice(), joy.offset.as_slice()),
        (&[0.8][..], &[0.0][..])
    );
    assert_eq!(joy.enable_button, Some(5));
    // The twist takes 3 components and the gripper 1: four axes fit the action.
    robot.check_sizes(13, 3, 4).unwrap();
    let short = with("{axes: [1, 0]}").unwrap();
    let err = short.check_sizes(13, 3, 4).unwrap_err().to_string();
    assert!(
        err.contains("intervention") && err.contains("maps 2 axes"),
        "{err}"
    );
    for (table, key) in [
        ("{topic: /pad}", "robot.intervention.axes"),
        (
            "{axes: [0, 1, 2, 3], scale: [1.0, 2.0]}",
            "robot.intervention.scale",
        ),
        (
            "{axes: [0, 1, 2, 3], enable_button: [1, 2]}",
            "robot.intervention.enable_button",
        ),
        (
            "{axes: [0, 1, 2, 3], deadman: 1}",
            "robot.intervention.deadman",
        ),
    ] {
        let err = with(table).unwrap_err().to_string();
        assert!(err.contains(key), "{table}: {err}");
    }
    assert!(RobotFile::load(write(FETCH_LIKE).path(), "/egtqc_policy")
        .unwrap()
        .intervention
        .is_none());
}

/// A robot that resets on request (`robot.reset`): the service and its timeout read back,
/// every mistake is named by its key, and the table's name cannot name a term.
#[test]
fn a_reset_service_reads_and_its_mistakes_are_named() {
    let with = |table: &str| {
        let text = FETCH_LIKE.replace(
            "      max_age: 0.5\n",
            &format!("      max_age: 0.5\n      reset: {table}\n"),
        );
        RobotFile::load(write(&text).path(), "/egtqc_policy")
    };
    let robot = with("{service: /sim_bridge/reset}").unwrap();
    let reset = robot.reset.as_ref().unwrap();
    assert_eq!(reset.service, "/sim_bridge/reset");
    assert_eq!(reset.timeout, egtqc_robot::file::DEFAULT_RESET_TIMEOUT);
    assert_eq!(
        with("{service: /arm/reset, timeout: 2}")
            .unwrap()
            .reset
            .unwrap()
            .timeout,
        2.0
    );
    for (table, key, says) in [
        ("{timeout: 1.0}", "robot.reset.service", "std_srvs/Trigger"),
        ("{service: reset}", "robot.reset.service", "fully qualified"),
        (
            "{service: /r, timeout: 0.0}",
            "robot.reset.timeout",
            "positive",
        ),
        (
            "{service: /r, timeout: -1}",
            "robot.reset.timeout",
            "positive",
        ),
        (
            "{service: /r, retries: 3}",
            "robot.reset.retries",
            "service, timeout",
        ),
    ] {
        let err = with(table).unwrap_err().to_string();
        assert!(err.contains(key) && err.contains(says), "{table}: {err}");
    }
    assert!(RobotFile::load(write(FETCH_LIKE).path(), "/egtqc_policy")
        .unwrap()
        .reset
        .is_none());
    let named_reset = FETCH_LIKE
        .replace("[grip, fingers, last]", "[grip, fingers, reset]")
        .replace(
            "      last: {type: action_history, length: 2}",
            "      reset: {type: action_history, length: 2}",
        );
    let err = RobotFile::load(write(&named_reset).path(), "/egtqc_policy")
        .unwrap_err()
        .to_string();
    assert!(err.contains("`reset` cannot name a term"), "{err}");
}

/// Every term type reads back as the `type` it was written with (what an export's metadata
/// and the reference page name it by).
#[test]
fn every_source_names_its_type_as_written() {
    use egtqc_robot::file::SourceKind;
    for kind in SourceKind::NAMES {
        let keys = match kind {
            k if k.starts_with("joint_") => "joints: [a, b]",
            "tf_offset" | "tf_offset_velocity" => "frame: f, origin: o",
            k if k.starts_with("tf_") => "frame: f",
            "array" => "topic: /a, size: 2",
            "action_history" => "length: 1",
            _ => "topic: /t",
        };
        let text = format!(
            "egtqc_policy:\n  ros__parameters:\n    robot:\n      observation: [t]\n      t: {{type: {kind}, {keys}}}\n"
        );
        let robot = RobotFile::load(write(&text).path(), "/egtqc_policy")
            .unwrap_or_else(|e| panic!("{kind}: {e}"));
        assert_eq!(robot.observation[0].source.type_name(), kind);
    }
}
