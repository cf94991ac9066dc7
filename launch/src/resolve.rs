//! Evaluates a launch file: applies `name:=value` overrides and defaults, follows includes,
//! substitutes every field and turns each node entry into a [`NodeCommand`].

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::command::{ros_args, ExecSearch, NodeCommand};
use crate::error::LaunchError;
use crate::file::{Condition, Entry, LaunchFile, NodeDecl};
use crate::params::ParamValue;
use crate::shell;
use crate::substitute::{Context, EnvSource};
use crate::yaml::{Kind, Node};

/// Includes deeper than this are taken for a cycle.
const MAX_INCLUDE_DEPTH: usize = 32;

/// A declared launch argument with the value it got.
#[derive(Debug, Clone, PartialEq)]
pub struct ArgValue {
    /// The argument's name.
    pub name: String,
    /// The override given for it, else its substituted default.
    pub value: String,
    /// The `description:` of its declaration.
    pub description: Option<String>,
}

/// An evaluated launch file.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Every argument declared across the launch and its includes, first declaration only.
    pub args: Vec<ArgValue>,
    /// The nodes whose conditions held, in launch order.
    pub nodes: Vec<NodeCommand>,
}

/// Parses `name:=value` words.
pub fn parse_overrides<S: AsRef<str>>(words: &[S]) -> Result<Vec<(String, String)>, LaunchError> {
    words
        .iter()
        .map(|w| {
            let w = w.as_ref();
            match w.split_once(":=") {
                Some((name, value)) if !name.is_empty() => {
                    Ok((name.to_string(), value.to_string()))
                }
                _ => Err(LaunchError::BadOverride {
                    text: w.to_string(),
                }),
            }
        })
        .collect()
}

/// Options for [`resolve`].
#[derive(Debug, Clone, Default)]
pub struct ResolveOptions {
    /// Where node executables are looked for.
    pub search: ExecSearch,
    /// What `$(env ...)` and `$(optenv ...)` read.
    pub env: EnvSource,
    /// When true (dry runs), an executable that is not found is shown by its name instead
    /// of failing the launch, so a plan can be inspected before the nodes are built.
    pub allow_missing_executables: bool,
}

/// Evaluates the launch file at `path` with `overrides`.
pub fn resolve(
    path: &Path,
    overrides: &[(String, String)],
    options: &ResolveOptions,
) -> Result<Plan, LaunchError> {
    let mut r = Resolver {
        options,
        declared: BTreeSet::new(),
        missing: Vec::new(),
        plan: Plan {
            args: Vec::new(),
            nodes: Vec::new(),
        },
    };
    let vars: BTreeMap<String, String> = overrides.iter().cloned().collect();
    r.file(path, vars, 0)?;
    if let Some((name, _)) = overrides.iter().find(|(n, _)| !r.declared.contains(n)) {
        let declared = if r.declared.is_empty() {
            "none".to_string()
        } else {
            r.declared.iter().cloned().collect::<Vec<_>>().join(", ")
        };
        return Err(LaunchError::UnknownArg {
            name: name.clone(),
            declared,
        });
    }
    match r.missing.into_iter().next() {
        Some(e) if !options.allow_missing_executables => Err(e),
        _ => Ok(r.plan),
    }
}

struct Resolver<'a> {
    options: &'a ResolveOptions,
    declared: BTreeSet<String>,
    /// Executables not found; reported after unknown arguments, which are the likelier fault.
    missing: Vec<LaunchError>,
    plan: Plan,
}

