//! `run-file.md`: every key of a run file (`egtqc train --config FILE`), with its type and
//! default, from the run-file types themselves.
//!
//! The values come from serde: the defaults are what `RunConfig::parse` fills in for a file
//! with only the required keys (found by asking the parser: it names each missing one), or
//! for an optional table given empty; the types from a run file with every optional part set
//! ([`every_part`]). The descriptions are the fields' doc comments, read from the source of
//! each table's struct ([`TABLES`]); a field of those structs that the example leaves out
//! fails the page, so a new optional key cannot go missing from it.

use egtqc_core::discount::DiscountConfig;
use egtqc_core::her::HerConfig;
use egtqc_core::normalize::NormalizeConfig;
use egtqc_core::replay::RecentMix;
use egtqc_core::run_config::{Init, RunConfig, ShippedRunFile};
use toml::Value;

use super::markdown::{cell, code, generated_note, table};

/// One table of the run file and the Rust item whose fields it holds.
struct TableSpec {
    /// Its dotted path.
    path: &'static str,
    /// Its heading (and what selects it, for a variant).
    title: &'static str,
    /// The source file of `item`, relative to the workspace root.
    file: &'static str,
    /// The struct (or struct-like enum variant) whose fields are the table's keys.
    item: &'static str,
    /// Keys that select it (`mode = "fixed"`), written before the rest.
    preset: &'static str,
}

/// Every table, in the order of the page.
const TABLES: [TableSpec; 8] = [
    TableSpec {
        path: "train",
        title: "`[train]`",
        file: "egtqc_core/src/run_config.rs",
        item: "TrainConfig",
        preset: "",
    },
    TableSpec {
        path: "train.her",
        title: "`[train.her]`",
        file: "egtqc_core/src/her.rs",
        item: "HerConfig",
        preset: "",
    },
    TableSpec {
        path: "train.init",
        title: "`[train.init]`",
        file: "egtqc_core/src/run_config.rs",
        item: "Init",
        preset: "",
    },
    TableSpec {
        path: "train.recent_mix",
        title: "`[train.recent_mix]`",
        file: "egtqc_core/src/replay.rs",
        item: "RecentMix",
        preset: "",
    },
    TableSpec {
        path: "train.normalize",
        title: "`[train.normalize]`",
        file: "egtqc_core/src/normalize.rs",
        item: "NormalizeConfig",
        preset: "",
    },
    TableSpec {
        path: "learner",
        title: "`[learner]`",
        file: "egtqc_core/src/config.rs",
        item: "LearnerConfig",
        preset: "",
    },
    TableSpec {
        path: "learner.discount",
        title: "`[learner.discount]` with `mode = \"entropy-guided\"` (EG-TQC, the default)",
        file: "egtqc_core/src/discount.rs",
        item: "EntropyGuidedConfig",
        preset: "mode = \"entropy-guided\"",
    },
    TableSpec {
        path: "learner.discount",
        title: "`[learner.discount]` with `mode = \"fixed\"` (TQC)",
        file: "egtqc_core/src/discount.rs",
        item: "Fixed",
        preset: "mode = \"fixed\"",
    },
];

/// The page.
pub fn render() -> String {
    let mut out = String::from("# Run files\n\n");
    out.push_str(&generated_note());
    out.push_str(
        "A run file is TOML with a `[train]` and a `[learner]` table (`egtqc train --config \
         FILE`; the shipped ones are `egtqc_core/configs/{pendulum,dmc,fetch}.toml`). Unknown \
         keys are errors that name the key. A default of — means the key is left out (and \
         off); *required* keys have none. Every key can be set for all runs of a sweep in a \
         grid's `[sweep.set]` (or per variant in `[sweep.variant.set]`), as a dotted key, \
         except the ones whose *sweep* column says what to use instead.\n\n",
    );
    let (base, required) = minimal_config();
    let examples = [
        every_part(DiscountConfig::Fixed { gamma: 0.99 }),
        every_part_eg(),
    ];
    for spec in &TABLES {
        let example = if spec.item == "Fixed" {
            &examples[0]
        } else {
            &examples[1]
        };
        out.push_str(&table_section(spec, &base, &required, example));
    }
    out
}

