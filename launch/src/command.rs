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
    /// The `pkg:` of the entry: where the executable is looked for first ([`ExecSearch`]).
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

/// Where executables are looked for, in order:
///
/// 1. like `ros2 launch` with a sourced colcon install: `<prefix>/lib/<pkg>/<exec>`, where
///    `<prefix>` is the first of `ament_prefixes` (`AMENT_PREFIX_PATH`) whose ament index
///    registers `pkg` (`share/ament_index/resource_index/packages/<pkg>`);
/// 2. the folders in `first` (the running launcher's own folder, so a `cargo build` target
///    dir works without installing);
/// 3. `PATH`.
///
/// Unlike `ros2 launch`, an executable missing from its package's prefix is then looked for
/// in 2 and 3 rather than failing, so a workspace build and an install work alike.
#[derive(Debug, Clone, Default)]
pub struct ExecSearch {
    /// Install prefixes searched first for `lib/<pkg>/<exec>`, in order; `AMENT_PREFIX_PATH`.
    pub ament_prefixes: Vec<PathBuf>,
    /// Folders searched next, in order.
    pub first: Vec<PathBuf>,
    /// A `PATH`-style list of folders searched last; `None` searches only the folders above.
    pub path: Option<OsString>,
}

impl ExecSearch {
    /// `AMENT_PREFIX_PATH`, then the running binary's folder, then the process `PATH`.
    pub fn from_env() -> Self {
        let first = std::env::current_exe()
            .ok()
            .and_then(|exe| exe.parent().map(Path::to_path_buf))
            .into_iter()
            .collect();
        ExecSearch {
            ament_prefixes: std::env::var_os("AMENT_PREFIX_PATH")
                .map(|v| ament_prefixes(&v))
                .unwrap_or_default(),
            first,
            path: std::env::var_os("PATH"),
        }
    }

    /// The folders searched for a bare name after the package prefixes, in order.
    pub fn dirs(&self) -> Vec<PathBuf> {
        let mut dirs = self.first.clone();
        if let Some(path) = &self.path {
            dirs.extend(std::env::split_paths(path));
        }
        dirs
    }

    /// Finds `exec` without a package: a name with a `/` is a path and is taken as it is,
    /// else the first executable of that name in [`dirs`](Self::dirs).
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

    /// Finds the `exec` of package `pkg`, as a launch file's node entry names it:
    /// `<prefix>/lib/<pkg>/<exec>` of [`package_prefix`](Self::package_prefix) first, then
    /// [`find`](Self::find).
    pub fn find_node(&self, pkg: &str, exec: &str) -> Option<PathBuf> {
        if !exec.contains('/') && is_plain_name(exec) {
            if let Some(prefix) = self.package_prefix(pkg) {
                let p = prefix.join("lib").join(pkg).join(exec);
                if is_executable(&p) {
                    return Some(p);
                }
            }
        }
        self.find(exec)
    }

    /// The first of [`ament_prefixes`](Self::ament_prefixes) whose ament index registers
    /// `pkg`, as `ament_index_python.get_package_prefix` answers; `None` for a name that is
    /// no package name (empty, or with a path separator).
    pub fn package_prefix(&self, pkg: &str) -> Option<&Path> {
        if !is_plain_name(pkg) {
            return None;
        }
        self.ament_prefixes
            .iter()
            .find(|prefix| {
                prefix
                    .join("share/ament_index/resource_index/packages")
                    .join(pkg)
                    .is_file()
            })
            .map(PathBuf::as_path)
    }

    /// A short description of the search, for "not found" errors.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if !self.ament_prefixes.is_empty() {
            parts.push(format!(
                "lib/<pkg>/ of the {} AMENT_PREFIX_PATH prefix(es)",
                self.ament_prefixes.len()
            ));
        }
        parts.extend(self.first.iter().map(|d| d.display().to_string()));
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

/// The prefixes of an `AMENT_PREFIX_PATH` value, empty entries dropped (a leading or
/// doubled `:` is common when the variable is built up by scripts).
pub fn ament_prefixes(value: &std::ffi::OsStr) -> Vec<PathBuf> {
    std::env::split_paths(value)
        .filter(|p| !p.as_os_str().is_empty())
        .collect()
}

