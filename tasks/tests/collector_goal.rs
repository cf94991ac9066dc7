//! The collector on a goal task (fetch:reach, from `egtqc_tasks`): hindsight episodes stay whole
//! across copies, and a refused step stores nothing.

use egtqc_core::collector::{uniform_action, CollectError, Collector, Seen};
use egtqc_core::her::HerConfig;
use egtqc_core::memory::Memory;
use egtqc_core::rng::Rng;
use egtqc_tasks::Registry;

fn memory_for(c: &Collector, capacity: usize) -> Memory {
    Memory::new(
        capacity,
        c.spec().obs_dim,
        c.spec().act_dim(),
        c.goal_dim(),
        HerConfig::default(),
    )
}

#[test]
fn goal_episodes_stay_contiguous_across_copies() {
    let mut c = Collector::new(&Registry, "fetch:reach", 3).unwrap();
    let mut memory = memory_for(&c, 10_000);
    let mut rng = Rng::seed_from_u64(1);
    // Fetch episodes are 50 steps: two complete episodes per copy, then 10 steps pending.
    for _ in 0..110 {
        c.step(3, &mut rng, uniform_action, &mut memory).unwrap();
    }
    let Memory::Her(her) = &memory else {
        panic!("goal tasks store hindsight buffers")
    };
    assert_eq!((her.episodes(), her.len()), (6, 300));
    assert_eq!(her.in_progress_len(), 0, "pending steps wait in their copy");
    let snap = her.snapshot();
    for (e, rows) in snap.ep_t.chunks(50).enumerate() {
        let t: Vec<u32> = rows.to_vec();
        assert_eq!(
            t,
            (0..50).collect::<Vec<u32>>(),
            "episode {e} is contiguous"
        );
        let ids = &snap.ep_id[e * 50..(e + 1) * 50];
        assert!(ids.iter().all(|&id| id == ids[0]));
        let goals = &snap.desired_goal[e * 150..(e + 1) * 150];
        assert!(
            goals.chunks(3).all(|g| g == &goals[..3]),
            "episode {e} keeps one goal"
        );
    }
    assert!(!c.between_episodes());
}

#[test]
fn a_refused_step_stores_nothing_and_the_copy_starts_over() {
    let mut c = Collector::new(&Registry, "fetch:reach", 2).unwrap();
    let mut memory = memory_for(&c, 1_000);
    let mut rng = Rng::seed_from_u64(2);
    for _ in 0..20 {
        c.step(2, &mut rng, uniform_action, &mut memory).unwrap();
    }
    let nan = |seen: Seen<'_>, unit: &mut [f32], _: &mut Rng| {
        unit.fill(if seen.copy == 1 { f32::NAN } else { 0.0 });
    };
    let err = c.step(2, &mut rng, nan, &mut memory).unwrap_err();
    assert!(matches!(err, CollectError::Env(_)), "{err}");
    assert_eq!(memory.len(), 0);
    // The first copy's step was stored and its episode goes on; the second starts over.
    // 50 more rounds complete one episode each.
    assert!(!c.between_episodes());
    for _ in 0..50 {
        c.step(2, &mut rng, uniform_action, &mut memory).unwrap();
    }
    assert_eq!(memory.len(), 100);
}
