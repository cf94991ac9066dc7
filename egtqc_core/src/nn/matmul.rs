//! Bounds-checked strided matrix views and one safe entry point to the `gemm` kernels.
//!
//! The networks keep every layer of every ensemble member inside flat buffers, so the matrices
//! they multiply are strided sub-views (a member's columns of a shared activation buffer, a
//! transposed weight block). Checking each view against its slice once here keeps all the
//! `unsafe` of the project in this file.
#![allow(unsafe_code)] // see the SAFETY comments on each block

use gemm_common::Parallelism;
use num_traits::Float;

/// The element types with a GEMM kernel: f32 (the learner) and, with the `f64-kernels`
/// feature, f64 (the gradient checks).
///
/// The kernels come from `gemm-f32` / `gemm-f64` directly rather than through the `gemm`
/// façade, which would also compile the f16 and complex kernels nobody here uses (a large
/// share of the release build). The façade's only work before dispatching, for non-negative
/// strides, is the transpose in [`gemm_single`], so the products are bit-identical.
pub trait Element: Float + 'static {
    /// `dst := dst·read_dst + lhs·rhs` (alpha = beta = 1), strides in elements.
    ///
    /// # Safety
    /// The pointers and strides must describe matrices inside live allocations, and `dst`
    /// must not overlap `lhs` or `rhs`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn kernel(
        m: usize,
        n: usize,
        k: usize,
        dst: *mut Self,
        dst_cs: isize,
        dst_rs: isize,
        read_dst: bool,
        lhs: *const Self,
        lhs_cs: isize,
        lhs_rs: isize,
        rhs: *const Self,
        rhs_cs: isize,
        rhs_rs: isize,
    );
}

macro_rules! element {
    ($t:ident, $krate:ident) => {
        impl Element for $t {
            unsafe fn kernel(
                m: usize,
                n: usize,
                k: usize,
                dst: *mut Self,
                dst_cs: isize,
                dst_rs: isize,
                read_dst: bool,
                lhs: *const Self,
                lhs_cs: isize,
                lhs_rs: isize,
                rhs: *const Self,
                rhs_cs: isize,
                rhs_rs: isize,
            ) {
                // SAFETY: forwarded from the caller's contract.
                unsafe {
                    $krate::gemm::$t::get_gemm_fn()(
                        m,
                        n,
                        k,
                        dst,
                        dst_cs,
                        dst_rs,
                        read_dst,
                        lhs,
                        lhs_cs,
                        lhs_rs,
                        rhs,
                        rhs_cs,
                        rhs_rs,
                        1.0,
                        1.0,
                        false,
                        false,
                        false,
                        Parallelism::None,
                    )
                }
            }
        }
    };
}
element!(f32, gemm_f32);
#[cfg(feature = "f64-kernels")]
element!(f64, gemm_f64);

/// The class of `gemm` micro-kernels the matrix products run on here: runs are bit-identical
/// only within one class (the kernels sum in different orders), so run summaries record it.
///
/// It repeats the dispatch of gemm-common 0.19's `init_gemm_fn` (built with its `x86-v4`
/// feature, see the workspace's Cargo.toml): on x86 the AVX-512 kernels when the CPU has
/// `avx512f`, else the `fma` module — which runs on pulp's `V3`, x86-64-v3's AVX2 and FMA —
/// when it has `fma`, else the scalar ones; NEON on aarch64, simd128 on wasm32. (`gemm` also
/// picks its cache blocking from the CPU's caches, which this does not name; the summary's CPU
/// model does.)
pub fn kernel_class() -> &'static str {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            "x86-64-v4 (AVX-512)"
        } else if std::arch::is_x86_feature_detected!("fma") {
            "x86-64-v3 (AVX2, FMA)"
        } else {
            "scalar"
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        if std::arch::is_aarch64_feature_detected!("neon") {
            "aarch64 (NEON)"
        } else {
            "scalar"
        }
    }
    #[cfg(target_arch = "wasm32")]
    {
        if cfg!(target_feature = "simd128") {
            "wasm32 (simd128)"
        } else {
            "scalar"
        }
    }
    #[cfg(not(any(
        target_arch = "x86",
        target_arch = "x86_64",
        target_arch = "aarch64",
        target_arch = "wasm32"
    )))]
    {
        "scalar"
    }
}

/// A read-only `rows × cols` matrix inside a slice: element (i, j) is `data[i*rs + j*cs]`.
#[derive(Debug)]
pub struct View<'a, T = f32> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<T> Clone for View<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for View<'_, T> {}

/// A writable `rows × cols` matrix inside a slice.
#[derive(Debug)]
pub struct ViewMut<'a, T = f32> {
    data: &'a mut [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

fn check_extent(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) {
    if rows > 0 && cols > 0 {
        let last = (rows - 1) * rs + (cols - 1) * cs;
        assert!(
            last < len,
            "matrix view {rows}x{cols} (strides {rs},{cs}) exceeds a buffer of {len}"
        );
    }
}

