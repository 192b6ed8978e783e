//! bf16 GEMM on Intel AMX (Sapphire Rapids and later): inputs rounded to bf16, products summed in
//! f32. One AMX `tdpbf16ps` does 16×16×32 multiply-adds, ~8× what AVX-512 f32 FMAs do per cycle,
//! which is what lets a 2-core learner outrun a GPU-less PyTorch. Opt-in ([`crate::Matmul::Bf16`]):
//! the f32 path stays the reference the gradient checks run on.
//!
//! Layout: A (m×k) is packed into 16×32 bf16 tiles, B (k×n) into 16×16 tiles of k-pairs (the
//! "VNNI" layout `tdpbf16ps` reads), both zero-padded; the kernel keeps a 32×32 block of C in four
//! accumulator tiles while it walks k. The packing buffers live in the caller's [`Packs`] so a
//! training step allocates nothing once they have grown.

use std::sync::OnceLock;

/// Rows of an A tile, rows (k-pairs) and columns of a B tile, columns of a C tile.
pub(crate) const TILE_M: usize = 16;
pub(crate) const TILE_N: usize = 16;
/// bf16 values along k in one A tile row (64 bytes).
pub(crate) const TILE_K: usize = 32;
/// Bytes per tile row; every tile is 16 rows of 64 bytes.
const ROW_BYTES: usize = 64;
pub(crate) const TILE_ELEMS: usize = TILE_M * TILE_K;

/// Whether this CPU and kernel let us run AMX-BF16: CPUID says so and Linux granted the process
/// the tile-data state (`arch_prctl(ARCH_REQ_XCOMP_PERM)`). Asked once per process.
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(detect)
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn detect() -> bool {
    use std::arch::x86_64::{__cpuid_count, _xgetbv};
    // SAFETY: CPUID leaf 7 exists on every x86_64 CPU Rust supports; xgetbv only after OSXSAVE.
    let (leaf7, leaf1) = (__cpuid_count(7, 0), __cpuid_count(1, 0));
    let amx_bf16 = leaf7.edx & (1 << 22) != 0;
    let amx_tile = leaf7.edx & (1 << 24) != 0;
    let osxsave = leaf1.ecx & (1 << 27) != 0;
    // The packing converts with AVX512-BF16 and interleaves with AVX512-BW, which every AMX-BF16
    // CPU has; ask anyway.
    let packing = is_x86_feature_detected!("avx512bf16") && is_x86_feature_detected!("avx512bw");
    if !(amx_bf16 && amx_tile && osxsave && packing) {
        return false;
    }
    // XCR0 bits 17 (XTILECFG) and 18 (XTILEDATA): the OS manages the tile state.
    // SAFETY: OSXSAVE is set, so XGETBV is available.
    let xcr0 = unsafe { _xgetbv(0) };
    if xcr0 & (0b11 << 17) != 0b11 << 17 {
        return false;
    }
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: a plain syscall with integer arguments; failure is reported through the result.
    let granted = unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        )
    };
    granted == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn detect() -> bool {
    false
}

/// Whether a GEMM of this shape is worth the packing (and big enough to fill the tiles).
pub(crate) fn worth_it(m: usize, k: usize, n: usize) -> bool {
    m >= 8 && n >= 8 && k >= 8 && m * n * k >= 1 << 17
}

/// f32 → bf16, rounding to nearest even (NaN stays NaN).
#[inline]
pub fn to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = bits.wrapping_add(0x7FFF + ((bits >> 16) & 1)) >> 16;
    // Branch-free so packing loops vectorise; a NaN keeps its sign and becomes quiet.
    let quiet_nan = (bits >> 16) | 0x40;
    (if bits & 0x7FFF_FFFF > 0x7F80_0000 {
        quiet_nan
    } else {
        rounded
    }) as u16
}

/// bf16 → f32 (exact).
#[inline]
pub fn from_bf16(x: u16) -> f32 {
    f32::from_bits(u32::from(x) << 16)
}

