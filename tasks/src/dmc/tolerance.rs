//! dm_control's reward shaping, `dm_control.utils.rewards.tolerance` (dm_control 1.0.50), on
//! scalars.
//!
//! `tolerance(x, bounds, margin, sigmoid, value_at_margin)` is 1 inside the inclusive
//! `bounds`; outside, with `margin > 0`, it decays with the distance `d` to the nearest bound,
//! in units of `margin`, through a sigmoid that is 1 at `d = 0` and `value_at_margin` at
//! `d = 1`; with `margin == 0` it is 0 outside.

use std::f64::consts::PI;

/// dm_control's `_DEFAULT_VALUE_AT_MARGIN`.
pub const DEFAULT_VALUE_AT_MARGIN: f64 = 0.1;

/// The sigmoids of `rewards._sigmoids`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sigmoid {
    /// `exp(-(x s)^2 / 2)`.
    Gaussian,
    /// `1 / cosh(x s)`.
    Hyperbolic,
    /// `1 / ((x s)^2 + 1)`.
    LongTail,
    /// `1 / (|x| s + 1)`.
    Reciprocal,
    /// `(1 + cos(π x s)) / 2` for `|x s| < 1`, else 0.
    Cosine,
    /// `1 - x s` for `|x s| < 1`, else 0.
    Linear,
    /// `1 - (x s)^2` for `|x s| < 1`, else 0.
    Quadratic,
    /// `1 - tanh(x s)^2`.
    TanhSquared,
}

impl Sigmoid {
    /// By dm_control's name (`"gaussian"`, `"long_tail"`, ...).
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "gaussian" => Self::Gaussian,
            "hyperbolic" => Self::Hyperbolic,
            "long_tail" => Self::LongTail,
            "reciprocal" => Self::Reciprocal,
            "cosine" => Self::Cosine,
            "linear" => Self::Linear,
            "quadratic" => Self::Quadratic,
            "tanh_squared" => Self::TanhSquared,
            _ => return None,
        })
    }
}

/// `rewards._sigmoids(x, value_at_1, sigmoid)`: 1 at `x == 0`, `value_at_1` at `|x| == 1`.
///
/// # Panics
/// When `value_at_1` is outside `[0, 1)` (cosine, linear, quadratic) or `(0, 1)` (the
/// others), as dm_control raises `ValueError`.
pub fn sigmoid(x: f64, value_at_1: f64, kind: Sigmoid) -> f64 {
    match kind {
        Sigmoid::Cosine | Sigmoid::Linear | Sigmoid::Quadratic => assert!(
            (0.0..1.0).contains(&value_at_1),
            "value_at_1 must be nonnegative and smaller than 1, got {value_at_1}"
        ),
        _ => assert!(
            value_at_1 > 0.0 && value_at_1 < 1.0,
            "value_at_1 must be strictly between 0 and 1, got {value_at_1}"
        ),
    }
    match kind {
        Sigmoid::Gaussian => {
            let scale = (-2.0 * value_at_1.ln()).sqrt();
            (-0.5 * (x * scale).powi(2)).exp()
        }
        Sigmoid::Hyperbolic => {
            let scale = (1.0 / value_at_1).acosh();
            1.0 / (x * scale).cosh()
        }
        Sigmoid::LongTail => {
            let scale = (1.0 / value_at_1 - 1.0).sqrt();
            1.0 / ((x * scale).powi(2) + 1.0)
        }
        Sigmoid::Reciprocal => {
            let scale = 1.0 / value_at_1 - 1.0;
            1.0 / (x.abs() * scale + 1.0)
        }
        Sigmoid::Cosine => {
            let scale = (2.0 * value_at_1 - 1.0).acos() / PI;
            let scaled_x = x * scale;
            if scaled_x.abs() < 1.0 {
                (1.0 + (PI * scaled_x).cos()) / 2.0
            } else {
                0.0
            }
        }
        Sigmoid::Linear => {
            let scale = 1.0 - value_at_1;
            let scaled_x = x * scale;
            if scaled_x.abs() < 1.0 {
                1.0 - scaled_x
            } else {
                0.0
            }
        }
        Sigmoid::Quadratic => {
            let scale = (1.0 - value_at_1).sqrt();
            let scaled_x = x * scale;
            if scaled_x.abs() < 1.0 {
                1.0 - scaled_x.powi(2)
            } else {
                0.0
            }
        }
        Sigmoid::TanhSquared => {
            let scale = (1.0 - value_at_1).sqrt().atanh();
            1.0 - (x * scale).tanh().powi(2)
        }
    }
}

