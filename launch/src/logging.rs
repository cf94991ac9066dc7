//! The log filter of every egtqc binary (`egtqc`, `egtqc-launch`, the two nodes): `RUST_LOG`
//! when it is set, else the binary's default.
//!
//! `RUST_LOG` takes comma-separated `target=level` directives and at most one bare default
//! level, e.g. `info,egtqc_core=debug,rustdds=off` (levels `trace` … `error`, `off`), read by
//! `tracing_subscriber`'s `Targets`. Not its `EnvFilter`: the span and field filters that
//! only `EnvFilter` understands pull in the `regex` crates, ≈20 s of CPU in a 2-core release
//! build (3 % of the demo's first build, issue 13), for a syntax none of our logs needs. The
//! filter lives here because this is the one crate below all four binaries.

use tracing_subscriber::filter::{LevelFilter, Targets};

/// The filter `RUST_LOG` asks for, or `default` when it is unset or blank.
///
/// A `RUST_LOG` that does not parse is reported on stderr (logging is not up yet) and
/// `default` is used: a typo in an environment variable never stops a node.
pub fn filter_from_env(default: &str) -> Targets {
    let value = std::env::var("RUST_LOG").unwrap_or_default();
    match parse(&value) {
        Some(Ok(targets)) => targets,
        Some(Err(e)) => {
            eprintln!(
                "RUST_LOG={value:?} ignored ({e}): expected `target=level` directives and an \
                 optional default level, such as `info,egtqc_core=debug`"
            );
            default_filter(default)
        }
        None => default_filter(default),
    }
}

/// `value` as directives, `None` when blank.
fn parse(value: &str) -> Option<Result<Targets, tracing_subscriber::filter::ParseError>> {
    let value = value.trim();
    (!value.is_empty()).then(|| value.parse())
}

/// A binary's default (a constant of ours; `info` should it ever fail to parse).
fn default_filter(default: &str) -> Targets {
    match parse(default) {
        Some(Ok(targets)) => targets,
        _ => Targets::new().with_default(LevelFilter::INFO),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracing::Level;

    #[test]
    fn directives_set_levels_per_target_over_a_default() {
        let t = parse("info,rustdds=error,rustdds::network::udp_listener=off")
            .unwrap()
            .unwrap();
        assert!(t.would_enable("egtqc_node", &Level::INFO));
        assert!(!t.would_enable("egtqc_node", &Level::DEBUG));
        assert!(t.would_enable("rustdds::dds", &Level::ERROR));
        assert!(!t.would_enable("rustdds::dds", &Level::WARN));
        assert!(!t.would_enable("rustdds::network::udp_listener", &Level::ERROR));
    }

    #[test]
    fn blank_means_the_default_and_garbage_is_an_error() {
        assert!(parse("  ").is_none());
        assert!(parse("egtqc=loud").unwrap().is_err());
        let fallback = default_filter("not a=filter=at all");
        assert!(fallback.would_enable("anything", &Level::INFO));
        assert!(!fallback.would_enable("anything", &Level::DEBUG));
    }
}