/// Packing buffers for A and B, grown on first use to the largest GEMM seen.
#[derive(Debug, Clone, Default)]
pub struct Packs {
    pub(crate) a: Vec<u16>,
    pub(crate) b: Vec<u16>,
}

/// The entry point both bf16 kernels share ([`gemm_bf16`], `avx512bf16::gemm_bf16`).
pub(crate) type Bf16Gemm = crate::blocked::GemmFn<Packs>;

/// `p`'s product with A and B rounded to bf16 (f32 accumulation); beta = 0 means C is not read.
///
/// # Safety
/// [`available`] must be true; `p`'s views must describe matrices inside live allocations, and C
/// must not alias A or B.
#[cfg(target_arch = "x86_64")]
pub unsafe fn gemm_bf16(packs: &mut Packs, p: &crate::Product<f32>) {
    let (m, k, n) = p.dims();
    let (alpha, beta) = (p.alpha, p.beta);
    let (c, rsc, csc) = (p.c.ptr, p.c.rs, p.c.cs);
    // Block counts; M and N blocks rounded up to pairs for the 2×2-tile kernel.
    let mb = m.div_ceil(TILE_M).next_multiple_of(2);
    let nb = n.div_ceil(TILE_N).next_multiple_of(2);
    let kb = k.div_ceil(TILE_K);
    // SAFETY: the caller's contract covers A and B.
    unsafe {
        pack_a(&mut packs.a, mb, kb, p.a);
        pack_b(&mut packs.b, nb, kb, p.b);
    }
    let config = TileConfig::all_16x64();
    let mut acc = [0f32; 4 * TILE_M * TILE_N];
    let stride = ROW_BYTES;
    // SAFETY: AMX is available and permitted (caller); every tile load reads one 16×64-byte tile
    // inside the packed buffers, which hold mb×kb and nb×kb tiles; stores go to `acc`.
    unsafe {
        std::arch::asm!("ldtilecfg [{}]", in(reg) config.0.as_ptr(), options(nostack, readonly));
        for bi in (0..mb).step_by(2) {
            for bj in (0..nb).step_by(2) {
                let (i0, j0) = (bi * TILE_M, bj * TILE_N);
                // A whole 32×32 block of a row-major C with alpha 1 and beta 0 or 1 (forward,
                // input gradients, accumulated weight gradients): the tiles start from C and go
                // straight back to it.
                let direct = alpha == 1.0
                    && csc == 1
                    && rsc > 0
                    && (beta == 0.0 || beta == 1.0)
                    && i0 + 2 * TILE_M <= m
                    && j0 + 2 * TILE_N <= n;
                let c_block = c.offset(i0 as isize * rsc + j0 as isize);
                let c_stride = rsc as usize * std::mem::size_of::<f32>();
                if direct && beta == 1.0 {
                    std::arch::asm!(
                        "tileloadd tmm0, [{c0} + {s}*1]",
                        "tileloadd tmm1, [{c1} + {s}*1]",
                        "tileloadd tmm2, [{c2} + {s}*1]",
                        "tileloadd tmm3, [{c3} + {s}*1]",
                        c0 = in(reg) c_block,
                        c1 = in(reg) c_block.add(TILE_N),
                        c2 = in(reg) c_block.offset(TILE_M as isize * rsc),
                        c3 = in(reg) c_block.offset(TILE_M as isize * rsc).add(TILE_N),
                        s = in(reg) c_stride,
                        options(nostack, readonly)
                    );
                } else {
                    std::arch::asm!(
                        "tilezero tmm0",
                        "tilezero tmm1",
                        "tilezero tmm2",
                        "tilezero tmm3",
                        options(nostack, nomem)
                    );
                }
                let a0 = packs.a.as_ptr().add(bi * kb * TILE_ELEMS);
                let a1 = packs.a.as_ptr().add((bi + 1) * kb * TILE_ELEMS);
                let b0 = packs.b.as_ptr().add(bj * kb * TILE_ELEMS);
                let b1 = packs.b.as_ptr().add((bj + 1) * kb * TILE_ELEMS);
                for t in 0..kb {
                    let off = t * TILE_ELEMS;
                    std::arch::asm!(
                        "tileloadd tmm4, [{a0} + {s}*1]",
                        "tileloadd tmm5, [{a1} + {s}*1]",
                        "tileloadd tmm6, [{b0} + {s}*1]",
                        "tileloadd tmm7, [{b1} + {s}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        a0 = in(reg) a0.add(off),
                        a1 = in(reg) a1.add(off),
                        b0 = in(reg) b0.add(off),
                        b1 = in(reg) b1.add(off),
                        s = in(reg) stride,
                        options(nostack, readonly)
                    );
                }
                if direct {
                    std::arch::asm!(
                        "tilestored [{c0} + {s}*1], tmm0",
                        "tilestored [{c1} + {s}*1], tmm1",
                        "tilestored [{c2} + {s}*1], tmm2",
                        "tilestored [{c3} + {s}*1], tmm3",
                        c0 = in(reg) c_block,
                        c1 = in(reg) c_block.add(TILE_N),
                        c2 = in(reg) c_block.offset(TILE_M as isize * rsc),
                        c3 = in(reg) c_block.offset(TILE_M as isize * rsc).add(TILE_N),
                        s = in(reg) c_stride,
                        options(nostack)
                    );
                    continue;
                }
                let out = acc.as_mut_ptr();
                let tile = TILE_M * TILE_N;
                std::arch::asm!(
                    "tilestored [{c0} + {s}*1], tmm0",
                    "tilestored [{c1} + {s}*1], tmm1",
                    "tilestored [{c2} + {s}*1], tmm2",
                    "tilestored [{c3} + {s}*1], tmm3",
                    c0 = in(reg) out,
                    c1 = in(reg) out.add(tile),
                    c2 = in(reg) out.add(2 * tile),
                    c3 = in(reg) out.add(3 * tile),
                    s = in(reg) stride,
                    options(nostack)
                );
                for (q, block) in acc.chunks_exact(tile).enumerate() {
                    let i0 = (bi + q / 2) * TILE_M;
                    let j0 = (bj + q % 2) * TILE_N;
                    let rows = m.saturating_sub(i0).min(TILE_M);
                    let cols = n.saturating_sub(j0).min(TILE_N);
                    for r in 0..rows {
                        let src = &block[r * TILE_N..r * TILE_N + cols];
                        let row = c.offset((i0 + r) as isize * rsc + j0 as isize * csc);
                        if csc == 1 {
                            simd::update_row(row, src, alpha, beta);
                        } else {
                            for (j, &v) in src.iter().enumerate() {
                                let p = row.offset(j as isize * csc);
                                *p = if beta == 0.0 {
                                    alpha * v
                                } else {
                                    alpha * v + beta * *p
                                };
                            }
                        }
                    }
                }
            }
        }
        std::arch::asm!("tilerelease", options(nostack, nomem));
    }
}

