//! The launcher end to end: `egtqc-launch` (the same code as `egtqc launch`) runs small shell
//! scripts as nodes; signals are sent to the launcher as a terminal or `kill` would.

use std::io::{BufRead, BufReader};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use egtqc_launch::command::ExecSearch;
use egtqc_launch::resolve::{resolve, ResolveOptions};
use tempfile::TempDir;

const LAUNCHER: &str = env!("CARGO_BIN_EXE_egtqc-launch");

/// A scratch folder for one test's launch file and scripts, deleted when dropped (also when
/// the test fails).
struct Scratch(TempDir);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = tempfile::Builder::new()
            .prefix(&format!("egtqc_launch_{name}_"))
            .tempdir()
            .unwrap();
        Scratch(dir)
    }

    fn path(&self) -> &Path {
        self.0.path()
    }

    fn script(&self, name: &str, body: &str) {
        let path = self.path().join(name);
        std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    fn launch_file(&self, text: &str) -> PathBuf {
        let path = self.path().join("test.launch.yaml");
        std::fs::write(&path, text).unwrap();
        path
    }
}

/// A node entry running `$(dirname)/SCRIPT`.
fn node(name: &str, script: &str, extra: &str) -> String {
    format!(
        "  - node:\n      pkg: test\n      exec: $(dirname)/{script}\n      name: {name}\n{extra}"
    )
}

/// Starts the launcher; its stdout lines arrive on the receiver. Without the caller's
/// `AMENT_PREFIX_PATH`: a sourced colcon install of this repository would otherwise resolve
/// `pkg: sim_bridge` to its `lib/sim_bridge/sim_bridge` instead of the binaries built here.
fn start(args: &[&str]) -> (Child, Receiver<String>) {
    let mut child = Command::new(LAUNCHER)
        .args(args)
        .env_remove("AMENT_PREFIX_PATH")
        // Whether children colour their logs follows the launcher's stdout (a pipe here).
        .env_remove("RCUTILS_COLORIZED_OUTPUT")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, rx)
}

/// Collects lines until every one of `wanted` has been seen.
fn wait_for(rx: &Receiver<String>, seen: &mut Vec<String>, wanted: &[&str]) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !wanted.iter().all(|w| seen.iter().any(|l| l.contains(w))) {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => seen.push(line),
            Err(_) => panic!("timed out waiting for {wanted:?}; got {seen:#?}"),
        }
    }
}

/// Waits for the launcher to exit; returns its code, all stdout lines and stderr.
fn finish(
    mut child: Child,
    rx: Receiver<String>,
    mut seen: Vec<String>,
    limit: Duration,
) -> (i32, Vec<String>, String) {
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("launcher still running after {limit:?}; output {seen:#?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    seen.extend(rx.iter());
    let mut stderr = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    (status.code().unwrap_or(-1), seen, stderr)
}

const WAITER: &str = "trap 'echo got-INT; exit 0' INT\ntrap 'echo got-TERM; exit 0' TERM\n\
                      echo \"ready $*\"\necho on-stderr >&2\nwhile :; do sleep 0.05; done";

fn signal_test(signal: nix::sys::signal::Signal, expected_code: i32, expected_line: &str) {
    let s = Scratch::new(&format!("sig{}", signal as i32));
    s.script("wait.sh", WAITER);
    let file = s.launch_file(&format!(
        "launch:\n{}{}",
        node("alpha", "wait.sh", "      args: --task t1\n"),
        node("beta", "wait.sh", "      namespace: robot\n")
    ));
    let (child, rx) = start(&[file.to_str().unwrap(), "--grace", "5"]);
    let mut seen = Vec::new();
    wait_for(
        &rx,
        &mut seen,
        &[
            "[alpha] ready",
            // A namespaced node's lines carry its namespace.
            "[robot/beta] ready",
            "[alpha] on-stderr",
            "[robot/beta] on-stderr",
        ],
    );
    let sent = Instant::now();
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), signal).unwrap();
    let (code, lines, stderr) = finish(child, rx, seen, Duration::from_secs(20));
    assert_eq!(code, expected_code, "stdout {lines:#?}\nstderr {stderr}");
    assert!(
        sent.elapsed() < Duration::from_secs(3),
        "children stopped on the signal, not the grace kill"
    );
    for name in ["alpha", "robot/beta"] {
        let want = format!("[{name}] {expected_line}");
        assert!(lines.contains(&want), "no `{want}` in {lines:#?}");
    }
    assert!(
        lines.contains(&"[alpha] ready --task t1 --ros-args -r __node:=alpha".to_string()),
        "{lines:#?}"
    );
    assert!(
        lines
            .contains(&"[robot/beta] ready --ros-args -r __node:=beta -r __ns:=/robot".to_string()),
        "{lines:#?}"
    );
}

