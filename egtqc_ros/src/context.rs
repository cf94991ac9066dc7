//! The DDS participant: which domain, which network interfaces.
//!
//! Loopback is the default. A training rig and a simulator on one machine need nothing else,
//! and DDS discovery otherwise multicasts on every interface, which is how test and demo
//! traffic ends up on a lab network. Users with real robots opt in with `--network all` or
//! a list of interface addresses.

use std::net::{IpAddr, Ipv4Addr};
use std::str::FromStr;

use ros2_client::Context;
use rustdds::DomainParticipantBuilder;

use crate::security::{self, Resolved};
use crate::RosError;

/// Which interfaces DDS uses for discovery and data.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum Network {
    /// 127.0.0.1 only.
    #[default]
    Loopback,
    /// These interface addresses only.
    Interfaces(Vec<IpAddr>),
    /// Every interface (RustDDS's own default).
    All,
}

impl FromStr for Network {
    type Err = RosError;

    fn from_str(s: &str) -> Result<Self, RosError> {
        match s.trim() {
            "loopback" | "localhost" => Ok(Self::Loopback),
            "all" => Ok(Self::All),
            list => list
                .split(',')
                .map(|a| a.trim().parse::<IpAddr>())
                .collect::<Result<Vec<_>, _>>()
                .ok()
                .filter(|v| !v.is_empty())
                .map(Self::Interfaces)
                .ok_or_else(|| RosError::Network(s.to_string())),
        }
    }
}

/// `ROS_DOMAIN_ID` as ROS 2 reads it: unset or empty means 0.
///
/// # Errors
/// [`RosError::DomainId`] for a value that is not an integer in 0..=232.
pub fn domain_id_from_env() -> Result<u16, RosError> {
    parse_domain_id(std::env::var("ROS_DOMAIN_ID").ok().as_deref())
}

fn parse_domain_id(value: Option<&str>) -> Result<u16, RosError> {
    match value.map(str::trim) {
        None | Some("") => Ok(0),
        Some(v) => v
            .parse::<u16>()
            .ok()
            .filter(|d| *d <= 232)
            .ok_or_else(|| RosError::DomainId {
                value: v.to_string(),
            }),
    }
}

/// Opens a ros2-client context on `domain` restricted to `network`, secured when the
/// environment asks for it ([`crate::security`]) with the root enclave `/` as default (what
/// rcl uses for a participant without an enclave); nodes use [`open_context_in`].
///
/// # Errors
/// As [`open_context_in`].
pub fn open_context(domain: u16, network: &Network) -> Result<Context, RosError> {
    open_context_in(domain, network, "/")
}

/// Opens a ros2-client context on `domain` restricted to `network`, with DDS Security from
/// `ROS_SECURITY_*`; the enclave is `ROS_SECURITY_ENCLAVE_OVERRIDE` or else
/// `default_enclave` (the node's fully qualified name).
///
/// # Errors
/// [`RosError::Security`] for a bad or unusable security setting (including security asked
/// of a binary built without it); [`RosError::Participant`] when RustDDS cannot bind its
/// sockets (e.g. ports of the domain exhausted) or its security plugins refuse the enclave's
/// files.
pub fn open_context_in(
    domain: u16,
    network: &Network,
    default_enclave: &str,
) -> Result<Context, RosError> {
    let builder = DomainParticipantBuilder::new(domain);
    let builder = match network {
        Network::Loopback => builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]),
        Network::Interfaces(addrs) => builder.with_only_networks(addrs.clone()),
        Network::All => builder,
    };
    let builder = match security::resolve(default_enclave)? {
        Resolved::Off => builder,
        Resolved::Unsecured { warning } => {
            tracing::warn!("{warning}");
            builder
        }
        Resolved::Enclave { name, dir } => secured(builder, &name, &dir)?,
    };
    let participant = builder
        .build()
        .map_err(|e| RosError::Participant(e.to_string()))?;
    Context::from_domain_participant(participant).map_err(|e| RosError::Participant(e.to_string()))
}

/// Installs RustDDS's built-in security plugins with the enclave's files.
#[cfg(feature = "security")]
fn secured(
    builder: DomainParticipantBuilder,
    name: &str,
    dir: &std::path::Path,
) -> Result<DomainParticipantBuilder, RosError> {
    use rustdds::DomainParticipantSecurityConfigFiles;
    tracing::info!("DDS Security: enclave {name} ({})", dir.display());
    // sros2 writes unencrypted keys (and RustDDS 0.15 cannot decrypt one): no password.
    let files = DomainParticipantSecurityConfigFiles::with_ros_default_names(dir, String::new());
    Ok(builder.builtin_security(files))
}

/// Without the `security` feature there are no plugins: refuse rather than run unsecured.
#[cfg(not(feature = "security"))]
fn secured(
    _builder: DomainParticipantBuilder,
    _name: &str,
    _dir: &std::path::Path,
) -> Result<DomainParticipantBuilder, RosError> {
    Err(security::SecurityError::NotBuilt {
        hint: security::BUILD_HINT,
    }
    .into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_ids_follow_ros_rules() {
        assert_eq!(parse_domain_id(None).unwrap(), 0);
        assert_eq!(parse_domain_id(Some("")).unwrap(), 0);
        assert_eq!(parse_domain_id(Some(" 42 ")).unwrap(), 42);
        assert!(parse_domain_id(Some("233")).is_err());
        assert!(parse_domain_id(Some("-1")).is_err());
        assert!(parse_domain_id(Some("abc"))
            .unwrap_err()
            .to_string()
            .contains("abc"));
    }

    #[test]
    fn network_choices_parse() {
        assert_eq!("loopback".parse::<Network>().unwrap(), Network::Loopback);
        assert_eq!("all".parse::<Network>().unwrap(), Network::All);
        assert_eq!(
            "10.0.0.2, 127.0.0.1".parse::<Network>().unwrap(),
            Network::Interfaces(vec![
                "10.0.0.2".parse().unwrap(),
                "127.0.0.1".parse().unwrap()
            ])
        );
        assert!("eth0".parse::<Network>().is_err());
        assert!("".parse::<Network>().is_err());
    }

    /// A binary without the `security` feature refuses a secured start (in either strategy)
    /// and says how to build one with it. The enclave's files exist, so nothing else stops it.
    #[cfg(not(feature = "security"))]
    #[test]
    fn without_the_feature_security_is_refused() {
        let ks = tempfile::tempdir().unwrap();
        let dir = ks.path().join("enclaves");
        std::fs::create_dir_all(&dir).unwrap();
        for f in security::ENCLAVE_FILES {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        let builder = DomainParticipantBuilder::new(0);
        let e = secured(builder, "/", &dir).err().unwrap();
        let msg = e.to_string();
        assert!(msg.contains("built without DDS Security"), "{msg}");
        assert!(msg.contains("--features"), "{msg}");
    }
}
