//! The wire between ros2-client (RustDDS) and a real ROS 2 peer (rclpy on Fast DDS, ROS 2
//! Kilted wheels) works both ways: topics (custom and standard types), services, the graph
//! and parameters. Needs `cargo xtask provision` (the rclpy venv and the egtqc_msgs build).
//!
//! Each test runs its own Rust node on its own domain, on loopback only.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use egtqc_msgs::{
    Float64MultiArray, GetActionRequest, GetActionResponse, Header, JointState, LearnerStatus,
    MultiArrayDimension, MultiArrayLayout, Observation, RosType, SetBoolRequest, SetBoolResponse,
    Time,
};
use egtqc_tests::{block_on_timeout, loopback_context, spawn_spinner, test_domain_id, RosPeer};
use ros2_client::{
    qos::{Durability, History, WhenFull},
    Publisher,
};
use ros2_client::{
    Message, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue, QosProfile,
    ServiceMapping, ServiceTypeName,
};
use serde_json::{json, Value};

/// Discovery between RustDDS and Fast DDS takes a few seconds; this is the most any step
/// may wait for it.
const DISCOVERY: Duration = Duration::from_secs(20);

fn qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

fn node(domain_id: u16, name: &str, options: NodeOptions) -> Node {
    let ctx = loopback_context(domain_id).unwrap_or_else(|e| panic!("{e}"));
    let mut node = ctx
        .new_node(NodeName::new("/egtqc_test", name).unwrap(), options)
        .unwrap();
    spawn_spinner(&mut node).unwrap();
    node
}

/// `pkg/msg/Name` -> ros2-client's type name.
fn type_name<T: RosType>() -> MessageTypeName {
    let (pkg, name) = egtqc_msgs::split_type_name(T::TYPE_NAME).unwrap();
    MessageTypeName::new(pkg, name)
}

fn publisher<T: RosType + Message>(node: &mut Node, topic: &str) -> Publisher<T> {
    let topic = node
        .create_topic(&Name::parse(topic).unwrap(), type_name::<T>(), &qos())
        .unwrap();
    node.create_publisher(&topic, None).unwrap()
}

fn stamp() -> Header {
    Header {
        stamp: Time {
            sec: 1_765_000_000,
            nanosec: 123_456_789,
        },
        frame_id: "world".into(),
    }
}

