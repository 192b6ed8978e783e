//! bf16 GEMM on AVX512-BF16 (AMD Zen 4 and 5, Intel Cooper Lake): [`crate::Matmul::Bf16`] where
//! the CPU has no AMX. One `vdpbf16ps` multiplies 16 lanes of bf16 pairs and adds both products
//! to f32 sums: twice the multiply-adds of an f32 FMA of the same width.
//!
//! It reads the operands as AMX's packing lays them out ([`crate::amx`]: A in 16 × 32 tiles, B
//! in tiles of k-pairs), so both bf16 paths round the same inputs the same way and differ only in
//! the order of the f32 sums. The kernel keeps an 8 × 32 block of C in 16 registers: per k-pair,
//! two loads of B, eight broadcasts of A, sixteen `vdpbf16ps`.

use std::sync::OnceLock;

use crate::amx::{self, Packs, TILE_ELEMS, TILE_K, TILE_M, TILE_N};

/// Rows of C one kernel call computes: half an A tile.
const MR: usize = 8;
/// Columns of C one kernel call computes: two B tiles (two 16-lane registers).
const NR: usize = 2 * TILE_N;
/// k-pairs in one tile.
const PAIRS: usize = TILE_K / 2;

/// Whether this CPU has AVX512-BF16 and AVX512-BW (the packing's interleaves). Asked once.
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx512bf16")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512f")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    })
}

/// Whether a GEMM of this shape is worth the packing: as for AMX, so the same products of a net
/// run in bf16 on either.
pub(crate) fn worth_it(m: usize, k: usize, n: usize) -> bool {
    amx::worth_it(m, k, n)
}

/// `p`'s product with A and B rounded to bf16 (f32 accumulation); beta = 0 means C is not read.
///
/// # Safety
/// [`available`] must be true; `p`'s views must describe matrices inside live allocations, and C
/// must not alias A or B.
#[cfg(target_arch = "x86_64")]
pub unsafe fn gemm_bf16(packs: &mut Packs, p: &crate::Product<f32>) {
    let (m, k, n) = p.dims();
    let mb = m.div_ceil(TILE_M);
    // B tiles in pairs, one register each.
    let nb = n.div_ceil(TILE_N).next_multiple_of(2);
    let kb = k.div_ceil(TILE_K);
    // SAFETY: the caller's contract covers A and B, and AVX512-BF16 (`available`).
    unsafe {
        amx::pack_a(&mut packs.a, mb, kb, p.a);
        amx::pack_b(&mut packs.b, nb, kb, p.b);
    }
    let out = Out {
        c: p.c.ptr,
        rsc: p.c.rs,
        csc: p.c.cs,
        alpha: p.alpha,
        beta: p.beta,
    };
    for bi in 0..mb {
        for half in 0..TILE_M / MR {
            let i0 = bi * TILE_M + half * MR;
            if i0 >= m {
                break;
            }
            // Row `half · MR` of the tiles of A's block row `bi`.
            let a_rows = packs.a[bi * kb * TILE_ELEMS + half * MR * TILE_K..].as_ptr();
            for bj in (0..nb).step_by(2) {
                let j0 = bj * TILE_N;
                let b0 = packs.b[bj * kb * TILE_ELEMS..].as_ptr();
                let b1 = packs.b[(bj + 1) * kb * TILE_ELEMS..].as_ptr();
                // SAFETY: AVX512-BF16 (caller); the three pointers start kb tiles inside the
                // packed buffers (mb × kb tiles of A, nb × kb of B); C's block is inside C.
                unsafe {
                    let acc = simd::block(a_rows, b0, b1, kb);
                    simd::store(&out, &acc, i0, j0, (m - i0).min(MR), (n - j0).min(NR));
                }
            }
        }
    }
}

/// Where a block of sums goes: C with its strides, and the alpha and beta to apply.
struct Out {
    c: *mut f32,
    rsc: isize,
    csc: isize,
    alpha: f32,
    beta: f32,
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    use super::{Out, MR, NR, PAIRS, TILE_ELEMS, TILE_K, TILE_N};

    /// 32 bf16 as the type `vdpbf16ps` takes.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bf16")]
    fn bh(v: __m512i) -> __m512bh {
        // SAFETY: a register-to-register cast of the same width.
        unsafe { std::mem::transmute::<__m512i, __m512bh>(v) }
    }

