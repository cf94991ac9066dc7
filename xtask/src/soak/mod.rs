//! `cargo xtask soak [--minutes M] [--task T] [--checkpoint DIR] [--interval S] [--domain D]`
//! (or `--pace DIR`, the pace table alone of an earlier run, see [`pace`]):
//! sim_bridge in lockstep (`realtime:=false`, as fast as the policy answers) with egtqc_node
//! learning online, both recording, for M minutes (default 10), then checks that nothing
//! was lost and that memory stayed bounded.
//!
//! It builds the three release binaries, starts egtqc_node on the checkpoint (default the
//! zoo's fetch:reach policy, which loads without a replay buffer; its online checkpoint goes
//! to `OUT/policy-online` and its autosave, with its write-ahead log, to
//! `OUT/policy-autosave`, never into `zoo/`), then sim_bridge, both with `--record OUT` on
//! loopback DDS and a domain of their own, samples both processes' `VmRSS` every few
//! seconds, and stops them with SIGINT: the bridge first, so every observation it published
//! has reached a policy that is still listening, then the policy.
//!
//! The checks compare each node's JSON run summary (its last stdout line) with its bag
//! (`egtqc bag info --json`): every message a node published is in its own bag, and in the
//! lockstep loop every observation reached the policy and every command the bridge. What
//! "not received" can mean at the two ends is counted apart, see [`Delivery`]. The tables go
//! to stdout, `target/soak/report.md` and `target/soak/report.json` (and a copy into OUT =
//! `target/soak/<UTC stamp>/`, beside the bags and the node logs).

mod pace;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime};

use egtqc_summary::{BridgeSummary, PolicySummary, RunDir, Summary};
use serde::{Deserialize, Serialize, Serializer};

use crate::object;
use crate::table;
use crate::util::{self, Error, Result};
use crate::{demo, provision};

/// The zoo entry (a run folder) whose checkpoint is the default policy: committed, trained,
/// and loads without a replay buffer.
const DEFAULT_POLICY: &str = "zoo/fetch-reach";
/// Outside the 1..=100 the tests draw from (`test_domain_id`) and the demo's 42.
const DEFAULT_DOMAIN: u16 = 177;
const BRIDGE: &str = "sim_bridge";
const POLICY: &str = "egtqc_policy";
const OBSERVATION: &str = "/sim_bridge/observation";
const COMMANDS: &str = "/sim_bridge/commands";
/// Topics sim_bridge publishes once per published step (`publish_step`).
const PER_STEP: [&str; 3] = ["/clock", "/joint_states", "/tf"];

#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub minutes: f64,
    pub task: Option<String>,
    pub checkpoint: PathBuf,
    /// Seconds between RSS samples.
    pub interval: f64,
    pub domain: u16,
    /// `--pace DIR`: only print the pace table of the soak whose bags are in DIR (a run
    /// folder under `target/soak/`), e.g. one that ran before the table existed.
    pub pace_of: Option<PathBuf>,
}

pub fn parse(args: &[String]) -> Result<Options> {
    let mut o = Options {
        minutes: 10.0,
        task: None,
        checkpoint: RunDir::new(util::root().join(DEFAULT_POLICY)).checkpoint(),
        interval: 5.0,
        domain: DEFAULT_DOMAIN,
        pace_of: None,
    };
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let Some(flag) = arg.strip_prefix("--") else {
            return Err(Error::usage(format!("soak: unexpected argument `{arg}`")));
        };
        let name = flag.split_once('=').map_or(flag, |(n, _)| n);
        if ![
            "minutes",
            "interval",
            "task",
            "checkpoint",
            "domain",
            "pace",
        ]
        .contains(&name)
        {
            return Err(Error::usage(format!("soak: unknown option --{name}")));
        }
        let (name, value) = match flag.split_once('=') {
            Some((n, v)) => (n, v.to_string()),
            None => (
                flag,
                it.next()
                    .cloned()
                    .ok_or_else(|| Error::usage(format!("--{flag} needs a value")))?,
            ),
        };
        match name {
            "minutes" => o.minutes = positive(name, &value)?,
            "interval" => o.interval = positive(name, &value)?,
            "task" => o.task = Some(value),
            "checkpoint" => o.checkpoint = util::root().join(value),
            "pace" => o.pace_of = Some(util::root().join(value)),
            "domain" => {
                o.domain = value
                    .parse()
                    .ok()
                    .filter(|d| *d <= 232)
                    .ok_or_else(|| Error::usage(format!("--domain {value}: not 0..=232")))?
            }
            other => return Err(Error::usage(format!("soak: unknown option --{other}"))),
        }
    }
    Ok(o)
}

fn positive(name: &str, value: &str) -> Result<f64> {
    value
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
        .ok_or_else(|| Error::usage(format!("--{name} {value}: not a number > 0")))
}

pub fn run_cli(args: &[String]) -> Result<()> {
    if args.iter().any(|a| a == "--help" || a == "-h") {
        // At once: asking for help must not provision, build and soak for minutes first.
        print!("{}", crate::USAGE);
        return Ok(());
    }
    let o = parse(args)?;
    match &o.pace_of {
        Some(dir) => {
            let egtqc = util::target_dir().join("release").join("egtqc");
            let pace = pace::measure(&egtqc, &dir.join(BRIDGE), &dir.join(POLICY))
                .ok_or_else(|| Error::new(format!("{}: no diagnostics to pace", dir.display())))?;
            print!("{}", pace.markdown());
            Ok(())
        }
        None => run(&o),
    }
}

