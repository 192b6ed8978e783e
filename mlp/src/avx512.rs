//! f32 GEMM on AVX-512 (Skylake-SP and later Xeons, Zen 4): the products and sums of
//! [`crate::Matmul::F32`], in another order than matrixmultiply's. matrixmultiply 0.3's AVX-512
//! kernel keeps a 16×16 block of C (16 registers) and packs both operands on every call; this one
//! keeps a 12×32 block in 24 registers and reads A in place: ~1.3× its GEMM rate at the learner's
//! shapes (batch × 256 × 256) on a Skylake-SP with one FMA unit a core, 1.1-1.2× its update on
//! one with two (results/benchmarks/notes/learner-avx512.md).
//!
//! The packing and blocking around it are [`crate::blocked`]'s, shared with the AVX2 kernel.

pub use crate::blocked::Packs;
use crate::blocked::{pack_column_rows, Block, Kernel, Out};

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

/// `p`'s product in f32 (beta = 0: C is not read).
///
/// # Safety
/// [`available`] must be true; `p`'s views must describe matrices inside live allocations, and C
/// must not alias A or B.
#[cfg(target_arch = "x86_64")]
pub unsafe fn gemm_f32(packs: &mut Packs, p: &crate::Product<f32>) {
    // SAFETY: the caller's contract, with the kernel's instructions available.
    unsafe { crate::blocked::gemm::<Avx512>(packs, p) }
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

    unsafe fn pack_columns(panel: &mut [f32], kc: usize, b: *const f32, csb: isize) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the trait's contract, with AVX-512F available (this kernel runs only then).
        unsafe {
            pack_columns(panel, kc, b, csb)
        }
    }
}

/// [`Kernel::pack_columns`] by 16 × 16 register transposes: each block of 16 columns × 16 rows of
/// B is 16 loads, 64 shuffles and 16 stores, where element by element it is 256 of each — the
/// forward product packs Wᵀ so on every call, and at the learner's shard of 128 rows that copy
/// was a quarter of the product's time. Rows past the last whole 16 go element by element.
///
/// # Safety
/// AVX-512F must be available; as [`Kernel::pack_columns`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pack_columns(panel: &mut [f32], kc: usize, b: *const f32, csb: isize) {
    use std::arch::x86_64::*;
    debug_assert!(panel.len() == kc * NR);
    let whole = kc / 16 * 16;
    for h in 0..NR / 16 {
        for p0 in (0..whole).step_by(16) {
            let mut rows = [_mm512_setzero_ps(); 16];
            for (i, row) in rows.iter_mut().enumerate() {
                // SAFETY: column 16h + i < NR, rows p0..p0 + 16 ≤ kc (caller).
                *row =
                    unsafe { _mm512_loadu_ps(b.offset((16 * h + i) as isize * csb + p0 as isize)) };
            }
            for (q, v) in transpose16(rows).into_iter().enumerate() {
                let at = (p0 + q) * NR + 16 * h;
                // SAFETY: at + 16 ≤ kc · NR = panel.len().
                unsafe { _mm512_storeu_ps(panel.as_mut_ptr().add(at), v) };
            }
        }
    }
    // SAFETY: as above, rows whole..kc.
    unsafe { pack_column_rows(panel, NR, whole..kc, b, csb) }
}

/// `r[i]` lane `j` → `out[j]` lane `i`: two rounds of in-lane shuffles, then two of 128-bit lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn transpose16(r: [std::arch::x86_64::__m512; 16]) -> [std::arch::x86_64::__m512; 16] {
    use std::arch::x86_64::*;
    let mut t = [_mm512_setzero_ps(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    // u[4g + e] lane 4l + s = element 4l + e of row 4g + s.
    let mut u = [_mm512_setzero_ps(); 16];
    for g in 0..4 {
        let (lo, hi) = (t[4 * g], t[4 * g + 1]);
        let (lo2, hi2) = (t[4 * g + 2], t[4 * g + 3]);
        u[4 * g] = _mm512_shuffle_ps::<0x44>(lo, lo2);
        u[4 * g + 1] = _mm512_shuffle_ps::<0xEE>(lo, lo2);
        u[4 * g + 2] = _mm512_shuffle_ps::<0x44>(hi, hi2);
        u[4 * g + 3] = _mm512_shuffle_ps::<0xEE>(hi, hi2);
    }
    // Lanes of rows 0-7 and of 8-15 paired: v[e] and v[4 + e] from groups 0 and 1, v[8 + e] and
    // v[12 + e] from groups 2 and 3.
    let mut v = [_mm512_setzero_ps(); 16];
    for e in 0..4 {
        v[e] = _mm512_shuffle_f32x4::<0x88>(u[e], u[4 + e]);
        v[4 + e] = _mm512_shuffle_f32x4::<0xDD>(u[e], u[4 + e]);
        v[8 + e] = _mm512_shuffle_f32x4::<0x88>(u[8 + e], u[12 + e]);
        v[12 + e] = _mm512_shuffle_f32x4::<0xDD>(u[8 + e], u[12 + e]);
    }
    let mut out = [_mm512_setzero_ps(); 16];
    for e in 0..4 {
        out[e] = _mm512_shuffle_f32x4::<0x88>(v[e], v[8 + e]);
        out[4 + e] = _mm512_shuffle_f32x4::<0x88>(v[4 + e], v[12 + e]);
        out[8 + e] = _mm512_shuffle_f32x4::<0xDD>(v[e], v[8 + e]);
        out[12 + e] = _mm512_shuffle_f32x4::<0xDD>(v[4 + e], v[12 + e]);
    }
    out
}

/// A·B over the block's k extent: row r, columns 16h..16h+16 in `acc[r][h]`. A function of its
/// own that returns the sums by value, so the compiler keeps all 24 in registers for the whole
/// loop (inlined into the store code it spilled a third of them, a load and a store around every
/// FMA: ~0.3 of the FMA rate on a Skylake-SP with two FMA units). The FMAs and their order are
/// the same either way, so the bits are too.
///
/// # Safety
/// AVX-512F must be available; `a` as in [`kernel`], `b` must hold `kc` rows of NR floats.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline(never)]
unsafe fn sums<const ROWS: bool>(
    a: *const f32,
    step: isize,
    b: *const f32,
    kc: usize,
) -> [[std::arch::x86_64::__m512; 2]; MR] {
    use std::arch::x86_64::*;
    let mut acc = [[_mm512_setzero_ps(); 2]; MR];
    for p in 0..kc {
        // SAFETY: p < kc, so both reads lie inside the panel (caller).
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
    acc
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
    // SAFETY: the caller's contract; `b` holds kc rows of NR (checked above).
    let acc = unsafe { sums::<ROWS>(a, step, b.as_ptr(), kc) };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_packed_by_register_transposes_land_where_element_by_element_puts_them() {
        if !available() {
            eprintln!("no AVX-512F here: the register transpose cannot run");
            return;
        }
        for kc in [1, 15, 16, 17, 31, 48, 128] {
            let csb = kc + 3;
            // Distinct values, so a misplaced element shows.
            let b: Vec<f32> = (0..NR * csb).map(|i| i as f32 * 0.25 - 9.0).collect();
            let mut packed = vec![f32::NAN; kc * NR];
            // SAFETY: AVX-512F checked; b holds NR columns of kc floats, csb apart.
            unsafe { pack_columns(&mut packed, kc, b.as_ptr(), csb as isize) };
            for p in 0..kc {
                for j in 0..NR {
                    assert_eq!(
                        packed[p * NR + j],
                        b[j * csb + p],
                        "kc {kc}, row {p}, column {j}"
                    );
                }
            }
        }
    }
}
