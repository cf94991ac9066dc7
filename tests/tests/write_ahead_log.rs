//! Online learning loses nothing the node handed its learner: the policy node learns from
//! sim_bridge, is SIGKILLed at ten random moments and restarted with `resume` after each,
//! then stopped cleanly. At the end its buffer holds, after the served checkpoint's
//! experience, exactly the transitions every process logged (in the order logged, none
//! twice, none missing: the autosave plus the replay of the write-ahead log), its checkpoint
//! counts every event, each killed process's log reads to its last record, and no transition
//! joins two observations that were not consecutive steps of one episode of the bridge (none
//! spans a kill).
//!
//! Needs the workspace binaries (`cargo build --release -p egtqc_node -p sim_bridge -p
//! egtqc_cli --bins`; `cargo xtask test` builds them all). `EGTQC_WAL_SEED` draws other kill
//! moments (the default is fixed).

use std::collections::{BTreeMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_bag::BagReader;
use egtqc_core::checkpoint;
use egtqc_core::rng::Rng;
use egtqc_msgs::Observation;
use egtqc_node::online::wal::{Logged, WalFolder};
use egtqc_tests::nodes::{scratch, train_checkpoint, NodeProcess};
use egtqc_tests::test_domain_id;
use egtqc_tests::victim::Victim;

const KILLS: usize = 10;
/// Stored transitions between two autosaves: several per process, so kills fall before,
/// between and (sometimes) inside autosaves.
const EVERY: u64 = 30;
const STARTUP: Duration = Duration::from_secs(60);

/// A Pendulum checkpoint with room for every transition of the test (no ring wrap, so the
/// buffer's rows are the session's transitions in order).
fn served_checkpoint(dir: &Path) -> PathBuf {
    fs::create_dir_all(dir).unwrap();
    let run_file = dir.join("run.toml");
    fs::write(
        &run_file,
        "[train]\ntask = \"pendulum\"\nsteps = 300\nseed = 3\nlearning_starts = 100\n\
         eval_interval = 300\neval_episodes = 1\nlog_interval = 100\ncheckpoint_interval = 0\n\
         buffer_size = 50000\n\n[learner]\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\n\
         batch_size = 32\natoms = 5\n",
    )
    .unwrap();
    train_checkpoint(dir, &["--config".as_ref(), run_file.as_os_str()])
}

fn node_args(served: &Path, autosave: &Path) -> Vec<String> {
    [
        "--checkpoint".to_string(),
        served.display().to_string(),
        "--duration".into(),
        "300".into(),
        "--ros-args".into(),
        "-p".into(),
        format!("autosave_dir:={}", autosave.display()),
        "-p".into(),
        format!("autosave_transitions:={EVERY}"),
        "-p".into(),
        "autosave_seconds:=0.0".into(),
        "-p".into(),
        "resume:=true".into(),
    ]
    .to_vec()
}

/// Every record the session's log holds now, added to `all`; a number seen before must
/// hold the same record (a log is never rewritten).
fn gather(log: &WalFolder, origin: &str, all: &mut BTreeMap<u64, Logged>) {
    for l in log
        .read(origin)
        .expect("the log reads, a killed process's bag included")
    {
        if let Some(before) = all.get(&l.sequence) {
            assert_eq!(before, &l, "record {} changed", l.sequence);
        }
        all.insert(l.sequence, l);
    }
}

/// The (observation, next observation) pairs of consecutive steps of one episode in the
/// bridge's bag, as the learner's f32 bits.
fn bridge_pairs(bag: &Path) -> HashSet<(Vec<u32>, Vec<u32>)> {
    let reader = BagReader::open(bag).unwrap_or_else(|e| panic!("{}: {e}", bag.display()));
    let bits = |v: &[f64]| {
        v.iter()
            .map(|&x| (x as f32).to_bits())
            .collect::<Vec<u32>>()
    };
    let mut pairs = HashSet::new();
    let mut prev: Option<Observation> = None;
    for m in reader.messages(&["/sim_bridge/observation"]) {
        let o: Observation = m.decode().unwrap();
        if let Some(p) = &prev {
            if p.episode == o.episode && p.step + 1 == o.step {
                pairs.insert((bits(&p.observation), bits(&o.observation)));
            }
        }
        prev = Some(o);
    }
    pairs
}

/// The records a process's log line says it replayed at its start (0 without the line):
/// what it would have lost without the log.
fn replayed_records(log: &str) -> u64 {
    log.lines()
        .find_map(|l| {
            let (_, after) = l.split_once("write-ahead log: replayed events ")?;
            let (_, count) = after.split_once('(')?;
            count.split_whitespace().next()?.parse().ok()
        })
        .unwrap_or(0)
}

fn seed() -> u64 {
    std::env::var("EGTQC_WAL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(11)
}

#[test]
fn killed_ten_times_the_node_keeps_every_transition_it_handed_its_learner() {
    let started = Instant::now();
    let domain = test_domain_id(79);
    let tmp = scratch("wal");
    let dir = tmp.path();
    let served = served_checkpoint(&dir.join("served"));
    let served_meta = checkpoint::load_meta(&served).unwrap();
    let origin = served_meta.model_checksum.clone();
    let autosave = dir.join("autosave");
    let log = WalFolder::of_autosave(&autosave);
    let bridge_bag = dir.join("bridge-bag");
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &[
            "--task",
            "pendulum",
            "--duration",
            "300",
            "--record",
            &bridge_bag.display().to_string(),
            "--ros-args",
            "-p",
            "real_time_factor:=4.0",
        ],
        domain,
        &dir.join("bridge"),
    );
    let args = node_args(&served, &autosave);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut rng = Rng::seed_from_u64(seed());
    let mut all = BTreeMap::new();
    let mut report = Vec::new();
    for kill in 0..KILLS {
        let logs = dir.join(format!("node-{kill}"));
        let mut node = Victim::spawn("egtqc_node", &args, &[], domain, &logs);
        assert!(
            node.wait_for_log(" on ROS domain ", 0, STARTUP),
            "process {kill} did not start:\n{}",
            node.logs()
        );
        let wait = Duration::from_millis(200 + (rng.next_u64() % 2300));
        std::thread::sleep(wait);
        let replayed = replayed_records(&node.logs());
        node.kill();
        let before = all.len();
        gather(&log, &origin, &mut all);
        report.push(format!(
            "process {kill}: replayed {replayed} records at its start, killed after {:.2} s \
             with {} new records logged",
            wait.as_secs_f64(),
            all.len() - before
        ));
    }
    // The last process ends cleanly and saves its learner and buffer.
    let node = NodeProcess::spawn("egtqc_node", &args, domain, &dir.join("last"));
    let t0 = Instant::now();
    while !node.logs().contains(" on ROS domain ") {
        assert!(t0.elapsed() < STARTUP, "last process:\n{}", node.logs());
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_secs(2));
    let exit = node.terminate(Duration::from_secs(60));
    assert!(exit.status.success(), "{exit:?}");
    let summary = exit.policy_summary();
    gather(&log, &origin, &mut all);
    let bridge_exit = bridge.terminate(Duration::from_secs(30));
    assert!(bridge_exit.status.success(), "{bridge_exit:?}");

    // The log: numbered 1.. with nothing missing but what a kill took between handing an
    // event over and logging it (counted).
    let last = *all.keys().last().expect("something was logged");
    let missing = last - all.len() as u64;
    assert!(
        missing <= KILLS as u64,
        "{missing} of {last} events never logged"
    );
    let logged: Vec<&Logged> = all.values().collect();
    let transitions: Vec<_> = logged
        .iter()
        .copied()
        .filter_map(Logged::transition)
        .collect();

    // The final checkpoint: the served experience, then every logged transition, in order.
    let saved = summary.saved_checkpoint.clone().expect("the exit save");
    let mut ckpt = checkpoint::load(&saved).unwrap();
    let online = ckpt.meta.online.clone().expect("online progress");
    assert_eq!(online.events, Some(last), "every event counted");
    assert_eq!(online.transitions, transitions.len() as u64);
    let memory = ckpt.take_memory().expect("a buffer");
    let buffer = memory.plain().expect("Pendulum: plain replay");
    let offset = served_meta.replay_len;
    assert_eq!(
        buffer.len(),
        offset + transitions.len(),
        "no transition lost, none twice"
    );
    for (i, t) in transitions.iter().enumerate() {
        let row = buffer.get(offset + i).unwrap();
        assert_eq!(
            (row.obs, row.action, row.reward, row.next_obs),
            (&t.obs[..], &t.action[..], t.reward, &t.next_obs[..]),
            "row {}",
            offset + i
        );
    }

    // No transition spans a kill: each pairs two consecutive steps of the bridge.
    let pairs = bridge_pairs(&bridge_bag.join("sim_bridge"));
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    for t in &transitions {
        assert!(
            pairs.contains(&(bits(&t.obs), bits(&t.next_obs))),
            "a transition that is no step of the bridge: {t:?}"
        );
    }
    let replayed = summary.learner.autosave.replayed_events;
    eprintln!(
        "write-ahead log: {KILLS} kills (seed {}), {last} events, {} transitions kept of the \
         bridge's {} steps, {missing} never logged, the last process replayed {replayed}; \
         {:.1} s\n  {}",
        seed(),
        transitions.len(),
        pairs.len(),
        started.elapsed().as_secs_f64(),
        report.join("\n  ")
    );
}
