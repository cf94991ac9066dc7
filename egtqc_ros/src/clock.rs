//! The node's clock, as rclcpp's `use_sim_time` defines it: wall time, or the simulated time
//! of the latest `/clock` sample (zero until one arrives). Without I/O: the shell feeds it
//! the samples it takes from `/clock` and the wall clock's readings.
//!
//! Besides stamps ([`NodeClock::stamp`]) a node needs a monotonic clock for its periods and
//! timeouts. [`NodeClock::instant`] gives one in the same [`Instant`] type the node's core
//! already takes: the wall instant, or, with simulated time, an instant that advances exactly
//! as `/clock` does (and stands still while `/clock` does, as rclcpp timers on sim time do;
//! in lockstep, when the simulator only steps on a new command, that is the point).
//!
//! The `/clock` subscription must be `rosgraph_msgs/Clock`, not what ros2-client 0.12.1's
//! spinner reads (`builtin_interfaces/Time`, see [`crate::cli::is_known_noise`]): the bytes
//! agree, but rclpy and Gazebo publishers only match the right type name.

use std::time::{Duration, Instant, SystemTime};

use egtqc_msgs::Time;

/// The `use_sim_time` parameter's name (ros2-client declares it on every node).
pub const USE_SIM_TIME: &str = "use_sim_time";

/// Wall time or simulated time, with the instant mapping of the module docs.
#[derive(Clone, Debug)]
pub struct NodeClock {
    use_sim_time: bool,
    /// The latest `/clock` sample.
    sim: Option<Time>,
    /// Where simulated time started mapping onto instants: (sim nanoseconds, instant).
    origin: Option<(u64, Instant)>,
    /// The last instant given out in simulated time (instants never go backwards).
    last: Option<Instant>,
}

impl NodeClock {
    /// A clock on wall time, or on simulated time if `use_sim_time`.
    pub fn new(use_sim_time: bool) -> Self {
        Self {
            use_sim_time,
            sim: None,
            origin: None,
            last: None,
        }
    }

    /// Whether it follows `/clock`.
    pub fn uses_sim_time(&self) -> bool {
        self.use_sim_time
    }

    /// Switches between wall and simulated time (the parameter changed). Instants from
    /// before and after a switch are not comparable; callers reset their timers.
    pub fn set_use_sim_time(&mut self, on: bool) {
        if on != self.use_sim_time {
            self.use_sim_time = on;
            self.origin = None;
            self.last = None;
        }
    }

    /// A `/clock` sample arrived at wall instant `wall`.
    pub fn on_clock(&mut self, sample: Time, wall: Instant) {
        self.sim = Some(sample);
        if self.origin.is_none() {
            // Simulated time continues from the instant the node's timers stood at, so the
            // wait for the first sample does not count as time passed.
            self.origin = Some((sample.as_nanos(), self.last.unwrap_or(wall)));
        }
    }

    /// The latest simulated time, if any sample came.
    pub fn sim_time(&self) -> Option<Time> {
        self.sim
    }

    /// The time to stamp messages with: `wall` converted, or the latest `/clock` sample
    /// (zero before the first).
    pub fn stamp(&self, wall: SystemTime) -> Time {
        if self.use_sim_time {
            self.sim.unwrap_or_default()
        } else {
            Time::from(wall)
        }
    }

    /// [`NodeClock::stamp`] in nanoseconds (lifecycle events).
    pub fn stamp_nanos(&self, wall: SystemTime) -> u64 {
        self.stamp(wall).as_nanos()
    }

    /// The monotonic instant for periods and timeouts: `wall`, or the simulated time since
    /// the first sample laid onto the instants from where they stood then. Before the first sample, and
    /// while `/clock` stands still, it stands still too; it never goes backwards (a
    /// simulator that restarts its clock pauses the node's timers until it catches up).
    pub fn instant(&mut self, wall: Instant) -> Instant {
        if !self.use_sim_time {
            return wall;
        }
        let at = match (self.origin, self.sim) {
            (Some((first, start)), Some(now)) => {
                let since = Duration::from_nanos(now.as_nanos().saturating_sub(first));
                start.checked_add(since).unwrap_or(start)
            }
            _ => *self.last.get_or_insert(wall),
        };
        let at = self.last.map_or(at, |last| last.max(at));
        self.last = Some(at);
        at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(sec: i32, nanosec: u32) -> Time {
        Time { sec, nanosec }
    }

    #[test]
    fn wall_time_passes_through() {
        let mut c = NodeClock::new(false);
        let wall = Instant::now();
        c.on_clock(t(5, 0), wall);
        assert_eq!(c.instant(wall), wall);
        let now = SystemTime::now();
        assert_eq!(c.stamp(now), Time::from(now));
    }

    #[test]
    fn sim_time_follows_clock_samples() {
        let mut c = NodeClock::new(true);
        let w0 = Instant::now();
        assert_eq!(
            c.stamp(SystemTime::now()),
            Time::default(),
            "zero before /clock"
        );
        let before = c.instant(w0);
        assert_eq!(
            c.instant(w0 + Duration::from_secs(3)),
            before,
            "stands still without /clock"
        );
        c.on_clock(t(10, 0), w0 + Duration::from_secs(3));
        let i0 = c.instant(w0 + Duration::from_secs(3));
        assert_eq!(i0, before, "waiting for the first sample is no time passed");
        // Simulated time runs 10x faster than the wall here: instants follow it.
        c.on_clock(t(12, 500_000_000), w0 + Duration::from_millis(3250));
        assert_eq!(c.stamp(SystemTime::now()), t(12, 500_000_000));
        let i1 = c.instant(w0 + Duration::from_secs(60));
        assert_eq!(i1 - i0, Duration::from_millis(2500));
        // A clock that jumps back does not move instants backwards.
        c.on_clock(t(1, 0), w0 + Duration::from_secs(61));
        assert_eq!(c.instant(w0 + Duration::from_secs(61)), i1);
        assert_eq!(c.stamp_nanos(SystemTime::now()), 1_000_000_000);
    }

    #[test]
    fn switching_restarts_the_mapping() {
        let mut c = NodeClock::new(false);
        let w0 = Instant::now();
        c.set_use_sim_time(true);
        assert!(c.uses_sim_time());
        c.on_clock(t(100, 0), w0);
        assert_eq!(c.instant(w0 + Duration::from_secs(1)), w0);
        c.set_use_sim_time(false);
        assert_eq!(
            c.instant(w0 + Duration::from_secs(1)),
            w0 + Duration::from_secs(1)
        );
    }
}