impl<'a, T> View<'a, T> {
    /// A general strided view. Panics if it reaches outside `data`.
    pub fn new(data: &'a [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        check_extent(data.len(), rows, cols, rs, cs);
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// A dense row-major `rows × cols` view of the start of `data`.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }

    /// The transpose, without copying.
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }

    /// Rows of the view.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of the view.
    pub fn cols(&self) -> usize {
        self.cols
    }
}

impl<'a, T> ViewMut<'a, T> {
    /// A general strided writable view. Panics if it reaches outside `data`.
    pub fn new(data: &'a mut [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        check_extent(data.len(), rows, cols, rs, cs);
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// A dense row-major `rows × cols` writable view of the start of `data`.
    pub fn row_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
}

/// `dst = a · b` (or `dst += a · b` when `accumulate`), for `f32` (training) or `f64` (the
/// gradient-check path), on the calling thread.
///
/// The products of a TQC update are small (256 rows), so the learner parallelises over
/// minibatch shards instead of inside each product.
///
/// Panics on mismatched shapes; views were already checked against their buffers, and
/// `dst` cannot alias `a` or `b` because it is borrowed mutably.
pub fn matmul<T: Element>(dst: ViewMut<'_, T>, a: View<'_, T>, b: View<'_, T>, accumulate: bool) {
    assert_eq!(a.cols, b.rows, "inner dimensions differ");
    assert_eq!(dst.rows, a.rows, "output rows differ");
    assert_eq!(dst.cols, b.cols, "output columns differ");
    gemm_single(dst, a, b, accumulate);
}

fn gemm_single<T: Element>(dst: ViewMut<'_, T>, a: View<'_, T>, b: View<'_, T>, accumulate: bool) {
    let (m, n, k) = (dst.rows, dst.cols, a.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                for j in 0..n {
                    dst.data[i * dst.rs + j * dst.cs] = T::zero();
                }
            }
        }
        return;
    }
    // The microkernels prefer a column-major destination: compute the transposed product
    // (dstᵀ = bᵀ·aᵀ) when dst is row-major, as the `gemm` façade does.
    let (m, n, d_cs, d_rs, l, l_cs, l_rs, r, r_cs, r_rs) = if dst.cs < dst.rs {
        (n, m, dst.rs, dst.cs, b.data, b.rs, b.cs, a.data, a.rs, a.cs)
    } else {
        (m, n, dst.cs, dst.rs, a.data, a.cs, a.rs, b.data, b.cs, b.rs)
    };
    // SAFETY: every view was checked to lie inside its slice (check_extent), shapes agree
    // (asserted by `matmul`), strides are non-negative, and `dst` is a unique borrow so it
    // does not overlap `a` or `b`.
    unsafe {
        T::kernel(
            m,
            n,
            k,
            dst.data.as_mut_ptr(),
            d_cs as isize,
            d_rs as isize,
            accumulate,
            l.as_ptr(),
            l_cs as isize,
            l_rs as isize,
            r.as_ptr(),
            r_cs as isize,
            r_rs as isize,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: View<'_>, b: View<'_>) -> Vec<f32> {
        let mut out = vec![0.0; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                let mut s = 0.0f64;
                for k in 0..a.cols {
                    s += a.data[i * a.rs + k * a.cs] as f64 * b.data[k * b.rs + j * b.cs] as f64;
                }
                out[i * b.cols + j] = s as f32;
            }
        }
        out
    }

    #[test]
    fn strided_and_transposed_products_match_naive() {
        let a: Vec<f32> = (0..6 * 9).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..5 * 7).map(|i| (i as f32 * 0.11).cos()).collect();
        // a: columns 2..7 of a 6x9 matrix; b: transpose of a 7x5 matrix.
        let av = View::new(&a[2..], 6, 5, 9, 1);
        let bv = View::row_major(&b, 7, 5).t().t().t();
        assert_eq!((bv.rows(), bv.cols()), (5, 7));
        let mut out = vec![1.0; 6 * 7];
        matmul(ViewMut::row_major(&mut out, 6, 7), av, bv, false);
        let want = naive(av, bv);
        for (o, w) in out.iter().zip(&want) {
            assert!((o - w).abs() < 1e-5, "{o} vs {w}");
        }
        // Accumulating adds the product again.
        matmul(ViewMut::row_major(&mut out, 6, 7), av, bv, true);
        for (o, w) in out.iter().zip(&want) {
            assert!((o - 2.0 * w).abs() < 1e-5);
        }
    }

    #[test]
    #[should_panic(expected = "exceeds a buffer")]
    fn views_outside_their_buffer_are_refused() {
        let a = vec![0.0; 10];
        let _ = View::new(&a, 3, 4, 4, 1);
    }
}
