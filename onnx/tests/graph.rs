//! The exported model without a runtime: it decodes, says in its metadata what it expects
//! and produces, uses only opset-17 operators of ai.onnx, keeps the checkpoint's tensor names,
//! and checkpoints that cannot become a self-contained policy are refused by a typed error.

mod common;

use std::collections::BTreeMap;

use common::{far_normalizer, goal_task, plain_task, save};
use egtqc_core::checkpoint;
use egtqc_onnx::proto::ModelProto;
use egtqc_onnx::{build, export, keys, ExportError, ExportOptions, InputTerm, RobotInterface};
use prost::Message;

const WITH_CRITIC: ExportOptions = ExportOptions {
    with_critic: true,
    robot: None,
};

fn metadata(model: &ModelProto) -> BTreeMap<String, String> {
    model
        .metadata_props
        .iter()
        .map(|p| (p.key.clone().unwrap(), p.value.clone().unwrap()))
        .collect()
}

#[test]
fn bytes_decode_to_the_model_built() {
    let saved = save("decode", &goal_task(), Some(far_normalizer()));
    let ckpt = checkpoint::load(&saved.dir).unwrap();
    let bytes = export(&ckpt, &WITH_CRITIC).unwrap();
    let decoded = ModelProto::decode(bytes.as_slice()).unwrap();
    assert_eq!(decoded, build(&ckpt, &WITH_CRITIC).unwrap());
    assert_eq!(decoded.ir_version, Some(8));
    let opset = &decoded.opset_import[0];
    assert_eq!(
        (opset.domain.as_deref(), opset.version),
        (Some(""), Some(17))
    );
}

