//! The exported model without a runtime: it decodes, says in its metadata what it expects
//! and produces, uses only opset-17 operators of ai.onnx, keeps the checkpoint's tensor names,
//! and checkpoints that cannot become a self-contained policy are refused by a typed error.

mod common;

use std::collections::BTreeMap;

use common::{far_normalizer, goal_task, plain_task, save};
use egtqc_core::checkpoint;
use egtqc_onnx::proto::ModelProto;
use egtqc_onnx::{build, export, keys, ExportError, ExportOptions};
use prost::Message;

const WITH_CRITIC: ExportOptions = ExportOptions { with_critic: true };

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
