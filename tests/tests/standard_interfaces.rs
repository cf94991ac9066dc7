//! A robot that speaks only standard interfaces, served without an adapter: `sim_bridge
//! --interfaces standard` publishes `/joint_states`, `/tf`, `/sensors/<name>` and takes
//! `/effort_controller/commands`, nothing of egtqc_msgs; the policy node, given the robot file
//! `egtqc robot-config` writes for the zoo's walker, assembles the observation from those and
//! commands the controller. Closed loop, over the same seeds, the walker scores as on the
//! custom-message path (the returns come from the bridge's bag, `egtqc bag eval`). The zoo's
//! Fetch policies, served the same way (the gripper and object as tf frames, the goal on
//! `/goal`, the arm commanded by MoveIt Servo twists and the fingers by a gripper controller),
//! succeed as often as on the custom-message path. A robot that holds at each episode's end
//! (`sim_bridge -p episode_end:=hold`) has its episodes ended by the node, which calls its
//! reset service (`robot.reset`), with episodes as long and as successful.
//!
//! Needs the workspace binaries (`cargo build --release --workspace --bins`); `cargo xtask
//! test` builds them.

use std::path::Path;
use std::time::Duration;

use egtqc_msgs::{DiagnosticArray, DiagnosticStatus};
use egtqc_tests::listen::Listener;
use egtqc_tests::nodes::{bag_eval_json, robot_config, robot_config_with, scratch, NodeProcess};
use egtqc_tests::test_domain_id;

/// Seconds each session runs: lockstep walker episodes (1000 steps) take a few seconds each.
const SECONDS: &str = "40";

/// With a robot file the node's `/diagnostics` carry a `robot` entry naming the pacing
/// topic and counting steps and commands that went wrong; without one, no such entry. A node
/// that resets its robot (`hold`) counts its resets there: all answered, none refused or
/// repeated, and the held robot's states dropped.
fn check_robot_diagnostics(
    name: &str,
    custom: bool,
    hold: bool,
    heard: &[(std::time::Instant, DiagnosticArray)],
) {
    let robot: Vec<&DiagnosticStatus> = heard
        .iter()
        .flat_map(|(_, a)| &a.status)
        .filter(|s| s.name == "egtqc_policy: robot")
        .collect();
    if custom {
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
         skipped_steps {}, goal_resets {}, refused_commands {}",
        robot.len(),
        value("not_ready_steps"),
        value("late_steps"),
        value("skipped_steps"),
        value("goal_resets"),
        value("refused_commands")
    );
    assert_eq!(value("refused_commands"), "0", "{last:?}");
    let count = |key: &str| value(key).parse::<u64>().unwrap();
    if hold {
        eprintln!(
            "{name}: resets requested {}, done {}, refused {}, timed out {}; held steps {}",
            count("resets_requested"),
            count("resets_done"),
            count("resets_refused"),
            count("resets_timed_out"),
            count("held_steps")
        );
        assert!(count("resets_done") >= 5, "{last:?}");
        assert_eq!(count("resets_refused"), 0, "{last:?}");
        // The first request goes out once the node has discovered the bridge's service; the
        // bridge may not have discovered the node's reply reader yet, and then its answer is
        // lost and the request asked again after `robot.reset.timeout` (seen once in a loaded
        // `cargo xtask test`). After that, every reset is answered at once.
        assert!(count("resets_timed_out") <= 1, "{last:?}");
        assert!(
            count("resets_requested") - count("resets_done") <= 1 + count("resets_timed_out"),
            "{last:?}"
        );
    } else {
        assert_eq!(count("resets_requested"), 0, "{last:?}");
    }
}

/// What a closed-loop session serves: a zoo entry on its task, for `seconds`, with at least
/// `commands` commands sent (the loop really closed).
struct Served {
    zoo: &'static str,
    task: &'static str,
    seconds: &'static str,
    commands: u64,
    /// The bridge holds at each episode's end (`episode_end:=hold`) and the node resets it
    /// (the robot file's `robot.reset`).
    hold: bool,
}

const WALKER: Served = Served {
    zoo: "walker-walk",
    task: "dmc:walker-walk",
    seconds: SECONDS,
    commands: 1000,
    hold: false,
};

