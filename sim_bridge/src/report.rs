//! What the bridge reports: `/diagnostics` while it runs, the JSON summary when it exits.

use egtqc_bag::RecordStats;
use egtqc_msgs::{DiagnosticArray, DiagnosticLevel, KeyValue};
use egtqc_ros::diagnostics;
use egtqc_summary::bridge::BridgeNode;
use egtqc_tasks::dynamics::Dynamics;

use crate::bridge::{Bridge, Waiting};
use crate::timing::LoopTiming;

pub use egtqc_summary::{BridgeSummary, Summary};

/// The summary of `bridge`'s run with `publish_failures`, `timing` and the bag's `recorded`
/// stats: [`BridgeSummary`], defined in `egtqc_summary` so that its readers (`cargo xtask
/// soak`, the cross-crate tests, `ros_bench`) deserialize the very type printed here.
pub fn run_summary(
    bridge: &Bridge,
    publish_failures: u64,
    timing: &LoopTiming,
    recorded: Option<&RecordStats>,
) -> BridgeSummary {
    let c = bridge.counters();
    BridgeSummary {
        node: BridgeNode::SimBridge,
        steps: c.steps,
        episodes: c.episodes,
        commands_accepted: c.commands_accepted,
        commands_rejected: c.commands_wrong_length + c.commands_non_finite,
        watchdog_steps: c.watchdog_steps,
        malformed: c.malformed,
        publish_failures,
        recorded_messages: recorded.map_or(0, |s| s.bag.message_count),
        recording_dropped: recorded.map_or(0, |s| s.dropped),
        timing: timing.summary(),
    }
}

/// `/diagnostics` of the bridge: WARN after rejected commands or watchdog steps. The
/// `dynamics` value is the shift's canonical text (`none` for the unshifted task).
pub fn diagnostics_message(
    bridge: &Bridge,
    task: &str,
    timing: &LoopTiming,
    publish_failures: u64,
    realtime: bool,
    dynamics: &Dynamics,
) -> DiagnosticArray {
    let c = bridge.counters();
    let t = timing.summary();
    let rejected = c.commands_wrong_length + c.commands_non_finite + c.malformed;
    let (level, message) = if rejected > 0 {
        (
            DiagnosticLevel::Warn,
            format!("{rejected} commands rejected"),
        )
    } else if c.watchdog_steps > 0 && c.commands_accepted > 0 {
        (
            DiagnosticLevel::Warn,
            format!("{} steps without a fresh command", c.watchdog_steps),
        )
    } else {
        (DiagnosticLevel::Ok, "running".to_string())
    };
    let values = vec![
        KeyValue::new("task", task),
        KeyValue::new("realtime", realtime),
        KeyValue::new("dynamics", dynamics.to_string()),
        KeyValue::new("steps", c.steps),
        KeyValue::new("episodes", c.episodes),
        KeyValue::new("commands_accepted", c.commands_accepted),
        KeyValue::new("commands_wrong_length", c.commands_wrong_length),
        KeyValue::new("commands_non_finite", c.commands_non_finite),
        KeyValue::new("commands_malformed", c.malformed),
        KeyValue::new("commands_clipped", c.commands_clipped),
        KeyValue::new("watchdog_steps", c.watchdog_steps),
        KeyValue::new("held_commands", c.held_commands),
        KeyValue::new(
            "waiting_for",
            match bridge.waiting() {
                Waiting::No => "nothing",
                Waiting::Reset => "reset",
                Waiting::Command => "command",
            },
        ),
        KeyValue::new("publish_failures", publish_failures),
        KeyValue::new("loop_late_p50_us", format!("{:.1}", t.p50_us)),
        KeyValue::new("loop_late_p99_us", format!("{:.1}", t.p99_us)),
        KeyValue::new("loop_overruns", t.overruns),
    ];
    diagnostics::array(vec![diagnostics::status(
        level,
        "sim_bridge: simulation",
        message,
        task,
        values,
    )])
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn diagnostics_warn_after_rejected_commands_and_the_summary_counts_them() {
        let mut bridge = Bridge::new(egtqc_tasks::make("pendulum").unwrap(), 0);
        let timing = LoopTiming::default();
        let none = Dynamics::default();
        let ok = diagnostics_message(&bridge, "pendulum", &timing, 0, true, &none);
        assert_eq!(ok.status[0].level, DiagnosticLevel::Ok as u8);
        assert_eq!(ok.status[0].message, "running");
        let value = |array: &DiagnosticArray, key: &str| {
            array.status[0]
                .values
                .iter()
                .find(|kv| kv.key == key)
                .map(|kv| kv.value.clone())
        };
        assert_eq!(value(&ok, "dynamics").as_deref(), Some("none"));
        let shifted: Dynamics = "obs_noise=0.1,mass=2".parse().unwrap();
        let diag = diagnostics_message(&bridge, "pendulum", &timing, 0, true, &shifted);
        assert_eq!(
            value(&diag, "dynamics").as_deref(),
            Some("mass=2,obs_noise=0.1")
        );
        assert!(bridge.offer_command(&[1.0, 2.0], Instant::now()).is_err());
        let warn = diagnostics_message(&bridge, "pendulum", &timing, 0, true, &none);
        assert_eq!(warn.status[0].level, DiagnosticLevel::Warn as u8);
        assert_eq!(warn.status[0].message, "1 commands rejected");
        let summary = run_summary(&bridge, 2, &timing, None);
        assert_eq!(
            (summary.commands_rejected, summary.publish_failures),
            (1, 2)
        );
        let line = summary.to_json();
        assert!(
            line.starts_with("{\"node\":\"sim_bridge\",\"steps\":0,"),
            "{line}"
        );
        assert_eq!(BridgeSummary::from_json(&line).unwrap(), summary);
    }
}
