//! The ROS 2 launch YAML format (`launch: [ {arg: ...}, {node: ...}, {include: ...} ]`),
//! read into entries whose text still holds its `$(...)` substitutions.

use std::path::{Path, PathBuf};

use crate::error::LaunchError;
use crate::yaml::{self, Kind, Node};

/// A parsed launch file.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchFile {
    /// Where the file was read from; relative includes resolve against its folder.
    pub path: PathBuf,
    /// The items of its `launch:` list, in file order.
    pub entries: Vec<Entry>,
}

/// One action of the `launch:` list.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// `arg:`, declares a launch argument.
    Arg(ArgDecl),
    /// `let:`, sets a launch configuration.
    Let(LetDecl),
    /// Boxed: a node entry is much larger than the others.
    Node(Box<NodeDecl>),
    /// `include:`, evaluates another launch file.
    Include(IncludeDecl),
}

/// `arg: {name, default, description}`: a launch argument, set with `name:=value`.
#[derive(Debug, Clone, PartialEq)]
pub struct ArgDecl {
    /// The argument's name, as used in `$(var NAME)` and `NAME:=value`.
    pub name: String,
    /// Value when none is given, still unsubstituted; `None` makes the argument required.
    pub default: Option<String>,
    /// Help text shown by `--show-args`.
    pub description: Option<String>,
    /// 1-based line of the entry, for errors.
    pub line: usize,
}

/// `let: {name, value}`: sets a launch configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct LetDecl {
    /// The configuration's name, as used in `$(var NAME)`.
    pub name: String,
    /// Its value, still unsubstituted.
    pub value: String,
    /// 1-based line of the entry, for errors.
    pub line: usize,
}

/// `if:`/`unless:` on an action; the text is substituted, then read as a boolean.
#[derive(Debug, Clone, PartialEq)]
pub enum Condition {
    /// `if: TEXT`: the action runs when TEXT is true.
    If(String),
    /// `unless: TEXT`: the action runs when TEXT is false.
    Unless(String),
}

/// `param: [{name, value}]`; `value` keeps its YAML form so that its type follows ROS rules.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDecl {
    /// The parameter's name, still unsubstituted.
    pub name: String,
    /// Its value as parsed YAML, so that quoting decides between string and other types.
    pub value: Node,
    /// 1-based line of the item, for errors.
    pub line: usize,
}

/// `node: {...}`.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeDecl {
    /// The `pkg:` field: where the executable is looked for first (`<prefix>/lib/<pkg>/`).
    pub pkg: String,
    /// The `exec:` field: the executable's name (searched for) or a path.
    pub exec: String,
    /// Node name, passed as `-r __node:=NAME`; also the label of its output lines.
    pub name: Option<String>,
    /// Node namespace, passed as `-r __ns:=/NS`.
    pub namespace: Option<String>,
    /// `param:` items, passed as `-p name:=value`.
    pub params: Vec<ParamDecl>,
    /// (from, to) pairs.
    pub remaps: Vec<(String, String)>,
    /// `env: [{name, value}]` for the child's environment.
    pub env: Vec<(String, String)>,
    /// Extra command-line text, split like a shell line before it is substituted.
    pub args: Option<String>,
    /// `output: screen|log`; accepted but ignored, output always goes to the screen.
    pub output: Option<String>,
    /// Text read as a boolean after substitution: restart the node when it exits.
    pub respawn: Option<String>,
    /// Text read as seconds after substitution: the wait before a respawn.
    pub respawn_delay: Option<String>,
    /// `if:`/`unless:` on the entry; `None` always runs it.
    pub condition: Option<Condition>,
    /// 1-based line of the entry, for errors.
    pub line: usize,
}

/// `include: {file, arg: [{name, value}]}`.
#[derive(Debug, Clone, PartialEq)]
pub struct IncludeDecl {
    /// Path of the included file, still unsubstituted; relative to the including file.
    pub file: String,
    /// `(name, value)` arguments passed to the include; they are visible only inside it.
    pub args: Vec<(String, String)>,
    /// `if:`/`unless:` on the entry; `None` always includes.
    pub condition: Option<Condition>,
    /// 1-based line of the entry, for errors.
    pub line: usize,
}