fn run(o: &Options) -> Result<()> {
    provision::run(provision::Parts::Demo)?;
    util::header("soak: build egtqc, egtqc_node and sim_bridge (release)");
    let mut build = util::cargo();
    build.args(["build", "--release"]);
    for p in demo::DEMO_PACKAGES {
        build.args(["-p", p]);
    }
    util::run(build.arg("--bins"))?;

    let task = match &o.task {
        Some(t) => t.clone(),
        None => checkpoint_task(&o.checkpoint)?,
    };
    let soak_dir = util::target_dir().join("soak");
    let out = soak_dir.join(utc_stamp(SystemTime::now()));
    util::create_dir_all(&out)?;
    util::header(&format!(
        "soak: {task} for {} min, lockstep, learning, recording into {}",
        o.minutes,
        util::rel(&out)
    ));
    let load_before = loadavg();
    let run = soak(o, &task, &out)?;
    let load_after = loadavg();

    let egtqc = util::target_dir().join("release").join("egtqc");
    let bridge_bag = bag_counts(&egtqc, &out.join(BRIDGE))?;
    let policy_bag = bag_counts(&egtqc, &out.join(POLICY))?;
    let clocks_before_first_command = clocks_before_first_command(&egtqc, &out.join(BRIDGE));
    let pace = pace::measure(&egtqc, &out.join(BRIDGE), &out.join(POLICY));
    let report = Report {
        pace,
        task,
        minutes: o.minutes,
        run,
        bridge_bag,
        policy_bag,
        clocks_before_first_command,
        load: format!(
            "{} cores; load average before {load_before}, after {load_after}",
            std::thread::available_parallelism().map_or(0, |n| n.get())
        ),
        out: out.clone(),
    };
    let md = report.markdown();
    let json = object::pretty(&report.json());
    print!("\n{md}");
    for dir in [&soak_dir, &out] {
        util::write(&dir.join("report.md"), &md)?;
        util::write(&dir.join("report.json"), &json)?;
    }
    println!(
        "report: {} and report.json (bags and logs in {})",
        util::rel(&soak_dir.join("report.md")),
        util::rel(&out)
    );
    let failed = report.failures();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Error::new(format!("soak failed: {}", failed.join("; "))))
    }
}

/// `train.task` of the checkpoint's `meta.json` (the node checks it too; the bridge needs it).
fn checkpoint_task(checkpoint: &Path) -> Result<String> {
    let path = checkpoint.join("meta.json");
    let meta: serde_json::Value = serde_json::from_str(&util::read_to_string(&path)?)
        .map_err(|e| Error::new(format!("{}: {e}", util::rel(&path))))?;
    // `config.train.task` is the name; the top-level `task` is the interface object.
    meta["config"]["train"]["task"]
        .as_str()
        .or_else(|| meta["task"]["name"].as_str())
        .map(str::to_string)
        .ok_or_else(|| Error::new(format!("{} names no task; pass --task", util::rel(&path))))
}

/// `/proc/loadavg`'s three averages (the machine's load, for the report).
fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "n/a".into())
}

