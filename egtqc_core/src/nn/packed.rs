//! The forward pass's linear layers with weights packed once per parameter change and the
//! bias (and ReLU) applied as each output tile is stored.
//!
//! Why: `gemm` packs a forward product's `(out, in)` weight operand on every call (≈5–7 % of
//! an update, twice per weight version and once per shard) and the bias and ReLU were separate
//! passes over every layer's output. Here an [`Ensemble`](super::Ensemble) packs its weights
//! when a forward pass first needs them after a change, every shard reads that one copy, and
//! the store adds the bias.
//!
//! **Bit-identical to `gemm`.** For the products this module takes, `gemm` runs its
//! main micro-kernels, which give every output element one fused multiply-add chain over `k`
//! in order, starting from +0 and stored as is (`read_dst = false`, a single depth block for
//! `k ≤ 512`); the bias was then added (`y + b`) and the ReLU taken (`max(·, 0)`). The tile
//! below does exactly those operations per element, so the learner's numbers — and with them
//! every committed run — do not change. [`applies`] lists the shapes for which that holds;
//! everything else (one-row inference, tiny products, deep `k`) keeps the `gemm` path.
//!
//! x86-64 with AVX2 and FMA only (the build's target CPU); on a CPU with AVX-512, `gemm`'s
//! 512-bit kernels are kept, since this 256-bit tile has not been measured against them.
#![allow(unsafe_code)] // see the SAFETY comments on each block

/// Outputs per packed panel: two 256-bit vectors of f32.
const PANEL: usize = 16;
/// Batch rows per register tile (12 accumulators, as `gemm`'s 16×6 AVX2 kernel).
const ROWS: usize = 6;

/// One `(out, k)` weight matrix in panels of [`PANEL`] outputs: panel `p` holds, for each
/// `j < k`, the weights `W[16p .. 16p + 16, j]` side by side (zero past `out`).
#[derive(Clone, Debug)]
pub struct PackedMatrix {
    data: Vec<f32>,
    out: usize,
    k: usize,
}

impl PackedMatrix {
    /// Packs a row-major `(out, k)` matrix.
    pub fn pack(w: &[f32], out: usize, k: usize) -> Self {
        let mut packed = Self {
            data: vec![0.0; out.div_ceil(PANEL) * k * PANEL],
            out,
            k,
        };
        packed.repack(w);
        packed
    }

    /// Packs new values of the same shape into this buffer (no allocation).
    pub fn repack(&mut self, w: &[f32]) {
        let (out, k) = (self.out, self.k);
        assert_eq!(w.len(), out * k, "weight matrix size");
        for (p, panel) in self.data.chunks_exact_mut(k * PANEL).enumerate() {
            let first = p * PANEL;
            let lanes = PANEL.min(out - first);
            // A row is read in order; its values land 16 apart inside the panel (in L1).
            for (lane, row) in w[first * k..(first + lanes) * k]
                .chunks_exact(k)
                .enumerate()
            {
                for (dst, &v) in panel.chunks_exact_mut(PANEL).zip(row) {
                    dst[lane] = v;
                }
            }
        }
    }

    /// Output rows of the packed matrix.
    pub fn out(&self) -> usize {
        self.out
    }

    /// Inner dimension.
    pub fn k(&self) -> usize {
        self.k
    }
}

/// Whether the fused path takes a forward product of `rows` inputs through an `(out, k)`
/// layer: exactly the shapes for which `gemm` would run its main micro-kernels in one depth
/// block (see the module docs), on a CPU where it would pick the same 256-bit kernels.
pub fn applies(rows: usize, out: usize, k: usize) -> bool {
    // gemm's horizontal (dot-product) kernels take m·n ≤ 256 with both operands contiguous
    // along k, its vector kernels k ≤ 2 and one-row or one-column products; depth is split in
    // blocks of at most 512.
    available() && rows > 1 && out > 1 && rows * out > 256 && k > 2 && k <= 512
}

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
fn available() -> bool {
    use std::sync::OnceLock;
    static NO_AVX512: OnceLock<bool> = OnceLock::new();
    *NO_AVX512.get_or_init(|| !std::arch::is_x86_feature_detected!("avx512f"))
}

#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
)))]
fn available() -> bool {
    false
}

/// A row-major `rows × cols` block inside a slice, rows `stride` apart.
#[derive(Clone, Copy, Debug)]
pub struct Rows {
    /// Rows of the block.
    pub rows: usize,
    /// Elements between the starts of consecutive rows.
    pub stride: usize,
}

impl Rows {
    fn check(&self, len: usize, cols: usize, what: &str) {
        if self.rows > 0 {
            assert!(self.stride >= cols, "{what}: row stride below the width");
            assert!(
                (self.rows - 1) * self.stride + cols <= len,
                "{what}: {} rows of {cols} (stride {}) exceed a buffer of {len}",
                self.rows,
                self.stride
            );
        }
    }
}

