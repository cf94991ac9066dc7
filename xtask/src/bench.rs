//! `cargo xtask bench [update|learning|env|all] [--quick]`.
//!
//! * update: gradient-update throughput and peak RSS of `egtqc bench update` against
//!   sb3-contrib's TQC on PyTorch (`bench/sb3_tqc_update.py`) and sbx's jitted TQC on JAX
//!   (`bench/sbx_tqc_update.py`), side by side, with the SGEMM ceilings of egtqc's `gemm`
//!   and of PyTorch's BLAS (`bench/torch_sgemm_peak.py`).
//! * learning: Pendulum-v1 learning curves for EG-TQC and plain TQC, 3 seeds.
//! * env: environment steps/s of `egtqc bench env` against dm_control / Gymnasium-Robotics
//!   (`bench/env_step.py`) on the same tasks, in the same run.
//! * ros: `get_action` round trips from Rust and rclpy, in-process inference, and the
//!   bridge's control-loop lateness with and without recording (`ros_bench`).
//! * bag: MCAP write throughput and the recorder's cost on the caller (`egtqc bench bag`).
//! * autosave: the longest gap between the policy node's commands with and without its
//!   autosave, walker-walk in real time with a 10⁵- and a 10⁶-transition buffer
//!   (`autosave_bench`).
//! * lossy: the two nodes over a lossy, slow loopback (5 % and 20 % loss, 20 ± 5 ms, both),
//!   impaired in user space by the preloaded `tools/lossy_net/` shim, the kernel having no
//!   netem (`lossy_bench`).
//!
//! Results are printed as Markdown tables and written under `target/bench/`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::demo::{self, TrainSummary, PENDULUM_CONFIG};
use crate::object::{self, Object};
use crate::provision;
use crate::table;
use crate::util::{self, Arg, Args, Error, Result};

pub const UPDATE_CRITICS: [u32; 2] = [2, 5];
pub const THREADS: u32 = 2;
pub const QUICK_UPDATES: u32 = 50;
pub const LEARNING_ALGOS: [&str; 2] = ["eg-tqc", "tqc"];
pub const LEARNING_SEEDS: [u64; 3] = [0, 1, 2];
pub const QUICK_STEPS: u64 = 3000;
/// Pendulum-v1 counts as solved at a final evaluation return of at least this.
pub const SOLVED_RETURN: f64 = -250.0;
const SB3_SCRIPT: &str = "bench/sb3_tqc_update.py";
const SBX_SCRIPT: &str = "bench/sbx_tqc_update.py";
const SGEMM_SCRIPT: &str = "bench/torch_sgemm_peak.py";
/// The critic counts sbx runs: its TQC has two critics hard-wired.
pub const SBX_CRITICS: [u32; 1] = [2];
const SBX_NOTE: &str = "sbx's TQC has exactly two critics (`qf1_state`, `qf2_state`; its \
                        `n_critics` only changes how many quantiles are kept)";
/// Tasks of the env-step benchmark (plus [`ENV_OPTIONAL_TASK`] where `egtqc env list` has it).
pub const ENV_TASKS: [&str; 4] = [
    "dmc:hopper-hop",
    "dmc:walker-walk",
    "fetch:reach",
    "fetch:pick-and-place",
];
pub const ENV_OPTIONAL_TASK: &str = "dmc:humanoid-run";
pub const ENV_STEPS: u64 = 20_000;
pub const QUICK_ENV_STEPS: u64 = 2_000;
const ENV_SCRIPT: &str = "bench/env_step.py";
/// Copies of the task in the parallel-collection measurement of `bench env`.
pub const COLLECT_ENVS: [usize; 3] = [1, 2, 4];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    Update,
    Learning,
    Env,
    Ros,
    Bag,
    Autosave,
    Lossy,
    All,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    pub which: Which,
    pub quick: bool,
}

pub fn parse(args: &[String]) -> Result<Options> {
    let mut opts = Options {
        which: Which::All,
        quick: false,
    };
    let mut which_seen = false;
    let mut it = Args::new(args);
    while let Some(arg) = it.next_arg() {
        match arg {
            Arg::Flag("quick", v) => {
                util::no_value("quick", v)?;
                opts.quick = true;
            }
            Arg::Flag(name, _) => {
                return Err(Error::usage(format!("bench: unknown option --{name}")))
            }
            Arg::Positional(p) if !which_seen => {
                which_seen = true;
                opts.which = match p {
                    "update" => Which::Update,
                    "learning" => Which::Learning,
                    "env" => Which::Env,
                    "ros" => Which::Ros,
                    "bag" => Which::Bag,
                    "autosave" => Which::Autosave,
                    "lossy" => Which::Lossy,
                    "all" => Which::All,
                    other => {
                        return Err(Error::usage(format!(
                            "bench: unknown benchmark `{other}` (expected update, learning, env, ros, bag, autosave, lossy or all)"
                        )))
                    }
                };
            }
            Arg::Positional(p) => {
                return Err(Error::usage(format!("bench: unexpected argument `{p}`")))
            }
        }
    }
    Ok(opts)
}

pub fn run_cli(args: &[String]) -> Result<()> {
    run(parse(args)?)
}

