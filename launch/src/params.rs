//! ROS 2 parameter values: typed the way `rcl_yaml_param_parser` types them, and written back
//! as text that types the same way on the other side of a `-p name:=value`.

use std::fmt;

use crate::yaml::{self, Kind, Node};

/// A parameter value with a ROS 2 parameter type.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `PARAMETER_BOOL`: YAML 1.1 words such as `true`, `yes`, `off`.
    Bool(bool),
    /// `PARAMETER_INTEGER`: a plain decimal or `0x` hexadecimal integer.
    Integer(i64),
    /// `PARAMETER_DOUBLE`: a plain number with a point or exponent, or `.inf`/`.nan`.
    Double(f64),
    /// `PARAMETER_STRING`: quoted text, or plain text that is no other type.
    String(String),
    /// `PARAMETER_BOOL_ARRAY`.
    BoolArray(Vec<bool>),
    /// `PARAMETER_INTEGER_ARRAY`.
    IntegerArray(Vec<i64>),
    /// `PARAMETER_DOUBLE_ARRAY`; a list of integers and doubles is read as this.
    DoubleArray(Vec<f64>),
    /// `PARAMETER_STRING_ARRAY`.
    StringArray(Vec<String>),
}

/// Why a value has no ROS parameter type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ValueError {
    /// The `-p` value text is not YAML; holds the parser's message.
    #[error("not valid YAML: {0}")]
    Syntax(String),
    /// A list mixes types that do not widen into one (integers with doubles do).
    #[error("a list must hold values of one type (bool, integer, double or string)")]
    MixedArray,
    /// `[]`: ROS cannot tell which array type it is.
    #[error("an empty list has no parameter type")]
    EmptyArray,
    /// The value is a mapping, or a list holding lists or mappings.
    #[error("nested lists and mappings are not parameter values")]
    Nested,
}

impl ParamValue {
    /// Types a `-p name:=VALUE` text: it is read as YAML, as rcl does.
    pub fn parse(text: &str) -> Result<Self, ValueError> {
        match yaml::parse(text).map_err(|e| ValueError::Syntax(e.message))? {
            None => Ok(ParamValue::String(String::new())),
            Some(node) => Self::from_node(&node),
        }
    }

    /// Types a YAML node (a params-file entry or a launch file `param:` value).
    pub fn from_node(node: &Node) -> Result<Self, ValueError> {
        match &node.kind {
            Kind::Scalar { text, plain } => Ok(scalar(text, *plain)),
            Kind::Map(_) => Err(ValueError::Nested),
            Kind::Seq(items) => {
                let values = items
                    .iter()
                    .map(|item| match &item.kind {
                        Kind::Scalar { text, plain } => Ok(scalar(text, *plain)),
                        _ => Err(ValueError::Nested),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                array(values)
            }
        }
    }

    /// The ROS type name, as `ros2 param describe` prints it.
    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Integer(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::String(_) => "string",
            ParamValue::BoolArray(_) => "bool array",
            ParamValue::IntegerArray(_) => "integer array",
            ParamValue::DoubleArray(_) => "double array",
            ParamValue::StringArray(_) => "string array",
        }
    }

    /// The value of a [`ParamValue::Bool`]; `None` for every other type.
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            ParamValue::Bool(b) => Some(*b),
            _ => None,
        }
    }

    /// The value of a [`ParamValue::Integer`]; `None` for every other type, doubles included.
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            ParamValue::Integer(i) => Some(*i),
            _ => None,
        }
    }

    /// Integers widen to doubles, as rclcpp/rclpy allow when a double is declared.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            ParamValue::Double(d) => Some(*d),
            ParamValue::Integer(i) => Some(*i as f64),
            _ => None,
        }
    }

    /// The text of a [`ParamValue::String`]; `None` for every other type.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            ParamValue::String(s) => Some(s),
            _ => None,
        }
    }
}

