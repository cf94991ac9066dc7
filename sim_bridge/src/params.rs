//! The bridge's parameters, declared once and held as one typed value (see
//! [`egtqc_ros::params::TypedParams`]).
//!
//! `dynamics` (the `--dynamics` shift, as its canonical text) is read-only: it may be given
//! at start-up (`-p dynamics:=mass=2`, checked like `--dynamics`), but the task is built
//! with it once, so [`freeze`] makes every later `ros2 param set` of it fail.

use std::time::Duration;

use egtqc_ros::clock::USE_SIM_TIME;
use egtqc_ros::lifecycle::AUTOSTART;
use egtqc_ros::params::{self, ParamSpec, Settable, TypedParams};
use egtqc_tasks::dynamics::Dynamics;
use ros2_client::ParameterValue;

/// The parameter that says what the bridge does at an episode's end ([`EpisodeEnd`]).
pub const EPISODE_END: &str = "episode_end";

/// Longest control period [`BridgeParams::scaled_period`] returns, whatever the factor: a
/// bound on how long one tick may be scheduled ahead.
pub const MAX_PERIOD: Duration = Duration::from_secs(3600);

/// The bridge's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct BridgeParams {
    /// Pace the simulation at `real_time_factor` × wall-clock speed; otherwise lockstep.
    pub realtime: bool,
    /// Simulated seconds per wall-clock second in real-time mode.
    pub real_time_factor: f64,
    /// A command older than this is replaced by zeros (and, in lockstep, a step is taken).
    pub command_timeout: Duration,
    /// The dynamics shift of the simulated task (read-only).
    pub dynamics: Dynamics,
    /// Configure and activate at start (lifecycle); read-only.
    pub autostart: bool,
    /// Stamp `/diagnostics` and lifecycle events with the bridge's own simulated time (the
    /// time it publishes on `/clock`) instead of the wall clock.
    pub use_sim_time: bool,
    /// What the bridge does when an episode ends; read-only.
    pub episode_end: EpisodeEnd,
}

/// What the bridge does at an episode's end (the `episode_end` parameter).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// Start the next episode at once (`reset`, the default): what a task does in training.
    #[default]
    Reset,
    /// Hold the last state, publishing it every control period without stepping, until
    /// `~/reset` is called (`hold`): a robot whose episodes a policy node's robot file ends
    /// (`robot.reset`), as a real one that waits for its reset routine. After the reset the
    /// bridge publishes the new state every control period until the first command.
    Hold,
}

impl EpisodeEnd {
    /// The parameter's values.
    pub const NAMES: [&'static str; 2] = ["reset", "hold"];

    /// The parameter's text.
    pub fn name(self) -> &'static str {
        match self {
            Self::Reset => "reset",
            Self::Hold => "hold",
        }
    }
}

fn parse_episode_end(value: &ParameterValue) -> Result<EpisodeEnd, String> {
    match params::as_string(value)?.as_str() {
        "reset" => Ok(EpisodeEnd::Reset),
        "hold" => Ok(EpisodeEnd::Hold),
        other => Err(format!(
            "`{other}` is not an episode end; one of {}",
            EpisodeEnd::NAMES.join(", ")
        )),
    }
}

fn valid_episode_end(value: &ParameterValue) -> Result<(), String> {
    parse_episode_end(value).map(|_| ())
}

/// The `episode_end` parameter's check once the node runs: none passes.
fn episode_end_read_only(_: &ParameterValue) -> Result<(), String> {
    Err("read-only: it applies at start-up only (-p episode_end:=hold)".into())
}

impl Default for BridgeParams {
    fn default() -> Self {
        Self {
            realtime: true,
            real_time_factor: 1.0,
            command_timeout: Duration::from_millis(500),
            dynamics: Dynamics::default(),
            autostart: true,
            use_sim_time: false,
            episode_end: EpisodeEnd::Reset,
        }
    }
}

/// The `dynamics` parameter's check at start-up: a valid shift (see [`Dynamics`]).
fn valid_dynamics(value: &ParameterValue) -> Result<(), String> {
    parse_dynamics(value).map(|_| ())
}

/// The `dynamics` parameter's check once the node runs: none passes.
fn read_only(_: &ParameterValue) -> Result<(), String> {
    Err("read-only: restart sim_bridge with another --dynamics to change the dynamics".into())
}

fn parse_dynamics(value: &ParameterValue) -> Result<Dynamics, String> {
    params::as_string(value)?
        .parse()
        .map_err(|e: egtqc_tasks::dynamics::DynamicsError| e.to_string())
}

