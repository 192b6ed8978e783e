//! The bf16 path (AMX or AVX512-BF16) against an f64 reference of the same net: forward, weight
//! and input gradients agree to bf16 precision. Where the CPU has neither, `Matmul::Bf16` must
//! fall back to f32 and give the f32 results bit for bit.

use mlp::{Activation, Matmul, Mlp, MlpSpec, Workspace};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// ‖a − b‖ / ‖b‖.
fn rel_err(a: &[f32], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

struct Pass<T> {
    out: Vec<T>,
    grads: Vec<T>,
    dx: Vec<T>,
}

fn pass<T: mlp::Scalar>(
    net: &Mlp<T>,
    ws: &mut Workspace<T>,
    x: &[T],
    w: &[T],
    batch: usize,
) -> Pass<T> {
    let out = net.forward(x, batch, ws).to_vec();
    let mut grads = vec![T::ZERO; net.num_params()];
    let mut dx = vec![T::ZERO; x.len()];
    net.backward(x, batch, ws, w, Some(&mut grads), false, Some(&mut dx));
    Pass { out, grads, dx }
}

#[test]
fn bf16_products_track_the_f64_reference_or_fall_back_to_f32() {
    // The critic of the study's DDPG (28 inputs + 4 actions → 3 × 256 → 1) on a learner batch.
    let spec = MlpSpec::relu(32, &[256, 256, 256], 1, Activation::Identity);
    let batch = 256;
    let mut rng = Pcg64::seed_from_u64(3);
    let net64 = Mlp::<f64>::new(spec.clone(), &mut rng);
    let x64: Vec<f64> = (0..batch * 32).map(|_| rng.gen_range(-2.0..2.0)).collect();
    let w64: Vec<f64> = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let mut net = Mlp::<f32>::zeros(spec);
    for (p, &q) in net.params_mut().iter_mut().zip(net64.params()) {
        *p = q as f32;
    }
    let x: Vec<f32> = x64.iter().map(|&v| v as f32).collect();
    let w: Vec<f32> = w64.iter().map(|&v| v as f32).collect();

    let reference = pass(
        &net64,
        &mut Workspace::new(&net64, batch),
        &x64,
        &w64,
        batch,
    );
    let f32_pass = pass(&net, &mut Workspace::new(&net, batch), &x, &w, batch);
    let mut ws = Workspace::new(&net, batch).with_matmul(Matmul::Bf16);
    let bf16_pass = pass(&net, &mut ws, &x, &w, batch);

    let errs = [
        rel_err(&bf16_pass.out, &reference.out),
        rel_err(&bf16_pass.grads, &reference.grads),
        rel_err(&bf16_pass.dx, &reference.dx),
    ];
    let f32_errs = [
        rel_err(&f32_pass.out, &reference.out),
        rel_err(&f32_pass.grads, &reference.grads),
        rel_err(&f32_pass.dx, &reference.dx),
    ];
    let show = |e: [f64; 3]| format!("{:.1e} / {:.1e} / {:.1e}", e[0], e[1], e[2]);
    println!(
        "matmul {:?}: relative errors vs f64, output / weight grads / input grads: {} (f32: {})",
        ws.matmul(),
        show(errs),
        show(f32_errs)
    );
    if ws.matmul() == Matmul::Bf16 {
        // bf16 keeps 8 mantissa bits (rounding ≤ 2⁻⁹ per input); sums that cancel — gradients
        // summed over a batch of mixed signs — magnify that by ~√k, to a few percent: far below
        // minibatch noise. f32 is ~10⁻⁷: the gap proves the bf16 path ran.
        let bounds = [1e-2, 0.1, 0.1];
        let names = ["output", "weight gradients", "input gradients"];
        for ((what, e), bound) in names.iter().zip(errs).zip(bounds) {
            assert!(e < bound, "{what}: relative error {e:.2e} vs f64");
            assert!(
                e > 1e-5,
                "{what}: {e:.2e} is f32 precision: the bf16 path did not run"
            );
        }
    } else {
        assert_eq!(bf16_pass.out, f32_pass.out);
        assert_eq!(bf16_pass.grads, f32_pass.grads);
        assert_eq!(bf16_pass.dx, f32_pass.dx);
    }
}
