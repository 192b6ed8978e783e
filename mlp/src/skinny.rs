//! f32 products with a dimension under 8 (a net's 1- and 4-wide output layers) on AVX2 + FMA,
//! with no packing. Blocked kernels pad such a product to their register block and pack the big
//! operand first: in a learner's update the output layers' forward, weight-gradient and
//! input-gradient products each copied a whole batch × width matrix to compute a GEMV (12 % of a
//! Push DDPG update on a Zen 4, more than their arithmetic). Here each streams its operands once:
//! that update (3 × 128, batch 1024, 1 thread) went from 5.14 to 4.66 ms with bf16 products and
//! from 8.95 to 8.45 ms with f32 (results/benchmarks/2026-12-22-zen4-1ea21be-learner-skinny/learner-skinny-zen4.txt).
//!
//! Two shapes, both with fixed per-element orders of the sums, so a row's result does not depend
//! on how many rows the product has (an actor's batch-1 forward gives a training forward's bits):
//! - **dots** (`n` < 8, A's rows and B's columns contiguous: the forward product of an output
//!   layer): each C element is one dot product, in 8 lanes and then a fixed tree and tail;
//! - **rows** (`m` or `k` < 8, B's and C's rows contiguous: an output layer's weight gradient and
//!   input gradient): each C row is a sum over p of A's elements times B's rows, one FMA per p in
//!   order.

/// Below this a dimension counts as skinny: the AVX2 kernel's `worth_it` starts at 8 columns.
const SKINNY: usize = 8;
/// Columns of C a rows-product keeps in registers per pass (two 8-lane registers).
const CHUNK: usize = 16;
/// Rows of C a rows-product keeps in registers per pass.
const GROUP: usize = 4;

/// Which of the two shapes a product has, if either.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Shape {
    Dots,
    Rows,
}

/// The shape this product runs as here, or None for the blocked kernels. Not a function of `m`
/// for dots, which are checked first: a forward product is dots or not whatever its batch.
pub(crate) fn shape<T>(p: &crate::Product<T>) -> Option<Shape> {
    let (m, k, n) = p.dims();
    if n < SKINNY && p.a.cs == 1 && p.b.rs == 1 {
        Some(Shape::Dots)
    } else if (m < SKINNY || k < SKINNY) && p.b.cs == 1 && p.c.cs == 1 {
        Some(Shape::Rows)
    } else {
        None
    }
}

/// Whether this CPU has AVX2 and FMA.
pub fn available() -> bool {
    crate::avx2::available()
}

/// `product` (beta = 0: C is not read): the skinny shapes here, any other on matrixmultiply. The
/// packs are unused; the signature is the f32 kernels' so the same tests run it.
///
/// # Safety
/// [`available`] must be true; `product`'s views must describe matrices inside live
/// allocations, and C must not alias A or B.
#[cfg(target_arch = "x86_64")]
pub unsafe fn gemm_f32(_packs: &mut crate::blocked::Packs, product: &crate::Product<f32>) {
    let n = product.b.cols;
    let p = Product::of(product);
    // SAFETY: the caller's contract; AVX2 + FMA available.
    unsafe {
        match shape(product) {
            Some(Shape::Dots) => match n {
                1 => simd::dots::<1>(&p),
                2 => simd::dots::<2>(&p),
                3 => simd::dots::<3>(&p),
                4 => simd::dots::<4>(&p),
                5 => simd::dots::<5>(&p),
                6 => simd::dots::<6>(&p),
                7 => simd::dots::<7>(&p),
                _ => {}
            },
            Some(Shape::Rows) => simd::rows(&p),
            None => <f32 as crate::Scalar>::gemm(product),
        }
    }
}

/// One product's operands, flat: what the loops below read.
pub(crate) struct Product {
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub alpha: f32,
    pub a: *const f32,
    pub rsa: isize,
    pub csa: isize,
    pub b: *const f32,
    pub rsb: isize,
    pub csb: isize,
    pub beta: f32,
    pub c: *mut f32,
    pub rsc: isize,
    pub csc: isize,
}

impl Product {
    fn of(p: &crate::Product<f32>) -> Product {
        let (m, k, n) = p.dims();
        Product {
            m,
            k,
            n,
            alpha: p.alpha,
            a: p.a.ptr,
            rsa: p.a.rs,
            csa: p.a.cs,
            b: p.b.ptr,
            rsb: p.b.rs,
            csb: p.b.cs,
            beta: p.beta,
            c: p.c.ptr,
            rsc: p.c.rs,
            csc: p.c.cs,
        }
    }

    /// alpha·sum + beta·C[i, j] into C[i, j] (C not read when beta = 0).
    ///
    /// # Safety
    /// i < m, j < n.
    #[inline(always)]
    unsafe fn put(&self, i: usize, j: usize, sum: f32) {
        // SAFETY: inside C (caller).
        let at = unsafe { self.c.offset(i as isize * self.rsc + j as isize * self.csc) };
        unsafe {
            *at = if self.beta == 0.0 {
                self.alpha * sum
            } else {
                self.alpha * sum + self.beta * *at
            }
        };
    }

    /// A[i, p].
    ///
    /// # Safety
    /// i < m, p < k.
    #[inline(always)]
    unsafe fn a(&self, i: usize, p: usize) -> f32 {
        // SAFETY: inside A (caller).
        unsafe { *self.a.offset(i as isize * self.rsa + p as isize * self.csa) }
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    use super::{Product, CHUNK, GROUP};

    /// Sum of the 8 lanes in a fixed order: (0+4, 1+5, 2+6, 3+7), then pairs, then the two.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn lane_sum(v: __m256) -> f32 {
        let quad = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let pair = _mm_add_ps(quad, _mm_movehl_ps(quad, quad));
        _mm_cvtss_f32(_mm_add_ss(pair, _mm_shuffle_ps::<1>(pair, pair)))
    }

