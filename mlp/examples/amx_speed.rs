//! AMX bf16 GEMM against matrixmultiply's f32 sgemm on the learner's shapes and layouts:
//! `cargo run --release -p mlp --example amx_speed` (needs an AMX-BF16 CPU).
use std::time::Instant;
fn main() {
    assert!(
        mlp::amx::available(),
        "this CPU has no AMX-BF16 (or Linux did not grant it)"
    );
    let mut packs = mlp::amx::Packs::default();
    for &(m, k, n, at, bt) in &[
        (256usize, 256usize, 256usize, false, true),
        (256, 256, 256, true, false),
        (256, 256, 256, false, false),
        (1024, 256, 256, false, true),
        (256, 1024, 256, true, false),
    ] {
        let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
        let mut c = vec![0f32; m * n];
        let sa = if at {
            (1isize, m as isize)
        } else {
            (k as isize, 1)
        };
        let sb = if bt {
            (1isize, k as isize)
        } else {
            (n as isize, 1)
        };
        let reps = 200;
        // Mean seconds per call of `gemm` over `reps` calls.
        let time = |gemm: &mut dyn FnMut()| {
            let t = Instant::now();
            for _ in 0..reps {
                gemm();
            }
            t.elapsed().as_secs_f64() / reps as f64
        };
        let (rsc, csc) = (n as isize, 1);
        // SAFETY (both): the shapes and strides describe a, b and c exactly.
        let f = time(&mut || unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                sa.0,
                sa.1,
                b.as_ptr(),
                sb.0,
                sb.1,
                0.0,
                c.as_mut_ptr(),
                rsc,
                csc,
            )
        });
        let g = time(&mut || unsafe {
            mlp::amx::gemm_bf16(
                &mut packs,
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                sa.0,
                sa.1,
                b.as_ptr(),
                sb.0,
                sb.1,
                0.0,
                c.as_mut_ptr(),
                rsc,
                csc,
            )
        });
        let fl = 2.0 * (m * k * n) as f64;
        println!("{m}x{k}x{n} at={at} bt={bt}: sgemm {:.1} us ({:.0} GF/s), amx {:.1} us ({:.0} GF/s) {:.2}x", f * 1e6, fl / f / 1e9, g * 1e6, fl / g / 1e9, f / g);
    }
}
