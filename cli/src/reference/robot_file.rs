//! `robot-file.md`: the robot file's term types and output kinds with the keys each reads,
//! found by asking the parser itself (`egtqc_robot::RobotFile::from_params`).
//!
//! A robot file with one table of a given `type` and an extra probe key fails on the probe,
//! and that error lists every key the table was asked for ("this table reads …"); a key the
//! parser requires fails first, naming it with a hint (or the type it must have), and gets a
//! placeholder until the file parses. So the page lists exactly what the parser reads, and
//! the module documentation of `robot/src/file.rs` is its introduction.

use std::collections::BTreeMap;

use egtqc_launch::ParamValue;
use egtqc_robot::file::SourceKind;
use egtqc_robot::{RobotError, RobotFile};

use super::markdown::{cell, generated_note, table};

/// The key no table reads.
const PROBE: &str = "zz_probe";

/// What the parser asks of one table.
struct TableKeys {
    /// Every key it reads, in the parser's (sorted) order.
    keys: Vec<String>,
    /// The keys it requires, with what the parser says they are.
    required: BTreeMap<String, String>,
}

/// The page.
pub fn render() -> String {
    let mut out = String::from("# Robot files\n\n");
    out.push_str(&generated_note());
    out.push_str(&module_doc());
    out.push_str("\n## Top-level keys\n\n");
    let mut top = probe(&base_file(), "robot");
    top.required.extend(missing_from_empty());
    out.push_str(&keys_table(&top));
    out.push_str("\n## `intervention`\n\n");
    out.push_str(
        "A gamepad (`sensor_msgs/Joy`) that takes over the commands; the table counts as \
         given when any of its keys is.\n\n",
    );
    let mut gamepad = base_file();
    // One key that makes the table present (the parser reads it only then).
    gamepad.insert(
        "robot.intervention.topic".into(),
        ParamValue::String("/joy".into()),
    );
    out.push_str(&keys_table(&probe(&gamepad, "robot.intervention")));
    out.push_str("\n## `reset`\n\n");
    out.push_str(
        "A robot that holds at an episode's end until this `std_srvs/Trigger` service resets \
         it: the node then ends the episodes (no command for an episode's last observation, \
         the reset, the next episode from the first `/joint_states` after the answer) and \
         resets the robot once at the start. The table counts as given when any of its keys \
         is; `egtqc robot-config --reset-service NAME` writes it.\n\n",
    );
    let mut reset = base_file();
    reset.insert(
        "robot.reset.timeout".into(),
        ParamValue::Double(egtqc_robot::file::DEFAULT_RESET_TIMEOUT),
    );
    out.push_str(&keys_table(&probe(&reset, "robot.reset")));
    out.push_str("\n## Term types\n\n");
    out.push_str(
        "Each term of `observation`, `achieved_goal`, `desired_goal`, `reward` and \
         `terminated` is a table with a `type`:\n\n",
    );
    for kind in SourceKind::NAMES {
        out.push_str(&format!("### `{kind}`\n\n"));
        let file = with_table("observation", "t", kind);
        out.push_str(&keys_table(&probe(&file, "robot.t")));
        out.push('\n');
    }
    out.push_str("## Output types\n\nEach of `outputs` is a table with a `type`:\n\n");
    for kind in output_types() {
        out.push_str(&format!("### `{kind}`\n\n"));
        let file = with_table("outputs", "o", &kind);
        out.push_str(&keys_table(&probe(&file, "robot.o")));
        out.push('\n');
    }
    out
}

/// The `//!` documentation of `robot/src/file.rs`, as markdown.
fn module_doc() -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot/src/file.rs");
    let source = std::fs::read_to_string(&path).expect("robot/src/file.rs is readable");
    let mut text = String::new();
    for line in source.lines().take_while(|l| l.starts_with("//!")) {
        let line = line.trim_start_matches("//!");
        text.push_str(line.strip_prefix(' ').unwrap_or(line));
        text.push('\n');
    }
    text.replace("[`", "`").replace("`]", "`")
}

/// [`base_file`] with, in `part`, the table `name` of type `kind`.
fn with_table(part: &str, name: &str, kind: &str) -> BTreeMap<String, ParamValue> {
    let mut file = base_file();
    let list = if part == "observation" {
        vec!["h".to_string(), name.to_string()]
    } else {
        file.insert(
            format!("robot.{part}"),
            ParamValue::StringArray(vec![name.into()]),
        );
        vec!["h".to_string()]
    };
    file.insert("robot.observation".into(), ParamValue::StringArray(list));
    file.insert(
        format!("robot.{name}.type"),
        ParamValue::String(kind.into()),
    );
    file
}

