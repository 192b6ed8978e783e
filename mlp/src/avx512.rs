//! f32 GEMM on AVX-512 (Skylake-SP and later Xeons, Zen 4): the products and sums of
//! [`crate::Matmul::F32`], in another order than matrixmultiply's. matrixmultiply 0.3's AVX-512
//! kernel keeps a 16×16 block of C (16 registers) and packs both operands on every call; this one
//! keeps a 12×32 block in 24 registers and reads A in place, ~1.3× its GEMM rate at the learner's
//! shapes (batch × 256 × 256).
//!
//! The packing and blocking around it are [`crate::blocked`]'s, shared with the AVX2 kernel.

pub use crate::blocked::Packs;
use crate::blocked::{Block, Kernel, Out};

/// Rows of C one kernel call computes (one broadcast of A each per k).
const MR: usize = 12;
/// Columns of C one kernel call computes (two 16-lane registers).
const NR: usize = 32;
/// Rows of B (columns of A) per packed block: a 32-column panel of B is 16 KB, half of L1.
const KC: usize = 128;

/// Whether this CPU has AVX-512F (asked once, then cached by std).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether a product of this k × n B fills the kernel's registers well enough to pay for packing
/// (1-wide and 4-wide output layers stay on matrixmultiply). Not a function of m: whatever the
/// batch, a row's products then run on the same kernel in the same order, so an actor's batch-1
/// inference gives bit for bit what a training forward gives for that row.
pub(crate) fn worth_it(k: usize, n: usize) -> bool {
    k >= 8 && n >= NR / 2
}

/// C = alpha·A·B + beta·C in f32, the strided-matrix contract of `matrixmultiply::sgemm`;
/// beta = 0 means C is not read.
///
/// # Safety
/// [`available`] must be true; the pointers and strides must describe matrices inside live
/// allocations, and C must not alias A or B.
#[allow(clippy::too_many_arguments)]
#[cfg(target_arch = "x86_64")]
pub unsafe fn gemm_f32(
    packs: &mut Packs,
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: *const f32,
    rsa: isize,
    csa: isize,
    b: *const f32,
    rsb: isize,
    csb: isize,
    beta: f32,
    c: *mut f32,
    rsc: isize,
    csc: isize,
) {
    // SAFETY: the caller's contract, with AVX-512F available.
    unsafe {
        crate::blocked::gemm::<Avx512>(
            packs, m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc,
        )
    }
}

/// The 12 × 32 register block.
struct Avx512;

impl Kernel for Avx512 {
    const MR: usize = MR;
    const NR: usize = NR;
    const KC: usize = KC;

    unsafe fn block<const ROWS: bool>(
        block: &Block,
        a: *const f32,
        step: isize,
        b: &[f32],
        out: &Out,
    ) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the trait's contract, with AVX-512F available.
        unsafe {
            kernel::<ROWS>(block, a, step, b, out)
        }
    }
}

/// One MR × NR block of C from A's panel at `a` and B's packed panel `b` (`[kc][NR]`). A's
/// element (r, p) is at `a + r·step + p` when `ROWS` (row-major A), else at `a + p·step + r`
/// (a packed panel, or column-major A).
///
/// # Safety
/// AVX-512F must be available; `a` must hold MR rows × kc of A as described; `out` must
/// describe the caller's C.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel<const ROWS: bool>(
    block: &Block,
    a: *const f32,
    step: isize,
    b: &[f32],
    out: &Out,
) {
    use std::arch::x86_64::*;
    let Block {
        kc,
        alpha,
        beta,
        i0,
        j0,
    } = *block;
    debug_assert!(b.len() == kc * NR);
    let mut acc = [[_mm512_setzero_ps(); 2]; MR];
    let b = b.as_ptr();
    for p in 0..kc {
        // SAFETY: p < kc, so both reads lie inside the panel (length checked above).
        let (b0, b1) = unsafe {
            (
                _mm512_loadu_ps(b.add(p * NR)),
                _mm512_loadu_ps(b.add(p * NR + 16)),
            )
        };
        for (r, row) in acc.iter_mut().enumerate() {
            let at = if ROWS {
                r as isize * step + p as isize
            } else {
                p as isize * step + r as isize
            };
            // SAFETY: r < MR, p < kc: inside A's panel (caller).
            let x = _mm512_set1_ps(unsafe { *a.offset(at) });
            row[0] = _mm512_fmadd_ps(x, b0, row[0]);
            row[1] = _mm512_fmadd_ps(x, b1, row[1]);
        }
    }
    let rows = (out.m - i0).min(MR);
    let cols = (out.n - j0).min(NR);
    let va = _mm512_set1_ps(alpha);
    let vb = _mm512_set1_ps(beta);
    for (r, row) in acc.iter().enumerate().take(rows) {
        // SAFETY: row i0 + r < m and columns j0..j0+cols < n of the caller's C.
        let c_row = unsafe {
            out.c
                .offset((i0 + r) as isize * out.rsc + j0 as isize * out.csc)
        };
        if out.csc == 1 {
            for (h, &v) in row.iter().enumerate() {
                let lanes = cols.saturating_sub(16 * h).min(16);
                if lanes == 0 {
                    break;
                }
                let mask: __mmask16 = if lanes == 16 {
                    0xFFFF
                } else {
                    (1u16 << lanes) - 1
                };
                let p = unsafe { c_row.add(16 * h) };
                let scaled = _mm512_mul_ps(va, v);
                let value = if beta == 0.0 {
                    scaled
                } else {
                    _mm512_fmadd_ps(vb, unsafe { _mm512_maskz_loadu_ps(mask, p) }, scaled)
                };
                unsafe { _mm512_mask_storeu_ps(p, mask, value) };
            }
        } else {
            let mut lanes = [0f32; NR];
            unsafe {
                _mm512_storeu_ps(lanes.as_mut_ptr(), row[0]);
                _mm512_storeu_ps(lanes.as_mut_ptr().add(16), row[1]);
                out.write_row(block, r, &lanes);
            }
        }
    }
}
