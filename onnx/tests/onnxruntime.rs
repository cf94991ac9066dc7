//! Exported policies run in onnxruntime as egtqc runs them: onnx's checker accepts each graph,
//! and on 10 000 observations (within plausible ranges, a third of them beyond the
//! normalization's clip where it applies) onnxruntime's actions, and with `--with-critic` its
//! truncated return atoms, are within 10⁻⁵ of egtqc's (`Learner::act`, which normalizes, then
//! the task's scaling; `Inference::return_atoms`). The peer is `tools/onnx_check/check.py` in
//! the `.cache/venvs/onnx` venv that `cargo xtask provision` creates.

mod common;

use common::{check, far_normalizer, goal_task, inputs, plain_task, ranges_of, save, ROWS};
use egtqc_core::checkpoint::{self, Checkpoint};
use egtqc_onnx::{export, ExportOptions};
use serde_json::Value;

const TOLERANCE: f64 = 1e-5;

/// Exports `ckpt`, checks it on `rows` and returns check.py's report after asserting that it
/// passed: actions within [`TOLERANCE`] absolutely, atoms within it of max(1, |atom|) (see
/// check.py's docs) and, where `atoms_absolute`, absolutely too.
fn exported_and_checked(
    name: &str,
    ckpt: &mut Checkpoint,
    rows: &[f32],
    critic: bool,
    atoms_absolute: bool,
) -> Value {
    let tmp = tempfile::Builder::new()
        .prefix(&format!("egtqc-onnx-check-{name}-"))
        .tempdir()
        .unwrap();
    let options = ExportOptions {
        with_critic: critic,
        robot: None,
    };
    let bytes = export(ckpt, &options).expect("exported");
    let model = tmp.path().join("policy.onnx");
    std::fs::write(&model, bytes).unwrap();
    let report = check(&model, &tmp.path().join("data"), ckpt, rows, critic);
    eprintln!("{name}: {report}");
    assert_eq!(report["pass"], true, "{name}: {report}");
    assert_eq!(report["checker"], "ok", "{name}: {report}");
    assert_eq!(report["rows"], ROWS as u64);
    let diffs = &report["max_abs_diff"];
    let action = diffs["action"].as_f64().expect("action compared");
    assert!(action <= TOLERANCE, "{name}: action differs by {action}");
    if critic {
        let atoms = diffs["return_atoms"].as_f64().expect("atoms compared");
        let scaled = report["max_scaled_diff"]["return_atoms"].as_f64().unwrap();
        assert!(
            scaled <= TOLERANCE,
            "{name}: atoms differ by {scaled} of max(1, |atom|)"
        );
        if atoms_absolute {
            assert!(atoms <= TOLERANCE, "{name}: atoms differ by {atoms}");
        }
        let kept = ckpt.learner.config().kept_atoms();
        assert_eq!(
            report["outputs"]["return_atoms"],
            serde_json::json!(["N", kept])
        );
    } else {
        assert!(diffs.get("return_atoms").is_none(), "{report}");
    }
    let d = ckpt.learner.obs_dim();
    assert_eq!(report["inputs"]["observation"], serde_json::json!(["N", d]));
    let a = ckpt.learner.act_dim();
    assert_eq!(report["outputs"]["action"], serde_json::json!(["N", a]));
    assert_eq!(
        report["opset"],
        serde_json::json!([{"domain": "", "version": 17}])
    );
    report
}

/// What onnx read back as metadata (so the field numbers are right, not only our decoder).
fn metadata(report: &Value, key: &str) -> String {
    report["metadata"][key]
        .as_str()
        .unwrap_or_else(|| panic!("no {key} in {report}"))
        .to_string()
}

fn plain_inputs() -> Vec<f32> {
    let ranges = [
        (-3.0, 3.0),
        (-0.3, 0.3),
        (-10.0, 10.0),
        (0.0, 5.0),
        (-1.0, 1.0),
    ];
    inputs(&ranges, ROWS, 1)
}

