//! Who is training a run: the marker `sweep.pid` names a process and its host; a process of
//! this host is looked up in `/proc`, one on another host (a Slurm array task on a compute
//! node, seen from the login node) by asking Slurm whether its job is still queued or running.
//! Where neither can tell, the run counts as running: a run is never declared dead only
//! because its pid is not a process of this host.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;

use super::layout::RunMarker;
use super::slurm;

/// This host's name (the kernel's; `HOSTNAME` elsewhere), as markers record it.
pub fn this_host() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "localhost".to_string())
}

/// The Slurm job this process runs in, from the variables Slurm sets: `<array job>_<task>`
/// in an array task, else the job id; None outside Slurm.
pub fn slurm_job_of_env(var: impl Fn(&str) -> Option<String>) -> Option<String> {
    match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID")) {
        (Some(array), Some(task)) => Some(format!("{array}_{task}")),
        _ => var("SLURM_JOB_ID"),
    }
}

/// The marker of `pid`, a training process started by this process.
pub fn marker_for(pid: u32) -> RunMarker {
    RunMarker {
        pid,
        host: Some(this_host()),
        slurm_job: slurm_job_of_env(|k| std::env::var(k).ok().filter(|v| !v.is_empty())),
    }
}

/// Whether `pid` is a live `egtqc` process of this host writing into `dir` (Linux: its
/// command line names the folder; elsewhere a marker counts as live).
fn pid_alive(pid: u32, dir: &Path) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    let Ok(cmdline) = fs::read(format!("/proc/{pid}/cmdline")) else {
        return false;
    };
    let dir = fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    cmdline
        .split(|&b| b == 0)
        .any(|arg| Path::new(&*String::from_utf8_lossy(arg)) == dir)
}

/// Tells whether markers name live processes; asks Slurm at most once per array job.
pub struct Liveness<Q = fn(&[String]) -> Option<BTreeSet<String>>> {
    host: String,
    /// The queued or running tasks of array jobs (None: Slurm could not be asked).
    queue: Q,
    asked: RefCell<BTreeMap<String, Option<BTreeSet<String>>>>,
}

impl Liveness {
    /// Liveness on this host, asking this host's `squeue`.
    pub fn here() -> Self {
        Self::new(this_host(), slurm::active_tasks)
    }
}

impl<Q: Fn(&[String]) -> Option<BTreeSet<String>>> Liveness<Q> {
    /// Liveness as seen from `host`, with `queue` answering which tasks of the given array
    /// jobs are queued or running.
    pub fn new(host: String, queue: Q) -> Self {
        Self {
            host,
            queue,
            asked: RefCell::new(BTreeMap::new()),
        }
    }

    /// Whether the process of `marker` is training the run in `dir`: by its pid on this host;
    /// on another host by its Slurm job, and if it has none (or Slurm cannot be asked), yes.
    pub fn alive(&self, marker: &RunMarker, dir: &Path) -> bool {
        if marker.is_on(&self.host) {
            return pid_alive(marker.pid, dir);
        }
        let (Some(job), Some(array)) = (&marker.slurm_job, marker.slurm_array_job()) else {
            return true;
        };
        let mut asked = self.asked.borrow_mut();
        let tasks = asked
            .entry(array.to_string())
            .or_insert_with(|| (self.queue)(&[array.to_string()]));
        tasks.as_ref().is_none_or(|t| t.contains(job))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_of_other_hosts_are_judged_by_their_slurm_job() {
        let calls = RefCell::new(0);
        let queue = |jobs: &[String]| {
            *calls.borrow_mut() += 1;
            match jobs[0].as_str() {
                "4711" => Some(BTreeSet::from(["4711_1".to_string()])),
                _ => None,
            }
        };
        let live = Liveness::new("login1".into(), queue);
        let m = |host: &str, job: Option<&str>| RunMarker {
            pid: u32::MAX,
            host: Some(host.into()),
            slurm_job: job.map(Into::into),
        };
        let dir = Path::new("/nonexistent");
        assert!(live.alive(&m("node07", Some("4711_1")), dir));
        assert!(!live.alive(&m("node07", Some("4711_2")), dir));
        // Slurm cannot tell about job 815: the run counts as running.
        assert!(live.alive(&m("node07", Some("815_0")), dir));
        // Another host without Slurm: nothing here can tell, so it runs.
        assert!(live.alive(&m("node07", None), dir));
        // This host: its pid decides, whatever the job (no process has pid u32::MAX).
        assert!(!live.alive(&m("login1", Some("4711_1")), dir));
        assert!(!live.alive(&RunMarker::default(), dir));
        assert_eq!(*calls.borrow(), 2, "one question per array job");
    }

    /// A lookup in `vars`.
    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn the_slurm_job_comes_from_slurms_variables() {
        let array = [
            ("SLURM_JOB_ID", "4713"),
            ("SLURM_ARRAY_JOB_ID", "4711"),
            ("SLURM_ARRAY_TASK_ID", "2"),
        ];
        assert_eq!(slurm_job_of_env(env(&array)).as_deref(), Some("4711_2"));
        assert_eq!(
            slurm_job_of_env(env(&[("SLURM_JOB_ID", "815")])).as_deref(),
            Some("815")
        );
        assert_eq!(slurm_job_of_env(env(&[])), None);
    }

    #[test]
    fn a_process_naming_the_folder_is_alive() {
        let dir = tempfile::tempdir().unwrap();
        let run = fs::canonicalize(dir.path()).unwrap();
        // `sh -c 'sleep 30' RUN`: a process whose command line names the folder.
        let mut child = std::process::Command::new("sh")
            .args(["-c", "sleep 30"])
            .arg(&run)
            .spawn()
            .unwrap();
        let marker = marker_for(child.id());
        assert_eq!(marker.host.as_deref(), Some(this_host().as_str()));
        let live = Liveness::here();
        // Until the child has exec'd, its command line is this test's.
        let started = std::time::Instant::now();
        while !live.alive(&marker, &run) && started.elapsed().as_secs() < 5 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let seen = live.alive(&marker, &run);
        let elsewhere = live.alive(&marker, Path::new("/nonexistent/run"));
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(seen && !elsewhere);
        assert!(
            !live.alive(&marker, &run),
            "a process that ended is not alive"
        );
    }
}
