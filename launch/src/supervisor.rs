//! Runs the nodes of a launch and stops them together.
//!
//! Policy (documented in `launch_configs/README.md`):
//! - every child runs in its own process group, so a terminal's Ctrl-C reaches only the
//!   launcher, which forwards SIGINT/SIGTERM to each group;
//! - each stdout/stderr line of a child is printed as `[label] line` on one output stream;
//! - a child that exits 0 ends quietly and the rest go on; a child that exits non-zero (or is
//!   killed by a signal) stops the launch: the others get SIGINT, and whatever is still
//!   running after the grace period gets SIGKILL. `respawn: true` children are restarted
//!   instead (after `respawn_delay`) and never stop the launch;
//! - a second SIGINT/SIGTERM while stopping sends SIGKILL at once;
//! - exit code: 0 when every child exited 0; the first failing child's code (128+signal when
//!   it died of a signal) when one failed; 128+signal (130 for Ctrl-C, 143 for SIGTERM) when
//!   the launcher was interrupted and every child stopped cleanly (exit 0, or died of / exited
//!   with 128+ the forwarded signal), else the first unclean child's code.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use tracing::{info, warn};

use crate::command::NodeCommand;
use crate::error::LaunchError;

/// The shared output stream that children's lines go to.
pub type Output = Arc<Mutex<Box<dyn Write + Send>>>;

/// How long the children get between SIGINT and SIGKILL, by default.
pub const DEFAULT_GRACE: Duration = Duration::from_secs(5);

/// How often exits are polled; also the longest a signal waits to be forwarded.
const POLL: Duration = Duration::from_millis(20);

/// How long output readers may take to drain after the last child exited (a grandchild
/// that kept the pipe open must not hang the launcher).
const DRAIN: Duration = Duration::from_secs(1);

#[derive(Debug, Clone)]
pub struct SupervisorOptions {
    pub grace: Duration,
}

impl Default for SupervisorOptions {
    fn default() -> Self {
        SupervisorOptions {
            grace: DEFAULT_GRACE,
        }
    }
}

/// How one child ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChildExit {
    pub label: String,
    /// Exit code, or 128+signal.
    pub code: i32,
    /// True when the launcher had to SIGKILL it.
    pub killed: bool,
}

/// The result of a launch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    /// The launcher's exit code (see the module doc).
    pub code: i32,
    /// The last exit of each child, in launch order.
    pub children: Vec<ChildExit>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reason {
    Failed(usize),
    Signal(i32),
    SpawnFailed,
}

struct Stopping {
    reason: Reason,
    deadline: Instant,
    killed: bool,
}

struct Slot<'a> {
    node: &'a NodeCommand,
    label: String,
    child: Option<Child>,
    pid: Option<i32>,
    exit: Option<ChildExit>,
    respawn_at: Option<Instant>,
}

/// Starts every node and supervises them until all have ended.
pub fn run(
    nodes: &[NodeCommand],
    options: &SupervisorOptions,
    out: Output,
) -> Result<Outcome, LaunchError> {
    let mut signals = Signals::new([SIGINT, SIGTERM]).map_err(LaunchError::Signals)?;
    let signal_handle = signals.handle();
    let (sig_tx, sig_rx) = mpsc::channel();
    let signal_thread = thread::spawn(move || {
        for sig in signals.forever() {
            if sig_tx.send(sig).is_err() {
                break;
            }
        }
    });
    let result = supervise(nodes, options, out, &sig_rx);
    signal_handle.close();
    let _ = signal_thread.join();
    result
}

