//! [`RosPeer`]: runs `tools/ros_peer/peer.py` subcommands and parses their JSON lines.

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::env::{workspace_root, PeerEnv};

/// Why a peer command gave no usable answer.
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    #[error(
        "the ROS 2 peer is not provisioned ({} is missing): run `cargo xtask provision`",
        missing.display()
    )]
    NotProvisioned { missing: PathBuf },
    #[error("could not build the peer's search paths: {0}")]
    BadPath(String),
    #[error("could not create a folder for rclpy's logs: {0}")]
    LogDir(std::io::Error),
    #[error("could not start `peer.py {args}`")]
    Spawn {
        args: String,
        source: std::io::Error,
    },
    #[error("`peer.py {args}` ran past its {timeout:?} limit and was killed\nstdout:\n{stdout}\nstderr:\n{stderr}")]
    Timeout {
        args: String,
        timeout: Duration,
        stdout: String,
        stderr: String,
    },
    #[error("{0}")]
    Failed(Box<FailedRun>),
    #[error("`peer.py {args}` printed a line that is not JSON: {line:?}")]
    BadOutput { args: String, line: String },
    #[error("`peer.py {args}` printed no `{kind}` line\nstdout:\n{stdout}")]
    NoAnswer {
        args: String,
        kind: String,
        stdout: String,
    },
}

/// A `peer.py` run that reported an error or exited unsuccessfully.
#[derive(Debug, thiserror::Error)]
#[error("`peer.py {args}` failed: {message}\nstdout:\n{stdout}\nstderr:\n{stderr}")]
pub struct FailedRun {
    pub args: String,
    /// The `error` of its `{"kind": "error"}` line, else its exit status.
    pub message: String,
    /// The error line as JSON (`missing`, `seen`, ... for `graph`), if there was one.
    pub detail: Option<Value>,
    pub stdout: String,
    pub stderr: String,
}

/// A `peer.py` process running in the background (e.g. an `echo` that must be listening
/// before the Rust side publishes). Killed when dropped.
pub struct PeerProcess {
    args: String,
    /// The environment it was started with, kept so that its log folder outlives it.
    _env: PeerEnv,
    child: Option<Child>,
    stdout: Option<JoinHandle<String>>,
    stderr: Option<JoinHandle<String>>,
    lines: mpsc::Receiver<String>,
    seen: Vec<Value>,
}

impl PeerProcess {
    /// Whether it has exited (without waiting).
    pub fn finished(&mut self) -> bool {
        match self.child.as_mut().map(Child::try_wait) {
            Some(Ok(Some(_))) | None => true,
            Some(Ok(None)) => false,
            Some(Err(_)) => true,
        }
    }

    /// The JSON lines printed so far (parsed), without waiting.
    pub fn lines_so_far(&mut self) -> Result<&[Value], PeerError> {
        while let Ok(line) = self.lines.try_recv() {
            let value = parse_line(&self.args, &line)?;
            self.seen.push(value);
        }
        Ok(&self.seen)
    }

    /// Waits up to `timeout` for it to exit; returns all its JSON lines, or why it failed.
    pub fn wait(mut self, timeout: Duration) -> Result<Vec<Value>, PeerError> {
        let deadline = Instant::now() + timeout;
        let status = loop {
            let Some(child) = self.child.as_mut() else {
                break None;
            };
            match child.try_wait() {
                Ok(Some(status)) => break Some(status),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Ok(None) | Err(_) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    let (stdout, stderr) = self.collect();
                    return Err(PeerError::Timeout {
                        args: self.args.clone(),
                        timeout,
                        stdout,
                        stderr,
                    });
                }
            }
        };
        self.child = None;
        let (stdout, stderr) = self.collect();
        let mut values = Vec::new();
        for line in stdout.lines().filter(|l| !l.trim().is_empty()) {
            values.push(parse_line(&self.args, line)?);
        }
        let error = values
            .iter()
            .find(|v| v.get("kind").and_then(Value::as_str) == Some("error"));
        let ok = status.is_some_and(|s| s.success());
        if error.is_some() || !ok {
            let message = match error.and_then(|e| e.get("error")).and_then(Value::as_str) {
                Some(m) => m.to_string(),
                None => format!("exited with {status:?}"),
            };
            return Err(PeerError::Failed(Box::new(FailedRun {
                args: self.args.clone(),
                message,
                detail: error.cloned(),
                stdout,
                stderr,
            })));
        }
        Ok(values)
    }

    /// The full stdout and stderr, once the pipes have closed.
    fn collect(&mut self) -> (String, String) {
        let join =
            |h: Option<JoinHandle<String>>| h.and_then(|h| h.join().ok()).unwrap_or_default();
        (join(self.stdout.take()), join(self.stderr.take()))
    }
}

