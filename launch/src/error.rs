//! The launcher's typed errors: each names the file and line (or the argument) at fault.

use std::path::PathBuf;

/// Everything that can stop a launch before or while its nodes run.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A launch file (the top one or an include) cannot be read from disk.
    #[error("cannot read launch file {path}")]
    Read {
        /// The file that was opened.
        path: PathBuf,
        /// The I/O error, e.g. not found or permission denied.
        source: std::io::Error,
    },
    /// A launch file is not well-formed YAML.
    #[error("{path}:{line}:{column}: invalid YAML: {message}")]
    Syntax {
        /// The file at fault.
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// The YAML parser's description.
        message: String,
    },
    /// Well-formed YAML that is not a valid launch file (unknown action or field, missing
    /// `pkg`, a bad condition or `respawn_delay`, a failed substitution, a bad parameter).
    #[error("{path}:{line}: {message}")]
    Invalid {
        /// The file at fault.
        path: PathBuf,
        /// 1-based line of the entry or field at fault.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A `name:=value` override names an argument that no file of the launch declares.
    #[error("unknown launch argument `{name}` (declared: {declared})")]
    UnknownArg {
        /// The argument name as given.
        name: String,
        /// The declared names, comma-separated, or `none`.
        declared: String,
    },
    /// A declared argument has no default and was not given on the command line.
    #[error("launch argument `{name}` has no default; pass {name}:=VALUE")]
    MissingArg {
        /// The argument's name.
        name: String,
    },
    /// A command-line word meant as an override has no `:=` or an empty name.
    #[error("`{text}`: launch arguments are given as NAME:=VALUE")]
    BadOverride {
        /// The word as given.
        text: String,
    },
    /// Includes nest deeper than the limit, which is taken for an include cycle.
    #[error("includes nested deeper than {limit} at {path} (an include cycle?)")]
    IncludeDepth {
        /// The include that went past the limit.
        path: PathBuf,
        /// The deepest nesting allowed.
        limit: usize,
    },
    /// A node's `exec` is not an executable file in any searched folder (reported unless
    /// missing executables are allowed, as in dry runs).
    #[error("node `{node}`: executable `{exec}` not found (searched {searched})")]
    ExecutableNotFound {
        /// The node's label: its name, else its executable.
        node: String,
        /// The executable name after substitution.
        exec: String,
        /// The folders searched, as [`ExecSearch::describe`](crate::command::ExecSearch::describe)
        /// gives them.
        searched: String,
    },
    /// The operating system refused to start a node's process.
    #[error("cannot start node `{node}` ({program})")]
    Spawn {
        /// The node's label.
        node: String,
        /// The program that was executed.
        program: PathBuf,
        /// The error from `spawn`.
        source: std::io::Error,
    },
    /// The launcher's own SIGINT/SIGTERM handler could not be registered, so it could not
    /// forward signals to its nodes.
    #[error("cannot install the SIGINT/SIGTERM handler: {0}")]
    Signals(std::io::Error),
}
