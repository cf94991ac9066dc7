//! Control-loop timing: how late each tick ran against its schedule. This is the jitter a
//! controller on real hardware would see, and what recording must not make worse.

use std::time::Duration;

/// Lateness samples of a paced loop.
#[derive(Clone, Debug, Default)]
pub struct LoopTiming {
    late_us: Vec<f64>,
    overruns: u64,
}

/// Percentiles of lateness, in microseconds: the run summary's type, which prints them.
pub use egtqc_summary::TimingSummary;

impl LoopTiming {
    /// Records one tick that started `late` after its scheduled time.
    pub fn record(&mut self, late: Duration, period: Duration) {
        self.late_us.push(late.as_secs_f64() * 1e6);
        if late > period {
            self.overruns += 1;
        }
    }

    /// Percentiles over all recorded ticks.
    pub fn summary(&self) -> TimingSummary {
        let mut v = self.late_us.clone();
        v.sort_by(f64::total_cmp);
        let pick = |q: f64| {
            if v.is_empty() {
                0.0
            } else {
                v[((v.len() - 1) as f64 * q).round() as usize]
            }
        };
        TimingSummary {
            ticks: v.len(),
            p50_us: pick(0.5),
            p99_us: pick(0.99),
            max_us: v.last().copied().unwrap_or(0.0),
            overruns: self.overruns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_overruns() {
        let mut t = LoopTiming::default();
        let period = Duration::from_millis(10);
        for us in 1..=100u64 {
            t.record(Duration::from_micros(us), period);
        }
        t.record(Duration::from_millis(20), period);
        let s = t.summary();
        assert_eq!(s.ticks, 101);
        assert_eq!(s.p50_us, 51.0);
        assert_eq!(s.max_us, 20_000.0);
        assert_eq!(s.overruns, 1);
        assert_eq!(LoopTiming::default().summary().ticks, 0);
    }
}