impl LaunchFile {
    /// Reads and parses a launch file.
    pub fn load(path: &Path) -> Result<Self, LaunchError> {
        let text = std::fs::read_to_string(path).map_err(|source| LaunchError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses launch file text; `path` is used for messages and relative includes.
    pub fn parse(path: &Path, text: &str) -> Result<Self, LaunchError> {
        let p = Parse { path };
        let root = yaml::parse(text).map_err(|e| LaunchError::Syntax {
            path: path.to_path_buf(),
            line: e.line,
            column: e.column,
            message: e.message,
        })?;
        let Some(root) = root else {
            return Err(p.invalid(1, "empty launch file; expected `launch:`".into()));
        };
        let top = p.map(&root, "the launch file")?;
        let mut list = None;
        for (key, value) in top {
            match p.key(key)? {
                "launch" => list = Some(value),
                other => {
                    return Err(p.invalid(
                        key.line,
                        format!("unknown top-level key `{other}`; expected `launch:`"),
                    ))
                }
            }
        }
        let list = list.ok_or_else(|| p.invalid(root.line, "missing `launch:` list".into()))?;
        let entries = if list.is_null() {
            Vec::new()
        } else {
            p.seq(list, "`launch`")?
                .iter()
                .map(|item| p.entry(item))
                .collect::<Result<_, _>>()?
        };
        Ok(LaunchFile {
            path: path.to_path_buf(),
            entries,
        })
    }
}

/// Parsing helpers that know the file name for error messages.
struct Parse<'a> {
    path: &'a Path,
}

type Fields<'n> = &'n [(Node, Node)];

impl Parse<'_> {
    fn invalid(&self, line: usize, message: String) -> LaunchError {
        LaunchError::Invalid {
            path: self.path.to_path_buf(),
            line,
            message,
        }
    }

