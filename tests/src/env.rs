//! Where the provisioned rclpy lives, and the environment it needs (tools/ros_peer/README.md):
//! the one place that decides how every rclpy process of the tests is started. Loopback is
//! the Fast DDS profile `tools/ros_peer/fastdds_loopback.xml` together with
//! `ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT` (not `LOCALHOST`, which makes rmw_fastrtps
//! replace the profile's transports; see the README's *Quirks*).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use tempfile::TempDir;

use crate::peer::PeerError;

/// The workspace root: this crate sits one level below it.
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

/// Environment variables a caller may have set that would change how rclpy discovers or
/// talks; the peer must behave the same on every machine, so they are removed.
const SCRUBBED: &[&str] = &[
    "ROS_LOCALHOST_ONLY",
    "ROS_STATIC_PEERS",
    "ROS_NAMESPACE",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "RMW_FASTRTPS_USE_QOS_FROM_XML",
    "FASTDDS_BUILTIN_TRANSPORTS",
    "CYCLONEDDS_URI",
    "PYTHONHOME",
    "VIRTUAL_ENV",
];

/// The interpreter, script and environment that run `peer.py`.
#[derive(Debug, Clone)]
pub struct PeerEnv {
    /// `.cache/venvs/ros/bin/python`.
    pub python: PathBuf,
    /// `tools/ros_peer/peer.py`.
    pub script: PathBuf,
    /// Variables to set (on top of the inherited environment minus [`SCRUBBED`]).
    pub vars: Vec<(String, OsString)>,
    /// Variables to remove.
    pub removed: Vec<&'static str>,
    /// rclpy's log folder (`ROS_LOG_DIR`), deleted when the last clone of this environment is
    /// dropped.
    logs: Arc<TempDir>,
}

impl PeerEnv {
    /// Finds the provisioned venv and interface install under `root`, for `domain_id`.
    pub fn new(root: &Path, domain_id: u16) -> Result<Self, PeerError> {
        let venv = root.join(".cache").join("venvs").join("ros");
        let install = root.join(".cache").join("ros").join("egtqc_msgs");
        let python = venv.join("bin").join("python");
        let missing = |what: &Path| PeerError::NotProvisioned {
            missing: what.to_path_buf(),
        };
        if !python.is_file() {
            return Err(missing(&python));
        }
        let venv_site = site_packages(&venv).ok_or_else(|| missing(&venv.join("lib")))?;
        let msgs_site = site_packages(&install).ok_or_else(|| missing(&install.join("lib")))?;
        if !msgs_site.join("egtqc_msgs").is_dir() {
            return Err(missing(&msgs_site.join("egtqc_msgs")));
        }
        let tools = root.join("tools").join("ros_peer");
        let script = tools.join("peer.py");
        let profile = tools.join("fastdds_loopback.xml");
        for file in [&script, &profile] {
            if !file.is_file() {
                return Err(missing(file));
            }
        }

        // What ros_wheels_bootstrapper's .pth would compute before re-executing Python: the
        // venv's lib/ and every site-packages/ros_*.libs (auditwheel's vendored libraries).
        // Setting it here, plus the bootstrapper's guard variable, skips that re-exec.
        let mut libs = vec![install.join("lib"), venv.join("lib")];
        let mut vendored: Vec<PathBuf> = std::fs::read_dir(&venv_site)
            .map(|entries| {
                entries
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| {
                        p.is_dir()
                            && p.file_name().is_some_and(|n| {
                                let n = n.to_string_lossy();
                                n.starts_with("ros_") && n.ends_with(".libs")
                            })
                    })
                    .collect()
            })
            .unwrap_or_default();
        vendored.sort();
        libs.extend(vendored);

        let join = |parts: &[PathBuf]| {
            std::env::join_paths(parts).map_err(|e| PeerError::BadPath(e.to_string()))
        };
        let logs = tempfile::Builder::new()
            .prefix("egtqc_ros_peer_logs-")
            .tempdir()
            .map_err(PeerError::LogDir)?;
        let vars = vec![
            (
                "PYTHONPATH".to_string(),
                join(std::slice::from_ref(&msgs_site))?,
            ),
            ("LD_LIBRARY_PATH".to_string(), join(&libs)?),
            ("_ROS_WHEELS_BOOTSTRAP_COMPLETE".to_string(), "1".into()),
            ("AMENT_PREFIX_PATH".to_string(), join(&[install, venv])?),
            ("RMW_IMPLEMENTATION".to_string(), "rmw_fastrtps_cpp".into()),
            ("ROS_DISTRO".to_string(), "kilted".into()),
            // Loopback only, all of it from the XML profile: with LOCALHOST, rmw_fastrtps
            // replaces the profile's transports with unfiltered ones and the participant
            // advertises the host's other addresses too (see fastdds_loopback.xml).
            (
                "ROS_AUTOMATIC_DISCOVERY_RANGE".to_string(),
                "SYSTEM_DEFAULT".into(),
            ),
            ("FASTDDS_DEFAULT_PROFILES_FILE".to_string(), profile.into()),
            ("ROS_DOMAIN_ID".to_string(), domain_id.to_string().into()),
            ("ROS_LOG_DIR".to_string(), logs.path().into()),
            ("PYTHONUNBUFFERED".to_string(), "1".into()),
            ("PYTHONDONTWRITEBYTECODE".to_string(), "1".into()),
        ];
        Ok(PeerEnv {
            python,
            script,
            vars,
            removed: SCRUBBED.to_vec(),
            logs: Arc::new(logs),
        })
    }

    /// The folder rclpy writes its log files to (`ROS_LOG_DIR`); it lives as long as this
    /// environment (and the peer processes started with it).
    pub fn log_dir(&self) -> &Path {
        self.logs.path()
    }

    /// A command running `peer.py ARGS` in this environment.
    pub fn command(&self, args: &[String]) -> std::process::Command {
        let mut c = std::process::Command::new(&self.python);
        c.arg(&self.script).args(args);
        for name in &self.removed {
            c.env_remove(name);
        }
        c.envs(self.vars.iter().map(|(k, v)| (k, v)));
        c
    }
}

/// `<prefix>/lib/python3.X/site-packages`, whichever Python minor version built it.
fn site_packages(prefix: &Path) -> Option<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(prefix.join("lib"))
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("python3"))
        })
        .map(|p| p.join("site-packages"))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs.pop()
}