pub fn run(opts: Options) -> Result<()> {
    // `bench lossy` runs only the workspace's own binaries: no benchmark venv to provision.
    provision::run(provision::Options {
        bench: opts.which != Which::Lossy,
    })?;

    util::header("bench: building egtqc (release)");
    util::run(util::cargo().args(["build", "--release", "-p", "egtqc_cli", "--bin", "egtqc"]))?;
    let bin = util::target_dir().join("release").join("egtqc");
    let out_dir = util::target_dir().join("bench");
    util::create_dir_all(&out_dir)?;

    if matches!(opts.which, Which::Update | Which::All) {
        run_update(&bin, &out_dir, opts.quick)?;
    }
    if matches!(opts.which, Which::Learning | Which::All) {
        run_learning(&bin, &out_dir, opts.quick)?;
    }
    if matches!(opts.which, Which::Env | Which::All) {
        run_env(&bin, &out_dir, opts.quick)?;
    }
    if matches!(opts.which, Which::Ros | Which::All) {
        util::header("bench ros: get_action latency, inference, control-loop timing");
        util::run(util::cargo().args(["build", "--release", "--workspace", "--bins"]))?;
        let mut c =
            std::process::Command::new(util::target_dir().join("release").join("ros_bench"));
        c.arg("--out").arg(out_dir.join("ros"));
        if opts.quick {
            c.arg("--quick");
        }
        util::run(&mut c)?;
    }
    if matches!(opts.which, Which::Autosave | Which::All) {
        util::header("bench autosave: command gaps with and without the node's autosave");
        util::run(util::cargo().args(["build", "--release", "--workspace", "--bins"]))?;
        let exe = util::target_dir().join("release").join("autosave_bench");
        let mut c = std::process::Command::new(exe);
        c.arg("--out").arg(out_dir.join("autosave"));
        if opts.quick {
            c.arg("--quick");
        }
        util::run(&mut c)?;
    }
    if matches!(opts.which, Which::Lossy | Which::All) {
        util::header("bench lossy: the nodes over a lossy, slow loopback (LD_PRELOAD shim)");
        util::run(util::cargo().args(["build", "--release", "--workspace", "--bins"]))?;
        util::run(util::cargo().args(["build", "--release", "-p", "egtqc_lossy_net"]))?;
        let exe = util::target_dir().join("release").join("lossy_bench");
        let mut c = std::process::Command::new(exe);
        c.arg("--out").arg(out_dir.join("lossy"));
        if opts.quick {
            c.arg("--quick");
        }
        util::run(&mut c)?;
    }
    if matches!(opts.which, Which::Bag | Which::All) {
        util::header("bench bag: MCAP writing (JointState, 10 joints)");
        let mut c = std::process::Command::new(&bin);
        c.args(["bench", "bag"]);
        if opts.quick {
            c.args(["--messages", "20000"]);
        }
        util::run(&mut c)?;
    }
    Ok(())
}

// ---------------------------------------------------------------- update ---

/// One critic count's raw results from egtqc and its peers.
#[derive(Debug, Clone)]
pub struct UpdateRow {
    pub critics: u32,
    pub egtqc: Object,
    /// sb3-contrib's `TQC.train` on PyTorch ([`SB3_SCRIPT`]).
    pub sb3: Object,
    /// sbx's jitted `TQC.train` on JAX/XLA ([`SBX_SCRIPT`]); `None` where sbx cannot run
    /// this critic count (see [`SBX_CRITICS`]).
    pub sbx: Option<Object>,
}

/// `a[key] / b[key]`, if both are numbers and the divisor is not 0.
fn ratio_of(a: &Object, b: &Object, key: &str) -> Option<f64> {
    let (a, b) = (a.num(key)?, b.num(key)?);
    (b != 0.0).then(|| a / b)
}

impl UpdateRow {
    /// egtqc updates/s divided by sb3-contrib's.
    pub fn speed_ratio_sb3(&self) -> Option<f64> {
        ratio_of(&self.egtqc, &self.sb3, "updates_per_s")
    }

    /// egtqc updates/s divided by sbx's.
    pub fn speed_ratio_sbx(&self) -> Option<f64> {
        ratio_of(&self.egtqc, self.sbx.as_ref()?, "updates_per_s")
    }

    /// The implementations of this row, by name.
    fn impls(&self) -> Vec<(&'static str, &Object)> {
        let mut v = vec![("egtqc", &self.egtqc), ("sb3-contrib", &self.sb3)];
        if let Some(sbx) = &self.sbx {
            v.push(("sbx", sbx));
        }
        v
    }
}

fn update_flags(critics: u32, quick: bool) -> Vec<String> {
    let mut a = vec![
        "--critics".to_string(),
        critics.to_string(),
        "--threads".to_string(),
        THREADS.to_string(),
        "--json".to_string(),
    ];
    if quick {
        a.extend(["--updates".to_string(), QUICK_UPDATES.to_string()]);
    }
    a
}

fn run_json(c: &mut std::process::Command) -> Result<Object> {
    let stdout = util::run_stdout(c)?;
    let v = Object::from_stdout(&stdout)
        .map_err(|e| Error::new(format!("{}: {e}", util::display(c))))?;
    println!("{v}");
    Ok(v)
}

