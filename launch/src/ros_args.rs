//! The part of a node's command line that ROS owns: `--ros-args ... [--]`.
//!
//! `ros2 launch`, `ros2 run` and `egtqc launch` all hand a node its name, namespace, remaps
//! and parameter overrides this way; our nodes are not rcl nodes, so they parse it here with
//! the same rules (see the ROS 2 design article "Command line arguments").

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::params::{ParamValue, ValueError};
use crate::yaml::{self, Kind, Node};

/// One `-r [node:]from:=to` rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    /// The node the rule is limited to (`-r talker:chatter:=news`), if any.
    pub node: Option<String>,
    /// The name being remapped, e.g. a topic such as `/clock`.
    pub from: String,
    /// The name it is replaced with.
    pub to: String,
}

/// One `-p [node:]name:=value` override.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    /// The node the override is limited to (`-p talker:rate:=5`), if any.
    pub node: Option<String>,
    /// The parameter's name; nested ones are `.`-separated.
    pub name: String,
    /// The value, typed from its text as rcl types it.
    pub value: ParamValue,
}

/// Where a parameter value came from, in command-line order (later wins).
#[derive(Debug, Clone, PartialEq)]
pub enum ParamSource {
    /// A `-p [node:]name:=value` flag.
    Override(ParamOverride),
    /// A `--params-file PATH` flag; the file is read when parameters are asked for.
    File(PathBuf),
}

/// Everything found in the `--ros-args` sections of a command line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RosArgs {
    /// From `-r __node:=NAME` (or `__name`).
    pub node_name: Option<String>,
    /// From `-r __ns:=/NS`.
    pub namespace: Option<String>,
    /// The other `-r` rules, in command-line order (later ones win).
    pub remaps: Vec<Remap>,
    /// `-p` overrides and `--params-file`s, in command-line order.
    pub params: Vec<ParamSource>,
    /// `--log-level LEVEL` or `--log-level logger:=LEVEL`, as given.
    pub log_levels: Vec<String>,
    /// Flags we accept and ignore (`--enable-rosout-logs`, `--disable-stdout-logs`, ...).
    pub ignored: Vec<String>,
}

/// A bad `--ros-args` section.
#[derive(Debug, thiserror::Error)]
pub enum RosArgsError {
    /// A flag such as `-r`, `-p` or `--params-file` ends the arguments without its value.
    #[error("`{flag}` needs a value")]
    MissingValue {
        /// The flag as given.
        flag: String,
    },
    /// The value of `-r` or `-p` has no `:=`, or an empty name before it.
    #[error("`{flag} {text}`: expected NAME:=VALUE")]
    NotARule {
        /// The flag as given.
        flag: String,
        /// Its value as given.
        text: String,
    },
    /// The value of a `-p` has no parameter type (bad YAML, mixed or empty list, nesting).
    #[error("`-p {name}:={text}`")]
    BadValue {
        /// The parameter's name.
        name: String,
        /// The value text after `:=`.
        text: String,
        /// Why it has no type.
        source: ValueError,
    },
    /// A flag that is neither understood nor on the list of accepted-and-ignored ones.
    #[error("unknown ROS argument `{0}`")]
    Unknown(String),
    /// A `--params-file` cannot be read.
    #[error("cannot read params file {path}")]
    ReadParamsFile {
        /// The file as given.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A `--params-file` is bad YAML or not `node: {ros__parameters: {...}}` with typable
    /// values.
    #[error("params file {path}:{line}: {message}")]
    ParamsFile {
        /// The file as given.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong there.
        message: String,
    },
}

/// Splits a command line (without the program name) into the program's own arguments and
/// the ROS arguments (the contents of every `--ros-args ... [--]` section, flags only).
pub fn split_ros_args<S: AsRef<str>>(argv: &[S]) -> (Vec<String>, Vec<String>) {
    let mut program = Vec::new();
    let mut ros = Vec::new();
    let mut in_ros = false;
    for arg in argv.iter().map(AsRef::as_ref) {
        match (in_ros, arg) {
            (_, "--ros-args") => in_ros = true,
            (true, "--") => in_ros = false,
            (true, _) => ros.push(arg.to_string()),
            (false, _) => program.push(arg.to_string()),
        }
    }
    (program, ros)
}

impl RosArgs {
    /// Parses ROS arguments as returned by [`split_ros_args`]. `--params-file` contents are
    /// read later, by [`RosArgs::parameters`], so that file order and `-p` order both hold.
    pub fn parse<S: AsRef<str>>(ros_args: &[S]) -> Result<Self, RosArgsError> {
        let mut out = RosArgs::default();
        let mut it = ros_args.iter().map(AsRef::as_ref);
        while let Some(flag) = it.next() {
            let mut value = || {
                it.next().ok_or_else(|| RosArgsError::MissingValue {
                    flag: flag.to_string(),
                })
            };
            match flag {
                "-r" | "--remap" => {
                    let text = value()?;
                    let (node, from, to) = rule(flag, text)?;
                    match (node.as_deref(), from.as_str()) {
                        (None, "__node" | "__name") => out.node_name = Some(to),
                        (None, "__ns") => out.namespace = Some(to),
                        _ => out.remaps.push(Remap { node, from, to }),
                    }
                }
                "-p" | "--param" => {
                    let text = value()?;
                    let (node, name, raw) = rule(flag, text)?;
                    let value =
                        ParamValue::parse(&raw).map_err(|source| RosArgsError::BadValue {
                            name: name.clone(),
                            text: raw.clone(),
                            source,
                        })?;
                    out.params
                        .push(ParamSource::Override(ParamOverride { node, name, value }));
                }
                "--params-file" => out.params.push(ParamSource::File(PathBuf::from(value()?))),
                "--log-level" => out.log_levels.push(value()?.to_string()),
                "--log-config-file" => out.ignored.push(format!("{flag} {}", value()?)),
                "-e" | "--enclave" => out.ignored.push(format!("{flag} {}", value()?)),
                f if f.starts_with("--enable-") || f.starts_with("--disable-") => {
                    out.ignored.push(f.to_string())
                }
                other => return Err(RosArgsError::Unknown(other.to_string())),
            }
        }
        Ok(out)
    }