/// A valid robot file: a one-term observation (the last action).
fn base_file() -> BTreeMap<String, ParamValue> {
    let mut file = BTreeMap::new();
    file.insert(
        "robot.observation".into(),
        ParamValue::StringArray(vec!["h".into()]),
    );
    file.insert(
        "robot.h.type".into(),
        ParamValue::String("action_history".into()),
    );
    file.insert("robot.h.length".into(), ParamValue::Integer(1));
    file
}

/// The top-level keys an empty robot file misses, with the parser's hint.
fn missing_from_empty() -> Vec<(String, String)> {
    let probe = BTreeMap::from([(format!("robot.{PROBE}"), ParamValue::Double(0.0))]);
    match RobotFile::from_params(&probe) {
        Err(RobotError::Missing { key, hint }) => {
            vec![(last(&key), hint.trim_start_matches([':', ' ']).to_string())]
        }
        other => panic!("an empty robot file must miss a key: {other:?}"),
    }
}

/// The output types, as the parser lists them when it meets an unknown one.
fn output_types() -> Vec<String> {
    let file = with_table("outputs", "o", PROBE);
    match RobotFile::from_params(&file) {
        Err(RobotError::Invalid { message, .. }) => message
            .rsplit_once("; ")
            .map(|(_, list)| list)
            .unwrap_or_default()
            .split([',', ' '])
            .filter(|w| !w.is_empty() && *w != "or")
            .map(str::to_string)
            .collect(),
        other => panic!("an unknown output type must be refused with the list: {other:?}"),
    }
}

/// The keys of table `table` of `file` (`robot` for the top level), by parsing with a probe
/// key in it; required keys get placeholders until the file parses.
fn probe(file: &BTreeMap<String, ParamValue>, table: &str) -> TableKeys {
    let mut file = file.clone();
    let probe_key = format!("{table}.{PROBE}");
    file.insert(probe_key.clone(), ParamValue::Double(0.0));
    let mut required = BTreeMap::new();
    for _ in 0..16 {
        match RobotFile::from_params(&file) {
            Err(RobotError::UnknownKey { key, hint }) if key == probe_key => {
                let keys = hint
                    .split_once("this table reads ")
                    .map(|(_, list)| list.trim_end_matches(')'))
                    .unwrap_or_default()
                    .split(", ")
                    .filter(|k| !k.is_empty() && *k != PROBE)
                    .map(str::to_string)
                    .collect::<Vec<_>>();
                assert!(!keys.is_empty(), "the parser read no key of {table}");
                return TableKeys { keys, required };
            }
            Err(RobotError::Missing { key, hint }) => {
                let what = hint.trim_start_matches([':', ' ']).to_string();
                required.insert(last(&key), what);
                file.insert(key, ParamValue::String("x".into()));
            }
            Err(RobotError::WrongType { key, expected, .. }) => {
                required
                    .entry(last(&key))
                    .or_insert_with(|| expected.to_string());
                file.insert(key, placeholder(expected));
            }
            Err(RobotError::Invalid { key, .. }) if key.ends_with(".axes") => {
                file.insert(key, ParamValue::StringArray(vec!["linear.x".into()]));
            }
            // A name where the placeholder was none (a service's must start with `/`).
            Err(RobotError::Invalid { key, .. }) if required.contains_key(&last(&key)) => {
                file.insert(key, ParamValue::String("/x".into()));
            }
            other => panic!("probing {table}: unexpected {other:?}"),
        }
    }
    panic!("probing {table}: more than 16 required keys?");
}

/// A value of the type a `WrongType` error asks for.
fn placeholder(expected: &str) -> ParamValue {
    match expected {
        "an integer" => ParamValue::Integer(1),
        "a string array" => ParamValue::StringArray(vec!["x".into()]),
        "an integer array" => ParamValue::IntegerArray(vec![0]),
        "a non-empty string" => ParamValue::String("x".into()),
        _ => ParamValue::Double(1.0),
    }
}

/// `robot.t.frame` → `frame`.
fn last(key: &str) -> String {
    key.rsplit('.').next().unwrap_or(key).to_string()
}

/// One row per key: its name, and whether (and as what) it is required.
fn keys_table(keys: &TableKeys) -> String {
    let rows: Vec<Vec<String>> = keys
        .keys
        .iter()
        .map(|k| {
            let need = match keys.required.get(k) {
                None if k == "type" => "required: the type".to_string(),
                Some(what) if what.is_empty() => "required".to_string(),
                Some(what) => format!("required: {}", cell(what)),
                None => "optional".to_string(),
            };
            vec![format!("`{k}`"), need]
        })
        .collect();
    table(&["key", ""], &rows)
}
