//! The shim's settings, read from the environment without I/O of its own (the caller passes
//! the lookup), so the parsing and its refusals are tested like any other function.

use std::path::PathBuf;
use std::time::Duration;

/// Loss probability per datagram (`0.05` drops 5 %).
pub const LOSS: &str = "EGTQC_LOSSY_LOSS";
/// Mean one-way delay in milliseconds.
pub const DELAY_MS: &str = "EGTQC_LOSSY_DELAY_MS";
/// Half-width of the uniform jitter around the delay, in milliseconds.
pub const JITTER_MS: &str = "EGTQC_LOSSY_JITTER_MS";
/// Seed of the drop and jitter draws (default 1).
pub const SEED: &str = "EGTQC_LOSSY_SEED";
/// File the exit report line is appended to (default: stderr).
pub const REPORT: &str = "EGTQC_LOSSY_REPORT";

/// The longest delay accepted: a netem-like link, not a store-and-forward queue; a typo such
/// as `200000` is refused instead of holding every datagram for minutes.
const MAX_DELAY_MS: f64 = 10_000.0;

/// What the shim does to each UDP datagram.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Probability that a datagram is dropped, in [0, 1].
    pub loss: f64,
    /// Mean delay of the datagrams that are not dropped.
    pub delay: Duration,
    /// Each datagram's delay is `delay` plus a uniform draw in `[-jitter, +jitter]`
    /// (clamped at 0, as netem does).
    pub jitter: Duration,
    /// Seed of the draws.
    pub seed: u64,
    /// Where the report goes at exit; `None`: stderr.
    pub report: Option<PathBuf>,
}

/// A variable that does not say what the shim should do: the process is stopped rather than
/// run unimpaired, since a measurement that silently measured the plain network would be wrong.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    /// Not a number at all.
    #[error("{name}={value:?} is not a number")]
    NotANumber {
        /// The variable.
        name: &'static str,
        /// Its text.
        value: String,
    },
    /// A number outside what the variable allows.
    #[error("{name}={value} is outside {range}")]
    OutOfRange {
        /// The variable.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        range: &'static str,
    },
}

fn number(
    get: &impl Fn(&str) -> Option<String>,
    name: &'static str,
    max: f64,
    range: &'static str,
) -> Result<Option<f64>, ConfigError> {
    let Some(text) = get(name) else {
        return Ok(None);
    };
    let value: f64 = text.trim().parse().map_err(|_| ConfigError::NotANumber {
        name,
        value: text.clone(),
    })?;
    if !(0.0..=max).contains(&value) {
        return Err(ConfigError::OutOfRange { name, value, range });
    }
    Ok(Some(value))
}

impl Config {
    /// The settings `get` (e.g. `std::env::var(..).ok()`) holds, or `None` when it sets none
    /// of loss, delay and jitter: then the shim passes every datagram straight on.
    ///
    /// # Errors
    /// A variable that is set but not a number, or out of its range.
    pub fn from_lookup(get: impl Fn(&str) -> Option<String>) -> Result<Option<Self>, ConfigError> {
        let loss = number(&get, LOSS, 1.0, "[0, 1]")?;
        let delay = number(&get, DELAY_MS, MAX_DELAY_MS, "[0, 10000] ms")?;
        let jitter = number(&get, JITTER_MS, MAX_DELAY_MS, "[0, 10000] ms")?;
        if loss.is_none() && delay.is_none() && jitter.is_none() {
            return Ok(None);
        }
        let seed = match get(SEED) {
            None => 1,
            Some(t) => t.trim().parse().map_err(|_| ConfigError::NotANumber {
                name: SEED,
                value: t.clone(),
            })?,
        };
        let ms = |v: Option<f64>| Duration::from_secs_f64(v.unwrap_or(0.0) / 1e3);
        Ok(Some(Self {
            loss: loss.unwrap_or(0.0),
            delay: ms(delay),
            jitter: ms(jitter),
            seed,
            report: get(REPORT).filter(|p| !p.is_empty()).map(PathBuf::from),
        }))
    }

    /// Whether datagrams that are kept wait at all (else they are sent from the caller's
    /// thread, at once, and no sender thread is started).
    pub fn delays(&self) -> bool {
        !self.delay.is_zero() || !self.jitter.is_zero()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lookup(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let owned: Vec<(String, String)> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |name| {
            owned
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| v.clone())
        }
    }

    #[test]
    fn nothing_set_is_a_pass_through() {
        assert_eq!(Config::from_lookup(lookup(&[])), Ok(None));
        // A seed or report alone impairs nothing either.
        assert_eq!(
            Config::from_lookup(lookup(&[(SEED, "3"), (REPORT, "/tmp/r")])),
            Ok(None)
        );
    }

    #[test]
    fn reads_every_setting() {
        let c = Config::from_lookup(lookup(&[
            (LOSS, "0.05"),
            (DELAY_MS, "20"),
            (JITTER_MS, " 5 "),
            (SEED, "42"),
            (REPORT, "/tmp/report.json"),
        ]))
        .unwrap()
        .unwrap();
        assert_eq!(c.loss, 0.05);
        assert_eq!(c.delay, Duration::from_millis(20));
        assert_eq!(c.jitter, Duration::from_millis(5));
        assert_eq!(c.seed, 42);
        assert_eq!(c.report, Some(PathBuf::from("/tmp/report.json")));
        assert!(c.delays());
        let loss_only = Config::from_lookup(lookup(&[(LOSS, "0.2")]))
            .unwrap()
            .unwrap();
        assert!(!loss_only.delays());
        assert_eq!((loss_only.seed, loss_only.report), (1, None));
    }

    #[test]
    fn refuses_what_it_cannot_mean() {
        let e = Config::from_lookup(lookup(&[(LOSS, "5%")])).unwrap_err();
        assert_eq!(e.to_string(), "EGTQC_LOSSY_LOSS=\"5%\" is not a number");
        let e = Config::from_lookup(lookup(&[(LOSS, "5")])).unwrap_err();
        assert_eq!(e.to_string(), "EGTQC_LOSSY_LOSS=5 is outside [0, 1]");
        assert!(Config::from_lookup(lookup(&[(DELAY_MS, "-1")])).is_err());
        assert!(Config::from_lookup(lookup(&[(DELAY_MS, "NaN")])).is_err());
        assert!(Config::from_lookup(lookup(&[(JITTER_MS, "20000")])).is_err());
        assert!(Config::from_lookup(lookup(&[(LOSS, "0.1"), (SEED, "x")])).is_err());
    }
}
