//! Updates with bf16 products (AMX or AVX512-BF16) track the f32 updates from the same weights
//! and batches: the losses agree to bf16 precision and the networks stay close over many updates
//! (the products are rounded, the weights and Adam are not). Where the CPU has neither the two
//! must be identical.

use agents::{Agent, AgentConfig, Algo, Batch};
use mlp::Matmul;
use rand::{Rng, SeedableRng};

/// ‖a − b‖.
fn dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn bf16_updates_track_f32_updates() {
    for algo in [Algo::Ddpg, Algo::Td3, Algo::Sac] {
        let mut cfg = AgentConfig::baselines(algo);
        cfg.input_dim = 28;
        cfg.action_dim = 4;
        let (b, s, a) = (cfg.batch_size, cfg.input_dim, cfg.action_dim);
        let mut f32_agent = Agent::new(cfg.clone(), 5).unwrap();
        let mut bf16_agent = Agent::new(
            AgentConfig {
                matmul: Matmul::Bf16,
                ..cfg.clone()
            },
            5,
        )
        .unwrap();
        let actor0 = f32_agent.nets().actor.params().to_vec();
        let critic0 = f32_agent.nets().critics[0].params().to_vec();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let mut worst_loss = 0.0f64;
        for _ in 0..50 {
            let mut v = |n: usize, lo: f32, hi: f32| -> Vec<f32> {
                (0..n).map(|_| rng.gen_range(lo..hi)).collect()
            };
            let obs = v(b * s, -2.0, 2.0);
            let next_obs = v(b * s, -2.0, 2.0);
            let actions = v(b * a, -1.0, 1.0);
            let rewards: Vec<f32> = v(b, 0.0, 1.0)
                .into_iter()
                .map(|u| if u < 0.3 { 0.0 } else { -1.0 })
                .collect();
            let discounts = vec![0.98; b];
            let batch = Batch {
                obs: &obs,
                actions: &actions,
                rewards: &rewards,
                discounts: &discounts,
                next_obs: &next_obs,
            };
            let m32 = f32_agent.update(&batch);
            let m16 = bf16_agent.update(&batch);
            let d = (m16.critic_loss - m32.critic_loss).abs() / m32.critic_loss.abs().max(1e-3);
            worst_loss = worst_loss.max(d);
        }
        // The gap between the two runs as a fraction of how far the f32 run moved.
        let drift = |bf16: &[f32], f32: &[f32], start: &[f32]| dist(bf16, f32) / dist(f32, start);
        let actor = drift(
            bf16_agent.nets().actor.params(),
            f32_agent.nets().actor.params(),
            &actor0,
        );
        let critic = drift(
            bf16_agent.nets().critics[0].params(),
            f32_agent.nets().critics[0].params(),
            &critic0,
        );
        println!(
            "{algo}: worst critic-loss difference {worst_loss:.1e}, after 50 updates the gap \
             between the runs is {actor:.2} (actor) {critic:.2} (critic) of how far f32 moved"
        );
        if Matmul::Bf16.effective() == Matmul::Bf16 {
            // Measured: losses within 0.3 %, gaps 0.05–0.07 of the distance moved (SAC's actor
            // 0.3: its gradients on random data are small and noisy, and Adam turns any tiny
            // difference in a near-zero gradient into a full-size step). A wrong product gives
            // gaps ≥ 1 and visible loss differences.
            assert!(
                worst_loss < 0.02,
                "{algo}: critic losses differ by {worst_loss}"
            );
            assert!(
                actor < 0.5 && critic < 0.2,
                "{algo}: nets drifted apart: {actor} {critic}"
            );
            assert!(
                critic > 1e-6,
                "{algo}: identical to f32: the bf16 path did not run"
            );
        } else {
            assert_eq!(worst_loss, 0.0);
            assert_eq!((actor, critic), (0.0, 0.0));
        }
    }
}
