//! A full disk, while recording a bag and while `egtqc train` writes a checkpoint: the writer
//! stops with an error that names the file and the cause, the bag keeps every chunk closed
//! before the disk filled (it opens and decodes), and the checkpoint that was current before
//! the failed save is still the current one, byte for byte, with no staging folder left; once
//! there is room again the run resumes from it.
//!
//! The room is a tmpfs of a few pages mounted on a scratch folder when this process may mount
//! (root; the error is then `ENOSPC`), else `RLIMIT_FSIZE` on the writing process (each file it
//! writes is capped, `SIGXFSZ` ignored, so writes fail with `EFBIG`: the same error path).
//! `EGTQC_FULL_DISK=fsize` picks the second where both are possible.

use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use egtqc_bag::{BagReader, QosSummary, Recorder, RecorderOptions, WriterOptions};
use egtqc_core::checkpoint;
use egtqc_msgs::{Header, JointState, Time};

mod common;
use common::text;

/// The errors a write to a full disk (tmpfs) or past the file size limit gives.
const FULL: [&str; 2] = ["No space left on device", "File too large"];

/// How a [`Room`] is limited.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Limit {
    /// A tmpfs of that many bytes is mounted on the folder.
    Tmpfs,
    /// Processes given [`Room::limit`] may write no file past that many bytes.
    FileSize,
}

/// A scratch folder with room for `bytes`, unmounted (when mounted) and deleted on drop.
struct Room {
    dir: PathBuf,
    how: Limit,
    bytes: u64,
    _tmp: tempfile::TempDir,
}

impl Room {
    fn new(name: &str, bytes: u64) -> Self {
        let tmp = tempfile::Builder::new()
            .prefix(&format!("egtqc-full-disk-{name}-"))
            .tempdir()
            .unwrap();
        let dir = tmp.path().join("room");
        fs::create_dir(&dir).unwrap();
        let forced = std::env::var("EGTQC_FULL_DISK").is_ok_and(|v| v == "fsize");
        let how = if !forced && mount_tmpfs(&dir, bytes, false) {
            Limit::Tmpfs
        } else {
            Limit::FileSize
        };
        Self {
            dir,
            how,
            bytes,
            _tmp: tmp,
        }
    }

    /// `cmd` writes within this room's limit.
    #[allow(unsafe_code)] // `pre_exec`, see its SAFETY comment
    fn limit(&self, cmd: &mut Command) {
        if self.how == Limit::FileSize {
            let bytes = self.bytes;
            // SAFETY: the closure runs in the forked child before exec and only makes two
            // async-signal-safe system calls (setrlimit, signal); it allocates nothing.
            unsafe {
                cmd.pre_exec(move || {
                    let lim = libc::rlimit {
                        rlim_cur: bytes,
                        rlim_max: bytes,
                    };
                    if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                    Ok(())
                });
            }
        }
    }

    /// Makes room: a bigger tmpfs, or no more limit for the processes started after.
    fn grow(&mut self) {
        match self.how {
            Limit::Tmpfs => assert!(mount_tmpfs(&self.dir, 64 << 20, true), "remount"),
            Limit::FileSize => self.bytes = libc::RLIM_INFINITY,
        }
    }
}

impl Drop for Room {
    fn drop(&mut self) {
        if self.how == Limit::Tmpfs {
            let _ = Command::new("umount").arg(&self.dir).status();
        }
    }
}

