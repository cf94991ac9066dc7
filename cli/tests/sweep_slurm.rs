//! `egtqc sweep --slurm` against a real single-node Slurm: Debian's `slurm-wlm` and `munge`
//! (installed with apt-get when missing; the test fails, naming what is missing, when they
//! cannot be installed), started by the test in a temporary folder with its own munge key and
//! socket, its controller and node daemon bound to 127.0.0.1 on free ports.
//!
//! A tiny pendulum grid (2 variants × 1 seed, 300 steps) is submitted as one job array and
//! trained by two array tasks; `--status` reads the run folders and the queue; a marker of a
//! run on another host counts as running unless Slurm says its job is over; raising the grid's
//! steps and submitting again resumes both runs from their checkpoints; submitting once more
//! submits nothing. Without `sbatch` on PATH, `--slurm` says so.

use std::fs;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;
use common::text;

static GRID: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    common::tiny_grid("A tiny sweep for the Slurm test.", "[0]", 300, 100, 32)
});

const RUNS: [&str; 2] = ["pendulum/eg-tqc/seed0", "pendulum/tqc-0.98/seed0"];

/// The Slurm and munge programs the test runs.
const PROGRAMS: [&str; 8] = [
    "munged",
    "slurmctld",
    "slurmd",
    "sbatch",
    "squeue",
    "sinfo",
    "scancel",
    "scontrol",
];

/// `prog` on PATH or in the sbin folders (where Debian puts the daemons).
fn find(prog: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin", "/sbin", "/usr/bin"].map(PathBuf::from))
        .map(|d| d.join(prog))
        .find(|p| p.is_file())
}

/// The Slurm and munge programs, installed with apt-get (as root) when one is missing.
fn ensure_slurm() -> Vec<PathBuf> {
    let found = || PROGRAMS.iter().map(|p| find(p)).collect::<Option<Vec<_>>>();
    if let Some(all) = found() {
        return all;
    }
    let missing: Vec<&str> = PROGRAMS.into_iter().filter(|p| find(p).is_none()).collect();
    eprintln!(
        "installing slurm-wlm and munge (missing: {})",
        missing.join(", ")
    );
    let apt = |args: &[&str]| {
        Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdin(Stdio::null())
            .output()
    };
    let install =
        apt(&["update", "-q"]).and_then(|_| apt(&["install", "-y", "-q", "slurm-wlm", "munge"]));
    let why = match install {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!("{}: {}", o.status, tail(&text(&o.stderr), 20))),
        Err(e) => Some(e.to_string()),
    };
    match found() {
        Some(all) => all,
        None => panic!(
            "this test needs Debian's slurm-wlm and munge ({} missing) and could not install \
             them with `apt-get install -y slurm-wlm munge` (it must run as root with Debian's \
             package lists reachable): {}",
            missing.join(", "),
            why.unwrap_or_else(|| "the packages installed, but the programs are not there".into())
        ),
    }
}

/// The last `n` lines of `s`.
fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// A port of 127.0.0.1 that was free a moment ago.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A single-node Slurm (munged, slurmctld, slurmd) in a folder of its own, on 127.0.0.1.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    bin: Vec<PathBuf>,
    daemons: Vec<Child>,
}

impl Cluster {
    /// The path of one of [`PROGRAMS`].
    fn program(&self, name: &str) -> &Path {
        &self.bin[PROGRAMS.iter().position(|p| *p == name).unwrap()]
    }

    /// Starts the daemons in `dir` and waits until the node is idle.
    fn start(dir: &Path, bin: Vec<PathBuf>) -> Self {
        fs::create_dir_all(dir.join("state")).unwrap();
        fs::create_dir_all(dir.join("spool")).unwrap();
        let mut cluster = Self {
            dir: dir.to_path_buf(),
            conf: dir.join("slurm.conf"),
            bin,
            daemons: Vec::new(),
        };
        cluster.start_munge();
        let d = dir.display();
        let conf = format!(
            "ClusterName=egtqc-test
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={ctld}
SlurmdPort={slurmd}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={d}/munge.socket
CredType=cred/munge
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
MinJobAge=600
NodeName=localhost NodeAddr=127.0.0.1 NodeHostname=localhost CPUs=2 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
",
            ctld = free_port(),
            slurmd = free_port(),
        );
        fs::write(&cluster.conf, conf).unwrap();
        let conf = cluster.conf.clone();
        cluster.spawn("slurmctld", &["-D", "-f", conf.to_str().unwrap()]);
        cluster.spawn(
            "slurmd",
            &["-D", "-N", "localhost", "-f", conf.to_str().unwrap()],
        );
        cluster.wait_idle();
        cluster
    }

