//! Our AVX-512 and AVX2 f32 GEMMs against an f64 product of the same f32 inputs, on the shapes and
//! strides the engine uses (row-major, column-major, general strides; edges that are not multiples
//! of the kernels' 12 × 32 and 6 × 16 blocks; k longer than one packed block; alpha, beta 0 and
//! not).

use mlp::{avx2, avx512, skinny, MatMut, MatRef, Product};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// A matrix of `rows × cols` stored with the given strides in a buffer big enough for them.
struct Strided {
    data: Vec<f32>,
    rs: isize,
    cs: isize,
}

impl Strided {
    fn new(rows: usize, cols: usize, layout: Layout, rng: &mut Pcg64) -> Self {
        let (rs, cs) = match layout {
            Layout::RowMajor => (cols as isize, 1),
            Layout::ColMajor => (1, rows as isize),
            // Padded rows and every other column: neither stride is 1.
            Layout::General => (2 * cols as isize + 3, 2),
        };
        let len = (rows.max(1) - 1) as isize * rs + (cols.max(1) - 1) as isize * cs + 1;
        let data = (0..len).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
        Strided { data, rs, cs }
    }

    fn view(&self, rows: usize, cols: usize) -> MatRef<f32> {
        MatRef {
            ptr: self.data.as_ptr(),
            rows,
            cols,
            rs: self.rs,
            cs: self.cs,
        }
    }

    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[(i as isize * self.rs + j as isize * self.cs) as usize]
    }
}

#[derive(Clone, Copy, Debug)]
enum Layout {
    RowMajor,
    ColMajor,
    General,
}

/// Either kernel's entry point (they share `matrixmultiply::sgemm`'s contract and `Packs`).
type Gemm = mlp::F32Gemm;

#[allow(clippy::too_many_arguments)]
fn check(
    gemm: Gemm,
    m: usize,
    k: usize,
    n: usize,
    la: Layout,
    lb: Layout,
    lc: Layout,
    alpha: f32,
    beta: f32,
    rng: &mut Pcg64,
) {
    let a = Strided::new(m, k, la, rng);
    let b = Strided::new(k, n, lb, rng);
    let mut c = Strided::new(m, n, lc, rng);
    // NaN where C is not read (beta = 0) must not leak into the result.
    if beta == 0.0 {
        c.data.fill(f32::NAN);
    }
    let before: Vec<f32> = c.data.clone();
    let mut packs = avx512::Packs::default();
    // SAFETY: available() was checked by the caller; the strides describe matrices inside `data`.
    let product = Product {
        alpha,
        a: a.view(m, k),
        b: b.view(k, n),
        beta,
        c: MatMut {
            ptr: c.data.as_mut_ptr(),
            rows: m,
            cols: n,
            rs: c.rs,
            cs: c.cs,
        },
    };
    unsafe { gemm(&mut packs, &product) };
    let mut touched = vec![false; c.data.len()];
    for i in 0..m {
        for j in 0..n {
            let at = (i as isize * c.rs + j as isize * c.cs) as usize;
            touched[at] = true;
            let ab: f64 = (0..k).map(|p| a.at(i, p) as f64 * b.at(p, j) as f64).sum();
            let scale: f64 = (0..k)
                .map(|p| (a.at(i, p) as f64 * b.at(p, j) as f64).abs())
                .sum();
            let old = if beta == 0.0 { 0.0 } else { before[at] as f64 };
            let want = alpha as f64 * ab + beta as f64 * old;
            let got = c.data[at] as f64;
            // f32 sums of k products: error ≲ k·ε·Σ|terms|.
            let tol = 1e-6
                * (k as f64 + 2.0)
                * (alpha.abs() as f64 * scale + beta.abs() as f64 * old.abs() + 1e-3);
            assert!(
                (got - want).abs() <= tol,
                "m {m} k {k} n {n} {la:?}·{lb:?}→{lc:?} alpha {alpha} beta {beta}: C[{i},{j}] = {got}, want {want}"
            );
        }
    }
    // Nothing outside C's m × n (the padding between strided rows) was written.
    for (at, (&now, &was)) in c.data.iter().zip(&before).enumerate() {
        if !touched[at] {
            assert!(now.to_bits() == was.to_bits(), "wrote outside C at {at}");
        }
    }
}

/// The engine's three products — forward (row · col-major W), weight gradient (col · row), input
/// gradient (row · row) — at the learner's sizes and at edges; then every layout of A, B and C
/// with alpha and beta 0 and not.
fn check_all(gemm: Gemm, rng: &mut Pcg64) {
    use Layout::*;
    for (m, k, n) in [
        (512, 32, 256),
        (256, 512, 256),
        (512, 256, 32),
        (12, 8, 16),
        (6, 8, 8),
        (13, 129, 33),
        (37, 300, 70),
        (7, 520, 23),
        (1024, 256, 256),
    ] {
        check(gemm, m, k, n, RowMajor, ColMajor, RowMajor, 1.0, 0.0, rng);
        check(gemm, m, k, n, ColMajor, RowMajor, RowMajor, 1.0, 1.0, rng);
        check(gemm, m, k, n, RowMajor, RowMajor, RowMajor, 1.0, 0.0, rng);
    }
    for (alpha, beta) in [(0.5, 0.0), (-1.5, 0.25), (1.0, 1.0)] {
        for la in [RowMajor, ColMajor, General] {
            for lb in [RowMajor, ColMajor, General] {
                for lc in [RowMajor, ColMajor, General] {
                    check(gemm, 29, 300, 45, la, lb, lc, alpha, beta, rng);
                }
            }
        }
    }
}