/// Mounts (or remounts) a tmpfs of `bytes` on `dir`; false when not permitted.
fn mount_tmpfs(dir: &Path, bytes: u64, remount: bool) -> bool {
    let mut options = format!("size={bytes},mode=0700");
    if remount {
        options.insert_str(0, "remount,");
    }
    Command::new("mount")
        .args(["-t", "tmpfs", "-o", &options, "egtqc-full-disk"])
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Whether this process may mount a tmpfs (and [`Room`]s will be ones).
fn tmpfs_permitted() -> bool {
    Room::new("probe", 4096).how == Limit::Tmpfs
}

fn says_full(err: &str) -> bool {
    FULL.iter().any(|f| err.contains(f))
}

/// Every file of `dir` by name, with its bytes.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<_> = fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                fs::read(&p).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

fn run_file(steps: u64) -> String {
    format!(
        r#"[train]
task = "pendulum"
steps = {steps}
seed = 3
threads = 1
learning_starts = 100
eval_interval = {steps}
eval_episodes = 1
log_interval = 100
checkpoint_interval = 200
buffer_size = 1000

[learner]
actor_hidden = [32, 32]
critic_hidden = [32, 32]
batch_size = 32
atoms = 5
"#
    )
}

fn train(run_file: &Path, out: &Path, resume: bool) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_egtqc"));
    cmd.arg("train")
        .arg("--config")
        .arg(run_file)
        .arg("--out")
        .arg(out)
        .arg("--no-progress")
        .env("RUST_LOG", "warn");
    if resume {
        cmd.arg("--resume");
    }
    cmd
}

/// Round up to whole 4 KiB pages, what a file takes on a tmpfs.
fn pages(bytes: u64) -> u64 {
    bytes.div_ceil(4096) * 4096
}

#[test]
fn a_full_disk_during_a_checkpoint_keeps_the_previous_one_current() {
    let started = Instant::now();
    // The run to step 200 with room to spare, to learn how big its files are.
    let probe = tempfile::Builder::new()
        .prefix("egtqc-full-disk-probe-")
        .tempdir()
        .unwrap();
    let short = probe.path().join("run200.toml");
    fs::write(&short, run_file(200)).unwrap();
    let first = probe.path().join("run");
    let o = train(&short, &first, false).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let ckpt = files(&first.join("checkpoint"));
    let model = ckpt
        .iter()
        .find(|(n, _)| n == "model.safetensors")
        .map(|(_, b)| b.len() as u64)
        .expect("model.safetensors");
    let used: u64 = fs::read_dir(&first)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| pages(fs::metadata(p).unwrap().len()))
        .sum::<u64>()
        + ckpt.iter().map(|(_, b)| pages(b.len() as u64)).sum::<u64>();

    // Room for what is there and half a new model (tmpfs), or files of half a model: the
    // next save, at step 400, fails on its first file either way.
    let bytes = if tmpfs_permitted() {
        used + pages(model / 2) + 4096
    } else {
        model / 2
    };
    let mut room = Room::new("checkpoint", bytes);
    let run = room.dir.join("run");
    let copied = Command::new("cp")
        .arg("-a")
        .arg(&first)
        .arg(&run)
        .status()
        .unwrap();
    assert!(copied.success(), "cp -a");

    let mut cmd = train(&short, &run, true);
    cmd.args(["--steps", "400"]);
    room.limit(&mut cmd);
    let o = cmd.output().unwrap();
    let err = text(&o.stderr);
    assert!(!o.status.success(), "the save at 400 did not fail:\n{err}");
    assert!(
        says_full(&err) && err.contains("checkpoint"),
        "not a clear error:\n{err}"
    );
    let left: Vec<String> = fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("checkpoint."))
        .collect();
    assert!(left.is_empty(), "left beside the checkpoint: {left:?}");
    let current = run.join("checkpoint");
    assert_eq!(files(&current), ckpt, "the current checkpoint changed");
    checkpoint::load(&current).expect("the current checkpoint loads");
    let meta = checkpoint::load_meta(&current).unwrap();
    assert_eq!(meta.progress.map(|p| p.step), Some(200));

    // With room again, the run goes on from that checkpoint to the end.
    room.grow();
    let mut cmd = train(&short, &run, true);
    cmd.args(["--steps", "400"]);
    room.limit(&mut cmd);
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let meta = checkpoint::load_meta(&current).unwrap();
    assert_eq!(meta.progress.map(|p| p.step), Some(400));
    eprintln!(
        "checkpoint, {:?} of {bytes} bytes: `{}`; checkpoint 200 kept, resumed to 400; {:.1} s",
        room.how,
        err.split_whitespace().collect::<Vec<_>>().join(" "),
        started.elapsed().as_secs_f64()
    );
}

