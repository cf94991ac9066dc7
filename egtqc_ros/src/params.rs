//! Declared parameters: their type is fixed by the default (as `ros2 param set` with the
//! wrong type is refused by rclcpp too), and each may carry a range check.

use ros2_client::{Node, ParameterValue};

/// A value check beyond the type: `Err` carries the reason the caller sees.
pub type Check = fn(&ParameterValue) -> Result<(), String>;

/// One declared parameter.
#[derive(Clone, Debug)]
pub struct ParamSpec {
    pub name: &'static str,
    /// The current value; its variant is the parameter's type.
    pub value: ParameterValue,
    /// What values are acceptable beyond the type (`None`: any).
    pub check: Option<Check>,
}

impl ParamSpec {
    pub fn new(name: &'static str, value: ParameterValue) -> Self {
        Self {
            name,
            value,
            check: None,
        }
    }

    pub fn with_check(mut self, check: Check) -> Self {
        self.check = Some(check);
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

/// Current value of a bool parameter (`default` if it vanished).
pub fn get_bool(node: &Node, name: &str, default: bool) -> bool {
    match node.get_parameter(name) {
        Some(ParameterValue::Boolean(b)) => b,
        _ => default,
    }
}

/// Current value of a double parameter (integers widen).
pub fn get_f64(node: &Node, name: &str, default: f64) -> f64 {
    match node.get_parameter(name) {
        Some(ParameterValue::Double(x)) => x,
        Some(ParameterValue::Integer(i)) => i as f64,
        _ => default,
    }
}

/// Current value of an integer parameter.
pub fn get_i64(node: &Node, name: &str, default: i64) -> i64 {
    match node.get_parameter(name) {
        Some(ParameterValue::Integer(i)) => i,
        _ => default,
    }
}

/// Current value of a string parameter.
pub fn get_string(node: &Node, name: &str, default: &str) -> String {
    match node.get_parameter(name) {
        Some(ParameterValue::String(s)) => s,
        _ => default.to_string(),
    }
}

/// Current value of a double-array parameter.
pub fn get_f64_array(node: &Node, name: &str) -> Vec<f64> {
    match node.get_parameter(name) {
        Some(ParameterValue::DoubleArray(v)) => v,
        _ => Vec::new(),
    }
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
