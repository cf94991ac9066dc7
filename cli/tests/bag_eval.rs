//! `egtqc bag eval` and `egtqc train --from-bag` on synthetic pendulum recordings written with
//! the BagWriter: the numbers in the report are the ones that were recorded.

use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::Output;

use egtqc_bag::{BagWriter, QosSummary, WriterOptions};
use egtqc_core::env::time_feature::TimeFeature;
use egtqc_core::rng::Rng;
use egtqc_msgs::{Header, LearnerStatus, Observation, Time};
use egtqc_tasks as env;
use serde_json::Value;
use tempfile::TempDir;

mod common;
use common::egtqc;

const STEPS: u32 = 150;

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "egtqc failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn failure(o: &Output) -> String {
    assert!(!o.status.success(), "egtqc should have failed");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A path `name` (not created) in a temporary folder of its own; the folder is deleted when
/// this is dropped, also when the test fails. Derefs to the path.
struct Tmp {
    _root: TempDir,
    path: PathBuf,
}

impl Deref for Tmp {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for Tmp {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

fn tmp(name: &str) -> Tmp {
    let root = tempfile::Builder::new()
        .prefix("egtqc-bageval-")
        .tempdir()
        .unwrap();
    let path = root.path().join(name);
    Tmp { _root: root, path }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// One recorded pendulum episode: what the sim_bridge would publish.
struct Recorded {
    msgs: Vec<Observation>,
    rewards: Vec<f64>,
    actions: Vec<f64>,
}

/// Rolls the real pendulum for `STEPS` steps with `policy(obs) -> torque`; the last step is
/// marked truncated (the recording's time limit).
fn rollout(episode: u32, seed: u64, mut policy: impl FnMut(&[f64], u32) -> f64) -> Recorded {
    let mut task = env::make("pendulum").unwrap();
    let mut obs = task.reset(seed);
    let stamp = |t: u32| {
        Header::new(
            Time::from_nanos(u64::from(episode * 1000 + t) * 50_000_000),
            "sim",
        )
    };
    let mut msgs = vec![Observation {
        header: stamp(0),
        observation: obs.clone(),
        episode,
        step: 0,
        ..Observation::default()
    }];
    let (mut rewards, mut actions) = (Vec::new(), Vec::new());
    for t in 1..=STEPS {
        let a = policy(&obs, t);
        let r = task.step(&[a]).unwrap();
        rewards.push(r.reward);
        actions.push(a);
        msgs.push(Observation {
            header: stamp(t),
            observation: r.obs.clone(),
            applied_action: vec![a],
            reward: r.reward,
            terminated: r.terminated,
            truncated: t == STEPS,
            episode,
            step: t,
            ..Observation::default()
        });
        obs = r.obs;
    }
    Recorded {
        msgs,
        rewards,
        actions,
    }
}

fn status(i: u64) -> LearnerStatus {
    LearnerStatus {
        header: Header::new(Time::from_nanos(i * 500_000_000), "policy"),
        gamma_h: 0.99 - 0.001 * i as f64,
        alpha: 0.5 / (1.0 + i as f64),
        updates: 100 * i,
        policy_version: 1 + i / 2,
        learning: true,
        ..LearnerStatus::default()
    }
}

/// Writes one bag; observations and/or status on the nodes' topic names.
fn write_bag(dir: &Path, episodes: &[&Recorded], statuses: &[LearnerStatus]) {
    let mut w = BagWriter::create(dir, WriterOptions::default()).unwrap();
    if !episodes.is_empty() {
        let id = w
            .add_topic::<Observation>("/sim_bridge/observation", QosSummary::default())
            .unwrap();
        for e in episodes {
            for m in &e.msgs {
                w.write(id, m.header.stamp.as_nanos(), m).unwrap();
            }
        }
    }
    if !statuses.is_empty() {
        let id = w
            .add_topic::<LearnerStatus>("/egtqc_policy/status", QosSummary::default())
            .unwrap();
        for st in statuses {
            w.write(id, st.header.stamp.as_nanos(), st).unwrap();
        }
    }
    w.finish().unwrap();
}

fn swing(_: &[f64], t: u32) -> f64 {
    2.0 * (f64::from(t) * 0.3).sin()
}

/// `bag eval --policy run --json` over a fresh bag `name` of `episodes`: the bag, the report.
fn judged_by(run: &Path, name: &str, episodes: &[&Recorded]) -> (Tmp, Value) {
    let bag = tmp(name);
    write_bag(&bag, episodes, &[]);
    let report = json_of(&ok(&egtqc(&[
        "bag",
        "eval",
        s(&bag),
        "--policy",
        s(run),
        "--json",
    ])));
    (bag, report)
}

/// The mean over every step of `episodes` (their rewards) of the discounted return from it on.
fn mean_return_to_go(episodes: &[Vec<f64>], gamma: f64) -> f64 {
    let to_go = |rewards: &[f64]| -> f64 {
        rewards
            .iter()
            .enumerate()
            .map(|(k, r)| gamma.powi(k as i32) * r)
            .sum()
    };
    let steps: usize = episodes.iter().map(Vec::len).sum();
    let total: f64 = episodes
        .iter()
        .flat_map(|e| (0..e.len()).map(|t| to_go(&e[t..])))
        .sum();
    total / steps as f64
}

fn json_of(stdout: &str) -> Value {
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// (width, height) of an SVG's root element.
fn svg_size(path: &Path) -> (u32, u32) {
    let text = std::fs::read_to_string(path).unwrap();
    let attr = |name: &str| -> u32 {
        let start = text.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
        let end = start + text[start..].find('"').unwrap();
        text[start..end].parse().unwrap()
    };
    (attr("width"), attr("height"))
}

fn check_png(png: &Path, svg: &Path) {
    let bytes = std::fs::read(png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{}", png.display());
    let pix = tiny_skia::Pixmap::decode_png(&bytes).unwrap();
    assert_eq!((pix.width(), pix.height()), svg_size(svg));
    // Not blank: the curves and frames leave non-white pixels.
    let dark = pix
        .pixels()
        .iter()
        .filter(|p| p.red() < 128 || p.blue() < 128)
        .count();
    assert!(dark > 500, "{} has only {dark} dark pixels", png.display());
}

#[test]
fn eval_reports_the_recorded_numbers_markdown_and_pngs() {
    let dir = tmp("single");
    let (a, b) = (rollout(0, 1, swing), rollout(1, 2, |_, _| -1.5));
    let statuses: Vec<LearnerStatus> = (0..5).map(status).collect();
    write_bag(&dir, &[&a, &b], &statuses);

    let v = json_of(&ok(&egtqc(&[
        "bag",
        "eval",
        s(&dir),
        "--gamma",
        "0.9",
        "--json",
    ])));
    assert_eq!(v["summary"]["episodes"], 2);
    assert_eq!(v["summary"]["complete_episodes"], 2);
    assert_eq!(v["summary"]["transitions"], 2 * STEPS);
    assert_eq!(v["summary"]["status_messages"], 5);
    for (row, rec) in v["episodes"].as_array().unwrap().iter().zip([&a, &b]) {
        let sum: f64 = rec.rewards.iter().sum();
        let disc: f64 = rec
            .rewards
            .iter()
            .enumerate()
            .map(|(k, r)| 0.9f64.powi(k as i32) * r)
            .sum();
        assert!(close(row["return"].as_f64().unwrap(), sum, 1e-9), "{row}");
        assert!(close(
            row["discounted_return"].as_f64().unwrap(),
            disc,
            1e-9
        ));
        assert_eq!(row["length"], STEPS);
        assert_eq!(row["end"], "truncated");
        assert!(row["success"].is_null(), "pendulum has no success");
    }
    let all: Vec<f64> = a.actions.iter().chain(&b.actions).copied().collect();
    let n = all.len() as f64;
    let mean = all.iter().sum::<f64>() / n;
    let std = (all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let act = &v["actions"][0];
    assert_eq!(act["count"], 2 * STEPS);
    assert!(close(act["mean"].as_f64().unwrap(), mean, 1e-9));
    assert!(close(act["std"].as_f64().unwrap(), std, 1e-9));
    // (JSON text round trips floats to within an ulp.)
    assert!(close(
        act["min"].as_f64().unwrap(),
        all.iter().copied().fold(f64::INFINITY, f64::min),
        1e-14
    ));
    assert!(close(
        act["max"].as_f64().unwrap(),
        all.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        1e-14
    ));
    assert!(close(
        v["status_summary"]["gamma_last"].as_f64().unwrap(),
        0.986,
        1e-12
    ));
    assert_eq!(v["status_summary"]["updates_last"], 400);
    assert!(v["policy"].is_null());

    // Default output folder: BAG/report.
    let out = dir.join("report");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    // Episode, start in the session (s), learner updates and policy version at that time
    // (the status logged at or before the episode's first observation).
    assert!(
        md.contains(&format!("| 0 | 0.00 | 0 | 1 | {STEPS} |")),
        "{md}"
    );
    assert!(
        md.contains(&format!("| 1 | 50.00 | 400 | 3 | {STEPS} |")),
        "{md}"
    );
    assert!(md.contains("## Applied actions") && md.contains("| transitions | 300 |"));
    for stem in ["returns", "learner"] {
        check_png(
            &out.join(format!("{stem}.png")),
            &out.join(format!("{stem}.svg")),
        );
    }

    // The same session split per node (REC/sim_bridge, REC/egtqc_policy) reads as one.
    let rec = tmp("union");
    write_bag(&rec.join("sim_bridge"), &[&a, &b], &[]);
    write_bag(&rec.join("egtqc_policy"), &[], &statuses);
    let out2 = rec.join("elsewhere");
    let u = json_of(&ok(&egtqc(&[
        "bag",
        "eval",
        s(&rec),
        "--gamma",
        "0.9",
        "--json",
        "--out",
        s(&out2),
    ])));
    assert_eq!(u["bags"].as_array().unwrap().len(), 2);
    assert_eq!(u["episodes"], v["episodes"]);
    assert_eq!(u["status_summary"], v["status_summary"]);
    assert!(out2.join("report.md").is_file());
    // A second recorder that also caught the observations does not double them.
    write_bag(&rec.join("recorder_all"), &[&a, &b], &statuses);
    let d = json_of(&ok(&egtqc(&[
        "bag",
        "eval",
        s(&rec),
        "--gamma",
        "0.9",
        "--json",
        "--out",
        s(&out2),
    ])));
    assert_eq!(d["bags"].as_array().unwrap().len(), 3);
    assert_eq!(d["episodes"], v["episodes"]);
    assert_eq!(d["summary"]["status_messages"], 5);
    // The report folder written inside REC is not taken for a bag on the next run.
    ok(&egtqc(&["bag", "eval", s(&rec)]));
    ok(&egtqc(&["bag", "eval", s(&rec)]));
}

/// A short pendulum run, for the tests that need a checkpoint.
fn trained_run() -> Tmp {
    train_into("run", &["--steps", "300", "--seed", "5", "--threads", "1"])
}

/// `egtqc train ARGS` into a new run folder `name`.
fn train_into(name: &str, args: &[&str]) -> Tmp {
    let run = tmp(name);
    let mut all = vec!["train"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", s(&run), "--no-progress"]);
    ok(&egtqc(&all));
    run
}

/// The deterministic torque of `learner` for the policy input `input` (f64, as recorded).
fn torque(learner: &mut egtqc_core::tqc::Learner, input: &[f64]) -> f64 {
    let o: Vec<f32> = input.iter().map(|&x| x as f32).collect();
    let mut u = [0.0f32];
    // A deterministic action draws nothing.
    learner.act(&o, true, &mut Rng::seed_from_u64(0), &mut u);
    let mut a = [0.0];
    env::make("pendulum")
        .unwrap()
        .spec()
        .scale_action(&u, &mut a);
    a[0]
}

#[test]
fn policy_divergence_and_value_calibration() {
    let run = trained_run();
    let ckpt = egtqc_core::checkpoint::load(&run.join("checkpoint")).unwrap();
    let mut learner = ckpt.learner;
    // Recorded with the checkpoint's own deterministic policy: no divergence.
    let mut own = |e, seed| rollout(e, seed, |obs, _| torque(&mut learner, obs));
    let (a, b) = (own(0, 11), own(1, 12));
    let (bag, v) = judged_by(&run, "own-policy", &[&a, &b]);
    let p = &v["policy"];
    assert!(
        p.get("policy_steps").is_none(),
        "one sample per recorded step: {p}"
    );
    assert_eq!(p["divergence"]["samples"], 2 * STEPS);
    assert!(p["divergence"]["overall"].as_f64().unwrap() < 1e-5, "{p}");
    let c = &p["calibration"];
    assert_eq!(c["samples"], 2 * STEPS);
    let gamma = p["gamma_h"].as_f64().unwrap();
    assert_eq!(c["gamma"].as_f64().unwrap(), gamma);
    assert_eq!(
        v["gamma"].as_f64().unwrap(),
        gamma,
        "γ defaults to the checkpoint's γ_H"
    );
    let mean_actual = mean_return_to_go(&[a.rewards.clone(), b.rewards.clone()], gamma);
    assert!(close(c["mean_actual"].as_f64().unwrap(), mean_actual, 1e-9));
    let corr = c["correlation"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&corr), "{c}");
    assert!(c["mean_predicted"].as_f64().unwrap().is_finite());
    let out = bag.join("report");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Policy divergence") && md.contains("## Value calibration"));
    check_png(&out.join("value.png"), &out.join("value.svg"));

    // A constant torque differs from the policy by a known amount per step.
    let c = rollout(0, 11, |_, _| 2.0);
    let (_, v2) = judged_by(&run, "constant", &[&c]);
    let div = v2["policy"]["divergence"]["overall"].as_f64().unwrap();
    let mut expected = 0.0;
    for m in &c.msgs[..c.msgs.len() - 1] {
        expected += (torque(&mut learner, &m.observation) - 2.0).abs() / f64::from(STEPS);
    }
    assert!(close(div, expected, 1e-6), "{div} vs {expected}");
}

/// A checkpoint trained with the time feature and action repeat 2, on a recording of the
/// plain pendulum (the robot's steps, as sim_bridge publishes them) that its own policy
/// drove the way the policy node serves it: a decision every second step on the observation
/// with the time left appended, the action held in between. `bag eval --policy` judges it on
/// those decisions (no divergence, one sample per two recorded steps, returns of the summed
/// pairs) and `train --from-bag` with the same run file learns one transition per pair.
#[test]
fn time_feature_and_action_repeat_checkpoints_are_judged_on_their_policy_steps() {
    let file = tmp("wrapped.toml");
    std::fs::write(
        &*file,
        "[train]\ntask = \"pendulum\"\nsteps = 300\nseed = 5\nlearning_starts = 100\n\
         threads = 1\ntime_feature = true\naction_repeat = 2\n",
    )
    .unwrap();
    let run = train_into("wrapped-run", &["--config", s(&file)]);
    let ckpt = egtqc_core::checkpoint::load(&run.join("checkpoint")).unwrap();
    let policy_steps = ckpt.task_interface().unwrap().max_episode_steps;
    assert_eq!(policy_steps, 100, "pendulum's 200 steps in pairs");
    let mut learner = ckpt.learner;
    let mut own = |e, seed| {
        let mut held = 0.0;
        rollout(e, seed, |obs, t| {
            // The command for robot step t follows the observation of step t − 1.
            let before = t - 1;
            if before % 2 == 0 {
                let p = (before / 2) as usize;
                let input = [obs, &[TimeFeature::feature(p, policy_steps)]].concat();
                held = torque(&mut learner, &input);
            }
            held
        })
    };
    let (a, b) = (own(0, 11), own(1, 12));
    let (bag, v) = judged_by(&run, "wrapped-policy", &[&a, &b]);
    let pairs = STEPS / 2;
    // The episodes are the robot's: every recorded step.
    assert_eq!(v["episodes"][0]["length"], STEPS, "{}", v["episodes"][0]);
    let p = &v["policy"];
    let said = p["policy_steps"].as_str().unwrap();
    assert!(
        said.contains("one per 2 recorded steps") && said.contains("time left"),
        "{said}"
    );
    let md = std::fs::read_to_string(bag.join("report").join("report.md")).unwrap();
    assert!(
        md.contains(&format!("A transition here is {said}.")),
        "{md}"
    );
    assert_eq!(p["divergence"]["samples"], 2 * pairs, "{p}");
    assert!(p["divergence"]["overall"].as_f64().unwrap() < 1e-5, "{p}");
    let gamma = p["gamma_h"].as_f64().unwrap();
    let in_pairs = |e: &Recorded| e.rewards.chunks(2).map(|c| c.iter().sum()).collect();
    let mean_actual = mean_return_to_go(&[in_pairs(&a), in_pairs(&b)], gamma);
    let c = &p["calibration"];
    assert!(
        close(c["mean_actual"].as_f64().unwrap(), mean_actual, 1e-9),
        "{c}"
    );

    let out_dir = tmp("wrapped-from-bag");
    let out = ok(&egtqc(&[
        "train",
        "--config",
        s(&file),
        "--steps",
        "20",
        "--from-bag",
        s(&bag),
        "--offline",
        "--out",
        s(&out_dir),
        "--no-progress",
    ]));
    assert!(
        out.contains(&format!("loaded {} recorded transitions", 2 * pairs)),
        "{out}"
    );
    // A recording at the policy's size is not the robot's: refused, naming the field.
    let mut long = own(2, 13);
    for m in &mut long.msgs {
        m.observation.push(1.0);
    }
    let long_bag = tmp("wrapped-long");
    write_bag(&long_bag, &[&long], &[]);
    let err = failure(&egtqc(&["bag", "eval", s(&long_bag), "--policy", s(&run)]));
    assert!(err.contains("observation has 4 values"), "{err}");
}

#[test]
fn train_from_bag_loads_the_transitions_then_trains() {
    let (a, b) = (
        rollout(0, 3, swing),
        rollout(1, 4, |_, t| if t % 20 < 10 { 2.0 } else { -2.0 }),
    );
    let rec = tmp("from-bag");
    write_bag(&rec.join("sim_bridge"), &[&a, &b], &[]);
    write_bag(&rec.join("egtqc_policy"), &[], &[status(0)]);
    let run = tmp("from-bag-run");
    let out = ok(&egtqc(&[
        "train",
        "--from-bag",
        s(&rec),
        "--steps",
        "120",
        "--threads",
        "1",
        "--out",
        s(&run),
        "--no-progress",
    ]));
    assert!(
        out.contains(&format!("loaded {} recorded transitions", 2 * STEPS)),
        "{out}"
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["prefilled"], 2 * STEPS);
    assert_eq!(summary["steps"], 120);
    // 300 recorded transitions fill a batch of 256: updates from the first step (the
    // configured learning_starts of 100 would leave 20).
    assert_eq!(summary["updates"], 120);

    let off = tmp("offline-run");
    let out = ok(&egtqc(&[
        "train",
        "--from-bag",
        s(&rec),
        "--offline",
        "--steps",
        "40",
        "--threads",
        "1",
        "--out",
        s(&off),
        "--no-progress",
    ]));
    assert!(out.contains("(offline)"), "{out}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(off.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["updates"], 40);
    assert!(summary["final_eval_mean_return"]
        .as_f64()
        .unwrap()
        .is_finite());
    // Offline: nothing but the recording in the buffer.
    let meta: Value = serde_json::from_str(
        &std::fs::read_to_string(off.join("checkpoint").join("meta.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(meta["replay_len"], 2 * STEPS);

    // The run's learning curves render to PNG too, at the SVG's size.
    let fig = run.join("curves.png");
    ok(&egtqc(&["plot", s(&run), "--out", s(&fig)]));
    let svg = run.join("curves.svg");
    ok(&egtqc(&["plot", s(&run), "--out", s(&svg)]));
    check_png(&fig, &svg);
    assert_eq!(svg_size(&svg).0, 1060);
}

#[test]
fn malformed_sessions_give_clear_errors() {
    // No Observation topic.
    let only_status = tmp("only-status");
    write_bag(&only_status, &[], &[status(0), status(1)]);
    let err = failure(&egtqc(&["bag", "eval", s(&only_status)]));
    assert!(
        err.contains("no `egtqc_msgs/msg/Observation` topic")
            && err.contains("/egtqc_policy/status"),
        "{err}"
    );
    let err = failure(&egtqc(&[
        "train",
        "--from-bag",
        s(&only_status),
        "--steps",
        "10",
        "--out",
        s(&tmp("x")),
        "--no-progress",
    ]));
    assert!(err.contains("Observation"), "{err}");

    // Observations of the wrong size for the task.
    let mut wrong = rollout(0, 1, swing);
    wrong.msgs[7].observation.push(0.0);
    let bad = tmp("wrong-size");
    write_bag(&bad, &[&wrong], &[]);
    let expected = "episode 0 step 7: observation has 4 values, the task `pendulum` expects 3";
    let err = failure(&egtqc(&["bag", "eval", s(&bad), "--task", "pendulum"]));
    assert!(err.contains(expected), "{err}");
    let err = failure(&egtqc(&[
        "train",
        "--from-bag",
        s(&bad),
        "--steps",
        "10",
        "--out",
        s(&tmp("y")),
        "--no-progress",
    ]));
    assert!(err.contains(expected), "{err}");

    // Not a bag at all.
    let empty = tmp("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = failure(&egtqc(&["bag", "eval", s(&empty)]));
    assert!(err.contains("is neither a bag"), "{err}");
}

/// Fetch reach rollouts with random actions, recorded with their goals.
fn fetch_rollout(episode: u32, seed: u64) -> (Vec<Observation>, bool) {
    let mut task = env::make("fetch:reach").unwrap();
    let spec = task.spec().clone();
    let mut rng = Rng::seed_from_u64(seed);
    let obs = task.reset(seed);
    let goals = |t: &dyn egtqc_core::env::Env| {
        let g = t.as_goal_env().unwrap();
        (g.achieved_goal().to_vec(), g.desired_goal().to_vec())
    };
    let (achieved, desired) = goals(task.as_ref());
    let mut msgs = vec![Observation {
        header: Header::new(Time::from_nanos(u64::from(episode * 100)), "sim"),
        observation: obs,
        achieved_goal: achieved,
        desired_goal: desired,
        episode,
        ..Observation::default()
    }];
    for t in 1.. {
        let unit: Vec<f32> = (0..spec.act_dim())
            .map(|_| rng.uniform_range(-1.0, 1.0) as f32)
            .collect();
        let mut a = vec![0.0; spec.act_dim()];
        spec.scale_action(&unit, &mut a);
        let r = task.step(&a).unwrap();
        let (achieved, desired) = goals(task.as_ref());
        msgs.push(Observation {
            header: Header::new(Time::from_nanos(u64::from(episode * 100 + t)), "sim"),
            observation: r.obs,
            achieved_goal: achieved,
            desired_goal: desired,
            applied_action: a,
            reward: r.reward,
            terminated: r.terminated,
            truncated: r.truncated,
            episode,
            step: t,
        });
        if r.terminated || r.truncated {
            break;
        }
    }
    let last = msgs.last().unwrap();
    let success = task
        .as_goal_env()
        .unwrap()
        .is_success(&last.achieved_goal, &last.desired_goal);
    (msgs, success)
}

#[test]
fn goal_task_success_and_her_prefill() {
    let (a, sa) = fetch_rollout(0, 1);
    let (mut b, _) = fetch_rollout(1, 2);
    // Episode 1 ends on its goal, so both outcomes occur.
    let last = b.last_mut().unwrap();
    last.achieved_goal = last.desired_goal.clone();
    last.reward = 0.0;
    let sb = true;
    let n = a.len() + b.len() - 2;
    let bag = tmp("fetch");
    let rec = |msgs: Vec<Observation>| Recorded {
        msgs,
        rewards: Vec::new(),
        actions: Vec::new(),
    };
    write_bag(&bag, &[&rec(a.clone()), &rec(b.clone())], &[]);
    let v = json_of(&ok(&egtqc(&[
        "bag",
        "eval",
        s(&bag),
        "--task",
        "fetch:reach",
        "--json",
    ])));
    assert_eq!(v["episodes"][0]["success"], sa);
    assert_eq!(v["episodes"][1]["success"], sb);
    assert!(v["success_rule"].as_str().unwrap().contains("is_success"));
    // Without the task: Fetch's 0 reward at the last step.
    let v = json_of(&ok(&egtqc(&["bag", "eval", s(&bag), "--json"])));
    assert_eq!(v["summary"]["complete_episodes"], 2);
    for (row, msgs) in v["episodes"].as_array().unwrap().iter().zip([&a, &b]) {
        assert_eq!(row["success"], msgs.last().unwrap().reward == 0.0);
    }
    assert!(v["success_rule"].as_str().unwrap().contains("reward == 0"));

    // HER storage from the recording, offline.
    let run = tmp("fetch-run");
    let out = ok(&egtqc(&[
        "train",
        "--task",
        "fetch:reach",
        "--from-bag",
        s(&bag),
        "--offline",
        "--steps",
        "20",
        "--threads",
        "1",
        "--out",
        s(&run),
        "--no-progress",
    ]));
    assert!(
        out.contains(&format!("loaded {n} recorded transitions")),
        "{out}"
    );
    // Pendulum-sized observations are refused for Fetch.
    let pend = tmp("fetch-wrong");
    write_bag(&pend, &[&rollout(0, 1, swing)], &[]);
    let err = failure(&egtqc(&[
        "train",
        "--task",
        "fetch:reach",
        "--from-bag",
        s(&pend),
        "--steps",
        "5",
        "--out",
        s(&run),
        "--no-progress",
    ]));
    assert!(
        err.contains("observation has 3 values, the task `fetch:reach` expects"),
        "{err}"
    );
}
