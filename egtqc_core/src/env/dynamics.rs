//! Dynamics shifts: a task's physics and signals changed on purpose, to test how a policy
//! copes with (and adapts to) a robot that is not the simulator it was trained on.
//!
//! [`Dynamics`] is only the description, with no simulator in it: parsed from and printed as
//! `KEY=VALUE[,KEY=VALUE…]` (`sim_bridge --dynamics mass=2,action_delay=1`), validated, and
//! serialised as that same canonical string (what a bag's metadata stores). Applying it is
//! `egtqc_tasks::dynamics`: the MuJoCo model is changed after loading and the task is wrapped
//! for the delay and the noise.
//!
//! | key | default | range | what it does |
//! |---|---|---|---|
//! | `actuator_gain` | 1 | [0.01, 100] | scales what a command does (DMC: the motors' gear; Fetch: the gripper's Cartesian step per action) |
//! | `action_delay` | 0 | 0..=100 | commands take effect this many control steps late (zeros before the first) |
//! | `mass` | 1 | [0.01, 100] | scales every body's mass (and its inertia, as a denser material would) |
//! | `friction` | 1 | [0.01, 100] | scales every geom's friction (sliding, torsional, rolling) |
//! | `obs_noise` | 0 | [0, 10] | standard deviation of Gaussian noise added to every observation value |
//!
//! [`Dynamics::default`] is the identity, and is never applied: an unshifted task is the very
//! same object as before, bit for bit.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

/// The keys [`Dynamics`] accepts, in canonical order.
pub const KEYS: &[&str] = &[
    "actuator_gain",
    "action_delay",
    "mass",
    "friction",
    "obs_noise",
];

/// Smallest scale factor (`actuator_gain`, `mass`, `friction`).
pub const MIN_SCALE: f64 = 0.01;

/// Largest scale factor (`actuator_gain`, `mass`, `friction`).
pub const MAX_SCALE: f64 = 100.0;

/// Largest `action_delay`, in control steps.
pub const MAX_ACTION_DELAY: u32 = 100;

/// Largest `obs_noise` standard deviation.
pub const MAX_OBS_NOISE: f64 = 10.0;

/// The canonical text of [`Dynamics::default`] (the empty string parses to it too).
pub const IDENTITY: &str = "none";

/// Why a dynamics description was refused.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum DynamicsError {
    /// An entry without `=`, or with an empty key.
    #[error("dynamics entry {entry:?} is not KEY=VALUE (keys: {})", KEYS.join(", "))]
    Syntax {
        /// The entry as given.
        entry: String,
    },
    /// A key that is not one of [`KEYS`].
    #[error("unknown dynamics key `{key}`; known keys: {}", KEYS.join(", "))]
    UnknownKey {
        /// The key as given.
        key: String,
    },
    /// The same key twice.
    #[error("dynamics key `{key}` is given more than once")]
    Duplicate {
        /// The key.
        key: &'static str,
    },
    /// A value that does not parse or is out of range.
    #[error("dynamics `{key}={value}`: {reason}")]
    Value {
        /// The key.
        key: &'static str,
        /// The value as given (or as held, for [`Dynamics::validate`]).
        value: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A dynamics shift (see the module docs for the keys); [`Dynamics::default`] is the identity.
///
/// Build one with [`str::parse`] (which validates) or by setting the fields and calling
/// [`Dynamics::validate`]. `Display` writes the canonical `KEY=VALUE,…` text: the keys that
/// differ from the identity, in [`KEYS`] order, with the shortest exact decimal of each value,
/// so that parsing it gives back an equal value; the identity is [`IDENTITY`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dynamics {
    /// Scale of what a command does.
    pub actuator_gain: f64,
    /// Control steps between a command and its effect.
    pub action_delay: u32,
    /// Scale of every body's mass and inertia.
    pub mass: f64,
    /// Scale of every geom's friction.
    pub friction: f64,
    /// Standard deviation of the Gaussian noise added to observations.
    pub obs_noise: f64,
}

impl Default for Dynamics {
    fn default() -> Self {
        Self {
            actuator_gain: 1.0,
            action_delay: 0,
            mass: 1.0,
            friction: 1.0,
            obs_noise: 0.0,
        }
    }
}

impl Dynamics {
    /// Whether this is [`Dynamics::default`], the unshifted task.
    pub fn is_identity(&self) -> bool {
        *self == Self::default()
    }

    /// Whether the MuJoCo model changes (`actuator_gain`, `mass` or `friction` ≠ 1).
    pub fn shifts_model(&self) -> bool {
        self.actuator_gain != 1.0 || self.mass != 1.0 || self.friction != 1.0
    }

    /// Whether the task's signals change (`action_delay` > 0 or `obs_noise` > 0).
    pub fn shifts_signals(&self) -> bool {
        self.action_delay > 0 || self.obs_noise != 0.0
    }