fn run_update(bin: &Path, out_dir: &Path, quick: bool) -> Result<()> {
    util::header("bench update: egtqc vs sb3-contrib and sbx TQC update throughput");
    for script in [SB3_SCRIPT, SBX_SCRIPT, SGEMM_SCRIPT] {
        if !util::root().join(script).is_file() {
            return Err(Error::new(format!("{script} does not exist")));
        }
    }
    let python = provision::torch_python();
    if !python.is_file() {
        return Err(Error::new(format!(
            "bench update: {} is missing; run `cargo xtask provision --bench`",
            util::rel(&python)
        )));
    }

    util::header("bench update: PyTorch SGEMM ceiling");
    let torch_sgemm = run_json(util::cmd(&python).args([
        SGEMM_SCRIPT,
        "--threads",
        &THREADS.to_string(),
        "1",
        "--json",
    ]))?;

    let mut rows = Vec::new();
    for critics in UPDATE_CRITICS {
        util::header(&format!("bench update: {critics} critics"));
        let flags = update_flags(critics, quick);
        let egtqc = run_json(util::cmd(bin).args(["bench", "update"]).args(&flags))?;
        let sb3 = run_json(util::cmd(&python).arg(SB3_SCRIPT).args(&flags))?;
        let sbx = if SBX_CRITICS.contains(&critics) {
            Some(run_json(util::cmd(&python).arg(SBX_SCRIPT).args(&flags))?)
        } else {
            println!("sbx: skipped ({SBX_NOTE})");
            None
        };
        rows.push(UpdateRow {
            critics,
            egtqc,
            sb3,
            sbx,
        });
    }
    for r in &rows {
        for (name, v) in r.impls() {
            if v.num("updates_per_s").is_none() {
                eprintln!(
                    "warning: {name} (critics {}) reported no numeric updates_per_s",
                    r.critics
                );
            }
        }
    }

    let md = update_markdown(&rows, &torch_sgemm, quick);
    util::header("bench update: results");
    print!("{md}");
    let json_path = out_dir.join("update.json");
    let md_path = out_dir.join("update.md");
    util::write(
        &json_path,
        object::pretty(&update_json(&rows, &torch_sgemm, quick)),
    )?;
    util::write(&md_path, &md)?;
    println!(
        "wrote {} and {}",
        util::rel(&json_path),
        util::rel(&md_path)
    );

    util::header("bench update: replay buffer memory");
    let capacity = if quick { "100000" } else { "1000000" };
    let replay =
        run_json(util::cmd(bin).args(["bench", "replay", "--capacity", capacity, "--json"]))?;
    println!(
        "replay of {capacity} transitions: raw {:.1} MB, resident growth {:.1} MB, ratio {:.3} (bound 1.1)",
        replay.num("raw_mb").unwrap_or(f64::NAN),
        replay.num("rss_growth_mb").unwrap_or(f64::NAN),
        replay.num("ratio").unwrap_or(f64::NAN)
    );
    let replay_path = out_dir.join("replay.json");
    util::write(&replay_path, format!("{replay:#}\n"))?;
    println!("wrote {}", util::rel(&replay_path));
    Ok(())
}

/// `torch_sgemm_peak.py`'s best GFLOP/s with `threads` threads.
fn torch_peak(torch_sgemm: &Object, threads: u32) -> Option<f64> {
    torch_sgemm.num(&format!("sgemm_peak_gflops_{threads}t"))
}

/// The side-by-side table: one row per critic count, both peers' updates/s and egtqc's
/// speed-up over each, peak RSS, and the SGEMM ceilings (egtqc's `gemm`, torch's BLAS).
pub fn update_table(rows: &[UpdateRow], torch_sgemm: &Object) -> String {
    let headers = [
        "critics",
        "egtqc updates/s",
        "sb3-contrib updates/s",
        "egtqc/sb3",
        "sbx updates/s",
        "egtqc/sbx",
        "egtqc RSS MB",
        "sb3 RSS MB",
        "sbx RSS MB",
        "egtqc gemm peak GFLOP/s",
        "torch SGEMM peak GFLOP/s (2 thr / 1 thr)",
    ];
    let torch_peaks = format!(
        "{} / {}",
        table::fixed(torch_peak(torch_sgemm, THREADS), 1),
        table::fixed(torch_peak(torch_sgemm, 1), 1)
    );
    let sbx_num = |r: &UpdateRow, key: &str| r.sbx.as_ref().and_then(|j| j.num(key));
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.critics.to_string(),
                table::fixed(r.egtqc.num("updates_per_s"), 1),
                table::fixed(r.sb3.num("updates_per_s"), 1),
                table::fixed(r.speed_ratio_sb3(), 2),
                table::fixed(sbx_num(r, "updates_per_s"), 1),
                table::fixed(r.speed_ratio_sbx(), 2),
                table::fixed(r.egtqc.num("peak_rss_mb"), 1),
                table::fixed(r.sb3.num("peak_rss_mb"), 1),
                table::fixed(sbx_num(r, "peak_rss_mb"), 1),
                table::fixed(r.egtqc.num("sgemm_peak_gflops"), 1),
                torch_peaks.clone(),
            ]
        })
        .collect();
    table::markdown(&headers, &cells)
}

/// Keys shown in the fixed columns of [`update_details_table`]; every other numeric field
/// becomes an extra column.
const UPDATE_FIXED_KEYS: [&str; 3] = ["updates_per_s", "peak_rss_mb", "critics"];

fn extra_numeric_keys(rows: &[UpdateRow]) -> Vec<String> {
    let mut keys: Vec<String> = Vec::new();
    for r in rows {
        for (_, v) in r.impls() {
            for (k, field) in v.fields() {
                let numeric = field.is_number();
                if numeric && !UPDATE_FIXED_KEYS.contains(&k.as_str()) && !keys.contains(k) {
                    keys.push(k.clone());
                }
            }
        }
    }
    keys
}

/// Every numeric field each implementation reported, one row per implementation and
/// critic count.
pub fn update_details_table(rows: &[UpdateRow]) -> String {
    let extras = extra_numeric_keys(rows);
    let mut headers = vec!["implementation", "critics", "updates/s", "peak RSS MB"];
    headers.extend(extras.iter().map(String::as_str));
    let mut cells = Vec::new();
    for r in rows {
        for (name, v) in r.impls() {
            let mut row = vec![
                name.to_string(),
                r.critics.to_string(),
                table::fixed(v.num("updates_per_s"), 1),
                table::fixed(v.num("peak_rss_mb"), 1),
            ];
            row.extend(
                extras
                    .iter()
                    .map(|k| v.num(k).map(table::num).unwrap_or_default()),
            );
            cells.push(row);
        }
    }
    table::markdown(&headers, &cells)
}

/// What a peer ran on, from the version fields of its JSON (`key=value, ...`).
fn versions(v: &Object, keys: &[&str]) -> String {
    keys.iter()
        .filter_map(|k| v.text(k).map(|t| format!("{k} {t}")))
        .collect::<Vec<_>>()
        .join(", ")
}

