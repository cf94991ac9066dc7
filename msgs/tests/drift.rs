//! The Rust types must match the interface text field for field: same names, same order,
//! same wire types. serde-reflection traces each struct; the definitions are parsed from the
//! `.msg`/`.srv` files the ROS 2 generators also read.

use egtqc_msgs::lifecycle::{
    ChangeStateRequest, ChangeStateResponse, GetAvailableStatesRequest, GetAvailableStatesResponse,
    GetAvailableTransitionsRequest, GetAvailableTransitionsResponse, GetStateRequest,
    GetStateResponse, State, Transition, TransitionDescription, TransitionEvent,
};
use egtqc_msgs::robot::{
    Imu, JointTrajectory, JointTrajectoryPoint, Joy, Odometry, PointStamped, PoseWithCovariance,
    Twist, TwistStamped, TwistWithCovariance,
};
use egtqc_msgs::scene::{
    ColorRGBA, CompressedImage, Duration, Marker, MarkerArray, MeshFile, Point, Pose, Quaternion,
    TFMessage, Transform, TransformStamped, UVCoordinate, Vector3,
};
use egtqc_msgs::*;
use serde_reflection::{ContainerFormat, Format, Tracer, TracerConfig};

/// Rust container name → ROS type name, for every type the crate exports.
const TYPES: &[(&str, &str)] = &[
    ("Time", Time::TYPE_NAME),
    ("Header", Header::TYPE_NAME),
    ("JointState", JointState::TYPE_NAME),
    ("MultiArrayDimension", MultiArrayDimension::TYPE_NAME),
    ("MultiArrayLayout", MultiArrayLayout::TYPE_NAME),
    ("Float64MultiArray", Float64MultiArray::TYPE_NAME),
    ("Clock", Clock::TYPE_NAME),
    ("KeyValue", KeyValue::TYPE_NAME),
    ("DiagnosticStatus", DiagnosticStatus::TYPE_NAME),
    ("DiagnosticArray", DiagnosticArray::TYPE_NAME),
    ("TriggerRequest", TriggerRequest::TYPE_NAME),
    ("TriggerResponse", TriggerResponse::TYPE_NAME),
    ("SetBoolRequest", SetBoolRequest::TYPE_NAME),
    ("SetBoolResponse", SetBoolResponse::TYPE_NAME),
    ("Observation", Observation::TYPE_NAME),
    ("LearnerStatus", LearnerStatus::TYPE_NAME),
    ("Experience", Experience::TYPE_NAME),
    ("PolicyWeights", PolicyWeights::TYPE_NAME),
    ("GetActionRequest", GetActionRequest::TYPE_NAME),
    ("GetActionResponse", GetActionResponse::TYPE_NAME),
    ("State", State::TYPE_NAME),
    ("Transition", Transition::TYPE_NAME),
    ("TransitionDescription", TransitionDescription::TYPE_NAME),
    ("TransitionEvent", TransitionEvent::TYPE_NAME),
    ("ChangeStateRequest", ChangeStateRequest::TYPE_NAME),
    ("ChangeStateResponse", ChangeStateResponse::TYPE_NAME),
    ("GetStateRequest", GetStateRequest::TYPE_NAME),
    ("GetStateResponse", GetStateResponse::TYPE_NAME),
    (
        "GetAvailableStatesRequest",
        GetAvailableStatesRequest::TYPE_NAME,
    ),
    (
        "GetAvailableStatesResponse",
        GetAvailableStatesResponse::TYPE_NAME,
    ),
    (
        "GetAvailableTransitionsRequest",
        GetAvailableTransitionsRequest::TYPE_NAME,
    ),
    (
        "GetAvailableTransitionsResponse",
        GetAvailableTransitionsResponse::TYPE_NAME,
    ),
    ("Duration", Duration::TYPE_NAME),
    ("Vector3", Vector3::TYPE_NAME),
    ("Point", Point::TYPE_NAME),
    ("Quaternion", Quaternion::TYPE_NAME),
    ("Pose", Pose::TYPE_NAME),
    ("Transform", Transform::TYPE_NAME),
    ("TransformStamped", TransformStamped::TYPE_NAME),
    ("TFMessage", TFMessage::TYPE_NAME),
    ("ColorRGBA", ColorRGBA::TYPE_NAME),
    ("CompressedImage", CompressedImage::TYPE_NAME),
    ("UVCoordinate", UVCoordinate::TYPE_NAME),
    ("MeshFile", MeshFile::TYPE_NAME),
    ("Marker", Marker::TYPE_NAME),
    ("MarkerArray", MarkerArray::TYPE_NAME),
    ("Imu", Imu::TYPE_NAME),
    ("Joy", Joy::TYPE_NAME),
    ("Twist", Twist::TYPE_NAME),
    ("TwistStamped", TwistStamped::TYPE_NAME),
    ("PointStamped", PointStamped::TYPE_NAME),
    ("PoseWithCovariance", PoseWithCovariance::TYPE_NAME),
    ("TwistWithCovariance", TwistWithCovariance::TYPE_NAME),
    ("Odometry", Odometry::TYPE_NAME),
    ("JointTrajectoryPoint", JointTrajectoryPoint::TYPE_NAME),
    ("JointTrajectory", JointTrajectory::TYPE_NAME),
];