/// The `autostart` parameter's check once the node runs: none passes.
fn autostart_read_only(_: &ParameterValue) -> Result<(), String> {
    Err("read-only: it applies at start-up only".into())
}

/// Makes the read-only parameters of `specs` refuse every change: call once the start-up
/// values (with their `-p` overrides) are read, before the node serves them.
pub fn freeze(specs: &mut [ParamSpec]) {
    for spec in specs.iter_mut() {
        match spec.name {
            "dynamics" => spec.check = Some(read_only),
            AUTOSTART => spec.check = Some(autostart_read_only),
            EPISODE_END => spec.check = Some(episode_end_read_only),
            _ => {}
        }
    }
}

impl BridgeParams {
    /// The parameters `ros2 param` sees, with their defaults (`realtime` from `--fast`,
    /// `dynamics` from `--dynamics`).
    pub fn declare(realtime: bool, dynamics: &Dynamics) -> Vec<ParamSpec> {
        let d = Self::default();
        vec![
            ParamSpec::new("realtime", ParameterValue::Boolean(realtime)).describe(
                "true: step at the task's control period (times `real_time_factor`); false: \
                 lockstep, one step per command (as `--fast`).",
            ),
            ParamSpec::new(
                "real_time_factor",
                ParameterValue::Double(d.real_time_factor),
            )
            .with_range(params::positive, "> 0")
            .describe("Simulated seconds per wall-clock second in real time."),
            ParamSpec::new(
                "command_timeout",
                ParameterValue::Double(d.command_timeout.as_secs_f64()),
            )
            .with_range(params::duration_secs, "seconds > 0")
            .describe(
                "Seconds without a command before zeros are applied (in lockstep, a step is \
                 taken with them).",
            ),
            ParamSpec::new("dynamics", ParameterValue::String(dynamics.to_string()))
                .with_range(valid_dynamics, "a shift as `--dynamics` takes it")
                .describe("The dynamics shift of the simulated robot (as `--dynamics`).")
                .settable(Settable::AtStart),
            ParamSpec::new(AUTOSTART, ParameterValue::Boolean(d.autostart))
                .describe(
                    "true: configure and activate at start; false: wait unconfigured for a \
                     lifecycle manager.",
                )
                .settable(Settable::AtStart),
            ParamSpec::new(
                EPISODE_END,
                ParameterValue::String(d.episode_end.name().into()),
            )
            .with_range(valid_episode_end, "reset or hold")
            .describe(
                "reset: start the next episode at once; hold: keep the last state (published \
                 every control period, not stepped) until ~/reset is called, for a policy \
                 node whose robot file ends episodes (`robot.reset`).",
            )
            .settable(Settable::AtStart),
            ParamSpec::new(USE_SIM_TIME, ParameterValue::Boolean(d.use_sim_time)).describe(
                "true: stamp /diagnostics and lifecycle events with the simulated time the \
                 bridge publishes on /clock.",
            ),
        ]
    }

    /// The wall-clock period of a task with control period `period` at
    /// `real_time_factor`, at most [`MAX_PERIOD`].
    pub fn scaled_period(&self, period: Duration) -> Duration {
        Duration::try_from_secs_f64(period.as_secs_f64() / self.real_time_factor)
            .map_or(MAX_PERIOD, |p| p.min(MAX_PERIOD))
    }
}