fn update_markdown(rows: &[UpdateRow], torch_sgemm: &Object, quick: bool) -> String {
    let mode = if quick {
        format!(", quick ({QUICK_UPDATES} updates)")
    } else {
        String::new()
    };
    let sb3 = rows
        .first()
        .map(|r| versions(&r.sb3, &["sb3_contrib", "torch"]))
        .unwrap_or_default();
    let sbx = rows
        .iter()
        .find_map(|r| r.sbx.as_ref())
        .map(|j| versions(j, &["sbx", "jax", "jaxlib"]))
        .unwrap_or_default();
    let blas = torch_sgemm.text("blas").unwrap_or_else(|| "n/a".into());
    format!(
        "# Update throughput: egtqc vs sb3-contrib (PyTorch) and sbx (JAX)\n\n\
         {THREADS} threads{mode}. egtqc/peer = egtqc updates/s ÷ the peer's updates/s. \
         sb3-contrib: {sb3}. sbx: {sbx}; {SBX_NOTE}, so only N = 2 has sbx numbers. \
         egtqc gemm peak: two single-threaded `gemm` products at once (egtqc's own ceiling); \
         torch SGEMM peak: `torch.mm` ({blas}) with `torch.set_num_threads(2)` and (1), best of \
         256², 512², 1024².\n\n{}\n## Every reported field\n\n{}",
        update_table(rows, torch_sgemm),
        update_details_table(rows)
    )
}

/// `update.json`: the raw results of every peer, as printed, and egtqc's ratios to them (null
/// where there is none). A struct, so the file's keys keep this order.
#[derive(Debug, Serialize)]
pub struct UpdateJson<'a> {
    threads: u32,
    quick: bool,
    torch_sgemm: &'a Object,
    rows: Vec<UpdateJsonRow<'a>>,
}

/// One critic count of [`UpdateJson`].
#[derive(Debug, Serialize)]
struct UpdateJsonRow<'a> {
    critics: u32,
    egtqc: &'a Object,
    sb3: &'a Object,
    sbx: Option<&'a Object>,
    ratio_updates_per_s_sb3: Option<f64>,
    ratio_updates_per_s_sbx: Option<f64>,
    ratio_peak_rss_mb_sb3: Option<f64>,
    ratio_peak_rss_mb_sbx: Option<f64>,
}

pub fn update_json<'a>(
    rows: &'a [UpdateRow],
    torch_sgemm: &'a Object,
    quick: bool,
) -> UpdateJson<'a> {
    let rows = rows
        .iter()
        .map(|r| UpdateJsonRow {
            critics: r.critics,
            egtqc: &r.egtqc,
            sb3: &r.sb3,
            sbx: r.sbx.as_ref(),
            ratio_updates_per_s_sb3: r.speed_ratio_sb3(),
            ratio_updates_per_s_sbx: r.speed_ratio_sbx(),
            ratio_peak_rss_mb_sb3: ratio_of(&r.egtqc, &r.sb3, "peak_rss_mb"),
            ratio_peak_rss_mb_sbx: r
                .sbx
                .as_ref()
                .and_then(|s| ratio_of(&r.egtqc, s, "peak_rss_mb")),
        })
        .collect();
    UpdateJson {
        threads: THREADS,
        quick,
        torch_sgemm,
        rows,
    }
}

// -------------------------------------------------------------- learning ---

#[derive(Debug, Clone, PartialEq)]
pub struct LearningRow {
    pub algo: String,
    pub seed: u64,
    pub final_return: Option<f64>,
    pub best_return: Option<f64>,
    pub wall_s: Option<f64>,
}

impl LearningRow {
    pub fn from_summary(algo: &str, seed: u64, summary: &TrainSummary) -> Self {
        LearningRow {
            algo: algo.to_string(),
            seed,
            final_return: summary.final_eval_mean_return,
            best_return: summary.best_eval_mean_return,
            wall_s: summary.wall_s,
        }
    }

    pub fn solved(&self) -> bool {
        self.final_return.is_some_and(|r| r >= SOLVED_RETURN)
    }
}

pub fn learning_run_dir(out_dir: &Path, algo: &str, seed: u64) -> PathBuf {
    out_dir.join("learning").join(format!("{algo}-s{seed}"))
}

fn run_learning(bin: &Path, out_dir: &Path, quick: bool) -> Result<()> {
    util::header("bench learning: Pendulum-v1, EG-TQC vs TQC");
    let mut rows = Vec::new();
    let mut run_dirs = Vec::new();
    for algo in LEARNING_ALGOS {
        for seed in LEARNING_SEEDS {
            let dir = learning_run_dir(out_dir, algo, seed);
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(|e| {
                    Error::new(format!("could not remove old run {}: {e}", util::rel(&dir)))
                })?;
            }
            util::header(&format!("bench learning: {algo} seed {seed}"));
            let mut c = util::cmd(bin);
            c.args(["train", "--config", PENDULUM_CONFIG, "--algo", algo])
                .args(["--seed", &seed.to_string(), "--out", &util::rel(&dir)]);
            if quick {
                c.args(["--steps", &QUICK_STEPS.to_string()]);
            }
            util::run(&mut c)?;
            let summary = demo::read_summary(&dir)?;
            rows.push(LearningRow::from_summary(algo, seed, &summary));
            run_dirs.push(dir);
        }
    }

    let md = learning_markdown(&rows, quick);
    util::header("bench learning: results");
    print!("{md}");
    let md_path = out_dir.join("learning.md");
    util::write(&md_path, &md)?;
    println!("wrote {}", util::rel(&md_path));

    let svg = out_dir.join("learning").join("pendulum.svg");
    util::header("bench learning: plot");
    util::run(
        util::cmd(bin)
            .arg("plot")
            .args(run_dirs.iter().map(|d| util::rel(d)))
            .args([
                "--out",
                &util::rel(&svg),
                "--title",
                "Pendulum-v1: EG-TQC vs TQC",
            ]),
    )?;
    println!("wrote {}", util::rel(&svg));
    Ok(())
}