/// The 64-byte tile configuration: palette 1, all eight tiles 16 rows × 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

impl TileConfig {
    fn all_16x64() -> Self {
        let mut c = [0u8; 64];
        c[0] = 1; // palette
        for t in 0..8 {
            c[16 + 2 * t..18 + 2 * t].copy_from_slice(&(ROW_BYTES as u16).to_le_bytes());
            c[48 + t] = TILE_M as u8;
        }
        TileConfig(c)
    }
}

/// A (m×k) → `[mb][kb][16 rows][32 k]` bf16, zero-padded; tile by tile, reading A along rows
/// when they are contiguous.
///
/// # Safety
/// `a` must describe a matrix in a live allocation; the CPU must
/// have AVX512-BF16 and AVX512-BW (every AMX-BF16 CPU has, see `detect`).
pub(crate) unsafe fn pack_a(buf: &mut Vec<u16>, mb: usize, kb: usize, a: crate::MatRef<f32>) {
    let (m, k, rsa, csa) = (a.rows, a.cols, a.rs, a.cs);
    let a = a.ptr;
    let len = mb * kb * TILE_ELEMS;
    if buf.len() < len {
        buf.resize(len, 0);
    }
    for (index, tile) in buf[..len].chunks_exact_mut(TILE_ELEMS).enumerate() {
        let (i0, k0) = (index / kb * TILE_M, index % kb * TILE_K);
        let rows = m.saturating_sub(i0).min(TILE_M);
        let cols = (k - k0).min(TILE_K);
        if rows < TILE_M || cols < TILE_K {
            tile.fill(0);
        }
        // SAFETY (all branches): rows i0..i0+rows < m and columns k0..k0+cols ≤ k of A; the
        // caller vouches for AVX512-BF16.
        if csa == 1 {
            unsafe {
                simd::a_rows(
                    tile,
                    a.offset(i0 as isize * rsa + k0 as isize),
                    rsa,
                    rows,
                    cols,
                )
            };
        } else if rsa == 1 {
            unsafe {
                simd::a_columns(
                    tile,
                    a.offset(i0 as isize + k0 as isize * csa),
                    csa,
                    rows,
                    cols,
                )
            };
        } else {
            for c in 0..cols {
                let col = unsafe { a.offset((k0 + c) as isize * csa + i0 as isize * rsa) };
                for r in 0..rows {
                    tile[r * TILE_K + c] = to_bf16(unsafe { *col.offset(r as isize * rsa) });
                }
            }
        }
    }
}

