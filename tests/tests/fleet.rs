//! A fleet over DDS (`egtqc_node::fleet`): robots (sim_bridge + the policy node in its edge
//! role, each pair in its own namespace) feed one `egtqc_learner`, which publishes its policy
//! versions back. Shown on the zoo's fetch:reach policy (a goal task: the learner keeps each
//! robot's hindsight episodes whole):
//! - two robots, the second joining late and leaving early: every event each edge sent
//!   reaches the learner, none lost, duplicated or refused, and what it stored adds up to its
//!   exit save; both edges serve the learner's new versions; each robot's transitions are no
//!   more than its bridge's recorded steps;
//! - one robot whose learner is SIGKILLed: the edge goes on serving (its bridge keeps
//!   stepping at full speed through the outage), and a learner started again from the first
//!   one's autosave reaches it (its versions count from 2 again) and reports what it missed.
//!
//! Needs the workspace binaries (`cargo xtask test` builds them).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use egtqc_bag::BagReader;
use egtqc_core::checkpoint;
use egtqc_msgs::Observation;
use egtqc_ros::topics;
use egtqc_summary::{FleetLearnerSummary, PolicySummary};
use egtqc_tests::nodes::{scratch, NodeExit, NodeProcess};
use egtqc_tests::test_domain_id;
use egtqc_tests::victim::Victim;

fn zoo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../zoo/fetch-reach/checkpoint")
}

/// Robot `robot`'s bridge and edge, in namespace `/robot`, for `seconds`, recording into
/// `dir/bags` (as `bags/<robot>/{sim_bridge,egtqc_policy}`).
fn robot(
    robot: &str,
    seed: u64,
    seconds: &str,
    domain: u16,
    dir: &Path,
) -> (NodeProcess, NodeProcess) {
    let logs = dir.join(robot);
    std::fs::create_dir_all(&logs).unwrap();
    let bags = dir.join("bags");
    let (observation, commands) = (
        format!("{}:=/{robot}/observation", topics::OBSERVATION),
        format!("{}:=/{robot}/commands", topics::COMMANDS),
    );
    let ns = format!("__ns:=/{robot}");
    let ros = ["--ros-args", "-r", &ns, "-r", &observation, "-r", &commands];
    let seed = seed.to_string();
    let mut bridge_args = vec![
        "--task",
        "fetch:reach",
        "--fast",
        "--seed",
        &seed,
        "--duration",
        seconds,
        "--record",
        bags.to_str().unwrap(),
    ];
    bridge_args.extend(ros);
    let bridge = NodeProcess::spawn("sim_bridge", &bridge_args, domain, &logs);
    let checkpoint = zoo();
    let online = logs.join("online");
    let save = format!("save_directory:={}", online.display());
    let mut edge_args = vec![
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--seed",
        &seed,
        "--fleet-robot",
        robot,
        "--duration",
        seconds,
        "--record",
        bags.to_str().unwrap(),
    ];
    edge_args.extend(ros);
    edge_args.extend(["-p", &save]);
    let edge = NodeProcess::spawn("egtqc_node", &edge_args, domain, &logs);
    (bridge, edge)
}

/// `egtqc_learner`'s arguments: `args`, publishing a version every 20 updates.
fn learner_args<'a>(args: &[&'a str]) -> Vec<&'a str> {
    let mut all = vec!["--sync-interval", "20"];
    all.extend(args);
    all
}

fn finished(exit: NodeExit, what: &str) -> NodeExit {
    assert!(exit.status.success(), "{what}: {exit:?}");
    exit
}

/// Observations in a bridge's bag, with their log times (ns since the epoch).
fn recorded(bag: &Path) -> Vec<(u64, Observation)> {
    BagReader::open(bag)
        .unwrap()
        .messages(&[topics::OBSERVATION])
        .map(|m| (m.log_time, m.decode().unwrap()))
        .collect()
}