pub fn learning_table(rows: &[LearningRow]) -> String {
    let headers = [
        "algo",
        "seed",
        "final eval mean return",
        "best eval return",
        "wall s",
        "≥ −250",
    ];
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.algo.clone(),
                r.seed.to_string(),
                table::fixed(r.final_return, 1),
                table::fixed(r.best_return, 1),
                table::fixed(r.wall_s, 1),
                if r.solved() { "yes" } else { "no" }.to_string(),
            ]
        })
        .collect();
    table::markdown(&headers, &cells)
}

/// One line per algorithm: mean final return over seeds and how many solved.
pub fn learning_summary(rows: &[LearningRow]) -> String {
    let mut out = String::new();
    let mut algos: Vec<&str> = Vec::new();
    for r in rows {
        if !algos.contains(&r.algo.as_str()) {
            algos.push(&r.algo);
        }
    }
    for algo in algos {
        let of: Vec<&LearningRow> = rows.iter().filter(|r| r.algo == algo).collect();
        let finals: Vec<f64> = of.iter().filter_map(|r| r.final_return).collect();
        let mean = (!finals.is_empty()).then(|| finals.iter().sum::<f64>() / finals.len() as f64);
        let solved = of.iter().filter(|r| r.solved()).count();
        out.push_str(&format!(
            "- {algo}: mean final eval return {} over {} seeds; {solved}/{} at or above {SOLVED_RETURN}\n",
            table::fixed(mean, 1),
            finals.len(),
            of.len(),
        ));
    }
    out
}

fn learning_markdown(rows: &[LearningRow], quick: bool) -> String {
    let steps = if quick {
        format!("{QUICK_STEPS} steps (quick)")
    } else {
        format!("steps from {PENDULUM_CONFIG}")
    };
    format!(
        "# Pendulum-v1 learning: EG-TQC vs TQC\n\n{steps}.\n\n{}\n{}",
        learning_table(rows),
        learning_summary(rows)
    )
}

// ------------------------------------------------------------------- env ---

/// One task's env-step throughput from both implementations.
#[derive(Debug, Clone)]
pub struct EnvPair {
    pub task: String,
    pub egtqc: Object,
    pub python: Object,
}

impl EnvPair {
    /// egtqc steps/s divided by the Python reference's steps/s.
    pub fn ratio(&self) -> Option<f64> {
        let (a, b) = (
            self.egtqc.num("steps_per_s")?,
            self.python.num("steps_per_s")?,
        );
        (b != 0.0).then(|| a / b)
    }
}

/// The interpreter of the reference-environment venv (dm_control and Gymnasium-Robotics).
fn env_python() -> Result<PathBuf> {
    let python = provision::parity_venv_dir().join("bin").join("python");
    if !python.is_file() {
        return Err(Error::new(format!(
            "bench env: {} is missing; run `cargo xtask provision`",
            util::rel(&python)
        )));
    }
    Ok(python)
}

/// The benchmark's tasks: [`ENV_TASKS`], plus [`ENV_OPTIONAL_TASK`] if `env_list` names it.
pub fn env_tasks(env_list: &str) -> Vec<String> {
    let mut tasks: Vec<String> = ENV_TASKS.iter().map(|t| t.to_string()).collect();
    if env_list.lines().any(|l| l.trim() == ENV_OPTIONAL_TASK) {
        tasks.push(ENV_OPTIONAL_TASK.to_string());
    }
    tasks
}

fn run_env(bin: &Path, out_dir: &Path, quick: bool) -> Result<()> {
    util::header("bench env: egtqc vs dm_control / Gymnasium-Robotics env steps/s");
    let script = util::root().join(ENV_SCRIPT);
    if !script.is_file() {
        return Err(Error::new(format!("{ENV_SCRIPT} does not exist")));
    }
    let tasks = env_tasks(&util::run_stdout(util::cmd(bin).args(["env", "list"]))?);
    // Check the venv before spending time on measurements.
    let python = env_python()?;
    let steps = if quick { QUICK_ENV_STEPS } else { ENV_STEPS }.to_string();
    let mut pairs = Vec::new();
    for task in &tasks {
        util::header(&format!("bench env: {task}"));
        let egtqc = run_json(
            util::cmd(bin)
                .args(["bench", "env", "--task", task, "--steps", &steps])
                .arg("--json"),
        )?;
        let py = run_json(
            util::cmd(&python)
                .env("MUJOCO_GL", "disable")
                .arg(ENV_SCRIPT)
                .args(["--task", task, "--steps", &steps, "--json"]),
        )?;
        pairs.push(EnvPair {
            task: task.clone(),
            egtqc,
            python: py,
        });
    }

    let mut collect = Vec::new();
    for task in &tasks {
        util::header(&format!("bench env: {task}, parallel collection"));
        let runs = COLLECT_ENVS
            .iter()
            .map(|n| {
                run_json(util::cmd(bin).args([
                    "bench",
                    "collect",
                    "--task",
                    task,
                    "--envs",
                    &n.to_string(),
                    "--steps",
                    &steps,
                    "--json",
                ]))
            })
            .collect::<Result<Vec<_>>>()?;
        collect.push(CollectRow {
            task: task.clone(),
            runs,
        });
    }

    let md = format!(
        "{}
{}",
        env_markdown(&pairs, &steps),
        collect_markdown(&collect)
    );
    util::header("bench env: results");
    print!("{md}");
    let md_path = out_dir.join("env.md");
    let json_path = out_dir.join("env.json");
    util::write(&md_path, &md)?;
    /// `env.json`, keys in this order.
    #[derive(Serialize)]
    struct EnvFile<'a> {
        python_comparison: Vec<EnvJson<'a>>,
        collection: Vec<&'a Object>,
    }
    let json = EnvFile {
        python_comparison: env_json(&pairs),
        collection: collect.iter().flat_map(|c| &c.runs).collect(),
    };
    util::write(&json_path, object::pretty(&json))?;
    println!(
        "wrote {} and {}",
        util::rel(&md_path),
        util::rel(&json_path)
    );
    Ok(())
}

