//! Declared parameters: their type is fixed by the default (as `ros2 param set` with the
//! wrong type is refused by rclcpp too), and each may carry a range check. A node holds its
//! parameters as one typed value ([`TypedParams`]), built from the declarations at start and
//! updated from [`crate::ParamChange`]s, so its loop never looks a parameter up by name.

use std::time::Duration;

use ros2_client::ParameterValue;

use crate::RosError;

/// A value check beyond the type: `Err` carries the reason the caller sees.
pub type Check = fn(&ParameterValue) -> Result<(), String>;

/// When `ros2 param set` may change a parameter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Settable {
    /// At any time; the node applies a new value at once (or where it next uses it).
    #[default]
    Live,
    /// Only while the node is unconfigured (lifecycle); refused while it holds what the
    /// parameter names.
    WhileUnconfigured,
    /// Only at start-up (`-p NAME:=VALUE`, a params file); read-only once the node runs.
    AtStart,
}

impl Settable {
    /// How a reference page says it.
    pub fn describe(self) -> &'static str {
        match self {
            Settable::Live => "live",
            Settable::WhileUnconfigured => "while unconfigured",
            Settable::AtStart => "read-only (start-up only)",
        }
    }
}

/// One declared parameter.
///
/// Besides what the node checks (type, `check`), a declaration carries what a reader needs
/// (description, accepted range in words, when it can be changed): the one place those are
/// written, which the book's reference page (`docs/book/src/reference/parameters.md`) is
/// generated from.
#[derive(Clone, Debug)]
pub struct ParamSpec {
    /// Parameter name.
    pub name: &'static str,
    /// The current value; its variant is the parameter's type.
    pub value: ParameterValue,
    /// What values are acceptable beyond the type (`None`: any).
    pub check: Option<Check>,
    /// What the parameter does, in a sentence or two.
    pub description: &'static str,
    /// The values `check` accepts, in words (`None`: any value of the type).
    pub range: Option<String>,
    /// When it can be changed.
    pub settable: Settable,
}

impl ParamSpec {
    /// A parameter of the type and default of `value`, without a range check or description.
    pub fn new(name: &'static str, value: ParameterValue) -> Self {
        Self {
            name,
            value,
            check: None,
            description: "",
            range: None,
            settable: Settable::Live,
        }
    }

    /// Adds a range check.
    pub fn with_check(mut self, check: Check) -> Self {
        self.check = Some(check);
        self
    }

    /// Adds a range check and the range it accepts, in words.
    pub fn with_range(mut self, check: Check, range: impl Into<String>) -> Self {
        self.check = Some(check);
        self.range = Some(range.into());
        self
    }

    /// Sets what the parameter does.
    pub fn describe(mut self, description: &'static str) -> Self {
        self.description = description;
        self
    }

    /// Sets when the parameter can be changed.
    pub fn settable(mut self, settable: Settable) -> Self {
        self.settable = settable;
        self
    }

    /// Accepts `value` when it has this parameter's type and passes the check.
    ///
    /// # Errors
    /// A message for the `SetParametersResult` the caller sees.
    pub fn validate(&self, value: &ParameterValue) -> Result<(), String> {
        if std::mem::discriminant(value) != std::mem::discriminant(&self.value) {
            return Err(format!(
                "parameter `{}` has type {}, got {}",
                self.name,
                type_name(&self.value),
                type_name(value)
            ));
        }
        match self.check {
            Some(check) => check(value),
            None => Ok(()),
        }
    }

    /// Replaces the initial value with a command-line override. An integer is accepted for a
    /// double parameter (`-p gain:=1`), the one coercion people expect on a command line.
    ///
    /// # Errors
    /// The override fails [`ParamSpec::validate`].
    pub fn set_override(&mut self, value: ParameterValue) -> Result<(), String> {
        let value = match (&self.value, value) {
            (ParameterValue::Double(_), ParameterValue::Integer(i)) => {
                ParameterValue::Double(i as f64)
            }
            (_, v) => v,
        };
        self.validate(&value)?;
        self.value = value;
        Ok(())
    }
}