impl Resolver<'_> {
    fn file(
        &mut self,
        path: &Path,
        vars: BTreeMap<String, String>,
        depth: usize,
    ) -> Result<(), LaunchError> {
        if depth > MAX_INCLUDE_DEPTH {
            return Err(LaunchError::IncludeDepth {
                path: path.to_path_buf(),
                limit: MAX_INCLUDE_DEPTH,
            });
        }
        let file = LaunchFile::load(path)?;
        // Absolute, as in ROS 2 launch: `file: $(dirname)/other.launch.yaml` then names the
        // same file under `egtqc launch` (which reads a relative include against this
        // folder) and `ros2 launch` (which reads it against the working directory).
        let dirname = path
            .parent()
            .map(Path::to_path_buf)
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or_else(|| PathBuf::from("."));
        let dirname = std::path::absolute(&dirname).unwrap_or(dirname);
        let mut ctx = Context {
            vars,
            env: self.options.env.clone(),
            dirname,
        };
        let at = |line: usize| {
            move |e: crate::substitute::SubstError| LaunchError::Invalid {
                path: path.to_path_buf(),
                line,
                message: e.to_string(),
            }
        };
        for entry in &file.entries {
            match entry {
                Entry::Arg(a) => {
                    self.declared.insert(a.name.clone());
                    let value = match (ctx.vars.get(&a.name), &a.default) {
                        (Some(v), _) => v.clone(),
                        (None, Some(d)) => ctx.substitute(d).map_err(at(a.line))?,
                        (None, None) => {
                            return Err(LaunchError::MissingArg {
                                name: a.name.clone(),
                            })
                        }
                    };
                    ctx.vars.insert(a.name.clone(), value.clone());
                    if !self.plan.args.iter().any(|x| x.name == a.name) {
                        self.plan.args.push(ArgValue {
                            name: a.name.clone(),
                            value,
                            description: a.description.clone(),
                        });
                    }
                }
                Entry::Let(l) => {
                    let value = ctx.substitute(&l.value).map_err(at(l.line))?;
                    ctx.vars.insert(l.name.clone(), value);
                }
                Entry::Node(n) => {
                    if condition(&ctx, n.condition.as_ref(), path, n.line)? {
                        let node = self.node(&ctx, n, path)?;
                        self.plan.nodes.push(node);
                    }
                }
                Entry::Include(i) => {
                    if !condition(&ctx, i.condition.as_ref(), path, i.line)? {
                        continue;
                    }
                    let file = ctx.substitute(&i.file).map_err(at(i.line))?;
                    let target = ctx.dirname.join(file);
                    // Scoped like ros2 launch: the include sees our configurations plus its
                    // `arg:` values, and its own do not leak back.
                    let mut child = ctx.vars.clone();
                    for (name, value) in &i.args {
                        child.insert(name.clone(), ctx.substitute(value).map_err(at(i.line))?);
                        self.declared.insert(name.clone());
                    }
                    self.file(&target, child, depth + 1)?;
                }
            }
        }
        Ok(())
    }

    fn node(
        &mut self,
        ctx: &Context,
        n: &NodeDecl,
        path: &Path,
    ) -> Result<NodeCommand, LaunchError> {
        let invalid = |line: usize, message: String| LaunchError::Invalid {
            path: path.to_path_buf(),
            line,
            message,
        };
        let sub = |text: &str, line: usize| {
            ctx.substitute(text)
                .map_err(|e| invalid(line, e.to_string()))
        };
        let exec = sub(&n.exec, n.line)?;
        let name = n.name.as_deref().map(|t| sub(t, n.line)).transpose()?;
        let namespace = n.namespace.as_deref().map(|t| sub(t, n.line)).transpose()?;
        // The output prefix: the node's name, under its namespace when it has one (the
        // robots of a fleet run nodes of the same name side by side).
        let base = name.clone().unwrap_or_else(|| exec.clone());
        let label = match namespace.as_deref().map(|ns| ns.trim_matches('/')) {
            Some(ns) if !ns.is_empty() => format!("{ns}/{base}"),
            _ => base,
        };
        let pkg = sub(&n.pkg, n.line)?;
        let program = match self.options.search.find_node(&pkg, &exec) {
            Some(p) => p,
            None => {
                self.missing.push(LaunchError::ExecutableNotFound {
                    node: label.clone(),
                    exec: exec.clone(),
                    searched: self.options.search.describe(),
                });
                PathBuf::from(&exec)
            }
        };
        let mut args = Vec::new();
        if let Some(text) = &n.args {
            let words = shell::split(text).map_err(|e| invalid(n.line, format!("`args`: {e}")))?;
            for w in words {
                args.push(sub(&w, n.line)?);
            }
        }
        let mut params = Vec::new();
        for p in &n.params {
            let value =
                substitute_node(ctx, &p.value).map_err(|e| invalid(p.line, e.to_string()))?;
            let typed = ParamValue::from_node(&value)
                .map_err(|e| invalid(p.line, format!("parameter `{}`: {e}", p.name)))?;
            params.push((sub(&p.name, p.line)?, typed.to_string()));
        }
        let remaps = n
            .remaps
            .iter()
            .map(|(from, to)| Ok((sub(from, n.line)?, sub(to, n.line)?)))
            .collect::<Result<Vec<_>, LaunchError>>()?;
        args.extend(ros_args(
            name.as_deref(),
            namespace.as_deref(),
            &params,
            &remaps,
        ));
        let env = n
            .env
            .iter()
            .map(|(k, v)| Ok((k.clone(), sub(v, n.line)?)))
            .collect::<Result<Vec<_>, LaunchError>>()?;
        let respawn = match &n.respawn {
            None => false,
            Some(t) => boolean(&sub(t, n.line)?)
                .ok_or_else(|| invalid(n.line, format!("`respawn: {t}` is not a boolean")))?,
        };
        let respawn_delay = match &n.respawn_delay {
            None => Duration::ZERO,
            Some(t) => sub(t, n.line)?
                .parse::<f64>()
                .ok()
                .and_then(|s| Duration::try_from_secs_f64(s).ok())
                .ok_or_else(|| {
                    invalid(
                        n.line,
                        format!("`respawn_delay: {t}` is not a number of seconds"),
                    )
                })?,
        };
        Ok(NodeCommand {
            label,
            pkg,
            exec,
            program,
            args,
            env,
            respawn,
            respawn_delay,
        })
    }
}

