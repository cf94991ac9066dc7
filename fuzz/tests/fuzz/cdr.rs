//! CDR payloads of every type egtqc decodes: through the exact decoder a ROS 2 subscription or
//! server runs on an arriving sample (RustDDS: the RTPS serialized-payload header, then
//! `deserialize_from_cdr_with_rep_id`), through the bag's typed decoder (`cdr::decode`), and
//! through the schema-driven decoder (`MsgSchema`, what `egtqc bag` and the analysis use for
//! any type). The targets are generic over `RosType`, so fields added to a message are
//! fuzzed without touching this file.

use egtqc_bag::{cdr, MsgSchema};
use egtqc_fuzz::{Campaign, Limit};
use egtqc_msgs::*;
use rustdds::serialization::deserialize_from_cdr_with_rep_id;

/// Little- and big-endian encodings of `samples`, each with its 4-byte header.
fn encodings<T: RosType>(samples: &[T]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for m in samples {
        out.push(cdr::encode(m).unwrap());
        let mut be = vec![0, 0, 0, 0];
        be.extend(cdr_encoding::to_vec::<T, byteorder::BigEndian>(m).unwrap());
        out.push(be);
    }
    out
}

/// What a DDS reader does with a sample: split the serialized payload, decode the body.
fn dds_decode<T: RosType>(sample: &[u8]) -> bool {
    let bytes = rustdds::bytes::Bytes::copy_from_slice(sample);
    match rustdds::SerializedPayload::from_bytes(&bytes) {
        Ok(p) => {
            deserialize_from_cdr_with_rep_id::<T>(&p.value, p.representation_identifier).is_ok()
        }
        Err(_) => false,
    }
}

/// Typed decoding, as the nodes (DDS) and the bag readers (`cdr::decode`) do it.
fn typed<T: RosType>(samples: &[T]) {
    Campaign::new(format!("cdr/{}", T::TYPE_NAME), encodings(samples)).run(|input| {
        let dds = dds_decode::<T>(input);
        let bag = cdr::decode::<T>(input).is_ok();
        dds && bag
    });
}

/// Schema-driven decoding of the same payloads, with the schema text a bag would carry.
fn dynamic<T: RosType>(samples: &[T]) {
    let text = schema_text(T::TYPE_NAME).unwrap();
    let schema = MsgSchema::parse(T::TYPE_NAME, &text).unwrap();
    Campaign::new(format!("cdr-schema/{}", T::TYPE_NAME), encodings(samples))
        // A value tree costs ~100 bytes per placeholder byte of an empty struct.
        .limit(Limit {
            per_input_byte: 256,
            ..Limit::default()
        })
        .run(|input| schema.decode(input).is_ok());
}

fn header(sec: i32) -> Header {
    Header::new(
        Time {
            sec,
            nanosec: 999_999_999,
        },
        "base_link",
    )
}

fn observations() -> Vec<Observation> {
    vec![
        Observation::default(),
        Observation {
            header: header(7),
            observation: (0..24).map(|i| f64::from(i) * 0.1 - 1.0).collect(),
            applied_action: vec![0.5, -0.25, 1.0, 0.0, -1.0, 0.125],
            reward: 0.75,
            episode: 3,
            step: 999,
            truncated: true,
            ..Default::default()
        },
        Observation {
            header: header(1),
            observation: vec![0.1; 25],
            achieved_goal: vec![1.3, 0.7, 0.42],
            desired_goal: vec![1.2, 0.8, 0.42],
            applied_action: vec![0.0; 4],
            reward: -1.0,
            terminated: true,
            ..Default::default()
        },
    ]
}

fn get_action_requests() -> Vec<GetActionRequest> {
    vec![
        GetActionRequest::default(),
        GetActionRequest {
            observation: (0..17).map(|i| f64::from(i).sin()).collect(),
            desired_goal: vec![],
            deterministic: true,
        },
        GetActionRequest {
            observation: vec![0.25; 25],
            desired_goal: vec![1.0, 0.5, 0.4],
            deterministic: false,
        },
    ]
}

