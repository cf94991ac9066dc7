//! `egtqc demo --policy zoo/fetch-reach`: a committed policy, served without training. The
//! zoo's checkpoints carry no replay buffer, so the node must say that it learns online from
//! an empty one, learn anyway, and save what it learned next to the demo's copy of the
//! policy, never inside `zoo/`.

use std::path::Path;
use std::process::Command;

use egtqc_core::checkpoint;
use egtqc_tests::nodes::{binary, scratch};
use egtqc_tests::test_domain_id;

#[test]
fn demo_serves_a_zoo_policy_without_training_and_learns_online_from_an_empty_buffer() {
    let zoo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/fetch-reach");
    let zoo_entries = || {
        let mut names: Vec<_> = std::fs::read_dir(&zoo)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        names.sort();
        names
    };
    let before = zoo_entries();
    let tmp = scratch("zoo-demo");
    let out = tmp.path().join("demo");
    let run = Command::new(binary("egtqc"))
        .arg("demo")
        .arg("--policy")
        .arg(&zoo)
        // 25 s at fetch's 25 Hz: 12 episodes, enough to fill a batch of 256 and update.
        .args(["--online-seconds", "25", "--out"])
        .arg(&out)
        .env("ROS_DOMAIN_ID", test_domain_id(61).to_string())
        .output()
        .expect("run egtqc demo");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let both = format!("stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(run.status.success(), "demo failed\n{both}");
    // No training: the first own phase is the policy's.
    assert!(
        stderr.contains("=== demo 1/3 policy: using the trained policy"),
        "{both}"
    );
    assert!(!stderr.contains(" train: "), "{both}");
    assert!(!out.join("train").exists(), "nothing trained");
    // The node was told, and said, that the buffer starts empty.
    let all = format!("{stdout}{stderr}");
    assert!(all.contains("holds no saved experience"), "{both}");
    assert!(
        all.contains("online learning starts with 0 stored transitions"),
        "{both}"
    );
    // Served from the copy; learned online; saved beside the copy.
    let zoo_ckpt = checkpoint::load(&zoo.join("checkpoint")).unwrap();
    let copy = checkpoint::load(&out.join("policy/checkpoint")).unwrap();
    assert_eq!(copy.meta.model_checksum, zoo_ckpt.meta.model_checksum);
    let online = checkpoint::load(&out.join("policy/checkpoint-online")).unwrap();
    assert!(
        online.meta.updates > zoo_ckpt.meta.updates,
        "no online updates\n{both}"
    );
    assert!(
        online.her.is_some(),
        "the online checkpoint keeps what it saw"
    );
    assert!(out.join("report/report.md").is_file());
    assert!(stdout.contains("policy (--policy):"), "{stdout}");
    // zoo/ is as it was.
    assert_eq!(zoo_entries(), before);
}