    /// Parses a whole command line (without the program name): returns the program's own
    /// arguments and the ROS arguments.
    pub fn from_argv<S: AsRef<str>>(argv: &[S]) -> Result<(Vec<String>, Self), RosArgsError> {
        let (program, ros) = split_ros_args(argv);
        Ok((program, Self::parse(&ros)?))
    }

    /// The node's name: the `__node` override or the default the program chose.
    pub fn node_name_or<'a>(&'a self, default: &'a str) -> &'a str {
        self.node_name.as_deref().unwrap_or(default)
    }

    /// The node's namespace, always absolute: `/` when none is given.
    pub fn namespace(&self) -> String {
        let trimmed = self.namespace.as_deref().unwrap_or("").trim_matches('/');
        if trimmed.is_empty() {
            "/".into()
        } else {
            format!("/{trimmed}")
        }
    }

    /// The fully qualified node name, `/ns/name`.
    pub fn fully_qualified_name(&self, default_name: &str) -> String {
        let ns = self.namespace();
        let name = self.node_name_or(default_name);
        if ns == "/" {
            format!("/{name}")
        } else {
            format!("{ns}/{name}")
        }
    }

    /// The parameter values that apply to this node (named `default_name` unless renamed):
    /// params files (entries for `/**`, wildcards or this node's name) and `-p` overrides,
    /// merged in command-line order so that later ones win. Nested parameter mappings are
    /// flattened with `.`, as ROS does.
    pub fn parameters(
        &self,
        default_name: &str,
    ) -> Result<BTreeMap<String, ParamValue>, RosArgsError> {
        let fqn = self.fully_qualified_name(default_name);
        let name = self.node_name_or(default_name);
        let mut out = BTreeMap::new();
        for source in &self.params {
            match source {
                ParamSource::Override(p) => {
                    let applies = match p.node.as_deref() {
                        None => true,
                        Some(n) => n == name || n == fqn || node_pattern_matches(n, &fqn),
                    };
                    if applies {
                        out.insert(p.name.clone(), p.value.clone());
                    }
                }
                ParamSource::File(path) => {
                    for (pattern, params) in load_params_file(path)? {
                        if node_pattern_matches(&pattern, &fqn) {
                            out.extend(params);
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    /// `from` remapped for this node, or `from` itself.
    pub fn remap<'a>(&'a self, default_name: &str, from: &'a str) -> &'a str {
        let name = self.node_name_or(default_name);
        self.remaps
            .iter()
            .rev()
            .find(|r| r.from == from && r.node.as_deref().is_none_or(|n| n == name))
            .map_or(from, |r| r.to.as_str())
    }
}

/// Splits `[node:]name:=value` at the first `:=`.
fn rule(flag: &str, text: &str) -> Result<(Option<String>, String, String), RosArgsError> {
    let not_a_rule = || RosArgsError::NotARule {
        flag: flag.to_string(),
        text: text.to_string(),
    };
    let (lhs, rhs) = text.split_once(":=").ok_or_else(not_a_rule)?;
    // A node prefix is `name:` before the rule; a leading `/` belongs to a topic name and
    // `::` never separates a prefix.
    let (node, name) = match lhs.split_once(':') {
        Some((node, name)) if !node.is_empty() && !name.is_empty() && !name.starts_with(':') => {
            (Some(node.to_string()), name.to_string())
        }
        _ => (None, lhs.to_string()),
    };
    if name.is_empty() {
        return Err(not_a_rule());
    }
    Ok((node, name, rhs.to_string()))
}

/// Does a params-file node key (`/**`, `talker`, `/ns/*`, `/**/talker`) match `/ns/name`?
/// Keys without a leading `/` are taken from the root, as rcl does.
pub fn node_pattern_matches(pattern: &str, fqn: &str) -> bool {
    let pattern = pattern.trim_start_matches('/');
    let pat: Vec<&str> = pattern.split('/').filter(|s| !s.is_empty()).collect();
    let name: Vec<&str> = fqn.split('/').filter(|s| !s.is_empty()).collect();
    fn go(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|k| go(rest, &n[k..])),
            Some((&seg, rest)) => match n.split_first() {
                Some((&first, n_rest)) => (seg == "*" || seg == first) && go(rest, n_rest),
                None => false,
            },
        }
    }
    go(&pat, &name)
}

/// Reads a ROS 2 params file: `node: {ros__parameters: {...}}`, where `node` may be a
/// pattern or nested namespace keys. Returns (node pattern, parameters) in file order.
pub fn load_params_file(path: &Path) -> Result<Found, RosArgsError> {
    let text = std::fs::read_to_string(path).map_err(|source| RosArgsError::ReadParamsFile {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |line: usize, message: String| RosArgsError::ParamsFile {
        path: path.to_path_buf(),
        line,
        message,
    };
    let Some(root) = yaml::parse(&text).map_err(|e| bad(e.line, e.message))? else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    walk_nodes(&root, String::new(), &mut out).map_err(|(line, message)| bad(line, message))?;
    Ok(out)
}

/// (node pattern, its parameters) pairs of a params file, in file order.
pub type Found = Vec<(String, BTreeMap<String, ParamValue>)>;

fn walk_nodes(node: &Node, prefix: String, out: &mut Found) -> Result<(), (usize, String)> {
    let Kind::Map(entries) = &node.kind else {
        return Err((
            node.line,
            format!("expected a mapping of node names, found {}", node.shape()),
        ));
    };
    for (key, value) in entries {
        let key_text = key.as_scalar().unwrap_or_default();
        if key_text == "ros__parameters" {
            let mut params = BTreeMap::new();
            flatten(value, String::new(), &mut params)?;
            out.push((prefix.clone(), params));
        } else {
            let path = format!("{prefix}/{}", key_text.trim_matches('/'));
            walk_nodes(value, path, out)?;
        }
    }
    Ok(())
}

fn flatten(
    node: &Node,
    prefix: String,
    out: &mut BTreeMap<String, ParamValue>,
) -> Result<(), (usize, String)> {
    match &node.kind {
        Kind::Map(entries) => {
            for (key, value) in entries {
                let key = key.as_scalar().unwrap_or_default();
                let name = if prefix.is_empty() {
                    key.to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                flatten(value, name, out)?;
            }
            Ok(())
        }
        _ if prefix.is_empty() => Err((node.line, "ros__parameters must be a mapping".into())),
        _ => {
            let value =
                ParamValue::from_node(node).map_err(|e| (node.line, format!("{prefix}: {e}")))?;
            out.insert(prefix, value);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn splits_program_and_ros_args() {
        let (program, ros) = split_ros_args(&argv(
            "--task fetch:reach --ros-args -r __node:=x -p a:=1 -- --fast --ros-args --log-level debug",
        ));
        assert_eq!(program, argv("--task fetch:reach --fast"));
        assert_eq!(ros, argv("-r __node:=x -p a:=1 --log-level debug"));
        let (program, ros) = split_ros_args(&argv("a b"));
        assert_eq!(program, argv("a b"));
        assert!(ros.is_empty());
    }

    #[test]
    fn parses_names_remaps_params() {
        let (program, args) = RosArgs::from_argv(&argv(
            "--task t --ros-args -r __node:=egtqc_policy -r __ns:=/robot -p learning:=false \
             -p updates_per_step:=2 --param lr:=3e-4 -p names:=[a,b] -r /clock:=/sim_clock \
             -r other:cmd:=x --remap obs:=/robot/obs --log-level debug --enable-rosout-logs",
        ))
        .unwrap();
        assert_eq!(program, argv("--task t"));
        assert_eq!(args.node_name.as_deref(), Some("egtqc_policy"));
        assert_eq!(args.namespace(), "/robot");
        assert_eq!(args.fully_qualified_name("x"), "/robot/egtqc_policy");
        let params = args.parameters("egtqc_node").unwrap();
        assert_eq!(params["learning"], ParamValue::Bool(false));
        assert_eq!(params["updates_per_step"], ParamValue::Integer(2));
        assert_eq!(params["lr"], ParamValue::Double(3e-4));
        assert_eq!(
            params["names"],
            ParamValue::StringArray(vec!["a".into(), "b".into()])
        );
        assert_eq!(args.remap("n", "/clock"), "/sim_clock");
        assert_eq!(args.remap("n", "obs"), "/robot/obs");
        assert_eq!(args.remap("n", "cmd"), "cmd", "rule is for node `other`");
        assert_eq!(args.remaps[1].node.as_deref(), Some("other"));
        assert_eq!(args.log_levels, vec!["debug".to_string()]);
    }

    #[test]
    fn defaults_without_ros_args() {
        let args = RosArgs::parse::<&str>(&[]).unwrap();
        assert_eq!(args.namespace(), "/");
        assert_eq!(args.fully_qualified_name("sim_bridge"), "/sim_bridge");
        assert!(args.parameters("sim_bridge").unwrap().is_empty());
    }

    #[test]
    fn rejects_bad_rules() {
        assert!(matches!(
            RosArgs::parse(&["-p"]),
            Err(RosArgsError::MissingValue { .. })
        ));
        assert!(matches!(
            RosArgs::parse(&["-p", "novalue"]),
            Err(RosArgsError::NotARule { .. })
        ));
        assert!(matches!(
            RosArgs::parse(&["-p", "a:=[1, 2.0]"]),
            Err(RosArgsError::BadValue { .. })
        ));
        assert!(matches!(
            RosArgs::parse(&["--bogus"]),
            Err(RosArgsError::Unknown(_))
        ));
    }

    #[test]
    fn node_patterns() {
        assert!(node_pattern_matches("/**", "/a/b"));
        assert!(node_pattern_matches("/**", "/b"));
        assert!(node_pattern_matches("b", "/b"));
        assert!(!node_pattern_matches("b", "/a/b"));
        assert!(node_pattern_matches("/a/b", "/a/b"));
        assert!(node_pattern_matches("/*/b", "/a/b"));
        assert!(node_pattern_matches("/**/b", "/x/y/b"));
        assert!(!node_pattern_matches("/**/c", "/x/y/b"));
    }

    #[test]
    fn params_file_order_and_wildcards() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.yaml");
        std::fs::write(
            &file,
            "/**:\n  ros__parameters:\n    use_sim_time: true\n    rate: 10\n\
             egtqc_policy:\n  ros__parameters:\n    rate: 20\n    gains: [0.5, 1.0]\n    opt:\n      lr: 0.001\n\
             other:\n  ros__parameters:\n    rate: 99\n\
             robot:\n  egtqc_policy:\n    ros__parameters:\n      ns_only: 'x'\n",
        )
        .unwrap();
        let f = file.to_str().unwrap();
        let args = RosArgs::parse(&[
            "-p",
            "rate:=5",
            "--params-file",
            f,
            "-r",
            "__node:=egtqc_policy",
        ])
        .unwrap();
        let params = args.parameters("node").unwrap();
        assert_eq!(params["use_sim_time"], ParamValue::Bool(true));
        assert_eq!(
            params["rate"],
            ParamValue::Integer(20),
            "file after -p wins"
        );
        assert_eq!(params["gains"], ParamValue::DoubleArray(vec![0.5, 1.0]));
        assert_eq!(params["opt.lr"], ParamValue::Double(0.001));
        assert!(!params.contains_key("ns_only"));
        let args = RosArgs::parse(&[
            "--params-file",
            f,
            "-p",
            "rate:=5",
            "-r",
            "__ns:=/robot",
            "-r",
            "__node:=egtqc_policy",
        ])
        .unwrap();
        let params = args.parameters("node").unwrap();
        assert_eq!(params["rate"], ParamValue::Integer(5), "-p after file wins");
        assert_eq!(params["ns_only"], ParamValue::String("x".into()));

        std::fs::write(&file, "a:\n  ros__parameters: [1]\n").unwrap();
        let err = RosArgs::parse(&["--params-file", f])
            .unwrap()
            .parameters("a")
            .unwrap_err();
        assert!(
            matches!(err, RosArgsError::ParamsFile { line: 2, .. }),
            "{err}"
        );
        let missing = RosArgs::parse(&["--params-file", "/nonexistent/p.yaml"]).unwrap();
        assert!(matches!(
            missing.parameters("a"),
            Err(RosArgsError::ReadParamsFile { .. })
        ));
    }
}