#[test]
fn sigterm_stops_children_and_exits_143() {
    signal_test(nix::sys::signal::Signal::SIGTERM, 143, "got-TERM");
}

#[test]
fn sigint_stops_children_and_exits_130() {
    signal_test(nix::sys::signal::Signal::SIGINT, 130, "got-INT");
}

#[test]
fn a_failing_child_stops_the_rest_within_the_grace_period() {
    let s = Scratch::new("fail");
    s.script("fail.sh", "echo started\nsleep 0.3\necho failing\nexit 3");
    s.script(
        "stubborn.sh",
        "trap '' INT\necho ready\nwhile :; do sleep 0.05; done",
    );
    s.script(
        "polite.sh",
        "trap 'echo got-INT; exit 0' INT\necho ready\nwhile :; do sleep 0.05; done",
    );
    let file = s.launch_file(&format!(
        "launch:\n{}{}{}",
        node("failer", "fail.sh", ""),
        node("stubborn", "stubborn.sh", ""),
        node("polite", "polite.sh", "")
    ));
    let started = Instant::now();
    let (child, rx) = start(&[file.to_str().unwrap(), "--grace", "0.5"]);
    let (code, lines, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(20));
    let took = started.elapsed();
    assert_eq!(
        code, 3,
        "the failing child's code; stdout {lines:#?}\nstderr {stderr}"
    );
    assert!(
        lines.contains(&"[failer] failing".to_string()),
        "{lines:#?}"
    );
    assert!(
        lines.contains(&"[polite] got-INT".to_string()),
        "polite got SIGINT: {lines:#?}"
    );
    assert!(
        lines.contains(&"[stubborn] ready".to_string()),
        "{lines:#?}"
    );
    // 0.3 s of work, 0.5 s of grace, then SIGKILL; generous margin for a loaded machine.
    assert!(took < Duration::from_secs(4), "took {took:?}");
    assert!(
        took >= Duration::from_millis(750),
        "stubborn child was not given the grace period: {took:?}"
    );
    assert!(stderr.contains("sending SIGKILL"), "{stderr}");
}

#[test]
fn children_exiting_zero_do_not_stop_others() {
    let s = Scratch::new("zero");
    s.script("quick.sh", "echo quick-done");
    s.script("slow.sh", "sleep 0.5\necho slow-done");
    let lines = launch_to_success(
        &s,
        &[node("quick", "quick.sh", ""), node("slow", "slow.sh", "")],
    );
    assert_has_line(&lines, "[quick] quick-done");
    assert_has_line(&lines, "[slow] slow-done");
}

/// Launches `nodes` from a file in `s`, waits for the launch to end, asserts it exited 0 and
/// returns its stdout lines.
fn launch_to_success(s: &Scratch, nodes: &[String]) -> Vec<String> {
    let file = s.launch_file(&format!("launch:\n{}", nodes.concat()));
    let (child, rx) = start(&[file.to_str().unwrap()]);
    let (code, lines, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(20));
    assert_eq!(code, 0, "{lines:#?} {stderr}");
    lines
}

fn assert_has_line(lines: &[String], wanted: &str) {
    assert!(
        lines.iter().any(|l| l == wanted),
        "{wanted:?} not in {lines:#?}"
    );
}

