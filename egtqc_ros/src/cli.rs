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

/// Logs to stderr through `tracing`, filtered by `RUST_LOG` or [`LOG_FILTER`], coloured as
/// `egtqc_launch::logging::colour` decides, without the one known, harmless RustDDS error of
/// [`is_known_noise`].
pub fn init_logging() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    tracing_subscriber::registry()
        .with(egtqc_launch::logging::filter_from_env(LOG_FILTER))
        .with(KnownNoise)
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                // Under a launcher stderr is a pipe; the launcher says through
                // RCUTILS_COLORIZED_OUTPUT whether its own output is a terminal.
                .with_ansi(egtqc_launch::logging::colour(
                    std::io::IsTerminal::is_terminal(&std::io::stderr()),
                )),
        )
        .init();
}

/// Whether `message` is the error RustDDS logs, once per start, in a node that publishes
/// `/clock` (sim_bridge): ros2-client 0.12.1's spinner subscribes to `/clock` with the type
/// `builtin_interfaces/Time` instead of `rosgraph_msgs/Clock`, and RustDDS reports the two
/// types on one topic of one participant as "Inconsistent topic update". Nothing we create
/// causes it and nothing here uses simulated time through ros2-client, so the line only
/// alarms users; any other inconsistency (other types, other topics) is still logged.
pub fn is_known_noise(message: &str) -> bool {
    message.starts_with("Inconsistent topic update")
        && message.contains("\"rosgraph_msgs::msg::dds_::Clock_\"")
        && message.contains("\"builtin_interfaces::msg::dds_::Time_\"")
}

/// Drops the error events [`is_known_noise`] recognises.
struct KnownNoise;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for KnownNoise {
    fn event_enabled(
        &self,
        event: &tracing::Event<'_>,
        _: tracing_subscriber::layer::Context<'_, S>,
    ) -> bool {
        if *event.metadata().level() != tracing::Level::ERROR {
            return true;
        }
        let mut message = Message::default();
        event.record(&mut message);
        !is_known_noise(&message.0)
    }
}

/// The `message` field of an event, as text.
#[derive(Default)]
struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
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
/// A negative, non-finite or too large value.
pub fn duration_arg(seconds: Option<f64>) -> Result<Option<Duration>, RosError> {
    match seconds {
        Some(s) if !(s.is_finite() && s >= 0.0) => Err(RosError::Argument(format!(
            "--duration {s}: must be ≥ 0 seconds"
        ))),
        Some(0.0) | None => Ok(None),
        Some(s) => Duration::try_from_secs_f64(s)
            .map(Some)
            .map_err(|_| RosError::Argument(format!("--duration {s}: too long"))),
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
    fn only_the_known_clock_type_clash_is_noise() {
        let known = "Inconsistent topic update from GUID {0112 EntityId::PARTICIPANT}: type was: \
                     \"rosgraph_msgs::msg::dds_::Clock_\" new type: \"builtin_interfaces::msg::dds_::Time_\"";
        assert!(is_known_noise(known));
        let other = known.replace(
            "rosgraph_msgs::msg::dds_::Clock_",
            "std_msgs::msg::dds_::Float64_",
        );
        assert!(!is_known_noise(&other));
        assert!(!is_known_noise(
            "Cannot remove Reader GUID {..} : TrySendError::Disconnected(..)"
        ));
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
        assert!(duration_arg(Some(1e30)).is_err());
        assert_eq!(record_arg(Some(PathBuf::new())), None);
        assert_eq!(record_arg(Some("x".into())), Some(PathBuf::from("x")));
    }
}
