//! The robot side fails: sim_bridge is SIGKILLed mid-episode while the policy node learns
//! from it, and started again with the same arguments. The node stays up, commands the
//! watchdog's zeros, cuts the episode (one gap, no transition across the silence), pauses
//! learning while nothing arrives, and resumes by itself when the new bridge's observations
//! come: commands flow again and updates advance.
//!
//! The counts are exact because each bridge session stays inside its first episode
//! (pendulum at real time: 200 steps, 10 s; the restarted bridge's summary says it started
//! no second one): of the observations the node takes in a session, each pairs with the one
//! before except the first it sees, so it stores exactly `observations − 2` transitions; one
//! spanning the restart would make it `− 1`. The test listens to the node's `~/status` and
//! `/diagnostics` itself ([`Listener`]), so it needs no rclpy peer.
//!
//! Needs the workspace binaries (`cargo build --release -p egtqc_node -p sim_bridge -p
//! egtqc_cli --bins`; `cargo xtask test` builds them all).

use std::os::unix::process::ExitStatusExt;
use std::time::{Duration, Instant};

use egtqc_msgs::{DiagnosticArray, DiagnosticStatus, LearnerStatus};
use egtqc_tests::listen::Listener;
use egtqc_tests::nodes::{scratch, NodeProcess};
use egtqc_tests::test_domain_id;
use egtqc_tests::victim::{small_checkpoint, Victim};

/// The bridge's arguments, the same for both sessions: real time, so an episode lasts 10 s.
const BRIDGE: [&str; 7] = [
    "--task",
    "pendulum",
    "--duration",
    "60",
    "--ros-args",
    "-p",
    "real_time_factor:=1.0",
];
/// The node's `watchdog_timeout` (its default).
const WATCHDOG: Duration = Duration::from_millis(500);
/// Start-up and discovery.
const STARTUP: Duration = Duration::from_secs(30);
/// Observations the node takes from each bridge session before the test moves on (20 a
/// second).
const PER_SESSION: u64 = 50;
/// The name of the node's entry in `/diagnostics`.
const POLICY_STATUS: &str = "egtqc_policy: policy";

/// The node's entry of a `/diagnostics` array (the bridge publishes there too).
fn policy_entry(array: &DiagnosticArray) -> Option<&DiagnosticStatus> {
    array.status.iter().find(|s| s.name == POLICY_STATUS)
}

fn text<'a>(d: &'a DiagnosticStatus, key: &str) -> &'a str {
    d.values
        .iter()
        .find(|kv| kv.key == key)
        .map_or_else(|| panic!("no {key} in {d:?}"), |kv| kv.value.as_str())
}

fn count(d: &DiagnosticStatus, key: &str) -> u64 {
    text(d, key)
        .parse()
        .unwrap_or_else(|e| panic!("{key}: {e} in {d:?}"))
}

/// The node's diagnostics as they came.
struct Diagnostics(Listener<DiagnosticArray>);

impl Diagnostics {
    /// The first of the node's entries at or after `since` that `accept` takes.
    fn wait_for(
        &self,
        since: Instant,
        limit: Duration,
        accept: impl Fn(&DiagnosticStatus) -> bool,
    ) -> Option<(Instant, DiagnosticStatus)> {
        let (at, array) = self
            .0
            .wait_for(since, limit, |a| policy_entry(a).is_some_and(&accept))?;
        Some((at, policy_entry(&array)?.clone()))
    }

    /// The node's latest entry.
    fn last(&self) -> DiagnosticStatus {
        let heard = self.0.heard();
        let entry = heard.iter().rev().find_map(|(_, a)| policy_entry(a));
        entry.expect("the node published diagnostics").clone()
    }
}