/// The launcher's stdout is a pipe here, so the nodes it starts are told to log without ANSI
/// colours (their stderr is a pipe to the launcher either way); a node's `env` still wins.
#[test]
fn children_are_told_whether_to_colour_their_logs() {
    let s = Scratch::new("colour");
    s.script("show.sh", "echo \"colour=$RCUTILS_COLORIZED_OUTPUT\"");
    let forced = "      env:\n        - {name: RCUTILS_COLORIZED_OUTPUT, value: '1'}\n";
    let lines = launch_to_success(
        &s,
        &[
            node("plain", "show.sh", ""),
            node("forced", "show.sh", forced),
        ],
    );
    assert_has_line(&lines, "[plain] colour=0");
    assert_has_line(&lines, "[forced] colour=1");
}

#[test]
fn respawning_child_restarts_until_the_launch_ends() {
    let s = Scratch::new("respawn");
    let count = s.path().join("count");
    s.script(
        "flaky.sh",
        &format!(
            "n=$(cat {c} 2>/dev/null | wc -l)\necho x >> {c}\necho run-$n\n\
             if [ $n -ge 2 ]; then exec sleep 30; fi\nexit 1",
            c = count.display()
        ),
    );
    s.script(
        "watcher.sh",
        &format!(
            "while [ \"$(cat {c} 2>/dev/null | wc -l)\" -lt 3 ]; do sleep 0.05; done\necho saw-three\nexit 5",
            c = count.display()
        ),
    );
    let file = s.launch_file(&format!(
        "launch:\n{}{}",
        node(
            "flaky",
            "flaky.sh",
            "      respawn: true\n      respawn_delay: 0.1\n"
        ),
        node("watcher", "watcher.sh", "")
    ));
    let (child, rx) = start(&[file.to_str().unwrap(), "--grace", "2"]);
    let (code, lines, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(20));
    assert_eq!(code, 5, "{lines:#?} {stderr}");
    for n in 0..3 {
        assert!(lines.contains(&format!("[flaky] run-{n}")), "{lines:#?}");
    }
    assert!(
        lines.contains(&"[watcher] saw-three".to_string()),
        "{lines:#?}"
    );
}

#[test]
fn missing_executable_is_a_clear_error() {
    let s = Scratch::new("missing");
    let file =
        s.launch_file("launch:\n  - node: {pkg: p, exec: no-such-node-egtqc, name: ghost}\n");
    let (child, rx) = start(&[file.to_str().unwrap()]);
    let (code, lines, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(10));
    assert_eq!(code, 1);
    assert!(lines.is_empty(), "{lines:#?}");
    assert!(
        stderr.contains("node `ghost`: executable `no-such-node-egtqc` not found (searched ")
            && stderr.contains("PATH)"),
        "{stderr}"
    );
}

#[test]
fn bad_arguments_are_clear_errors() {
    let s = Scratch::new("badargs");
    let file = s.launch_file("launch:\n  - arg: {name: task, default: a}\n  - arg: {name: ckpt}\n");
    let f = file.to_str().unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &[f, "ckpt:=x", "nope:=1", "--dry-run"],
            "unknown launch argument `nope` (declared: ckpt, task)",
        ),
        (
            &[f, "--dry-run"],
            "launch argument `ckpt` has no default; pass ckpt:=VALUE",
        ),
        (
            &[f, "ckpt=x", "--dry-run"],
            "`ckpt=x`: launch arguments are given as NAME:=VALUE",
        ),
        (
            &["/nonexistent/x.launch.yaml"],
            "cannot read launch file /nonexistent/x.launch.yaml",
        ),
    ];
    for (args, want) in cases {
        let (child, rx) = start(args);
        let (code, _, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(10));
        assert_eq!(code, 1, "{args:?}");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
    std::fs::write(&file, "launch:\n  - arg: {name: task\n").unwrap();
    let (child, rx) = start(&[f]);
    let (code, _, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(10));
    assert_eq!(code, 1);
    assert!(
        stderr.contains(&format!("{f}:3:")) && stderr.contains("invalid YAML"),
        "{stderr}"
    );
}

