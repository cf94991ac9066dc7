//! The launcher's typed errors: each names the file and line (or the argument) at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("cannot read launch file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}:{column}: invalid YAML: {message}")]
    Syntax {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}:{line}: {message}")]
    Invalid {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("unknown launch argument `{name}` (declared: {declared})")]
    UnknownArg { name: String, declared: String },
    #[error("launch argument `{name}` has no default; pass {name}:=VALUE")]
    MissingArg { name: String },
    #[error("`{text}`: launch arguments are given as NAME:=VALUE")]
    BadOverride { text: String },
    #[error("includes nested deeper than {limit} at {path} (an include cycle?)")]
    IncludeDepth { path: PathBuf, limit: usize },
    #[error("node `{node}`: executable `{exec}` not found (searched {searched})")]
    ExecutableNotFound {
        node: String,
        exec: String,
        searched: String,
    },
    #[error("cannot start node `{node}` ({program}): {source}")]
    Spawn {
        node: String,
        program: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot install the SIGINT/SIGTERM handler: {0}")]
    Signals(std::io::Error),
}