/// The parameter list of a node's `--help` (clap sees no ROS parameters): each name, then its
/// description wrapped beside it, so the help says what the reference pages say and cannot
/// drift from what the node declares.
pub fn help_list(specs: &[ParamSpec]) -> String {
    const NAME: usize = 22;
    const WIDTH: usize = 96;
    let mut out = String::new();
    for spec in specs {
        let mut line = format!("  {:<w$}", spec.name, w = NAME - 2);
        if spec.name.len() > NAME - 3 {
            line = format!("  {}  ", spec.name);
        }
        let mut width = line.len();
        for word in spec.description.split_whitespace() {
            if width + word.len() + 1 > WIDTH && width > NAME {
                out.push_str(line.trim_end());
                out.push('\n');
                line = " ".repeat(NAME);
                width = NAME;
            }
            if width > NAME && !line.ends_with(' ') {
                line.push(' ');
                width += 1;
            }
            line.push_str(word);
            width += word.len();
        }
        if spec.settable != Settable::Live {
            let note = format!("[{}]", spec.settable.describe());
            if width + note.len() + 1 > WIDTH {
                out.push_str(line.trim_end());
                out.push('\n');
                line = " ".repeat(NAME - 1);
            }
            line.push(' ');
            line.push_str(&note);
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

/// The type word of a value, as `ros2 param describe` prints it.
pub fn type_name(value: &ParameterValue) -> &'static str {
    match value {
        ParameterValue::NotSet => "not set",
        ParameterValue::Boolean(_) => "bool",
        ParameterValue::Integer(_) => "integer",
        ParameterValue::Double(_) => "double",
        ParameterValue::String(_) => "string",
        ParameterValue::ByteArray(_) => "byte array",
        ParameterValue::BooleanArray(_) => "bool array",
        ParameterValue::IntegerArray(_) => "integer array",
        ParameterValue::DoubleArray(_) => "double array",
        ParameterValue::StringArray(_) => "string array",
    }
}

/// A node's parameters as one typed value, updated from declared values and changes.
pub trait TypedParams: Default {
    /// Applies the value of parameter `name`.
    ///
    /// # Errors
    /// A value of the wrong type or outside the parameter's range, or a name that is not one
    /// of the node's parameters; `self` is then unchanged.
    fn set(&mut self, name: &str, value: &ParameterValue) -> Result<(), String>;

    /// The defaults with every declared (possibly overridden) value applied.
    ///
    /// # Errors
    /// [`RosError::Param`] for the first value [`TypedParams::set`] refuses.
    fn from_specs(specs: &[ParamSpec]) -> Result<Self, RosError> {
        let mut params = Self::default();
        for spec in specs {
            params
                .set(spec.name, &spec.value)
                .map_err(|e| RosError::Param(format!("{}: {e}", spec.name)))?;
        }
        Ok(params)
    }
}

fn wrong_type(expected: &str, value: &ParameterValue) -> String {
    format!("expected {expected}, got {}", type_name(value))
}

/// A bool value.
///
/// # Errors
/// Any other type.
pub fn as_bool(value: &ParameterValue) -> Result<bool, String> {
    match value {
        ParameterValue::Boolean(b) => Ok(*b),
        other => Err(wrong_type("bool", other)),
    }
}

/// A double value (an integer widens).
///
/// # Errors
/// Any other type.
pub fn as_f64(value: &ParameterValue) -> Result<f64, String> {
    match value {
        ParameterValue::Double(x) => Ok(*x),
        ParameterValue::Integer(i) => Ok(*i as f64),
        other => Err(wrong_type("double", other)),
    }
}

/// A non-negative integer value.
///
/// # Errors
/// Another type, or a negative integer.
pub fn as_u64(value: &ParameterValue) -> Result<u64, String> {
    match value {
        ParameterValue::Integer(i) => {
            u64::try_from(*i).map_err(|_| format!("must be ≥ 0, got {i}"))
        }
        other => Err(wrong_type("integer", other)),
    }
}

/// A string value.
///
/// # Errors
/// Any other type.
pub fn as_string(value: &ParameterValue) -> Result<String, String> {
    match value {
        ParameterValue::String(s) => Ok(s.clone()),
        other => Err(wrong_type("string", other)),
    }
}

/// A double-array value.
///
/// # Errors
/// Any other type.
pub fn as_f64_array(value: &ParameterValue) -> Result<Vec<f64>, String> {
    match value {
        ParameterValue::DoubleArray(v) => Ok(v.clone()),
        other => Err(wrong_type("double array", other)),
    }
}

/// A positive number of seconds that a [`Duration`] can hold.
///
/// # Errors
/// Another type, or a value that is not finite, not positive, or too large.
pub fn as_duration(value: &ParameterValue) -> Result<Duration, String> {
    let seconds = as_f64(value)?;
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!(
            "must be a finite number of seconds > 0, got {seconds}"
        ));
    }
    Duration::try_from_secs_f64(seconds).map_err(|_| format!("{seconds} s is too long"))
}

