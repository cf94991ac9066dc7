//! DDS Security following the SROS2 conventions: a keystore made by `egtqc security`, the
//! real `egtqc_policy` and `sim_bridge` binaries started with `ROS_SECURITY_ENABLE=true`,
//! `ROS_SECURITY_KEYSTORE` and `ROS_SECURITY_STRATEGY=Enforce` (each node in the enclave of
//! its fully qualified name), and then, on that domain:
//!
//! - the two secured nodes close the control loop with each other, and a secured Rust
//!   participant (RustDDS's built-in plugins, its own enclave) reads observations and gets a
//!   `get_action` reply;
//! - an unsecured Rust participant neither discovers the secured endpoints nor reads an
//!   observation nor gets a `get_action` reply;
//! - the rclpy peer cannot either: its Fast DDS (the ROS 2 wheels' libfastdds) is built
//!   without the DDS Security plugins (no `builtin.PKI-DH` in it) and its environment has no
//!   `ROS_SECURITY_*`, so it is an unauthenticated participant, which the governance
//!   (`allow_unauthenticated_participants=false`, encrypted discovery) shuts out; a secured
//!   rclpy peer cannot be had here at all;
//! - a secured participant whose permissions lack `rt/sim_bridge/observation` is refused a
//!   reader on it (and keeps what its permissions grant: a `get_action` reply);
//!
//! and, without DDS: `Enforce` with a missing enclave stops a node with a message naming
//! the missing files and the command that makes them, `Permissive` warns and runs unsecured,
//! and the keystore commands refuse bad paths.
//!
//! Needs the binaries built with security (see this crate's `security` feature) and
//! `cargo xtask provision` (the rclpy peer).

use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use egtqc_msgs::{GetActionRequest, GetActionResponse, Observation};
use egtqc_tests::nodes::{binary, scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::raw_dds::Caller;
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id, PeerError, RosPeer};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use rustdds::{DomainParticipantBuilder, DomainParticipantSecurityConfigFiles};
use serde_json::json;

/// Discovery with the security handshake (authentication, key exchange) on 2 loaded cores.
const DISCOVERY: Duration = Duration::from_secs(30);
/// How long a refused participant is given to (not) see what it must not.
const REFUSED: Duration = Duration::from_secs(6);
const OBSERVATION: &str = "/sim_bridge/observation";
const OBSERVATION_TYPE: &str = "egtqc_msgs/msg/Observation";
const GET_ACTION: &str = "/egtqc_policy/get_action";

/// The packages whose binaries these tests run, with their DDS Security feature.
const SECURED_BINARIES: [&str; 3] = ["egtqc_cli", "egtqc_node", "sim_bridge"];

/// Builds the node binaries with DDS Security (a no-op after `cargo xtask test`'s build).
/// Needed because another test of the same run may have rebuilt them plain: the colcon
/// test builds what a plain `colcon build` builds, into the same target folder.
fn secured_binaries() {
    static BUILT: std::sync::Once = std::sync::Once::new();
    BUILT.call_once(|| {
        let exe = std::env::current_exe().expect("test executable path");
        let target = exe
            .ancestors()
            .nth(3)
            .expect("<target>/<profile>/deps/<test>");
        let features: Vec<String> = SECURED_BINARIES
            .iter()
            .map(|p| format!("{p}/security"))
            .collect();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut build = Command::new(cargo);
        build.args(["build", "--release", "--locked", "--bins"]);
        for p in SECURED_BINARIES {
            build.args(["-p", p]);
        }
        let status = build
            .args(["--features", &features.join(",")])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("CARGO_TARGET_DIR", target)
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building the secured binaries failed");
    });
}

/// Runs `egtqc security ARGS`; its output, or the failure's stderr as `Err`.
fn egtqc_security(args: &[&str]) -> Result<String, String> {
    secured_binaries();
    let out = Command::new(binary("egtqc"))
        .arg("security")
        .args(args)
        .output()
        .expect("run egtqc security");
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    if out.status.success() {
        Ok(text(&out.stdout))
    } else {
        Err(text(&out.stderr))
    }
}