impl Drop for PeerProcess {
    fn drop(&mut self) {
        if let Some(child) = self.child.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn parse_line(args: &str, line: &str) -> Result<Value, PeerError> {
    serde_json::from_str(line).map_err(|_| PeerError::BadOutput {
        args: args.to_string(),
        line: line.to_string(),
    })
}

/// The rclpy peer on one ROS domain: each method runs one `peer.py` subcommand.
#[derive(Debug, Clone)]
pub struct RosPeer {
    env: PeerEnv,
    domain_id: u16,
}

/// Extra seconds a subcommand gets on top of its own `--timeout`, for Python and rclpy to
/// start (about 0.5 s here) and shut down.
const STARTUP_SLACK: Duration = Duration::from_secs(15);

impl RosPeer {
    /// The peer of the provisioned venv in this workspace, on `domain_id`.
    pub fn new(domain_id: u16) -> Result<Self, PeerError> {
        Ok(RosPeer {
            env: PeerEnv::new(&workspace_root(), domain_id)?,
            domain_id,
        })
    }

    /// [`RosPeer::new`] for a test or benchmark: the peer, or a panic that says how to
    /// provision it. A missing peer fails rather than skips, so a machine without the venv
    /// never reports the interop tests as passed.
    ///
    /// # Panics
    /// When the venv or the egtqc_msgs build is missing.
    pub fn for_test(domain_id: u16) -> Self {
        Self::new(domain_id).unwrap_or_else(|e| panic!("{e}"))
    }

    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }

    /// The interpreter/script/environment, e.g. to run other rclpy scripts the same way.
    pub fn env(&self) -> &PeerEnv {
        &self.env
    }

    /// Starts `peer.py ARGS` in the background.
    pub fn spawn<S: AsRef<str>>(&self, args: &[S]) -> Result<PeerProcess, PeerError> {
        let args: Vec<String> = args.iter().map(|a| a.as_ref().to_string()).collect();
        let shown = args.join(" ");
        let mut child = self
            .env
            .command(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| PeerError::Spawn {
                args: shown.clone(),
                source,
            })?;
        let (tx, lines) = mpsc::channel();
        let stdout = child.stdout.take().map(|out| {
            std::thread::spawn(move || {
                let mut all = String::new();
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    tracing::debug!(target: "ros_peer", "{line}");
                    let _ = tx.send(line.clone());
                    all.push_str(&line);
                    all.push('\n');
                }
                all
            })
        });
        let stderr = child.stderr.take().map(|mut err| {
            std::thread::spawn(move || {
                let mut all = String::new();
                let _ = err.read_to_string(&mut all);
                all
            })
        });
        Ok(PeerProcess {
            args: shown,
            _env: self.env.clone(),
            child: Some(child),
            stdout,
            stderr,
            lines,
            seen: Vec::new(),
        })
    }

    /// Runs `peer.py ARGS` to completion (killed after `limit`); returns its JSON lines.
    pub fn run<S: AsRef<str>>(&self, args: &[S], limit: Duration) -> Result<Vec<Value>, PeerError> {
        self.spawn(args)?.wait(limit)
    }

    /// `graph`: waits until every node (`/ns/name`), topic and service (`NAME` or
    /// `NAME:TYPE`) is seen, then returns the graph
    /// (`{"nodes", "topics", "services", "node_info", "after_s"}`).
    pub fn graph(
        &self,
        nodes: &[&str],
        topics: &[&str],
        services: &[&str],
        timeout: Duration,
    ) -> Result<Value, PeerError> {
        let mut args = vec!["graph".to_string()];
        for (flag, items) in [
            ("--wait-node", nodes),
            ("--wait-topic", topics),
            ("--wait-service", services),
        ] {
            for item in items {
                args.push(flag.to_string());
                args.push((*item).to_string());
            }
        }
        args.extend(timeout_args(timeout));
        let lines = self.run(&args, timeout + STARTUP_SLACK)?;
        the_line(&args, lines, "graph")
    }

    /// `echo` in the background: `count` messages of `topic`; collect them with
    /// [`RosPeer::messages`] once the Rust side has published.
    pub fn start_echo(
        &self,
        topic: &str,
        type_name: &str,
        count: usize,
        timeout: Duration,
    ) -> Result<PeerProcess, PeerError> {
        let mut args = vec![
            "echo".to_string(),
            topic.to_string(),
            type_name.to_string(),
            "--count".to_string(),
            count.to_string(),
        ];
        args.extend(timeout_args(timeout));
        self.spawn(&args)
    }