#[test]
fn metadata_describes_the_interface() {
    let saved = save("metadata", &goal_task(), Some(far_normalizer()));
    let ckpt = checkpoint::load(&saved.dir).unwrap();
    let m = metadata(&build(&ckpt, &WITH_CRITIC).unwrap());
    let want = [
        (keys::TASK, "test:goal"),
        (
            keys::OBSERVATION_TERMS,
            r#"[{"name":"observation","size":4},{"name":"desired_goal","size":3}]"#,
        ),
        (keys::OBSERVATION_DIM, "7"),
        (keys::ACTION_DIM, "2"),
        (keys::ACTION_LOW, "[-0.5,0.0]"),
        (keys::ACTION_HIGH, "[1.5,5.0]"),
        (keys::CONTROL_PERIOD_S, "0.04"),
        (keys::EGTQC_VERSION, env!("CARGO_PKG_VERSION")),
        (keys::MODEL_CHECKSUM, ckpt.meta.model_checksum.as_str()),
        (keys::NORMALIZATION_FOLDED, "true"),
        (keys::NORMALIZATION, r#"{"clip":5.0,"epsilon":1e-8}"#),
        (keys::OUTPUTS, r#"["action","return_atoms"]"#),
        (keys::RETURN_ATOMS_KEPT, "15"),
    ];
    for (key, value) in want {
        assert_eq!(m.get(key).map(String::as_str), Some(value), "{key}");
    }
    assert_eq!(m.len(), want.len(), "no other keys: {m:?}");
    // The interface has no joint names, so the key is left out rather than written empty.
    assert!(!m.contains_key(keys::JOINT_NAMES));

    let saved = save("metadata-plain", &plain_task(), None);
    let ckpt = checkpoint::load(&saved.dir).unwrap();
    let m = metadata(&build(&ckpt, &ExportOptions::default()).unwrap());
    assert_eq!(
        m[keys::OBSERVATION_TERMS],
        r#"[{"name":"observation","size":5}]"#
    );
    assert_eq!(m[keys::NORMALIZATION_FOLDED], "false");
    assert_eq!(m[keys::OUTPUTS], r#"["action"]"#);
    assert!(!m.contains_key(keys::NORMALIZATION));
    assert!(!m.contains_key(keys::RETURN_ATOMS_KEPT));
}

/// With a robot interface (from a robot file) the metadata name every input term and what
/// each action component drives; one that does not add up to the graph is refused.
#[test]
fn a_robot_interface_names_the_terms_and_the_joints() {
    let saved = save("metadata-robot", &plain_task(), None);
    let ckpt = checkpoint::load(&saved.dir).unwrap();
    let term = |name: &str, kind: &str, size: usize, reads: &[&str]| InputTerm {
        part: "observation",
        name: name.into(),
        kind: kind.into(),
        size,
        reads: reads.iter().map(|r| r.to_string()).collect(),
        scale: vec![1.0],
        offset: vec![0.0],
    };
    let mut robot = RobotInterface {
        terms: vec![
            term("angles", "joint_position", 2, &["hip", "knee"]),
            term("height", "tf_position", 3, &["torso", "world"]),
        ],
        action_names: vec!["hip".into(), "knee".into(), "ankle".into()],
    };
    let options = |robot: &RobotInterface| ExportOptions {
        with_critic: false,
        robot: Some(robot.clone()),
    };
    let m = metadata(&build(&ckpt, &options(&robot)).unwrap());
    assert_eq!(m[keys::JOINT_NAMES], r#"["hip","knee","ankle"]"#);
    let terms: serde_json::Value = serde_json::from_str(&m[keys::OBSERVATION_TERMS]).unwrap();
    assert_eq!(terms[0]["reads"], serde_json::json!(["hip", "knee"]));
    assert_eq!(terms[1]["type"], "tf_position");
    robot.terms.pop();
    assert_eq!(
        build(&ckpt, &options(&robot)).unwrap_err(),
        ExportError::RobotSizes {
            terms: 2,
            actions: 3,
            input: 5,
            graph_actions: 3
        }
    );
}

#[test]
fn graph_uses_opset_17_operators_and_the_checkpoint_tensor_names() {
    let saved = save("ops", &goal_task(), Some(far_normalizer()));
    let ckpt = checkpoint::load(&saved.dir).unwrap();
    let graph = build(&ckpt, &WITH_CRITIC).unwrap().graph.unwrap();
    let allowed = [
        "Sub", "Div", "Clip", "Gemm", "Relu", "Tanh", "Mul", "Add", "Concat", "TopK",
    ];
    for node in &graph.node {
        let op = node.op_type.as_deref().unwrap();
        assert!(allowed.contains(&op), "{op}");
        assert_eq!(node.domain.as_deref(), Some(""));
    }
    let names: Vec<&str> = graph
        .initializer
        .iter()
        .map(|t| t.name.as_deref().unwrap())
        .collect();
    for name in [
        "actor.l0.weight",
        "actor.l1.bias",
        "actor.mu.weight",
        "critic.2.l2.weight",
        "normalize.mean_hi",
        "normalize.mean_lo",
        "normalize.std",
    ] {
        assert!(names.contains(&name), "{name} in {names:?}");
    }
    // The log-std head does not enter the deterministic action.
    assert!(!names.iter().any(|n| n.contains("log_std")), "{names:?}");
    let io = |v: &[egtqc_onnx::proto::ValueInfoProto]| -> Vec<String> {
        v.iter().map(|v| v.name.clone().unwrap()).collect()
    };
    assert_eq!(io(&graph.input), ["observation"]);
    assert_eq!(io(&graph.output), ["action", "return_atoms"]);

    let plain = save("ops-plain", &plain_task(), None);
    let ckpt = checkpoint::load(&plain.dir).unwrap();
    let graph = build(&ckpt, &ExportOptions::default())
        .unwrap()
        .graph
        .unwrap();
    let ops: Vec<&str> = graph
        .node
        .iter()
        .map(|n| n.op_type.as_deref().unwrap())
        .collect();
    assert_eq!(
        ops,
        ["Gemm", "Relu", "Gemm", "Relu", "Gemm", "Tanh", "Mul", "Add"]
    );
}

#[test]
fn checkpoints_without_a_usable_interface_are_refused() {
    let saved = save("refused", &plain_task(), None);
    let mut ckpt = checkpoint::load(&saved.dir).unwrap();
    let task = ckpt.meta.task.take();
    let err = export(&ckpt, &ExportOptions::default()).unwrap_err();
    assert_eq!(err, ExportError::NoTaskInterface);
    assert!(
        err.to_string().contains("egtqc checkpoint upgrade"),
        "{err}"
    );

    let mut unbounded = task.clone().unwrap();
    unbounded.action_high[1] = f64::INFINITY;
    ckpt.meta.task = Some(unbounded);
    let err = export(&ckpt, &ExportOptions::default()).unwrap_err();
    assert!(
        matches!(err, ExportError::UnboundedAction { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("[0, inf]"), "{err}");

    let mut wrong = task.unwrap();
    wrong.obs_dim = 4;
    ckpt.meta.task = Some(wrong);
    let err = export(&ckpt, &ExportOptions::default()).unwrap_err();
    assert!(matches!(err, ExportError::Sizes { .. }), "{err}");
}
