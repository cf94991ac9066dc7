//! Running the workspace's own binaries (`sim_bridge`, `egtqc_node`, `egtqc`) as child
//! processes, the way a user or a launch file does.
//!
//! Integration tests of this crate cannot name another package's binaries through cargo,
//! so they are looked up in the target folder next to the test executable; `cargo xtask
//! test` builds them first (`cargo build --release --workspace --bins`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use egtqc_summary::{BridgeSummary, PolicySummary, RunDir, Summary};
use tempfile::TempDir;

/// A temporary folder for one test's logs, checkpoints and bags, deleted when dropped (also
/// when the test fails); named `egtqc-<name>-…` so a leftover of a killed run says whose it is.
///
/// # Panics
/// When no temporary folder can be created.
pub fn scratch(name: &str) -> TempDir {
    tempfile::Builder::new()
        .prefix(&format!("egtqc-{name}-"))
        .tempdir()
        .expect("a temporary folder")
}

/// A workspace binary `name` from the same profile as the running test.
///
/// # Panics
/// When it has not been built, with the command that builds it.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // A test runs from target/<profile>/deps/, a binary (the benchmark) from target/<profile>/.
    let mut dir = exe.parent().expect("executable folder");
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir = dir.parent().expect("target/<profile>");
    }
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the binaries first (`cargo build --release --workspace --bins`, which \
         `cargo xtask test` does)",
        path.display()
    );
    path
}

/// A node process with its stdout (the summary JSON) and stderr (logs) captured in files.
pub struct NodeProcess {
    pub(crate) name: String,
    pub(crate) child: Option<Child>,
    pub(crate) stdout: PathBuf,
    pub(crate) stderr: PathBuf,
}

/// What a new process does with log files already in its log folder.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Logs {
    /// Starts them afresh.
    Truncate,
    /// Writes after them, so that the logs of successive processes stay.
    Append,
}

/// How a node process ended.
#[derive(Debug)]
pub struct NodeExit {
    pub status: ExitStatus,
    /// Where the nodes print their run summary, as its last line.
    pub stdout: String,
    pub stderr: String,
}

impl NodeExit {
    /// The run summary the node printed, read as the type the node wrote it from, so a key
    /// renamed or missing fails here by name instead of reading as 0.
    ///
    /// # Panics
    /// When stdout holds no such summary (with why, and the logs).
    pub fn summary<S: Summary>(&self) -> S {
        S::from_output(&self.stdout).unwrap_or_else(|e| {
            let cause = std::error::Error::source(&e).map(ToString::to_string);
            panic!(
                "{e} ({})\nstderr:\n{}",
                cause.unwrap_or_default(),
                self.stderr
            )
        })
    }

    /// egtqc_node's run summary (see [`NodeExit::summary`]).
    ///
    /// # Panics
    /// As [`NodeExit::summary`].
    pub fn policy_summary(&self) -> PolicySummary {
        self.summary()
    }

    /// sim_bridge's run summary (see [`NodeExit::summary`]).
    ///
    /// # Panics
    /// As [`NodeExit::summary`].
    pub fn bridge_summary(&self) -> BridgeSummary {
        self.summary()
    }
}

impl NodeProcess {
    /// Starts `binary(name) args` on ROS domain `domain_id`, logs in `log_dir`.
    ///
    /// # Panics
    /// When it cannot be started.
    pub fn spawn(name: &str, args: &[&str], domain_id: u16, log_dir: &Path) -> Self {
        Self::spawn_with_env(name, args, &[], domain_id, log_dir)
    }

    /// As [`NodeProcess::spawn`], with the variables `env` set too (e.g. `ROS_SECURITY_*`).
    ///
    /// # Panics
    /// When it cannot be started.
    pub fn spawn_with_env(
        name: &str,
        args: &[&str],
        env: &[(&str, &str)],
        domain_id: u16,
        log_dir: &Path,
    ) -> Self {
        Self::start(name, args, env, domain_id, log_dir, Logs::Truncate)
    }