impl TypedParams for BridgeParams {
    fn set(&mut self, name: &str, value: &ParameterValue) -> Result<(), String> {
        match name {
            "realtime" => self.realtime = params::as_bool(value)?,
            "real_time_factor" => {
                params::positive(value)?;
                self.real_time_factor = params::as_f64(value)?;
            }
            "command_timeout" => self.command_timeout = params::as_duration(value)?,
            "dynamics" => self.dynamics = parse_dynamics(value)?,
            AUTOSTART => self.autostart = params::as_bool(value)?,
            USE_SIM_TIME => self.use_sim_time = params::as_bool(value)?,
            EPISODE_END => self.episode_end = parse_episode_end(value)?,
            other => return Err(format!("`{other}` is not a parameter of sim_bridge")),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_is_described_and_the_start_only_ones_freeze() {
        let mut specs = BridgeParams::declare(true, &Dynamics::default());
        for spec in &specs {
            assert!(
                !spec.description.is_empty(),
                "{} has no description",
                spec.name
            );
            assert_eq!(spec.check.is_some(), spec.range.is_some(), "{}", spec.name);
        }
        freeze(&mut specs);
        for spec in &specs {
            let refused = spec.validate(&spec.value).is_err();
            assert_eq!(
                refused,
                spec.settable == Settable::AtStart,
                "{}: read-only once running exactly when declared so",
                spec.name
            );
        }
    }

    #[test]
    fn declared_values_and_changes() {
        let mut p =
            BridgeParams::from_specs(&BridgeParams::declare(false, &Dynamics::default())).unwrap();
        assert_eq!(
            p,
            BridgeParams {
                realtime: false,
                ..BridgeParams::default()
            }
        );
        p.set("real_time_factor", &ParameterValue::Integer(4))
            .unwrap();
        assert_eq!(
            p.scaled_period(Duration::from_millis(20)),
            Duration::from_millis(5)
        );
        assert!(p
            .set("real_time_factor", &ParameterValue::Double(0.0))
            .is_err());
        assert!(p
            .set("real_time_factor", &ParameterValue::Double(f64::NAN))
            .is_err());
        assert_eq!(p.real_time_factor, 4.0);
        p.set("real_time_factor", &ParameterValue::Double(1e-300))
            .unwrap();
        assert_eq!(p.scaled_period(Duration::from_millis(20)), MAX_PERIOD);
        p.set("command_timeout", &ParameterValue::Double(2.0))
            .unwrap();
        assert_eq!(p.command_timeout, Duration::from_secs(2));
        assert!(p
            .set("command_timeout", &ParameterValue::Double(-1.0))
            .is_err());
        assert!(p.set("realtime", &ParameterValue::Double(1.0)).is_err());
        assert!(p.set("gain", &ParameterValue::Double(1.0)).is_err());
    }

    #[test]
    fn dynamics_is_checked_at_start_and_read_only_after() {
        let shift: Dynamics = "mass=2,action_delay=1".parse().unwrap();
        let mut specs = BridgeParams::declare(true, &shift);
        let p = BridgeParams::from_specs(&specs).unwrap();
        assert_eq!(p.dynamics, shift);
        let spec = specs.iter_mut().find(|s| s.name == "dynamics").unwrap();
        assert!(matches!(&spec.value, ParameterValue::String(s) if s == "action_delay=1,mass=2"));
        // A start-up override is checked like --dynamics.
        spec.set_override(ParameterValue::String("friction=0.5".into()))
            .unwrap();
        let err = spec
            .set_override(ParameterValue::String("gravity=2".into()))
            .unwrap_err();
        assert!(err.contains("gravity"), "{err}");
        let err = spec
            .set_override(ParameterValue::String("mass=0".into()))
            .unwrap_err();
        assert!(err.contains("mass=0"), "{err}");
        assert_eq!(
            BridgeParams::from_specs(&specs).unwrap().dynamics,
            "friction=0.5".parse().unwrap()
        );
        // Once frozen, nothing passes (what `ros2 param set` sees).
        freeze(&mut specs);
        let spec = specs.iter().find(|s| s.name == "dynamics").unwrap();
        let err = spec
            .validate(&ParameterValue::String("mass=3".into()))
            .unwrap_err();
        assert!(err.contains("read-only"), "{err}");
        let autostart = specs.iter().find(|s| s.name == AUTOSTART).unwrap();
        assert!(autostart
            .validate(&ParameterValue::Boolean(false))
            .unwrap_err()
            .contains("start-up"));
        assert!(specs
            .iter()
            .filter(|s| !["dynamics", AUTOSTART, EPISODE_END].contains(&s.name))
            .all(|s| s.validate(&s.value).is_ok()));
    }

    #[test]
    fn episode_end_reads_reset_or_hold_and_is_read_only_after_start() {
        let mut specs = BridgeParams::declare(true, &Dynamics::default());
        assert_eq!(
            BridgeParams::from_specs(&specs).unwrap().episode_end,
            EpisodeEnd::Reset
        );
        let spec = specs.iter_mut().find(|s| s.name == EPISODE_END).unwrap();
        spec.set_override(ParameterValue::String("hold".into()))
            .unwrap();
        let err = spec
            .set_override(ParameterValue::String("pause".into()))
            .unwrap_err();
        assert!(
            err.contains("`pause`") && err.contains("reset, hold"),
            "{err}"
        );
        assert_eq!(
            BridgeParams::from_specs(&specs).unwrap().episode_end,
            EpisodeEnd::Hold
        );
        freeze(&mut specs);
        let spec = specs.iter().find(|s| s.name == EPISODE_END).unwrap();
        assert!(spec
            .validate(&ParameterValue::String("reset".into()))
            .unwrap_err()
            .contains("start-up"));
    }
}
