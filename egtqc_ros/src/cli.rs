//! Command-line conventions shared by the egtqc ROS 2 binaries.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::{domain_id_from_env, Network, RosError};

/// The flags both nodes take for one session: what to record, how long to run, and which
/// interfaces DDS may use (`#[command(flatten)]` them into a binary's arguments).
#[derive(clap::Args, Debug, Clone)]
pub struct SessionArgs {
    /// Record the session to an MCAP rosbag in this folder (empty: do not record).
    // Launch files pass `--record ''` by default, which clap's path parser would refuse.
    #[arg(long, value_parser = clap::builder::OsStringValueParser::new())]
    pub record: Option<std::ffi::OsString>,
    /// Exit cleanly after this many seconds (0: run until stopped).
    #[arg(long)]
    pub duration: Option<f64>,
    /// DDS interfaces: `loopback` (default), `all`, or comma-separated addresses.
    #[arg(long, default_value = "loopback")]
    pub network: String,
}

/// [`SessionArgs`] checked, with the domain from `ROS_DOMAIN_ID`.
#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    /// Bag folder, if recording.
    pub record: Option<PathBuf>,
    /// Run time limit, if any.
    pub duration: Option<Duration>,
    /// DDS interfaces.
    pub network: Network,
    /// `ROS_DOMAIN_ID` (0 when unset).
    pub domain_id: u16,
}

impl SessionArgs {
    /// Checks the flags and reads `ROS_DOMAIN_ID`.
    ///
    /// # Errors
    /// A bad `--duration` or `--network`, or an invalid `ROS_DOMAIN_ID`.
    pub fn resolve(self) -> Result<Session, RosError> {
        Ok(Session {
            record: record_arg(self.record.map(PathBuf::from)),
            duration: duration_arg(self.duration)?,
            network: self.network.parse()?,
            domain_id: domain_id_from_env()?,
        })
    }
}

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

    #[derive(clap::Parser)]
    struct Node {
        #[command(flatten)]
        session: SessionArgs,
    }

    fn session(args: &[&str]) -> Result<Session, RosError> {
        use clap::Parser;
        Node::parse_from(std::iter::once("node").chain(args.iter().copied()))
            .session
            .resolve()
    }

    #[test]
    fn session_flags_resolve() {
        let s = session(&["--record", "", "--duration", "2"]).unwrap();
        assert_eq!(s.record, None);
        assert_eq!(s.duration, Some(Duration::from_secs(2)));
        assert_eq!(s.network, Network::Loopback);
        assert!(session(&["--network", "not-an-address"]).is_err());
        assert!(session(&["--duration=-3"]).is_err());
    }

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