/// A check for durations in seconds (see [`as_duration`]).
///
/// # Errors
/// The reason [`as_duration`] gives.
pub fn duration_secs(value: &ParameterValue) -> Result<(), String> {
    as_duration(value).map(|_| ())
}

/// A check for non-negative finite doubles.
pub fn non_negative(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Double(x) if x.is_finite() && *x >= 0.0 => Ok(()),
        ParameterValue::Integer(i) if *i >= 0 => Ok(()),
        other => Err(format!("must be a finite value ≥ 0, got {other:?}")),
    }
}

/// A check for positive finite doubles.
pub fn positive(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Double(x) if x.is_finite() && *x > 0.0 => Ok(()),
        ParameterValue::Integer(i) if *i > 0 => Ok(()),
        other => Err(format!("must be a finite value > 0, got {other:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default, Debug, PartialEq)]
    struct Gains {
        enabled: bool,
        gain: f64,
    }

    impl TypedParams for Gains {
        fn set(&mut self, name: &str, value: &ParameterValue) -> Result<(), String> {
            match name {
                "enabled" => self.enabled = as_bool(value)?,
                "gain" => self.gain = as_f64(value)?,
                other => return Err(format!("no parameter {other}")),
            }
            Ok(())
        }
    }

    #[test]
    fn the_help_list_names_each_parameter_with_its_description_wrapped() {
        let specs = [
            ParamSpec::new("short", ParameterValue::Boolean(true)).describe("One line."),
            ParamSpec::new("a_rather_long_parameter", ParameterValue::Integer(1)).describe(
                "A description long enough to wrap: it goes on and on about what the \
                 parameter does, why and when, until it passes the width of a terminal.",
            ),
        ];
        let text = help_list(&specs);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], format!("  short{}One line.", " ".repeat(15)));
        assert!(lines[1].starts_with("  a_rather_long_parameter  A description"));
        assert!(lines.len() >= 3, "{text}");
        for line in &lines {
            assert!(line.len() <= 96, "{line}");
        }
        assert!(lines[2].starts_with(&" ".repeat(22)) && !lines[2].starts_with(&" ".repeat(23)));
        let words = |s: &str| s.split_whitespace().map(str::to_string).collect::<Vec<_>>();
        assert_eq!(
            words(&lines[1..].join(" "))[1..],
            words(specs[1].description)[..]
        );
    }

    #[test]
    fn typed_values_come_from_the_declarations() {
        let specs = [
            ParamSpec::new("enabled", ParameterValue::Boolean(true)),
            ParamSpec::new("gain", ParameterValue::Integer(2)),
        ];
        assert_eq!(
            Gains::from_specs(&specs).unwrap(),
            Gains {
                enabled: true,
                gain: 2.0
            }
        );
        let err = Gains::from_specs(&[ParamSpec::new("gain", ParameterValue::Boolean(true))])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("gain") && err.contains("expected double"),
            "{err}"
        );
        assert_eq!(as_u64(&ParameterValue::Integer(3)), Ok(3));
        assert!(as_u64(&ParameterValue::Integer(-3)).is_err());
        assert_eq!(
            as_duration(&ParameterValue::Double(0.25)),
            Ok(Duration::from_millis(250))
        );
        assert!(as_duration(&ParameterValue::Double(1e30)).is_err());
        assert!(duration_secs(&ParameterValue::Double(0.0)).is_err());
        assert_eq!(
            as_f64_array(&ParameterValue::DoubleArray(vec![1.0])),
            Ok(vec![1.0])
        );
        assert!(as_string(&ParameterValue::Boolean(true)).is_err());
    }

    #[test]
    fn types_are_fixed_and_checks_apply() {
        let mut p = ParamSpec::new("timeout", ParameterValue::Double(0.5)).with_check(positive);
        assert!(p.validate(&ParameterValue::Double(1.0)).is_ok());
        assert!(p.validate(&ParameterValue::Double(-1.0)).is_err());
        assert!(p
            .validate(&ParameterValue::Boolean(true))
            .unwrap_err()
            .contains("double"));
        p.set_override(ParameterValue::Integer(2)).unwrap();
        assert!(matches!(p.value, ParameterValue::Double(x) if x == 2.0));
        assert!(p.set_override(ParameterValue::String("x".into())).is_err());
    }
}