fn ros_name(rust: &str) -> &'static str {
    TYPES
        .iter()
        .find(|(r, _)| *r == rust)
        .unwrap_or_else(|| panic!("{rust} not listed"))
        .1
}

/// The wire type a serde format stands for, written like a `.msg` field type.
fn wire_type(format: &Format) -> String {
    match format {
        Format::Bool => "bool".into(),
        Format::I8 => "int8".into(),
        Format::U8 => "uint8".into(),
        Format::I16 => "int16".into(),
        Format::U16 => "uint16".into(),
        Format::I32 => "int32".into(),
        Format::U32 => "uint32".into(),
        Format::I64 => "int64".into(),
        Format::U64 => "uint64".into(),
        Format::F32 => "float32".into(),
        Format::F64 => "float64".into(),
        Format::Str => "string".into(),
        Format::Seq(inner) => format!("{}[]", wire_type(inner)),
        Format::TupleArray { content, size } => format!("{}[{size}]", wire_type(content)),
        Format::TypeName(name) => ros_name(name).to_string(),
        other => panic!("no ROS wire type for {other:?}"),
    }
}

fn msg_type(ty: &FieldType) -> String {
    // `byte` and `char` are one unsigned octet on the wire.
    let base = match ty.base.as_str() {
        "byte" | "char" => "uint8",
        b => b,
    };
    match ty.array {
        None => base.to_string(),
        Some(None) => format!("{base}[]"),
        Some(Some(n)) => format!("{base}[{n}]"),
    }
}

fn trace_all() -> serde_reflection::Registry {
    let mut tracer = Tracer::new(TracerConfig::default());
    macro_rules! trace {
        ($($t:ty),*) => { $( tracer.trace_simple_type::<$t>().expect(stringify!($t)); )* };
    }
    trace!(
        Time,
        Header,
        JointState,
        MultiArrayDimension,
        MultiArrayLayout,
        Float64MultiArray,
        Clock,
        KeyValue,
        DiagnosticStatus,
        DiagnosticArray,
        TriggerRequest,
        TriggerResponse,
        SetBoolRequest,
        SetBoolResponse,
        Observation,
        LearnerStatus,
        Experience,
        PolicyWeights,
        GetActionRequest,
        GetActionResponse,
        State,
        Transition,
        TransitionDescription,
        TransitionEvent,
        ChangeStateRequest,
        ChangeStateResponse,
        GetStateRequest,
        GetStateResponse,
        GetAvailableStatesRequest,
        GetAvailableStatesResponse,
        GetAvailableTransitionsRequest,
        GetAvailableTransitionsResponse,
        Duration,
        Vector3,
        Point,
        Quaternion,
        Pose,
        Transform,
        TransformStamped,
        TFMessage,
        ColorRGBA,
        CompressedImage,
        UVCoordinate,
        MeshFile,
        Marker,
        MarkerArray,
        Imu,
        Joy,
        Twist,
        TwistStamped,
        PointStamped,
        PoseWithCovariance,
        TwistWithCovariance,
        Odometry,
        JointTrajectoryPoint,
        JointTrajectory
    );
    tracer.registry().expect("complete registry")
}

