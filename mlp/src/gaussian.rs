//! The tanh-squashed Gaussian policy head of SAC: the actor's output row is `[mean (A), log_std (A)]`;
//! the action is `tanh(mean + std·ε)` with ε ~ N(0, I) supplied by the caller (reparameterisation).

use crate::Scalar;

/// log-std is clamped to this range before use (Stable-Baselines3's LOG_STD_MIN / LOG_STD_MAX).
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;
const LN_2: f64 = std::f64::consts::LN_2;

#[inline]
fn softplus<T: Scalar>(x: T) -> T {
    // log(1 + e^x) without overflow: max(x, 0) + log1p(e^-|x|).
    let ax = if x > T::ZERO { x } else { -x };
    x.max(T::ZERO) + (T::ONE + (-ax).exp()).ln()
}

/// Samples `action = tanh(u)`, `u = mean + exp(clamped log_std)·eps`, and returns log π(action):
/// Σ_j [−ε_j²/2 − log σ_j − ½ln 2π] − Σ_j log(1 − tanh²u_j), where the tanh correction
/// (“Enforcing Action Bound”, SAC appendix C) is computed exactly as 2(ln 2 − u − softplus(−2u)).
pub fn sample<T: Scalar>(head: &[T], eps: &[T], action: &mut [T]) -> T {
    let a_dim = action.len();
    assert_eq!(head.len(), 2 * a_dim, "head must be [mean, log_std]");
    assert_eq!(eps.len(), a_dim, "one noise value per action");
    let (lo, hi) = (T::from_f64(LOG_STD_MIN), T::from_f64(LOG_STD_MAX));
    let mut logp = T::ZERO;
    for j in 0..a_dim {
        let log_std = head[a_dim + j].max(lo).min(hi);
        let u = head[j] + log_std.exp() * eps[j];
        action[j] = u.tanh();
        let correction =
            T::from_f64(2.0) * (T::from_f64(LN_2) - u - softplus(T::from_f64(-2.0) * u));
        logp +=
            T::from_f64(-0.5) * eps[j] * eps[j] - log_std - T::from_f64(HALF_LN_2PI) - correction;
    }
    logp
}

/// Gradient of a loss through `sample`: given dL/d action and dL/d log π, writes dL/d head.
/// With u = μ + σε: d log π/dμ = 2·tanh u, d log π/d log σ = −1 + 2·tanh u·σε (the Gaussian term
/// −ε²/2 does not depend on μ or σ under reparameterisation), and d action/du = 1 − tanh²u.
/// Clamped log-stds get zero gradient, as `torch.clamp` gives.
pub fn backward<T: Scalar>(
    head: &[T],
    eps: &[T],
    action: &[T],
    d_action: &[T],
    d_logp: T,
    d_head: &mut [T],
) {
    let a_dim = action.len();
    assert_eq!(d_head.len(), 2 * a_dim, "d_head must be [mean, log_std]");
    let (lo, hi) = (T::from_f64(LOG_STD_MIN), T::from_f64(LOG_STD_MAX));
    let two = T::from_f64(2.0);
    for j in 0..a_dim {
        let raw = head[a_dim + j];
        let std = raw.max(lo).min(hi).exp();
        let a = action[j];
        let du = d_action[j] * (T::ONE - a * a) + d_logp * two * a;
        d_head[j] = du;
        let inside = raw >= lo && raw <= hi;
        d_head[a_dim + j] = if inside {
            du * std * eps[j] - d_logp
        } else {
            T::ZERO
        };
    }
}

/// The deterministic evaluation action: tanh(mean).
pub fn mean_action<T: Scalar>(head: &[T], action: &mut [T]) {
    for (a, &m) in action.iter_mut().zip(head) {
        *a = m.tanh();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_prob_matches_change_of_variables() {
        // Closed form: density of a = tanh(u), u ~ N(μ, σ²) is N(u; μ, σ) / (1 − a²).
        let head = [0.3f64, -1.2, 0.1, -0.5];
        let eps = [0.7f64, -1.9];
        let mut a = [0.0; 2];
        let logp = sample(&head, &eps, &mut a);
        let mut want = 0.0;
        for j in 0..2 {
            let (mu, sigma) = (head[j], head[2 + j].exp());
            let u = mu + sigma * eps[j];
            let normal = (-(u - mu).powi(2) / (2.0 * sigma * sigma)).exp()
                / (sigma * (2.0 * std::f64::consts::PI).sqrt());
            want += (normal / (1.0 - u.tanh().powi(2))).ln();
            assert!((a[j] - u.tanh()).abs() < 1e-15);
        }
        assert!((logp - want).abs() < 1e-12, "{logp} vs {want}");
    }

    #[test]
    fn backward_matches_finite_differences() {
        let head = [0.3f64, -0.8, 0.9, 0.4, -0.2, 0.1, 25.0, -30.0];
        let eps = [0.7f64, -1.1, 0.4, 1.3];
        // L = Σ w_j a_j + c·log π, a generic linear functional of both outputs.
        let w = [0.5, -1.5, 2.0, 0.25];
        let c = 0.7;
        let loss = |h: &[f64]| {
            let mut a = [0.0; 4];
            let lp = sample(h, &eps, &mut a);
            a.iter().zip(&w).map(|(x, y)| x * y).sum::<f64>() + c * lp
        };
        let mut a = [0.0; 4];
        sample(&head, &eps, &mut a);
        let mut g = [0.0; 8];
        backward(&head, &eps, &a, &w, c, &mut g);
        for i in 0..8 {
            let h = 1e-6;
            let (mut p, mut m) = (head, head);
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&p) - loss(&m)) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() < 1e-7,
                "entry {i}: analytic {} vs fd {fd}",
                g[i]
            );
        }
        assert_eq!(g[6], 0.0, "clamped above: no gradient");
        assert_eq!(g[7], 0.0, "clamped below: no gradient");
    }
}
