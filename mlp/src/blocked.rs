//! The GotoBLAS loop around our f32 register kernels ([`crate::avx512`], [`crate::avx2`]): B is
//! packed per block of `KC` rows into zero-padded panels of `NR` columns (`[p][NR]`), so a kernel
//! reads it sequentially whatever its strides; A is read in place when it is row- or column-major
//! (the engine's three products), packed into `MR`-row panels otherwise and for the last rows.
//! The buffers live in the caller's [`Packs`]: a training step allocates nothing once they have
//! grown.

/// Packing buffers for A and B, grown on first use to the largest GEMM seen.
#[derive(Debug, Clone, Default)]
pub struct Packs {
    a: Vec<f32>,
    b: Vec<f32>,
}

use crate::product::{MatRef, Product};

/// The entry point every GEMM kernel shares: its packing buffers `P` and the product.
pub type GemmFn<P> = unsafe fn(&mut P, &Product<f32>);

/// The entry point our f32 kernels share (`avx2::gemm_f32`, `avx512::gemm_f32`).
pub type F32Gemm = GemmFn<Packs>;

/// A register kernel: one `MR × NR` block of C from `KC`-deep panels.
pub(crate) trait Kernel {
    /// Rows of C one call computes (one broadcast of A each per k).
    const MR: usize;
    /// Columns of C one call computes (a whole number of vector registers).
    const NR: usize;
    /// Rows of B (columns of A) per packed block, sized so B's panel stays in L1.
    const KC: usize;

    /// One block of C from A's panel at `a` and B's packed panel `b` (`[kc][NR]`). A's element
    /// (r, p) is at `a + r·step + p` when `ROWS` (row-major A), else at `a + p·step + r` (a packed
    /// panel, or column-major A).
    ///
    /// # Safety
    /// The kernel's instruction set must be available; `a` must hold MR rows × kc of A as
    /// described; `out` must describe the caller's C.
    unsafe fn block<const ROWS: bool>(
        block: &Block,
        a: *const f32,
        step: isize,
        b: &[f32],
        out: &Out,
    );

    /// One full panel of B from `NR` columns that are each contiguous in p (B read transposed:
    /// the forward product's Wᵀ): column j's element p at `b + j·csb + p` → `panel[p·NR + j]`.
    /// Element by element here; a kernel may transpose whole register blocks instead.
    ///
    /// # Safety
    /// `b` must hold NR columns of `kc` contiguous floats, `csb` apart; `panel` is kc × NR.
    unsafe fn pack_columns(panel: &mut [f32], kc: usize, b: *const f32, csb: isize) {
        // SAFETY: the caller's contract.
        unsafe { pack_column_rows(panel, Self::NR, 0..kc, b, csb) }
    }
}

/// Rows `rows` of a panel of `nr` columns packed element by element, as
/// [`Kernel::pack_columns`]: the whole panel by default, the rows past a kernel's register
/// blocks otherwise.
///
/// # Safety
/// As [`Kernel::pack_columns`], with `rows.end ≤ kc` and `nr` the panel's column count.
pub(crate) unsafe fn pack_column_rows(
    panel: &mut [f32],
    nr: usize,
    rows: std::ops::Range<usize>,
    b: *const f32,
    csb: isize,
) {
    for j in 0..nr {
        // SAFETY: column j < nr, rows < kc (caller).
        let col = unsafe { std::slice::from_raw_parts(b.offset(j as isize * csb), rows.end) };
        for p in rows.clone() {
            panel[p * nr + j] = col[p];
        }
    }
}

/// One block of C: its k extent, scaling and top-left corner.
pub(crate) struct Block {
    pub kc: usize,
    pub alpha: f32,
    pub beta: f32,
    pub i0: usize,
    pub j0: usize,
}

/// Where a kernel writes: the caller's C and its shape.
pub(crate) struct Out {
    pub c: *mut f32,
    pub rsc: isize,
    pub csc: isize,
    pub m: usize,
    pub n: usize,
}

impl Out {
    /// Writes one row of a block, `lanes` (NR values of A·B), as `alpha·lanes + beta·C` over
    /// the columns that lie inside C, element by element: the path for edge blocks and strided C.
    ///
    /// # Safety
    /// `i0 + r < m` and `j0 < n` must hold; `self` must describe the caller's C.
    pub unsafe fn write_row(&self, block: &Block, r: usize, lanes: &[f32]) {
        let cols = (self.n - block.j0).min(lanes.len());
        // SAFETY: row i0 + r < m (caller), columns j0..j0+cols < n.
        let c_row = unsafe {
            self.c
                .offset((block.i0 + r) as isize * self.rsc + block.j0 as isize * self.csc)
        };
        for (j, &v) in lanes.iter().enumerate().take(cols) {
            // SAFETY: column j0 + j < n.
            let p = unsafe { c_row.offset(j as isize * self.csc) };
            unsafe {
                *p = if block.beta == 0.0 {
                    block.alpha * v
                } else {
                    block.alpha * v + block.beta * *p
                }
            };
        }
    }
}

