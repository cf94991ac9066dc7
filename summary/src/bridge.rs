//! sim_bridge's run summary and the loop timing it ends with.

use serde::{Deserialize, Serialize};

use crate::fields::tenths;

/// The `node` value of a bridge summary: only `"sim_bridge"` reads as one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum BridgeNode {
    /// sim_bridge's node name.
    #[default]
    #[serde(rename = "sim_bridge")]
    SimBridge,
}

/// Percentiles of the control loop's lateness, in microseconds (sim_bridge's
/// `timing::LoopTiming::summary`); in the run summary as `ticks`, `late_*_us`, `overruns`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimingSummary {
    /// Ticks measured.
    pub ticks: usize,
    /// Median lateness.
    #[serde(rename = "late_p50_us", serialize_with = "tenths")]
    pub p50_us: f64,
    /// 99th percentile of lateness.
    #[serde(rename = "late_p99_us", serialize_with = "tenths")]
    pub p99_us: f64,
    /// Largest lateness.
    #[serde(rename = "late_max_us", serialize_with = "tenths")]
    pub max_us: f64,
    /// Ticks that started more than one period late (the schedule was then re-based).
    pub overruns: u64,
}

/// What a run of the bridge did: printed as one flat JSON object when it exits.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BridgeSummary {
    /// Always `sim_bridge`.
    pub node: BridgeNode,
    /// Control steps taken.
    pub steps: u64,
    /// Episodes started after the first.
    pub episodes: u64,
    /// Valid commands taken.
    pub commands_accepted: u64,
    /// Commands refused (wrong length or non-finite).
    pub commands_rejected: u64,
    /// Steps that applied zeros for lack of a fresh command.
    pub watchdog_steps: u64,
    /// Undecodable messages on the command topic.
    pub malformed: u64,
    /// Publishes that failed.
    pub publish_failures: u64,
    /// Messages in the bridge's bag (0 without `--record`).
    pub recorded_messages: u64,
    /// Messages the recorder dropped (queue full).
    pub recording_dropped: u64,
    /// Real-time loop lateness.
    #[serde(flatten)]
    pub timing: TimingSummary,
}