/// (a) Rust publishes the custom `egtqc_msgs/msg/Observation` and the standard
/// `sensor_msgs/msg/JointState`; rclpy receives equal values (the custom type through the
/// rosidl-generated Python package built by `cargo xtask provision`).
#[test]
fn rclpy_echo_receives_what_rust_publishes() {
    let domain = test_domain_id(1);
    let peer = RosPeer::for_test(domain);
    let mut node = node(domain, "talker", NodeOptions::new());
    let obs_pub = publisher::<Observation>(&mut node, "/egtqc_test/observation");
    let js_pub = publisher::<JointState>(&mut node, "/egtqc_test/joint_states");

    let obs = Observation {
        header: stamp(),
        observation: vec![0.1, -2.5, 1e-300, std::f64::consts::PI],
        achieved_goal: vec![1.0, 2.0, 3.0],
        desired_goal: vec![-1.0, 0.0, 0.5],
        applied_action: vec![0.25, -0.75],
        reward: -1.0 / 3.0,
        terminated: false,
        truncated: true,
        episode: 42,
        step: 999,
    };
    let js = JointState {
        header: stamp(),
        name: vec!["shoulder".into(), "elbow".into()],
        position: vec![0.5, -0.125],
        velocity: vec![1.5, 0.0],
        effort: vec![],
    };

    let started = Instant::now();
    let mut obs_echo = peer
        .start_echo(
            "/egtqc_test/observation",
            Observation::TYPE_NAME,
            2,
            DISCOVERY,
        )
        .unwrap();
    let mut js_echo = peer
        .start_echo(
            "/egtqc_test/joint_states",
            JointState::TYPE_NAME,
            2,
            DISCOVERY,
        )
        .unwrap();
    let deadline = Instant::now() + DISCOVERY + Duration::from_secs(10);
    while !(obs_echo.finished() && js_echo.finished()) {
        assert!(Instant::now() < deadline, "echo did not finish");
        obs_pub.publish(obs.clone()).unwrap();
        js_pub.publish(js.clone()).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let matched_after = obs_echo
        .lines_so_far()
        .unwrap()
        .iter()
        .find(|l| l["kind"] == "matched")
        .map(|l| l["after_s"].clone());
    eprintln!(
        "echo: publisher matched after {matched_after:?} s (peer-side), both echoes done after {:?}",
        started.elapsed()
    );

    let got = RosPeer::messages(obs_echo, Duration::from_secs(5)).unwrap();
    assert_eq!(got.len(), 2);
    for m in &got {
        let back: Observation = serde_json::from_value(m.clone()).unwrap();
        assert_eq!(back, obs, "rclpy saw {m}");
    }
    let got = RosPeer::messages(js_echo, Duration::from_secs(5)).unwrap();
    assert_eq!(got.len(), 2);
    for m in &got {
        let back: JointState = serde_json::from_value(m.clone()).unwrap();
        assert_eq!(back, js, "rclpy saw {m}");
    }
}

/// (b) rclpy publishes `std_msgs/msg/Float64MultiArray`; a Rust subscription receives it.
#[test]
fn rust_subscriber_receives_what_rclpy_publishes() {
    let domain = test_domain_id(2);
    let peer = RosPeer::for_test(domain);
    let mut node = node(domain, "listener", NodeOptions::new());
    let topic = node
        .create_topic(
            &Name::parse("/egtqc_test/command").unwrap(),
            type_name::<Float64MultiArray>(),
            &qos(),
        )
        .unwrap();
    let sub = node
        .create_subscription::<Float64MultiArray>(&topic, None)
        .unwrap();

    let sent = Float64MultiArray {
        layout: MultiArrayLayout {
            dim: vec![MultiArrayDimension {
                label: "joints".into(),
                size: 3,
                stride: 3,
            }],
            data_offset: 0,
        },
        data: vec![0.5, -1.25, 1e-9],
    };
    let msg = serde_json::to_value(&sent).unwrap();
    let publishing = std::thread::spawn(move || {
        peer.publish(
            "/egtqc_test/command",
            Float64MultiArray::TYPE_NAME,
            &msg,
            20.0,
            5,
            DISCOVERY,
        )
    });

    let deadline = Instant::now() + DISCOVERY + Duration::from_secs(10);
    let mut received = Vec::new();
    while received.len() < 5 && Instant::now() < deadline {
        match sub.take().unwrap() {
            Some((m, _info)) => received.push(m),
            None => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    let lines = publishing.join().unwrap().unwrap();
    eprintln!("pub: {lines:?}");
    assert!(lines
        .iter()
        .any(|l| l["kind"] == "published" && l["count"] == 5));
    assert_eq!(received.len(), 5, "got {received:?}");
    assert!(received.iter().all(|m| *m == sent), "got {received:?}");
}

/// (c) A Rust `egtqc_msgs/srv/GetAction` server (ServiceMapping::Enhanced) answers rclpy.
#[test]
fn rust_service_answers_rclpy_call() {
    let domain = test_domain_id(3);
    let peer = RosPeer::for_test(domain);
    let mut node = node(domain, "policy", NodeOptions::new());
    let server = node
        .create_server::<GetActionRequest, GetActionResponse>(
            ServiceMapping::Enhanced,
            &Name::parse("/egtqc_test/get_action").unwrap(),
            &ServiceTypeName::new("egtqc_msgs", "GetAction"),
            qos(),
            qos(),
        )
        .unwrap();

    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = stop.clone();
    let serving = std::thread::spawn(move || {
        let mut served = Vec::new();
        while !stop_server.load(Ordering::Relaxed) {
            match server.receive_request().unwrap() {
                Some((id, req)) => {
                    let resp = GetActionResponse {
                        success: true,
                        message: format!("{} inputs", req.observation.len()),
                        action: req.observation.iter().map(|x| x * 2.0).collect(),
                        return_mean: req.desired_goal.iter().sum(),
                        return_std: if req.deterministic { 0.0 } else { 1.0 },
                        return_atoms: vec![-1.0, 0.0, 1.0],
                        policy_version: 7,
                    };
                    server.send_response(id, resp).unwrap();
                    served.push(req);
                }
                None => std::thread::sleep(Duration::from_millis(5)),
            }
        }
        served
    });

    let request = GetActionRequest {
        observation: vec![0.5, -1.5, 2.0],
        desired_goal: vec![1.0, 2.5],
        deterministic: true,
    };
    let answer = peer.call(
        "/egtqc_test/get_action",
        "egtqc_msgs/srv/GetAction",
        &serde_json::to_value(&request).unwrap(),
        DISCOVERY,
    );
    stop.store(true, Ordering::Relaxed);
    let served = serving.join().unwrap();
    let answer = answer.unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "call: service ready after {} s, call took {} s",
        answer["wait_s"], answer["call_s"]
    );
    let response: GetActionResponse = serde_json::from_value(answer["data"].clone()).unwrap();
    assert_eq!(
        response,
        GetActionResponse {
            success: true,
            message: "3 inputs".into(),
            action: vec![1.0, -3.0, 4.0],
            return_mean: 3.5,
            return_std: 0.0,
            return_atoms: vec![-1.0, 0.0, 1.0],
            policy_version: 7,
        }
    );
    assert_eq!(served, vec![request]);
}

fn names_types(list: &Value) -> Vec<(String, Vec<String>)> {
    list.as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let types = e["types"].as_array().unwrap();
            (
                e["name"].as_str().unwrap().to_string(),
                types
                    .iter()
                    .map(|t| t.as_str().unwrap().to_string())
                    .collect(),
            )
        })
        .collect()
}