/// `rewards.tolerance(x, bounds=(lower, upper), margin, sigmoid, value_at_margin)`.
///
/// # Panics
/// When `lower > upper` or `margin < 0` (dm_control's `ValueError`s), or `value_at_margin`
/// is out of the sigmoid's range (see [`sigmoid`]; only checked when `margin > 0`).
pub fn tolerance(
    x: f64,
    (lower, upper): (f64, f64),
    margin: f64,
    kind: Sigmoid,
    value_at_margin: f64,
) -> f64 {
    assert!(lower <= upper, "lower bound must be <= upper bound");
    assert!(margin >= 0.0, "margin must be non-negative");
    let in_bounds = lower <= x && x <= upper;
    if margin == 0.0 {
        return if in_bounds { 1.0 } else { 0.0 };
    }
    // NumPy evaluates the sigmoid for every element and selects afterwards; selecting first
    // gives the same values.
    if in_bounds {
        1.0
    } else {
        let d = if x < lower { lower - x } else { x - upper } / margin;
        sigmoid(d, value_at_margin, kind)
    }
}

/// [`tolerance`] with dm_control's defaults for the unspecified arguments: bounds `(0, 0)`,
/// margin 0, gaussian, value at margin 0.1 — for call sites that name only a few.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Inclusive lower bound.
    pub lower: f64,
    /// Inclusive upper bound.
    pub upper: f64,
    /// Decay distance.
    pub margin: f64,
    /// Decay shape.
    pub sigmoid: Sigmoid,
    /// Value at distance `margin`.
    pub value_at_margin: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self {
            lower: 0.0,
            upper: 0.0,
            margin: 0.0,
            sigmoid: Sigmoid::Gaussian,
            value_at_margin: DEFAULT_VALUE_AT_MARGIN,
        }
    }
}

impl Tolerance {
    /// The shaped value at `x`.
    pub fn eval(&self, x: f64) -> f64 {
        tolerance(
            x,
            (self.lower, self.upper),
            self.margin,
            self.sigmoid,
            self.value_at_margin,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values computed by dm_control 1.0.50 (`tools/parity/dmc/tolerance_values.py`).
    const CASES: &str = include_str!("../../tests/fixtures/parity/dmc/tolerance.json");

    fn num(v: &serde_json::Value) -> f64 {
        match v {
            serde_json::Value::String(s) if s == "inf" => f64::INFINITY,
            serde_json::Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
            other => other.as_f64().expect("a number"),
        }
    }

    #[test]
    fn matches_dm_control() {
        let cases: Vec<Vec<serde_json::Value>> = serde_json::from_str(CASES).unwrap();
        assert!(cases.len() > 700);
        let mut kinds = std::collections::HashSet::new();
        for case in &cases {
            let (x, lo, hi, margin) = (num(&case[0]), num(&case[1]), num(&case[2]), num(&case[3]));
            let name = case[4].as_str().unwrap();
            let kind = Sigmoid::from_name(name).unwrap();
            kinds.insert(name);
            let (vam, want) = (num(&case[5]), num(&case[6]));
            let got = tolerance(x, (lo, hi), margin, kind, vam);
            assert!(
                (got - want).abs() <= 1e-12,
                "tolerance({x}, ({lo}, {hi}), {margin}, {name}, {vam}) = {got}, dm_control {want}"
            );
        }
        assert_eq!(kinds.len(), 8, "all sigmoids covered");
    }

    #[test]
    fn defaults_are_dm_controls() {
        let t = Tolerance::default();
        assert_eq!(t.eval(0.0), 1.0);
        assert_eq!(t.eval(1e-9), 0.0);
        let t = Tolerance {
            margin: 1.0,
            ..Tolerance::default()
        };
        assert!((t.eval(1.0) - 0.1).abs() < 1e-15);
        assert!((t.eval(-1.0) - 0.1).abs() < 1e-15);
    }

    #[test]
    #[should_panic(expected = "strictly between")]
    fn gaussian_rejects_zero_value_at_margin() {
        tolerance(2.0, (0.0, 1.0), 1.0, Sigmoid::Gaussian, 0.0);
    }

    #[test]
    #[should_panic(expected = "lower bound")]
    fn inverted_bounds_are_rejected() {
        tolerance(0.0, (1.0, 0.0), 1.0, Sigmoid::Gaussian, 0.1);
    }
}
