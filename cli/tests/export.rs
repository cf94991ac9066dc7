//! `egtqc export onnx`: writes exactly the library's model from a run folder or its
//! checkpoint folder, with or without the critics, and refuses bad input with a message (no
//! panic, no file left behind). The graph's numbers are checked against onnxruntime in
//! `onnx/tests/onnxruntime.rs`.

mod common;

use std::path::{Path, PathBuf};

use common::{egtqc, text};
use egtqc_core::checkpoint;
use egtqc_onnx::ExportOptions;

fn walker() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/walker-walk")
}

fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("egtqc-export-{name}-"))
        .tempdir()
        .unwrap()
}

#[test]
fn writes_the_library_model_from_a_run_or_checkpoint_folder() {
    let tmp = scratch("zoo");
    let ckpt = checkpoint::load(&walker().join("checkpoint")).unwrap();
    for (source, critic) in [(walker(), false), (walker().join("checkpoint"), true)] {
        let out = tmp.path().join(format!("policy-{critic}.onnx"));
        let mut args = vec![
            "export",
            "onnx",
            source.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        if critic {
            args.push("--with-critic");
        }
        let run = egtqc(&args);
        assert!(run.status.success(), "{}", text(&run.stderr));
        let stdout = text(&run.stdout);
        assert!(
            stdout.contains("observation [N, 24] -> action [N, 6]"),
            "{stdout}"
        );
        assert_eq!(stdout.contains("return_atoms [N, 46]"), critic, "{stdout}");
        let want = egtqc_onnx::export(
            &ckpt,
            &ExportOptions {
                with_critic: critic,
                robot: None,
            },
        )
        .unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), want);
    }
    let left: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().flatten().collect();
    assert_eq!(left.len(), 2, "no temporary files left: {left:?}");
}

#[test]
fn bad_input_is_refused_with_a_message() {
    let tmp = scratch("bad");
    let out = tmp.path().join("policy.onnx");
    let missing = tmp.path().join("no-such-run");
    let cases = [
        (missing.clone(), out.clone(), "loading checkpoint"),
        (
            walker(),
            tmp.path().join("no-folder/policy.onnx"),
            "writing",
        ),
        (walker(), tmp.path().to_path_buf(), "is a folder"),
    ];
    for (source, target, want) in cases {
        let run = egtqc(&[
            "export",
            "onnx",
            source.to_str().unwrap(),
            "-o",
            target.to_str().unwrap(),
        ]);
        let stderr = text(&run.stderr);
        assert!(!run.status.success(), "{source:?} -> {target:?} succeeded");
        assert!(stderr.contains(want), "{want}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
}

/// With the robot file `egtqc robot-config` writes for the walker, the model names every
/// input term and the joint of each action component; a robot file that does not fit the
/// checkpoint is refused, naming the part.
#[test]
fn a_robot_file_names_the_terms_and_joints_in_the_metadata() {
    let tmp = scratch("robot");
    let robot = tmp.path().join("robot.yaml");
    let run = egtqc(&[
        "robot-config",
        "--checkpoint",
        walker().to_str().unwrap(),
        "-o",
        robot.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let out = tmp.path().join("policy.onnx");
    let export = |robot: &Path| {
        egtqc(&[
            "export",
            "onnx",
            walker().to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--robot-file",
            robot.to_str().unwrap(),
        ])
    };
    let run = export(&robot);
    assert!(run.status.success(), "{}", text(&run.stderr));
    // Metadata values are plain UTF-8 strings in the protobuf: the JSON appears verbatim.
    let bytes = std::fs::read(&out).unwrap();
    let has = |needle: &str| bytes.windows(needle.len()).any(|w| w == needle.as_bytes());
    assert!(has(egtqc_onnx::keys::JOINT_NAMES));
    assert!(has(
        r#"["right_hip","right_knee","right_ankle","left_hip","left_knee","left_ankle"]"#
    ));
    assert!(has(r#""name":"height""#), "the terms by name");
    assert!(has(r#""type":"joint_velocity""#));
    // One component fewer: the sizes no longer add up.
    let text_of = std::fs::read_to_string(&robot).unwrap();
    let short = tmp.path().join("short.yaml");
    let torso = "{type: tf_rotation, frame: torso, indices: [0, 2]}";
    assert!(text_of.contains(torso), "{text_of}");
    std::fs::write(
        &short,
        text_of.replace(torso, "{type: tf_rotation, frame: torso, indices: [0]}"),
    )
    .unwrap();
    let run = export(&short);
    let stderr = text(&run.stderr);
    assert!(
        !run.status.success() && stderr.contains("observation"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