#[test]
fn a_bridge_killed_mid_episode_is_cut_paused_and_resumed_from() {
    let started = Instant::now();
    let domain = test_domain_id(35);
    let tmp = scratch("bridge-restart");
    let dir = tmp.path();
    let served = small_checkpoint(&dir.join("served"), 1);
    let served_replay = egtqc_core::checkpoint::load(&served)
        .unwrap()
        .meta
        .replay_len as u64;
    let status = Listener::<LearnerStatus>::start(domain, "/egtqc_policy/status");
    let diagnostics = Diagnostics(Listener::start(domain, "/diagnostics"));

    // The node first, so the first bridge session is short (its episode must not end).
    let ckpt = served.to_str().unwrap();
    let node_args = [
        "--checkpoint",
        ckpt,
        "--duration",
        "90",
        "--ros-args",
        "-p",
        "save_on_exit:=false",
    ];
    let mut node = NodeProcess::spawn("egtqc_node", &node_args, domain, &dir.join("node"));
    let waited =
        |what: &str, node: &NodeProcess| format!("{what} never came\nnode log:\n{}", node.logs());
    let (_, first) = diagnostics
        .wait_for(started, STARTUP, |_| true)
        .unwrap_or_else(|| panic!("{}", waited("the node's diagnostics", &node)));
    let loaded_updates = count(&first, "updates");

    // Session 1: learning from the bridge.
    let bridge = Victim::spawn("sim_bridge", &BRIDGE, &[], domain, &dir.join("bridge-1"));
    let bridge_started = Instant::now();
    let (_, learning) = diagnostics
        .wait_for(bridge_started, STARTUP, |d| {
            count(d, "observations") >= PER_SESSION && count(d, "updates") > loaded_updates
        })
        .unwrap_or_else(|| panic!("{}", waited("learning from session 1", &node)));
    let before = |key: &str| count(&learning, key);
    let killed_at = Instant::now();
    let killed = bridge.kill();
    let uptime = killed_at - bridge_started;
    assert_eq!(killed.signal(), Some(9), "SIGKILLed: {killed:?}");
    assert!(
        uptime < Duration::from_secs(9),
        "the bridge ran {uptime:?}: its first episode may have ended"
    );

    // Silence: zeros, the episode cut once, learning paused; the node stays up.
    let (cut_at, cut) = diagnostics
        .wait_for(killed_at, 4 * WATCHDOG, |d| {
            d.message.starts_with("no observation for")
        })
        .unwrap_or_else(|| panic!("{}", waited("the watchdog's event", &node)));
    assert!(
        cut.message.contains("the episode in progress is cut")
            && cut.message.contains("learning paused"),
        "{cut:?}"
    );
    std::thread::sleep(WATCHDOG * 5 / 2);
    assert!(node.running(), "{}", node.logs());
    let stale = diagnostics.last();
    assert_eq!(text(&stale, "observations_stale"), "true", "{stale:?}");
    assert_eq!(
        count(&stale, "watchdog_events"),
        before("watchdog_events") + 1,
        "{stale:?}"
    );
    assert_eq!(
        count(&stale, "stream_gaps"),
        before("stream_gaps") + 1,
        "one cut"
    );
    let zeros = count(&stale, "safe_commands") - before("safe_commands");
    assert!(zeros >= 2, "zeros once per timeout: {stale:?}");
    let taken = count(&stale, "observations");
    // What the learner had when it paused stays as it was (the pause reaches the learner
    // at its next turn, an update at most after the event).
    let paused: Vec<LearnerStatus> = status
        .heard()
        .into_iter()
        .filter(|(at, _)| *at > cut_at + Duration::from_millis(100))
        .map(|(_, s)| s)
        .collect();
    assert!(paused.len() >= 2, "{} statuses while paused", paused.len());
    let (updates_paused, buffer_paused) = (paused[0].updates, paused[0].buffer_size);
    assert!(
        paused
            .iter()
            .all(|s| (s.updates, s.buffer_size) == (updates_paused, buffer_paused)),
        "learning went on without observations: {:?}",
        paused
            .iter()
            .map(|s| (s.updates, s.buffer_size))
            .collect::<Vec<_>>()
    );
    // Session 1's transitions: every observation but the first it saw.
    assert_eq!(buffer_paused - served_replay, taken - 1, "{stale:?}");

    // Session 2: the same bridge again; the node resumes by itself.
    let restarted_at = Instant::now();
    let bridge = NodeProcess::spawn("sim_bridge", &BRIDGE, domain, &dir.join("bridge-2"));
    let (_, back) = diagnostics
        .wait_for(restarted_at, STARTUP, |d| {
            d.message.starts_with("observations are back after")
        })
        .unwrap_or_else(|| panic!("{}", waited("the resume event", &node)));
    assert!(back.message.ends_with("learning resumed"), "{back:?}");
    let (_, resumed) = diagnostics
        .wait_for(restarted_at, STARTUP, |d| {
            count(d, "observations") >= taken + PER_SESSION && count(d, "updates") > updates_paused
        })
        .unwrap_or_else(|| panic!("{}", waited("learning from session 2", &node)));
    assert_eq!(text(&resumed, "observations_stale"), "false");
    assert!(
        count(&resumed, "commands") > count(&stale, "commands"),
        "commands flow again: {resumed:?}"
    );

    // The node first (the bridge's episode goes on, so no second silence), then the bridge.
    let exit = node.terminate(Duration::from_secs(30));
    assert!(exit.status.success(), "{exit:?}");
    let summary = exit.policy_summary();
    let second = bridge.terminate(Duration::from_secs(30));
    assert!(second.status.success(), "{second:?}");
    let bridge_summary = second.bridge_summary();
    let (c, l) = (&summary.counters, &summary.learner);
    eprintln!(
        "bridge killed after {:.1} s, restarted after {:.1} s of silence ({zeros} zeros); \
         node: {c:?}; learner: {} transitions, {} updates ({updates_paused} when paused); \
         bridge 2: {} steps, {} commands; {:.1} s in all",
        uptime.as_secs_f64(),
        (restarted_at - killed_at).as_secs_f64(),
        l.transitions,
        l.updates,
        bridge_summary.steps,
        bridge_summary.commands_accepted,
        started.elapsed().as_secs_f64()
    );
    assert_eq!(
        bridge_summary.episodes, 0,
        "session 2 stayed in its first episode"
    );
    assert_eq!(
        (c.rejected_observations, l.dropped_transitions),
        (0, 0),
        "{summary:?}"
    );
    assert_eq!(
        c.watchdog_events,
        before("watchdog_events") + 1,
        "one stale period: {c:?}"
    );
    assert!(l.updates > updates_paused, "learning resumed: {l:?}");
    assert!(bridge_summary.commands_accepted >= PER_SESSION - 1);
    // No transition spans the restart: each session's first observation stored nothing.
    assert_eq!(l.transitions, c.observations - 2, "{summary:?}");
    assert_eq!(l.buffer_size, served_replay + l.transitions, "{summary:?}");
    assert_eq!(
        count(&diagnostics.last(), "stream_gaps"),
        before("stream_gaps") + 1,
        "no gap but the cut"
    );
}
