//! [`Counting`], the global allocator of the fuzz test binaries: while a thread has armed it
//! (see [`Armed`]), it records that thread's largest single allocation and the peak of the
//! bytes it allocated and did not free, so a case that lets a claimed length drive an
//! allocation fails its check instead of passing unnoticed.
//!
//! Install it in a test binary with
//! `#[global_allocator] static A: egtqc_fuzz::alloc::Counting = egtqc_fuzz::alloc::Counting;`.
//! Without it installed, the figures read 0 and [`Campaign`](crate::Campaign) skips the
//! allocation check (it says so in its report).
//!
//! Past [`HARD_CAP`] (single allocation or live growth) an armed thread's request is refused,
//! which aborts the test binary: a decoder asking for that much on a fuzz input has a defect,
//! and letting it proceed could push the shared host into swap or the OOM killer.
//!
//! This module holds the crate's only `unsafe`: the `GlobalAlloc` impl, which forwards every
//! call to the system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Requests beyond this (one allocation, or the live growth of an armed thread) are refused.
pub const HARD_CAP: usize = 1 << 30;

/// Longest target name [`set_context`] keeps for the refusal message.
const NAME_LEN: usize = 96;

thread_local! {
    // `const` initialisers without destructors: reading them never allocates, so the
    // allocator may touch them.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
    static INSTALLED: Cell<bool> = const { Cell::new(false) };
    static CONTEXT: Cell<([u8; NAME_LEN], usize, usize)> = const { Cell::new(([0; NAME_LEN], 0, 0)) };
}

/// Names the case this thread runs, for the message printed when a request is refused (the
/// process aborts then, so the runner cannot report it).
pub fn set_context(target: &str, case: usize) {
    let mut name = [0u8; NAME_LEN];
    let n = target.len().min(NAME_LEN);
    name[..n].copy_from_slice(&target.as_bytes()[..n]);
    let _ = CONTEXT.try_with(|c| c.set((name, n, case)));
}

/// Writes what is being refused to stderr without allocating: the digits are formatted on
/// the stack and stderr is unbuffered.
fn report_refusal(size: usize) {
    use std::io::Write as _;
    fn digits(mut n: usize, out: &mut [u8; 20]) -> &[u8] {
        let mut i = out.len();
        loop {
            i -= 1;
            out[i] = b'0' + (n % 10) as u8;
            n /= 10;
            if n == 0 {
                return &out[i..];
            }
        }
    }
    let (name, len, case) = CONTEXT.try_with(Cell::get).unwrap_or(([0; NAME_LEN], 0, 0));
    let (mut a, mut b) = ([0u8; 20], [0u8; 20]);
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(b"\negtqc-fuzz: refusing an allocation of ");
    let _ = err.write_all(digits(size, &mut a));
    let _ = err.write_all(b" bytes in target ");
    let _ = err.write_all(&name[..len]);
    let _ = err.write_all(b", case ");
    let _ = err.write_all(digits(case, &mut b));
    let _ =
        err.write_all(b" (if the process aborts now, rerun that case alone: EGTQC_FUZZ_CASE)\n");
}

/// The counting allocator (see the module docs).
pub struct Counting;

/// Notes an allocation of `size` bytes; false when it must be refused.
fn note_alloc(size: usize) -> bool {
    let _ = INSTALLED.try_with(|i| i.set(true));
    if !ARMED.try_with(Cell::get).unwrap_or(false) {
        return true;
    }
    let live = LIVE
        .try_with(Cell::get)
        .unwrap_or(0)
        .saturating_add(size as isize);
    if size > HARD_CAP || live > HARD_CAP as isize {
        // Disarm first: the message and the abort that follow must not be refused too.
        let _ = ARMED.try_with(|a| a.set(false));
        report_refusal(size);
        return false;
    }
    let _ = LARGEST.try_with(|m| m.set(m.get().max(size)));
    let _ = LIVE.try_with(|l| l.set(live));
    let _ = PEAK.try_with(|p| p.set(p.get().max(live)));
    true
}

fn note_free(size: usize) {
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = LIVE.try_with(|l| l.set(l.get().saturating_sub(size as isize)));
    }
}

// SAFETY: every request is forwarded unchanged to the system allocator, which upholds the
// `GlobalAlloc` contract, or refused with a null pointer, which the contract allows. The
// bookkeeping only touches `const` thread-locals without destructors, which never allocate
// (so it cannot recurse into this allocator).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !note_alloc(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded from our caller's contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !note_alloc(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded from our caller's contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note_free(layout.size());
        // SAFETY: `ptr` came from `System` through this allocator, with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if !note_alloc(new_size) {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded from our caller's contract.
        let out = unsafe { System.realloc(ptr, layout, new_size) };
        if out.is_null() {
            note_free(new_size);
        } else {
            note_free(layout.size());
        }
        out
    }
}

/// What one armed stretch of a thread allocated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Usage {
    /// The largest single allocation (or reallocation target), bytes.
    pub largest: usize,
    /// The peak of bytes allocated and not yet freed, bytes.
    pub peak: usize,
}

/// Measures the current thread's allocations from [`Armed::new`] to [`Armed::finish`].
#[derive(Debug)]
pub struct Armed(());

impl Armed {
    /// Starts measuring on this thread.
    pub fn new() -> Self {
        LARGEST.with(|m| m.set(0));
        LIVE.with(|l| l.set(0));
        PEAK.with(|p| p.set(0));
        ARMED.with(|a| a.set(true));
        Armed(())
    }

    /// Stops measuring and returns what was allocated.
    pub fn finish(self) -> Usage {
        ARMED.with(|a| a.set(false));
        Usage {
            largest: LARGEST.with(Cell::get),
            peak: PEAK.with(Cell::get).max(0) as usize,
        }
    }
}

impl Default for Armed {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for Armed {
    fn drop(&mut self) {
        ARMED.with(|a| a.set(false));
    }
}

/// Whether [`Counting`] is this binary's global allocator (it has seen an allocation).
pub fn installed() -> bool {
    // Any allocation through `Counting` sets the flag; make one on this thread.
    drop(std::hint::black_box(Box::new(0u8)));
    INSTALLED.with(Cell::get)
}
