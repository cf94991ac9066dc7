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
use crate::logging::COLOUR_VAR;

/// The shared output stream that children's lines go to.
pub type Output = Arc<Mutex<Box<dyn Write + Send>>>;

/// How long the children get between SIGINT and SIGKILL, by default.
pub const DEFAULT_GRACE: Duration = Duration::from_secs(5);

/// How often exits are polled; also the longest a signal waits to be forwarded.
const POLL: Duration = Duration::from_millis(20);

/// How long output readers may take to drain after the last child exited (a grandchild
/// that kept the pipe open must not hang the launcher).
const DRAIN: Duration = Duration::from_secs(1);

/// How [`run`] stops a launch.
#[derive(Debug, Clone)]
pub struct SupervisorOptions {
    /// Time the children get between SIGINT and SIGKILL when the launch stops.
    pub grace: Duration,
    /// Colour for the children's logs, passed as [`crate::logging::COLOUR_VAR`] unless a
    /// node's `env` sets it; `None` leaves their environment as it is.
    pub colour: Option<bool>,
}

impl Default for SupervisorOptions {
    fn default() -> Self {
        SupervisorOptions {
            grace: DEFAULT_GRACE,
            colour: None,
        }
    }
}

/// How one child ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChildExit {
    /// The child's output label; repeats of a label get `-2`, `-3`, ... appended.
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
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let mut sup = Supervision::new(nodes, options, out, done_tx);
    sup.spawn_all();
    loop {
        match signals.recv_timeout(POLL) {
            Ok(sig) => sup.on_signal(sig),
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {}
        }
        let now = Instant::now();
        sup.reap_exits(now);
        sup.respawn_due(now);
        if !sup.has_work() {
            break;
        }
        sup.kill_after_grace(now);
    }
    sup.finish(done_rx)
}

/// The state of one launch between starting the nodes and the last exit.
struct Supervision<'a> {
    slots: Vec<Slot<'a>>,
    grace: Duration,
    colour: Option<bool>,
    out: Output,
    /// Cloned into every output reader, which signals on it when its stream ends.
    done_tx: Sender<()>,
    /// Output reader threads started (two per spawned child).
    readers: usize,
    stopping: Option<Stopping>,
    /// The last spawn (or respawn) that failed; returned as the launch's error.
    spawn_error: Option<LaunchError>,
}

impl<'a> Supervision<'a> {
    fn new(
        nodes: &'a [NodeCommand],
        options: &SupervisorOptions,
        out: Output,
        done_tx: Sender<()>,
    ) -> Self {
        let slots = nodes
            .iter()
            .zip(unique_labels(nodes))
            .map(|(node, label)| Slot {
                node,
                label,
                child: None,
                pid: None,
                exit: None,
                respawn_at: None,
            })
            .collect();
        Supervision {
            slots,
            grace: options.grace,
            colour: options.colour,
            out,
            done_tx,
            readers: 0,
            stopping: None,
            spawn_error: None,
        }
    }

    /// Starts the nodes in order; the first that cannot start stops the launch (the later
    /// ones are not started).
    fn spawn_all(&mut self) {
        for slot in &mut self.slots {
            match spawn(slot, self.colour, &self.out, &self.done_tx) {
                Ok(n) => self.readers += n,
                Err(e) => {
                    self.spawn_error = Some(e);
                    break;
                }
            }
        }
        if self.spawn_error.is_some() {
            self.begin_stop(Reason::SpawnFailed, Signal::SIGINT);
        }
    }

    fn begin_stop(&mut self, reason: Reason, signal: Signal) {
        self.stopping = Some(begin_stop(&self.slots, reason, signal, self.grace));
    }

    /// A first SIGINT/SIGTERM stops every node; a second one kills them.
    fn on_signal(&mut self, sig: i32) {
        let signal = Signal::try_from(sig).unwrap_or(Signal::SIGINT);
        match &mut self.stopping {
            None => {
                info!("received {signal}, stopping all nodes");
                self.begin_stop(Reason::Signal(sig), signal);
            }
            Some(s) => {
                warn!("received {signal} again, killing all nodes");
                kill_all(&self.slots, Signal::SIGKILL);
                s.killed = true;
            }
        }
    }

