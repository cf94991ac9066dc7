//! The QoS a recorder subscribes with and a player publishes with.
//!
//! DDS only matches a reader with writers that offer at least what it requests: a reliable
//! reader never hears a best-effort writer, a transient-local reader never hears a volatile
//! one. The recorder therefore asks for the weakest of what the topic's writers offer
//! (reliable/volatile/keep-last 10 unless a writer offers less, transient-local only when
//! every writer offers it, so latched messages get recorded), and stores that profile in the
//! bag; the player republishes with the stored profile, as `ros2 bag play` does.

use egtqc_bag::QosSummary;
use rustdds::discovery::DiscoveredWriterData;
use rustdds::policy::{Durability, History, Reliability};
use rustdds::{QosPolicies, QosPolicyBuilder};

/// History depth of the recorder's readers and the player's writers (ROS 2's default).
pub const DEPTH: u32 = 10;

/// How long a reliable `write` may block for buffer space before it reports an error.
const MAX_BLOCKING_MS: i64 = 100;

/// The parts of a profile that decide matching and delivery.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Profile {
    /// Reliable delivery; `false` is best-effort.
    pub reliable: bool,
    /// Transient-local durability (late joiners get the last `depth` messages); `false` is
    /// volatile.
    pub transient_local: bool,
    /// Keep-last history depth.
    pub depth: u32,
}

impl Default for Profile {
    /// Reliable, volatile, keep-last 10.
    fn default() -> Self {
        Self {
            reliable: true,
            transient_local: false,
            depth: DEPTH,
        }
    }
}

impl Profile {
    /// What a reader must request to match every one of `writers` (all on one topic);
    /// the default for none.
    pub fn for_writers<'a>(writers: impl IntoIterator<Item = &'a DiscoveredWriterData>) -> Self {
        let mut any = false;
        let mut reliable = true;
        let mut transient_local = true;
        for w in writers {
            any = true;
            let p = &w.publication_topic_data;
            // DDS defaults when absent: writers reliable, volatile.
            reliable &= !matches!(p.reliability, Some(Reliability::BestEffort));
            transient_local &= matches!(
                p.durability,
                Some(Durability::TransientLocal | Durability::Transient | Durability::Persistent)
            );
        }
        Self {
            reliable,
            transient_local: any && transient_local,
            depth: DEPTH,
        }
    }

    /// The RustDDS policies.
    pub fn to_dds(self) -> QosPolicies {
        QosPolicyBuilder::new()
            .reliability(if self.reliable {
                Reliability::Reliable {
                    max_blocking_time: rustdds::Duration::from_millis(MAX_BLOCKING_MS),
                }
            } else {
                Reliability::BestEffort
            })
            .durability(if self.transient_local {
                Durability::TransientLocal
            } else {
                Durability::Volatile
            })
            .history(History::KeepLast {
                depth: i32::try_from(self.depth.max(1)).unwrap_or(i32::MAX),
            })
            .build()
    }

    /// The profile as the bag stores it (`offered_qos_profiles`).
    pub fn to_summary(self) -> QosSummary {
        QosSummary {
            depth: self.depth,
            reliability: if self.reliable { 1 } else { 2 },
            durability: if self.transient_local { 1 } else { 2 },
            ..QosSummary::default()
        }
    }

    /// The first profile of a bag's `offered_qos_profiles` YAML (rmw numbering: reliability
    /// 1 reliable / 2 best effort, durability 1 transient local / 2 volatile); fields that
    /// are missing or unreadable keep the default, so a bag from any rosbag2 version plays.
    pub fn from_offered_yaml(yaml: &str) -> Self {
        let mut profile = Self::default();
        let mut seen_profile = false;
        for line in yaml.lines() {
            let trimmed = line.trim_start();
            let entry = if let Some(rest) = trimmed.strip_prefix("- ") {
                if seen_profile {
                    break; // only the first publisher's profile
                }
                seen_profile = true;
                rest
            } else {
                trimmed
            };
            let Some((key, value)) = entry.split_once(':') else {
                continue;
            };
            let value = value.trim();
            match key.trim() {
                "reliability" => match value {
                    "1" | "reliable" => profile.reliable = true,
                    "2" | "best_effort" => profile.reliable = false,
                    _ => {}
                },
                "durability" => match value {
                    "1" | "transient_local" => profile.transient_local = true,
                    "2" | "volatile" => profile.transient_local = false,
                    _ => {}
                },
                "depth" => {
                    if let Ok(d) = value.parse::<u32>() {
                        if d > 0 {
                            profile.depth = d;
                        }
                    }
                }
                _ => {}
            }
        }
        profile
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stored_profiles_parse_back() {
        for p in [
            Profile::default(),
            Profile {
                reliable: false,
                transient_local: false,
                depth: 5,
            },
            Profile {
                reliable: true,
                transient_local: true,
                depth: 1,
            },
        ] {
            assert_eq!(Profile::from_offered_yaml(&p.to_summary().to_yaml()), p);
        }
    }

    #[test]
    fn only_the_first_profile_counts_and_garbage_keeps_defaults() {
        let yaml = format!(
            "{}\n{}",
            QosSummary::sensor_data().to_yaml(),
            QosSummary::latched().to_yaml()
        );
        let p = Profile::from_offered_yaml(&yaml);
        assert!(!p.reliable);
        assert!(!p.transient_local);
        assert_eq!(p.depth, 5);
        assert_eq!(Profile::from_offered_yaml(""), Profile::default());
        assert_eq!(
            Profile::from_offered_yaml("- reliability: x\n  depth: -3"),
            Profile::default()
        );
    }

    #[test]
    fn no_writers_means_the_default_request() {
        assert_eq!(Profile::for_writers([]), Profile::default());
    }
}