#[test]
fn every_rust_type_matches_its_definition_text() {
    let registry = trace_all();
    for (rust, ros) in TYPES {
        let ContainerFormat::Struct(fields) = &registry[*rust] else {
            panic!("{rust} is not a struct with named fields");
        };
        let rust_fields: Vec<(String, String)> = fields
            .iter()
            .map(|f| (f.name.clone(), wire_type(&f.value)))
            .collect();
        let text = definition(ros).unwrap_or_else(|| panic!("no definition for {ros}"));
        let mut ros_fields: Vec<(String, String)> = parse_fields(ros, text)
            .unwrap()
            .iter()
            .map(|f| (f.name.clone(), msg_type(&f.ty)))
            .collect();
        if ros_fields.is_empty() {
            // rosidl's placeholder member for empty structs.
            ros_fields.push(("structure_needs_at_least_one_member".into(), "uint8".into()));
        }
        assert_eq!(rust_fields, ros_fields, "{rust} vs {ros}");
    }
}

#[test]
fn every_type_has_a_complete_schema_text() {
    for (_, ros) in TYPES {
        let text = schema_text(ros).unwrap_or_else(|e| panic!("{ros}: {e}"));
        assert!(text.ends_with('\n'));
    }
}

#[test]
fn cdr_layout_of_a_joint_state_is_the_ros_one() {
    // Little-endian CDR of JointState{stamp 1.2s, frame "a", name ["j"], position [0.5]}:
    // int32 sec, uint32 nanosec, string (u32 length incl. NUL + bytes), then sequences.
    let msg = JointState {
        header: Header::new(
            Time {
                sec: 1,
                nanosec: 200_000_000,
            },
            "a",
        ),
        name: vec!["j".into()],
        position: vec![0.5],
        velocity: vec![],
        effort: vec![],
    };
    let bytes = cdr_encoding::to_vec::<_, byteorder_le::LE>(&msg).unwrap();
    let mut expected = vec![];
    expected.extend(1i32.to_le_bytes());
    expected.extend(200_000_000u32.to_le_bytes());
    expected.extend(2u32.to_le_bytes());
    expected.extend(b"a\0");
    expected.extend([0, 0]); // pad to 4
    expected.extend(1u32.to_le_bytes());
    expected.extend(2u32.to_le_bytes());
    expected.extend(b"j\0");
    expected.extend([0, 0]);
    expected.extend(1u32.to_le_bytes()); // ends at offset 32: already 8-aligned for float64
    expected.extend(0.5f64.to_le_bytes());
    expected.extend(0u32.to_le_bytes());
    expected.extend(0u32.to_le_bytes());
    assert_eq!(bytes, expected);
    let back: JointState = cdr_encoding::from_bytes::<_, byteorder_le::LE>(&bytes)
        .unwrap()
        .0;
    assert_eq!(back, msg);
}

mod byteorder_le {
    pub type LE = byteorder::LittleEndian;
}

#[test]
fn fixed_size_arrays_are_cdr_tuples_without_a_length() {
    // Imu: header (sec, nanosec, "" as length 1 + NUL, padded to 16 bytes), then 3 × (a
    // quaternion or vector, 9 float64 of covariance) with no sequence length in between.
    let mut msg = Imu::default();
    msg.orientation_covariance[8] = -1.0;
    msg.linear_acceleration.z = 9.81;
    let bytes = cdr_encoding::to_vec::<_, byteorder_le::LE>(&msg).unwrap();
    assert_eq!(bytes.len(), 16 + 32 + 72 + 24 + 72 + 24 + 72);
    assert_eq!(&bytes[16 + 32 + 64..16 + 32 + 72], &(-1.0f64).to_le_bytes());
    let (back, _) = cdr_encoding::from_bytes::<Imu, byteorder_le::LE>(&bytes).unwrap();
    assert_eq!(back, msg);
    let mut odom = Odometry::default();
    odom.twist.covariance[35] = 2.5;
    let bytes = cdr_encoding::to_vec::<_, byteorder_le::LE>(&odom).unwrap();
    let (back, _) = cdr_encoding::from_bytes::<Odometry, byteorder_le::LE>(&bytes).unwrap();
    assert_eq!(back, odom);
}