/// The table of `spec`: one row per field of its item.
fn table_section(spec: &TableSpec, base: &Value, required: &[String], example: &Value) -> String {
    let source = std::fs::read_to_string(workspace_file(spec.file))
        .unwrap_or_else(|e| panic!("reading {}: {e}", spec.file));
    let fields = item_fields(&source, spec.item);
    assert!(
        !fields.is_empty(),
        "no fields of {} in {}",
        spec.item,
        spec.file
    );
    let in_base = lookup(base, spec.path).is_some();
    let (defaults, required_here) = if in_base && spec.preset.is_empty() {
        (base.clone(), required.to_vec())
    } else {
        defaults_when_present(spec, example)
    };
    let mut rows = Vec::new();
    if !spec.preset.is_empty() {
        rows.push(vec![
            format!("`{}.mode`", spec.path),
            "string".into(),
            code(spec.preset.split_once("= ").map_or("", |(_, v)| v)),
            "✓".into(),
            "Which discount: `entropy-guided` or `fixed`.".into(),
        ]);
    }
    for field in &fields {
        let key = format!("{}.{}", spec.path, field.name);
        let value = lookup(example, &key).unwrap_or_else(|| {
            panic!(
                "{key} ({}) is not in the example run file: set it in every_part()",
                field.ty
            )
        });
        let default = if required_here.contains(&key) {
            // A placeholder stands in the parsed value: show what a file without the table
            // gets, where the table has a default as a whole.
            match lookup(base, &key) {
                Some(v) if !required.contains(&key) => {
                    format!("*required* (table left out: {})", code(&inline(v)))
                }
                _ => "*required*".to_string(),
            }
        } else {
            match lookup(&defaults, &key) {
                Some(Value::Table(_)) => "see below".to_string(),
                Some(v) => code(&inline(v)),
                None => "—".to_string(),
            }
        };
        rows.push(vec![
            format!("`{key}`"),
            type_word(value),
            default,
            sweepable(&key),
            cell(&field.doc),
        ]);
    }
    format!(
        "## {}\n\n{}\n",
        spec.title,
        table(&["key", "type", "default", "sweep", "description"], &rows)
    )
}

/// A path of the workspace.
fn workspace_file(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

/// `✓`, or what a sweep grid uses instead for the keys it owns.
fn sweepable(key: &str) -> String {
    match crate::sweep::grid::OWNED_KEYS
        .iter()
        .find(|(k, _)| *k == key)
    {
        Some((_, instead)) => format!("no: {}", cell(instead)),
        None => "✓".to_string(),
    }
}

/// The configuration of a run file with only the required keys, and those keys: the parser
/// names each missing key in turn; the shipped Pendulum file gives its value.
fn minimal_config() -> (Value, Vec<String>) {
    let example = every_part_eg();
    fill_required("train", &example, vec!["[train]".into()], |lines| {
        format!("{}\n", lines.join("\n"))
    })
}

/// The defaults of `spec`'s table when it is given with only its required keys, and those.
fn defaults_when_present(spec: &TableSpec, example: &Value) -> (Value, Vec<String>) {
    let (base, _) = minimal_config();
    let base_text = toml::to_string(&base).expect("a run file serializes");
    let mut lines = vec![format!("[{}]", spec.path)];
    if !spec.preset.is_empty() {
        lines.push(spec.preset.to_string());
    }
    let others = strip_table(&base_text, spec.path);
    fill_required(spec.path, example, lines, |lines| {
        format!("{others}\n{}\n", lines.join("\n"))
    })
}

/// Parses the run file `text_of(lines)` writes, adding to `lines` each key of `table` the
/// parser names as missing (its value from `example`) until it parses; the configuration and
/// the keys added.
fn fill_required(
    table: &str,
    example: &Value,
    mut lines: Vec<String>,
    text_of: impl Fn(&[String]) -> String,
) -> (Value, Vec<String>) {
    let mut required = Vec::new();
    for _ in 0..16 {
        match RunConfig::parse(&text_of(&lines), "example.toml") {
            Ok(cfg) => {
                return (
                    Value::try_from(&cfg).expect("a run file serializes"),
                    required,
                )
            }
            Err(e) => {
                let field = missing_field(&e);
                let key = format!("{table}.{field}");
                let value = lookup(example, &key).unwrap_or_else(|| panic!("{key}: {e:#}"));
                lines.push(format!("{field} = {}", inline(value)));
                required.push(key);
            }
        }
    }
    panic!("more than 16 required keys in [{table}]?");
}

/// `text` without the TOML table `[path]` (and its keys), so that it can be written anew.
fn strip_table(text: &str, path: &str) -> String {
    let header = format!("[{path}]");
    let mut out = Vec::new();
    let mut skipping = false;
    for line in text.lines() {
        if line.starts_with('[') {
            skipping = line.trim() == header;
        }
        if !skipping {
            out.push(line);
        }
    }
    out.join("\n")
}

/// The key a parse error says is missing (serde's "missing field `x`").
fn missing_field(e: &egtqc_core::run_config::RunConfigError) -> String {
    let text = chain(e);
    let start = text
        .find("missing field `")
        .unwrap_or_else(|| panic!("not a missing key: {text}"))
        + "missing field `".len();
    text[start..]
        .split('`')
        .next()
        .unwrap_or_default()
        .to_string()
}

/// An error's message and its causes, one string.
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

/// A run file with every optional part set, with `discount`.
fn every_part(discount: DiscountConfig) -> Value {
    let mut cfg = ShippedRunFile::by_name("pendulum")
        .expect("pendulum is shipped")
        .config_for("pendulum")
        .expect("the shipped file parses");
    cfg.train.her = Some(HerConfig::default());
    cfg.train.dynamics = "mass=2".parse().expect("a valid shift");
    cfg.train.init = Some(Init {
        checkpoint: "runs/pendulum/checkpoint".into(),
        replay: false,
    });
    cfg.train.recent_mix = Some(RecentMix {
        fraction: 0.5,
        window: 20_000,
    });
    cfg.train.normalize = Some(NormalizeConfig::default());
    cfg.train.action_history = 2;
    cfg.train.time_feature = true;
    cfg.train.action_repeat = 2;
    cfg.learner.target_entropy = Some(-1.0);
    cfg.learner.discount = discount;
    Value::try_from(&cfg).expect("a run file serializes")
}

/// [`every_part`] with the entropy-guided discount, its initial γ_H set.
fn every_part_eg() -> Value {
    let mut eg = egtqc_core::discount::EntropyGuidedConfig::dmc();
    eg.initial = Some(0.98);
    every_part(DiscountConfig::EntropyGuided(eg))
}

/// The value at a dotted path.
fn lookup<'a>(value: &'a Value, path: &str) -> Option<&'a Value> {
    path.split('.').try_fold(value, |v, k| v.get(k))
}

