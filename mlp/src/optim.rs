//! Adam (PyTorch's formulation, updated in place in one fused loop), Polyak averaging and gradient
//! norm clipping over flat parameter buffers.

use serde::{Deserialize, Serialize};

use crate::Scalar;

/// Adam hyperparameters; defaults are PyTorch's (lr 1e-3, betas (0.9, 0.999), eps 1e-8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam state for one parameter buffer: first and second moments and the step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam<T: Scalar = f32> {
    pub config: AdamConfig,
    pub m: Vec<T>,
    pub v: Vec<T>,
    pub step: u64,
}

impl<T: Scalar> Adam<T> {
    pub fn new(config: AdamConfig, num_params: usize) -> Self {
        Adam {
            config,
            m: vec![T::ZERO; num_params],
            v: vec![T::ZERO; num_params],
            step: 0,
        }
    }

    /// One step: `params -= lr/bc1 · m / (√v/√bc2 + eps)`, exactly as `torch.optim.Adam`
    /// (non-fused, no weight decay, no amsgrad) computes it.
    pub fn update(&mut self, params: &mut [T], grads: &[T]) {
        assert_eq!(params.len(), self.m.len(), "parameter count changed");
        assert_eq!(
            grads.len(),
            self.m.len(),
            "gradient count differs from parameters"
        );
        self.step += 1;
        let c = self.config;
        let bc1 = 1.0 - c.beta1.powi(self.step as i32);
        let bc2 = 1.0 - c.beta2.powi(self.step as i32);
        let step_size = T::from_f64(c.lr / bc1);
        let bc2_sqrt = T::from_f64(bc2.sqrt());
        let (b1, b2) = (T::from_f64(c.beta1), T::from_f64(c.beta2));
        let (one_b1, one_b2) = (T::from_f64(1.0 - c.beta1), T::from_f64(1.0 - c.beta2));
        let eps = T::from_f64(c.eps);
        let k = AdamStep {
            step_size,
            bc2_sqrt,
            b1,
            b2,
            one_b1,
            one_b2,
            eps,
        };
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            unsafe { k.run_avx512(params, grads, &mut self.m, &mut self.v) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { k.run_avx2(params, grads, &mut self.m, &mut self.v) };
            return;
        }
        k.run(params, grads, &mut self.m, &mut self.v);
    }
}

/// The per-element Adam arithmetic, compiled three times: for the baseline target, with AVX2 and
/// with AVX-512 (8 or 16 lanes instead of SSE's 4; the optimiser is a third of a batch-1024 update
/// otherwise).
/// Same operations in the same order, so both give the same bits.
struct AdamStep<T> {
    step_size: T,
    bc2_sqrt: T,
    b1: T,
    b2: T,
    one_b1: T,
    one_b2: T,
    eps: T,
}

impl<T: Scalar> AdamStep<T> {
    #[inline(always)]
    fn run(&self, params: &mut [T], grads: &[T], m: &mut [T], v: &mut [T]) {
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
            *m = self.b1 * *m + self.one_b1 * g;
            *v = self.b2 * *v + self.one_b2 * g * g;
            let denom = v.sqrt() / self.bc2_sqrt + self.eps;
            *p -= self.step_size * (*m / denom);
        }
    }

    /// # Safety
    /// The CPU must support AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn run_avx512(&self, params: &mut [T], grads: &[T], m: &mut [T], v: &mut [T]) {
        self.run(params, grads, m, v)
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, params: &mut [T], grads: &[T], m: &mut [T], v: &mut [T]) {
        self.run(params, grads, m, v)
    }
}

/// `target ← (1 − tau)·target + tau·online` (tau = 0.05 is the study's "polyak 0.05", the same
/// as baselines' polyak 0.95 on the target).
pub fn polyak_update<T: Scalar>(target: &mut [T], online: &[T], tau: f64) {
    assert_eq!(
        target.len(),
        online.len(),
        "target and online nets differ in size"
    );
    let (keep, take) = (T::from_f64(1.0 - tau), T::from_f64(tau));
    for (t, &o) in target.iter_mut().zip(online) {
        *t = keep * *t + take * o;
    }
}

