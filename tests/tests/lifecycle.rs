//! Both nodes as managed (lifecycle) nodes, driven from rclpy with the `lifecycle_msgs`
//! services the way `ros2 lifecycle set` and a lifecycle manager drive them: started with
//! `autostart:=false`, a refused transition, a configure that fails and leaves the policy up,
//! configure → inactive (nothing commanded, the bridge not stepping; nor while unconfigured
//! or finalized), activate (observations and commands flow), deactivate (one zero command,
//! then silence), cleanup, shutdown, and a `transition_event` for every state change.
//!
//! One rclpy process runs the whole scenario (`tools/ros_peer/lifecycle.py`), so discovery
//! is paid once. Needs `cargo xtask provision` and the workspace binaries, as `nodes.rs`.

use std::process::Stdio;
use std::time::{Duration, Instant};

use egtqc_tests::nodes::{scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::workspace_root;
use egtqc_tests::{test_domain_id, RosPeer};
use serde_json::{json, Value};

/// The scenario's report: its `step` lines by name, its `events` lines by node.
struct Report {
    lines: Vec<Value>,
}

impl Report {
    fn step(&self, name: &str) -> &Value {
        self.lines
            .iter()
            .find(|l| l["kind"] == "step" && l["name"] == name)
            .unwrap_or_else(|| panic!("no step {name} in {:?}", self.lines))
    }

    /// (start label, goal label, transition id) of every event of `node`.
    fn events(&self, node: &str) -> Vec<(String, String, u64)> {
        let line = self
            .lines
            .iter()
            .find(|l| l["kind"] == "events" && l["node"] == node)
            .unwrap_or_else(|| panic!("no events of {node}"));
        line["events"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                (
                    e["start_state"]["label"].as_str().unwrap().to_string(),
                    e["goal_state"]["label"].as_str().unwrap().to_string(),
                    e["transition"]["id"].as_u64().unwrap(),
                )
            })
            .collect()
    }
}