/// B (k×n) → `[nb][kb][16 k-pairs][16 n][2]` bf16 (the pair layout `tdpbf16ps` reads), zero-padded.
///
/// # Safety
/// `b` must describe a matrix in a live allocation; the CPU must
/// have AVX512-BF16 and AVX512-BW.
pub(crate) unsafe fn pack_b(buf: &mut Vec<u16>, nb: usize, kb: usize, b: crate::MatRef<f32>) {
    let (k, n, rsb, csb) = (b.rows, b.cols, b.rs, b.cs);
    let b = b.ptr;
    let len = nb * kb * TILE_ELEMS;
    if buf.len() < len {
        buf.resize(len, 0);
    }
    for (index, tile) in buf[..len].chunks_exact_mut(TILE_ELEMS).enumerate() {
        let (j0, k0) = (index / kb * TILE_N, index % kb * TILE_K);
        let cols = n.saturating_sub(j0).min(TILE_N);
        let depth = (k - k0).min(TILE_K);
        if cols < TILE_N || depth < TILE_K {
            tile.fill(0);
        }
        // SAFETY (all branches): rows k0..k0+depth ≤ k and columns j0..j0+cols ≤ n of B.
        if csb == 1 {
            unsafe {
                simd::b_rows(
                    tile,
                    b.offset(k0 as isize * rsb + j0 as isize),
                    rsb,
                    depth,
                    cols,
                )
            };
        } else if rsb == 1 {
            unsafe {
                simd::b_columns(
                    tile,
                    b.offset(k0 as isize + j0 as isize * csb),
                    csb,
                    depth,
                    cols,
                )
            };
        } else {
            for j in 0..cols {
                let col = unsafe { b.offset((j0 + j) as isize * csb + k0 as isize * rsb) };
                for kk in 0..depth {
                    tile[kk / 2 * 2 * TILE_N + 2 * j + kk % 2] =
                        to_bf16(unsafe { *col.offset(kk as isize * rsb) });
                }
            }
        }
    }
}

/// The AVX-512 halves of packing: f32 → bf16 with `vcvtne2ps2bf16` (round to nearest even;
/// like every BF16 instruction it treats denormals as zero), and the 16×16 transposes of 32-bit
/// bf16 pairs that the strided layouts need.
mod simd {
    use std::arch::x86_64::*;

    use super::{TILE_ELEMS, TILE_K, TILE_N};

    /// Mask of the first `n` (≤ 16) lanes.
    #[inline]
    fn first(n: usize) -> __mmask16 {
        if n >= 16 {
            0xFFFF
        } else {
            (1u16 << n) - 1
        }
    }

