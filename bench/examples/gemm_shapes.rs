//! GFLOP/s of every GEMM shape in one TQC update on one thread, and a check that the two
//! weight layouts give the same bits (a development probe: `cargo run --release -p
//! egtqc_bench --example gemm_shapes`; any argument runs only the layout check).
use std::time::Instant;

use egtqc_core::nn::matmul::{matmul, View, ViewMut};

fn time(name: &str, m: usize, n: usize, k: usize, a_t: bool, b_t: bool) -> f64 {
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let av = if a_t {
        View::row_major(&a, k, m).t()
    } else {
        View::row_major(&a, m, k)
    };
    let bv = if b_t {
        View::row_major(&b, n, k).t()
    } else {
        View::row_major(&b, k, n)
    };
    let reps = (2e9 / (2.0 * (m * n * k) as f64)) as usize + 1;
    let mut best = 0.0f64;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..reps {
            matmul(ViewMut::row_major(&mut c, m, n), av, bv, false);
        }
        let g = 2.0 * (m * n * k * reps) as f64 / t.elapsed().as_secs_f64() / 1e9;
        best = best.max(g);
    }
    println!("{name:<28} m={m:<4} n={n:<4} k={k:<4} {best:7.1} GFLOP/s");
    best
}

fn main() {
    for (m, n, k) in [
        (256, 512, 14),
        (256, 256, 256),
        (256, 25, 256),
        (128, 256, 256),
        (256, 6, 256),
        (256, 256, 11),
        (128, 25, 256),
    ] {
        println!("agree {m} {n} {k}: {}", layouts_agree(m, n, k));
    }
    if std::env::args().len() > 1 {
        return;
    }
    for rows in [256usize, 128] {
        println!("rows {rows}");
        time("critic L0 fwd (N=2)", rows, 512, 14, false, true);
        time("critic L1 fwd", rows, 256, 256, false, true);
        time("critic L2 fwd", rows, 25, 256, false, true);
        time("critic dW2", 25, 256, rows, true, false);
        time("critic dX1", rows, 256, 25, false, false);
        time("critic dW1", 256, 256, rows, true, false);
        time("critic dX0", rows, 256, 256, false, false);
        time("critic dW0 (N=2)", 512, 14, rows, true, false);
        time("critic dXin (N=2)", rows, 14, 512, false, false);
        time("actor L0 fwd", rows, 256, 11, false, true);
        time("actor L2 fwd", rows, 6, 256, false, true);
    }
    time("square 256", 256, 256, 256, false, false);
    time("square 512", 512, 512, 512, false, false);
}

/// Whether X·Wᵀ with W (out×in) row-major equals X·M with M = Wᵀ stored (in×out) row-major, bit for bit.
#[allow(dead_code)]
pub fn layouts_agree(m: usize, n: usize, k: usize) -> bool {
    let x: Vec<f32> = (0..m * k).map(|i| ((i as f32) * 0.731).sin()).collect();
    let w: Vec<f32> = (0..n * k).map(|i| ((i as f32) * 0.377).cos()).collect();
    let mut wt = vec![0.0f32; k * n];
    for o in 0..n {
        for i in 0..k {
            wt[i * n + o] = w[o * k + i];
        }
    }
    let mut y1 = vec![0.0f32; m * n];
    let mut y2 = vec![0.0f32; m * n];
    matmul(
        ViewMut::row_major(&mut y1, m, n),
        View::row_major(&x, m, k),
        View::row_major(&w, n, k).t(),
        false,
    );
    matmul(
        ViewMut::row_major(&mut y2, m, n),
        View::row_major(&x, m, k),
        View::row_major(&wt, k, n),
        false,
    );
    y1.iter().zip(&y2).all(|(a, b)| a.to_bits() == b.to_bits())
}
