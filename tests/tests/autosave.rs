//! The policy node's autosave and `resume`, with the real binaries: while the node learns
//! from sim_bridge, (a) autosaves appear every `autosave_transitions` stored transitions,
//! each holding exactly a multiple of them; (b) after a SIGKILL of the node, a node
//! restarted with `resume` has the learner of the last autosave (its update count and its
//! buffer); (c) a damaged autosave is refused with an error that says why, set aside, and
//! the node starts from its checkpoint.
//!
//! Needs the workspace binaries (`cargo build --release -p egtqc_node -p sim_bridge -p
//! egtqc_cli --bins`; `cargo xtask test` builds them all).

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use egtqc_core::checkpoint::{self, CheckpointMeta};
use egtqc_summary::PolicySummary;
use egtqc_tests::nodes::{scratch, NodeProcess};
use egtqc_tests::test_domain_id;
use egtqc_tests::victim::{small_checkpoint, Victim};

/// Stored transitions between two autosaves.
const EVERY: u64 = 50;
/// Autosaves the first node writes before it is killed.
const SAVES: u64 = 3;
const STARTUP: Duration = Duration::from_secs(60);

/// The node's arguments: serve `served`, autosave into `autosave` every [`EVERY`]
/// transitions (and never by time), plus `extra` parameters.
fn node_args(served: &Path, autosave: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "--checkpoint",
        &served.display().to_string(),
        "--duration",
        "120",
        "--ros-args",
        "-p",
        &format!("autosave_dir:={}", autosave.display()),
        "-p",
        &format!("autosave_transitions:={EVERY}"),
        "-p",
        "autosave_seconds:=0.0",
    ]
    .iter()
    .map(ToString::to_string)
    .collect();
    for p in extra {
        args.extend(["-p".to_string(), (*p).to_string()]);
    }
    args
}

/// The transition counts the node's autosave log lines report, in order.
fn autosaved_counts(log: &str) -> Vec<u64> {
    log.lines()
        .filter(|l| l.contains("autosave ") && l.contains(" transitions stored"))
        .filter_map(|l| {
            let (_, after) = l.split_once(" s: ")?;
            after.split_whitespace().next()?.parse().ok()
        })
        .collect()
}

