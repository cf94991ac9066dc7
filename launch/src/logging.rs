//! The log filter and colour choice of every egtqc binary (`egtqc`, `egtqc-launch`, the nodes,
//! `egtqc-bag-dds`): `RUST_LOG` when it is set, else the binary's default; colour only for a
//! terminal.
//!
//! `RUST_LOG` takes comma-separated `target=level` directives and at most one bare default
//! level, e.g. `info,egtqc_core=debug,rustdds=off` (levels `trace` … `error`, `off`), read by
//! `tracing_subscriber`'s `Targets`. Not its `EnvFilter`: the span and field filters that
//! only `EnvFilter` understands pull in the `regex` crates, ≈20 s of CPU in a 2-core release
//! build (3 % of the demo's first build, issue 13), for a syntax none of our logs needs. This
//! lives here because every binary's crate depends on this one.

use tracing_subscriber::filter::{LevelFilter, Targets};

/// rcutils' switch for coloured console logs (`1` on, `0` off), which ROS 2 users already set;
/// the launcher passes its own choice to the nodes it starts, whose output is a pipe.
pub const COLOUR_VAR: &str = "RCUTILS_COLORIZED_OUTPUT";

/// Whether log lines to a stream carry ANSI colours: as [`COLOUR_VAR`] says when it is `1` or
/// `0`, else only when the stream is a terminal, so that logs redirected to files (a sweep's
/// `train.log`, a launch captured by CI) stay plain text.
pub fn colour(stream_is_terminal: bool) -> bool {
    colour_from(
        std::env::var(COLOUR_VAR).ok().as_deref(),
        stream_is_terminal,
    )
}

fn colour_from(var: Option<&str>, stream_is_terminal: bool) -> bool {
    match var.map(str::trim) {
        Some("1") => true,
        Some("0") => false,
        _ => stream_is_terminal,
    }
}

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
    fn colour_follows_rcutils_switch_then_the_terminal() {
        assert!(colour_from(Some("1"), false));
        assert!(!colour_from(Some("0"), true));
        assert!(colour_from(None, true));
        assert!(!colour_from(Some("auto"), false));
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
