//! The bridge's parameters, declared once and held as one typed value (see
//! [`egtqc_ros::params::TypedParams`]).

use std::time::Duration;

use egtqc_ros::params::{self, ParamSpec, TypedParams};
use ros2_client::ParameterValue;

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
}

impl Default for BridgeParams {
    fn default() -> Self {
        Self {
            realtime: true,
            real_time_factor: 1.0,
            command_timeout: Duration::from_millis(500),
        }
    }
}

impl BridgeParams {
    /// The parameters `ros2 param` sees, with their defaults (`realtime` from `--fast`).
    pub fn declare(realtime: bool) -> Vec<ParamSpec> {
        let d = Self::default();
        vec![
            ParamSpec::new("realtime", ParameterValue::Boolean(realtime)),
            ParamSpec::new(
                "real_time_factor",
                ParameterValue::Double(d.real_time_factor),
            )
            .with_check(params::positive),
            ParamSpec::new(
                "command_timeout",
                ParameterValue::Double(d.command_timeout.as_secs_f64()),
            )
            .with_check(params::duration_secs),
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
            other => return Err(format!("`{other}` is not a parameter of sim_bridge")),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declared_values_and_changes() {
        let mut p = BridgeParams::from_specs(&BridgeParams::declare(false)).unwrap();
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
}