fn get_action_responses() -> Vec<GetActionResponse> {
    vec![
        GetActionResponse::rejected("observation has 3 values, the task needs 17", 4),
        GetActionResponse {
            success: true,
            message: String::new(),
            action: vec![0.5, -0.5, 0.0, 1.0, -1.0, 0.25],
            return_mean: 12.5,
            return_std: 1.5,
            return_atoms: (0..20).map(|i| f64::from(i) * 0.5).collect(),
            policy_version: 9,
        },
    ]
}

fn learner_statuses() -> Vec<LearnerStatus> {
    // `..Default::default()`: fields added to the message are still encoded and fuzzed.
    vec![
        LearnerStatus::default(),
        LearnerStatus {
            header: header(5),
            gamma_h: 0.985,
            alpha: 0.05,
            critic_loss: 3.25,
            updates: 123_456,
            buffer_size: 1_000_000,
            policy_version: 12,
            learning: true,
            ..Default::default()
        },
    ]
}

fn commands() -> Vec<Float64MultiArray> {
    vec![
        Float64MultiArray::from_vec(vec![]),
        Float64MultiArray::from_vec(vec![0.5, -0.5, 0.0, 1.0, -1.0, 0.25]),
        Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: "joint".into(),
                    size: 6,
                    stride: 6,
                }],
                data_offset: 0,
            },
            data: vec![0.1; 6],
        },
    ]
}

fn joint_states() -> Vec<JointState> {
    vec![JointState {
        header: header(2),
        name: (0..6).map(|j| format!("joint_{j}")).collect(),
        position: vec![0.1; 6],
        velocity: vec![-0.2; 6],
        effort: vec![],
    }]
}

fn diagnostics() -> Vec<DiagnosticArray> {
    vec![DiagnosticArray {
        header: header(3),
        status: vec![DiagnosticStatus {
            level: DiagnosticLevel::Warn as u8,
            name: "egtqc_policy: serving".into(),
            message: "2 malformed observations".into(),
            hardware_id: "sim".into(),
            values: vec![KeyValue::new("malformed", 2), KeyValue::new("rate", 49.5)],
        }],
    }]
}

// What the nodes take from DDS: egtqc_policy reads observations, get_action and
// save_checkpoint requests; sim_bridge reads commands and reset requests.

#[test]
fn observation() {
    typed(&observations());
}

#[test]
fn get_action_request() {
    typed(&get_action_requests());
}

#[test]
fn trigger_request() {
    typed(&[TriggerRequest::default()]);
}

#[test]
fn float64_multi_array() {
    typed(&commands());
}

// What clients, `egtqc bag` and the analysis decode: responses, status, recorded topics.

#[test]
fn other_types() {
    typed(&get_action_responses());
    typed(&learner_statuses());
    typed(&[TriggerResponse {
        success: true,
        message: "started episode 4".into(),
    }]);
    typed(&[SetBoolRequest { data: true }]);
    typed(&[SetBoolResponse {
        success: false,
        message: "no".into(),
    }]);
    typed(&joint_states());
    typed(&[Clock {
        clock: Time { sec: 1, nanosec: 2 },
    }]);
    typed(&diagnostics());
}

#[test]
fn schema_driven() {
    dynamic(&observations());
    dynamic(&get_action_requests());
    dynamic(&get_action_responses());
    dynamic(&learner_statuses());
    dynamic(&commands());
    dynamic(&joint_states());
    dynamic(&diagnostics());
    dynamic(&[TriggerRequest::default()]);
}