fn has(list: &Value, name: &str, type_name: &str) -> bool {
    names_types(list)
        .iter()
        .any(|(n, t)| n == name && t.iter().any(|t| t == type_name))
}

/// (d) rclpy's graph API (what `ros2 node/topic/service list -t` print) sees the Rust node,
/// its topics and its service, with their types and per-node attribution.
#[test]
fn rclpy_graph_sees_rust_node_topics_and_services() {
    let domain = test_domain_id(4);
    let peer = RosPeer::for_test(domain);
    let mut node = node(domain, "graph_probe", NodeOptions::new());
    let _status = publisher::<LearnerStatus>(&mut node, "/egtqc_test/learner_status");
    let cmd_topic = node
        .create_topic(
            &Name::parse("/egtqc_test/command").unwrap(),
            type_name::<Float64MultiArray>(),
            &qos(),
        )
        .unwrap();
    let _cmd = node
        .create_subscription::<Float64MultiArray>(&cmd_topic, None)
        .unwrap();
    let _server = node
        .create_server::<GetActionRequest, GetActionResponse>(
            ServiceMapping::Enhanced,
            &Name::parse("/egtqc_test/get_action").unwrap(),
            &ServiceTypeName::new("egtqc_msgs", "GetAction"),
            qos(),
            qos(),
        )
        .unwrap();

    let graph = peer
        .graph(
            &["/egtqc_test/graph_probe"],
            &[
                "/egtqc_test/learner_status:egtqc_msgs/msg/LearnerStatus",
                "/egtqc_test/command:std_msgs/msg/Float64MultiArray",
            ],
            &["/egtqc_test/get_action:egtqc_msgs/srv/GetAction"],
            DISCOVERY,
        )
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!("graph: all entities seen after {} s", graph["after_s"]);
    eprintln!("graph: {graph}");

    assert!(graph["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .any(|n| n == "/egtqc_test/graph_probe"));
    assert!(has(
        &graph["topics"],
        "/egtqc_test/learner_status",
        "egtqc_msgs/msg/LearnerStatus"
    ));
    assert!(has(
        &graph["services"],
        "/egtqc_test/get_action",
        "egtqc_msgs/srv/GetAction"
    ));
    let info = &graph["node_info"]["/egtqc_test/graph_probe"];
    assert!(
        has(
            &info["publishers"],
            "/egtqc_test/learner_status",
            "egtqc_msgs/msg/LearnerStatus"
        ),
        "node info: {info}"
    );
    assert!(
        has(
            &info["subscribers"],
            "/egtqc_test/command",
            "std_msgs/msg/Float64MultiArray"
        ),
        "node info: {info}"
    );
    assert!(
        has(
            &info["services"],
            "/egtqc_test/get_action",
            "egtqc_msgs/srv/GetAction"
        ),
        "node info: {info}"
    );
}

/// (e) `ros2 param list/get/set` (through the rcl_interfaces services) against a Rust node
/// with declared parameters and `start_parameter_services(true)`.
#[test]
fn rclpy_param_get_set_on_rust_node() {
    let domain = test_domain_id(5);
    let peer = RosPeer::for_test(domain);
    let options = NodeOptions::new()
        .start_parameter_services(true)
        .declare_parameter("gain", ParameterValue::Double(0.5))
        .declare_parameter("label", ParameterValue::String("walker".into()))
        .declare_parameter("learning", ParameterValue::Boolean(true))
        .declare_parameter("steps", ParameterValue::Integer(1000));
    let node = node(domain, "params", options);
    let name = "/egtqc_test/params";
    let t = DISCOVERY;

    let names = peer.param_list(name, t).unwrap_or_else(|e| panic!("{e}"));
    for p in ["gain", "label", "learning", "steps"] {
        assert!(names.iter().any(|n| n == p), "{p} missing from {names:?}");
    }
    let gain = peer.param_get(name, "gain", t).unwrap();
    assert_eq!(
        (&gain["type"], &gain["value"]),
        (&json!("double"), &json!(0.5))
    );
    let label = peer.param_get(name, "label", t).unwrap();
    assert_eq!(
        (&label["type"], &label["value"]),
        (&json!("string"), &json!("walker"))
    );
    let steps = peer.param_get(name, "steps", t).unwrap();
    assert_eq!(
        (&steps["type"], &steps["value"]),
        (&json!("integer"), &json!(1000))
    );

    let set = peer.param_set(name, "gain", &json!(2.5), None, t).unwrap();
    assert_eq!(set["successful"], json!(true), "{set}");
    assert_eq!(
        node.get_parameter("gain"),
        Some(ParameterValue::Double(2.5))
    );
    let gain = peer.param_get(name, "gain", t).unwrap();
    assert_eq!(gain["value"], json!(2.5));

    let set = peer
        .param_set(name, "learning", &json!(false), None, t)
        .unwrap();
    assert_eq!(set["successful"], json!(true), "{set}");
    assert_eq!(
        node.get_parameter("learning"),
        Some(ParameterValue::Boolean(false))
    );
}

/// (f) The other direction of (c): a Rust client calls an rclpy `std_srvs/srv/SetBool` server.
#[test]
fn rust_client_calls_rclpy_service() {
    let domain = test_domain_id(6);
    let peer = RosPeer::for_test(domain);
    let mut node = node(domain, "caller", NodeOptions::new());
    let client = node
        .create_client::<SetBoolRequest, SetBoolResponse>(
            ServiceMapping::Enhanced,
            &Name::parse("/egtqc_test/arm").unwrap(),
            &ServiceTypeName::new("std_srvs", "SetBool"),
            qos(),
            qos(),
        )
        .unwrap();
    let serve = peer
        .spawn(&[
            "serve",
            "/egtqc_test/arm",
            "std_srvs/srv/SetBool",
            r#"{"success": true, "message": "armed"}"#,
            "--count",
            "1",
            "--timeout",
            "20",
        ])
        .unwrap();

    let started = Instant::now();
    block_on_timeout(client.wait_for_service(&node), DISCOVERY)
        .expect("the rclpy service did not appear");
    eprintln!("client: service matched after {:?}", started.elapsed());
    let id = client.send_request(SetBoolRequest { data: true }).unwrap();
    let deadline = Instant::now() + DISCOVERY;
    let response = loop {
        assert!(Instant::now() < deadline, "no response from rclpy");
        match client.receive_response().unwrap() {
            Some((rid, resp)) if rid == id => break resp,
            Some(_) | None => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    assert_eq!(
        response,
        SetBoolResponse {
            success: true,
            message: "armed".into()
        }
    );
    let lines = serve.wait(Duration::from_secs(20)).unwrap();
    let requests: Vec<&Value> = lines.iter().filter(|l| l["kind"] == "request").collect();
    assert_eq!(requests.len(), 1, "{lines:?}");
    assert_eq!(requests[0]["data"], json!({"data": true}));
}

/// A missing venv is an error that says how to fix it, never a silent pass.
#[test]
fn missing_venv_says_run_provision() {
    let empty = egtqc_tests::nodes::scratch("no-venv");
    let err = egtqc_tests::PeerEnv::new(empty.path(), 1).unwrap_err();
    assert!(
        err.to_string().contains("run `cargo xtask provision`"),
        "{err}"
    );
}