/// Waits until `process`'s log satisfies `done`.
fn wait_for_log(process: &NodeProcess, limit: Duration, done: impl Fn(&str) -> bool) {
    let started = Instant::now();
    while !done(&process.logs()) {
        assert!(started.elapsed() < limit, "never came:\n{}", process.logs());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A node restarted with `resume:=true`, not learning, with no bridge to feed it: it runs
/// until its configuration is logged, then exits cleanly with its summary.
fn resumed(served: &Path, autosave: &Path, domain: u16, logs: &Path) -> (PolicySummary, String) {
    let args = node_args(
        served,
        autosave,
        &["resume:=true", "learning:=false", "save_on_exit:=false"],
    );
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let node = NodeProcess::spawn("egtqc_node", &args, domain, logs);
    wait_for_log(&node, STARTUP, |l| l.contains(" on ROS domain "));
    // A status period, so the learner has posted its numbers.
    std::thread::sleep(Duration::from_secs(1));
    let exit = node.terminate(Duration::from_secs(30));
    assert!(exit.status.success(), "{exit:?}");
    (exit.policy_summary(), exit.stderr)
}

fn meta(dir: &Path) -> CheckpointMeta {
    checkpoint::load(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .meta
}

#[test]
fn autosaves_come_at_the_interval_resume_after_sigkill_and_a_damaged_one_is_refused() {
    let domain = test_domain_id(77);
    let tmp = scratch("autosave");
    let dir = tmp.path();
    let served = small_checkpoint(&dir.join("served"), 1);
    let served_meta = meta(&served);
    let autosave = dir.join("autosave");

    // (a) Learning from the bridge, autosaving every EVERY transitions.
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "pendulum",
            "--duration",
            "120",
            "--ros-args",
            "-p",
            "real_time_factor:=4.0",
        ],
        domain,
        &dir.join("bridge"),
    );
    let args = node_args(&served, &autosave, &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut node = Victim::spawn("egtqc_node", &args, &[], domain, &dir.join("first"));
    let started = Instant::now();
    let marker = format!("autosave {SAVES} to");
    assert!(
        node.wait_for_log(&marker, 0, STARTUP),
        "no {SAVES} autosaves:\n{}\nbridge:\n{}",
        node.logs(),
        bridge.logs()
    );
    let counts = autosaved_counts(&node.logs());
    let expected: Vec<u64> = (1..=SAVES).map(|k| k * EVERY).collect();
    assert_eq!(counts[..SAVES as usize], expected[..], "{}", node.logs());
    eprintln!(
        "{SAVES} autosaves in {:.1} s, at {counts:?} transitions",
        started.elapsed().as_secs_f64()
    );

    // (b) SIGKILL, whenever it falls (mid-save included), then the bridge: no transition
    // reaches the restarted node, so what it has is what it loaded, and the transitions its
    // write-ahead log holds past the autosave (tests/write_ahead_log.rs shows those exact).
    std::thread::sleep(Duration::from_millis(150));
    node.kill();
    drop(bridge);
    let saved = meta(&autosave);
    let online = saved
        .online
        .clone()
        .expect("an autosave records its session");
    assert_eq!(online.transitions % EVERY, 0, "{online:?}");
    assert!(online.transitions >= SAVES * EVERY, "{online:?}");
    assert_eq!(online.origin, served_meta.model_checksum);
    assert_eq!(
        saved.replay_len as u64,
        served_meta.replay_len as u64 + online.transitions,
        "the checkpoint's experience and every transition stored (buffer not full)"
    );
    assert!(saved.updates > served_meta.updates, "it learned");
    let (summary, log) = resumed(&served, &autosave, domain, &dir.join("second"));
    assert!(log.contains("resuming from the autosave"), "{log}");
    let replayed = summary.learner.transitions;
    assert_eq!(
        (summary.learner.updates, summary.learner.buffer_size),
        (saved.updates, saved.replay_len as u64 + replayed),
        "the autosave's learner, its buffer and the log's transitions:\n{log}"
    );
    assert!(summary.learner.autosave.replayed_events >= replayed);
    assert!(
        replayed < EVERY,
        "the log holds less than an interval past the autosave"
    );
    assert_eq!(summary.learner.autosave.autosaves, 0, "nothing new to save");
    eprintln!(
        "resumed after SIGKILL: {} updates, {} in the buffer, {} transitions stored before, \
         {replayed} replayed from the write-ahead log",
        saved.updates, saved.replay_len, online.transitions
    );

    // (c) A damaged autosave: refused, set aside, and the node starts from its checkpoint.
    let replay = resolved(&autosave).join(checkpoint::REPLAY_FILE);
    let mut bytes = fs::read(&replay).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    fs::write(&replay, bytes).unwrap();
    let (summary, log) = resumed(&served, &autosave, domain, &dir.join("third"));
    assert!(
        log.contains("refusing the autosave") && log.contains("checksum mismatch"),
        "{log}"
    );
    assert!(log.contains("starting from the checkpoint"), "{log}");
    assert_eq!(
        (summary.learner.updates, summary.learner.buffer_size),
        (served_meta.updates, served_meta.replay_len as u64),
        "the checkpoint's learner and buffer:\n{log}"
    );
    let aside = fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            let name = name.to_string_lossy();
            name.starts_with("autosave.refused-") && !name.ends_with(".wal")
        })
        .count();
    if autosave.exists() || aside > 0 {
        // (Unless the kill fell between a save's two renames: the autosave is then the
        // previous one, set aside by the save, which the next save puts back.)
        assert_eq!(aside, 1, "the refused autosave is kept aside");
        assert!(!autosave.exists());
    }
}

/// The folder a reader of checkpoint `dir` gets: `dir`, or the previous checkpoint an
/// interrupted save set aside beside it.
fn resolved(dir: &Path) -> std::path::PathBuf {
    if dir.exists() {
        return dir.to_path_buf();
    }
    let prefix = format!("{}.old-", dir.file_name().unwrap().to_string_lossy());
    fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&prefix)
        })
        .unwrap_or_else(|| panic!("{} is missing", dir.display()))
}