/// `y = x · Wᵀ + bias`, then `max(y, 0)` when `relu`: `x` is `rows × k`, `y` `rows × out`,
/// both row-major with the strides in `x_rows` / `y_rows`. Panics on shapes that do not fit
/// their buffers or a call that [`applies`] refuses.
pub fn linear(
    x: &[f32],
    x_rows: Rows,
    w: &PackedMatrix,
    bias: &[f32],
    relu: bool,
    y: &mut [f32],
    y_rows: Rows,
) {
    let (rows, out, k) = (x_rows.rows, w.out, w.k);
    assert!(
        applies(rows, out, k),
        "fused linear on an unsupported shape"
    );
    assert_eq!(y_rows.rows, rows, "output rows differ");
    assert_eq!(bias.len(), out, "bias length");
    x_rows.check(x.len(), k, "input");
    y_rows.check(y.len(), out, "output");
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ))]
    // SAFETY: the views were checked against their slices just above, the packed matrix holds
    // `out.div_ceil(16)` panels of `k × 16` values, and the target features the kernel uses are
    // enabled for the whole build (the cfg on this block).
    unsafe {
        avx2::linear(x.as_ptr(), x_rows, w, bias, relu, y.as_mut_ptr(), y_rows)
    };
}

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{PackedMatrix, Rows, PANEL, ROWS};

    /// # Safety
    /// `x` and `y` must hold the blocks `x_rows` / `y_rows` describe (`k` and `w.out`
    /// columns), and the CPU must have AVX2 and FMA.
    pub(super) unsafe fn linear(
        x: *const f32,
        x_rows: Rows,
        w: &PackedMatrix,
        bias: &[f32],
        relu: bool,
        y: *mut f32,
        y_rows: Rows,
    ) {
        let (rows, out, k) = (x_rows.rows, w.out, w.k);
        for (p, panel) in w.data.chunks_exact(k * PANEL).enumerate() {
            let o = p * PANEL;
            let cols = PANEL.min(out - o);
            let mut b = [0.0f32; PANEL];
            b[..cols].copy_from_slice(&bias[o..o + cols]);
            let store = Store {
                bias: [
                    _mm256_loadu_ps(b.as_ptr()),
                    _mm256_loadu_ps(b.as_ptr().add(8)),
                ],
                relu,
                cols,
            };
            let mut r = 0;
            while r + ROWS <= rows {
                let acc = tile::<ROWS>(k, panel.as_ptr(), x.add(r * x_rows.stride), x_rows.stride);
                store.rows(&acc, y.add(r * y_rows.stride + o), y_rows.stride);
                r += ROWS;
            }
            let xr = x.add(r * x_rows.stride);
            let yr = y.add(r * y_rows.stride + o);
            let (xs, ys) = (x_rows.stride, y_rows.stride);
            match rows - r {
                0 => {}
                1 => store.rows(&tile::<1>(k, panel.as_ptr(), xr, xs), yr, ys),
                2 => store.rows(&tile::<2>(k, panel.as_ptr(), xr, xs), yr, ys),
                3 => store.rows(&tile::<3>(k, panel.as_ptr(), xr, xs), yr, ys),
                4 => store.rows(&tile::<4>(k, panel.as_ptr(), xr, xs), yr, ys),
                _ => store.rows(&tile::<5>(k, panel.as_ptr(), xr, xs), yr, ys),
            }
        }
    }

    /// `R` rows × 16 outputs of `x · Wᵀ`: per element one FMA chain over `k` in order from
    /// +0, as `gemm`'s kernels (`fma(w, x, acc)`; the product is commutative).
    #[inline(always)]
    unsafe fn tile<const R: usize>(
        k: usize,
        panel: *const f32,
        x: *const f32,
        x_stride: usize,
    ) -> [[__m256; 2]; R] {
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        for j in 0..k {
            let w0 = _mm256_loadu_ps(panel.add(j * PANEL));
            let w1 = _mm256_loadu_ps(panel.add(j * PANEL + 8));
            for (i, a) in acc.iter_mut().enumerate() {
                let xv = _mm256_broadcast_ss(&*x.add(i * x_stride + j));
                a[0] = _mm256_fmadd_ps(w0, xv, a[0]);
                a[1] = _mm256_fmadd_ps(w1, xv, a[1]);
            }
        }
        acc
    }

    /// How a tile is written: `+ bias`, the optional ReLU, and the panel's live columns.
    struct Store {
        bias: [__m256; 2],
        relu: bool,
        cols: usize,
    }

    impl Store {
        #[inline(always)]
        unsafe fn rows<const R: usize>(&self, acc: &[[__m256; 2]; R], y: *mut f32, stride: usize) {
            let zero = _mm256_setzero_ps();
            for (i, a) in acc.iter().enumerate() {
                let mut v = [
                    _mm256_add_ps(a[0], self.bias[0]),
                    _mm256_add_ps(a[1], self.bias[1]),
                ];
                if self.relu {
                    v = [_mm256_max_ps(v[0], zero), _mm256_max_ps(v[1], zero)];
                }
                let dst = y.add(i * stride);
                if self.cols == PANEL {
                    _mm256_storeu_ps(dst, v[0]);
                    _mm256_storeu_ps(dst.add(8), v[1]);
                } else {
                    let mut buf = [0.0f32; PANEL];
                    _mm256_storeu_ps(buf.as_mut_ptr(), v[0]);
                    _mm256_storeu_ps(buf.as_mut_ptr().add(8), v[1]);
                    std::ptr::copy_nonoverlapping(buf.as_ptr(), dst, self.cols);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::matmul::{matmul, View, ViewMut};

    /// The reference: `gemm` through `matmul`, then the bias and ReLU passes the ensemble used
    /// before this module.
    fn reference(x: &[f32], rows: usize, k: usize, w: &[f32], out: usize, b: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; rows * out];
        matmul(
            ViewMut::row_major(&mut y, rows, out),
            View::row_major(x, rows, k),
            View::row_major(w, out, k).t(),
            false,
        );
        for row in y.chunks_exact_mut(out) {
            for (v, &bi) in row.iter_mut().zip(b) {
                *v = (*v + bi).max(0.0);
            }
        }
        y
    }

    #[test]
    fn fused_layers_match_gemm_bit_for_bit() {
        if !available() {
            return; // nothing to compare: the ensemble keeps the gemm path here
        }
        let mut rng = crate::rng::Rng::seed_from_u64(7);
        // The learner's shapes (shard and batch rows, every layer) and ragged edges.
        for &(rows, k, out) in &[
            (128, 14, 512),
            (256, 256, 256),
            (128, 256, 25),
            (256, 11, 256),
            (128, 256, 12),
            (7, 30, 300),
            (45, 3, 17),
            (97, 512, 33),
        ] {
            let x: Vec<f32> = (0..rows * k).map(|_| rng.normal() as f32).collect();
            let w: Vec<f32> = (0..out * k).map(|_| rng.normal() as f32 * 0.1).collect();
            let b: Vec<f32> = (0..out).map(|_| rng.normal() as f32 * 0.1).collect();
            let want = reference(&x, rows, k, &w, out, &b);
            let mut got = vec![f32::NAN; rows * out];
            let packed = PackedMatrix::pack(&w, out, k);
            let r = |stride| Rows { rows, stride };
            linear(&x, r(k), &packed, &b, true, &mut got, r(out));
            let same = got
                .iter()
                .zip(&want)
                .all(|(g, w)| g.to_bits() == w.to_bits());
            assert!(same, "rows {rows}, k {k}, out {out}");
        }
    }

    #[test]
    fn strided_rows_leave_the_gaps_alone() {
        if !available() {
            return;
        }
        let (rows, k, out) = (20, 9, 40);
        let x: Vec<f32> = (0..rows * (k + 3))
            .map(|i| (i as f32 * 0.31).sin())
            .collect();
        let w: Vec<f32> = (0..out * k).map(|i| (i as f32 * 0.17).cos()).collect();
        let b = vec![0.5; out];
        let mut y = vec![-7.0; rows * (out + 5)];
        let packed = PackedMatrix::pack(&w, out, k);
        let xr = Rows {
            rows,
            stride: k + 3,
        };
        let yr = Rows {
            rows,
            stride: out + 5,
        };
        linear(&x, xr, &packed, &b, false, &mut y, yr);
        for r in 0..rows {
            for o in 0..out {
                let z: f32 = (0..k)
                    .map(|j| x[r * (k + 3) + j] * w[o * k + j])
                    .sum::<f32>()
                    + 0.5;
                assert!((y[r * (out + 5) + o] - z).abs() < 1e-4);
            }
            assert!(y[r * (out + 5) + out..(r + 1) * (out + 5)]
                .iter()
                .all(|&v| v == -7.0));
        }
    }

    #[test]
    fn shapes_gemm_treats_differently_are_refused() {
        assert!(!applies(1, 256, 256), "one-row inference");
        assert!(!applies(8, 25, 256), "m·n ≤ 256: gemm's horizontal kernels");
        assert!(!applies(256, 256, 2), "k ≤ 2");
        assert!(!applies(256, 256, 513), "two depth blocks");
    }
}