/// A keystore with the enclaves of both nodes, a full-permission test enclave and one whose
/// subscriptions lack the observation topic.
fn keystore(dir: &Path) -> PathBuf {
    let ks = dir.join("keystore");
    let ks_s = ks.to_str().unwrap();
    egtqc_security(&["keystore", "create", ks_s]).unwrap();
    for enclave in ["/egtqc_policy", "/sim_bridge", "/sec_test/tester"] {
        egtqc_security(&["enclave", "create", ks_s, enclave]).unwrap();
    }
    let mut restricted = vec!["enclave", "create", ks_s, "/sec_test/restricted"];
    for pattern in ["ros_discovery_info", "rt/parameter_events", "rq/*", "rr/*"] {
        restricted.extend(["--allow-subscribe", pattern]);
    }
    egtqc_security(&restricted).unwrap();
    ks
}

fn secured_env(keystore: &Path, strategy: &'static str) -> Vec<(&'static str, String)> {
    vec![
        ("ROS_SECURITY_ENABLE", "true".into()),
        ("ROS_SECURITY_KEYSTORE", keystore.to_str().unwrap().into()),
        ("ROS_SECURITY_STRATEGY", strategy.into()),
    ]
}

fn borrowed<'a>(env: &'a [(&'static str, String)]) -> Vec<(&'static str, &'a str)> {
    env.iter().map(|(k, v)| (*k, v.as_str())).collect()
}

/// A loopback ros2-client context secured with the files of enclave folder `enclave`, made
/// with RustDDS directly (not through egtqc_ros), as any other RustDDS application would.
fn secured_context(domain: u16, enclave: &Path) -> Context {
    let files =
        DomainParticipantSecurityConfigFiles::with_ros_default_names(enclave, String::new());
    let participant = DomainParticipantBuilder::new(domain)
        .with_only_networks([Ipv4Addr::LOCALHOST])
        .builtin_security(files)
        .build()
        .unwrap_or_else(|e| panic!("secured participant ({}): {e:?}", enclave.display()));
    Context::from_domain_participant(participant).expect("context")
}

fn qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// A test node with a spinner (which feeds discovery and ros2-client's graph).
fn test_node(ctx: &Context, name: &str) -> Node {
    let mut node = ctx
        .new_node(
            NodeName::new("/sec_test", name).unwrap(),
            NodeOptions::new(),
        )
        .expect("node");
    spawn_spinner(&mut node).expect("spinner");
    node
}

/// Observations a reader on `node` gets within `limit` (stopping at the first).
fn first_observation(node: &mut Node, limit: Duration) -> Result<Option<Observation>, String> {
    let topic = node
        .create_topic(
            &Name::parse(OBSERVATION).unwrap(),
            MessageTypeName::new("egtqc_msgs", "Observation"),
            &qos(),
        )
        .map_err(|e| format!("topic: {e:?}"))?;
    let sub = node
        .create_subscription::<Observation>(&topic, None)
        .map_err(|e| format!("subscription: {e:?}"))?;
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Ok(Some((obs, _))) = sub.take() {
            return Ok(Some(obs));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(None)
}

type GetAction = Caller<GetActionRequest, GetActionResponse>;

/// A `get_action` client, made before discovery completes (see [`test_node`]).
fn get_action_client(node: &mut Node) -> GetAction {
    Caller::new(
        node,
        "/egtqc_policy",
        "get_action",
        ("egtqc_msgs", "GetAction"),
    )
}

fn get_action(caller: &mut GetAction, limit: Duration) -> Option<GetActionResponse> {
    let request = GetActionRequest {
        observation: vec![1.0, 0.0, 0.0],
        desired_goal: vec![],
        deterministic: true,
    };
    caller.call_until_answered(&request, limit)
}

/// The rclpy peer's three attempts, run at once: discover the observation topic and the
/// service, echo an observation, call `get_action`. Each must fail.
fn rclpy_is_shut_out(peer: &RosPeer) {
    std::thread::scope(|s| {
        let call = s.spawn(|| {
            let request =
                json!({"observation": [1.0, 0.0, 0.0], "desired_goal": [], "deterministic": true});
            peer.call(GET_ACTION, "egtqc_msgs/srv/GetAction", &request, REFUSED)
        });
        let echo = peer
            .start_echo(OBSERVATION, OBSERVATION_TYPE, 1, REFUSED)
            .expect("start echo");
        // The secured nodes, not topic or service names: the refused readers and callers
        // (this peer's own echo and call among them) announce those themselves.
        let graph = peer.graph(&["/sim_bridge", "/egtqc_policy"], &[], &[], REFUSED);
        match graph {
            Err(PeerError::Failed(run)) => assert!(run.message.contains("not seen"), "{run}"),
            other => panic!("rclpy discovered secured entities: {other:?}"),
        }
        match RosPeer::messages(echo, REFUSED * 3) {
            Err(PeerError::Failed(run)) => {
                assert!(run.message.contains("no publisher"), "{run}")
            }
            other => panic!("rclpy read a secured observation: {other:?}"),
        }
        match call.join().unwrap() {
            Err(PeerError::Failed(run)) => assert!(run.message.contains("not available"), "{run}"),
            other => panic!("rclpy called the secured get_action: {other:?}"),
        }
    });
}

/// An unsecured Rust participant: no secured writer or reader in its discovery, no
/// observation, no `get_action` reply.
fn unsecured_rust_is_shut_out(domain: u16) {
    let ctx = loopback_context(domain).expect("context");
    let mut node = test_node(&ctx, "stranger");
    let mut caller = get_action_client(&mut node);
    let obs = first_observation(&mut node, REFUSED).unwrap();
    assert!(obs.is_none(), "an unsecured reader got {obs:?}");
    assert!(get_action(&mut caller, Duration::from_secs(2)).is_none());
    // Only the secured nodes write observations and read get_action requests (other
    // refused participants read the one and write the other).
    let dp = ctx.domain_participant();
    let writers = dp.discovered_writers();
    let readers = dp.discovered_readers();
    let seen: Vec<&String> = writers
        .iter()
        .map(|w| &w.publication_topic_data.topic_name)
        .filter(|t| *t == "rt/sim_bridge/observation")
        .chain(
            readers
                .iter()
                .map(|r| r.subscription_topic_data.topic_name())
                .filter(|t| *t == "rq/egtqc_policy/get_actionRequest"),
        )
        .collect();
    assert!(
        seen.is_empty(),
        "an unsecured participant discovered {seen:?}"
    );
}

#[test]
fn secured_nodes_serve_secured_peers_only() {
    let started = Instant::now();
    let domain = test_domain_id(101);
    let tmp = scratch("security");
    let dir = tmp.path();
    let ks = keystore(dir);
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    // The test's secured participant, with its endpoints, before the nodes: discovery and
    // the security handshakes then run while the nodes start.
    let ctx = secured_context(domain, &ks.join("enclaves/sec_test/tester"));
    let mut node = test_node(&ctx, "tester");
    let mut caller = get_action_client(&mut node);
    let env = secured_env(&ks, "Enforce");
    let env = borrowed(&env);
    let bridge = NodeProcess::spawn_with_env(
        "sim_bridge",
        &["--task", "pendulum", "--duration", "90"],
        &env,
        domain,
        dir,
    );
    let policy = NodeProcess::spawn_with_env(
        "egtqc_node",
        &[
            "--checkpoint",
            checkpoint.to_str().unwrap(),
            "--duration",
            "90",
        ],
        &env,
        domain,
        dir,
    );
    let spawned = Instant::now();
    let peer = RosPeer::for_test(domain);
    let logs = || {
        // RustDDS logs every refused or undecodable message at error level: keep the rest.
        let quiet = |log: String| -> String {
            log.lines()
                .filter(|l| !l.contains("rustdds::"))
                .collect::<Vec<_>>()
                .join("\n")
        };
        format!(
            "bridge:\n{}\npolicy:\n{}",
            quiet(bridge.logs()),
            quiet(policy.logs())
        )
    };

    // The refused ones run beside the secured one, which shares their wall time.
    std::thread::scope(|s| {
        let rclpy = s.spawn(|| rclpy_is_shut_out(&peer));
        let stranger = s.spawn(|| unsecured_rust_is_shut_out(domain));
        let restricted = s.spawn(|| {
            let ctx = secured_context(domain, &ks.join("enclaves/sec_test/restricted"));
            let mut node = test_node(&ctx, "restricted");
            let mut caller = get_action_client(&mut node);
            let refused = first_observation(&mut node, Duration::ZERO);
            let reply = get_action(&mut caller, DISCOVERY);
            (refused, reply.is_some_and(|r| r.success))
        });

        let obs = first_observation(&mut node, DISCOVERY).unwrap();
        assert!(
            obs.is_some_and(|o| o.observation.len() == 3),
            "no observation for a secured reader\n{}",
            logs()
        );
        let first_obs_s = spawned.elapsed().as_secs_f64();
        let reply = get_action(&mut caller, DISCOVERY);
        let reply_s = spawned.elapsed().as_secs_f64();
        eprintln!(
            "secured Rust participant, from the nodes' start: first observation {first_obs_s:.2} \
             s, first get_action reply {reply_s:.2} s"
        );
        assert!(
            reply
                .as_ref()
                .is_some_and(|r| r.success && r.action.len() == 1),
            "get_action for a secured caller: {reply:?}\n{}",
            logs()
        );

        let (refused, served) = restricted.join().unwrap();
        match refused {
            Err(e) => assert!(e.contains("not allowed by security"), "{e}"),
            Ok(obs) => panic!("a reader outside its permissions was created (got {obs:?})"),
        }
        assert!(
            served,
            "the restricted participant lost what it may do\n{}",
            logs()
        );
        stranger.join().unwrap();
        rclpy.join().unwrap();
    });

    // The two secured nodes closed the loop with each other: the bridge took the policy's
    // commands.
    let policy = policy.terminate(Duration::from_secs(10));
    let bridge = bridge.terminate(Duration::from_secs(10));
    assert!(policy.status.success(), "{policy:?}");
    assert!(bridge.status.success(), "{bridge:?}");
    let summary = bridge.bridge_summary();
    assert!(
        summary.commands_accepted > 0,
        "the bridge took no command from the secured policy: {summary:?}"
    );
    for log in [&policy.stderr, &bridge.stderr] {
        assert!(log.contains("DDS Security: enclave"), "{log}");
    }
    eprintln!(
        "secured interop and refusals: {:.1} s",
        started.elapsed().as_secs_f64()
    );
}

#[test]
fn strategy_decides_what_a_missing_enclave_does() {
    let domain = test_domain_id(102);
    let tmp = scratch("security-strategy");
    let dir = tmp.path();
    let ks = dir.join("keystore");
    let ks_s = ks.to_str().unwrap();
    egtqc_security(&["keystore", "create", ks_s]).unwrap();
    let bridge = |strategy, extra: &[(&'static str, &'static str)]| {
        let mut env = secured_env(&ks, strategy);
        env.extend(extra.iter().map(|(k, v)| (*k, v.to_string())));
        NodeProcess::spawn_with_env(
            "sim_bridge",
            &["--task", "pendulum", "--duration", "1"],
            &borrowed(&env),
            domain,
            dir,
        )
        .wait(Duration::from_secs(30))
    };

    // Enforce: no enclave /sim_bridge in the keystore, so no start.
    let enforced = bridge("Enforce", &[]);
    assert!(!enforced.status.success(), "{enforced:?}");
    for part in ["lacks", "cert.pem", "egtqc security enclave create"] {
        assert!(enforced.stderr.contains(part), "{}", enforced.stderr);
    }
    // Permissive: a warning, and an unsecured run.
    let permissive = bridge("Permissive", &[]);
    assert!(permissive.status.success(), "{permissive:?}");
    assert!(
        permissive.stderr.contains("WITHOUT DDS Security"),
        "{}",
        permissive.stderr
    );
    // A value rcl would read as "off" is refused rather than run unsecured.
    let typo = bridge("Enforce", &[("ROS_SECURITY_ENABLE", "True")]);
    assert!(!typo.status.success(), "{typo:?}");
    assert!(
        typo.stderr.contains("ROS_SECURITY_ENABLE"),
        "{}",
        typo.stderr
    );
    // The override picks another enclave (here one that exists).
    egtqc_security(&["enclave", "create", ks_s, "/robot/bridge"]).unwrap();
    let overridden = bridge(
        "Enforce",
        &[("ROS_SECURITY_ENCLAVE_OVERRIDE", "/robot/bridge")],
    );
    assert!(overridden.status.success(), "{overridden:?}");
    assert!(
        overridden.stderr.contains("enclave /robot/bridge"),
        "{}",
        overridden.stderr
    );

    // The keystore commands refuse what they cannot do.
    let again = egtqc_security(&["keystore", "create", ks_s]).unwrap_err();
    assert!(again.contains("already a keystore"), "{again}");
    let nowhere = dir.join("not-a-keystore");
    let e = egtqc_security(&["enclave", "create", nowhere.to_str().unwrap(), "/x"]).unwrap_err();
    assert!(e.contains("not a keystore"), "{e}");
    let e = egtqc_security(&["enclave", "create", ks_s, "relative"]).unwrap_err();
    assert!(e.contains("absolute"), "{e}");
}