pub fn env_table(pairs: &[EnvPair]) -> String {
    let headers = [
        "task",
        "egtqc steps/s",
        "python steps/s",
        "python impl",
        "ratio egtqc/python",
    ];
    let rows: Vec<Vec<String>> = pairs
        .iter()
        .map(|p| {
            vec![
                p.task.clone(),
                table::fixed(p.egtqc.num("steps_per_s"), 0),
                table::fixed(p.python.num("steps_per_s"), 0),
                p.python.text("impl").unwrap_or_else(|| "n/a".to_string()),
                table::fixed(p.ratio(), 2),
            ]
        })
        .collect();
    table::markdown(&headers, &rows)
}

fn env_markdown(pairs: &[EnvPair], steps: &str) -> String {
    format!(
        "# Env-step throughput: egtqc vs dm_control / Gymnasium-Robotics\n\n\
         {steps} steps per task, uniformly random actions, one thread, reset + step timed. \
         Ratio = egtqc steps/s ÷ Python steps/s.\n\n{}",
        env_table(pairs)
    )
}

/// One task's collection throughput for each of [`COLLECT_ENVS`].
#[derive(Debug, Clone)]
pub struct CollectRow {
    pub task: String,
    pub runs: Vec<Object>,
}

pub fn collect_table(rows: &[CollectRow]) -> String {
    let mut headers = vec!["task".to_string()];
    headers.extend(COLLECT_ENVS.iter().map(|n| format!("{n} env(s) steps/s")));
    headers.extend(
        COLLECT_ENVS[1..]
            .iter()
            .map(|n| format!("speed-up {n} vs 1")),
    );
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let rate = |i: usize| r.runs.get(i).and_then(|j| j.num("steps_per_s"));
            let mut row = vec![r.task.clone()];
            row.extend((0..COLLECT_ENVS.len()).map(|i| table::fixed(rate(i), 0)));
            row.extend((1..COLLECT_ENVS.len()).map(|i| {
                let ratio = rate(i).zip(rate(0)).map(|(a, b)| a / b);
                table::fixed(ratio, 2)
            }));
            row
        })
        .collect();
    let headers: Vec<&str> = headers.iter().map(String::as_str).collect();
    table::markdown(&headers, &cells)
}

fn collect_markdown(rows: &[CollectRow]) -> String {
    format!(
        "## Parallel collection (`egtqc bench collect`)\n\n\
         The trainer's collector with 1, 2 and 4 copies of the task on their own threads: \
         random actions, steps stored in a replay buffer, wall clock, no learning. This \
         machine has {} CPU(s).\n\n{}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        collect_table(rows)
    )
}

/// One task of `env.json`'s `python_comparison`: both raw results and their ratio.
#[derive(Debug, Serialize)]
struct EnvJson<'a> {
    task: &'a str,
    egtqc: &'a Object,
    python: &'a Object,
    ratio_steps_per_s: Option<f64>,
}