/// Renders as a `-p` value that [`ParamValue::parse`] (and rcl) types back to the same value:
/// `true`, `3`, `0.5`, `[1.0, 2.0]`; strings as they are unless they would read as another
/// type or as YAML syntax, then single-quoted.
impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(d) => f.write_str(&double_text(*d)),
            ParamValue::String(s) => f.write_str(&string_text(s, false)),
            ParamValue::BoolArray(v) => list(f, v.iter().map(|b| b.to_string())),
            ParamValue::IntegerArray(v) => list(f, v.iter().map(|i| i.to_string())),
            ParamValue::DoubleArray(v) => list(f, v.iter().map(|d| double_text(*d))),
            ParamValue::StringArray(v) => list(f, v.iter().map(|s| string_text(s, true))),
        }
    }
}

fn list(f: &mut fmt::Formatter<'_>, items: impl Iterator<Item = String>) -> fmt::Result {
    let items: Vec<String> = items.collect();
    write!(f, "[{}]", items.join(", "))
}

/// Doubles keep a decimal point (or exponent) so they are not read back as integers.
fn double_text(d: f64) -> String {
    if d.is_nan() {
        ".nan".into()
    } else if d.is_infinite() {
        if d > 0.0 { ".inf" } else { "-.inf" }.into()
    } else {
        // `{:?}` is the shortest round-tripping form and always has `.` or `e`.
        format!("{d:?}")
    }
}

fn string_text(s: &str, in_list: bool) -> String {
    let retyped = !matches!(scalar(s, true), ParamValue::String(_));
    let special = s.is_empty()
        || s.starts_with(|c: char| c.is_whitespace() || "[]{}'\"&*!|>%@`#,".contains(c))
        || ["- ", "? ", ": "].iter().any(|p| s.starts_with(p))
        || s == "-"
        || s == "?"
        || s.ends_with(char::is_whitespace)
        || s.ends_with(':')
        || s.contains(": ")
        || s.contains(" #")
        || (in_list && s.contains([',', '[', ']', '{', '}']));
    if retyped || special {
        format!("'{}'", s.replace('\'', "''"))
    } else {
        s.to_string()
    }
}

/// rcl's typing of a scalar: quoted text is a string; plain text is tried as bool
/// (YAML 1.1 words), integer, double, then string.
fn scalar(text: &str, plain: bool) -> ParamValue {
    if !plain {
        return ParamValue::String(text.to_string());
    }
    const TRUE: [&str; 11] = [
        "Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON",
    ];
    const FALSE: [&str; 11] = [
        "N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF",
    ];
    if TRUE.contains(&text) {
        return ParamValue::Bool(true);
    }
    if FALSE.contains(&text) {
        return ParamValue::Bool(false);
    }
    if let Some(i) = integer(text) {
        return ParamValue::Integer(i);
    }
    if let Some(d) = double(text) {
        return ParamValue::Double(d);
    }
    ParamValue::String(text.to_string())
}

fn integer(text: &str) -> Option<i64> {
    let (negative, digits) = match text.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, text.strip_prefix('+').unwrap_or(text)),
    };
    let magnitude = if let Some(hex) = digits
        .strip_prefix("0x")
        .or_else(|| digits.strip_prefix("0X"))
    {
        i64::from_str_radix(hex, 16).ok()?
    } else if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
        digits.parse::<i64>().ok()?
    } else {
        return None;
    };
    Some(if negative { -magnitude } else { magnitude })
}

fn double(text: &str) -> Option<f64> {
    match text {
        ".inf" | ".Inf" | ".INF" | "+.inf" => return Some(f64::INFINITY),
        "-.inf" | "-.Inf" | "-.INF" => return Some(f64::NEG_INFINITY),
        ".nan" | ".NaN" | ".NAN" => return Some(f64::NAN),
        _ => {}
    }
    // Rust also accepts words such as "infinity"; rcl's strtod does too, so that is kept.
    if text.is_empty() || !text.bytes().any(|b| b.is_ascii_digit()) && !is_inf_nan_word(text) {
        return None;
    }
    text.parse::<f64>().ok()
}

