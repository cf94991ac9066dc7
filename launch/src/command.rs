//! A node entry as a process to start: the executable found on disk and its argv, with the
//! ROS arguments in the order `ros2 launch` writes them.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::shell;

/// A resolved node: what the supervisor starts.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeCommand {
    /// The label of its output lines: the node name, else the executable name.
    pub label: String,
    /// The `pkg:` of the entry; informational only, executables are not looked up by package.
    pub pkg: String,
    /// The `exec:` of the entry after substitution, as it was searched for.
    pub exec: String,
    /// The executable found for `exec` (or `exec` itself when missing ones are allowed).
    pub program: PathBuf,
    /// Arguments after the program: `args:` words, then `--ros-args ...` when there are any.
    pub args: Vec<String>,
    /// `(name, value)` variables set for the child on top of the launcher's environment.
    pub env: Vec<(String, String)>,
    /// Restart the process whenever it exits, instead of letting a failure stop the launch.
    pub respawn: bool,
    /// How long to wait after an exit before a respawn.
    pub respawn_delay: Duration,
}

impl NodeCommand {
    /// The command line, quoted for a POSIX shell.
    pub fn command_line(&self) -> String {
        let mut words = vec![self.program.display().to_string()];
        words.extend(self.args.iter().cloned());
        let env: String = self
            .env
            .iter()
            .map(|(k, v)| format!("{k}={} ", shell::quote(v)))
            .collect();
        format!("{env}{}", shell::join(&words))
    }
}

/// The ROS arguments for a node, as `ros2 launch` passes them:
/// `--ros-args -r __node:=NAME -r __ns:=/NS -p name:=value ... -r from:=to ...`;
/// empty when there is nothing to pass.
pub fn ros_args(
    name: Option<&str>,
    namespace: Option<&str>,
    params: &[(String, String)],
    remaps: &[(String, String)],
) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(name) = name {
        out.extend(["-r".to_string(), format!("__node:={name}")]);
    }
    if let Some(ns) = namespace {
        let ns = ns.trim_matches('/');
        out.extend(["-r".to_string(), format!("__ns:=/{ns}")]);
    }
    for (name, value) in params {
        out.extend(["-p".to_string(), format!("{name}:={value}")]);
    }
    for (from, to) in remaps {
        out.extend(["-r".to_string(), format!("{from}:={to}")]);
    }
    if !out.is_empty() {
        out.insert(0, "--ros-args".to_string());
    }
    out
}

/// Where executables are looked for: first the folders in `first` (the running launcher's
/// own folder, so a `cargo build` target dir works without installing), then `PATH`.
#[derive(Debug, Clone, Default)]
pub struct ExecSearch {
    /// Folders searched before `PATH`, in order.
    pub first: Vec<PathBuf>,
    /// A `PATH`-style list of folders searched next; `None` searches only `first`.
    pub path: Option<OsString>,
}

impl ExecSearch {
    /// The running binary's folder, then the process `PATH`.
    pub fn from_env() -> Self {
        let first = std::env::current_exe()
            .ok()
            .and_then(|exe| exe.parent().map(Path::to_path_buf))
            .into_iter()
            .collect();
        ExecSearch {
            first,
            path: std::env::var_os("PATH"),
        }
    }

    /// The folders searched, in order.
    pub fn dirs(&self) -> Vec<PathBuf> {
        let mut dirs = self.first.clone();
        if let Some(path) = &self.path {
            dirs.extend(std::env::split_paths(path));
        }
        dirs
    }

    /// Finds `exec`; a name with a `/` is a path and is taken as it is.
    pub fn find(&self, exec: &str) -> Option<PathBuf> {
        if exec.contains('/') {
            let p = PathBuf::from(exec);
            return is_executable(&p).then_some(p);
        }
        self.dirs()
            .into_iter()
            .map(|d| d.join(exec))
            .find(|p| is_executable(p))
    }

    /// A short description of the search, for "not found" errors.
    pub fn describe(&self) -> String {
        let mut parts: Vec<String> = self.first.iter().map(|d| d.display().to_string()).collect();
        if self.path.is_some() {
            parts.push("PATH".into());
        }
        if parts.is_empty() {
            "nowhere: no folders and no PATH".into()
        } else {
            parts.join(", ")
        }
    }
}

fn is_executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_args_order() {
        let args = ros_args(
            Some("egtqc_policy"),
            Some("robot"),
            &[
                ("learning".into(), "true".into()),
                ("gains".into(), "[1.0, 2.0]".into()),
            ],
            &[("/clock".into(), "/sim/clock".into())],
        );
        assert_eq!(
            args,
            [
                "--ros-args",
                "-r",
                "__node:=egtqc_policy",
                "-r",
                "__ns:=/robot",
                "-p",
                "learning:=true",
                "-p",
                "gains:=[1.0, 2.0]",
                "-r",
                "/clock:=/sim/clock",
            ]
        );
        assert!(ros_args(None, None, &[], &[]).is_empty());
    }

    #[test]
    fn finds_executables_in_order() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let tool = dir.join("mytool");
        std::fs::write(&tool, "#!/bin/sh\n").unwrap();
        let not_exec = dir.join("plainfile");
        std::fs::write(&not_exec, "").unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tool, std::fs::Permissions::from_mode(0o755)).unwrap();
        let search = ExecSearch {
            first: vec![dir.to_path_buf()],
            path: Some("/bin:/usr/bin".into()),
        };
        assert_eq!(search.find("mytool"), Some(tool.clone()));
        assert!(search.find("sh").is_some_and(|p| p.ends_with("sh")));
        assert_eq!(search.find("plainfile"), None, "not executable");
        assert_eq!(search.find("no-such-program-egtqc"), None);
        assert_eq!(search.find(tool.to_str().unwrap()), Some(tool));
    }

    #[test]
    fn command_line_is_quoted() {
        let c = NodeCommand {
            label: "n".into(),
            pkg: "p".into(),
            exec: "e".into(),
            program: "/bin/e".into(),
            args: vec![
                "--record".into(),
                "".into(),
                "-p".into(),
                "a:=[1.0, 2.0]".into(),
            ],
            env: vec![("X".into(), "a b".into())],
            respawn: false,
            respawn_delay: Duration::ZERO,
        };
        assert_eq!(
            c.command_line(),
            "X='a b' /bin/e --record '' -p 'a:=[1.0, 2.0]'"
        );
    }
}