fn repo_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../launch_configs")
        .join(name)
}

#[test]
fn dry_run_prints_resolved_command_lines() {
    let system = repo_file("system.launch.yaml");
    let (child, rx) = start(&[
        system.to_str().unwrap(),
        "--dry-run",
        "checkpoint:=runs/a b/ckpt",
        "task:=dmc:walker-walk",
        "record:=/tmp/rec",
        "duration:=30",
        "realtime:=false",
        "updates_per_step:=4",
        "use_sim_time:=true",
    ]);
    let (code, lines, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(10));
    assert_eq!(code, 0, "{stderr}");
    // The executables resolve next to the launcher when they are built (as under `cargo xtask
    // test`), else a dry run prints their bare names: compare without the folder.
    let exe_dir = std::path::Path::new(LAUNCHER)
        .parent()
        .map(|d| format!("{}/", d.display()))
        .unwrap_or_default();
    let lines: Vec<String> = lines.iter().map(|l| l.replacen(&exe_dir, "", 1)).collect();
    assert_eq!(
        lines,
        [
            "[sim_bridge] sim_bridge --task dmc:walker-walk --record /tmp/rec --duration 30 \
             --ros-args -r __node:=sim_bridge -p realtime:=false -p autostart:=true \
             -p use_sim_time:=true",
            "[egtqc_policy] egtqc_node --task dmc:walker-walk --checkpoint 'runs/a b/ckpt' \
             --record /tmp/rec --duration 30 --ros-args -r __node:=egtqc_policy \
             -p learning:=true -p deterministic:=false -p updates_per_step:=4 \
             -p autostart:=true -p use_sim_time:=true",
        ]
    );
}

#[test]
fn substitutions_and_params_reach_the_child() {
    let s = Scratch::new("subst");
    s.script("echo.sh", "for a in \"$@\"; do echo \"<$a>\"; done");
    let file = s.launch_file(&format!(
        "launch:\n  - arg: {{name: who, default: world}}\n  - let: {{name: greeting, value: 'hello $(var who)'}}\n{}",
        node(
            "echo",
            "echo.sh",
            "      args: \"'$(var greeting)' $(env EGTQC_LAUNCH_TEST_ENV fallback) --empty '$(optenv EGTQC_UNSET_VAR)'\"\n\
             \x20     param:\n\
             \x20       - {name: gains, value: [0.5, 1.0]}\n\
             \x20       - {name: label, value: '3'}\n\
             \x20       - {name: steps, value: 3}\n\
             \x20       - {name: who, value: $(var who)}\n\
             \x20     remap:\n\
             \x20       - {from: /clock, to: /sim/clock}\n"
        )
    ));
    let mut cmd_args = vec![file.to_str().unwrap().to_string(), "who:=egtqc".into()];
    cmd_args.push("--grace".into());
    cmd_args.push("1".into());
    let args: Vec<&str> = cmd_args.iter().map(String::as_str).collect();
    let (child, rx) = start(&args);
    let (code, lines, stderr) = finish(child, rx, Vec::new(), Duration::from_secs(10));
    assert_eq!(code, 0, "{stderr}");
    let expected: Vec<String> = [
        "hello egtqc",
        "fallback",
        "--empty",
        "",
        "--ros-args",
        "-r",
        "__node:=echo",
        "-p",
        "gains:=[0.5, 1.0]",
        "-p",
        "label:='3'",
        "-p",
        "steps:=3",
        "-p",
        "who:=egtqc",
        "-r",
        "/clock:=/sim/clock",
    ]
    .iter()
    .map(|a| format!("[echo] <{a}>"))
    .collect();
    assert_eq!(lines, expected);
}