    /// 32 bf16 of `lo` (lanes 0..16) then `hi` (16..32).
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    fn pack_halves(lo: __m512, hi: __m512) -> __m512i {
        // SAFETY: a register-to-register cast of the same width.
        unsafe { std::mem::transmute::<__m512bh, __m512i>(_mm512_cvtne2ps_pbh(hi, lo)) }
    }

    /// bf16 pairs: lane l of the result is (x[l], y[l]) for 16 values each of x and y.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    fn pairs(x: __m512, y: __m512) -> __m512i {
        let idx = _mm512_set_epi16(
            31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21, 5, 20,
            4, 19, 3, 18, 2, 17, 1, 16, 0,
        );
        _mm512_permutexvar_epi16(idx, pack_halves(x, y))
    }

    /// `n` (≤ 16) floats from `p`, zeros after.
    ///
    /// # Safety
    /// `p..p + n` must be readable.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn load(p: *const f32, n: usize) -> __m512 {
        if n == 0 {
            return _mm512_setzero_ps();
        }
        // SAFETY: the masked-off lanes are not read.
        unsafe { _mm512_maskz_loadu_ps(first(n), p) }
    }

    /// tile (as 16×16 u32) = transpose of `rows` (16×16 u32).
    #[inline]
    fn transpose_into(tile: &mut [u16], rows: &[[u32; 16]; 16]) {
        for (p, out) in tile.chunks_exact_mut(2 * TILE_N).enumerate() {
            for (j, pair) in out.chunks_exact_mut(2).enumerate() {
                let v = rows[j][p];
                pair[0] = v as u16;
                pair[1] = (v >> 16) as u16;
            }
        }
    }

    /// A tile from rows with contiguous k: row r is `a + r·rsa`, `cols` (≤ 32) long.
    ///
    /// # Safety
    /// Those `rows × cols` values must be readable; the CPU must have AVX512-BF16.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn a_rows(tile: &mut [u16], a: *const f32, rsa: isize, rows: usize, cols: usize) {
        debug_assert_eq!(tile.len(), TILE_ELEMS);
        for r in 0..rows {
            // SAFETY: row r, columns < cols (caller).
            let v = unsafe {
                let row = a.offset(r as isize * rsa);
                pack_halves(
                    load(row, cols.min(16)),
                    load(row.add(16), cols.saturating_sub(16)),
                )
            };
            // SAFETY: tile row r is 32 u16 = 64 bytes inside `tile`.
            unsafe { _mm512_storeu_si512(tile.as_mut_ptr().add(r * TILE_K).cast(), v) };
        }
    }

    /// A tile from columns with contiguous rows: column c is `a + c·csa`, `rows` (≤ 16) long.
    ///
    /// # Safety
    /// As [`a_rows`].
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn a_columns(tile: &mut [u16], a: *const f32, csa: isize, rows: usize, cols: usize) {
        let mut t = [[0u32; 16]; 16];
        for (p, out) in t.iter_mut().enumerate().take(cols.div_ceil(2)) {
            let c = 2 * p;
            // SAFETY: columns c and c + 1 (when < cols), rows < rows (caller).
            let (x, y) = unsafe {
                let x = load(a.offset(c as isize * csa), rows);
                let y = if c + 1 < cols {
                    load(a.offset((c + 1) as isize * csa), rows)
                } else {
                    _mm512_setzero_ps()
                };
                (x, y)
            };
            // SAFETY: `out` is 16 u32 = 64 bytes.
            unsafe { _mm512_storeu_si512(out.as_mut_ptr().cast(), pairs(x, y)) };
        }
        // t[p][r] = (A[r][2p], A[r][2p+1]): row r of the tile is column r of t.
        transpose_into(tile, &t);
    }

    /// B tile from rows with contiguous n: row kk is `b + kk·rsb`, `cols` (≤ 16) long.
    ///
    /// # Safety
    /// As [`a_rows`].
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn b_rows(tile: &mut [u16], b: *const f32, rsb: isize, depth: usize, cols: usize) {
        for p in 0..depth.div_ceil(2) {
            let kk = 2 * p;
            // SAFETY: rows kk and kk + 1 (when < depth), columns < cols (caller).
            let (x, y) = unsafe {
                let x = load(b.offset(kk as isize * rsb), cols);
                let y = if kk + 1 < depth {
                    load(b.offset((kk + 1) as isize * rsb), cols)
                } else {
                    _mm512_setzero_ps()
                };
                (x, y)
            };
            // SAFETY: tile row p is 64 bytes inside `tile`.
            unsafe {
                _mm512_storeu_si512(tile.as_mut_ptr().add(p * 2 * TILE_N).cast(), pairs(x, y))
            };
        }
    }

    /// B tile from columns with contiguous k: column j is `b + j·csb`, `depth` (≤ 32) long.
    ///
    /// # Safety
    /// As [`a_rows`].
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn b_columns(
        tile: &mut [u16],
        b: *const f32,
        csb: isize,
        depth: usize,
        cols: usize,
    ) {
        let mut t = [[0u32; 16]; 16];
        for (j, out) in t.iter_mut().enumerate().take(cols) {
            // SAFETY: column j, rows < depth (caller); `out` is 64 bytes.
            unsafe {
                let col = b.offset(j as isize * csb);
                let v = pack_halves(
                    load(col, depth.min(16)),
                    load(col.add(16), depth.saturating_sub(16)),
                );
                _mm512_storeu_si512(out.as_mut_ptr().cast(), v);
            }
        }
        // t[j][p] = (B[2p][j], B[2p+1][j]); tile row p holds those pairs for j = 0..16.
        transpose_into(tile, &t);
    }

    /// `row[j] = alpha·acc[j] + beta·row[j]` for a contiguous row of C (not read when beta = 0).
    ///
    /// # Safety
    /// `row..row + acc.len()` must be writable (and readable when beta ≠ 0).
    #[target_feature(enable = "avx512f")]
    pub unsafe fn update_row(row: *mut f32, acc: &[f32], alpha: f32, beta: f32) {
        let mask = first(acc.len());
        // SAFETY: `acc` has acc.len() ≤ 16 values; masked lanes of `row` are not touched.
        unsafe {
            let v = _mm512_mul_ps(
                _mm512_set1_ps(alpha),
                _mm512_maskz_loadu_ps(mask, acc.as_ptr()),
            );
            let out = if beta == 0.0 {
                v
            } else {
                _mm512_fmadd_ps(_mm512_set1_ps(beta), _mm512_maskz_loadu_ps(mask, row), v)
            };
            _mm512_mask_storeu_ps(row, mask, out);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::{MatMut, MatRef, Product};
    use rand::{Rng, SeedableRng};

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(to_bf16(1.0), 0x3F80);
        // 1 + 2⁻⁸ is halfway between 1 and 1 + 2⁻⁷: ties go to the even mantissa (1.0).
        assert_eq!(from_bf16(to_bf16(1.0 + 1.0 / 256.0)), 1.0);
        // 1 + 3·2⁻⁸ is halfway between 1 + 2⁻⁷ and 1 + 2⁻⁶: ties go to 1 + 2⁻⁶.
        assert_eq!(from_bf16(to_bf16(1.0 + 3.0 / 256.0)), 1.0 + 1.0 / 64.0);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
        assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
        assert_eq!(from_bf16(to_bf16(f32::INFINITY)), f32::INFINITY);
    }

    /// Reference: the same product with A and B rounded to bf16 first, summed in f64.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        (rsa, csa): (usize, usize),
        b: &[f32],
        (rsb, csb): (usize, usize),
        alpha: f32,
        beta: f32,
        c: &[f32],
    ) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for kk in 0..k {
                    let x = from_bf16(to_bf16(a[i * rsa + kk * csa])) as f64;
                    let y = from_bf16(to_bf16(b[kk * rsb + j * csb])) as f64;
                    s += x * y;
                }
                out[i * n + j] = (alpha as f64 * s + beta as f64 * c[i * n + j] as f64) as f32;
            }
        }
        out
    }

    #[test]
    fn amx_gemm_matches_a_bf16_reference_for_every_layout() {
        if !available() {
            eprintln!("no AMX-BF16 on this machine: nothing to compare (the f32 path is used)");
            return;
        }
        matches_the_bf16_reference(gemm_bf16);
    }

    /// Asserts that `gemm` gives [`reference`] up to the order of f32 sums, for shapes with edges
    /// in every dimension and every layout of A, B and C. `gemm` must be runnable here.
    pub(crate) fn matches_the_bf16_reference(gemm: Bf16Gemm) {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut packs = Packs::default();
        // Shapes with edges in every dimension, and the learner's real ones.
        for &(m, k, n) in &[
            (256, 256, 256),
            (33, 70, 17),
            (256, 31, 256),
            (64, 256, 1024),
            (17, 33, 49),
            (1024, 128, 128),
        ] {
            // Row-major, column-major, and every other element of a twice-as-wide buffer
            // (no unit stride: the scalar packing path); C row- or column-major.
            for a_layout in 0..3 {
                for b_layout in 0..3 {
                    for c_layout in 0..2 {
                        let (a_t, b_t) = (a_layout, b_layout);
                        let a: Vec<f32> =
                            (0..2 * m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
                        let b: Vec<f32> =
                            (0..2 * k * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
                        let c0: Vec<f32> = (0..m * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
                        let sa = [(k, 1), (1, m), (2 * k, 2)][a_layout];
                        let sb = [(n, 1), (1, k), (2 * n, 2)][b_layout];
                        let sc = [(n, 1), (1, m)][c_layout];
                        // C as the reference holds it (row-major) → in layout `sc`, and back.
                        let to_layout = |rm: &[f32]| {
                            let mut v = vec![0.0; m * n];
                            for i in 0..m {
                                for j in 0..n {
                                    v[i * sc.0 + j * sc.1] = rm[i * n + j];
                                }
                            }
                            v
                        };
                        for (alpha, beta) in [(1.0, 0.0), (1.0, 1.0), (0.5, 1.0)] {
                            let mut c = if beta == 0.0 {
                                vec![f32::NAN; m * n]
                            } else {
                                to_layout(&c0)
                            };
                            // SAFETY: the caller vouches that `gemm` runs here; shapes match
                            // the buffers.
                            let view = |ptr, rows, cols, (rs, cs): (usize, usize)| MatRef {
                                ptr,
                                rows,
                                cols,
                                rs: rs as isize,
                                cs: cs as isize,
                            };
                            let product = Product {
                                alpha,
                                a: view(a.as_ptr(), m, k, sa),
                                b: view(b.as_ptr(), k, n, sb),
                                beta,
                                c: MatMut {
                                    ptr: c.as_mut_ptr(),
                                    rows: m,
                                    cols: n,
                                    rs: sc.0 as isize,
                                    cs: sc.1 as isize,
                                },
                            };
                            unsafe { gemm(&mut packs, &product) };
                            let want =
                                to_layout(&reference(m, k, n, &a, sa, &b, sb, alpha, beta, &c0));
                            let worst = c
                                .iter()
                                .zip(&want)
                                // A NaN (C left unwritten, or beta = 0 read it) counts as ∞:
                                // f32::max would drop it.
                                .map(|(x, y)| (x - y).abs())
                                .map(|d| if d.is_nan() { f32::INFINITY } else { d })
                                .fold(0.0f32, f32::max);
                            // Only the f32 summation order differs from the reference.
                            assert!(
                                worst < 1e-4 * (k as f32).sqrt(),
                                "{m}×{k}×{n} layouts {a_t}/{b_t}/{c_layout} alpha={alpha} \
                                 beta={beta}: {worst}"
                            );
                        }
                    }
                }
            }
        }
    }
}
