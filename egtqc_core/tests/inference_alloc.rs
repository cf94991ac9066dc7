//! A served request allocates nothing once warm: the deterministic action and the return
//! distribution of `Inference` are counted with a global allocator that tallies every
//! allocation of this test binary.
#![allow(unsafe_code)] // the counting allocator below

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use egtqc_core::inference::Inference;
use egtqc_core::rng::Rng;
use egtqc_core::{Learner, LearnerConfig};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator, which upholds the
// `GlobalAlloc` contract; the counter is a relaxed atomic with no other effect.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded from our caller's contract.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded from our caller's contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

#[test]
fn warm_requests_allocate_nothing() {
    let config = LearnerConfig::default();
    let kept = config.kept_atoms();
    let mut rng = Rng::seed_from_u64(1);
    let learner = Learner::new(config, 24, 6, &mut rng).unwrap();
    let mut inf = Inference::new(learner.actor(), learner.critic());
    let obs: Vec<f32> = (0..24).map(|i| (i as f32 * 0.3).sin()).collect();
    let mut unit = [0.0f32; 6];
    let mut sink = 0.0;
    let mut request = |inf: &mut Inference, rng: &mut Rng, deterministic: bool| {
        inf.act(learner.actor(), &obs, deterministic, rng, &mut unit);
        sink += inf.return_atoms(learner.critic(), &obs, &unit, kept)[0];
    };
    // Warm-up: the GEMM kernels size their thread-local packing buffers on first use.
    for _ in 0..3 {
        request(&mut inf, &mut rng, true);
        request(&mut inf, &mut rng, false);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for i in 0..200 {
        request(&mut inf, &mut rng, i % 2 == 0);
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(sink.is_finite());
    assert_eq!(
        after - before,
        0,
        "200 warm requests allocated {} times",
        after - before
    );
}
