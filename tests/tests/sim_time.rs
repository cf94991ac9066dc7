//! `use_sim_time`: with it, egtqc_policy stamps its messages, paces its status and runs its
//! watchdog by the simulator's `/clock`, not the wall. The bridge runs in lockstep, where
//! simulated time only advances when the bridge steps, which here is as fast as the two nodes
//! can go: many simulated seconds per wall second, so the two clocks cannot be confused; then
//! the bridge is paused, and simulated time stands still however much wall time passes
//! (the bridge runs with `use_sim_time` too: its `/diagnostics` carry its simulated time).
//!
//! Needs `cargo xtask provision` and the workspace binaries, as `nodes.rs`.

use std::time::{Duration, Instant};

use egtqc_tests::nodes::{scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::{test_domain_id, PeerError, RosPeer};
use serde_json::{json, Value};

const DISCOVERY: Duration = Duration::from_secs(20);
/// `~/status` period of the policy node (its `serving::STATUS_PERIOD`), in its clock's
/// seconds.
const STATUS_PERIOD_S: f64 = 0.5;

fn seconds(stamp: &Value) -> f64 {
    stamp["sec"].as_f64().unwrap() + stamp["nanosec"].as_f64().unwrap() * 1e-9
}

#[test]
fn policy_stamps_and_status_rate_follow_the_clock() {
    let domain = test_domain_id(84);
    let tmp = scratch("sim-time");
    let dir = tmp.path();
    let checkpoint = tiny_checkpoint(&dir.join("train"));
    let ckpt = checkpoint.to_str().unwrap();
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "pendulum",
            "--fast",
            "--duration",
            "60",
            "--ros-args",
            "-p",
            "use_sim_time:=true",
        ],
        domain,
        dir,
    );
    let policy = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            ckpt,
            "--duration",
            "60",
            "--ros-args",
            "-p",
            "use_sim_time:=true",
        ],
        domain,
        dir,
    );
    let peer = RosPeer::for_test(domain);
    let n = 30;
    let started = Instant::now();
    let echo = peer
        .start_echo(
            "/egtqc_policy/status",
            "egtqc_msgs/msg/LearnerStatus",
            n,
            DISCOVERY,
        )
        .unwrap();
    let status = RosPeer::messages(echo, DISCOVERY * 2)
        .unwrap_or_else(|e| panic!("{e}\npolicy log:\n{}", policy.logs()));
    let wall = started.elapsed().as_secs_f64();
    let stamps: Vec<f64> = status
        .iter()
        .map(|s| seconds(&s["header"]["stamp"]))
        .collect();
    assert_eq!(stamps.len(), n);
    // Simulated seconds since the bridge started, nowhere near the wall clock's epoch time.
    assert!(
        stamps.iter().all(|&t| t > 0.0 && t < 1e6),
        "stamps are not simulated time: {stamps:?}"
    );
    // One status per STATUS_PERIOD of simulated time...
    assert!(
        stamps
            .windows(2)
            .all(|w| w[1] - w[0] >= STATUS_PERIOD_S - 1e-6),
        "{stamps:?}"
    );
    // ...which ran faster than the wall: on the wall clock these would have taken longer
    // than the whole echo (start-up and discovery included) did.
    let span = stamps[n - 1] - stamps[0];
    assert!(
        span > wall,
        "{span:.1} simulated s of status in {wall:.1} wall s: {stamps:?}"
    );

    watchdog_waits_while_the_simulation_is_paused(&peer);

    let policy = policy.terminate(Duration::from_secs(10));
    let bridge = bridge.terminate(Duration::from_secs(10));
    assert!(policy.status.success(), "{policy:?}");
    assert!(bridge.status.success(), "{bridge:?}");
}

/// The bridge is deactivated (lifecycle), so `/clock` stands still: no simulated time passes,
/// and the policy's watchdog, which on the wall clock would send a zero command every
/// `watchdog_timeout` (0.5 s) of silence, sends none in the seconds that follow. The paused
/// bridge (with `use_sim_time` too) reports its state on `/diagnostics` once a wall second,
/// stamped with the simulated time it stopped at.
fn watchdog_waits_while_the_simulation_is_paused(peer: &RosPeer) {
    let request = json!({"transition": {"id": 4, "label": ""}});
    let response = peer
        .call(
            "/sim_bridge/change_state",
            "lifecycle_msgs/srv/ChangeState",
            &request,
            DISCOVERY,
        )
        .unwrap();
    assert_eq!(response["data"]["success"], json!(true), "{response}");
    let window = Duration::from_secs(3);
    let diagnostics = peer
        .start_echo(
            "/diagnostics",
            "diagnostic_msgs/msg/DiagnosticArray",
            2,
            DISCOVERY,
        )
        .unwrap();
    let commands = peer
        .start_echo(
            "/sim_bridge/commands",
            "std_msgs/msg/Float64MultiArray",
            1,
            window,
        )
        .unwrap();
    match RosPeer::messages(commands, DISCOVERY) {
        Err(PeerError::Failed(run)) => assert!(
            run.stdout.contains("\"matched\"") && run.message.contains("got 0 of 1"),
            "{run}"
        ),
        other => panic!("a command while the simulation is paused: {other:?}"),
    }
    let arrays = RosPeer::messages(diagnostics, DISCOVERY).unwrap();
    let stamps: Vec<f64> = arrays
        .iter()
        .map(|a| {
            assert_eq!(
                a["status"][0]["name"],
                json!("sim_bridge: lifecycle"),
                "only the paused bridge reports: {a}"
            );
            seconds(&a["header"]["stamp"])
        })
        .collect();
    assert!(
        stamps[0] > 0.0 && stamps[0] < 1e6 && stamps[0] == stamps[1],
        "simulated time, standing still: {stamps:?}"
    );
}