#[test]
fn avx512_gemm_matches_an_f64_product_on_every_layout_and_edge() {
    if !avx512::available() {
        eprintln!("skipped: this CPU has no AVX-512F (the AVX2 test covers the shared packing)");
        return;
    }
    check_all(avx512::gemm_f32, &mut Pcg64::seed_from_u64(11));
}

#[test]
fn avx2_gemm_matches_an_f64_product_on_every_layout_and_edge() {
    if !avx2::available() {
        eprintln!("skipped: this CPU has no AVX2 + FMA (f32 products run on matrixmultiply)");
        return;
    }
    check_all(avx2::gemm_f32, &mut Pcg64::seed_from_u64(12));
}

/// The output layers' products at the learner's sizes — forward dots (1024 × 128 · 128 × 1 and
/// × 4), weight gradients (1 and 4 rows from k = 1024), input gradients (k = 1 and 4) — then
/// edges of the register chunks and every layout (those that are not skinny run on
/// matrixmultiply, which must be called right too).
#[test]
fn skinny_gemm_matches_an_f64_product_on_every_layout_and_edge() {
    use Layout::*;
    if !skinny::available() {
        eprintln!("skipped: this CPU has no AVX2 + FMA (skinny products run on matrixmultiply)");
        return;
    }
    let rng = &mut Pcg64::seed_from_u64(13);
    let gemm: Gemm = skinny::gemm_f32;
    for n in [1, 4] {
        // Forward: input (row-major) · Wᵀ (W row-major, read column-major).
        check(
            gemm, 1024, 128, n, RowMajor, ColMajor, RowMajor, 1.0, 0.0, rng,
        );
        check(gemm, 1, 128, n, RowMajor, ColMajor, RowMajor, 1.0, 0.0, rng);
        // Weight gradient: curᵀ (cur row-major, read column-major) · input, accumulated or not.
        check(
            gemm, n, 1024, 128, ColMajor, RowMajor, RowMajor, 1.0, 0.0, rng,
        );
        check(
            gemm, n, 1024, 128, ColMajor, RowMajor, RowMajor, 1.0, 1.0, rng,
        );
        // Input gradient: cur · W.
        check(
            gemm, 1024, n, 128, RowMajor, RowMajor, RowMajor, 1.0, 0.0, rng,
        );
    }
    for (m, k, n) in [
        (1, 1, 1),
        (5, 7, 3),
        (3, 9, 7),
        (7, 300, 33),
        (300, 5, 50),
        (13, 17, 2),
        (6, 0, 20),
        (9, 31, 16),
        (2, 64, 15),
    ] {
        for (alpha, beta) in [(1.0, 0.0), (-1.5, 0.25)] {
            for la in [RowMajor, ColMajor, General] {
                for lb in [RowMajor, ColMajor, General] {
                    for lc in [RowMajor, ColMajor, General] {
                        check(gemm, m, k, n, la, lb, lc, alpha, beta, rng);
                    }
                }
            }
        }
    }
}

/// A dots product's row does not depend on the rows beside it: one row alone gives the bits it
/// gets in a batch of 1024 (what lets an actor's batch-1 forward match a training forward).
#[test]
fn skinny_dots_give_a_row_the_same_bits_at_any_batch() {
    if !skinny::available() {
        eprintln!("skipped: this CPU has no AVX2 + FMA");
        return;
    }
    let rng = &mut Pcg64::seed_from_u64(14);
    let (m, k, n) = (1024, 131, 4);
    let a: Vec<f32> = (0..m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let w: Vec<f32> = (0..n * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let run = |rows: usize, a: &[f32]| {
        let mut c = vec![0.0f32; rows * n];
        let mut packs = avx512::Packs::default();
        // SAFETY: AVX2 + FMA checked; a is rows × k, w is n × k read as k × n, c is rows × n.
        let product = Product::new(
            1.0,
            MatRef::row_major(a, rows, k, k),
            MatRef::row_major(&w, n, k, k).t(),
            0.0,
            MatMut::row_major(&mut c, rows, n),
        );
        unsafe { skinny::gemm_f32(&mut packs, &product) };
        c
    };
    let all = run(m, &a);
    for r in [0, 1, 517, 1023] {
        let one = run(1, &a[r * k..(r + 1) * k]);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one), bits(&all[r * n..(r + 1) * n]), "row {r}");
    }
}