fn is_inf_nan_word(text: &str) -> bool {
    let t = text.trim_start_matches(['+', '-']).to_ascii_lowercase();
    t == "inf" || t == "infinity" || t == "nan"
}

fn array(values: Vec<ParamValue>) -> Result<ParamValue, ValueError> {
    let Some(first) = values.first() else {
        return Err(ValueError::EmptyArray);
    };
    macro_rules! collect {
        ($variant:ident, $array:ident) => {
            values
                .iter()
                .map(|v| match v {
                    ParamValue::$variant(x) => Ok(x.clone()),
                    _ => Err(ValueError::MixedArray),
                })
                .collect::<Result<Vec<_>, _>>()
                .map(ParamValue::$array)
        };
    }
    match first {
        ParamValue::Bool(_) => collect!(Bool, BoolArray),
        ParamValue::Integer(_) => collect!(Integer, IntegerArray),
        ParamValue::Double(_) => collect!(Double, DoubleArray),
        ParamValue::String(_) => collect!(String, StringArray),
        _ => Err(ValueError::Nested),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ParamValue::*;

    #[test]
    fn types_follow_rcl() {
        assert_eq!(ParamValue::parse("true").unwrap(), Bool(true));
        assert_eq!(ParamValue::parse("False").unwrap(), Bool(false));
        assert_eq!(ParamValue::parse("yes").unwrap(), Bool(true));
        assert_eq!(ParamValue::parse("3").unwrap(), Integer(3));
        assert_eq!(ParamValue::parse("-42").unwrap(), Integer(-42));
        assert_eq!(ParamValue::parse("0x10").unwrap(), Integer(16));
        assert_eq!(ParamValue::parse("0.5").unwrap(), Double(0.5));
        assert_eq!(ParamValue::parse("1e3").unwrap(), Double(1000.0));
        assert_eq!(ParamValue::parse("'3'").unwrap(), String("3".into()));
        assert_eq!(
            ParamValue::parse("fetch:reach").unwrap(),
            String("fetch:reach".into())
        );
        assert_eq!(
            ParamValue::parse("[1.0, 2.5]").unwrap(),
            DoubleArray(vec![1.0, 2.5])
        );
        assert_eq!(
            ParamValue::parse("[1, 2]").unwrap(),
            IntegerArray(vec![1, 2])
        );
        assert_eq!(
            ParamValue::parse("[a, 'b c']").unwrap(),
            StringArray(vec!["a".into(), "b c".into()])
        );
        assert_eq!(
            ParamValue::parse("[1, 2.0]").unwrap_err(),
            ValueError::MixedArray
        );
        assert_eq!(ParamValue::parse("[]").unwrap_err(), ValueError::EmptyArray);
        assert_eq!(ParamValue::parse("").unwrap(), String("".into()));
    }

    #[test]
    fn rendering_round_trips() {
        let values = [
            Bool(true),
            Integer(3),
            Double(0.5),
            Double(1.0),
            Double(1e300),
            Double(f64::INFINITY),
            String("fetch:reach".into()),
            String("3".into()),
            String("true".into()),
            String("".into()),
            String("it's".into()),
            String("/tmp/run 1".into()),
            DoubleArray(vec![1.0, 2.0]),
            IntegerArray(vec![1, -2]),
            BoolArray(vec![true, false]),
            StringArray(vec!["a,b".into(), "1".into(), "c".into()]),
        ];
        for v in values {
            let text = v.to_string();
            assert_eq!(ParamValue::parse(&text).unwrap(), v, "rendered as {text}");
        }
        assert_eq!(Double(1.0).to_string(), "1.0");
        assert_eq!(DoubleArray(vec![1.0, 2.0]).to_string(), "[1.0, 2.0]");
        assert_eq!(String("fetch:reach".into()).to_string(), "fetch:reach");
        assert_eq!(String("3".into()).to_string(), "'3'");
    }
}