fn supervise(
    nodes: &[NodeCommand],
    options: &SupervisorOptions,
    out: Output,
    signals: &Receiver<i32>,
) -> Result<Outcome, LaunchError> {
    let labels = unique_labels(nodes);
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let mut readers = 0usize;
    let mut slots: Vec<Slot> = nodes
        .iter()
        .zip(labels)
        .map(|(node, label)| Slot {
            node,
            label,
            child: None,
            pid: None,
            exit: None,
            respawn_at: None,
        })
        .collect();
    let mut stopping: Option<Stopping> = None;
    let mut spawn_error = None;

    for slot in &mut slots {
        match spawn(slot, &out, &done_tx) {
            Ok(n) => readers += n,
            Err(e) => {
                spawn_error = Some(e);
                break;
            }
        }
    }
    if spawn_error.is_some() {
        stopping = Some(begin_stop(
            &slots,
            Reason::SpawnFailed,
            Signal::SIGINT,
            options.grace,
        ));
    }

    loop {
        match signals.recv_timeout(POLL) {
            Ok(sig) => {
                let signal = Signal::try_from(sig).unwrap_or(Signal::SIGINT);
                match &stopping {
                    None => {
                        info!("received {signal}, stopping all nodes");
                        stopping = Some(begin_stop(
                            &slots,
                            Reason::Signal(sig),
                            signal,
                            options.grace,
                        ));
                    }
                    Some(_) => {
                        warn!("received {signal} again, killing all nodes");
                        kill_all(&slots, Signal::SIGKILL);
                        if let Some(s) = &mut stopping {
                            s.killed = true;
                        }
                    }
                }
            }
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {}
        }

        let now = Instant::now();
        for i in 0..slots.len() {
            let Some(status) = poll_exit(&mut slots[i]) else {
                continue;
            };
            let killed = stopping.as_ref().is_some_and(|s| s.killed);
            let exit = ChildExit {
                label: slots[i].label.clone(),
                code: exit_code(status),
                killed: killed && status.signal() == Some(libc_sigkill()),
            };
            if exit.code == 0 {
                info!("[{}] process has finished cleanly", exit.label);
            } else {
                warn!("[{}] process has died, exit code {}", exit.label, exit.code);
            }
            let failed = exit.code != 0;
            slots[i].exit = Some(exit);
            if stopping.is_none() {
                if slots[i].node.respawn {
                    slots[i].respawn_at = Some(now + slots[i].node.respawn_delay);
                } else if failed {
                    stopping = Some(begin_stop(
                        &slots,
                        Reason::Failed(i),
                        Signal::SIGINT,
                        options.grace,
                    ));
                }
            }
        }

        for slot in &mut slots {
            if slot.respawn_at.is_some_and(|t| t <= now) && stopping.is_none() {
                slot.respawn_at = None;
                info!("[{}] respawning", slot.label);
                match spawn(slot, &out, &done_tx) {
                    Ok(n) => readers += n,
                    Err(e) => {
                        spawn_error = Some(e);
                    }
                }
            }
        }
        if spawn_error.is_some() && stopping.is_none() {
            stopping = Some(begin_stop(
                &slots,
                Reason::SpawnFailed,
                Signal::SIGINT,
                options.grace,
            ));
        }

        let running = slots.iter().any(|s| s.child.is_some());
        let pending = stopping.is_none() && slots.iter().any(|s| s.respawn_at.is_some());
        if !running && !pending {
            break;
        }
        if let Some(s) = &mut stopping {
            if !s.killed && now >= s.deadline {
                warn!(
                    "nodes still running {:.1} s after SIGINT/SIGTERM, sending SIGKILL",
                    options.grace.as_secs_f64()
                );
                kill_all(&slots, Signal::SIGKILL);
                s.killed = true;
            }
        }
    }

    drop(done_tx);
    let drain_until = Instant::now() + DRAIN;
    for _ in 0..readers {
        let left = drain_until.saturating_duration_since(Instant::now());
        if done_rx.recv_timeout(left).is_err() {
            break;
        }
    }
    if let Ok(mut w) = out.lock() {
        let _ = w.flush();
    }
    if let Some(e) = spawn_error {
        return Err(e);
    }
    let children: Vec<ChildExit> = slots.iter().filter_map(|s| s.exit.clone()).collect();
    let code = launcher_code(stopping.map(|s| s.reason), &slots);
    Ok(Outcome { code, children })
}

fn libc_sigkill() -> i32 {
    Signal::SIGKILL as i32
}

/// The launcher's exit code from why it stopped and how the children ended.
fn launcher_code(reason: Option<Reason>, slots: &[Slot]) -> i32 {
    match reason {
        None => 0,
        Some(Reason::SpawnFailed) => 1,
        Some(Reason::Failed(i)) => slots[i].exit.as_ref().map_or(1, |e| e.code),
        Some(Reason::Signal(sig)) => {
            let clean = |e: &ChildExit| {
                !e.killed
                    && (e.code == 0 || e.code == 128 + sig || e.code == 128 + Signal::SIGINT as i32)
            };
            slots
                .iter()
                .filter_map(|s| s.exit.as_ref())
                .find(|e| !clean(e))
                .map_or(128 + sig, |e| e.code)
        }
    }
}