    /// Sets `key` from its text `value`, checking the range.
    ///
    /// # Errors
    /// [`DynamicsError::UnknownKey`] or [`DynamicsError::Value`]; `self` is then unchanged.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), DynamicsError> {
        let key = canonical_key(key)?;
        let bad = |reason: String| DynamicsError::Value {
            key,
            value: value.to_string(),
            reason,
        };
        if key == "action_delay" {
            let steps: u32 = value.parse().map_err(|_| {
                bad(format!(
                    "must be a whole number of control steps in 0..={MAX_ACTION_DELAY}"
                ))
            })?;
            check_delay(steps).map_err(bad)?;
            self.action_delay = steps;
            return Ok(());
        }
        let x: f64 = value
            .parse()
            .map_err(|_| bad("is not a number".to_string()))?;
        match key {
            "obs_noise" => {
                check_noise(x).map_err(bad)?;
                self.obs_noise = x;
            }
            _ => {
                check_scale(x).map_err(bad)?;
                match key {
                    "actuator_gain" => self.actuator_gain = x,
                    "mass" => self.mass = x,
                    _ => self.friction = x,
                }
            }
        }
        Ok(())
    }

    /// Checks every field's range (what [`str::parse`] checks already).
    ///
    /// # Errors
    /// [`DynamicsError::Value`] naming the first field out of range.
    pub fn validate(&self) -> Result<(), DynamicsError> {
        let scales = [
            ("actuator_gain", self.actuator_gain),
            ("mass", self.mass),
            ("friction", self.friction),
        ];
        for (key, x) in scales {
            check_scale(x).map_err(|reason| DynamicsError::Value {
                key,
                value: x.to_string(),
                reason,
            })?;
        }
        check_delay(self.action_delay).map_err(|reason| DynamicsError::Value {
            key: "action_delay",
            value: self.action_delay.to_string(),
            reason,
        })?;
        check_noise(self.obs_noise).map_err(|reason| DynamicsError::Value {
            key: "obs_noise",
            value: self.obs_noise.to_string(),
            reason,
        })
    }

    /// The keys that differ from the identity with their values, in [`KEYS`] order.
    pub fn entries(&self) -> Vec<(&'static str, String)> {
        let d = Self::default();
        let mut out = Vec::new();
        if self.actuator_gain != d.actuator_gain {
            out.push(("actuator_gain", self.actuator_gain.to_string()));
        }
        if self.action_delay != d.action_delay {
            out.push(("action_delay", self.action_delay.to_string()));
        }
        if self.mass != d.mass {
            out.push(("mass", self.mass.to_string()));
        }
        if self.friction != d.friction {
            out.push(("friction", self.friction.to_string()));
        }
        if self.obs_noise != d.obs_noise {
            out.push(("obs_noise", self.obs_noise.to_string()));
        }
        out
    }
}

fn canonical_key(key: &str) -> Result<&'static str, DynamicsError> {
    KEYS.iter()
        .copied()
        .find(|k| *k == key)
        .ok_or_else(|| DynamicsError::UnknownKey {
            key: key.to_string(),
        })
}

fn check_scale(x: f64) -> Result<(), String> {
    if x.is_finite() && (MIN_SCALE..=MAX_SCALE).contains(&x) {
        Ok(())
    } else {
        Err(format!(
            "must be a finite scale factor in [{MIN_SCALE}, {MAX_SCALE}]"
        ))
    }
}

fn check_delay(steps: u32) -> Result<(), String> {
    if steps <= MAX_ACTION_DELAY {
        Ok(())
    } else {
        Err(format!(
            "must be a whole number of control steps in 0..={MAX_ACTION_DELAY}"
        ))
    }
}

fn check_noise(x: f64) -> Result<(), String> {
    if x.is_finite() && (0.0..=MAX_OBS_NOISE).contains(&x) {
        Ok(())
    } else {
        Err(format!(
            "must be a finite standard deviation in [0, {MAX_OBS_NOISE}]"
        ))
    }
}

impl FromStr for Dynamics {
    type Err = DynamicsError;

    /// Parses `KEY=VALUE[,KEY=VALUE…]` (spaces around keys and values are ignored); the
    /// empty string and [`IDENTITY`] are the identity.
    ///
    /// # Errors
    /// [`DynamicsError`] naming the first bad entry, unknown or repeated key, or bad value.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        let mut out = Self::default();
        if text.is_empty() || text == IDENTITY {
            return Ok(out);
        }
        let mut seen: Vec<&'static str> = Vec::new();
        for entry in text.split(',') {
            let (key, value) = entry
                .split_once('=')
                .map(|(k, v)| (k.trim(), v.trim()))
                .filter(|(k, _)| !k.is_empty())
                .ok_or_else(|| DynamicsError::Syntax {
                    entry: entry.trim().to_string(),
                })?;
            let key = canonical_key(key)?;
            if seen.contains(&key) {
                return Err(DynamicsError::Duplicate { key });
            }
            seen.push(key);
            out.set(key, value)?;
        }
        Ok(out)
    }
}

impl fmt::Display for Dynamics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let entries = self.entries();
        if entries.is_empty() {
            return f.write_str(IDENTITY);
        }
        for (i, (key, value)) in entries.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{key}={value}")?;
        }
        Ok(())
    }
}