/// The schema text itself comes from the bag: mutated texts must parse or fail cleanly, and
/// whatever parses must decode a real payload (or reject it) without panicking.
#[test]
fn schema_texts() {
    let types = [
        Observation::TYPE_NAME,
        LearnerStatus::TYPE_NAME,
        DiagnosticArray::TYPE_NAME,
        JointState::TYPE_NAME,
        GetActionResponse::TYPE_NAME,
    ];
    let seeds: Vec<Vec<u8>> = types
        .iter()
        .map(|t| schema_text(t).unwrap().into_bytes())
        .collect();
    let payloads = [
        cdr::encode(&observations()[1]).unwrap(),
        cdr::encode(&learner_statuses()[1]).unwrap(),
        cdr::encode(&diagnostics()[0]).unwrap(),
        cdr::encode(&joint_states()[0]).unwrap(),
        cdr::encode(&get_action_responses()[1]).unwrap(),
    ];
    // Each case is `[type index] ++ mutated schema text of that type`.
    let tagged: Vec<Vec<u8>> = seeds
        .iter()
        .enumerate()
        .map(|(i, s)| [&[i as u8][..], s].concat())
        .collect();
    Campaign::new("cdr-schema/schema-text", tagged)
        .text()
        .limit(Limit {
            per_input_byte: 256,
            ..Limit::default()
        })
        .generate(|m, tagged| {
            let i = m.rng.below(tagged.len());
            let mut text = tagged[i][1..].to_vec();
            for _ in 0..m.rng.range(1, 4) {
                m.mutate(&mut text, &seeds);
            }
            [&[i as u8][..], &text].concat()
        })
        .run(|input| {
            let Some((&i, text)) = input.split_first() else {
                return false;
            };
            let i = usize::from(i) % types.len();
            let text = String::from_utf8_lossy(text);
            match MsgSchema::parse(types[i], &text) {
                Ok(schema) => {
                    let _ = schema.decode(&payloads[i]);
                    true
                }
                Err(_) => false,
            }
        });
}

/// The parameter services ros2-client's spinner serves for both nodes (`ros2 param`): their
/// requests decoded as the server decodes them, then converted as the spinner converts them.
#[test]
fn parameter_services() {
    use ros2_client::parameters::{raw, Parameter, ParameterValue};
    use ros2_client::rcl_interfaces::*;
    fn params(items: Vec<raw::Parameter>) -> bool {
        items.into_iter().all(|p| {
            let value = ParameterValue::from(p.value);
            let _ = Parameter {
                name: p.name,
                value,
            };
            true
        })
    }
    let names = || {
        vec![
            "learning".to_string(),
            "action_low".into(),
            "use_sim_time".into(),
        ]
    };
    let values: Vec<raw::Parameter> = vec![
        Parameter {
            name: "learning".into(),
            value: ParameterValue::Boolean(false),
        }
        .into(),
        Parameter {
            name: "action_low".into(),
            value: ParameterValue::DoubleArray(vec![-1.0, -0.5]),
        }
        .into(),
        Parameter {
            name: "updates_per_step".into(),
            value: ParameterValue::Integer(2),
        }
        .into(),
        Parameter {
            name: "labels".into(),
            value: ParameterValue::StringArray(vec!["a".into(), "b".into()]),
        }
        .into(),
    ];
    let seeds = [
        cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&SetParametersRequest {
            parameter: values,
        }),
        cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&ListParametersRequest {
            prefixes: vec!["learner".into()],
            depth: 2,
        }),
        cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&GetParametersRequest {
            names: names(),
        }),
    ];
    let seeds: Vec<Vec<u8>> = seeds
        .into_iter()
        .map(|b| [&[0, 1, 0, 0][..], &b.unwrap()].concat())
        .collect();
    Campaign::new("cdr/rcl_interfaces/srv/*_Request", seeds).run(|input| {
        let dds = |f: &dyn Fn(&[u8], rustdds::RepresentationIdentifier) -> bool| {
            let bytes = rustdds::bytes::Bytes::copy_from_slice(input);
            rustdds::SerializedPayload::from_bytes(&bytes)
                .is_ok_and(|p| f(&p.value, p.representation_identifier))
        };
        let set = dds(&|b, r| {
            deserialize_from_cdr_with_rep_id::<SetParametersRequest>(b, r)
                .is_ok_and(|(req, _)| params(req.parameter))
        });
        let list =
            dds(&|b, r| deserialize_from_cdr_with_rep_id::<ListParametersRequest>(b, r).is_ok());
        let named = dds(&|b, r| {
            deserialize_from_cdr_with_rep_id::<GetParametersRequest>(b, r).is_ok()
                && deserialize_from_cdr_with_rep_id::<GetParameterTypesRequest>(b, r).is_ok()
                && deserialize_from_cdr_with_rep_id::<DescribeParametersRequest>(b, r).is_ok()
        });
        set || list || named
    });
}