    /// munged with its own key, socket, pid, log and seed files.
    fn start_munge(&mut self) {
        use std::io::Read as _;
        use std::os::unix::fs::PermissionsExt as _;
        let key = self.dir.join("munge.key");
        let mut bytes = vec![0; 1024];
        fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut bytes))
            .unwrap();
        fs::write(&key, &bytes).unwrap();
        fs::set_permissions(&key, fs::Permissions::from_mode(0o400)).unwrap();
        let file = |name: &str| format!("{}", self.dir.join(name).display());
        let args = [
            "-F".to_string(),
            "--force".into(),
            format!("--socket={}", file("munge.socket")),
            format!("--key-file={}", key.display()),
            format!("--pid-file={}", file("munged.pid")),
            format!("--log-file={}", file("munged.log")),
            format!("--seed-file={}", file("munged.seed")),
        ];
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        self.spawn("munged", &args);
        let started = Instant::now();
        while !self.dir.join("munge.socket").exists() {
            assert!(
                started.elapsed() < Duration::from_secs(20),
                "munged did not create its socket:\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Starts a daemon in the foreground, its output in `<dir>/<name>.out`.
    fn spawn(&mut self, name: &str, args: &[&str]) {
        let out = fs::File::create(self.dir.join(format!("{name}.out"))).unwrap();
        let child = Command::new(self.program(name))
            .args(args)
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        self.daemons.push(child);
    }

    /// A Slurm command against this cluster.
    fn command(&self, name: &str) -> Command {
        let mut cmd = Command::new(self.program(name));
        cmd.env("SLURM_CONF", &self.conf);
        cmd
    }

    fn wait_idle(&self) {
        let started = Instant::now();
        loop {
            let o = self
                .command("sinfo")
                .args(["-h", "-o", "%t"])
                .output()
                .unwrap();
            if text(&o.stdout).trim() == "idle" {
                return;
            }
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "the Slurm node did not become idle (sinfo: {:?} {:?}):\n{}",
                text(&o.stdout),
                text(&o.stderr),
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// The ends of the daemons' logs, for failure messages.
    fn logs(&self) -> String {
        [
            "munged.out",
            "slurmctld.out",
            "slurmctld.log",
            "slurmd.out",
            "slurmd.log",
        ]
        .iter()
        .map(|f| {
            let t = fs::read_to_string(self.dir.join(f)).unwrap_or_default();
            format!("== {f}\n{}\n", tail(&t, 15))
        })
        .collect()
    }

    /// `egtqc ARGS` with this cluster's `SLURM_CONF`.
    fn egtqc(&self, args: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_egtqc"))
            .args(args)
            .env("RUST_LOG", "warn")
            .env("SLURM_CONF", &self.conf)
            .output()
            .expect("egtqc runs")
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Cancel what is left (only this cluster's jobs: SLURM_CONF points to it), let the
        // tasks end, then stop the daemons (SIGTERM, SIGKILL after 5 s).
        let _ = self.command("scancel").args(["--partition=debug"]).output();
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(10) {
            match self.command("squeue").args(["-h"]).output() {
                Ok(o) if o.status.success() && !o.stdout.is_empty() => {
                    std::thread::sleep(Duration::from_millis(200))
                }
                _ => break,
            }
        }
        for child in self.daemons.iter_mut().rev() {
            let _ = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
            let started = Instant::now();
            while child.try_wait().ok().flatten().is_none() {
                if started.elapsed() > Duration::from_secs(5) {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// `egtqc sweep GRID --out OUT ARGS…` on `cluster`.
fn sweep(cluster: &Cluster, grid: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sweep",
        grid.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    cluster.egtqc(&args)
}

fn status_json(cluster: &Cluster, grid: &Path, out: &Path) -> Value {
    let o = sweep(cluster, grid, out, &["--status", "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// What the runs and the array tasks wrote, for failure messages.
fn diagnostics(cluster: &Cluster, out: &Path) -> String {
    let mut s = String::new();
    let q = cluster.command("squeue").args(["-r"]).output().unwrap();
    s += &format!("== squeue\n{}{}\n", text(&q.stdout), text(&q.stderr));
    let mut files: Vec<PathBuf> = fs::read_dir(out.join("slurm"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.extend(RUNS.iter().map(|r| out.join(r).join("train.log")));
    files.sort();
    for f in files {
        let t = fs::read_to_string(&f).unwrap_or_default();
        s += &format!("== {}\n{}\n", f.display(), tail(&t, 15));
    }
    s + &cluster.logs()
}

/// Submits `grid` (with `extra` arguments) and returns the array job's id.
fn submit(cluster: &Cluster, grid: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "--slurm",
        "--threads",
        "1",
        "--slurm-arg",
        "partition=debug",
        "--slurm-arg",
        "time=10",
    ];
    args.extend_from_slice(extra);
    let o = sweep(cluster, grid, out, &args);
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{stdout}{}", text(&o.stderr));
    let job = stdout
        .split("submitted Slurm array job ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .unwrap_or_else(|| panic!("no job id in {stdout:?}"))
        .to_string();
    assert!(stdout.contains("2 tasks, one per run not done"), "{stdout}");
    assert!(stdout.contains(&format!("slurm/{job}_i.out")), "{stdout}");
    job
}

/// Waits until both runs are done and the array has left the queue.
fn wait_done(cluster: &Cluster, grid: &Path, out: &Path, limit: Duration) -> Value {
    let started = Instant::now();
    loop {
        let s = status_json(cluster, grid, out);
        if s["done"] == 2 && s["slurm"]["active_tasks"] == 0 {
            eprintln!("array done in {:.1} s", started.elapsed().as_secs_f64());
            return s;
        }
        assert!(
            started.elapsed() < limit,
            "the array did not finish in {limit:?}: {s}\n{}",
            diagnostics(cluster, out)
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn summary_steps(run: &Path) -> Value {
    let s: Value = serde_json::from_slice(&fs::read(run.join("summary.json")).unwrap()).unwrap();
    s["steps"].clone()
}

#[test]
fn a_grid_runs_as_a_slurm_array_and_resumes() {
    let bin = ensure_slurm();
    let tmp = tempfile::tempdir().unwrap();
    let started = Instant::now();
    let cluster = Cluster::start(&tmp.path().join("cluster"), bin);
    eprintln!("slurm up in {:.1} s", started.elapsed().as_secs_f64());
    let grid = tmp.path().join("grid.toml");
    fs::write(&grid, GRID.as_str()).unwrap();
    let out = tmp.path().join("out");

    dry_run_prints_the_script(&cluster, &grid, &out);
    let job = both_runs_as_one_array(&cluster, &grid, &out);
    markers_of_other_hosts(&cluster, &grid, &out, &job);
    let longer = tmp.path().join("longer.toml");
    fs::write(&longer, GRID.replace("steps = 300", "steps = 400")).unwrap();
    more_steps_resume_through_slurm(&cluster, &longer, &out, &job);
    nothing_left_to_submit(&cluster, &longer, &out);
    eprintln!("test done in {:.1} s", started.elapsed().as_secs_f64());
}

/// `--slurm --dry-run` prints the array script and submits nothing.
fn dry_run_prints_the_script(cluster: &Cluster, grid: &Path, out: &Path) {
    let o = sweep(cluster, grid, out, &["--slurm", "--dry-run"]);
    let script = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for line in [
        "#SBATCH --array=0-1\n",
        "#SBATCH --cpus-per-task=1\n",
        "#SBATCH --job-name=egtqc-sweep-out\n",
        "  'pendulum/eg-tqc/seed0'\n  'pendulum/tqc-0.98/seed0'\n",
    ] {
        assert!(script.contains(line), "{line:?} not in\n{script}");
    }
    assert!(!out.join("slurm").exists(), "a dry run submits nothing");
}

/// Both runs as one array; returns its job id.
fn both_runs_as_one_array(cluster: &Cluster, grid: &Path, out: &Path) -> String {
    let job = submit(cluster, grid, out, &[]);
    let status = wait_done(cluster, grid, out, Duration::from_secs(240));
    assert_eq!(
        (status["running"].as_u64(), status["left"].as_u64()),
        (Some(0), Some(0))
    );
    assert_eq!(status["slurm"]["jobs"], serde_json::json!([job]));
    for (i, run) in RUNS.iter().enumerate() {
        let dir = out.join(run);
        assert_eq!(summary_steps(&dir), 300, "{run}");
        for file in ["run.toml", "metrics.jsonl", "checkpoint/meta.json"] {
            assert!(dir.join(file).is_file(), "{run}/{file}");
        }
        assert!(!dir.join("sweep.pid").exists(), "{run}");
        let log = fs::read_to_string(dir.join("train.log")).unwrap();
        assert!(log.contains("== egtqc sweep: new =="), "{log}");
        let task = fs::read_to_string(out.join(format!("slurm/{job}_{i}.out"))).unwrap();
        assert!(
            task.contains(&format!("[1/1 finished] {run}")),
            "task {i}: {task}"
        );
    }
    assert!(out.join(format!("slurm/array-{job}.sh")).is_file());
    let o = sweep(cluster, grid, out, &["--status"]);
    let text_status = text(&o.stdout);
    assert!(
        text_status.contains("2 runs: 2 done, 0 running, 0 left"),
        "{text_status}"
    );
    assert!(
        text_status.contains(&format!("slurm: array jobs {job}: none queued or running")),
        "{text_status}"
    );
    job
}

/// A marker of another host: its Slurm job is over, so the run is done; without a job
/// nothing here can tell, so it is running, and a submission refuses to start it again.
fn markers_of_other_hosts(cluster: &Cluster, grid: &Path, out: &Path, job: &str) {
    let marker = out.join(RUNS[0]).join("sweep.pid");
    fs::write(
        &marker,
        format!("pid = 1\nhost = \"node-elsewhere\"\nslurm_job = \"{job}_0\"\n"),
    )
    .unwrap();
    // Another job in the queue is none of the sweep's.
    let other = cluster
        .command("sbatch")
        .args(["--parsable", "--hold", "--wrap", "sleep 60"])
        .output()
        .unwrap();
    assert!(other.status.success(), "{}", text(&other.stderr));
    let s = status_json(cluster, grid, out);
    assert_eq!(
        (s["done"].as_u64(), s["slurm"]["active_tasks"].as_u64()),
        (Some(2), Some(0))
    );
    let o = cluster
        .command("scancel")
        .arg(text(&other.stdout).trim())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    fs::write(&marker, "pid = 1\nhost = \"node-elsewhere\"\n").unwrap();
    let s = status_json(cluster, grid, out);
    assert_eq!(
        (s["running"].as_u64(), s["done"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(s["runs"][0]["host"], "node-elsewhere");
    let o = sweep(cluster, grid, out, &["--slurm"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("is being trained by another process"),
        "{}",
        text(&o.stderr)
    );
    fs::remove_file(&marker).unwrap();
}

/// More steps (`longer`): both runs resume from their checkpoints at step 300, through Slurm;
/// held in the queue, the array keeps a local sweep and another submission from starting.
fn more_steps_resume_through_slurm(cluster: &Cluster, longer: &Path, out: &Path, job: &str) {
    let second = submit(cluster, longer, out, &["--slurm-arg", "hold"]);
    assert_ne!(second, job);
    let o = sweep(cluster, longer, out, &[]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("Slurm still has 2 tasks"),
        "{}",
        text(&o.stderr)
    );
    let o = sweep(cluster, longer, out, &["--slurm"]);
    assert!(!o.status.success(), "{}", text(&o.stdout));
    assert!(
        text(&o.stderr).contains("Slurm still has 2 tasks"),
        "{}",
        text(&o.stderr)
    );
    let o = sweep(cluster, longer, out, &["--status"]);
    assert!(
        text(&o.stdout).contains("2 tasks queued or running"),
        "{}",
        text(&o.stdout)
    );
    let o = cluster
        .command("scontrol")
        .args(["release", &second])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    wait_done(cluster, longer, out, Duration::from_secs(240));
    for run in RUNS {
        let dir = out.join(run);
        assert_eq!(summary_steps(&dir), 400, "{run}");
        let log = fs::read_to_string(dir.join("train.log")).unwrap();
        assert!(
            log.contains("== egtqc sweep: resume (from step 300) =="),
            "{log}"
        );
    }
}

/// Everything is done: nothing is submitted.
fn nothing_left_to_submit(cluster: &Cluster, longer: &Path, out: &Path) {
    let o = sweep(cluster, longer, out, &["--slurm"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("all 2 runs of") && text(&o.stdout).contains("nothing to submit"),
        "{}",
        text(&o.stdout)
    );
    let scripts = fs::read_dir(out.join("slurm"))
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            name.to_string_lossy().starts_with("array-")
        })
        .count();
    assert_eq!(scripts, 2, "no third array was submitted");
    let q = cluster.command("squeue").args(["-h"]).output().unwrap();
    assert_eq!(text(&q.stdout).trim(), "", "nothing is queued");
}

#[test]
fn without_sbatch_slurm_says_where_to_run() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = tmp.path().join("grid.toml");
    fs::write(&grid, GRID.as_str()).unwrap();
    let empty = tmp.path().join("bin");
    fs::create_dir(&empty).unwrap();
    let out = tmp.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_egtqc"))
        .args(["sweep", grid.to_str().unwrap(), "--out"])
        .arg(&out)
        .arg("--slurm")
        .env("PATH", &empty)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("`sbatch` is not on PATH"), "{err}");
    assert!(!out.join("slurm/submit.sh").exists());
}
