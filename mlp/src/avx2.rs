//! f32 GEMM on AVX2 + FMA (every x86-64 CPU of the last decade without AVX-512: AMD Zen 1–3,
//! Intel Haswell to Alder Lake cores): the products and sums of [`crate::Matmul::F32`] there.
//! matrixmultiply 0.3's AVX2 kernel keeps an 8 × 8 block of C (8 registers: one load of B and 8
//! broadcasts of A per 8 FMAs, so it waits on loads) and packs both operands on every call; this
//! one keeps a 6 × 16 block in 12 of the 16 registers (2 loads and 6 broadcasts per 12 FMAs, the
//! BLIS Haswell shape) and reads A in place. The packing and blocking are [`crate::blocked`]'s.

pub use crate::blocked::Packs;
use crate::blocked::{pack_column_rows, Block, Kernel, Out};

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

/// `p`'s product in f32 (beta = 0: C is not read).
///
/// # Safety
/// [`available`] must be true; `p`'s views must describe matrices inside live allocations, and C
/// must not alias A or B.
#[cfg(target_arch = "x86_64")]
pub unsafe fn gemm_f32(packs: &mut Packs, p: &crate::Product<f32>) {
    // SAFETY: the caller's contract, with the kernel's instructions available.
    unsafe { crate::blocked::gemm::<Avx2>(packs, p) }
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

    unsafe fn pack_columns(panel: &mut [f32], kc: usize, b: *const f32, csb: isize) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the trait's contract, with AVX2 available (this kernel runs only then).
        unsafe {
            pack_columns(panel, kc, b, csb)
        }
    }
}

/// [`Kernel::pack_columns`] by 8 × 8 register transposes: each block of 8 columns × 8 rows of B
/// is 8 loads, 24 shuffles and 8 stores, where element by element it is 64 of each. The forward
/// product packs Wᵀ so on every call; at 256 × 256 weights it ran 1.04× the time of the same
/// product with B row-major element by element, 0.99× so (Zen 3,
/// results/benchmarks/2026-12-22-zen3-4a1af3a-learner-avx2-pack/learner-avx2-pack-zen3.txt). Rows past the last whole 8 go element by
/// element.
///
/// # Safety
/// AVX2 must be available; as [`Kernel::pack_columns`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pack_columns(panel: &mut [f32], kc: usize, b: *const f32, csb: isize) {
    use std::arch::x86_64::*;
    debug_assert!(panel.len() == kc * NR);
    let whole = kc / 8 * 8;
    for h in 0..NR / 8 {
        for p0 in (0..whole).step_by(8) {
            let mut rows = [_mm256_setzero_ps(); 8];
            for (i, row) in rows.iter_mut().enumerate() {
                // SAFETY: column 8h + i < NR, rows p0..p0 + 8 ≤ kc (caller).
                *row =
                    unsafe { _mm256_loadu_ps(b.offset((8 * h + i) as isize * csb + p0 as isize)) };
            }
            for (q, v) in transpose8(rows).into_iter().enumerate() {
                let at = (p0 + q) * NR + 8 * h;
                // SAFETY: at + 8 ≤ kc · NR = panel.len().
                unsafe { _mm256_storeu_ps(panel.as_mut_ptr().add(at), v) };
            }
        }
    }
    // SAFETY: as above, rows whole..kc.
    unsafe { pack_column_rows(panel, NR, whole..kc, b, csb) }
}

/// `r[i]` lane `j` → `out[j]` lane `i`: two rounds of in-lane shuffles, then one of 128-bit
/// halves.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn transpose8(r: [std::arch::x86_64::__m256; 8]) -> [std::arch::x86_64::__m256; 8] {
    use std::arch::x86_64::*;
    let mut t = [_mm256_setzero_ps(); 8];
    for i in 0..4 {
        t[2 * i] = _mm256_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm256_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    // u[4g + e] lane 4l + s = element 4l + e of row 4g + s.
    let mut u = [_mm256_setzero_ps(); 8];
    for g in 0..2 {
        let (lo, hi) = (t[4 * g], t[4 * g + 1]);
        let (lo2, hi2) = (t[4 * g + 2], t[4 * g + 3]);
        u[4 * g] = _mm256_shuffle_ps::<0x44>(lo, lo2);
        u[4 * g + 1] = _mm256_shuffle_ps::<0xEE>(lo, lo2);
        u[4 * g + 2] = _mm256_shuffle_ps::<0x44>(hi, hi2);
        u[4 * g + 3] = _mm256_shuffle_ps::<0xEE>(hi, hi2);
    }
    // Low halves give elements 0-3, high halves 4-7; rows 0-3 from u[e], 4-7 from u[4 + e].
    let mut out = [_mm256_setzero_ps(); 8];
    for e in 0..4 {
        out[e] = _mm256_permute2f128_ps::<0x20>(u[e], u[4 + e]);
        out[4 + e] = _mm256_permute2f128_ps::<0x31>(u[e], u[4 + e]);
    }
    out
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_packed_by_register_transposes_land_where_element_by_element_puts_them() {
        if !available() {
            eprintln!("no AVX2 + FMA here: the register transpose cannot run");
            return;
        }
        for kc in [1, 7, 8, 9, 15, 24, 128, 256] {
            let csb = kc + 3;
            // Distinct values, so a misplaced element shows.
            let b: Vec<f32> = (0..NR * csb).map(|i| i as f32 * 0.25 - 9.0).collect();
            let mut packed = vec![f32::NAN; kc * NR];
            // SAFETY: AVX2 checked; b holds NR columns of kc floats, csb apart.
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