/// The lifecycle services both nodes serve (`ros2 lifecycle`, a lifecycle manager): requests
/// as the servers decode them, the replies and events as clients decode them.
#[test]
fn lifecycle_services() {
    use egtqc_msgs::lifecycle::*;
    let transition = |id, label: &str| Transition {
        id,
        label: label.into(),
    };
    let state = |id, label: &str| State {
        id,
        label: label.into(),
    };
    typed(&[
        ChangeStateRequest::default(),
        ChangeStateRequest {
            transition: transition(1, "configure"),
        },
        ChangeStateRequest {
            transition: transition(0, "activate"),
        },
    ]);
    typed(&[GetStateRequest::default()]);
    typed(&[GetAvailableStatesRequest::default()]);
    typed(&[GetAvailableTransitionsRequest::default()]);
    typed(&[ChangeStateResponse { success: true }]);
    typed(&[GetStateResponse {
        current_state: state(3, "active"),
    }]);
    typed(&[TransitionEvent {
        timestamp: 1_700_000_000_123_456_789,
        transition: transition(3, "activate"),
        start_state: state(2, "inactive"),
        goal_state: state(3, "active"),
    }]);
}

/// What sim_bridge records for viewers, read back schema-driven as `egtqc bag` does.
#[test]
fn scene_messages() {
    use egtqc_msgs::scene::*;
    let frame = |child: &str, x: f64| TransformStamped {
        header: header(2),
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 { x, y: 0.5, z: -1.0 },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: std::f64::consts::FRAC_1_SQRT_2,
                w: std::f64::consts::FRAC_1_SQRT_2,
            },
        },
    };
    let tf = [
        TFMessage::default(),
        TFMessage {
            transforms: vec![frame("torso", 0.1), frame("thigh", -0.2)],
        },
    ];
    typed(&tf);
    dynamic(&tf);
    let markers = [
        MarkerArray::default(),
        MarkerArray {
            markers: vec![Marker::default(), Marker::default()],
        },
    ];
    typed(&markers);
    dynamic(&markers);
}

/// What a robot that speaks only standard interfaces sends the policy node (robot files),
/// and what the node sends its controllers.
#[test]
fn robot_messages() {
    use egtqc_msgs::robot::*;
    use egtqc_msgs::scene::{Duration, Point, Quaternion, Vector3};
    let mut imu = Imu {
        header: header(3),
        orientation: Quaternion::default(),
        angular_velocity: Vector3::new(0.1, -0.2, 0.3),
        linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
        ..Default::default()
    };
    imu.orientation_covariance[0] = -1.0;
    let imu = [imu];
    typed(&imu);
    dynamic(&imu);
    let mut odom = Odometry {
        header: header(4),
        child_frame_id: "base_link".into(),
        ..Default::default()
    };
    odom.pose.covariance[35] = 0.5;
    odom.twist.twist.linear.x = 1.5;
    let odom = [odom];
    typed(&odom);
    dynamic(&odom);
    let point = PointStamped {
        header: header(5),
        point: Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
    };
    let point = [point];
    typed(&point);
    dynamic(&point);
    let twist = TwistStamped {
        header: header(6),
        twist: Twist {
            linear: Vector3::new(0.05, 0.0, -0.05),
            angular: Vector3::default(),
        },
    };
    let twist = [twist];
    typed(&twist);
    dynamic(&twist);
    let trajectory = JointTrajectory {
        header: header(7),
        joint_names: vec!["shoulder".into(), "elbow".into()],
        points: vec![JointTrajectoryPoint {
            positions: vec![0.1, 0.2],
            time_from_start: Duration {
                sec: 0,
                nanosec: 25_000_000,
            },
            ..Default::default()
        }],
    };
    let trajectory = [trajectory];
    typed(&trajectory);
    dynamic(&trajectory);
    let joy = [Joy {
        header: header(8),
        axes: vec![0.5, -1.0, 0.0, 0.25],
        buttons: vec![0, 1, 0],
    }];
    typed(&joy);
    dynamic(&joy);
}