    /// Dots: C[i, j] = A's row i · B's column j, both contiguous in p; `N` = n columns, a
    /// constant so the N sums stay in registers.
    ///
    /// # Safety
    /// AVX2 + FMA; `p` describes live matrices with `csa == 1`, `rsb == 1`, `n == N`.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn dots<const N: usize>(p: &Product) {
        let whole = p.k / 8 * 8;
        for i in 0..p.m {
            // SAFETY: row i < m of A, k contiguous floats.
            let row = unsafe { p.a.offset(i as isize * p.rsa) };
            let mut acc = [_mm256_setzero_ps(); N];
            for q in (0..whole).step_by(8) {
                // SAFETY: q + 8 ≤ k.
                let x = unsafe { _mm256_loadu_ps(row.add(q)) };
                for (j, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: column j < n of B, rows q..q + 8 ≤ k.
                    let y = unsafe { _mm256_loadu_ps(p.b.offset(j as isize * p.csb).add(q)) };
                    *acc = _mm256_fmadd_ps(x, y, *acc);
                }
            }
            for (j, &acc) in acc.iter().enumerate() {
                // SAFETY: column j < n of B.
                let col = unsafe { p.b.offset(j as isize * p.csb) };
                let mut s = lane_sum(acc);
                for q in whole..p.k {
                    // SAFETY: q < k, inside row i of A and column j of B.
                    s = unsafe { (*row.add(q)).mul_add(*col.add(q), s) };
                }
                // SAFETY: i < m, j < n.
                unsafe { p.put(i, j, s) };
            }
        }
    }

    /// Rows: C's row i = Σ_p A[i, p] · B's row p, one FMA per p in order (m or k < 8), B's and
    /// C's rows contiguous. Up to GROUP rows share each pass over B's CHUNK columns.
    ///
    /// # Safety
    /// AVX2 + FMA; `p` describes live matrices with `csb == 1`, `csc == 1`.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn rows(p: &Product) {
        for i0 in (0..p.m).step_by(GROUP) {
            // SAFETY: rows i0.. of C and A exist (caller); GROUP rows or the last ones.
            unsafe {
                match (p.m - i0).min(GROUP) {
                    1 => group::<1>(p, i0),
                    2 => group::<2>(p, i0),
                    3 => group::<3>(p, i0),
                    _ => group::<GROUP>(p, i0),
                }
            }
        }
    }

    /// Rows i0..i0 + R of a rows-product (`R` a constant so the sums stay in registers).
    ///
    /// # Safety
    /// As [`rows`], with i0 + R ≤ m.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn group<const R: usize>(p: &Product, i0: usize) {
        let whole = p.n / CHUNK * CHUNK;
        for j0 in (0..whole).step_by(CHUNK) {
            let mut acc = [[_mm256_setzero_ps(); 2]; R];
            for q in 0..p.k {
                // SAFETY: row q < k of B, columns j0..j0 + 16 ≤ n.
                let (y0, y1) = unsafe {
                    let at = p.b.offset(q as isize * p.rsb).add(j0);
                    (_mm256_loadu_ps(at), _mm256_loadu_ps(at.add(8)))
                };
                for (r, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: row i0 + r < m, column q < k of A.
                    let x = _mm256_set1_ps(unsafe { p.a(i0 + r, q) });
                    acc[0] = _mm256_fmadd_ps(x, y0, acc[0]);
                    acc[1] = _mm256_fmadd_ps(x, y1, acc[1]);
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                // SAFETY: row i0 + r < m of C, columns j0..j0 + 16 ≤ n, contiguous.
                unsafe { store(p, i0 + r, j0, acc) };
            }
        }
        // Columns past the last whole chunk, element by element in the same order.
        for r in 0..R {
            for j in whole..p.n {
                let mut s = 0.0f32;
                for q in 0..p.k {
                    // SAFETY: row i0 + r < m and column q < k of A; row q, column j < n of B.
                    s = unsafe {
                        p.a(i0 + r, q)
                            .mul_add(*p.b.offset(q as isize * p.rsb).add(j), s)
                    };
                }
                // SAFETY: i0 + r < m, j < n.
                unsafe { p.put(i0 + r, j, s) };
            }
        }
    }

    /// C[i, j0..j0 + 16] = alpha·sums + beta·C (C not read when beta = 0).
    ///
    /// # Safety
    /// AVX2; those 16 contiguous elements of C exist.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn store(p: &Product, i: usize, j0: usize, acc: &[__m256; 2]) {
        let alpha = _mm256_set1_ps(p.alpha);
        let beta = _mm256_set1_ps(p.beta);
        for (h, &sum) in acc.iter().enumerate() {
            // SAFETY: inside row i of C (caller).
            unsafe {
                let at = p.c.offset(i as isize * p.rsc).add(j0 + 8 * h);
                let v = _mm256_mul_ps(alpha, sum);
                let v = if p.beta == 0.0 {
                    v
                } else {
                    _mm256_add_ps(v, _mm256_mul_ps(beta, _mm256_loadu_ps(at)))
                };
                _mm256_storeu_ps(at, v);
            }
        }
    }
}