    /// Starts `binary(name) args` with `env` on ROS domain `domain_id`, logging (at the
    /// binary's default level: `RUST_LOG` is removed) to `log_dir/<name>.{stdout,stderr}`.
    ///
    /// # Panics
    /// When it cannot be started.
    pub(crate) fn start(
        name: &str,
        args: &[&str],
        env: &[(&str, &str)],
        domain_id: u16,
        log_dir: &Path,
        logs: Logs,
    ) -> Self {
        std::fs::create_dir_all(log_dir).expect("log dir");
        let stdout = log_dir.join(format!("{name}.stdout"));
        let stderr = log_dir.join(format!("{name}.stderr"));
        let open = |p: &Path| {
            let mut options = std::fs::OpenOptions::new();
            options.create(true);
            match logs {
                Logs::Truncate => options.write(true).truncate(true),
                Logs::Append => options.append(true),
            };
            options.open(p).expect("log file")
        };
        let child = Command::new(binary(name))
            .args(args)
            .envs(env.iter().copied())
            .env("ROS_DOMAIN_ID", domain_id.to_string())
            .env("ROS_DISTRO", "kilted")
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(open(&stdout))
            .stderr(open(&stderr))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self {
            name: name.to_string(),
            child: Some(child),
            stdout,
            stderr,
        }
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    /// Its process id, while it has not been waited for.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// The stderr so far (for failure messages).
    pub fn logs(&self) -> String {
        read(&self.stderr)
    }

    /// Sends SIGTERM (what launchers send) and waits up to `limit` for a clean exit.
    pub fn terminate(self, limit: Duration) -> NodeExit {
        if let Some(child) = &self.child {
            let pid = nix::unistd::Pid::from_raw(child.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        }
        self.wait(limit)
    }

    /// Waits up to `limit` for it to exit by itself (`--duration`), killing it after.
    pub fn wait(mut self, limit: Duration) -> NodeExit {
        let mut child = self.child.take().expect("not yet waited");
        let started = Instant::now();
        let status = loop {
            if let Ok(Some(status)) = child.try_wait() {
                break status;
            }
            if started.elapsed() > limit {
                let _ = child.kill();
                let status = child.wait().expect("wait after kill");
                panic!(
                    "{} did not exit within {limit:?} (killed: {status})\nstderr:\n{}",
                    self.name,
                    read(&self.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        NodeExit {
            status,
            stdout: read(&self.stdout),
            stderr: read(&self.stderr),
        }
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A log file as text so far (lossy UTF-8; empty while it does not exist).
pub(crate) fn read(path: &Path) -> String {
    std::fs::read(path)
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_default()
}

/// Runs `egtqc train ARGS --out DIR --no-progress` and returns `DIR/checkpoint`.
///
/// # Panics
/// When training fails (with its stderr).
pub fn train_checkpoint(dir: &Path, args: &[&std::ffi::OsStr]) -> PathBuf {
    let out = Command::new(binary("egtqc"))
        .arg("train")
        .args(args)
        .arg("--out")
        .arg(dir)
        .arg("--no-progress")
        .output()
        .expect("run egtqc train");
    assert!(
        out.status.success(),
        "egtqc train failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    RunDir::new(dir).checkpoint()
}

/// Trains a small Pendulum checkpoint with `egtqc train` into `dir/checkpoint` (a few
/// seconds): enough for the nodes to load and serve; not a good policy.
///
/// # Panics
/// When training fails.
pub fn tiny_checkpoint(dir: &Path) -> PathBuf {
    let args = ["--task", "pendulum", "--steps", "300", "--seed", "1"].map(std::ffi::OsStr::new);
    train_checkpoint(dir, &args)
}

/// Writes the robot file `egtqc robot-config --checkpoint CHECKPOINT -o OUT` makes (the one
/// a user starts from) and returns `out`.
///
/// # Panics
/// When the command fails.
pub fn robot_config(checkpoint: &Path, out: &Path) -> PathBuf {
    robot_config_with(checkpoint, out, &[])
}

/// [`robot_config`] with more of its flags (`--reset-service NAME`).
pub fn robot_config_with(checkpoint: &Path, out: &Path, extra: &[&str]) -> PathBuf {
    let status = Command::new(binary("egtqc"))
        .args(["robot-config", "--checkpoint"])
        .arg(checkpoint)
        .arg("-o")
        .arg(out)
        .args(extra)
        .status()
        .expect("run egtqc robot-config");
    assert!(
        status.success(),
        "egtqc robot-config {}",
        checkpoint.display()
    );
    out.to_path_buf()
}

/// `egtqc bag eval ARGS --json BAG`, parsed.
///
/// # Panics
/// When the command fails (with its stderr) or does not print JSON.
pub fn bag_eval_json(bag: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(binary("egtqc"))
        .args(["bag", "eval", "--json"])
        .args(args)
        .arg(bag)
        .output()
        .expect("run egtqc bag eval");
    assert!(
        out.status.success(),
        "egtqc bag eval {}:\n{}",
        bag.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("bag eval --json prints JSON")
}