    fn map<'n>(&self, node: &'n Node, what: &str) -> Result<Fields<'n>, LaunchError> {
        match &node.kind {
            Kind::Map(entries) => Ok(entries),
            _ => Err(self.invalid(
                node.line,
                format!("{what} must be a mapping, found {}", node.shape()),
            )),
        }
    }

    fn seq<'n>(&self, node: &'n Node, what: &str) -> Result<&'n [Node], LaunchError> {
        match &node.kind {
            Kind::Seq(items) => Ok(items),
            _ => Err(self.invalid(
                node.line,
                format!("{what} must be a list, found {}", node.shape()),
            )),
        }
    }

    fn key<'n>(&self, key: &'n Node) -> Result<&'n str, LaunchError> {
        key.as_scalar()
            .ok_or_else(|| self.invalid(key.line, "mapping keys must be plain words".into()))
    }

    /// A scalar field as text (YAML `true`, `3` and `0.5` are read as their spelling).
    fn text(&self, node: &Node, field: &str) -> Result<String, LaunchError> {
        node.as_scalar().map(str::to_string).ok_or_else(|| {
            self.invalid(
                node.line,
                format!("`{field}` must be a scalar, found {}", node.shape()),
            )
        })
    }

    fn entry(&self, item: &Node) -> Result<Entry, LaunchError> {
        let fields = self.map(item, "each `launch` entry")?;
        let [(key, body)] = fields else {
            return Err(self.invalid(
                item.line,
                "each `launch` entry must have exactly one key (arg, let, node or include)".into(),
            ));
        };
        let body_fields = self.map(body, &format!("`{}`", self.key(key)?))?;
        match self.key(key)? {
            "arg" => self.arg(body, body_fields),
            "let" => self.let_(body, body_fields),
            "node" => self.node(body, body_fields),
            "include" => self.include(body, body_fields),
            other => Err(self.invalid(
                key.line,
                format!("unsupported launch action `{other}` (supported: arg, let, node, include)"),
            )),
        }
    }

    /// Visits each field, rejecting keys not in `allowed` (typos would otherwise be ignored).
    fn fields<'n>(
        &self,
        fields: Fields<'n>,
        action: &str,
        allowed: &[&str],
        mut visit: impl FnMut(&str, &'n Node) -> Result<(), LaunchError>,
    ) -> Result<(), LaunchError> {
        for (key, value) in fields {
            let name = self.key(key)?;
            if !allowed.contains(&name) {
                return Err(self.invalid(
                    key.line,
                    format!(
                        "`{action}` has no field `{name}` (fields: {})",
                        allowed.join(", ")
                    ),
                ));
            }
            visit(name, value)?;
        }
        Ok(())
    }

    fn required(
        &self,
        value: Option<String>,
        action: &str,
        field: &str,
        line: usize,
    ) -> Result<String, LaunchError> {
        value.ok_or_else(|| self.invalid(line, format!("`{action}` needs `{field}`")))
    }

    fn arg(&self, body: &Node, fields: Fields<'_>) -> Result<Entry, LaunchError> {
        let (mut name, mut default, mut description) = (None, None, None);
        self.fields(
            fields,
            "arg",
            &["name", "default", "description"],
            |k, v| {
                let text = self.text(v, k)?;
                match k {
                    "name" => name = Some(text),
                    "default" => default = Some(text),
                    _ => description = Some(text),
                }
                Ok(())
            },
        )?;
        Ok(Entry::Arg(ArgDecl {
            name: self.required(name, "arg", "name", body.line)?,
            default,
            description,
            line: body.line,
        }))
    }

    fn let_(&self, body: &Node, fields: Fields<'_>) -> Result<Entry, LaunchError> {
        let (mut name, mut value) = (None, None);
        self.fields(fields, "let", &["name", "value"], |k, v| {
            let text = self.text(v, k)?;
            match k {
                "name" => name = Some(text),
                _ => value = Some(text),
            }
            Ok(())
        })?;
        Ok(Entry::Let(LetDecl {
            name: self.required(name, "let", "name", body.line)?,
            value: self.required(value, "let", "value", body.line)?,
            line: body.line,
        }))
    }

    /// A list of `{a: .., b: ..}` pairs (`param`, `remap`, `env`, include `arg`).
    fn pairs(
        &self,
        node: &Node,
        field: &str,
        a: &str,
        b: &str,
    ) -> Result<Vec<(String, Node, usize)>, LaunchError> {
        let mut out = Vec::new();
        for item in self.seq(node, &format!("`{field}`"))? {
            let (mut first, mut second) = (None, None);
            self.fields(
                self.map(item, &format!("each `{field}` item"))?,
                field,
                &[a, b],
                |k, v| {
                    if k == a {
                        first = Some(self.text(v, k)?);
                    } else {
                        second = Some(v.clone());
                    }
                    Ok(())
                },
            )?;
            let first = self.required(first, field, a, item.line)?;
            let second =
                second.ok_or_else(|| self.invalid(item.line, format!("`{field}` needs `{b}`")))?;
            out.push((first, second, item.line));
        }
        Ok(out)
    }

    fn text_pairs(
        &self,
        node: &Node,
        field: &str,
        a: &str,
        b: &str,
    ) -> Result<Vec<(String, String)>, LaunchError> {
        self.pairs(node, field, a, b)?
            .into_iter()
            .map(|(k, v, _)| Ok((k, self.text(&v, b)?)))
            .collect()
    }

    fn node(&self, body: &Node, fields: Fields<'_>) -> Result<Entry, LaunchError> {
        const FIELDS: [&str; 13] = [
            "pkg",
            "exec",
            "name",
            "namespace",
            "param",
            "remap",
            "env",
            "args",
            "output",
            "respawn",
            "respawn_delay",
            "if",
            "unless",
        ];
        let mut decl = NodeDecl {
            pkg: String::new(),
            exec: String::new(),
            name: None,
            namespace: None,
            params: Vec::new(),
            remaps: Vec::new(),
            env: Vec::new(),
            args: None,
            output: None,
            respawn: None,
            respawn_delay: None,
            condition: None,
            line: body.line,
        };
        let (mut pkg, mut exec) = (None, None);
        self.fields(fields, "node", &FIELDS, |k, v| {
            match k {
                "param" => {
                    decl.params = self
                        .pairs(v, "param", "name", "value")?
                        .into_iter()
                        .map(|(name, value, line)| ParamDecl { name, value, line })
                        .collect()
                }
                "remap" => decl.remaps = self.text_pairs(v, "remap", "from", "to")?,
                "env" => decl.env = self.text_pairs(v, "env", "name", "value")?,
                _ => {
                    let text = self.text(v, k)?;
                    match k {
                        "pkg" => pkg = Some(text),
                        "exec" => exec = Some(text),
                        "name" => decl.name = Some(text),
                        "namespace" => decl.namespace = Some(text),
                        "args" => decl.args = Some(text),
                        "output" => decl.output = Some(text),
                        "respawn" => decl.respawn = Some(text),
                        "respawn_delay" => decl.respawn_delay = Some(text),
                        "if" => decl.condition = Some(Condition::If(text)),
                        _ => decl.condition = Some(Condition::Unless(text)),
                    }
                }
            }
            Ok(())
        })?;
        decl.pkg = self.required(pkg, "node", "pkg", body.line)?;
        decl.exec = self.required(exec, "node", "exec", body.line)?;
        Ok(Entry::Node(Box::new(decl)))
    }

    fn include(&self, body: &Node, fields: Fields<'_>) -> Result<Entry, LaunchError> {
        let (mut file, mut args, mut condition) = (None, Vec::new(), None);
        self.fields(
            fields,
            "include",
            &["file", "arg", "if", "unless"],
            |k, v| {
                match k {
                    "file" => file = Some(self.text(v, k)?),
                    "arg" => args = self.text_pairs(v, "arg", "name", "value")?,
                    "if" => condition = Some(Condition::If(self.text(v, k)?)),
                    _ => condition = Some(Condition::Unless(self.text(v, k)?)),
                }
                Ok(())
            },
        )?;
        Ok(Entry::Include(IncludeDecl {
            file: self.required(file, "include", "file", body.line)?,
            args,
            condition,
            line: body.line,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<LaunchFile, LaunchError> {
        LaunchFile::parse(Path::new("t.launch.yaml"), text)
    }

    #[test]
    fn parses_all_actions() {
        let f = parse(
            "launch:\n\
             - arg: {name: task, default: 'fetch:reach', description: Task}\n\
             - let: {name: x, value: '1'}\n\
             - node:\n    pkg: sim_bridge\n    exec: sim_bridge\n    name: sim\n    namespace: robot\n\
             \x20   args: --task $(var task)\n    param:\n    - {name: realtime, value: true}\n\
             \x20   - {name: gains, value: [1.0, 2.0]}\n    remap:\n    - {from: a, to: b}\n\
             \x20   env:\n    - {name: RUST_LOG, value: debug}\n    output: screen\n    respawn: 'false'\n    if: $(var x)\n\
             - include: {file: other.launch.yaml, arg: [{name: task, value: y}]}\n",
        )
        .unwrap();
        assert_eq!(f.entries.len(), 4);
        let Entry::Arg(a) = &f.entries[0] else {
            panic!()
        };
        assert_eq!(
            (a.name.as_str(), a.default.as_deref()),
            ("task", Some("fetch:reach"))
        );
        let Entry::Node(n) = &f.entries[2] else {
            panic!()
        };
        assert_eq!(n.exec, "sim_bridge");
        assert_eq!(n.namespace.as_deref(), Some("robot"));
        assert_eq!(n.args.as_deref(), Some("--task $(var task)"));
        assert_eq!(n.params.len(), 2);
        assert_eq!(n.params[1].line, 12);
        assert_eq!(n.remaps, vec![("a".into(), "b".into())]);
        assert_eq!(n.env, vec![("RUST_LOG".into(), "debug".into())]);
        assert_eq!(n.condition, Some(Condition::If("$(var x)".into())));
        let Entry::Include(i) = &f.entries[3] else {
            panic!()
        };
        assert_eq!(i.args, vec![("task".into(), "y".into())]);
    }

    #[test]
    fn errors_name_the_line() {
        let err = parse("launch:\n- node: {pkg: a}\n").unwrap_err();
        assert!(matches!(err, LaunchError::Invalid { line: 2, .. }), "{err}");
        assert!(err.to_string().contains("needs `exec`"), "{err}");
        let err = parse("launch:\n- node: {pkg: a, exec: b, nmae: c}\n").unwrap_err();
        assert!(
            err.to_string()
                .contains("t.launch.yaml:2: `node` has no field `nmae`"),
            "{err}"
        );
        let err = parse("launch:\n- group: {}\n").unwrap_err();
        assert!(
            err.to_string()
                .contains("unsupported launch action `group`"),
            "{err}"
        );
        let err = parse("launch:\n  - arg: {name: a\n  - node: {}\n").unwrap_err();
        assert!(matches!(err, LaunchError::Syntax { .. }), "{err}");
        let err = parse("nodes: []\n").unwrap_err();
        assert!(err.to_string().contains("unknown top-level key"), "{err}");
    }
}