/// One session: the bridge with `interfaces`, the node with `node_args`; returns the bridge's
/// complete episodes as `bag eval` reports them (JSON).
fn session(
    served: &Served,
    name: &str,
    interfaces: &str,
    node_args: &[&str],
    salt: u16,
    dir: &Path,
) -> Vec<serde_json::Value> {
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo");
    let checkpoint = zoo.join(served.zoo).join("checkpoint");
    let domain = test_domain_id(salt);
    let record = dir.join(name);
    let record = record.to_str().unwrap();
    let mut bridge_args = vec![
        "--task",
        served.task,
        "--fast",
        "--seed",
        "5",
        "--interfaces",
        interfaces,
        "--record",
        record,
        "--duration",
        served.seconds,
    ];
    if served.hold {
        bridge_args.extend(["--ros-args", "-p", "episode_end:=hold"]);
    }
    let bridge = NodeProcess::spawn("sim_bridge", &bridge_args, domain, dir);
    let mut args = vec![
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--duration",
        served.seconds,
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
    assert!(
        summary.counters.commands > served.commands,
        "{name}: {summary:?}"
    );
    check_robot_diagnostics(
        name,
        interfaces == "egtqc",
        served.hold,
        &diagnostics.heard(),
    );
    let json = bag_eval_json(&dir.join(name).join("sim_bridge"), &["--task", served.task]);
    json["episodes"]
        .as_array()
        .unwrap_or_else(|| panic!("{json}"))
        .iter()
        .filter(|e| e["end"] == "truncated" && e["first_step"] == 0)
        .cloned()
        .collect()
}

/// The walker's returns of the complete episodes, by episode.
fn returns(
    served: &Served,
    name: &str,
    interfaces: &str,
    args: &[&str],
    salt: u16,
    dir: &Path,
) -> Vec<(u64, f64)> {
    let returns: Vec<(u64, f64)> = session(served, name, interfaces, args, salt, dir)
        .iter()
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
    let custom = returns(&WALKER, "custom", "egtqc", &[], 91, dir);
    let robot_arg = robot.to_str().unwrap();
    let standard = returns(
        &WALKER,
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

/// Seconds each Fetch session runs: lockstep Fetch episodes (50 steps) take about 0.1 s each
/// alone (reach: 121 and 104 complete episodes in 12 s on the loaded 2-core host), but up to
/// ten times as long beside the walker's test, which runs at the same time (9–10 in 8 s).
const FETCH_SECONDS: &str = "12";

/// Success at the last step of each complete episode after the first (episode 0 starts while
/// the node's subscriptions are still matching), by episode.
fn successes(
    served: &Served,
    name: &str,
    interfaces: &str,
    args: &[&str],
    salt: u16,
    dir: &Path,
) -> Vec<(u64, bool)> {
    let episodes: Vec<(u64, bool)> = session(served, name, interfaces, args, salt, dir)
        .iter()
        .filter_map(|e| {
            let k = e["episode"].as_u64().unwrap();
            (k > 0).then(|| (k, e["success"].as_bool().unwrap()))
        })
        .collect();
    let failed: Vec<u64> = episodes
        .iter()
        .filter(|(_, s)| !s)
        .map(|(k, _)| *k)
        .collect();
    eprintln!(
        "{name}: {} of {} complete episodes succeeded; failed: {failed:?}",
        episodes.len() - failed.len(),
        episodes.len()
    );
    episodes
}

/// Both paths for one zoo Fetch policy; returns the success rates (custom, standard) over
/// the episodes both sessions completed.
fn fetch_paths(served: &Served, salts: (u16, u16), dir: &Path) -> (f64, f64) {
    let robot = dir.join(format!("{}.yaml", served.zoo));
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../zoo")
        .join(served.zoo);
    robot_config(&zoo, &robot);
    let custom_name = format!("{}-custom", served.zoo);
    let standard_name = format!("{}-standard", served.zoo);
    let custom = successes(served, &custom_name, "egtqc", &[], salts.0, dir);
    let robot_arg = robot.to_str().unwrap();
    let standard = successes(
        served,
        &standard_name,
        "standard",
        &["--params-file", robot_arg],
        salts.1,
        dir,
    );
    let common: Vec<(bool, bool)> = standard
        .iter()
        .filter_map(|&(k, s)| custom.iter().find(|(j, _)| *j == k).map(|&(_, c)| (c, s)))
        .collect();
    assert!(
        common.len() >= 5,
        "custom {custom:?}, standard {standard:?}"
    );
    let rate = |pick: fn(&(bool, bool)) -> bool| {
        common.iter().filter(|p| pick(p)).count() as f64 / common.len() as f64
    };
    let (c, s) = (rate(|p| p.0), rate(|p| p.1));
    eprintln!(
        "{}: success over {} common episodes: custom {c:.3}, standard {s:.3}",
        served.zoo,
        common.len()
    );
    (c, s)
}

/// The zoo's fetch:reach and fetch:pick-and-place policies through the robot file
/// `egtqc robot-config` writes, against `sim_bridge --interfaces standard`, succeed as often
/// as on the custom-message path over the same seeds. Reach's observation is rebuilt exactly
/// but for the finite-difference velocity of the gripper; pick-and-place's also differs by
/// upstream's one-substep lag of its positions (`sim_bridge/tests/standard_interfaces.rs`),
/// so its episodes need not be identical, only as successful.
#[test]
fn the_zoo_fetch_policies_succeed_as_often_through_standard_interfaces() {
    let tmp = scratch("standard-interfaces-fetch");
    let dir = tmp.path();
    let reach = Served {
        zoo: "fetch-reach",
        task: "fetch:reach",
        seconds: FETCH_SECONDS,
        commands: 200,
        hold: false,
    };
    let (custom, standard) = fetch_paths(&reach, (94, 96), dir);
    assert!(
        custom >= 0.9 && standard >= 0.9,
        "reach: custom {custom}, standard {standard}"
    );
    let pick = Served {
        zoo: "fetch-pick-and-place",
        task: "fetch:pick-and-place",
        ..reach
    };
    let (custom, standard) = fetch_paths(&pick, (99, 103), dir);
    // The zoo entry succeeds in 0.99 of 100 evaluation episodes; served in-process on the
    // robot file's observation it succeeded in 196 of 200 (on the task's own, 198): a
    // failure or two in a standard session of ten or so episodes are the finite differences'
    // and the substep lag's, so the bound allows that much and no more.
    assert!(
        custom >= 0.75 && standard >= 0.75 && standard >= custom - 0.25,
        "pick-and-place: custom {custom}, standard {standard}"
    );
}

/// A robot that holds at each episode's end until it is reset (`sim_bridge -p
/// episode_end:=hold`), served with the zoo's fetch:reach robot file plus `robot.reset` naming
/// the bridge's `~/reset`: the node ends every episode itself (no command for its last
/// observation, then the reset), so the bridge's episodes are whole, 50 steps each, the node
/// resets every one of them (its diagnostics, checked in `session`), and the policy succeeds as
/// on the self-resetting robot.
#[test]
fn a_robot_that_holds_for_its_reset_service_runs_whole_episodes() {
    let tmp = scratch("standard-interfaces-reset");
    let dir = tmp.path();
    let served = Served {
        zoo: "fetch-reach",
        task: "fetch:reach",
        seconds: FETCH_SECONDS,
        commands: 200,
        hold: true,
    };
    let robot = dir.join("fetch-reach-reset.yaml");
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/fetch-reach");
    robot_config_with(&zoo, &robot, &["--reset-service", "/sim_bridge/reset"]);
    let text = std::fs::read_to_string(&robot).unwrap();
    assert!(
        text.contains("reset: {service: \"/sim_bridge/reset\"}"),
        "{text}"
    );
    let robot_arg = robot.to_str().unwrap();
    let episodes = session(
        &served,
        "fetch-reach-hold",
        "standard",
        &["--params-file", robot_arg],
        107,
        dir,
    );
    // Episode 0 ran before the node (the bridge free-runs, then holds); the node's reset at
    // its start opens episode 1.
    let node_episodes: Vec<&serde_json::Value> = episodes
        .iter()
        .filter(|e| e["episode"].as_u64().unwrap() > 0)
        .collect();
    let lengths: Vec<u64> = node_episodes
        .iter()
        .map(|e| e["length"].as_u64().unwrap())
        .collect();
    let succeeded = node_episodes
        .iter()
        .filter(|e| e["success"].as_bool() == Some(true))
        .count();
    eprintln!(
        "hold: {} whole episodes, lengths {lengths:?}, {succeeded} succeeded",
        node_episodes.len()
    );
    assert!(node_episodes.len() >= 5, "{episodes:?}");
    assert!(lengths.iter().all(|&n| n == 50), "{lengths:?}");
    assert!(
        succeeded as f64 >= 0.9 * node_episodes.len() as f64,
        "{episodes:?}"
    );
}
