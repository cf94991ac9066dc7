//! A workspace binary run as the target of a fault: started with extra environment (the
//! hidden `EGTQC_FAULT_*` hooks), watched through its log file, measured (`VmRSS`), and
//! killed with SIGKILL, the way a crash or the OOM killer ends a process.

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use crate::nodes::{read, train_checkpoint, Logs, NodeProcess};

/// A running binary whose stdout and stderr go to files in its log folder (a
/// [`NodeProcess`] whose logs are appended to, with the fault tests' ways of ending it).
pub struct Victim {
    process: NodeProcess,
}

impl Victim {
    /// Starts `binary(name) args` on ROS domain `domain_id` with the extra environment `env`,
    /// logging (at the binary's default level) to `log_dir/<name>.{stdout,stderr}`, appended
    /// so that the logs of successive processes stay.
    ///
    /// # Panics
    /// When it cannot be started.
    pub fn spawn(
        name: &str,
        args: &[&str],
        env: &[(&str, &str)],
        domain_id: u16,
        log_dir: &Path,
    ) -> Self {
        let process = NodeProcess::start(name, args, env, domain_id, log_dir, Logs::Append);
        Self { process }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.process.child.as_ref().expect("running").id()
    }

    /// The stderr so far.
    pub fn logs(&self) -> String {
        self.process.logs()
    }

    /// The stdout so far.
    pub fn stdout(&self) -> String {
        read(&self.process.stdout)
    }

    /// Waits up to `limit` for a line of its stderr containing `text` written after byte
    /// `from` of the log; false when it does not come (or the process ends first).
    pub fn wait_for_log(&mut self, text: &str, from: usize, limit: Duration) -> bool {
        let started = Instant::now();
        while started.elapsed() < limit {
            let log = self.logs();
            if log.get(from..).is_some_and(|l| l.contains(text)) {
                return true;
            }
            if !self.running() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    /// The length of its stderr log now (for [`Victim::wait_for_log`]).
    pub fn log_len(&self) -> usize {
        self.logs().len()
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.process.running()
    }

    /// Its resident memory (`VmRSS` of /proc/<pid>/status), in KiB.
    pub fn rss_kib(&self) -> Option<u64> {
        rss_kib(self.pid())
    }

    /// SIGKILL, then reaped; returns how it ended.
    pub fn kill(mut self) -> ExitStatus {
        let mut child = self.process.child.take().expect("running");
        let _ = child.kill();
        child.wait().expect("wait after SIGKILL")
    }

    /// SIGTERM and up to `limit` for a clean exit (SIGKILL after, and a panic).
    pub fn terminate(mut self, limit: Duration) -> ExitStatus {
        let mut child = self.process.child.take().expect("running");
        let pid = nix::unistd::Pid::from_raw(child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let started = Instant::now();
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                return status;
            }
            if started.elapsed() > limit {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "{} did not exit within {limit:?} of SIGTERM\nstderr:\n{}",
                    self.process.name,
                    self.process.logs()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// `VmRSS` of process `pid` in KiB.
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Trains a small Pendulum checkpoint (2×32 networks, 400 steps, a second or so) with
/// `egtqc train` into `dir/checkpoint`, with `seed`.
///
/// # Panics
/// When training fails.
pub fn small_checkpoint(dir: &Path, seed: u64) -> PathBuf {
    std::fs::create_dir_all(dir).expect("run folder");
    let run_file = dir.join("run.toml");
    std::fs::write(
        &run_file,
        format!(
            "[train]\ntask = \"pendulum\"\nsteps = 400\nseed = {seed}\nlearning_starts = 100\n\
             eval_interval = 400\neval_episodes = 1\nlog_interval = 100\n\
             checkpoint_interval = 0\nbuffer_size = 1000\n\n[learner]\n\
             actor_hidden = [32, 32]\ncritic_hidden = [32, 32]\nbatch_size = 32\natoms = 5\n"
        ),
    )
    .expect("run file");
    train_checkpoint(dir, &["--config".as_ref(), run_file.as_os_str()])
}
