//! SIGKILL the policy node while it writes its online checkpoint (`save_checkpoint`): after
//! each of the save's stages (the hidden `EGTQC_FAULT_SAVE_PAUSE` hook holds the learner
//! thread there until the kill), the served checkpoint is untouched and the online
//! checkpoint is, whole and loadable, either the one that was there before or the new one,
//! never a mix.
//!
//! Needs the workspace binaries (`cargo build --release --workspace --bins`).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_core::checkpoint;
use egtqc_msgs::{GetActionRequest, GetActionResponse, TriggerRequest, TriggerResponse};
use egtqc_tests::nodes::scratch;
use egtqc_tests::raw_dds::Caller;
use egtqc_tests::victim::{small_checkpoint, Victim};
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id};
use ros2_client::{NodeName, NodeOptions};

const MARKER: &str = "egtqc-fault: paused at";
const STAGES: [&str; 5] = [
    "ModelWritten",
    "ReplayWritten",
    "MetaWritten",
    "OldSetAside",
    "NewInPlace",
];
const DISCOVERY: Duration = Duration::from_secs(30);

/// Every file of the checkpoint folder `dir`, by name.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, fs::read(&p).unwrap())
        })
        .collect()
}

/// Replaces the checkpoint folder `to` (and anything a save left beside it) with a copy of
/// `from`.
fn put(from: &Path, to: &Path) {
    let parent = to.parent().unwrap();
    let prefix = format!("{}.", to.file_name().unwrap().to_string_lossy());
    for e in fs::read_dir(parent).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p == to || name.starts_with(&prefix) {
            fs::remove_dir_all(&p).unwrap();
        }
    }
    fs::create_dir(to).unwrap();
    for (name, bytes) in files(from) {
        fs::write(to.join(name), bytes).unwrap();
    }
}

/// The folder a reader of checkpoint `dir` gets: `dir`, or the previous checkpoint an
/// interrupted save set aside beside it.
fn resolved(dir: &Path) -> PathBuf {
    if dir.exists() {
        return dir.to_path_buf();
    }
    let prefix = format!("{}.old-", dir.file_name().unwrap().to_string_lossy());
    let aside: Vec<PathBuf> = fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&prefix)
        })
        .collect();
    assert_eq!(aside.len(), 1, "{} is missing: {aside:?}", dir.display());
    aside[0].clone()
}

/// The test's own ROS 2 participant: a `get_action` caller (to know the node is up) and a
/// `save_checkpoint` caller.
struct Clients {
    get_action: Caller<GetActionRequest, GetActionResponse>,
    save: Caller<TriggerRequest, TriggerResponse>,
    _node: ros2_client::Node,
}

impl Clients {
    fn new(domain: u16) -> Self {
        let ctx = loopback_context(domain).expect("context");
        let mut node = ctx
            .new_node(
                NodeName::new("/faults", "saver").unwrap(),
                NodeOptions::new(),
            )
            .expect("node");
        let get_action = Caller::new(
            &mut node,
            "/egtqc_policy",
            "get_action",
            ("egtqc_msgs", "GetAction"),
        );
        let save = Caller::new(
            &mut node,
            "/egtqc_policy",
            "save_checkpoint",
            ("std_srvs", "Trigger"),
        );
        spawn_spinner(&mut node).expect("spinner");
        Self {
            get_action,
            save,
            _node: node,
        }
    }

    /// Waits until the node answers `get_action`, so that a save request reaches it.
    fn wait_until_serving(&mut self, node: &Victim) {
        let request = GetActionRequest {
            observation: vec![1.0, 0.0, 0.0],
            desired_goal: vec![],
            deterministic: true,
        };
        let answer = self.get_action.call_until_answered(&request, DISCOVERY);
        assert!(answer.is_some_and(|a| a.success), "{}", node.logs());
    }
}

fn spawn_node(served: &Path, env: &[(&str, &str)], domain: u16, logs: &Path) -> Victim {
    let ckpt = served.to_str().unwrap();
    Victim::spawn(
        "egtqc_node",
        &["--checkpoint", ckpt, "--duration", "120"],
        env,
        domain,
        logs,
    )
}

