//! A robot that speaks only standard interfaces, served without an adapter: `sim_bridge
//! --interfaces standard` publishes `/joint_states`, `/tf`, `/sensors/<name>` and takes
//! `/effort_controller/commands`, nothing of egtqc_msgs; the policy node, given the robot file
//! `egtqc robot-config` writes for the zoo's walker, assembles the observation from those and
//! commands the controller. Closed loop, over the same seeds, the walker scores as on the
//! custom-message path (the returns come from the bridge's bag, `egtqc bag eval`).
//!
//! Needs the workspace binaries (`cargo build --release --workspace --bins`); `cargo xtask
//! test` builds them.

use std::path::Path;
use std::time::Duration;

use egtqc_msgs::{DiagnosticArray, DiagnosticStatus};
use egtqc_tests::listen::Listener;
use egtqc_tests::nodes::{bag_eval_json, robot_config, scratch, NodeProcess};
use egtqc_tests::test_domain_id;

/// Seconds each session runs: lockstep walker episodes (1000 steps) take a few seconds each.
const SECONDS: &str = "40";

/// With a robot file the node's `/diagnostics` carry a `robot` entry naming the pacing
/// topic and counting steps and commands that went wrong; without one, no such entry.
fn check_robot_diagnostics(name: &str, heard: &[(std::time::Instant, DiagnosticArray)]) {
    let robot: Vec<&DiagnosticStatus> = heard
        .iter()
        .flat_map(|(_, a)| &a.status)
        .filter(|s| s.name == "egtqc_policy: robot")
        .collect();
    if name == "custom" {
        assert!(robot.is_empty(), "no robot file, no robot entry");
        return;
    }
    let last = robot
        .last()
        .unwrap_or_else(|| panic!("{name}: no robot entry in /diagnostics"));
    let value = |key: &str| {
        last.values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.clone())
            .unwrap_or_else(|| panic!("{key} missing: {last:?}"))
    };
    assert_eq!(value("pacing_topic"), "/joint_states");
    eprintln!(
        "{name}: robot diagnostics ({} entries): not_ready_steps {}, late_steps {}, \
         skipped_steps {}, refused_commands {}",
        robot.len(),
        value("not_ready_steps"),
        value("late_steps"),
        value("skipped_steps"),
        value("refused_commands")
    );
    assert_eq!(value("refused_commands"), "0", "{last:?}");
}

/// One session: the bridge with `interfaces`, the node with `node_args`; returns the
/// returns of the bridge's complete episodes and the node's summary JSON line.
fn session(
    name: &str,
    interfaces: &str,
    node_args: &[&str],
    salt: u16,
    dir: &Path,
) -> Vec<(u64, f64)> {
    let checkpoint = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/walker-walk/checkpoint");
    let domain = test_domain_id(salt);
    let record = dir.join(name);
    let record = record.to_str().unwrap();
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "dmc:walker-walk",
            "--fast",
            "--seed",
            "5",
            "--interfaces",
            interfaces,
            "--record",
            record,
            "--duration",
            SECONDS,
        ],
        domain,
        dir,
    );
    let mut args = vec![
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--duration",
        SECONDS,
        "--ros-args",
        "-p",
        "learning:=false",
        "-p",
        "deterministic:=true",
        // Nothing is written next to the zoo's checkpoint (it is part of the source tree).
        "-p",
        "save_on_exit:=false",
        "-p",
        "autosave_seconds:=0",
    ];
    args.extend_from_slice(node_args);
    let diagnostics = Listener::<DiagnosticArray>::start(domain, "/diagnostics");
    let node = NodeProcess::spawn("egtqc_node", &args, domain, dir);
    let bridge_exit = bridge.wait(Duration::from_secs(90));
    let node_exit = node.wait(Duration::from_secs(90));
    assert!(bridge_exit.status.success(), "{name}: {bridge_exit:?}");
    assert!(node_exit.status.success(), "{name}: {node_exit:?}");
    let summary = node_exit.policy_summary();
    assert!(summary.counters.commands > 1000, "{name}: {summary:?}");
    check_robot_diagnostics(name, &diagnostics.heard());
    let json = bag_eval_json(
        &dir.join(name).join("sim_bridge"),
        &["--task", "dmc:walker-walk"],
    );
    let returns: Vec<(u64, f64)> = json["episodes"]
        .as_array()
        .unwrap_or_else(|| panic!("{json}"))
        .iter()
        .filter(|e| e["end"] == "truncated" && e["first_step"] == 0)
        .map(|e| {
            (
                e["episode"].as_u64().unwrap(),
                e["return"].as_f64().unwrap(),
            )
        })
        .collect();
    eprintln!("{name}: returns of the complete episodes {returns:?}");
    returns
}

#[test]
fn the_zoo_walker_scores_the_same_through_standard_interfaces() {
    let tmp = scratch("standard-interfaces");
    let dir = tmp.path();
    let robot = dir.join("robot.yaml");
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/walker-walk");
    robot_config(&zoo, &robot);
    let custom = session("custom", "egtqc", &[], 91, dir);
    let robot_arg = robot.to_str().unwrap();
    let standard = session(
        "standard",
        "standard",
        &["--params-file", robot_arg],
        92,
        dir,
    );
    // Episode k of either session starts from the bridge's seed 5 + k, and the policy is
    // deterministic on observations equal to 1e-15: the same episodes, up to float noise that
    // a 1000-step walk can amplify (5 % is far inside the spread of the zoo policy's returns
    // over seeds).
    let pairs: Vec<(u64, f64, f64)> = standard
        .iter()
        // Episode 0 starts while the node's subscriptions are still matching: its first
        // steps are the bridge's free run (and, on a loaded machine, pacing messages the node
        // skipped), which differ between the sessions; from episode 1 on both are closed loops.
        .filter(|&&(k, _)| k > 0)
        .filter_map(|&(k, s)| {
            custom
                .iter()
                .find(|(j, _)| *j == k)
                .map(|&(_, c)| (k, c, s))
        })
        .collect();
    assert!(pairs.len() >= 5, "custom {custom:?}, standard {standard:?}");
    for (k, c, s) in &pairs {
        assert!(
            (c - s).abs() <= 0.05 * c.abs().max(1.0),
            "episode {k}: custom {c}, standard {s}"
        );
    }
    let exact = pairs.iter().filter(|(_, c, s)| c == s).count();
    eprintln!(
        "{exact} of {} common episodes have bit-identical returns",
        pairs.len()
    );
}
