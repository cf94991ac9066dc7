//! The bridge's lifecycle ([`Managed`], the machine's callbacks): `configure` builds the task
//! (with its dynamics shift), `activate` starts stepping and publishing, `deactivate` stops
//! stepping (the simulated robot freezes where it is), `cleanup` and `shutdown` drop the
//! task. A task that cannot be built is an error: logged, named in `/diagnostics`, and the
//! node returns to `unconfigured` through error processing.
//!
//! Nothing here touches DDS; the shell in [`crate::node`] steps the [`Sim`] while it is
//! active.

use std::time::{Duration, Instant};

use egtqc_ros::lifecycle::{Callbacks, LifecycleReport, Outcome, State};
use egtqc_tasks::dynamics::Dynamics;

use crate::bridge::Bridge;
use crate::pacing::Pacer;
use crate::report::{run_summary, BridgeSummary};
use crate::task::{make_task, BridgeError};

/// A configured simulation: the task and its schedule.
pub struct Sim {
    /// The simulated robot.
    pub bridge: Bridge,
    /// When to step.
    pub pacer: Pacer,
    /// Stepping and publishing (lifecycle `active`).
    pub active: bool,
    /// The current observation is owed to subscribers (set by `activate`, so a controller
    /// has something to answer).
    pub announce: bool,
    /// A held bridge's reset observation, owed with its next held publication
    /// (`episode_end:=hold`: the new state goes out after the reset's answer).
    pub reset_observation: Option<egtqc_msgs::Observation>,
}

impl Sim {
    /// Builds `task` with `dynamics`, reset with `seed`, scheduled from `now`.
    ///
    /// # Errors
    /// The task or the shift cannot be built, or its control period is unusable.
    pub fn build(
        task: &str,
        seed: u64,
        dynamics: &Dynamics,
        now: Instant,
    ) -> Result<Self, BridgeError> {
        let env = make_task(task, dynamics)?;
        let bridge = Bridge::new(env, seed);
        let seconds = bridge.env().control_timestep();
        let period = Duration::try_from_secs_f64(seconds)
            .ok()
            .filter(|p| !p.is_zero())
            .ok_or_else(|| BridgeError::Period {
                task: task.to_string(),
                seconds,
            })?;
        tracing::info!(
            "configured task {task}, dynamics {dynamics}, control period {:.1} ms",
            period.as_secs_f64() * 1e3
        );
        Ok(Self {
            bridge,
            pacer: Pacer::new(period, now),
            active: false,
            announce: false,
            reset_observation: None,
        })
    }

    /// The summary of this simulation (publish failures and the bag are the shell's).
    fn summary(&self) -> BridgeSummary {
        run_summary(&self.bridge, 0, self.pacer.timing(), None)
    }
}

/// The bridge's lifecycle side.
pub struct Managed {
    task: String,
    seed: u64,
    dynamics: Dynamics,
    preloaded: Option<Sim>,
    sim: Option<Sim>,
    report: LifecycleReport,
    summary: BridgeSummary,
    failure: Option<BridgeError>,
}

impl Managed {
    /// Not configured yet: `configure` will build `task` with `dynamics`.
    pub fn new(task: &str, seed: u64, dynamics: Dynamics, now: Instant) -> Self {
        Self {
            task: task.to_string(),
            seed,
            dynamics,
            preloaded: None,
            sim: None,
            report: LifecycleReport::new("sim_bridge", task, now),
            summary: BridgeSummary::default(),
            failure: None,
        }
    }

    /// Builds the task now, for the first `configure` (the `autostart` path builds it before
    /// DDS starts, as the bridge always did, so a bad task stops it with its error).
    ///
    /// # Errors
    /// As [`Sim::build`].
    pub fn preload(&mut self, now: Instant) -> Result<(), BridgeError> {
        self.preloaded = Some(Sim::build(&self.task, self.seed, &self.dynamics, now)?);
        Ok(())
    }

    /// The simulation while it is active.
    pub fn active_sim(&mut self) -> Option<&mut Sim> {
        self.sim.as_mut().filter(|s| s.active)
    }