/// The child of [`a_full_disk_while_recording_keeps_the_closed_chunks`]: records
/// `JointState`s through a [`Recorder`] (what the nodes use) until it stops, and prints why.
fn recording_child(dir: &Path) {
    let recorder = Recorder::create(
        dir,
        RecorderOptions {
            writer: WriterOptions {
                chunk_size: 4096,
                compress: false,
                ..Default::default()
            },
            ..Default::default()
        },
    )
    .unwrap();
    let topic = recorder
        .add_topic::<JointState>("/joint_states", QosSummary::default())
        .unwrap();
    let limit = Instant::now() + Duration::from_secs(30);
    for i in 0u64.. {
        let msg = JointState {
            header: Header::new(Time::from_nanos(i), "base"),
            name: vec!["j0".into(), "j1".into()],
            position: vec![i as f64, -(i as f64)],
            velocity: vec![0.5; 2],
            effort: vec![],
        };
        if let Err(e) = recorder.record(topic, 1_000 + i, &msg) {
            println!("recorder stopped after {i} messages: {e}");
            break;
        }
        assert!(Instant::now() < limit, "the disk never filled");
        if i % 64 == 0 {
            // Let the writer thread keep up: no message is dropped for a full queue.
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    match recorder.finish() {
        Ok(s) => println!("finished?! {s:?}"),
        Err(e) => println!("finish: {e}"),
    }
}

#[test]
fn a_full_disk_while_recording_keeps_the_closed_chunks() {
    if let Some(dir) = std::env::var_os("EGTQC_FULL_DISK_CHILD") {
        recording_child(Path::new(&dir));
        return;
    }
    let started = Instant::now();
    let bytes = 128 * 1024;
    let room = Room::new("bag", bytes);
    let bag = room.dir.join("bag");
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args([
        "--exact",
        "a_full_disk_while_recording_keeps_the_closed_chunks",
        "--nocapture",
        "--test-threads",
        "1",
    ])
    .env("EGTQC_FULL_DISK_CHILD", &bag);
    room.limit(&mut cmd);
    let o = cmd.output().unwrap();
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", text(&o.stderr));
    let stopped = out
        .lines()
        .find_map(|l| l.find("recorder stopped").map(|at| &l[at..]))
        .unwrap_or_else(|| panic!("the recorder did not stop:\n{out}"));
    assert!(
        says_full(stopped) && stopped.contains(bag.to_str().unwrap()),
        "not a clear error: {stopped}"
    );
    assert!(!out.contains("finished?!"), "{out}");

    let r = BagReader::open(&bag).expect("the bag opens");
    let times: Vec<u64> = r.messages(&[]).map(|m| m.log_time).collect();
    assert!(times.len() > 100, "only {} messages kept", times.len());
    // A prefix of what was recorded, with no gap (the queue never filled: nothing dropped).
    assert!(
        times.iter().zip(1_000..).all(|(t, sent)| *t == sent),
        "not the first {} messages recorded",
        times.len()
    );
    for (m, _) in r.messages(&[]).zip(0..50) {
        let js: JointState = m.decode().expect("a kept message decodes");
        let i = m.log_time - 1_000;
        assert_eq!(js.position, vec![i as f64, -(i as f64)]);
    }
    let file = fs::metadata(r.mcap_path()).unwrap().len();
    let warnings: Vec<String> = r.warnings().iter().map(|w| format!("{w:?}")).collect();
    eprintln!(
        "bag, {:?} of {bytes} bytes: `{}`; {} messages in {} chunks kept of a {file}-byte file, \
         warnings {:?}; {:.1} s",
        room.how,
        stopped,
        times.len(),
        r.chunk_count(),
        warnings,
        started.elapsed().as_secs_f64()
    );
}