/// Runs `tools/ros_peer/lifecycle.py` in the peer's environment.
fn run_scenario(peer: &RosPeer, checkpoint: &str, limit: Duration) -> Report {
    let env = peer.env();
    let script = workspace_root().join("tools/ros_peer/lifecycle.py");
    let mut command = std::process::Command::new(&env.python);
    command
        .arg(script)
        .args(["--checkpoint", checkpoint, "--timeout", "20"]);
    for name in &env.removed {
        command.env_remove(name);
    }
    command.envs(env.vars.iter().map(|(k, v)| (k, v)));
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start lifecycle.py");
    let started = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if started.elapsed() > limit {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().expect("lifecycle.py output");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<Value> = stdout
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert!(
        out.status.success() && lines.iter().any(|l| l["kind"] == "done"),
        "lifecycle.py failed ({:?}):\n{stdout}\n{stderr}",
        out.status
    );
    Report { lines }
}

fn pairs(events: &[(String, String, u64)]) -> Vec<(&str, &str)> {
    events
        .iter()
        .map(|(a, b, _)| (a.as_str(), b.as_str()))
        .collect()
}

/// The events of a full cycle after the first configure: inactive, active, inactive,
/// unconfigured, finalized.
const CYCLE: [(&str, &str); 10] = [
    ("unconfigured", "configuring"),
    ("configuring", "inactive"),
    ("inactive", "activating"),
    ("activating", "active"),
    ("active", "deactivating"),
    ("deactivating", "inactive"),
    ("inactive", "cleaningup"),
    ("cleaningup", "unconfigured"),
    ("unconfigured", "shuttingdown"),
    ("shuttingdown", "finalized"),
];

fn check_queries(r: &Report) {
    let start = r.step("start");
    let unconfigured = json!({"id": 1, "label": "unconfigured"});
    assert_eq!(start["policy"], unconfigured, "{start}");
    assert_eq!(start["bridge"], unconfigured, "{start}");
    assert_eq!(start["states"].as_array().unwrap().len(), 11, "{start}");
    assert_eq!(start["states"][10], json!([15, "errorprocessing"]));
    assert_eq!(
        start["available"],
        json!([
            [1, "configure", "unconfigured", "configuring"],
            [5, "shutdown", "unconfigured", "shuttingdown"]
        ])
    );
    assert_eq!(start["graph"].as_array().unwrap().len(), 25);
    assert_eq!(start["graph"], start["bridge_graph"]);
    assert_eq!(start["get_action"]["success"], json!(false));
    assert!(start["get_action"]["message"]
        .as_str()
        .unwrap()
        .contains("unconfigured"));
    // activate from unconfigured: refused, by id and by label, nothing changes (and no
    // transition_event, see check_events); nothing is stepped or commanded.
    let refused = r.step("activate_unconfigured");
    for node in ["policy", "bridge"] {
        assert_eq!(refused[node]["success"], json!(false), "{refused}");
        assert_eq!(refused[node]["state"], unconfigured, "{refused}");
    }
    assert_eq!(refused["commands"], json!([]), "{refused}");
    assert_eq!(refused["observations"], json!([]), "{refused}");
}

fn check_failed_configure(r: &Report) {
    let failed = r.step("configure_missing");
    assert_eq!(failed["policy"]["success"], json!(false), "{failed}");
    assert_eq!(failed["policy"]["state"]["label"], json!("unconfigured"));
    let diagnostics = failed["diagnostics"].as_array().unwrap();
    let error = diagnostics
        .iter()
        .find(|d| d["message"].as_str().unwrap().contains("configure failed"))
        .unwrap_or_else(|| panic!("no failed configure in /diagnostics: {failed}"));
    assert!(
        error["message"]
            .as_str()
            .unwrap()
            .contains("does-not-exist"),
        "{error}"
    );
    // `byte` comes through rclpy as one-byte `bytes`, printed as [n].
    assert!(
        error["level"] == json!([2]) || error["level"] == json!(2),
        "{error}"
    );
    let set = r.step("set_checkpoint");
    assert_eq!(set["result"]["successful"], json!(true), "{set}");
}

fn check_cycle(r: &Report) {
    let inactive = json!({"id": 2, "label": "inactive"});
    let configured = r.step("configure");
    assert_eq!(configured["policy"]["state"], inactive, "{configured}");
    assert_eq!(configured["bridge"]["state"], inactive, "{configured}");
    assert_eq!(
        configured["locked"]["successful"],
        json!(false),
        "{configured}"
    );
    assert!(configured["get_action"]["message"]
        .as_str()
        .unwrap()
        .contains("inactive"));
    assert_eq!(
        configured["commands"],
        json!([]),
        "inactive: nothing commanded"
    );
    assert_eq!(
        configured["observations"],
        json!([]),
        "inactive: not stepping"
    );
    assert_eq!(configured["available"][0][1], json!("cleanup"));

    let active = r.step("activate");
    for node in ["policy", "bridge"] {
        assert_eq!(active[node]["state"]["label"], json!("active"), "{active}");
    }
    assert_eq!(active["get_action"]["success"], json!(true), "{active}");
    assert!(
        active["observations"].as_array().unwrap().len() >= 5,
        "{active}"
    );
    let commands = active["commands"].as_array().unwrap();
    assert!(
        commands.iter().any(|c| c[1] != json!([0.0])),
        "the policy commands while active: {active}"
    );

    // Deactivate: exactly one zero command is the last thing commanded, then silence
    // (the watchdog, which would repeat zeros every 0.5 s, is off too).
    let off = r.step("deactivate_policy");
    assert_eq!(off["policy"]["state"]["label"], json!("inactive"), "{off}");
    let commands = off["commands"].as_array().unwrap();
    let zeros = commands.iter().filter(|c| c[1] == json!([0.0])).count();
    assert_eq!(zeros, 1, "one zero command: {off}");
    assert_eq!(commands.last().unwrap()[1], json!([0.0]), "{off}");
    let answered = off["answered_s"].as_f64().unwrap();
    assert!(
        commands
            .iter()
            .all(|c| c[0].as_f64().unwrap() <= answered + 0.3),
        "silence after the deactivate: {off}"
    );
    let off = r.step("deactivate_bridge");
    assert_eq!(off["bridge"]["state"]["label"], json!("inactive"), "{off}");
    let answered = off["answered_s"].as_f64().unwrap();
    assert!(
        off["observations"]
            .as_array()
            .unwrap()
            .iter()
            .all(|t| t.as_f64().unwrap() <= answered + 0.3),
        "the bridge stops stepping: {off}"
    );

    let cleaned = r.step("cleanup");
    for node in ["policy", "bridge"] {
        assert_eq!(cleaned[node]["state"]["label"], json!("unconfigured"));
    }
    assert_eq!(cleaned["unlocked"]["successful"], json!(true), "{cleaned}");
    assert_eq!(
        cleaned["get_action"]["success"],
        json!(false),
        "unloaded: {cleaned}"
    );
    let shut = r.step("shutdown");
    for node in ["policy", "bridge"] {
        assert_eq!(shut[node]["success"], json!(true), "{shut}");
        assert_eq!(shut[node]["state"], json!({"id": 4, "label": "finalized"}));
    }
    assert_eq!(shut["again"]["success"], json!(false), "{shut}");
    assert_eq!(shut["available"], json!([]), "{shut}");
    assert_eq!(shut["commands"], json!([]), "finalized: {shut}");
    assert_eq!(shut["observations"], json!([]), "finalized: {shut}");
}

fn check_events(r: &Report) {
    let policy = r.events("/egtqc_policy");
    let mut expected = vec![
        ("unconfigured", "configuring"),
        ("configuring", "errorprocessing"),
        ("errorprocessing", "unconfigured"),
    ];
    expected.extend(CYCLE);
    assert_eq!(pairs(&policy), expected, "{policy:?}");
    let ids: Vec<u64> = policy.iter().map(|e| e.2).collect();
    assert_eq!(ids, [1, 12, 60, 1, 10, 3, 30, 4, 40, 2, 20, 5, 50]);
    let bridge = r.events("/sim_bridge");
    assert_eq!(pairs(&bridge), CYCLE, "{bridge:?}");
}

#[test]
fn both_nodes_follow_the_lifecycle_from_rclpy() {
    let t0 = Instant::now();
    let domain = test_domain_id(83);
    let tmp = scratch("lifecycle");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    let missing = dir.join("does-not-exist");
    let manual = ["--ros-args", "-p", "autostart:=false"];
    let mut bridge_args = vec!["--task", "pendulum", "--duration", "60"];
    bridge_args.extend(manual);
    let bridge = NodeProcess::spawn("sim_bridge", &bridge_args, domain, dir);
    let missing = missing.to_str().unwrap();
    let mut policy_args = vec!["--checkpoint", missing, "--duration", "60"];
    policy_args.extend(manual);
    let policy = NodeProcess::spawn("egtqc_node", &policy_args, domain, dir);
    let peer = RosPeer::for_test(domain);

    let report = run_scenario(&peer, checkpoint.to_str().unwrap(), Duration::from_secs(60));
    check_queries(&report);
    check_failed_configure(&report);
    check_cycle(&report);
    check_events(&report);

    // Finalized nodes stay up until stopped, and then exit cleanly with their summaries.
    let policy = policy.terminate(Duration::from_secs(10));
    let bridge = bridge.terminate(Duration::from_secs(10));
    assert!(policy.status.success(), "{policy:?}");
    assert!(bridge.status.success(), "{bridge:?}");
    let p = policy.policy_summary();
    assert!(p.counters.commands >= 1, "{p:?}");
    let b = bridge.bridge_summary();
    assert!(b.steps >= 5, "{b:?}");
    eprintln!("lifecycle test: {:.1} s", t0.elapsed().as_secs_f64());
}
