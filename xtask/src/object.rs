//! A JSON object printed by another program (the benchmark scripts under `bench/`, `egtqc bench
//! … --json`), read with serde_json but with its keys kept in the order they were printed.
//!
//! Why not `serde_json::Value`: its objects are sorted by key, and the bench tables make a
//! column of every numeric field in the order the program printed them; the JSON files xtask
//! writes embed these objects as printed, too. serde_json's `preserve_order` feature would keep
//! the order, but features unify across the workspace and it would change the output of every
//! other crate that prints a `Value`; so the order is kept here, for the top level of these
//! objects only (nested values are plain `Value`s).
//!
//! What the programs print must be JSON: `NaN` and `Infinity` are not (Python's `json.dumps`
//! prints them unless told not to), so the scripts print `null` where they have no number and
//! pass `allow_nan=False`, and such a token here is a parse error.

use std::fmt;

use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};
use serde::ser::{Serialize, SerializeMap, Serializer};
use serde_json::Value;

/// A JSON object's fields, in document order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Object(Vec<(String, Value)>);

impl Object {
    /// Parses `text`, which must be one JSON object.
    pub fn parse(text: &str) -> Result<Object, String> {
        serde_json::from_str(text).map_err(|e| format!("invalid JSON object: {e}"))
    }

    /// The JSON object in a command's stdout: the whole output, or else the last line that
    /// is a JSON object (log lines printed before it are skipped).
    pub fn from_stdout(stdout: &str) -> Result<Object, String> {
        if let Ok(v) = Object::parse(stdout.trim()) {
            return Ok(v);
        }
        for line in stdout.lines().rev().map(str::trim) {
            if line.starts_with('{') {
                if let Ok(v) = Object::parse(line) {
                    return Ok(v);
                }
            }
        }
        let shown: String = stdout.trim().chars().take(400).collect();
        Err(format!("expected a JSON object on stdout, got: {shown:?}"))
    }

    /// Field `key` (the first, should the program have printed it twice).
    pub fn get(&self, key: &str) -> Option<&Value> {
        self.0.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// Numeric field `key`, if present and a number.
    pub fn num(&self, key: &str) -> Option<f64> {
        self.get(key).and_then(Value::as_f64)
    }

    /// Field `key` as display text: strings unquoted, other values as JSON.
    pub fn text(&self, key: &str) -> Option<String> {
        self.get(key)
            .map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_string))
    }

    /// Every field, in document order.
    pub fn fields(&self) -> &[(String, Value)] {
        &self.0
    }
}

impl<'de> Deserialize<'de> for Object {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Fields;
        impl<'de> Visitor<'de> for Fields {
            type Value = Object;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a JSON object")
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Object, A::Error> {
                let mut fields = Vec::with_capacity(map.size_hint().unwrap_or(0));
                while let Some(field) = map.next_entry::<String, Value>()? {
                    fields.push(field);
                }
                Ok(Object(fields))
            }
        }
        d.deserialize_map(Fields)
    }
}

impl Serialize for Object {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl fmt::Display for Object {
    /// Compact JSON; `{:#}` pretty-prints with two-space indentation.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text = if f.alternate() {
            serde_json::to_string_pretty(self)
        } else {
            serde_json::to_string(self)
        };
        f.write_str(&text.map_err(|_| fmt::Error)?)
    }
}

/// `value` as pretty JSON (two-space indentation) and a final newline, for the files xtask
/// writes; struct fields keep their declared order.
pub fn pretty(value: &impl Serialize) -> String {
    // Cannot fail for xtask's reports: string keys only, non-finite floats become null.
    serde_json::to_string_pretty(value).expect("a report serializes") + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_fields_in_document_order() {
        let v = Object::parse(r#" {"z": 1.5, "a": [true, null], "m": {"d": "x\"y\u00e9\n"}} "#)
            .unwrap();
        let keys: Vec<&str> = v.fields().iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, ["z", "a", "m"]);
        assert_eq!(v.num("z"), Some(1.5));
        assert_eq!(v.num("a"), None, "not a number");
        assert_eq!(v.num("missing"), None);
        assert_eq!(v.get("m").unwrap()["d"], "x\"y\u{e9}\n");
        assert_eq!(v.text("a").as_deref(), Some("[true,null]"));
        // Written back in the same order.
        assert_eq!(
            v.to_string(),
            r#"{"z":1.5,"a":[true,null],"m":{"d":"x\"yé\n"}}"#
        );
        let pretty = format!("{v:#}");
        assert!(
            pretty.starts_with("{\n  \"z\": 1.5,\n  \"a\": [\n    true,"),
            "{pretty}"
        );
        assert_eq!(Object::parse(&pretty).unwrap(), v);
    }

    #[test]
    fn python_non_finite_tokens_are_not_json() {
        // What `json.dumps` prints by default; the scripts print null instead.
        assert!(Object::parse(r#"{"a": NaN}"#).is_err());
        assert!(Object::parse(r#"{"a": Infinity}"#).is_err());
        let v = Object::parse(r#"{"steps_per_s": null}"#).unwrap();
        assert_eq!(v.num("steps_per_s"), None);
    }

    #[test]
    fn rejects_what_is_not_one_object() {
        for text in ["{", r#"{"a" 1}"#, r#"{"a": 1} x"#, "", "[1]", "3"] {
            assert!(Object::parse(text).is_err(), "{text:?}");
        }
    }

    #[test]
    fn finds_the_object_after_log_lines() {
        let out = "warming up...\nINFO done\n{\"updates_per_s\": 812.5, \"peak_rss_mb\": 95}\n";
        let v = Object::from_stdout(out).unwrap();
        assert_eq!(v.num("updates_per_s"), Some(812.5));
        let whole = "{\n  \"updates_per_s\": 1\n}\n";
        assert_eq!(
            Object::from_stdout(whole).unwrap().num("updates_per_s"),
            Some(1.0)
        );
        assert!(Object::from_stdout("no json here").is_err());
    }

    #[test]
    fn pretty_keeps_struct_order_and_writes_null_for_nan() {
        #[derive(serde::Serialize)]
        struct Report {
            zeta: f64,
            alpha: Option<f64>,
        }
        let text = pretty(&Report {
            zeta: f64::NAN,
            alpha: Some(2.5),
        });
        assert_eq!(text, "{\n  \"zeta\": null,\n  \"alpha\": 2.5\n}\n");
    }
}
