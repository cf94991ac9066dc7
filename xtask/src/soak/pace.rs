//! Whether a soak slowed down as it went on: the loop's pace per window of the run, read from
//! the counters both nodes publish once a second on `/diagnostics` (recorded in their bags):
//! sim_bridge's `steps` and egtqc_policy's `updates`. In lockstep every step is one
//! observation → command round trip, so steps per second falling over the run is latency
//! growing; a learner whose updates per second fall is one that slows with its buffer.

use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use crate::util;

/// Windows the run is split into.
pub const WINDOWS: usize = 6;

/// One window of the run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Window {
    /// Seconds since the first diagnostics message, start and end.
    pub from_s: f64,
    pub to_s: f64,
    /// Bridge steps per second in the window.
    pub steps_per_s: f64,
    /// Learner updates per second in the window (None: the policy's bag has no counter).
    pub updates_per_s: Option<f64>,
}

/// The run's pace, window by window, and its trend.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pace {
    pub windows: Vec<Window>,
    /// Least-squares slope of steps per second over the windows after the first (warm-up),
    /// in percent of their mean per hour; negative is slowing down.
    pub steps_trend_pct_per_hour: Option<f64>,
}

/// `(log time in seconds, counter)` of every `/diagnostics` entry of the bag that carries
/// `key`, in order (`egtqc bag echo`).
fn counter(egtqc: &Path, bag: &Path, key: &str) -> Vec<(f64, f64)> {
    let mut c = util::cmd(egtqc);
    c.args(["bag", "echo"])
        .arg(bag)
        .args(["--topic", "/diagnostics"]);
    util::run_stdout(&mut c).map_or_else(|_| Vec::new(), |out| parse_counter(&out, key))
}

/// [`counter`] from the echoed lines.
fn parse_counter(echo: &str, key: &str) -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    for line in echo.lines().filter(|l| l.starts_with('{')) {
        let Ok(v) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        let Some(t) = v["log_time"].as_u64() else {
            continue;
        };
        let value = v["message"]["status"]
            .as_array()
            .into_iter()
            .flatten()
            .flat_map(|s| s["values"].as_array().into_iter().flatten())
            .find(|kv| kv["key"] == key)
            .and_then(|kv| kv["value"].as_str()?.parse::<f64>().ok());
        if let Some(value) = value {
            points.push((t as f64 * 1e-9, value));
        }
    }
    points
}

/// The rate of `points` (a counter) between `from` and `to` seconds: the counter at the last
/// sample at or before each end.
fn rate(points: &[(f64, f64)], from: f64, to: f64) -> Option<f64> {
    let at = |t: f64| points.iter().rev().find(|(pt, _)| *pt <= t).copied();
    let ((t0, c0), (t1, c1)) = (at(from)?, at(to)?);
    (t1 > t0).then(|| (c1 - c0) / (t1 - t0))
}

/// Splits the bridge's run into [`WINDOWS`] windows and measures each.
fn windows(steps: &[(f64, f64)], updates: &[(f64, f64)]) -> Option<Pace> {
    let (start, end) = (steps.first()?.0, steps.last()?.0);
    let width = (end - start) / WINDOWS as f64;
    if width <= 0.0 {
        return None;
    }
    let windows: Vec<Window> = (0..WINDOWS)
        .filter_map(|i| {
            let (a, b) = (start + width * i as f64, start + width * (i + 1) as f64);
            Some(Window {
                from_s: a - start,
                to_s: b - start,
                steps_per_s: rate(steps, a, b)?,
                updates_per_s: rate(updates, a, b),
            })
        })
        .collect();
    let later: Vec<(f64, f64)> = windows
        .iter()
        .skip(1)
        .map(|w| ((w.from_s + w.to_s) / 2.0, w.steps_per_s))
        .collect();
    let mean = later.iter().map(|p| p.1).sum::<f64>() / later.len().max(1) as f64;
    let trend = least_squares(&later).map(|slope| slope * 3600.0 / mean * 100.0);
    Some(Pace {
        windows,
        steps_trend_pct_per_hour: trend.filter(|t| t.is_finite()),
    })
}

fn least_squares(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.0 / n, y + p.1 / n));
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The pace of the soak whose bags are `bridge` and `policy`; None when the bridge's bag
/// has too few diagnostics (a run of a few seconds).
pub fn measure(egtqc: &Path, bridge: &Path, policy: &Path) -> Option<Pace> {
    windows(
        &counter(egtqc, bridge, "steps"),
        &counter(egtqc, policy, "updates"),
    )
}

impl Pace {
    /// The report's table.
    pub fn markdown(&self) -> String {
        let rows: Vec<Vec<String>> = self
            .windows
            .iter()
            .map(|w| {
                vec![
                    format!(
                        "{} – {}",
                        util::format_duration(w.from_s),
                        util::format_duration(w.to_s)
                    ),
                    format!("{:.1}", w.steps_per_s),
                    w.updates_per_s
                        .map_or_else(|| "–".into(), |u| format!("{u:.1}")),
                ]
            })
            .collect();
        let mut s = crate::table::markdown(&["window", "steps/s", "updates/s"], &rows);
        if let Some(t) = self.steps_trend_pct_per_hour {
            s += &format!(
                "\nSteps/s after the first window: least-squares trend {t:+.1} % of their mean \
                 per hour (negative: the round trip grew slower).\n"
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(t_s: u64, key: &str, value: u64) -> String {
        format!(
            "{{\"log_time\":{},\"message\":{{\"status\":[{{\"values\":[{{\"key\":\"{key}\",\
             \"value\":\"{value}\"}}]}}]}},\"topic\":\"/diagnostics\"}}",
            t_s * 1_000_000_000
        )
    }

    #[test]
    fn windows_give_the_rates_and_a_flat_run_has_no_trend() {
        let echo: String = (0..=60)
            .map(|t| line(t, "steps", t * 100) + "\n")
            .collect::<String>()
            + "2026 WARN not json\n";
        let steps = parse_counter(&echo, "steps");
        assert_eq!(steps.len(), 61);
        assert!(parse_counter(&echo, "updates").is_empty());
        let pace = windows(&steps, &[]).unwrap();
        assert_eq!(pace.windows.len(), WINDOWS);
        for w in &pace.windows {
            assert!((w.steps_per_s - 100.0).abs() < 1e-9, "{w:?}");
            assert_eq!(w.updates_per_s, None);
        }
        assert!(pace.steps_trend_pct_per_hour.unwrap().abs() < 1e-9);
        // Slowing down shows as a negative trend.
        let slowing: Vec<(f64, f64)> = (0..=60)
            .map(|t| (t as f64, (0..t).map(|k| 100.0 - k as f64).sum::<f64>()))
            .collect();
        let pace = windows(&slowing, &[]).unwrap();
        assert!(pace.steps_trend_pct_per_hour.unwrap() < 0.0, "{pace:?}");
    }
}