/// `p`'s product in f32 on kernel `K` (beta = 0: C is not read).
///
/// # Safety
/// `K`'s instruction set must be available; `p`'s views must describe matrices inside live
/// allocations, and C must not alias A or B.
pub(crate) unsafe fn gemm<K: Kernel>(packs: &mut Packs, p: &Product<f32>) {
    let (m, k, n) = p.dims();
    let (alpha, beta) = (p.alpha, p.beta);
    let (a, rsa, csa) = (p.a.ptr, p.a.rs, p.a.cs);
    let (b, rsb) = (p.b.ptr, p.b.rs);
    let (c, rsc, csc) = (p.c.ptr, p.c.rs, p.c.cs);
    let (mr, nr) = (K::MR, K::NR);
    let (mp, np) = (m.div_ceil(mr), n.div_ceil(nr));
    let c = Out { c, rsc, csc, m, n };
    // Row- or column-major A is read in place; only a last panel of fewer than MR rows, or an A
    // with neither stride 1, is copied (zero-padded) into `packs.a`.
    let in_place = csa == 1 || rsa == 1;
    let full = if in_place { m / mr } else { 0 };
    let mut k0 = 0;
    while k0 < k {
        let kc = (k - k0).min(K::KC);
        let a_block = a.offset(k0 as isize * csa);
        // SAFETY: rows k0..k0+kc of B and columns k0..k0+kc of A lie inside the caller's matrices.
        unsafe {
            let b_block = MatRef {
                ptr: b.offset(k0 as isize * rsb),
                rows: kc,
                ..p.b
            };
            pack_b::<K>(&mut packs.b, b_block);
            let a_panel = MatRef {
                ptr: a_block,
                cols: kc,
                ..p.a
            };
            pack_a(&mut packs.a, mr, full, a_panel);
        }
        // Later k blocks add to what the first wrote.
        let beta = if k0 == 0 { beta } else { 1.0 };
        for jp in 0..np {
            let bp = &packs.b[jp * kc * nr..(jp + 1) * kc * nr];
            for ip in 0..mp {
                let block = Block {
                    kc,
                    alpha,
                    beta,
                    i0: ip * mr,
                    j0: jp * nr,
                };
                // SAFETY: K's instructions are available (caller); panel ip of A is rows ip·MR..
                // of the caller's A (full panels read in place) or of the packed copy; the block
                // is clipped to C's m × n when written.
                unsafe {
                    if ip >= full {
                        let ap = packs.a.as_ptr().add((ip - full) * kc * mr);
                        K::block::<false>(&block, ap, mr as isize, bp, &c)
                    } else if csa == 1 {
                        let ap = a_block.offset((ip * mr) as isize * rsa);
                        K::block::<true>(&block, ap, rsa, bp, &c)
                    } else {
                        K::block::<false>(&block, a_block.add(ip * mr), csa, bp, &c)
                    }
                }
            }
        }
        k0 += kc;
    }
}

/// Panels `first..` of A (m × kc) → `[.][kc][mr]`, zero-padded rows.
///
/// # Safety
/// `a` must describe a matrix inside a live allocation.
unsafe fn pack_a(buf: &mut Vec<f32>, mr: usize, first: usize, a: MatRef<f32>) {
    let (m, kc, rsa, csa) = (a.rows, a.cols, a.rs, a.cs);
    let a = a.ptr;
    let len = (m.div_ceil(mr) - first) * kc * mr;
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    for (q, panel) in buf[..len].chunks_exact_mut(kc * mr).enumerate() {
        let i0 = (first + q) * mr;
        let rows = (m - i0).min(mr);
        if rows < mr {
            panel.fill(0.0);
        }
        for r in 0..rows {
            // SAFETY: row i0 + r < m, columns 0..kc.
            let row = unsafe { a.offset((i0 + r) as isize * rsa) };
            for p in 0..kc {
                panel[p * mr + r] = unsafe { *row.offset(p as isize * csa) };
            }
        }
    }
}

/// B (kc × n) → `[np][kc][NR]`, zero-padded columns. Full panels of a row-major B are copied
/// NR floats at a time, of a column-major B (Wᵀ) by [`Kernel::pack_columns`]; the last, narrower
/// panel element by element.
///
/// # Safety
/// `b` must describe a matrix inside a live allocation.
unsafe fn pack_b<K: Kernel>(buf: &mut Vec<f32>, b: MatRef<f32>) {
    let (kc, n, rsb, csb) = (b.rows, b.cols, b.rs, b.cs);
    let b = b.ptr;
    let nr = K::NR;
    let len = n.div_ceil(nr) * kc * nr;
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    for (jp, panel) in buf[..len].chunks_exact_mut(kc * nr).enumerate() {
        let j0 = jp * nr;
        let cols = (n - j0).min(nr);
        // SAFETY (all three arms): columns j0..j0+cols < n, rows 0..kc of the caller's B.
        if cols == nr && csb == 1 {
            for (p, row) in panel.chunks_exact_mut(nr).enumerate() {
                let src = unsafe {
                    std::slice::from_raw_parts(b.offset(p as isize * rsb + j0 as isize), nr)
                };
                row.copy_from_slice(src);
            }
        } else if cols == nr && rsb == 1 {
            unsafe { K::pack_columns(panel, kc, b.offset(j0 as isize * csb), csb) };
        } else {
            panel.fill(0.0);
            for j in 0..cols {
                let col = unsafe { b.offset((j0 + j) as isize * csb) };
                for p in 0..kc {
                    panel[p * nr + j] = unsafe { *col.offset(p as isize * rsb) };
                }
            }
        }
    }
}