    /// Records every child that has exited; schedules respawns, or stops the launch when a
    /// child failed.
    fn reap_exits(&mut self, now: Instant) {
        for i in 0..self.slots.len() {
            let Some(status) = poll_exit(&mut self.slots[i]) else {
                continue;
            };
            let killed = self.stopping.as_ref().is_some_and(|s| s.killed);
            let exit = ChildExit {
                label: self.slots[i].label.clone(),
                code: exit_code(status),
                killed: killed && status.signal() == Some(libc_sigkill()),
            };
            if exit.code == 0 {
                info!("[{}] process has finished cleanly", exit.label);
            } else {
                warn!("[{}] process has died, exit code {}", exit.label, exit.code);
            }
            let failed = exit.code != 0;
            let slot = &mut self.slots[i];
            slot.exit = Some(exit);
            if self.stopping.is_none() {
                if slot.node.respawn {
                    slot.respawn_at = Some(now + slot.node.respawn_delay);
                } else if failed {
                    self.begin_stop(Reason::Failed(i), Signal::SIGINT);
                }
            }
        }
    }

    /// Restarts the children whose respawn time has come (none once stopping); a respawn
    /// that fails stops the launch.
    fn respawn_due(&mut self, now: Instant) {
        for slot in &mut self.slots {
            if slot.respawn_at.is_some_and(|t| t <= now) && self.stopping.is_none() {
                slot.respawn_at = None;
                info!("[{}] respawning", slot.label);
                match spawn(slot, self.colour, &self.out, &self.done_tx) {
                    Ok(n) => self.readers += n,
                    Err(e) => {
                        self.spawn_error = Some(e);
                    }
                }
            }
        }
        if self.spawn_error.is_some() && self.stopping.is_none() {
            self.begin_stop(Reason::SpawnFailed, Signal::SIGINT);
        }
    }

    /// Whether a child still runs or (unless stopping) waits to be respawned.
    fn has_work(&self) -> bool {
        let running = self.slots.iter().any(|s| s.child.is_some());
        let pending = self.stopping.is_none() && self.slots.iter().any(|s| s.respawn_at.is_some());
        running || pending
    }

    /// SIGKILLs everything once the grace period after the stop signal has passed.
    fn kill_after_grace(&mut self, now: Instant) {
        if let Some(s) = &mut self.stopping {
            if !s.killed && now >= s.deadline {
                warn!(
                    "nodes still running {:.1} s after SIGINT/SIGTERM, sending SIGKILL",
                    self.grace.as_secs_f64()
                );
                kill_all(&self.slots, Signal::SIGKILL);
                s.killed = true;
            }
        }
    }

    /// Lets the output readers drain (for at most [`DRAIN`]), flushes the output and says
    /// how the launch ended.
    fn finish(self, done_rx: Receiver<()>) -> Result<Outcome, LaunchError> {
        drop(self.done_tx);
        let drain_until = Instant::now() + DRAIN;
        for _ in 0..self.readers {
            let left = drain_until.saturating_duration_since(Instant::now());
            if done_rx.recv_timeout(left).is_err() {
                break;
            }
        }
        if let Ok(mut w) = self.out.lock() {
            let _ = w.flush();
        }
        if let Some(e) = self.spawn_error {
            return Err(e);
        }
        let children: Vec<ChildExit> = self.slots.iter().filter_map(|s| s.exit.clone()).collect();
        let code = launcher_code(self.stopping.map(|s| s.reason), &self.slots);
        Ok(Outcome { code, children })
    }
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
fn spawn(
    slot: &mut Slot,
    colour: Option<bool>,
    out: &Output,
    done: &Sender<()>,
) -> Result<usize, LaunchError> {
    let node = slot.node;
    let mut command = Command::new(&node.program);
    if let Some(on) = colour {
        command.env(COLOUR_VAR, if on { "1" } else { "0" });
    }
    let mut child = command
        .args(&node.args)
        // A node's own `env` comes last, so a launch file can still set COLOUR_VAR.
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