/// Labels as given, with `-2`, `-3`, ... added to repeats so every line says whose it is.
fn unique_labels(nodes: &[NodeCommand]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for n in nodes {
        let mut label = n.label.clone();
        let mut k = 2;
        while out.contains(&label) {
            label = format!("{}-{k}", n.label);
            k += 1;
        }
        out.push(label);
    }
    out
}

/// Starts a slot's process in its own process group, with readers that prefix its lines.
/// Returns the number of reader threads started.
fn spawn(slot: &mut Slot, out: &Output, done: &Sender<()>) -> Result<usize, LaunchError> {
    let node = slot.node;
    let mut child = Command::new(&node.program)
        .args(&node.args)
        .envs(node.env.iter().map(|(k, v)| (k, v)))
        // Python nodes would otherwise hold their output in a block buffer.
        .env("PYTHONUNBUFFERED", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .map_err(|source| LaunchError::Spawn {
            node: slot.label.clone(),
            program: node.program.clone(),
            source,
        })?;
    let pid = child.id();
    info!("[{}] process started with pid [{pid}]", slot.label);
    let mut readers = 0;
    if let Some(stdout) = child.stdout.take() {
        prefix_lines(stdout, slot.label.clone(), out.clone(), done.clone());
        readers += 1;
    }
    if let Some(stderr) = child.stderr.take() {
        prefix_lines(stderr, slot.label.clone(), out.clone(), done.clone());
        readers += 1;
    }
    slot.pid = i32::try_from(pid).ok();
    slot.child = Some(child);
    slot.exit = None;
    Ok(readers)
}

/// Copies `stream` to `out` line by line as `[label] line`, each line written whole.
fn prefix_lines(stream: impl Read + Send + 'static, label: String, out: Output, done: Sender<()>) {
    thread::spawn(move || {
        let mut reader = BufReader::new(stream);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match reader.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    let text = String::from_utf8_lossy(&buf);
                    let line = text.trim_end_matches(['\n', '\r']);
                    if let Ok(mut w) = out.lock() {
                        let _ = writeln!(w, "[{label}] {line}");
                        let _ = w.flush();
                    }
                }
            }
        }
        let _ = done.send(());
    });
}

/// Reaps a slot's child if it has exited.
fn poll_exit(slot: &mut Slot) -> Option<ExitStatus> {
    let child = slot.child.as_mut()?;
    match child.try_wait() {
        Ok(Some(status)) => {
            slot.child = None;
            Some(status)
        }
        Ok(None) => None,
        Err(e) => {
            warn!("[{}] cannot wait for process: {e}", slot.label);
            slot.child = None;
            Some(ExitStatus::from_raw(1 << 8))
        }
    }
}

fn begin_stop(slots: &[Slot], reason: Reason, signal: Signal, grace: Duration) -> Stopping {
    signal_running(slots, signal);
    Stopping {
        reason,
        deadline: Instant::now() + grace,
        killed: false,
    }
}

/// Sends `signal` to the process group of every child still running.
fn signal_running(slots: &[Slot], signal: Signal) {
    for slot in slots.iter().filter(|s| s.child.is_some()) {
        if let Some(pid) = slot.pid {
            if let Err(e) = killpg(Pid::from_raw(pid), signal) {
                warn!("[{}] cannot send {signal}: {e}", slot.label);
            }
        }
    }
}

/// Sends `signal` to every child's process group, also those whose leader has exited, so
/// that no grandchild outlives the launch.
fn kill_all(slots: &[Slot], signal: Signal) {
    for pid in slots.iter().filter_map(|s| s.pid) {
        let _ = killpg(Pid::from_raw(pid), signal);
    }
}

/// Exit code, or 128+signal as a shell reports it.
pub fn exit_code(status: ExitStatus) -> i32 {
    status
        .code()
        .or_else(|| status.signal().map(|s| 128 + s))
        .unwrap_or(1)
}
