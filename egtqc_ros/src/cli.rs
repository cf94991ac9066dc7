//! Command-line conventions shared by the egtqc ROS 2 binaries.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::RosError;

/// Default log filter: our `info`, and only real problems from the DDS stack (RustDDS logs
/// multicast housekeeping at error level on loopback-only hosts; ros2-client warns when
/// `ROS_DISTRO` is unset).
pub const LOG_FILTER: &str = "info,rustdds=error,rustdds::network::udp_listener=off,\
                              ros2_client=warn,ros2_client::distributions=error";

/// Logs to stderr through `tracing`, filtered by `RUST_LOG` or [`LOG_FILTER`].
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| LOG_FILTER.into()),
        )
        .with_writer(std::io::stderr)
        .init();
}

/// Runs `body`, printing `program: error: ...` with its causes on failure.
pub fn exit_with<E: std::fmt::Display>(
    program: &str,
    body: impl FnOnce() -> Result<(), E>,
) -> ExitCode {
    match body() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `--duration S`: launch files always pass one, and 0 there means "run until stopped".
///
/// # Errors
/// A negative or non-finite value.
pub fn duration_arg(seconds: Option<f64>) -> Result<Option<Duration>, RosError> {
    match seconds {
        Some(s) if !(s.is_finite() && s >= 0.0) => Err(RosError::Argument(format!(
            "--duration {s}: must be ≥ 0 seconds"
        ))),
        Some(0.0) | None => Ok(None),
        Some(s) => Ok(Some(Duration::from_secs_f64(s))),
    }
}

/// `--record DIR`: likewise, `--record ''` means "do not record".
pub fn record_arg(dir: Option<PathBuf>) -> Option<PathBuf> {
    dir.filter(|p| !p.as_os_str().is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn launch_file_conventions() {
        assert_eq!(duration_arg(Some(0.0)).unwrap(), None);
        assert_eq!(
            duration_arg(Some(1.5)).unwrap(),
            Some(Duration::from_millis(1500))
        );
        assert!(duration_arg(Some(-1.0)).is_err());
        assert!(duration_arg(Some(f64::NAN)).is_err());
        assert_eq!(record_arg(Some(PathBuf::new())), None);
        assert_eq!(record_arg(Some("x".into())), Some(PathBuf::from("x")));
    }
}
