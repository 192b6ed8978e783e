#![allow(clippy::needless_range_loop)]
//! The engine against independent references: central finite differences in f64 for every
//! gradient, f32 against f64, threads against one thread, save → load, and inference against the
//! training forward.

use mlp::io::{mlp_tensors, read_mlp, to_bytes};
use mlp::parallel::{shard_rows, sum_into};
use mlp::{Activation, Inference, Mlp, MlpSpec, Threads, Workspace};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn random_vec(rng: &mut Pcg64, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| rng.gen_range(-scale..scale)).collect()
}

/// L(params, x) = Σ w ⊙ net(x): a generic linear functional of the output.
fn loss(net: &Mlp<f64>, x: &[f64], batch: usize, w: &[f64]) -> f64 {
    let mut ws = Workspace::new(net, batch);
    net.forward(x, batch, &mut ws)
        .iter()
        .zip(w)
        .map(|(y, w)| y * w)
        .sum()
}

fn check_fd(spec: MlpSpec, batch: usize, seed: u64) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut net = Mlp::<f64>::new(spec.clone(), &mut rng);
    // Biases away from zero so ReLU kinks are far from every pre-activation.
    let x = random_vec(&mut rng, batch * net.input_dim(), 1.0);
    let w = random_vec(&mut rng, batch * net.output_dim(), 1.0);
    let mut ws = Workspace::new(&net, batch);
    net.forward(&x, batch, &mut ws);
    let mut grads = vec![0.0; net.num_params()];
    let mut dx = vec![0.0; x.len()];
    net.backward(
        &x,
        batch,
        &mut ws,
        &w,
        Some(&mut grads),
        false,
        Some(&mut dx),
    );
    let h = 1e-6;
    let mut worst = 0.0f64;
    for i in 0..net.num_params() {
        let orig = net.params()[i];
        net.params_mut()[i] = orig + h;
        let lp = loss(&net, &x, batch, &w);
        net.params_mut()[i] = orig - h;
        let lm = loss(&net, &x, batch, &w);
        net.params_mut()[i] = orig;
        let fd = (lp - lm) / (2.0 * h);
        let err = (fd - grads[i]).abs() / (1.0 + fd.abs());
        worst = worst.max(err);
        assert!(
            err < 3e-6,
            "{spec:?} param {i}: analytic {} vs fd {fd}",
            grads[i]
        );
    }
    let mut x2 = x.clone();
    for i in 0..x.len() {
        x2[i] = x[i] + h;
        let lp = loss(&net, &x2, batch, &w);
        x2[i] = x[i] - h;
        let lm = loss(&net, &x2, batch, &w);
        x2[i] = x[i];
        let fd = (lp - lm) / (2.0 * h);
        assert!(
            (fd - dx[i]).abs() / (1.0 + fd.abs()) < 3e-6,
            "input {i}: analytic {} vs fd {fd}",
            dx[i]
        );
    }
    assert!(
        grads.iter().any(|g| g.abs() > 1e-3),
        "gradients must not be trivially zero"
    );
    eprintln!("{spec:?}: worst relative error {worst:.2e}");
}

#[test]
fn gradients_match_finite_differences() {
    check_fd(MlpSpec::relu(6, &[9, 8], 3, Activation::Identity), 5, 1);
    check_fd(MlpSpec::relu(6, &[9, 8, 7], 4, Activation::Tanh), 3, 2);
    check_fd(
        MlpSpec {
            sizes: vec![4, 5, 2],
            hidden: Activation::Tanh,
            output: Activation::Identity,
        },
        4,
        3,
    );
    check_fd(MlpSpec::relu(3, &[], 2, Activation::Tanh), 2, 4);
}

#[test]
fn accumulate_adds_and_none_skips_weight_gradients() {
    let mut rng = Pcg64::seed_from_u64(9);
    let net = Mlp::<f64>::new(MlpSpec::relu(4, &[8], 2, Activation::Identity), &mut rng);
    let x = random_vec(&mut rng, 3 * 4, 1.0);
    let w = random_vec(&mut rng, 3 * 2, 1.0);
    let mut ws = Workspace::new(&net, 3);
    net.forward(&x, 3, &mut ws);
    let mut g1 = vec![0.0; net.num_params()];
    net.backward(&x, 3, &mut ws, &w, Some(&mut g1), false, None);
    let mut g2 = g1.clone();
    net.backward(&x, 3, &mut ws, &w, Some(&mut g2), true, None);
    for (a, b) in g1.iter().zip(&g2) {
        assert!((2.0 * a - b).abs() < 1e-12);
    }
    let mut dx_only = vec![0.0; x.len()];
    let mut dx_full = vec![0.0; x.len()];
    net.backward(&x, 3, &mut ws, &w, None, false, Some(&mut dx_only));
    net.backward(&x, 3, &mut ws, &w, Some(&mut g1), false, Some(&mut dx_full));
    assert_eq!(dx_only, dx_full);
}

fn to_f32(net: &Mlp<f64>) -> Mlp<f32> {
    let mut out = Mlp::<f32>::zeros(net.spec().clone());
    for (d, s) in out.params_mut().iter_mut().zip(net.params()) {
        *d = *s as f32;
    }
    out
}