    /// Sums of an MR × NR block of C over all of k: row r, columns 16h..16h+16 in `acc[r][h]`.
    ///
    /// # Safety
    /// AVX512-BF16; `a` points at row 0 of MR consecutive rows of an A tile, followed by the rest
    /// of its kb tiles; `b0` and `b1` at kb consecutive B tiles each.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn block(
        a: *const u16,
        b0: *const u16,
        b1: *const u16,
        kb: usize,
    ) -> [[__m512; 2]; MR] {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        for t in 0..kb {
            // SAFETY (loop body): offsets stay inside tile t of each operand: MR · TILE_K + 2p
            // < TILE_ELEMS for A, 2·TILE_N·p + 2·TILE_N ≤ TILE_ELEMS for B.
            let (a, b0, b1) = unsafe {
                (
                    a.add(t * TILE_ELEMS),
                    b0.add(t * TILE_ELEMS),
                    b1.add(t * TILE_ELEMS),
                )
            };
            for p in 0..PAIRS {
                // SAFETY: one 64-byte row of k-pair p in each B tile.
                let (x0, x1) = unsafe {
                    (
                        bh(_mm512_loadu_si512(b0.add(2 * TILE_N * p).cast())),
                        bh(_mm512_loadu_si512(b1.add(2 * TILE_N * p).cast())),
                    )
                };
                for (r, sums) in acc.iter_mut().enumerate() {
                    // The pair A[r, 2p], A[r, 2p + 1] in every lane.
                    let pair = unsafe { a.add(r * TILE_K + 2 * p).cast::<i32>().read_unaligned() };
                    let y = bh(_mm512_set1_epi32(pair));
                    sums[0] = _mm512_dpbf16_ps(sums[0], y, x0);
                    sums[1] = _mm512_dpbf16_ps(sums[1], y, x1);
                }
            }
        }
        acc
    }

    /// C[i0 + r, j0 + j] = alpha·sum + beta·C (C not read when beta = 0) for the first `rows`
    /// rows and `cols` columns of a block.
    ///
    /// # Safety
    /// AVX512-F; those rows and columns of C are inside `out`'s matrix.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub unsafe fn store(
        out: &Out,
        acc: &[[__m512; 2]; MR],
        i0: usize,
        j0: usize,
        rows: usize,
        cols: usize,
    ) {
        let (alpha, beta) = (_mm512_set1_ps(out.alpha), _mm512_set1_ps(out.beta));
        for (r, sums) in acc.iter().enumerate().take(rows) {
            // SAFETY: row i0 + r < m, column j0 < n of C.
            let row = unsafe {
                out.c
                    .offset((i0 + r) as isize * out.rsc + j0 as isize * out.csc)
            };
            if out.csc != 1 {
                let mut v = [0f32; NR];
                // SAFETY: v holds NR floats, two registers' worth.
                unsafe {
                    _mm512_storeu_ps(v.as_mut_ptr(), sums[0]);
                    _mm512_storeu_ps(v.as_mut_ptr().add(TILE_N), sums[1]);
                }
                for (j, &s) in v.iter().enumerate().take(cols) {
                    // SAFETY: column j0 + j < n.
                    let p = unsafe { row.offset(j as isize * out.csc) };
                    let old = if out.beta == 0.0 { 0.0 } else { unsafe { *p } };
                    unsafe { *p = out.alpha * s + out.beta * old };
                }
                continue;
            }
            for (h, &sum) in sums.iter().enumerate() {
                let lanes = cols.saturating_sub(h * TILE_N).min(TILE_N);
                if lanes == 0 {
                    break;
                }
                let mask: __mmask16 = if lanes == TILE_N {
                    0xFFFF
                } else {
                    (1 << lanes) - 1
                };
                // SAFETY: the masked-off lanes (columns ≥ n) are neither read nor written.
                unsafe {
                    let p = row.add(h * TILE_N);
                    let v = _mm512_mul_ps(alpha, sum);
                    let v = if out.beta == 0.0 {
                        v
                    } else {
                        _mm512_fmadd_ps(beta, _mm512_maskz_loadu_ps(mask, p), v)
                    };
                    _mm512_mask_storeu_ps(p, mask, v);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_product_gemm_matches_a_bf16_reference_for_every_layout() {
        if !available() {
            eprintln!("no AVX512-BF16 on this machine: nothing to compare");
            return;
        }
        amx::tests::matches_the_bf16_reference(gemm_bf16);
    }
}