fn env_json(pairs: &[EnvPair]) -> Vec<EnvJson<'_>> {
    pairs
        .iter()
        .map(|p| EnvJson {
            task: &p.task,
            egtqc: &p.egtqc,
            python: &p.python,
            ratio_steps_per_s: p.ratio(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &[&str]) -> Vec<String> {
        s.iter().map(|a| a.to_string()).collect()
    }

    #[test]
    fn parses_bench_args() {
        let all = Options {
            which: Which::All,
            quick: false,
        };
        assert_eq!(parse(&[]).unwrap(), all);
        let o = parse(&args(&["--quick", "update"])).unwrap();
        assert_eq!((o.which, o.quick), (Which::Update, true));
        assert_eq!(parse(&args(&["learning"])).unwrap().which, Which::Learning);
        assert_eq!(parse(&args(&["env", "--quick"])).unwrap().which, Which::Env);
        assert_eq!(parse(&args(&["lossy"])).unwrap().which, Which::Lossy);
        assert!(parse(&args(&["nope"])).is_err());
        assert!(parse(&args(&["update", "learning"])).is_err());
        assert!(parse(&args(&["--fast"])).is_err());
    }

    #[test]
    fn update_flags_quick() {
        assert_eq!(
            update_flags(5, true).join(" "),
            "--critics 5 --threads 2 --json --updates 50"
        );
        assert_eq!(
            update_flags(2, false).join(" "),
            "--critics 2 --threads 2 --json"
        );
    }

    fn row(critics: u32, egtqc: &str, sb3: &str, sbx: Option<&str>) -> UpdateRow {
        UpdateRow {
            critics,
            egtqc: Object::from_stdout(egtqc).unwrap(),
            sb3: Object::from_stdout(sb3).unwrap(),
            sbx: sbx.map(|s| Object::from_stdout(s).unwrap()),
        }
    }

    fn cells(l: &str) -> Vec<String> {
        l.split('|')
            .map(|c| c.trim().to_string())
            .filter(|c| !c.is_empty())
            .collect()
    }

    fn update_rows() -> Vec<UpdateRow> {
        vec![
            row(
                2,
                r#"{"updates_per_s": 900.0, "peak_rss_mb": 40.25, "sgemm_peak_gflops": 110.5, "fraction_of_peak": 0.4123, "impl": "egtqc"}"#,
                "loading torch\n{\"updates_per_s\": 300, \"peak_rss_mb\": 410.0, \"sb3_contrib\": \"2.9.2\", \"torch\": \"2.15.0\"}",
                Some(
                    r#"{"impl": "sbx", "updates_per_s": 450, "peak_rss_mb": 800.04, "compile_s": 4.5, "sbx": "0.28.0", "jax": "0.10.2"}"#,
                ),
            ),
            row(
                5,
                r#"{"updates_per_s": 400, "peak_rss_mb": 60, "sgemm_peak_gflops": 100}"#,
                r#"{"updates_per_s": 0, "peak_rss_mb": 500}"#,
                None,
            ),
        ]
    }

    fn torch_sgemm() -> Object {
        Object::from_stdout(
            r#"{"impl": "torch", "blas": "mkl", "sgemm_peak_gflops_2t": 150.04, "sgemm_peak_gflops_1t": 80.0}"#,
        )
        .unwrap()
    }

    #[test]
    fn update_table_side_by_side() {
        let rows = update_rows();
        assert_eq!(rows[0].speed_ratio_sb3(), Some(3.0));
        assert_eq!(rows[0].speed_ratio_sbx(), Some(2.0));
        assert_eq!(rows[1].speed_ratio_sb3(), None, "a peer at 0 updates/s");
        assert_eq!(rows[1].speed_ratio_sbx(), None, "no sbx run");
        let t = update_table(&rows, &torch_sgemm());
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4, "{t}");
        assert_eq!(
            cells(lines[0]),
            [
                "critics",
                "egtqc updates/s",
                "sb3-contrib updates/s",
                "egtqc/sb3",
                "sbx updates/s",
                "egtqc/sbx",
                "egtqc RSS MB",
                "sb3 RSS MB",
                "sbx RSS MB",
                "egtqc gemm peak GFLOP/s",
                "torch SGEMM peak GFLOP/s (2 thr / 1 thr)"
            ]
        );
        assert!(lines[1].starts_with("|---"));
        assert_eq!(
            cells(lines[2]),
            [
                "2",
                "900.0",
                "300.0",
                "3.00",
                "450.0",
                "2.00",
                "40.2",
                "410.0",
                "800.0",
                "110.5",
                "150.0 / 80.0"
            ]
        );
        assert_eq!(
            cells(lines[3]),
            [
                "5",
                "400.0",
                "0.0",
                "n/a",
                "n/a",
                "n/a",
                "60.0",
                "500.0",
                "n/a",
                "100.0",
                "150.0 / 80.0"
            ]
        );
        // Without the torch ceiling the cells say so.
        let t = update_table(&rows[1..], &Object::default());
        assert!(t.contains("| n/a / n/a "), "{t}");
    }

    #[test]
    fn update_details_list_every_numeric_field() {
        let rows = update_rows();
        let t = update_details_table(&rows);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2 + 5, "{t}");
        assert!(lines[0].starts_with("| implementation | critics | updates/s | peak RSS MB |"));
        assert!(lines[0].contains("| sgemm_peak_gflops | fraction_of_peak | compile_s |"));
        assert!(
            !lines[0].contains("impl |") && !lines[0].contains("| jax "),
            "string fields are not columns"
        );
        assert_eq!(
            cells(lines[2]),
            ["egtqc", "2", "900.0", "40.2", "110.5", "0.412"]
        );
        assert_eq!(cells(lines[3]), ["sb3-contrib", "2", "300.0", "410.0"]);
        assert_eq!(cells(lines[4]), ["sbx", "2", "450.0", "800.0", "4.500"]);
        assert_eq!(cells(lines[5]), ["egtqc", "5", "400.0", "60.0", "100"]);
        assert_eq!(cells(lines[6]), ["sb3-contrib", "5", "0.0", "500.0"]);

        let md = update_markdown(&rows, &torch_sgemm(), false);
        assert!(md.starts_with("# Update throughput"));
        assert!(md.contains("sb3-contrib: sb3_contrib 2.9.2, torch 2.15.0."));
        assert!(md.contains("sbx: sbx 0.28.0, jax 0.10.2;"));
        assert!(md.contains("`torch.mm` (mkl)"));
        assert!(md.contains(&update_table(&rows, &torch_sgemm())));
        assert!(md.ends_with(&t));
    }

    #[test]
    fn update_json_has_both_peers() {
        let rows = update_rows();
        let torch = torch_sgemm();
        let text = object::pretty(&update_json(&rows, &torch, true));
        // The file's keys in the order written, the peers' fields in the order printed.
        let top = Object::parse(&text).unwrap();
        let keys: Vec<&str> = top.fields().iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, ["threads", "quick", "torch_sgemm", "rows"]);
        assert!(
            text.contains(
                "\"egtqc\": {\n        \"updates_per_s\": 900.0,\n        \"peak_rss_mb\""
            ),
            "{text}"
        );
        let j: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(j["quick"], true);
        assert_eq!(j["torch_sgemm"]["sgemm_peak_gflops_2t"], 150.04);
        let items = j["rows"].as_array().expect("rows");
        assert_eq!(items.len(), 2);
        assert_eq!(items[0]["ratio_updates_per_s_sb3"], 3.0);
        assert_eq!(items[0]["ratio_updates_per_s_sbx"], 2.0);
        assert_eq!(items[0]["ratio_peak_rss_mb_sbx"], 40.25 / 800.04);
        assert!(items[1]["ratio_updates_per_s_sb3"].is_null());
        assert!(items[1]["sbx"].is_null());
        assert_eq!(items[0]["egtqc"]["sgemm_peak_gflops"], 110.5);
    }

    #[test]
    fn sbx_runs_only_two_critics() {
        assert_eq!(SBX_CRITICS, [2]);
        assert!(UPDATE_CRITICS.iter().all(|c| [2, 5].contains(c)));
        assert!(SBX_NOTE.contains("two critics") && !SBX_NOTE.contains('\n'));
    }

    #[test]
    fn learning_rows_from_summaries() {
        let s0 = TrainSummary::parse(
            r#"{"algo": "eg-tqc", "seed": 0, "steps": 15000, "wall_s": 312.4,
                "final_eval_mean_return": -160.27, "best_eval_mean_return": -140.0}"#,
        )
        .unwrap();
        // No best evaluation: the trainer writes its NaN as null.
        let s1 = TrainSummary::parse(
            r#"{"algo": "tqc", "seed": 1, "steps": 15000, "wall_s": 300,
                "final_eval_mean_return": -900.5, "best_eval_mean_return": null}"#,
        )
        .unwrap();
        // A key renamed (or left out) is refused by name, not shown as n/a.
        let e = TrainSummary::parse(
            r#"{"wall_s": 300, "final_return": -900.5, "best_eval_mean_return": null}"#,
        )
        .unwrap_err();
        assert!(e.contains("missing field `final_eval_mean_return`"), "{e}");
        let rows = vec![
            LearningRow::from_summary("eg-tqc", 0, &s0),
            LearningRow::from_summary("tqc", 1, &s1),
        ];
        assert!(rows[0].solved());
        assert!(!rows[1].solved());
        assert_eq!(rows[1].best_return, None);
        let t = learning_table(&rows);
        assert!(t.contains("| eg-tqc | 0    | -160.3"));
        assert!(t.contains("| -140.0 "));
        assert!(t.contains("| tqc    | 1    | -900.5"));
        assert!(t.contains("| n/a "));
        let s = learning_summary(&rows);
        assert!(s.contains("- eg-tqc: mean final eval return -160.3 over 1 seeds; 1/1"));
        assert!(s.contains("- tqc: mean final eval return -900.5 over 1 seeds; 0/1"));
        let edge = LearningRow {
            final_return: Some(-250.0),
            ..rows[1].clone()
        };
        assert!(edge.solved());
    }

    #[test]
    fn learning_dirs() {
        let d = learning_run_dir(Path::new("target/bench"), "eg-tqc", 2);
        assert_eq!(d, Path::new("target/bench/learning/eg-tqc-s2"));
    }

    #[test]
    fn env_table_formatting() {
        let pairs = vec![
            EnvPair {
                task: "dmc:hopper-hop".into(),
                egtqc: Object::from_stdout(
                    r#"{"impl": "egtqc", "task": "dmc:hopper-hop", "steps": 20000, "steps_per_s": 30000.4, "resets": 20}"#,
                )
                .unwrap(),
                python: Object::from_stdout(
                    "warning: noise\n{\"impl\": \"dm_control\", \"steps_per_s\": 6000}",
                )
                .unwrap(),
            },
            EnvPair {
                task: "fetch:reach".into(),
                egtqc: Object::from_stdout(r#"{"steps_per_s": 5000}"#).unwrap(),
                python: Object::from_stdout(r#"{"impl": "gymnasium-robotics", "steps_per_s": 0}"#)
                    .unwrap(),
            },
        ];
        assert_eq!(pairs[0].ratio(), Some(30000.4 / 6000.0));
        assert_eq!(pairs[1].ratio(), None);
        let t = env_table(&pairs);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[0].starts_with("| task "));
        assert!(lines[0].contains("| egtqc steps/s | python steps/s | python impl "));
        assert!(lines[1].starts_with("|---"));
        let cells = |l: &str| -> Vec<String> {
            l.split('|')
                .map(|c| c.trim().to_string())
                .filter(|c| !c.is_empty())
                .collect()
        };
        assert_eq!(
            cells(lines[2]),
            ["dmc:hopper-hop", "30000", "6000", "dm_control", "5.00"]
        );
        assert_eq!(
            cells(lines[3]),
            ["fetch:reach", "5000", "0", "gymnasium-robotics", "n/a"]
        );
        let md = env_markdown(&pairs, "20000");
        assert!(md.starts_with("# Env-step throughput"));
        assert!(md.ends_with(&t));
        let text = object::pretty(&env_json(&pairs));
        let j: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(j[0]["task"], "dmc:hopper-hop");
        assert_eq!(j[0]["python"]["impl"], "dm_control");
        assert!(j[1]["ratio_steps_per_s"].is_null(), "{text}");
        // A Python peer that timed nothing reports null steps/s (not Infinity): n/a.
        let untimed = EnvPair {
            python: Object::parse(r#"{"impl": "dm_control", "steps_per_s": null}"#).unwrap(),
            ..pairs[0].clone()
        };
        assert_eq!(untimed.ratio(), None);
    }

    #[test]
    fn collect_table_shows_speed_ups() {
        let runs = ["1000", "1800", "2000"]
            .iter()
            .map(|r| Object::parse(&format!("{{\"steps_per_s\": {r}}}")).unwrap())
            .collect();
        let t = collect_table(&[CollectRow {
            task: "dmc:walker-walk".into(),
            runs,
        }]);
        let row: Vec<&str> = t
            .lines()
            .nth(2)
            .unwrap()
            .split('|')
            .map(str::trim)
            .collect();
        assert_eq!(
            row,
            [
                "",
                "dmc:walker-walk",
                "1000",
                "1800",
                "2000",
                "1.80",
                "2.00",
                ""
            ],
            "{t}"
        );
    }

    #[test]
    fn env_tasks_add_the_optional_one() {
        assert_eq!(env_tasks("pendulum\ndmc:hopper-hop\n"), ENV_TASKS);
        let with = env_tasks("dmc:walker-run\ndmc:humanoid-run\nfetch:reach\n");
        assert_eq!(with.len(), 5);
        assert_eq!(with[4], "dmc:humanoid-run");
    }
}