#[test]
fn two_robots_feed_one_learner_and_serve_its_versions() {
    let tmp = scratch("fleet");
    let dir = tmp.path();
    let domain = test_domain_id(97);
    let zoo = zoo();
    let learner_logs = dir.join("learner");
    std::fs::create_dir_all(&learner_logs).unwrap();
    let saved = dir.join("learner-save");
    let args = learner_args(&[
        "--checkpoint",
        zoo.to_str().unwrap(),
        "--duration",
        "30",
        "--save-directory",
        saved.to_str().unwrap(),
    ]);
    let learner = NodeProcess::spawn("egtqc_learner", &args, domain, &learner_logs);
    // robot1 joins 6 s after robot0 and leaves 8 s before it: a robot that comes and goes
    // changes nothing for the other, and one that joins late is served the current version.
    let first = ("robot0", robot("robot0", 1, "22", domain, dir));
    std::thread::sleep(Duration::from_secs(6));
    let second = ("robot1", robot("robot1", 2, "8", domain, dir));
    let robots = [second, first];
    let mut edges = Vec::new();
    for (name, (bridge, edge)) in robots {
        finished(bridge.wait(Duration::from_secs(90)), "bridge");
        let summary: PolicySummary =
            finished(edge.wait(Duration::from_secs(90)), "edge").policy_summary();
        edges.push((name, summary));
    }
    let learned: FleetLearnerSummary =
        finished(learner.wait(Duration::from_secs(120)), "learner").summary();
    eprintln!("fleet learner: {learned:?}");
    let mut stored = 0;
    for (name, edge) in &edges {
        let fleet = edge
            .fleet
            .as_ref()
            .expect("an edge's summary has its fleet totals");
        let counts = &learned.robots[*name];
        eprintln!(
            "{name}: edge {fleet:?}, served version {}; learner {counts:?}",
            edge.policy_version
        );
        assert_eq!(fleet.robot, *name);
        assert!(fleet.sent_events > 100, "{name} sent {}", fleet.sent_events);
        assert_eq!(fleet.unsent_events, 0);
        assert_eq!(
            counts.received, fleet.sent_events,
            "{name}: every event arrived"
        );
        assert_eq!(
            (
                counts.missing,
                counts.duplicates,
                counts.refused,
                counts.restarts
            ),
            (0, 0, 0, 0),
            "{name}"
        );
        let transitions = counts.received - counts.gaps;
        assert_eq!(
            counts.stored + counts.dropped + counts.held,
            transitions,
            "{name}"
        );
        assert_eq!(
            edge.learner.transitions, 0,
            "an edge's own learner thread gets nothing"
        );
        // Both edges served the learner's versions, never beyond its last.
        assert!(
            fleet.versions_received >= 2 && edge.policy_version > 1,
            "{name}: {fleet:?}"
        );
        assert!(edge.policy_version <= learned.policy_version);
        assert_eq!(fleet.weights_refused, 0);
        // A transition per recorded step at most (the steps the edge missed in the bridge's
        // free run are no transitions).
        let steps = recorded(&dir.join("bags").join(name).join("sim_bridge"))
            .iter()
            .filter(|(_, o)| o.step > 0)
            .count() as u64;
        assert!(
            transitions <= steps && transitions * 10 >= steps * 9,
            "{name}: {transitions} transitions, {steps} steps"
        );
        stored += counts.stored;
    }
    let online = checkpoint::load_meta(learned.saved_checkpoint.as_ref().expect("the exit save"))
        .unwrap()
        .online
        .unwrap();
    assert_eq!(
        online.transitions, stored,
        "the exit save holds what was stored"
    );
    assert_eq!(learned.learner.transitions, stored);
}

#[test]
fn an_edge_outlives_a_killed_learner_and_takes_the_next_ones_versions() {
    let tmp = scratch("fleet-faults");
    let dir = tmp.path();
    let domain = test_domain_id(98);
    let zoo = zoo();
    let logs = dir.join("learner");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::create_dir_all(dir.join("learner2")).unwrap();
    let autosave = dir.join("autosave");
    let args = learner_args(&[
        "--checkpoint",
        zoo.to_str().unwrap(),
        "--autosave-dir",
        autosave.to_str().unwrap(),
        "--autosave-seconds",
        "2",
    ]);
    let first = Victim::spawn("egtqc_learner", &args, &[], domain, &logs);
    let (bridge, edge) = robot("robot0", 3, "26", domain, dir);
    // Until the first autosave is there (and the edge has had versions).
    let started = Instant::now();
    while !autosave.join(checkpoint::META_FILE).exists() {
        assert!(
            started.elapsed() < Duration::from_secs(40),
            "no autosave: {}",
            first.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_secs(3));
    let killed_at = SystemTime::now();
    first.kill();
    std::thread::sleep(Duration::from_secs(4));
    let restarted_at = SystemTime::now();
    let args = learner_args(&[
        "--checkpoint",
        autosave.to_str().unwrap(),
        "--duration",
        "6",
    ]);
    let second = NodeProcess::spawn("egtqc_learner", &args, domain, &dir.join("learner2"));
    let second: FleetLearnerSummary =
        finished(second.wait(Duration::from_secs(60)), "second learner").summary();
    finished(bridge.wait(Duration::from_secs(90)), "bridge");
    let edge = finished(edge.wait(Duration::from_secs(90)), "edge").policy_summary();
    let fleet = edge.fleet.clone().unwrap();
    eprintln!(
        "edge {fleet:?}, served version {}; second learner {second:?}",
        edge.policy_version
    );
    // The loop went on at full speed while no learner was there.
    let ns = |t: SystemTime| t.duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64;
    let (from, to) = (ns(killed_at), ns(restarted_at));
    let outage = recorded(&dir.join("bags/robot0/sim_bridge"))
        .iter()
        .filter(|(t, _)| (from..to).contains(t))
        .count();
    assert!(
        outage > 400,
        "{outage} bridge steps in the 4 s without a learner"
    );
    assert_eq!(edge.counters.watchdog_events, 0);
    // The second learner started from the first one's autosave and reached the edge.
    let counts = &second.robots["robot0"];
    assert!(
        counts.missing > 0,
        "it says what it did not get: {counts:?}"
    );
    assert_eq!((counts.refused, counts.duplicates), (0, 0));
    assert!(
        second.learner.buffer_size > counts.stored,
        "it began with the autosave's replay"
    );
    assert!(second.versions_published >= 1);
    assert_eq!(
        edge.policy_version, second.policy_version,
        "the edge serves the second learner's last version"
    );
    assert_eq!(fleet.weights_refused, 0);
}