    /// The simulated time of the configured task, if any.
    pub fn sim_time(&self) -> Option<egtqc_msgs::Time> {
        self.sim.as_ref().map(|s| s.bridge.clock().clock)
    }

    /// The lifecycle entry of `/diagnostics`.
    pub fn report_mut(&mut self) -> &mut LifecycleReport {
        &mut self.report
    }

    /// Why the last `configure` failed (taken).
    pub fn take_failure(&mut self) -> Option<BridgeError> {
        self.failure.take()
    }

    /// The summary of the last simulation (the live one, if any).
    pub fn finish(mut self) -> BridgeSummary {
        self.end();
        self.summary
    }

    fn end(&mut self) {
        if let Some(sim) = self.sim.take() {
            self.summary = sim.summary();
        }
    }
}

impl Callbacks for Managed {
    fn on_configure(&mut self) -> Outcome {
        let built = match self.preloaded.take() {
            Some(sim) => Ok(sim),
            None => Sim::build(&self.task, self.seed, &self.dynamics, Instant::now()),
        };
        match built {
            Ok(sim) => {
                self.sim = Some(sim);
                self.report.succeeded();
                Outcome::Success
            }
            Err(e) => {
                let text = format!("configure failed: {}", egtqc_ros::with_causes(&e));
                tracing::error!("{text}");
                self.report.failed(text);
                self.failure = Some(e);
                Outcome::Error
            }
        }
    }

    fn on_activate(&mut self) -> Outcome {
        let Some(sim) = &mut self.sim else {
            return Outcome::Error;
        };
        sim.active = true;
        sim.announce = true;
        sim.pacer.resume(Instant::now());
        self.report.succeeded();
        Outcome::Success
    }

    fn on_deactivate(&mut self) -> Outcome {
        let Some(sim) = &mut self.sim else {
            return Outcome::Error;
        };
        sim.active = false;
        self.report.succeeded();
        Outcome::Success
    }

    fn on_cleanup(&mut self) -> Outcome {
        self.end();
        self.report.succeeded();
        Outcome::Success
    }

    fn on_shutdown(&mut self, _from: State) -> Outcome {
        self.end();
        self.preloaded = None;
        self.report.succeeded();
        Outcome::Success
    }

    fn on_error(&mut self, from: State) -> Outcome {
        tracing::warn!("error processing after a transition from {from}: dropping the task");
        self.end();
        Outcome::Success
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_ros::lifecycle::{ids, Machine};

    #[test]
    fn configure_builds_activate_steps_cleanup_drops() {
        let mut m = Machine::new();
        let mut bridge = Managed::new("pendulum", 0, Dynamics::default(), Instant::now());
        assert!(m.trigger(ids::CONFIGURE, &mut bridge).success);
        assert!(bridge.active_sim().is_none(), "inactive: not stepping");
        assert!(m.trigger(ids::ACTIVATE, &mut bridge).success);
        let sim = bridge.active_sim().expect("active");
        assert!(sim.announce);
        sim.bridge
            .step(Instant::now(), Duration::from_secs(1))
            .unwrap();
        assert!(m.trigger(ids::DEACTIVATE, &mut bridge).success);
        assert!(bridge.active_sim().is_none());
        assert!(m.trigger(ids::CLEANUP, &mut bridge).success);
        assert_eq!(
            bridge.summary.steps, 1,
            "the cleaned-up session's summary is kept"
        );
        assert_eq!(m.state(), State::Unconfigured);
    }

    #[test]
    fn a_task_that_cannot_be_built_leaves_the_node_unconfigured() {
        let mut m = Machine::new();
        let mut bridge = Managed::new("walker-fly", 0, Dynamics::default(), Instant::now());
        let change = m.trigger(ids::CONFIGURE, &mut bridge);
        assert!(!change.success);
        assert_eq!(m.state(), State::Unconfigured);
        let problem = bridge.report_mut().problem().unwrap().to_string();
        assert!(problem.contains("walker-fly"), "{problem}");
        assert!(matches!(
            bridge.take_failure(),
            Some(BridgeError::Task { .. })
        ));
    }
}