#[test]
fn f32_agrees_with_f64_at_study_sizes() {
    let mut rng = Pcg64::seed_from_u64(5);
    let batch = 64;
    let net64 = Mlp::<f64>::new(
        MlpSpec::relu(32, &[256, 256, 256], 1, Activation::Identity),
        &mut rng,
    );
    let net32 = to_f32(&net64);
    let x64 = random_vec(&mut rng, batch * 32, 2.0);
    let x32: Vec<f32> = x64.iter().map(|&v| v as f32).collect();
    let w64 = random_vec(&mut rng, batch, 1.0);
    let w32: Vec<f32> = w64.iter().map(|&v| v as f32).collect();
    let (mut ws64, mut ws32) = (Workspace::new(&net64, batch), Workspace::new(&net32, batch));
    let y64 = net64.forward(&x64, batch, &mut ws64).to_vec();
    let y32 = net32.forward(&x32, batch, &mut ws32).to_vec();
    let scale = y64.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (a, b) in y32.iter().zip(&y64) {
        assert!((*a as f64 - b).abs() <= 1e-5 * scale, "{a} vs {b}");
    }
    let mut g64 = vec![0.0; net64.num_params()];
    let mut g32 = vec![0.0f32; net32.num_params()];
    net64.backward(&x64, batch, &mut ws64, &w64, Some(&mut g64), false, None);
    net32.backward(&x32, batch, &mut ws32, &w32, Some(&mut g32), false, None);
    let gscale = g64.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (i, (a, b)) in g32.iter().zip(&g64).enumerate() {
        assert!(
            (*a as f64 - b).abs() <= 2e-5 * gscale,
            "grad {i}: {a} vs {b}"
        );
    }
}

#[test]
fn threaded_gradients_equal_single_threaded() {
    let mut rng = Pcg64::seed_from_u64(11);
    let batch = 256;
    let net = to_f32(&Mlp::<f64>::new(
        MlpSpec::relu(32, &[256, 256], 4, Activation::Tanh),
        &mut rng,
    ));
    let x: Vec<f32> = (0..batch * 32).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let w: Vec<f32> = (0..batch * 4).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let mut ws = Workspace::new(&net, batch);
    net.forward(&x, batch, &mut ws);
    let mut whole = vec![0.0f32; net.num_params()];
    net.backward(&x, batch, &mut ws, &w, Some(&mut whole), false, None);
    for threads in [2, 3] {
        let pool = Threads::new(threads);
        let mut shards: Vec<(Workspace<f32>, Vec<f32>)> = (0..threads)
            .map(|_| (Workspace::new(&net, batch), vec![0.0; net.num_params()]))
            .collect();
        pool.for_each_shard(batch, &mut shards, |_, rows, (ws, g)| {
            let xs = &x[rows.start * 32..rows.end * 32];
            let ws_rows = rows.len();
            net.forward(xs, ws_rows, ws);
            net.backward(
                xs,
                ws_rows,
                ws,
                &w[rows.start * 4..rows.end * 4],
                Some(g),
                false,
                None,
            );
        });
        let mut reduced = vec![0.0f32; net.num_params()];
        sum_into(&mut reduced, shards.iter().map(|(_, g)| g.as_slice()));
        let scale = whole.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (a, b) in reduced.iter().zip(&whole) {
            assert!(
                (a - b).abs() <= 1e-5 * scale,
                "{threads} threads: {a} vs {b}"
            );
        }
        assert_eq!(shard_rows(batch, threads, 0).start, 0);
    }
}

#[test]
fn inference_is_bit_identical_to_the_training_forward() {
    let mut rng = Pcg64::seed_from_u64(13);
    let net = to_f32(&Mlp::<f64>::new(
        MlpSpec::relu(28, &[256, 256, 256], 4, Activation::Tanh),
        &mut rng,
    ));
    let batch = 256;
    let x: Vec<f32> = (0..batch * 28).map(|_| rng.gen_range(-5.0..5.0)).collect();
    let mut ws = Workspace::new(&net, batch);
    let full = net.forward(&x, batch, &mut ws).to_vec();
    let mut one = Inference::new(&net, 1);
    let mut eight = Inference::new(&net, 8);
    for r in [0, 1, 100, 255] {
        let y = one.run(&net, &x[r * 28..(r + 1) * 28], 1);
        assert_eq!(
            y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            full[r * 4..(r + 1) * 4]
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            "row {r}"
        );
    }
    let y8 = eight.run(&net, &x[8 * 28..16 * 28], 8).to_vec();
    assert_eq!(y8, full[8 * 4..16 * 4].to_vec());
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let mut rng = Pcg64::seed_from_u64(17);
    let net = to_f32(&Mlp::<f64>::new(
        MlpSpec::relu(10, &[16, 16], 3, Activation::Identity),
        &mut rng,
    ));
    let bytes = to_bytes(&mlp_tensors(&net, net.params(), ""), None).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let names: Vec<String> = {
        let mut n: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
        n.sort();
        n
    };
    assert_eq!(
        names,
        ["0.bias", "0.weight", "2.bias", "2.weight", "4.bias", "4.weight"]
    );
    assert_eq!(st.tensor("0.weight").unwrap().shape(), &[16, 10]);
    let mut loaded = Mlp::<f32>::zeros(net.spec().clone());
    let mut values = vec![0.0f32; net.num_params()];
    read_mlp(&st, &loaded, "", &mut values).unwrap();
    loaded.params_mut().copy_from_slice(&values);
    let x: Vec<f32> = (0..5 * 10).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let (mut a, mut b) = (Workspace::new(&net, 5), Workspace::new(&loaded, 5));
    assert_eq!(net.forward(&x, 5, &mut a), loaded.forward(&x, 5, &mut b));
    // A net of another shape is refused with the tensor's name.
    let other = Mlp::<f32>::zeros(MlpSpec::relu(11, &[16, 16], 3, Activation::Identity));
    let mut v = vec![0.0f32; other.num_params()];
    let err = read_mlp(&st, &other, "", &mut v).unwrap_err().to_string();
    assert!(err.contains("0.weight"), "{err}");
}