    /// The `data` of the `message` lines of a finished `echo`.
    pub fn messages(echo: PeerProcess, limit: Duration) -> Result<Vec<Value>, PeerError> {
        Ok(echo
            .wait(limit)?
            .into_iter()
            .filter(|v| v.get("kind").and_then(Value::as_str) == Some("message"))
            .filter_map(|mut v| v.get_mut("data").map(Value::take))
            .collect())
    }

    /// `call`: waits for `service`, calls it once with `request`; returns the response line
    /// (`{"data", "wait_s", "call_s"}`).
    pub fn call(
        &self,
        service: &str,
        type_name: &str,
        request: &Value,
        timeout: Duration,
    ) -> Result<Value, PeerError> {
        let mut args = vec![
            "call".to_string(),
            service.to_string(),
            type_name.to_string(),
            request.to_string(),
        ];
        args.extend(timeout_args(timeout));
        let lines = self.run(&args, timeout * 2 + STARTUP_SLACK)?;
        the_line(&args, lines, "response")
    }

    /// `pub`: once a subscriber matched, publishes `message` `count` times at `rate_hz`.
    pub fn publish(
        &self,
        topic: &str,
        type_name: &str,
        message: &Value,
        rate_hz: f64,
        count: usize,
        timeout: Duration,
    ) -> Result<Vec<Value>, PeerError> {
        let mut args = vec![
            "pub".to_string(),
            topic.to_string(),
            type_name.to_string(),
            message.to_string(),
            "--rate".to_string(),
            rate_hz.to_string(),
            "--count".to_string(),
            count.to_string(),
        ];
        args.extend(timeout_args(timeout));
        let publishing = Duration::from_secs_f64(count as f64 / rate_hz.max(0.1));
        self.run(&args, timeout + publishing + STARTUP_SLACK)
    }

    /// `param get NODE NAME`: `{"name", "type", "value"}` (`type` as in `ros2 param`:
    /// bool, integer, double, string, ..._array, not_set).
    pub fn param_get(&self, node: &str, name: &str, timeout: Duration) -> Result<Value, PeerError> {
        self.param(&["get", node, name], None, timeout, "param")
    }

    /// `param set NODE NAME VALUE`: `{"successful", "reason"}`. `value` is JSON (its type
    /// picks the parameter type unless `forced_type` names one, e.g. `double`).
    pub fn param_set(
        &self,
        node: &str,
        name: &str,
        value: &Value,
        forced_type: Option<&str>,
        timeout: Duration,
    ) -> Result<Value, PeerError> {
        let v = value.to_string();
        self.param(&["set", node, name, &v], forced_type, timeout, "param_set")
    }

    /// `param list NODE`: the sorted parameter names.
    pub fn param_list(&self, node: &str, timeout: Duration) -> Result<Vec<String>, PeerError> {
        let line = self.param(&["list", node], None, timeout, "param_list")?;
        Ok(line
            .get("names")
            .and_then(Value::as_array)
            .map(|names| {
                names
                    .iter()
                    .filter_map(|n| n.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default())
    }

    fn param(
        &self,
        rest: &[&str],
        forced_type: Option<&str>,
        timeout: Duration,
        kind: &str,
    ) -> Result<Value, PeerError> {
        let mut args = vec!["param".to_string()];
        args.extend(rest.iter().map(|s| s.to_string()));
        if let Some(t) = forced_type {
            args.push("--type".to_string());
            args.push(t.to_string());
        }
        args.extend(timeout_args(timeout));
        let lines = self.run(&args, timeout * 2 + STARTUP_SLACK)?;
        the_line(&args, lines, kind)
    }
}

fn timeout_args(timeout: Duration) -> [String; 2] {
    [
        "--timeout".to_string(),
        format!("{:.3}", timeout.as_secs_f64()),
    ]
}

/// The one line of `kind` among `lines`.
fn the_line(args: &[String], lines: Vec<Value>, kind: &str) -> Result<Value, PeerError> {
    let stdout = lines
        .iter()
        .map(Value::to_string)
        .collect::<Vec<_>>()
        .join("\n");
    lines
        .into_iter()
        .find(|v| v.get("kind").and_then(Value::as_str) == Some(kind))
        .ok_or_else(|| PeerError::NoAnswer {
            args: args.join(" "),
            kind: kind.to_string(),
            stdout,
        })
}