/// Substitutes inside a parameter value. A scalar that held a substitution becomes a plain
/// scalar, so its type is inferred from the substituted text, as launch_ros does.
fn substitute_node(ctx: &Context, node: &Node) -> Result<Node, crate::substitute::SubstError> {
    let kind = match &node.kind {
        Kind::Scalar { text, plain } if Context::has_substitution(text) => {
            let _ = plain;
            Kind::Scalar {
                text: ctx.substitute(text)?,
                plain: true,
            }
        }
        Kind::Scalar { .. } => node.kind.clone(),
        Kind::Seq(items) => Kind::Seq(
            items
                .iter()
                .map(|i| substitute_node(ctx, i))
                .collect::<Result<_, _>>()?,
        ),
        Kind::Map(_) => node.kind.clone(),
    };
    Ok(Node {
        line: node.line,
        kind,
    })
}

/// ROS launch condition words.
fn boolean(text: &str) -> Option<bool> {
    match text.trim().to_ascii_lowercase().as_str() {
        "true" | "1" => Some(true),
        "false" | "0" => Some(false),
        _ => None,
    }
}

fn condition(
    ctx: &Context,
    c: Option<&Condition>,
    path: &Path,
    line: usize,
) -> Result<bool, LaunchError> {
    let (text, negate) = match c {
        None => return Ok(true),
        Some(Condition::If(t)) => (t, false),
        Some(Condition::Unless(t)) => (t, true),
    };
    let invalid = |message: String| LaunchError::Invalid {
        path: path.to_path_buf(),
        line,
        message,
    };
    let value = ctx.substitute(text).map_err(|e| invalid(e.to_string()))?;
    let b = boolean(&value)
        .ok_or_else(|| invalid(format!("condition `{text}` is `{value}`, not true/false")))?;
    Ok(b != negate)
}
