//! f32 GEMM on AVX2 + FMA (every x86-64 CPU of the last decade without AVX-512: AMD Zen 1–3,
//! Intel Haswell to Alder Lake cores): the products and sums of [`crate::Matmul::F32`] there.
//! matrixmultiply 0.3's AVX2 kernel keeps an 8 × 8 block of C (8 registers: one load of B and 8
//! broadcasts of A per 8 FMAs, so it waits on loads) and packs both operands on every call; this
//! one keeps a 6 × 16 block in 12 of the 16 registers (2 loads and 6 broadcasts per 12 FMAs, the
//! BLIS Haswell shape) and reads A in place. The packing and blocking are [`crate::blocked`]'s.

pub use crate::blocked::Packs;
use crate::blocked::{Block, Kernel, Out};

/// Rows of C one kernel call computes (one broadcast of A each per k).
const MR: usize = 6;
/// Columns of C one kernel call computes (two 8-lane registers).
const NR: usize = 16;
/// Rows of B per packed block: a 16-column panel of B is 16 KB, half of a 32 KB L1.
const KC: usize = 256;

/// Whether this CPU has AVX2 and FMA (asked once, then cached by std).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether a product of this k × n B fills the kernel's registers well enough to pay for packing.
/// Not a function of m, for the reason [`crate::avx512::worth_it`] gives: batch-1 inference must
/// give a training forward's bits.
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
    // SAFETY: the caller's contract, with AVX2 and FMA available.
    unsafe {
        crate::blocked::gemm::<Avx2>(
            packs, m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc,
        )
    }
}

/// The 6 × 16 register block.
struct Avx2;

impl Kernel for Avx2 {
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
        // SAFETY: the trait's contract, with AVX2 and FMA available.
        unsafe {
            kernel::<ROWS>(block, a, step, b, out)
        }
    }
}

/// One MR × NR block of C, as [`Kernel::block`].
///
/// # Safety
/// AVX2 and FMA must be available; otherwise as [`Kernel::block`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn kernel<const ROWS: bool>(
    block: &Block,
    a: *const f32,
    step: isize,
    b: &[f32],
    out: &Out,
) {
    use std::arch::x86_64::*;
    let kc = block.kc;
    debug_assert!(b.len() == kc * NR);
    let mut acc = [[_mm256_setzero_ps(); 2]; MR];
    let b = b.as_ptr();
    for p in 0..kc {
        // SAFETY: p < kc, so both reads lie inside the panel (length checked above).
        let (b0, b1) = unsafe {
            (
                _mm256_loadu_ps(b.add(p * NR)),
                _mm256_loadu_ps(b.add(p * NR + 8)),
            )
        };
        for (r, row) in acc.iter_mut().enumerate() {
            let at = if ROWS {
                r as isize * step + p as isize
            } else {
                p as isize * step + r as isize
            };
            // SAFETY: r < MR, p < kc: inside A's panel (caller).
            let x = _mm256_set1_ps(unsafe { *a.offset(at) });
            row[0] = _mm256_fmadd_ps(x, b0, row[0]);
            row[1] = _mm256_fmadd_ps(x, b1, row[1]);
        }
    }
    let rows = (out.m - block.i0).min(MR);
    let whole = out.csc == 1 && out.n - block.j0 >= NR;
    let va = _mm256_set1_ps(block.alpha);
    let vb = _mm256_set1_ps(block.beta);
    for (r, row) in acc.iter().enumerate().take(rows) {
        if whole {
            // SAFETY: row i0 + r < m and columns j0..j0+16 ≤ n of the caller's C, contiguous.
            let c_row = unsafe {
                out.c
                    .offset((block.i0 + r) as isize * out.rsc + block.j0 as isize)
            };
            for (h, &v) in row.iter().enumerate() {
                let p = unsafe { c_row.add(8 * h) };
                let scaled = _mm256_mul_ps(va, v);
                let value = if block.beta == 0.0 {
                    scaled
                } else {
                    _mm256_fmadd_ps(vb, unsafe { _mm256_loadu_ps(p) }, scaled)
                };
                unsafe { _mm256_storeu_ps(p, value) };
            }
        } else {
            let mut lanes = [0f32; NR];
            // SAFETY: `lanes` holds NR floats; row i0 + r < m and j0 < n.
            unsafe {
                _mm256_storeu_ps(lanes.as_mut_ptr(), row[0]);
                _mm256_storeu_ps(lanes.as_mut_ptr().add(8), row[1]);
                out.write_row(block, r, &lanes);
            }
        }
    }
}