/// A node process, stdout (its run summary) and stderr (logs) in `OUT/logs/`.
struct Node {
    name: &'static str,
    child: Child,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl Node {
    fn spawn(name: &'static str, mut c: Command, domain: u16, out: &Path) -> Result<Node> {
        let logs = out.join("logs");
        util::create_dir_all(&logs)?;
        let (stdout, stderr) = (
            logs.join(format!("{name}.stdout")),
            logs.join(format!("{name}.stderr")),
        );
        let file = |p: &Path| {
            File::create(p)
                .map_err(|e| Error::new(format!("could not create {}: {e}", p.display())))
        };
        c.env("ROS_DOMAIN_ID", domain.to_string())
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(file(&stdout)?)
            .stderr(file(&stderr)?);
        println!("$ ROS_DOMAIN_ID={domain} {}", util::display(&c));
        let child = c
            .spawn()
            .map_err(|e| Error::new(format!("could not start {name}: {e}")))?;
        Ok(Node {
            name,
            child,
            stdout,
            stderr,
        })
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The last lines of its log, for error messages.
    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }

    /// Waits up to `limit` for `needle` in its log; false if it did not appear.
    fn wait_for_log(&mut self, needle: &str, limit: Duration) -> Result<bool> {
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Some(status) = self.exited() {
                return Err(self.died(status));
            }
            if std::fs::read_to_string(&self.stderr).is_ok_and(|t| t.contains(needle)) {
                return Ok(true);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        Ok(false)
    }

    fn died(&self, status: ExitStatus) -> Error {
        Error::new(format!(
            "{} exited early ({status}); the end of {}:\n{}",
            self.name,
            util::rel(&self.stderr),
            self.log_tail()
        ))
    }

    /// SIGINT (what Ctrl-C sends: the nodes finish their bags and print their summary),
    /// then waits up to `limit`; SIGKILL after that, and an error. The summary is read as
    /// the node's own type `S`: a key renamed or missing fails the soak here, by name.
    fn interrupt<S: Summary>(mut self, limit: Duration) -> Result<Finished<S>> {
        let mut kill = Command::new("kill");
        kill.args(["-INT", &self.pid().to_string()]);
        util::run(&mut kill)?;
        let start = Instant::now();
        let status = loop {
            if let Some(status) = self.exited() {
                break status;
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return Err(Error::new(format!(
                    "{} did not exit within {limit:?} of SIGINT (killed); the end of {}:\n{}",
                    self.name,
                    util::rel(&self.stderr),
                    self.log_tail()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let exit_s = start.elapsed().as_secs_f64();
        let stdout = util::read_to_string(&self.stdout)?;
        let summary = S::from_output(&stdout).map_err(|e| {
            let cause =
                std::error::Error::source(&e).map_or_else(String::new, |c| format!(": {c}"));
            Error::new(format!(
                "{}: no run summary ({e}{cause}); exit {status}",
                self.name
            ))
        })?;
        Ok(Finished {
            success: status.success(),
            status: status.to_string(),
            exit_s,
            summary,
        })
    }
}

impl Drop for Node {
    /// A node left running by an error path is stopped (by its own pid, nothing else).
    fn drop(&mut self) {
        if self.exited().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// How a node ended, with its run summary `S`.
#[derive(Debug, Clone)]
struct Finished<S> {
    success: bool,
    status: String,
    /// Seconds from SIGINT to exit.
    exit_s: f64,
    summary: S,
}

/// One RSS sample of both nodes, KiB.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    t: f64,
    bridge: u64,
    policy: u64,
}

/// What the run itself gave: the two summaries, the samples and the times.
#[derive(Debug, Clone)]
struct Run {
    /// Seconds from the bridge's start to its SIGINT.
    seconds: f64,
    samples: Vec<Sample>,
    /// `VmHWM` (peak RSS) of each just before SIGINT, KiB.
    hwm: (Option<u64>, Option<u64>),
    bridge: Finished<BridgeSummary>,
    policy: Finished<PolicySummary>,
}

/// The policy starts first (so it listens when the bridge's first observation goes out),
/// then the bridge; samples until the time is up; stops the bridge, then the policy.
fn soak(o: &Options, task: &str, out: &Path) -> Result<Run> {
    let release = util::target_dir().join("release");
    let mut c = util::cmd(release.join("egtqc_node"));
    c.arg("--checkpoint")
        .arg(&o.checkpoint)
        .args(["--task", task, "--record"])
        .arg(out)
        .args(["--ros-args", "-p"])
        .arg(format!(
            "save_directory:={}",
            out.join("policy-online").display()
        ))
        // The autosave and its write-ahead log go beside it too, never into `zoo/`.
        .arg("-p")
        .arg(format!(
            "autosave_dir:={}",
            out.join("policy-autosave").display()
        ))
        // It waits for the bridge, which starts after it: the default 0.5 s watchdog would
        // send zero commands before the bridge listens, which no one receives and which would
        // read as lost commands. Stalls of the loop still show as the bridge's watchdog steps.
        .args(["-p", "watchdog_timeout:=30.0"]);
    let mut policy = Node::spawn(POLICY, c, o.domain, out)?;
    if !policy.wait_for_log("→ active", Duration::from_secs(60))? {
        eprintln!("warning: egtqc_policy did not log its activation within 60 s; going on");
    }
    let mut c = util::cmd(release.join("sim_bridge"));
    c.args(["--task", task, "--record"])
        .arg(out)
        .args(["--ros-args", "-p", "realtime:=false"]);
    let mut bridge = Node::spawn(BRIDGE, c, o.domain, out)?;
    let start = Instant::now();
    let total = Duration::from_secs_f64(o.minutes * 60.0);
    let interval = Duration::from_secs_f64(o.interval);
    let mut samples = Vec::new();
    let mut next_print = Duration::ZERO;
    // The first sample once both have started up (at 0 s the bridge is still being exec'd).
    std::thread::sleep(Duration::from_secs(2).min(total));
    loop {
        for node in [&mut bridge, &mut policy] {
            if let Some(status) = node.exited() {
                return Err(node.died(status));
            }
        }
        let t = start.elapsed();
        if let (Some(b), Some(p)) = (
            proc_kib(bridge.pid(), "VmRSS"),
            proc_kib(policy.pid(), "VmRSS"),
        ) {
            samples.push(Sample {
                t: t.as_secs_f64(),
                bridge: b,
                policy: p,
            });
            if t >= next_print {
                println!(
                    "soak {} / {}: RSS sim_bridge {:.1} MiB, egtqc_policy {:.1} MiB",
                    util::format_duration(t.as_secs_f64()),
                    util::format_duration(total.as_secs_f64()),
                    mib(b),
                    mib(p)
                );
                next_print += Duration::from_secs(30);
            }
        }
        if t >= total {
            break;
        }
        std::thread::sleep(interval.min(total - t));
    }
    let seconds = start.elapsed().as_secs_f64();
    let hwm = (
        proc_kib(bridge.pid(), "VmHWM"),
        proc_kib(policy.pid(), "VmHWM"),
    );
    util::header("soak: stopping sim_bridge, then egtqc_policy (SIGINT)");
    let bridge = bridge.interrupt(Duration::from_secs(60))?;
    let policy = policy.interrupt(Duration::from_secs(120))?;
    Ok(Run {
        seconds,
        samples,
        hwm,
        bridge,
        policy,
    })
}

/// A `/proc/PID/status` field in kB (`VmRSS`, `VmHWM`).
fn proc_kib(pid: u32, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    parse_status_kib(&text, field)
}

fn parse_status_kib(text: &str, field: &str) -> Option<u64> {
    text.lines().find_map(|l| {
        let rest = l.strip_prefix(field)?.strip_prefix(':')?;
        rest.trim().strip_suffix("kB")?.trim().parse().ok()
    })
}

fn mib(kib: u64) -> f64 {
    kib as f64 / 1024.0
}

/// A bag's total and per-topic message counts (`egtqc bag info --json`).
#[derive(Debug, Clone, Default, PartialEq)]
struct BagCounts {
    total: u64,
    topics: Vec<(String, u64)>,
    warnings: usize,
}

impl BagCounts {
    fn topic(&self, name: &str) -> u64 {
        self.topics
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0, |(_, c)| *c)
    }
}

fn bag_counts(egtqc: &Path, bag: &Path) -> Result<BagCounts> {
    let mut c = util::cmd(egtqc);
    c.args(["bag", "info", "--json"]).arg(bag);
    parse_bag_info(&util::run_stdout(&mut c)?)
        .map_err(|e| Error::new(format!("egtqc bag info {}: {e}", util::rel(bag))))
}

/// The fields of `egtqc bag info --json` (egtqc_bag's `BagInfo`) the soak counts with; each
/// must be there.
#[derive(Deserialize)]
struct BagInfoJson {
    message_count: u64,
    topics: Vec<TopicJson>,
    warnings: Vec<serde_json::Value>,
}

/// A topic of [`BagInfoJson`].
#[derive(Deserialize)]
struct TopicJson {
    name: String,
    message_count: u64,
}

fn parse_bag_info(stdout: &str) -> std::result::Result<BagCounts, serde_json::Error> {
    let info: BagInfoJson = serde_json::from_str(stdout.trim())?;
    Ok(BagCounts {
        total: info.message_count,
        topics: info
            .topics
            .into_iter()
            .map(|t| (t.name, t.message_count))
            .collect(),
        warnings: info.warnings.len(),
    })
}

/// `/clock` messages in the bridge's bag before the first command it received: the first
/// announcement plus the steps it free-ran while no controller was there yet. Reads only the
/// head of the bag (`egtqc bag echo --limit`); None if no command is in it.
fn clocks_before_first_command(egtqc: &Path, bag: &Path) -> Option<u64> {
    let mut c = util::cmd(egtqc);
    c.args(["bag", "echo"])
        .arg(bag)
        .args(["--topic", "/clock", "--topic", COMMANDS, "--limit", "5000"]);
    count_until_command(&util::run_stdout(&mut c).ok()?)
}

fn count_until_command(echo: &str) -> Option<u64> {
    /// The one field of an echoed message the count needs.
    #[derive(Deserialize)]
    struct Echoed {
        topic: String,
    }
    let mut clocks = 0;
    for line in echo.lines().filter(|l| l.starts_with('{')) {
        match serde_json::from_str::<Echoed>(line).ok()?.topic.as_str() {
            "/clock" => clocks += 1,
            COMMANDS => return Some(clocks),
            _ => {}
        }
    }
    None
}

/// What each lockstep stream delivered. Not every message published reaches the peer, and
/// that is not always a loss:
///
/// - startup: the bridge free-runs (steps with zeros) until the first command arrives;
///   observations it published before the policy's subscription matched reach nobody;
/// - shutdown: the bridge stops first; the policy's answer to its last observation (at most
///   one command in lockstep) finds no bridge;
/// - steady state: once commanded, the loop alternates strictly (observation, command,
///   step), so any observation or command lost in between stalls it until the bridge's
///   `command_timeout` steps with zeros: a watchdog step after the handshake. A stall is
///   also what a round trip slower than `command_timeout` gives (a node starved of CPU),
///   with nothing lost: the counts tell the two apart. Messages missing beyond what startup
///   and shutdown explain are the losses; stalls with every message accounted for are
///   reported as late round trips.
#[derive(Debug, Clone, PartialEq)]
struct Delivery {
    /// Observations the bridge published (in its bag).
    obs_published: u64,
    /// Observations the policy took (accepted or refused).
    obs_received: u64,
    /// Steps the bridge free-ran before the first command (None: unknown).
    free_run_steps: Option<u64>,
    /// Watchdog steps after the first command: stalls of the loop (None: unknown).
    stalls: Option<u64>,
    /// Commands the policy published, its zero commands included (its summary).
    cmd_published: u64,
    /// Commands the bridge took (in its bag).
    cmd_received: u64,
    /// Of `cmd_published`, the zero commands of the policy's watchdog and deactivation.
    safe_commands: u64,
}

impl Delivery {
    /// Observations not received: published before the policy listened.
    fn obs_missed(&self) -> u64 {
        self.obs_published.saturating_sub(self.obs_received)
    }

    /// Commands published after the bridge stopped.
    fn cmd_missed(&self) -> u64 {
        self.cmd_published.saturating_sub(self.cmd_received)
    }

    /// Why the delivery fails the soak, if it does: a message missing beyond what startup
    /// and shutdown explain, or a loop that never closed (stalls alone are late round
    /// trips, see the type's docs).
    fn failures(&self) -> Vec<String> {
        let mut f = Vec::new();
        if self.stalls.is_none() {
            f.push("no command in the bridge's bag: the loop never closed".into());
        }
        if self.obs_received > self.obs_published {
            f.push("the policy took more observations than the bridge published".into());
        }
        // Only observations of the free run can have gone before the policy listened.
        if let Some(free) = self.free_run_steps {
            if self.obs_missed() > free + 1 {
                f.push(format!(
                    "{} observations not received, more than the {} of the startup",
                    self.obs_missed(),
                    free + 1
                ));
            }
        }
        if self.cmd_received > self.cmd_published {
            f.push("the bridge took more commands than the policy published".into());
        }
        if self.cmd_missed() > 1 {
            f.push(format!(
                "{} commands not received (at most 1, the answer to the last observation)",
                self.cmd_missed()
            ));
        }
        f
    }
}

/// One node's memory over the run (KiB), in `report.json` by the names given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct Memory {
    #[serde(rename = "start_kib")]
    start: u64,
    #[serde(rename = "peak_kib")]
    peak: u64,
    #[serde(rename = "end_kib")]
    end: u64,
    /// Least-squares slope after the warm-up, KiB per minute.
    #[serde(rename = "steady_kib_per_min")]
    slope_per_min: f64,
}

impl Memory {
    /// `warmup` seconds are left out of the slope (start-up allocations, first updates).
    fn of(samples: &[(f64, u64)], warmup: f64) -> Option<Memory> {
        let (first, last) = (samples.first()?, samples.last()?);
        let steady: Vec<(f64, u64)> = samples.iter().copied().filter(|s| s.0 >= warmup).collect();
        Some(Memory {
            start: first.1,
            peak: samples.iter().map(|s| s.1).max()?,
            end: last.1,
            slope_per_min: slope(&steady).unwrap_or(0.0) * 60.0,
        })
    }
}

/// Least-squares slope of `(t, y)`, per second.
fn slope(points: &[(f64, u64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mt = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1 as f64).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mt) * (p.1 as f64 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Everything the report says.
struct Report {
    task: String,
    minutes: f64,
    run: Run,
    bridge_bag: BagCounts,
    policy_bag: BagCounts,
    clocks_before_first_command: Option<u64>,
    /// Steps and updates per second, window by window ([`pace`]).
    pace: Option<pace::Pace>,
    load: String,
    out: PathBuf,
}

/// A count check: what the node's summary implies against what its bag holds.
struct Check {
    what: String,
    expected: u64,
    found: u64,
}

impl Report {
    /// The bridge's run summary.
    fn b(&self) -> &BridgeSummary {
        &self.run.bridge.summary
    }

    /// The policy's run summary.
    fn p(&self) -> &PolicySummary {
        &self.run.policy.summary
    }

    fn steps_per_s(&self) -> f64 {
        self.b().steps as f64 / self.run.seconds.max(1e-9)
    }

    /// Every message a node published is in its own bag: its summary's counts against the
    /// bag's. The bridge publishes one announcement at activation, then per step its
    /// observation (and the next episode's first at an episode's end) and one each of
    /// `PER_STEP`; it records every command that arrives.
    fn bag_checks(&self) -> Vec<Check> {
        let (steps, episodes) = (self.b().steps, self.b().episodes);
        let (bb, pb) = (&self.bridge_bag, &self.policy_bag);
        let mut checks = vec![
            Check {
                what: format!("sim_bridge bag {OBSERVATION} = steps + episodes + 1"),
                expected: steps + episodes + 1,
                found: bb.topic(OBSERVATION),
            },
            Check {
                what: format!("sim_bridge bag {COMMANDS} = commands accepted + rejected"),
                expected: self.b().commands_accepted + self.b().commands_rejected,
                found: bb.topic(COMMANDS),
            },
            Check {
                what: "sim_bridge bag total = recorded_messages".into(),
                expected: self.b().recorded_messages,
                found: bb.total,
            },
            Check {
                what: "sim_bridge recorder drops".into(),
                expected: 0,
                found: self.b().recording_dropped,
            },
            Check {
                what: format!("egtqc_policy bag {COMMANDS} = commands + zero commands published"),
                expected: self.p().counters.commands + self.p().counters.safe_commands,
                found: pb.topic(COMMANDS),
            },
            Check {
                what: "egtqc_policy bag total = recorded_messages".into(),
                expected: self.p().recorded_messages,
                found: pb.total,
            },
        ];
        for topic in PER_STEP {
            checks.insert(
                1,
                Check {
                    what: format!("sim_bridge bag {topic} = steps + 1"),
                    expected: steps + 1,
                    found: bb.topic(topic),
                },
            );
        }
        checks
    }

    fn delivery(&self) -> Delivery {
        let free_run_steps = self
            .clocks_before_first_command
            .map(|c| c.saturating_sub(1));
        Delivery {
            obs_published: self.bridge_bag.topic(OBSERVATION),
            obs_received: self.p().counters.observations + self.p().counters.rejected_observations,
            free_run_steps,
            stalls: free_run_steps.map(|f| self.b().watchdog_steps.saturating_sub(f)),
            cmd_published: self.p().counters.commands + self.p().counters.safe_commands,
            cmd_received: self.bridge_bag.topic(COMMANDS),
            safe_commands: self.p().counters.safe_commands,
        }
    }

    fn memory(&self) -> (Option<Memory>, Option<Memory>) {
        let warmup = (self.run.seconds * 0.25).min(60.0);
        let s = &self.run.samples;
        let b: Vec<_> = s.iter().map(|x| (x.t, x.bridge)).collect();
        let p: Vec<_> = s.iter().map(|x| (x.t, x.policy)).collect();
        (Memory::of(&b, warmup), Memory::of(&p, warmup))
    }

    fn failures(&self) -> Vec<String> {
        let mut f: Vec<String> = self
            .bag_checks()
            .iter()
            .filter(|c| c.expected != c.found)
            .map(|c| format!("{}: expected {}, found {}", c.what, c.expected, c.found))
            .collect();
        f.extend(self.delivery().failures());
        let (bridge, policy) = (&self.run.bridge, &self.run.policy);
        for (name, success, status) in [
            (BRIDGE, bridge.success, &bridge.status),
            (POLICY, policy.success, &policy.status),
        ] {
            if !success {
                f.push(format!("{name} exited with {status}"));
            }
        }
        if self.bridge_bag.warnings + self.policy_bag.warnings > 0 {
            f.push("a bag needed repairs to open (see egtqc bag info)".into());
        }
        f
    }

    fn markdown(&self) -> String {
        let mut s = format!(
            "# Soak: {} for {}\n\nsim_bridge lockstep (realtime:=false) with egtqc_node \
             learning online, both recording; {}. Bags and logs: `{}`.\n\n",
            self.task,
            util::format_duration(self.run.seconds),
            self.load,
            util::rel(&self.out)
        );
        s += &table::markdown(
            &[
                "duration",
                "steps",
                "steps/s",
                "episodes",
                "updates",
                "policy version",
            ],
            &[vec![
                util::format_duration(self.run.seconds),
                self.b().steps.to_string(),
                format!("{:.1}", self.steps_per_s()),
                self.b().episodes.to_string(),
                self.p().learner.updates.to_string(),
                self.p().policy_version.to_string(),
            ]],
        );
        s += "\n## Messages per topic\n\n";
        s += &self.topic_table();
        s += "\n## Every published message in its node's bag\n\n";
        let rows: Vec<Vec<String>> = self
            .bag_checks()
            .iter()
            .map(|c| {
                let ok = if c.expected == c.found {
                    "ok"
                } else {
                    "MISMATCH"
                };
                vec![
                    c.what.clone(),
                    c.expected.to_string(),
                    c.found.to_string(),
                    ok.into(),
                ]
            })
            .collect();
        s += &table::markdown(&["check", "expected", "in the bag", ""], &rows);
        s += "\n## Delivery between the nodes\n\n";
        s += &self.delivery_table();
        s += "\n## Memory (RSS)\n\n";
        s += &self.memory_table();
        if let Some(pace) = &self.pace {
            s += "\n## Pace over the run (from the nodes' `/diagnostics`)\n\n";
            s += &pace.markdown();
        }
        let failures = self.failures();
        s += &if failures.is_empty() {
            let late = match self.delivery().stalls {
                Some(n) if n > 0 => format!(
                    "; {n} round trips slower than the bridge's command timeout, with every \
                     message delivered"
                ),
                _ => String::new(),
            };
            format!(
                "\nResult: **pass** (no message lost, every published message in its bag{late}).\n"
            )
        } else {
            format!("\nResult: **FAIL**: {}.\n", failures.join("; "))
        };
        s
    }

    fn topic_table(&self) -> String {
        let mut names: Vec<&str> = Vec::new();
        for (n, _) in self.bridge_bag.topics.iter().chain(&self.policy_bag.topics) {
            if !names.contains(&n.as_str()) {
                names.push(n);
            }
        }
        let publisher = |n: &str| match n {
            COMMANDS => "egtqc_policy",
            "/diagnostics" => "each its own",
            n if n.starts_with("/egtqc_policy") => "egtqc_policy",
            _ => "sim_bridge",
        };
        let rows: Vec<Vec<String>> = names
            .iter()
            .map(|n| {
                vec![
                    n.to_string(),
                    publisher(n).into(),
                    self.bridge_bag.topic(n).to_string(),
                    self.policy_bag.topic(n).to_string(),
                ]
            })
            .collect();
        table::markdown(
            &[
                "topic",
                "published by",
                "sim_bridge bag",
                "egtqc_policy bag",
            ],
            &rows,
        )
    }

    fn delivery_table(&self) -> String {
        let d = self.delivery();
        let opt = |v: Option<u64>| v.map_or_else(|| "n/a".to_string(), |v| v.to_string());
        let rows = vec![
            vec![
                "observations (sim_bridge → egtqc_policy)".into(),
                d.obs_published.to_string(),
                d.obs_received.to_string(),
                format!(
                    "{} (before the policy matched; free run {} steps)",
                    d.obs_missed(),
                    opt(d.free_run_steps)
                ),
                "0 (bridge stopped first)".into(),
                d.obs_missed()
                    .saturating_sub(d.free_run_steps.map_or(0, |f| f + 1))
                    .to_string(),
            ],
            vec![
                "commands (egtqc_policy → sim_bridge)".into(),
                d.cmd_published.to_string(),
                d.cmd_received.to_string(),
                "0".into(),
                format!("{} (after the bridge stopped)", d.cmd_missed()),
                d.cmd_missed().saturating_sub(1).to_string(),
            ],
        ];
        let mut s = table::markdown(
            &[
                "stream",
                "published",
                "received",
                "not received at startup",
                "at shutdown",
                "lost in the loop",
            ],
            &rows,
        );
        s += &format!(
            "\nStalls of the running loop (watchdog steps after the first command: a lost \
             message, or a round trip slower than the bridge's command timeout with nothing \
             lost): {}; of the policy's commands, zero commands of its watchdog (published \
             and recorded): {}.\n",
            opt(d.stalls),
            d.safe_commands
        );
        s
    }

    fn memory_table(&self) -> String {
        let (b, p) = self.memory();
        let minutes = self.run.seconds / 60.0;
        let transitions = self.p().learner.buffer_size;
        let row = |name: &str, m: Option<Memory>, hwm: Option<u64>, per: Option<u64>| {
            let Some(m) = m else {
                return vec![name.to_string(), "no samples".into()];
            };
            let growth = m.end as f64 - m.start as f64;
            vec![
                name.to_string(),
                format!("{:.1}", mib(m.start)),
                format!("{:.1}", mib(m.peak)),
                hwm.map_or_else(|| "n/a".into(), |h| format!("{:.1}", mib(h))),
                format!("{:.1}", mib(m.end)),
                format!("{:.2}", growth / 1024.0 / minutes.max(1e-9)),
                format!("{:.2}", m.slope_per_min / 1024.0),
                per.filter(|n| *n > 0).map_or_else(
                    || "n/a".into(),
                    |n| format!("{:.0}", growth * 1024.0 / n as f64),
                ),
            ]
        };
        let rows = vec![
            row(BRIDGE, b, self.run.hwm.0, None),
            row(POLICY, p, self.run.hwm.1, Some(transitions)),
        ];
        let mut s = table::markdown(
            &[
                "node",
                "start MiB",
                "peak MiB",
                "VmHWM MiB",
                "end MiB",
                "growth MiB/min",
                "steady MiB/min",
                "bytes per stored transition",
            ],
            &rows,
        );
        s += &format!(
            "\n{} samples; steady = least-squares slope after the first {:.0} s. The policy \
             keeps every transition ({transitions} at the end, replay capacity from its \
             checkpoint), so its RSS grows with the buffer until that is full.\n",
            self.run.samples.len(),
            (self.run.seconds * 0.25).min(60.0)
        );
        s
    }

    /// `report.json`: the run, both summaries as the nodes printed them, the bags' counts,
    /// the delivery, memory and the verdict (keys in this order).
    fn json(&self) -> ReportJson<'_> {
        let d = self.delivery();
        let (bridge_rss, policy_rss) = self.memory();
        let failures = self.failures();
        ReportJson {
            task: &self.task,
            minutes: self.minutes,
            seconds: self.run.seconds,
            steps_per_s: self.steps_per_s(),
            load: &self.load,
            out: util::rel(&self.out),
            sim_bridge_summary: self.b(),
            egtqc_policy_summary: self.p(),
            sim_bridge_exit_s: self.run.bridge.exit_s,
            egtqc_policy_exit_s: self.run.policy.exit_s,
            sim_bridge_bag: BagJson(&self.bridge_bag),
            egtqc_policy_bag: BagJson(&self.policy_bag),
            delivery: DeliveryJson {
                obs_published: d.obs_published,
                obs_received: d.obs_received,
                obs_missed_at_startup: d.obs_missed(),
                free_run_steps: d.free_run_steps,
                cmd_published: d.cmd_published,
                cmd_received: d.cmd_received,
                cmd_missed_at_shutdown: d.cmd_missed(),
                loop_stalls: d.stalls,
                safe_commands: d.safe_commands,
            },
            sim_bridge_rss: bridge_rss,
            egtqc_policy_rss: policy_rss,
            rss_samples: self
                .run
                .samples
                .iter()
                .map(|s| (s.t, s.bridge, s.policy))
                .collect(),
            pace: self.pace.as_ref(),
            pass: failures.is_empty(),
            failures,
        }
    }
}

/// What `report.json` holds; a struct, so its keys keep this order.
#[derive(Serialize)]
struct ReportJson<'a> {
    task: &'a str,
    minutes: f64,
    seconds: f64,
    steps_per_s: f64,
    load: &'a str,
    out: String,
    sim_bridge_summary: &'a BridgeSummary,
    egtqc_policy_summary: &'a PolicySummary,
    sim_bridge_exit_s: f64,
    egtqc_policy_exit_s: f64,
    sim_bridge_bag: BagJson<'a>,
    egtqc_policy_bag: BagJson<'a>,
    delivery: DeliveryJson,
    sim_bridge_rss: Option<Memory>,
    egtqc_policy_rss: Option<Memory>,
    /// `[seconds, sim_bridge KiB, egtqc_policy KiB]` per sample.
    rss_samples: Vec<(f64, u64, u64)>,
    pace: Option<&'a pace::Pace>,
    pass: bool,
    failures: Vec<String>,
}

/// A bag's counts as one object: each topic in the bag's order, then `total`.
struct BagJson<'a>(&'a BagCounts);

impl Serialize for BagJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let topics = self.0.topics.iter().map(|(t, c)| (t.as_str(), *c));
        s.collect_map(topics.chain([("total", self.0.total)]))
    }
}

/// [`Delivery`] with what it derives, for `report.json`.
#[derive(Serialize)]
struct DeliveryJson {
    obs_published: u64,
    obs_received: u64,
    obs_missed_at_startup: u64,
    free_run_steps: Option<u64>,
    cmd_published: u64,
    cmd_received: u64,
    cmd_missed_at_shutdown: u64,
    /// Watchdog steps after the first command (late round trips or losses; the counts say
    /// which).
    loop_stalls: Option<u64>,
    safe_commands: u64,
}

/// `20261216T194628Z`: the run folder's name, sortable, from the UTC time. Written out here
/// because xtask keeps to serde for dependencies (it builds in seconds, before anything
/// else); the libraries use chrono for the same.
fn utc_stamp(t: SystemTime) -> String {
    let secs = t
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &[&str]) -> Vec<String> {
        s.iter().map(|a| a.to_string()).collect()
    }

    #[test]
    fn parses_flags_and_defaults() {
        let o = parse(&[]).unwrap();
        assert_eq!(o.minutes, 10.0);
        assert!(o.checkpoint.ends_with("zoo/fetch-reach/checkpoint"));
        assert_eq!((o.task, o.domain), (None, DEFAULT_DOMAIN));
        let o = parse(&args(&[
            "--minutes",
            "2",
            "--task=dmc:walker-walk",
            "--domain",
            "9",
        ]))
        .unwrap();
        assert_eq!(o.minutes, 2.0);
        assert_eq!(o.task.as_deref(), Some("dmc:walker-walk"));
        assert_eq!(o.domain, 9);
        assert!(parse(&args(&["--minutes", "0"])).is_err());
        assert!(parse(&args(&["--domain", "300"])).is_err());
        assert!(parse(&args(&["--bogus", "1"])).is_err());
        assert!(parse(&args(&["extra"])).is_err());
        assert!(parse(&args(&["--minutes"])).is_err());
    }

    #[test]
    fn the_usage_lists_soak() {
        assert!(crate::USAGE.contains("  soak [--minutes M]"));
    }

    #[test]
    fn stamps_are_utc_civil_time() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_secs(1_797_450_388);
        assert_eq!(utc_stamp(t), "20261216T194628Z");
        assert_eq!(utc_stamp(SystemTime::UNIX_EPOCH), "19700101T000000Z");
    }

    #[test]
    fn reads_proc_status_fields() {
        let text = "Name:\tsim_bridge\nVmHWM:\t  99000 kB\nVmRSS:\t   96260 kB\n";
        assert_eq!(parse_status_kib(text, "VmRSS"), Some(96_260));
        assert_eq!(parse_status_kib(text, "VmHWM"), Some(99_000));
        assert_eq!(parse_status_kib(text, "VmSwap"), None);
    }

    #[test]
    fn reads_bag_info_and_the_head_of_an_echo() {
        let info = r#"{"message_count":5,"topics":[{"name":"/a","message_count":2},
                {"name":"/b","message_count":3}],"warnings":[]}"#;
        let c = parse_bag_info(info).unwrap();
        assert_eq!(
            (c.total, c.topic("/a"), c.topic("/b"), c.topic("/c")),
            (5, 2, 3, 0)
        );
        // A field the counts need, renamed, fails by name.
        let e = parse_bag_info(&info.replace("\"warnings\"", "\"repairs\"")).unwrap_err();
        assert!(e.to_string().contains("missing field `warnings`"), "{e}");
        let echo = format!(
            "{{\"topic\":\"/clock\"}}\n{{\"topic\":\"/clock\"}}\n{{\"topic\":\"{COMMANDS}\"}}\n\
             {{\"topic\":\"/clock\"}}\n"
        );
        assert_eq!(count_until_command(&echo), Some(2));
        assert_eq!(count_until_command("{\"topic\":\"/clock\"}\n"), None);
    }

    fn delivery() -> Delivery {
        // The numbers of a 25 s run: 41 watchdog steps, all of the free run.
        Delivery {
            obs_published: 13_527,
            obs_received: 13_487,
            free_run_steps: Some(41),
            stalls: Some(0),
            cmd_published: 13_222,
            cmd_received: 13_221,
            safe_commands: 0,
        }
    }

    #[test]
    fn startup_and_shutdown_gaps_are_not_losses() {
        let d = delivery();
        assert_eq!((d.obs_missed(), d.cmd_missed()), (40, 1));
        assert!(d.failures().is_empty(), "{:?}", d.failures());
    }

    #[test]
    fn gaps_beyond_the_ends_fail_and_late_round_trips_do_not() {
        let late = Delivery {
            stalls: Some(2),
            ..delivery()
        };
        assert!(late.failures().is_empty(), "every message accounted for");
        let never = Delivery {
            stalls: None,
            ..delivery()
        };
        assert!(never.failures()[0].contains("never closed"));
        let commands = Delivery {
            cmd_received: 13_000,
            ..delivery()
        };
        assert!(commands.failures()[0].contains("commands not received"));
        let extra = Delivery {
            cmd_received: 13_223,
            ..delivery()
        };
        assert!(extra.failures()[0].contains("more commands than"));
        let early = Delivery {
            obs_received: 13_000,
            ..delivery()
        };
        assert!(early.failures()[0].contains("observations not received"));
    }

    #[test]
    fn memory_slope_skips_the_warmup() {
        let samples: Vec<(f64, u64)> = (0..20)
            .map(|i| {
                let t = f64::from(i) * 5.0;
                (
                    t,
                    if t < 20.0 {
                        1000 + 100 * i as u64
                    } else {
                        2000 + i as u64
                    },
                )
            })
            .collect();
        let m = Memory::of(&samples, 20.0).unwrap();
        assert_eq!((m.start, m.end), (1000, 2019));
        assert_eq!(m.peak, 2019);
        assert!((m.slope_per_min - 12.0).abs() < 1e-9, "{m:?}");
        assert_eq!(slope(&[(0.0, 1)]), None);
    }
}