/// Serialised as the canonical text (`"mass=2,obs_noise=0.01"`, `"none"`).
impl Serialize for Dynamics {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Read from the text form, validated as [`str::parse`] does.
impl<'de> Deserialize<'de> for Dynamics {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Dynamics, DynamicsError> {
        text.parse()
    }

    #[test]
    fn parses_every_key_and_prints_the_canonical_text() {
        let d = parse(" obs_noise=0.01 , mass=2,friction=0.5,action_delay=3,actuator_gain=0.25")
            .unwrap();
        assert_eq!(
            d,
            Dynamics {
                actuator_gain: 0.25,
                action_delay: 3,
                mass: 2.0,
                friction: 0.5,
                obs_noise: 0.01,
            }
        );
        let text = d.to_string();
        assert_eq!(
            text,
            "actuator_gain=0.25,action_delay=3,mass=2,friction=0.5,obs_noise=0.01"
        );
        assert_eq!(parse(&text).unwrap(), d);
        // Values equal to the identity's are left out.
        assert_eq!(
            parse("mass=1,friction=0.1").unwrap().to_string(),
            "friction=0.1"
        );
        // Awkward decimals round-trip exactly.
        let odd = parse("mass=0.30000000000000004,obs_noise=1e-3").unwrap();
        assert_eq!(parse(&odd.to_string()).unwrap(), odd);
        assert_eq!(odd.obs_noise, 0.001);
    }

    #[test]
    fn the_identity_is_the_default_and_prints_as_none() {
        for text in ["", "  ", "none", "mass=1", "action_delay=0,obs_noise=0"] {
            let d = parse(text).unwrap();
            assert!(d.is_identity(), "{text:?}");
            assert!(!d.shifts_model() && !d.shifts_signals());
        }
        assert_eq!(Dynamics::default().to_string(), "none");
        assert!(parse("mass=2").unwrap().shifts_model());
        assert!(!parse("mass=2").unwrap().shifts_signals());
        assert!(parse("action_delay=1").unwrap().shifts_signals());
        assert!(parse("obs_noise=0.1").unwrap().shifts_signals());
        assert!(!parse("obs_noise=0.1").unwrap().shifts_model());
    }

    #[test]
    fn bad_keys_and_values_are_refused_naming_them() {
        let cases = [
            ("gravity=2", "gravity"),
            ("mass", "mass"),
            ("=2", "=2"),
            ("mass=2,,friction=1", "KEY=VALUE"),
            ("mass=2,mass=3", "more than once"),
            ("mass=0", "mass=0"),
            ("mass=-1", "mass=-1"),
            ("mass=101", "[0.01, 100]"),
            ("friction=nan", "friction=nan"),
            ("friction=inf", "friction=inf"),
            ("actuator_gain=abc", "not a number"),
            ("action_delay=1.5", "whole number"),
            ("action_delay=-1", "action_delay=-1"),
            ("action_delay=101", "0..=100"),
            ("obs_noise=-0.1", "obs_noise=-0.1"),
            ("obs_noise=11", "[0, 10]"),
            ("Mass=2", "Mass"),
        ];
        for (text, needle) in cases {
            let err = parse(text).expect_err(text).to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
        assert!(matches!(
            parse("gravity=2"),
            Err(DynamicsError::UnknownKey { key }) if key == "gravity"
        ));
        let err = parse("gravity=2").unwrap_err().to_string();
        assert!(
            err.contains("actuator_gain") && err.contains("obs_noise"),
            "{err}"
        );
        // Bounds are inclusive.
        assert!(parse("mass=0.01,friction=100,action_delay=100,obs_noise=10").is_ok());
    }

    #[test]
    fn validate_checks_fields_set_directly() {
        let mut d = Dynamics::default();
        assert!(d.validate().is_ok());
        d.mass = 0.0;
        let err = d.validate().unwrap_err();
        assert!(
            matches!(err, DynamicsError::Value { key: "mass", .. }),
            "{err}"
        );
        d.mass = 2.0;
        d.obs_noise = f64::NAN;
        assert!(d.validate().unwrap_err().to_string().contains("obs_noise"));
        d.obs_noise = 0.0;
        d.action_delay = MAX_ACTION_DELAY + 1;
        assert!(d
            .validate()
            .unwrap_err()
            .to_string()
            .contains("action_delay"));
        let mut e = Dynamics::default();
        assert!(e.set("friction", "-2").is_err());
        assert_eq!(e, Dynamics::default(), "a refused value changes nothing");
    }

    #[test]
    fn serialises_as_the_canonical_text() {
        let d = parse("friction=0.5,mass=2").unwrap();
        let json = serde_json::to_string(&d).unwrap();
        assert_eq!(json, r#""mass=2,friction=0.5""#);
        let back: Dynamics = serde_json::from_str(&json).unwrap();
        assert_eq!(back, d);
        assert_eq!(
            serde_json::to_string(&Dynamics::default()).unwrap(),
            r#""none""#
        );
        let err = serde_json::from_str::<Dynamics>(r#""mass=0""#).unwrap_err();
        assert!(err.to_string().contains("mass=0"), "{err}");
    }
}
