//! `egtqc launch` and the nodes' command lines: launch YAML (parsed and resolved, includes
//! and substitutions included), `--ros-args` (what a launcher hands a node), and the
//! `--params-file` YAML they name.
//!
//! Seeds: the shipped launch_configs/*.yaml, one launch file with includes, real node
//! command lines, and a params file of the shapes rcl accepts.

use std::path::{Path, PathBuf};

use egtqc_fuzz::Campaign;
use egtqc_launch::command::ExecSearch;
use egtqc_launch::resolve::{resolve, ResolveOptions};
use egtqc_launch::ros_args::load_params_file;
use egtqc_launch::substitute::EnvSource;
use egtqc_launch::{LaunchError, RosArgs};

const LAUNCH_CONFIGS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../launch_configs");

/// A launch file that includes two of the shipped ones, with `let`, conditions and
/// substitutions: what `system.launch.yaml`-style files do beyond the shipped set.
const WITH_INCLUDES: &str = r#"
launch:
  - arg: {name: checkpoint, description: "Checkpoint."}
  - arg: {name: record, default: ""}
  - let: {name: where, value: "$(dirname)/rec-$(var record)"}
  - include:
      file: "$(dirname)/policy.launch.yaml"
      arg:
        - {name: checkpoint, value: "$(var checkpoint)"}
        - {name: learning, value: "false"}
  - include:
      file: "$(dirname)/sim_bridge.launch.yaml"
      if: "$(env SIM true)"
  - node:
      pkg: egtqc_node
      exec: egtqc_node
      name: observer
      namespace: /robot
      unless: "false"
      respawn: "true"
      respawn_delay: "1.5"
      env: [{name: RUST_LOG, value: "$(optenv RUST_LOG info)"}]
      remap: [{from: /commands, to: /robot/commands}]
      param:
        - {name: action_low, value: [-1.0, -0.5]}
        - {name: deterministic, value: true}
        - {name: label, value: 'quoted 3'}
      args: "--checkpoint '$(var checkpoint)' --record $(var where)"
"#;

fn launch_seeds() -> Vec<Vec<u8>> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(LAUNCH_CONFIGS)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    names.sort();
    let mut seeds: Vec<Vec<u8>> = names.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(seeds.len() >= 3, "the shipped launch files are the seeds");
    seeds.push(WITH_INCLUDES.as_bytes().to_vec());
    seeds
}

#[test]
fn launch_yaml() {
    // The case is written next to copies of the shipped files, so includes resolve.
    let dir = crate::scratch("launch");
    for entry in std::fs::read_dir(LAUNCH_CONFIGS).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
    }
    let path = dir.path().join("case.launch.yaml");
    let options = ResolveOptions {
        search: ExecSearch::default(),
        env: EnvSource::Map([("SIM".to_string(), "true".to_string())].into()),
        allow_missing_executables: true,
    };
    let overrides = [("checkpoint".to_string(), "/tmp/ckpt".to_string())];
    Campaign::new("launch/launch.yaml", launch_seeds())
        .text()
        .run(|input| {
            std::fs::write(&path, input).unwrap();
            let parsed = egtqc_launch::file::LaunchFile::load(&path).is_ok();
            // Files that declare no `checkpoint` argument refuse the override.
            let plan = resolve(&path, &overrides, &options).or_else(|e| match e {
                LaunchError::UnknownArg { .. } => resolve(&path, &[], &options),
                e => Err(e),
            });
            if let Ok(plan) = &plan {
                for node in &plan.nodes {
                    let _ = node.command_line();
                }
            }
            parsed && plan.is_ok()
        });
}

/// A params file with the layouts rcl reads: a wildcard, a namespaced node, nested
/// parameter groups, arrays.
const PARAMS: &str = r#"
/**:
  ros__parameters:
    use_sim_time: false
egtqc_policy:
  ros__parameters:
    learning: true
    updates_per_step: 2
    action_low: [-1.0, -1.0, -1.0, -1.0]
    labels: ["a", "b"]
    learner:
      sync_interval: 50
      note: "3"
/robot:
  sim_bridge:
    ros__parameters:
      realtime: false
      rate: 50.0
"#;

fn scratch_params() -> (tempfile::TempDir, PathBuf) {
    let dir = crate::scratch("params");
    let path = dir.path().join("params.yaml");
    std::fs::write(&path, PARAMS).unwrap();
    (dir, path)
}

#[test]
fn params_file() {
    let (dir, _) = scratch_params();
    let path = dir.path().join("case.yaml");
    Campaign::new("launch/params-file", vec![PARAMS.as_bytes().to_vec()])
        .text()
        .run(|input| {
            std::fs::write(&path, input).unwrap();
            load_params_file(&path).is_ok()
        });
}

/// Command lines as launchers write them; a case is its words joined by NUL bytes.
fn argv_seeds(params: &Path) -> Vec<Vec<u8>> {
    let p = params.display().to_string();
    let lines: Vec<Vec<&str>> = vec![
        vec![
            "--task",
            "fetch:reach",
            "--ros-args",
            "-r",
            "__node:=egtqc_policy",
        ],
        vec![
            "--checkpoint",
            "/tmp/ckpt",
            "--ros-args",
            "-r",
            "__node:=egtqc_policy",
            "-r",
            "__ns:=/robot",
            "-p",
            "learning:=true",
            "-p",
            "updates_per_step:=1",
            "-p",
            "action_low:=[-1.0, -1.0]",
            "-p",
            "egtqc_policy:label:='x y'",
            "--params-file",
            &p,
            "-r",
            "/commands:=/robot/commands",
            "-r",
            "egtqc_policy:/status:=/s",
            "--log-level",
            "debug",
            "--enable-rosout-logs",
            "--",
            "--duration",
            "30",
        ],
        vec![
            "--ros-args",
            "--remap",
            "__name:=sim_bridge",
            "--param",
            "realtime:=false",
            "-e",
            "/enclave",
            "--log-config-file",
            "log.cfg",
            "--disable-stdout-logs",
        ],
    ];
    lines.iter().map(|l| l.join("\0").into_bytes()).collect()
}

#[test]
fn ros_args() {
    let (_dir, params) = scratch_params();
    Campaign::new("launch/ros-args", argv_seeds(&params))
        .text()
        .run(|input| {
            let text = String::from_utf8_lossy(input);
            let argv: Vec<&str> = text.split('\0').collect();
            match RosArgs::from_argv(&argv) {
                Ok((_, ros)) => {
                    let _ = ros.fully_qualified_name("egtqc_policy");
                    let _ = ros.remap("egtqc_policy", "/commands");
                    ros.parameters("egtqc_policy").is_ok()
                }
                Err(_) => false,
            }
        });
}
