//! `zoo/`: every committed policy loads and acts without its simulator, agrees with its run
//! file, evaluation and table row, and stays small; `egtqc demo --policy` refuses what is not
//! a checkpoint before it launches anything; `egtqc checkpoint export` (how the zoo's
//! checkpoints are written) keeps the model's bytes and drops the experience.

mod common;

use std::path::{Path, PathBuf};

use common::{egtqc, text};
use egtqc_core::checkpoint::{self, REPLAY_FILE};
use egtqc_core::inference::Inference;
use egtqc_core::rng::Rng;
use egtqc_core::run_config::RunConfig;
use serde_json::Value;

/// What the zoo may weigh in all (issue 15: small enough to commit). An entry of the shipped
/// 2×256 networks weighs ≈ 3.5 MB (actor, critics, target critics and the Adam state online
/// learning resumes from), one of the RL Zoo's 3×512 ones 11.2 MB without the Adam state; 32
/// MiB holds one per task of the design card (Fetch reach, push, pick-and-place; walker;
/// hopper) with room for such an entry.
const ZOO_BUDGET_BYTES: u64 = 32 * 1024 * 1024;

fn zoo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo")
}

/// The zoo's entries: folders with a `checkpoint/`.
fn entries() -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(zoo())
        .expect("zoo/ exists")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("checkpoint").is_dir())
        .collect();
    found.sort();
    found
}

