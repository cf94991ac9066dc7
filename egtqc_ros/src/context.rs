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

/// Opens a ros2-client context on `domain` restricted to `network`.
///
/// # Errors
/// [`RosError::Participant`] when RustDDS cannot bind its sockets (e.g. ports of the domain
/// exhausted).
pub fn open_context(domain: u16, network: &Network) -> Result<Context, RosError> {
    let builder = DomainParticipantBuilder::new(domain);
    let builder = match network {
        Network::Loopback => builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]),
        Network::Interfaces(addrs) => builder.with_only_networks(addrs.clone()),
        Network::All => builder,
    };
    let participant = builder
        .build()
        .map_err(|e| RosError::Participant(e.to_string()))?;
    Context::from_domain_participant(participant).map_err(|e| RosError::Participant(e.to_string()))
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
}