#[test]
fn plain_task_policy_matches_onnxruntime() {
    let saved = save("plain", &plain_task(), None);
    let mut ckpt = checkpoint::load(&saved.dir).unwrap();
    let report = exported_and_checked("plain", &mut ckpt, &plain_inputs(), false, true);
    assert_eq!(metadata(&report, "task"), "test:plain");
    assert_eq!(metadata(&report, "normalization_folded"), "false");
    assert_eq!(metadata(&report, "action_low"), "[-2.0,0.0,-0.5]");
    assert_eq!(metadata(&report, "outputs"), r#"["action"]"#);
    assert_eq!(
        metadata(&report, "model_checksum"),
        ckpt.meta.model_checksum
    );
}

#[test]
fn plain_task_policy_and_critics_match_onnxruntime() {
    let saved = save("plain-critic", &plain_task(), None);
    let mut ckpt = checkpoint::load(&saved.dir).unwrap();
    let report = exported_and_checked("plain-critic", &mut ckpt, &plain_inputs(), true, true);
    assert_eq!(metadata(&report, "return_atoms_kept"), "15");
}

fn goal_inputs() -> Vec<f32> {
    inputs(&ranges_of(&far_normalizer()), ROWS, 2)
}

#[test]
fn normalized_goal_task_policy_matches_onnxruntime() {
    let saved = save("goal", &goal_task(), Some(far_normalizer()));
    let mut ckpt = checkpoint::load(&saved.dir).unwrap();
    assert!(ckpt.learner.normalizer().is_some());
    let report = exported_and_checked("goal", &mut ckpt, &goal_inputs(), false, true);
    assert_eq!(metadata(&report, "normalization_folded"), "true");
    assert_eq!(
        metadata(&report, "observation_terms"),
        r#"[{"name":"observation","size":4},{"name":"desired_goal","size":3}]"#
    );
    assert_eq!(metadata(&report, "observation_dim"), "7");
    assert_eq!(metadata(&report, "control_period_s"), "0.04");
}

#[test]
fn normalized_goal_task_policy_and_critics_match_onnxruntime() {
    let saved = save("goal-critic", &goal_task(), Some(far_normalizer()));
    let mut ckpt = checkpoint::load(&saved.dir).unwrap();
    let report = exported_and_checked("goal-critic", &mut ckpt, &goal_inputs(), true, true);
    assert_eq!(metadata(&report, "outputs"), r#"["action","return_atoms"]"#);
}

/// The committed walker-walk policy (256 × 256 networks, a trained critic whose atoms reach
/// tens) exports and runs alike, with and without its critics. Observations: walker's 14
/// orientation values (cos/sin) in [−1, 1], the torso height in [0, 1.5], 9 velocities in
/// ±10. Its atoms (up to ~70) are compared relative to their size: float32 itself is off by
/// ~1e-5 there (egtqc's own atoms differ from a float64 evaluation of the same weights by up
/// to 1.3e-5, onnxruntime's by more), so two float32 implementations cannot agree to 1e-5
/// absolutely.
#[test]
fn zoo_walker_walk_matches_onnxruntime() {
    let dir = common::root().join("zoo/walker-walk/checkpoint");
    let mut ckpt = checkpoint::load(&dir).unwrap();
    let mut ranges = vec![(-1.0, 1.0); 14];
    ranges.push((0.0, 1.5));
    ranges.extend([(-10.0, 10.0); 9]);
    let rows = inputs(&ranges, ROWS, 3);
    for critic in [false, true] {
        let name = if critic { "zoo-critic" } else { "zoo" };
        let report = exported_and_checked(name, &mut ckpt, &rows, critic, false);
        assert_eq!(metadata(&report, "task"), "dmc:walker-walk");
        assert_eq!(metadata(&report, "model_checksum"), "cff421cad8a9d01b");
    }
}