#[test]
fn shipped_launch_files_resolve() {
    let options = ResolveOptions {
        search: ExecSearch::default(),
        allow_missing_executables: true,
        ..ResolveOptions::default()
    };
    let ck = [("checkpoint".to_string(), "ck".to_string())];
    type Case<'a> = (&'a str, &'a [(String, String)], &'a [&'a str]);
    let cases: [Case; 3] = [
        ("sim_bridge.launch.yaml", &[], &["sim_bridge"]),
        ("policy.launch.yaml", &ck, &["egtqc_policy"]),
        ("system.launch.yaml", &ck, &["sim_bridge", "egtqc_policy"]),
    ];
    for (name, overrides, labels) in cases {
        let plan = resolve(&repo_file(name), overrides, &options).unwrap();
        let got: Vec<&str> = plan.nodes.iter().map(|n| n.label.as_str()).collect();
        assert_eq!(got, labels, "{name}");
        for n in &plan.nodes {
            assert_eq!(n.pkg, n.exec, "{name}: pkg and exec share a name");
            assert!(
                n.args
                    .starts_with(&["--task".to_string(), "fetch:reach".to_string()]),
                "{name}: {:?}",
                n.args
            );
            let ros = n.args.iter().position(|a| a == "--ros-args").unwrap();
            assert_eq!(n.args[ros + 2], format!("__node:={}", n.label));
        }
        let policy = plan.nodes.iter().find(|n| n.label == "egtqc_policy");
        if let Some(p) = policy {
            for want in [
                "learning:=true",
                "deterministic:=false",
                "updates_per_step:=1",
            ] {
                assert!(p.args.iter().any(|a| a == want), "{name}: {:?}", p.args);
            }
            assert!(p.args.windows(2).any(|w| w == ["--checkpoint", "ck"]));
        }
        assert!(plan
            .args
            .iter()
            .any(|a| a.name == "task" && a.value == "fetch:reach"));
    }
    // `checkpoint` is required where the policy runs.
    assert!(resolve(&repo_file("policy.launch.yaml"), &[], &options).is_err());
}

#[test]
fn includes_see_parent_args_and_their_own() {
    let s = Scratch::new("include");
    std::fs::create_dir_all(s.path().join("sub")).unwrap();
    std::fs::write(
        s.path().join("sub/child.launch.yaml"),
        "launch:\n  - arg: {name: task, default: from-child}\n  - arg: {name: rate, default: '10'}\n\
         \x20 - node: {pkg: p, exec: sh, name: $(var prefix)_child, args: '--task $(var task) --rate $(var rate) --dir $(dirname)'}\n",
    )
    .unwrap();
    let top = s.launch_file(
        "launch:\n  - arg: {name: prefix, default: top}\n\
         \x20 - include: {file: sub/child.launch.yaml, arg: [{name: rate, value: '20'}]}\n\
         \x20 - include: {file: sub/child.launch.yaml, if: 'false'}\n\
         \x20 - node: {pkg: p, exec: sh, name: top_node, args: '$(var prefix)'}\n",
    );
    let options = ResolveOptions {
        search: ExecSearch {
            ament_prefixes: Vec::new(),
            first: Vec::new(),
            path: Some("/bin:/usr/bin".into()),
        },
        ..ResolveOptions::default()
    };
    let overrides = [("task".to_string(), "cli".to_string())];
    let plan = resolve(&top, &overrides, &options).unwrap();
    assert_eq!(plan.nodes.len(), 2, "the `if: false` include adds nothing");
    let child = &plan.nodes[0];
    assert_eq!(child.label, "top_child");
    let dir = s.path().join("sub").display().to_string();
    assert_eq!(
        child.args[..6],
        ["--task", "cli", "--rate", "20", "--dir", dir.as_str()]
    );
    assert_eq!(plan.nodes[1].args[0], "top");
    // `task` is declared only in the include, and is still a known argument.
    let err = resolve(&top, &[("nope".into(), "1".into())], &options).unwrap_err();
    assert!(
        err.to_string().contains("declared: prefix, rate, task"),
        "{err}"
    );
}