/// A package or executable name that is one path component: not empty, no separator, not
/// `.` or `..`, so joining it cannot leave the prefix.
fn is_plain_name(name: &str) -> bool {
    !name.is_empty() && name != "." && name != ".." && !name.contains(['/', '\\', '\0'])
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
            ament_prefixes: Vec::new(),
            first: vec![dir.to_path_buf()],
            path: Some("/bin:/usr/bin".into()),
        };
        assert_eq!(search.find("mytool"), Some(tool.clone()));
        assert!(search.find("sh").is_some_and(|p| p.ends_with("sh")));
        assert_eq!(search.find("plainfile"), None, "not executable");
        assert_eq!(search.find("no-such-program-egtqc"), None);
        assert_eq!(search.find(tool.to_str().unwrap()), Some(tool));
    }

    /// `<root>/<name>`: a fake install prefix registering `pkg` in its ament index, with an
    /// executable `lib/<pkg>/<exec>` (when `exec` is given).
    fn fake_prefix(root: &Path, name: &str, pkg: &str, exec: Option<&str>) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let prefix = root.join(name);
        let index = prefix.join("share/ament_index/resource_index/packages");
        std::fs::create_dir_all(&index).unwrap();
        std::fs::write(index.join(pkg), "").unwrap();
        if let Some(exec) = exec {
            let lib = prefix.join("lib").join(pkg);
            std::fs::create_dir_all(&lib).unwrap();
            std::fs::write(lib.join(exec), "#!/bin/sh\n").unwrap();
            std::fs::set_permissions(lib.join(exec), std::fs::Permissions::from_mode(0o755))
                .unwrap();
        }
        prefix
    }

    #[test]
    fn finds_node_executables_in_ament_prefixes_first() {
        use std::os::unix::fs::PermissionsExt;
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path();
        let overlay = fake_prefix(root, "overlay", "demo_pkg", Some("node"));
        let underlay = fake_prefix(root, "underlay", "demo_pkg", Some("node"));
        // Registered, but without this executable: the package's prefix has no `tool`.
        fake_prefix(root, "overlay", "empty_pkg", None);
        // lib/<pkg>/<exec> without the index marker is no package prefix.
        let unregistered = root.join("unregistered/lib/ghost_pkg");
        std::fs::create_dir_all(&unregistered).unwrap();
        std::fs::write(unregistered.join("node"), "#!/bin/sh\n").unwrap();
        std::fs::set_permissions(
            unregistered.join("node"),
            std::fs::Permissions::from_mode(0o755),
        )
        .unwrap();
        let bin = root.join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        for name in ["node", "tool"] {
            std::fs::write(bin.join(name), "#!/bin/sh\n").unwrap();
            std::fs::set_permissions(bin.join(name), std::fs::Permissions::from_mode(0o755))
                .unwrap();
        }

        let value =
            std::env::join_paths([&overlay, &underlay, &root.join("unregistered")]).unwrap();
        let search = ExecSearch {
            ament_prefixes: ament_prefixes(&value),
            first: vec![bin.clone()],
            path: None,
        };
        // The first prefix that registers the package wins, as get_package_prefix answers.
        assert_eq!(search.package_prefix("demo_pkg"), Some(overlay.as_path()));
        assert_eq!(
            search.find_node("demo_pkg", "node"),
            Some(overlay.join("lib/demo_pkg/node"))
        );
        let reversed = ExecSearch {
            ament_prefixes: vec![underlay.clone(), overlay.clone()],
            ..search.clone()
        };
        assert_eq!(
            reversed.find_node("demo_pkg", "node"),
            Some(underlay.join("lib/demo_pkg/node"))
        );
        // Not found through the package: what was searched before, in order.
        assert_eq!(
            search.find_node("empty_pkg", "tool"),
            Some(bin.join("tool"))
        );
        assert_eq!(
            search.find_node("ghost_pkg", "node"),
            Some(bin.join("node"))
        );
        assert_eq!(search.package_prefix("ghost_pkg"), None);
        assert_eq!(search.find_node("demo_pkg", "tool"), Some(bin.join("tool")));
        assert_eq!(search.find_node("demo_pkg", "missing"), None);
        // Names that would leave the prefix are never joined onto it.
        assert_eq!(search.package_prefix(".."), None);
        assert_eq!(search.package_prefix("a/b"), None);
        assert_eq!(search.find_node("..", "node"), Some(bin.join("node")));
        let path = overlay.join("lib/demo_pkg/node");
        assert_eq!(search.find_node("x", path.to_str().unwrap()), Some(path));
        // Without prefixes the search is what `find` does.
        let plain = ExecSearch {
            ament_prefixes: Vec::new(),
            ..search.clone()
        };
        assert_eq!(plain.find_node("demo_pkg", "node"), Some(bin.join("node")));
        assert!(search
            .describe()
            .starts_with("lib/<pkg>/ of the 3 AMENT_PREFIX_PATH"));
        assert!(!plain.describe().contains("AMENT_PREFIX_PATH"));
    }

    #[test]
    fn ament_prefix_path_drops_empty_entries() {
        assert_eq!(
            ament_prefixes(std::ffi::OsStr::new(":/opt/a::/opt/b:")),
            [PathBuf::from("/opt/a"), PathBuf::from("/opt/b")]
        );
        assert!(ament_prefixes(std::ffi::OsStr::new("")).is_empty());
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