/// Scales `grads` so their global L2 norm is at most `max_norm`; returns the norm before clipping
/// (as `torch.nn.utils.clip_grad_norm_`, with its 1e-6 guard).
pub fn clip_grad_norm<T: Scalar>(grads: &mut [T], max_norm: f64) -> f64 {
    let norm = grads
        .iter()
        .map(|g| g.to_f64() * g.to_f64())
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let c = T::from_f64(coef);
        for g in grads {
            *g *= c;
        }
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_first_step_moves_by_lr_times_sign() {
        // After one step m̂ = g, v̂ = g², so the update is lr·g/(|g| + eps) ≈ lr·sign(g).
        let mut p = vec![1.0f64, -2.0, 0.5];
        let g = vec![0.3, -4.0, 1e-3];
        let mut adam = Adam::new(
            AdamConfig {
                lr: 0.01,
                ..Default::default()
            },
            3,
        );
        adam.update(&mut p, &g);
        for (i, (&after, before)) in p.iter().zip([1.0, -2.0, 0.5]).enumerate() {
            let want = before - 0.01 * g[i] / (g[i].abs() + 1e-8);
            assert!((after - want).abs() < 1e-12, "{i}: {after} vs {want}");
        }
    }

    #[test]
    fn adam_matches_closed_form_over_steps() {
        // The textbook form (Kingma & Ba): p -= lr·m̂/(√v̂ + eps), m̂ = m/(1-β1^t), v̂ = v/(1-β2^t).
        let cfg = AdamConfig {
            lr: 0.1,
            beta1: 0.8,
            beta2: 0.9,
            eps: 1e-3,
        };
        let mut p = vec![0.0f64];
        let mut adam = Adam::new(cfg, 1);
        let g = 0.5;
        let (mut m, mut v, mut want) = (0.0, 0.0, 0.0);
        for t in 1..=3 {
            adam.update(&mut p, &[g]);
            m = cfg.beta1 * m + (1.0 - cfg.beta1) * g;
            v = cfg.beta2 * v + (1.0 - cfg.beta2) * g * g;
            let mhat = m / (1.0 - cfg.beta1.powi(t));
            let vhat = v / (1.0 - cfg.beta2.powi(t));
            want -= cfg.lr * mhat / (vhat.sqrt() + cfg.eps);
            assert!((p[0] - want).abs() < 1e-12, "step {t}: {} vs {want}", p[0]);
        }
    }

    #[test]
    fn the_vector_step_gives_the_element_by_element_bits() {
        // 1003 parameters: whole 8- and 16-lane chunks and a tail, on whichever SIMD path this CPU
        // takes, against the same f32 operations written out one element at a time.
        let cfg = AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        };
        let n = 1003;
        let mut p: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0)
            .collect();
        let mut want = p.clone();
        let (mut m, mut v) = (vec![0.0f32; n], vec![0.0f32; n]);
        let mut adam = Adam::new(cfg, n);
        for t in 1..=4 {
            let g: Vec<f32> = (0..n)
                .map(|i| ((i * t * 13 % 97) as f32 - 48.0) / 7.0)
                .collect();
            adam.update(&mut p, &g);
            let step = (cfg.lr / (1.0 - cfg.beta1.powi(t as i32))) as f32;
            let bc2 = (1.0 - cfg.beta2.powi(t as i32)).sqrt() as f32;
            for i in 0..n {
                m[i] = cfg.beta1 as f32 * m[i] + (1.0 - cfg.beta1) as f32 * g[i];
                v[i] = cfg.beta2 as f32 * v[i] + (1.0 - cfg.beta2) as f32 * g[i] * g[i];
                want[i] -= step * (m[i] / (v[i].sqrt() / bc2 + cfg.eps as f32));
            }
            for i in 0..n {
                assert_eq!(p[i].to_bits(), want[i].to_bits(), "step {t}, parameter {i}");
            }
        }
    }

    #[test]
    fn polyak_and_clipping() {
        let mut t = vec![1.0f32, 2.0];
        polyak_update(&mut t, &[3.0, -2.0], 0.25);
        assert_eq!(t, vec![1.5, 1.0]);
        let mut g = vec![3.0f64, 4.0];
        let n = clip_grad_norm(&mut g, 1.0);
        assert!((n - 5.0).abs() < 1e-12);
        assert!((g[0] - 0.6).abs() < 1e-6 && (g[1] - 0.8).abs() < 1e-6);
        let mut small = vec![0.1f64];
        clip_grad_norm(&mut small, 1.0);
        assert_eq!(small, vec![0.1]);
    }
}