#[test]
fn policy_node_killed_mid_save_leaves_the_old_or_the_new_online_checkpoint() {
    let started = Instant::now();
    let domain = test_domain_id(75);
    let tmp = scratch("faults-node");
    let dir = tmp.path();
    let served = small_checkpoint(&dir.join("served"), 1);
    // Stands in for an online checkpoint an earlier session saved.
    let earlier = small_checkpoint(&dir.join("earlier"), 2);
    let online = served.with_file_name("checkpoint-online");
    let served_files = files(&served);
    let earlier_files = files(&earlier);
    assert_ne!(served_files, earlier_files);
    let mut clients = Clients::new(domain);

    // Uninterrupted: what the node's save writes (no transitions came, so its learner is
    // the served one).
    put(&earlier, &online);
    let node = spawn_node(&served, &[], domain, dir);
    clients.wait_until_serving(&node);
    let saved = clients
        .save
        .call_until_answered(&TriggerRequest::default(), DISCOVERY)
        .expect("save_checkpoint answered");
    assert!(saved.success, "{}", saved.message);
    let new_files = files(&online);
    assert_eq!(
        new_files["model.safetensors"],
        served_files["model.safetensors"]
    );
    assert_ne!(new_files, earlier_files);
    node.kill();

    let mut report = Vec::new();
    for stage in STAGES {
        put(&earlier, &online);
        let hook = [("EGTQC_FAULT_SAVE_PAUSE", stage)];
        let mut node = spawn_node(&served, &hook, domain, dir);
        clients.wait_until_serving(&node);
        let from = node.log_len();
        let mut reached = false;
        for _ in 0..3 {
            assert!(clients.save.send(TriggerRequest::default()));
            let marker = format!("after {stage}");
            if node.wait_for_log(&marker, from, Duration::from_secs(10)) {
                reached = node.logs()[from..].contains(MARKER);
                break;
            }
        }
        assert!(reached, "the save never reached {stage}:\n{}", node.logs());
        node.kill();

        assert_eq!(
            files(&served),
            served_files,
            "the served checkpoint changed"
        );
        let read = resolved(&online);
        checkpoint::load(&online).unwrap_or_else(|e| panic!("after {stage}: {e}"));
        let expected = if stage == "NewInPlace" {
            &new_files
        } else {
            &earlier_files
        };
        assert!(
            files(&read) == *expected,
            "after a kill at {stage}, {} is neither whole checkpoint",
            read.display()
        );
        let which = if stage == "NewInPlace" { "new" } else { "old" };
        report.push(format!("{stage}: {which} ({})", read.display()));
    }

    // The next save after the worst moment (previous set aside, name missing) puts things
    // right: restores, replaces, leaves nothing beside it.
    put(&earlier, &online);
    let hook = [("EGTQC_FAULT_SAVE_PAUSE", "OldSetAside")];
    let node = spawn_node(&served, &hook, domain, dir);
    clients.wait_until_serving(&node);
    let from = node.log_len();
    assert!(clients.save.send(TriggerRequest::default()));
    let mut node = node;
    assert!(node.wait_for_log("after OldSetAside", from, Duration::from_secs(20)));
    node.kill();
    assert!(!online.exists());
    let node = spawn_node(&served, &[], domain, dir);
    clients.wait_until_serving(&node);
    let saved = clients
        .save
        .call_until_answered(&TriggerRequest::default(), DISCOVERY)
        .expect("save_checkpoint answered");
    assert!(saved.success, "{}", saved.message);
    assert_eq!(files(&online), new_files);
    assert_eq!(resolved(&online), online);
    let left = fs::read_dir(dir.join("served"))
        .unwrap()
        .filter(|e| {
            let e = e.as_ref().unwrap();
            e.file_name()
                .to_string_lossy()
                .starts_with("checkpoint-online.")
        })
        .count();
    assert_eq!(left, 0, "leftovers beside the online checkpoint");
    node.kill();
    eprintln!(
        "egtqc_node killed mid-save at {} stages in {:.1} s:\n  {}",
        STAGES.len(),
        started.elapsed().as_secs_f64(),
        report.join("\n  ")
    );
}