fn name(entry: &Path) -> String {
    entry.file_name().unwrap().to_string_lossy().into_owned()
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The entries the zoo must have: one per studied task (a task added to the study adds its
/// entry here, with its row in zoo/README.md).
const REQUIRED: [&str; 7] = [
    "fetch-pick-and-place",
    "fetch-push",
    "fetch-reach",
    "hopper-hop",
    "hopper-stand",
    "walker-run",
    "walker-walk",
];

#[test]
fn every_zoo_policy_loads_and_acts_from_its_checkpoint_alone() {
    let entries = entries();
    let names: Vec<String> = entries.iter().map(|e| name(e)).collect();
    for required in REQUIRED {
        assert!(
            names.iter().any(|n| n == required),
            "one entry per studied task: {names:?} lacks {required}"
        );
    }
    for entry in &entries {
        let dir = entry.join("checkpoint");
        let ckpt = checkpoint::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        // Committed without experience; the node starts online learning from an empty buffer.
        assert!(!dir.join(REPLAY_FILE).exists(), "{}", dir.display());
        assert!(ckpt.replay.is_none() && ckpt.her.is_none());
        assert_eq!(ckpt.meta.replay_len, 0);
        // The interface is what lets it act without MuJoCo.
        let task = ckpt
            .task_interface()
            .expect("records its task interface")
            .clone();
        assert_eq!(task.name, ckpt.meta.config.train.task);
        let spec = task.spec();
        let learner = ckpt.learner;
        let mut inference = Inference::new(learner.actor(), learner.critic());
        let mut rng = Rng::seed_from_u64(0);
        let mut act = |input: &[f32]| {
            let mut unit = vec![0.0f32; task.act_dim()];
            inference.act(learner.actor(), input, true, &mut rng, &mut unit);
            unit
        };
        let zero = vec![0.0f32; task.policy_input_dim()];
        let ramp: Vec<f32> = (0..zero.len()).map(|i| 0.1 * i as f32 - 0.5).collect();
        let (a, b) = (act(&zero), act(&ramp));
        for u in a.iter().chain(&b) {
            assert!(
                u.is_finite() && (-1.0..=1.0).contains(u),
                "{}: {a:?}",
                name(entry)
            );
        }
        assert_ne!(a, b, "{}: the policy ignores its input", name(entry));
        let mut scaled = vec![0.0f64; spec.act_dim()];
        spec.scale_action(&a, &mut scaled);
        for ((x, lo), hi) in scaled.iter().zip(&spec.action_low).zip(&spec.action_high) {
            assert!(lo <= x && x <= hi, "{}: {scaled:?}", name(entry));
        }
        // Its value estimate is finite too (what bag eval's calibration reads).
        let atoms = inference.return_atoms(learner.critic(), &zero, &a, usize::MAX);
        assert!(atoms.iter().all(|z| z.is_finite()));
    }
}

#[test]
fn every_zoo_entry_has_its_run_file_evaluation_curve_and_table_row() {
    let readme = std::fs::read_to_string(zoo().join("README.md")).expect("zoo/README.md");
    for entry in entries() {
        let n = name(&entry);
        let meta = checkpoint::load_meta(&entry.join("checkpoint")).unwrap();
        // The run file is the configuration the policy was trained with.
        let run_toml = entry.join("run.toml");
        let text = std::fs::read_to_string(&run_toml).expect("run.toml");
        let config = RunConfig::parse(&text, &run_toml.display().to_string()).unwrap();
        assert_eq!(config, meta.config, "{n}: run.toml is not the checkpoint's");
        // The evaluation is of this checkpoint.
        let eval = json(&entry.join("eval.json"));
        assert_eq!(eval["task"], meta.config.train.task.as_str(), "{n}");
        assert_eq!(eval["updates"], meta.updates, "{n}");
        let (mean, std) = (
            eval["mean_return"].as_f64().unwrap(),
            eval["std_return"].as_f64().unwrap(),
        );
        // The table row says what eval.json says.
        let row = readme
            .lines()
            .find(|l| l.starts_with('|') && l.contains(&format!("({n}/)")))
            .unwrap_or_else(|| panic!("no row for {n} in zoo/README.md"));
        let score = format!("{mean:.2} ± {std:.2} ({})", eval["episodes"]);
        assert!(row.contains(&score), "{n}: {score} not in {row}");
        if let Some(rate) = eval["success_rate"].as_f64() {
            assert!(row.contains(&format!("| {rate:.2} |")), "{n}: {row}");
        }
        assert!(row.contains(&format!("zoo/{n}/run.toml")), "{n}: {row}");
        // The curve: a header and one row per evaluation of the run.
        let curve = std::fs::read_to_string(entry.join("curve.csv")).expect("curve.csv");
        let evals = std::fs::read_to_string(entry.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .filter(|l| l.contains(r#""kind":"eval""#))
            .count();
        assert!(curve.starts_with("step,eval_mean_return,"), "{n}");
        assert_eq!(curve.lines().count(), evals + 1, "{n}");
        assert!(entry.join("command.txt").is_file(), "{n}");
    }
    // And no row without its entry (`| [name](name/) |`).
    for line in readme.lines().filter(|l| l.starts_with("| [")) {
        let linked = line
            .split_once("](")
            .and_then(|(_, rest)| rest.split_once("/)"))
            .map(|(target, _)| target)
            .unwrap_or_else(|| panic!("a row without an entry link: {line}"));
        assert!(
            zoo().join(linked).join("checkpoint").is_dir(),
            "zoo/README.md has a row for {linked}, which zoo/ lacks"
        );
    }
}

/// `egtqc launch launch_configs/system.launch.yaml` with no arguments serves the zoo's
/// fetch:reach policy: the default checkpoint is a zoo entry of the default task.
#[test]
fn system_launch_file_defaults_to_the_zoo_policy_of_its_task() {
    let launch = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_configs/system.launch.yaml");
    let o = egtqc(&["launch", launch.to_str().unwrap(), "--dry-run"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    let policy = stdout
        .lines()
        .find(|l| l.starts_with("[egtqc_policy]"))
        .unwrap_or_else(|| panic!("no egtqc_policy line: {stdout}"));
    let words: Vec<&str> = policy.split_whitespace().collect();
    let at = |flag: &str| {
        let i = words.iter().position(|w| *w == flag).expect(flag);
        words[i + 1]
    };
    let checkpoint = Path::new(at("--checkpoint"));
    assert!(
        checkpoint.ends_with("zoo/fetch-reach/checkpoint"),
        "{policy}"
    );
    let meta = checkpoint::load_meta(checkpoint).expect("the default checkpoint loads");
    assert_eq!(at("--task"), meta.config.train.task, "{policy}");
}

/// Bytes of the files under `dir`, leaving out what `zoo/.gitignore` keeps out of git (the
/// online checkpoints, autosaves and write-ahead logs a launch next to a zoo checkpoint
/// writes).
fn committed_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| {
            let path = e.path();
            let ignored = path.file_name().is_some_and(|n| {
                let n = n.to_string_lossy();
                n.starts_with("checkpoint-online") || n.starts_with("checkpoint-autosave")
            });
            match (ignored, path.is_dir()) {
                (true, _) => 0,
                (false, true) => committed_bytes(&path),
                (false, false) => e.metadata().unwrap().len(),
            }
        })
        .sum()
}

#[test]
fn the_zoo_stays_small_enough_to_commit() {
    let bytes = committed_bytes(&zoo());
    assert!(bytes <= ZOO_BUDGET_BYTES, "zoo/ holds {bytes} bytes");
}

#[test]
fn demo_policy_refuses_a_folder_that_is_not_a_checkpoint() {
    let tmp = tempfile::Builder::new()
        .prefix("egtqc-zoo-")
        .tempdir()
        .unwrap();
    let junk = tmp.path().join("not-a-policy");
    std::fs::create_dir_all(&junk).unwrap();
    std::fs::write(junk.join("notes.txt"), "no checkpoint here").unwrap();
    let out = tmp.path().join("out");
    let demo = |policy: &Path, extra: &[&str]| {
        let mut args = vec![
            "demo",
            "--policy",
            policy.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = egtqc(&args);
        assert!(!o.status.success(), "accepted {}", policy.display());
        assert!(!out.exists(), "wrote outputs before refusing");
        text(&o.stderr)
    };
    let err = demo(&junk, &[]);
    assert!(
        err.contains("is not a checkpoint") && err.contains("meta.json"),
        "{err}"
    );
    assert!(
        err.contains("zoo/fetch-reach"),
        "names the zoo's entries: {err}"
    );
    let err = demo(&tmp.path().join("missing"), &[]);
    assert!(err.contains("no such folder"), "{err}");
    // A meta.json that is not a checkpoint's sidecar.
    std::fs::write(junk.join("meta.json"), "{}").unwrap();
    let err = demo(&junk, &[]);
    assert!(err.contains("loading the checkpoint"), "{err}");
    // A real policy, but another task than --task.
    let err = demo(&zoo().join("fetch-reach"), &["--task", "dmc:walker-walk"]);
    assert!(err.contains("trained on fetch:reach"), "{err}");
    // --policy replaces training.
    let err = demo(&zoo().join("fetch-reach"), &["--train-steps", "100"]);
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn export_keeps_the_model_bytes_and_drops_the_experience() {
    let tmp = tempfile::Builder::new()
        .prefix("egtqc-zoo-")
        .tempdir()
        .unwrap();
    let run = tmp.path().join("run");
    let o = egtqc(&[
        "train",
        "--steps",
        "300",
        "--seed",
        "3",
        "--threads",
        "1",
        "--no-progress",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let source = run.join("checkpoint");
    assert!(
        source.join(REPLAY_FILE).is_file(),
        "the run saved its buffer"
    );
    let out = tmp.path().join("policy").join("checkpoint");
    let o = egtqc(&[
        "checkpoint",
        "export",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("without experience"));
    let model = |d: &Path| std::fs::read(d.join(checkpoint::MODEL_FILE)).unwrap();
    assert_eq!(
        model(&out),
        model(&source),
        "model.safetensors keeps its bytes"
    );
    assert!(!out.join(REPLAY_FILE).exists());
    let (a, b) = (
        checkpoint::load(&source).unwrap(),
        checkpoint::load(&out).unwrap(),
    );
    assert!(b.replay.is_none() && b.her.is_none());
    assert_eq!(a.meta.updates, b.meta.updates);
    assert_eq!(a.meta.progress, b.meta.progress);
    assert_eq!(a.meta.task, b.meta.task);
    // Without the optimiser state too: the same networks, fresh optimisers, a smaller file,
    // and the same deterministic actions.
    let lean = tmp.path().join("lean").join("checkpoint");
    let o = egtqc(&[
        "checkpoint",
        "export",
        run.to_str().unwrap(),
        "--out",
        lean.to_str().unwrap(),
        "--without-optimizer",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("without experience or optimiser state"),
        "{}",
        text(&o.stdout)
    );
    let c = checkpoint::load(&lean).unwrap();
    assert!(!c.meta.optimizer && a.meta.optimizer);
    assert_eq!(
        c.learner.export_state().actor,
        a.learner.export_state().actor
    );
    assert!(model(&lean).len() < model(&source).len());
    let eval = |d: &Path| {
        let o = egtqc(&["eval", d.to_str().unwrap(), "--episodes", "2", "--json"]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["returns"].clone()
    };
    assert_eq!(eval(&lean), eval(&source));
    // Resuming needs the buffer the export dropped; the trainer says so.
    let resumed = tmp.path().join("resumed");
    std::fs::create_dir_all(&resumed).unwrap();
    std::fs::rename(
        tmp.path().join("policy/checkpoint"),
        resumed.join("checkpoint"),
    )
    .unwrap();
    std::fs::copy(run.join("metrics.jsonl"), resumed.join("metrics.jsonl")).unwrap();
    let o = egtqc(&[
        "train",
        "--steps",
        "400",
        "--seed",
        "3",
        "--threads",
        "1",
        "--no-progress",
        "--resume",
        "--out",
        resumed.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no replay buffer"),
        "{}",
        text(&o.stderr)
    );
}

/// `train --init --dynamics`: a fine-tuning run starts from the zoo's walker on a shifted
/// robot with the checkpoint's run file. Before its first update (the walker's run file waits
/// 10k steps) its policy is the checkpoint's, so its evaluation on the shifted robot is
/// exactly `egtqc eval --dynamics` of the checkpoint; the run file records both keys, and
/// `--init-replay` of a checkpoint saved without replay is refused with the reason.
#[test]
fn train_init_fine_tunes_a_zoo_policy_on_a_shifted_robot() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ft");
    let policy = zoo().join("walker-walk");
    let (policy, out_s) = (policy.to_str().unwrap(), out.to_str().unwrap());
    let o = egtqc(&[
        "train",
        "--init",
        policy,
        "--dynamics",
        "actuator_gain=0.6",
        "--steps",
        "200",
        "--out",
        out_s,
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["steps"], 200);
    assert_eq!(
        summary["updates"], 90_000,
        "no update before learning_starts"
    );
    let o = egtqc(&[
        "eval",
        policy,
        "--dynamics",
        "actuator_gain=0.6",
        "--episodes",
        "10",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let eval: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["final_eval_mean_return"], eval["mean_return"]);
    assert!(
        eval["mean_return"].as_f64().unwrap() < 700.0,
        "the shift costs return"
    );

    let meta = checkpoint::load_meta(&out.join("checkpoint")).unwrap();
    assert_eq!(meta.config.train.dynamics.to_string(), "actuator_gain=0.6");
    let init = meta.config.train.init.expect("the run file records init");
    assert!(init.checkpoint.ends_with("walker-walk/checkpoint") && !init.replay);

    let o = egtqc(&[
        "train",
        "--init",
        policy,
        "--init-replay",
        "--steps",
        "10",
        "--out",
        tmp.path().join("keep").to_str().unwrap(),
        "--no-progress",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no replay buffer"),
        "{}",
        text(&o.stderr)
    );
}
