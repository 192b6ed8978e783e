//! f32 GEMM on AVX-512 (Skylake-SP and later Xeons, Zen 4): the products and sums of
//! [`crate::Matmul::F32`], in another order than matrixmultiply's. matrixmultiply 0.3's AVX-512
//! kernel keeps a 16×16 block of C (16 registers) and packs both operands on every call; this one
//! keeps a 12×32 block in 24 registers and reads A in place, ~1.3× its GEMM rate at the learner's
//! shapes (batch × 256 × 256).
//!
//! Layout (GotoBLAS): B is packed per block of `KC` rows into zero-padded panels of 32 columns
//! (`[p][32]`), so the kernel reads it sequentially whatever its strides; A is read in place when
//! it is row- or column-major (the engine's three products), packed into 12-row panels otherwise
//! and for the last rows. The buffers live in the caller's [`Packs`]: a
//! training step allocates nothing once they have grown.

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

/// Packing buffers for A and B, grown on first use to the largest GEMM seen.
#[derive(Debug, Clone, Default)]
pub struct Packs {
    a: Vec<f32>,
    b: Vec<f32>,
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
    let (mp, np) = (m.div_ceil(MR), n.div_ceil(NR));
    let c = Out { c, rsc, csc, m, n };
    // Row- or column-major A is read in place; only a last panel of fewer than MR rows, or an A
    // with neither stride 1, is copied (zero-padded) into `packs.a`.
    let in_place = csa == 1 || rsa == 1;
    let full = if in_place { m / MR } else { 0 };
    let mut k0 = 0;
    while k0 < k {
        let kc = (k - k0).min(KC);
        let a_block = a.offset(k0 as isize * csa);
        // SAFETY: rows k0..k0+kc of B and columns k0..k0+kc of A lie inside the caller's matrices.
        unsafe {
            pack_b(
                &mut packs.b,
                kc,
                n,
                np,
                b.offset(k0 as isize * rsb),
                rsb,
                csb,
            );
            pack_a(&mut packs.a, m, kc, full, mp, a_block, rsa, csa);
        }
        // Later k blocks add to what the first wrote.
        let beta = if k0 == 0 { beta } else { 1.0 };
        for jp in 0..np {
            let bp = &packs.b[jp * kc * NR..(jp + 1) * kc * NR];
            for ip in 0..mp {
                let block = Block {
                    kc,
                    alpha,
                    beta,
                    i0: ip * MR,
                    j0: jp * NR,
                };
                // SAFETY: AVX-512F is available (caller); panel ip of A is rows ip·MR.. of the
                // caller's A (full panels read in place) or of the packed copy; the block is
                // clipped to C's m × n when written.
                unsafe {
                    if ip >= full {
                        let ap = packs.a.as_ptr().add((ip - full) * kc * MR);
                        kernel::<false>(&block, ap, MR as isize, bp, &c)
                    } else if csa == 1 {
                        kernel::<true>(
                            &block,
                            a_block.offset((ip * MR) as isize * rsa),
                            rsa,
                            bp,
                            &c,
                        )
                    } else {
                        kernel::<false>(&block, a_block.add(ip * MR), csa, bp, &c)
                    }
                }
            }
        }
        k0 += kc;
    }
}

/// One MR × NR block of C: its k extent, scaling and top-left corner.
struct Block {
    kc: usize,
    alpha: f32,
    beta: f32,
    i0: usize,
    j0: usize,
}

/// Where the kernel writes: the caller's C and its shape.
struct Out {
    c: *mut f32,
    rsc: isize,
    csc: isize,
    m: usize,
    n: usize,
}

/// Panels `first..mp` of A (m × kc, strides rsa, csa) → `[mp - first][kc][MR]`, zero-padded rows.
///
/// # Safety
/// `a` must describe an m × kc matrix inside a live allocation.
#[allow(clippy::too_many_arguments)]
unsafe fn pack_a(
    buf: &mut Vec<f32>,
    m: usize,
    kc: usize,
    first: usize,
    mp: usize,
    a: *const f32,
    rsa: isize,
    csa: isize,
) {
    let len = (mp - first) * kc * MR;
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    for (q, panel) in buf[..len].chunks_exact_mut(kc * MR).enumerate() {
        let i0 = (first + q) * MR;
        let rows = (m - i0).min(MR);
        if rows < MR {
            panel.fill(0.0);
        }
        for r in 0..rows {
            // SAFETY: row i0 + r < m, columns 0..kc.
            let row = unsafe { a.offset((i0 + r) as isize * rsa) };
            for p in 0..kc {
                panel[p * MR + r] = unsafe { *row.offset(p as isize * csa) };
            }
        }
    }
}

/// B (kc × n, strides rsb, csb) → `[np][kc][NR]`, zero-padded columns.
///
/// # Safety
/// `b` must describe a kc × n matrix inside a live allocation.
unsafe fn pack_b(
    buf: &mut Vec<f32>,
    kc: usize,
    n: usize,
    np: usize,
    b: *const f32,
    rsb: isize,
    csb: isize,
) {
    let len = np * kc * NR;
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    for (jp, panel) in buf[..len].chunks_exact_mut(kc * NR).enumerate() {
        let j0 = jp * NR;
        let cols = (n - j0).min(NR);
        if cols < NR {
            panel.fill(0.0);
        }
        if csb == 1 {
            for p in 0..kc {
                // SAFETY: row p < kc, columns j0..j0+cols < n.
                let src = unsafe {
                    std::slice::from_raw_parts(b.offset(p as isize * rsb + j0 as isize), cols)
                };
                panel[p * NR..p * NR + cols].copy_from_slice(src);
            }
        } else {
            for j in 0..cols {
                // SAFETY: column j0 + j < n, rows 0..kc.
                let col = unsafe { b.offset((j0 + j) as isize * csb) };
                for p in 0..kc {
                    panel[p * NR + j] = unsafe { *col.offset(p as isize * rsb) };
                }
            }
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
            }
            for (j, &v) in lanes.iter().enumerate().take(cols) {
                let p = unsafe { c_row.offset(j as isize * out.csc) };
                unsafe {
                    *p = if beta == 0.0 {
                        alpha * v
                    } else {
                        alpha * v + beta * *p
                    }
                };
            }
        }
    }
}