/// A value as TOML reads it inline; a float with its shortest text (an `f32` setting as the
/// `f32` it is, not the `f64` serde widened it to).
fn inline(value: &Value) -> String {
    match value {
        Value::String(s) => format!("{s:?}"),
        Value::Float(x) if f64::from(*x as f32) == *x => format!("{:?}", *x as f32),
        Value::Float(x) => format!("{x:?}"),
        Value::Array(items) => format!(
            "[{}]",
            items.iter().map(inline).collect::<Vec<_>>().join(", ")
        ),
        other => other.to_string(),
    }
}

/// `integer`, `float`, `array of integers`, `table`, …
fn type_word(value: &Value) -> String {
    match value {
        Value::Array(items) => match items.first() {
            Some(first) => format!("array of {}s", type_word(first)),
            None => "array".into(),
        },
        other => other.type_str().replace("datetime", "date-time"),
    }
}

/// A field of a struct (or struct-like enum variant) in the source, with its doc comment.
struct Field {
    name: String,
    ty: String,
    doc: String,
}

/// The fields of `item` in `source`: the lines between `pub struct ITEM {` (or the variant
/// `ITEM {`) and its closing brace, `///` lines gathered into the next field's doc.
fn item_fields(source: &str, item: &str) -> Vec<Field> {
    let opener = |line: &str| {
        let t = line.trim();
        t == format!("pub struct {item} {{") || t == format!("{item} {{")
    };
    let mut lines = source.lines().skip_while(|l| !opener(l)).skip(1);
    let mut fields = Vec::new();
    let mut doc = Vec::new();
    for line in lines.by_ref() {
        let t = line.trim();
        if t.starts_with('}') {
            break;
        }
        if let Some(d) = t.strip_prefix("///") {
            doc.push(d.trim().to_string());
        } else if t.starts_with("#[") || t.is_empty() || t.starts_with("//") {
            continue;
        } else if let Some((name, ty)) = t.trim_start_matches("pub ").split_once(':') {
            fields.push(Field {
                name: name.trim().to_string(),
                ty: ty.trim().trim_end_matches(',').to_string(),
                doc: plain_doc(&std::mem::take(&mut doc).join(" ")),
            });
        }
    }
    fields
}

/// A doc comment as page text: rustdoc's links (`` [`a::b`] ``) reduced to their code.
fn plain_doc(doc: &str) -> String {
    doc.replace("[`", "`").replace("`]", "`")
}
