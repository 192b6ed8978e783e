//! Each algorithm's gradients against central finite differences of its losses, written out here
//! in f64 from the papers' definitions: the networks' forward passes, the TD targets, the losses.
//! Nothing of the engine's backward passes, and nothing of PyTorch, goes into the reference.

use agents::{Agent, AgentConfig, Algo, Batch, Nets, UpdateNoise};
use mlp::{Activation, Mlp};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

const S: usize = 5;
const A: usize = 2;
const B: usize = 16;

/// A small agent of `algo`: 5 inputs, 2 actions, 2 × 8 hidden, a batch of 16, one thread.
fn config(algo: Algo) -> AgentConfig {
    let mut cfg = AgentConfig::baselines(algo);
    cfg.input_dim = S;
    cfg.action_dim = A;
    cfg.hidden = vec![8, 8];
    cfg.batch_size = B;
    cfg.threads = 1;
    cfg.matmul = mlp::Matmul::F32;
    cfg.target_update_every = 1;
    cfg
}

/// Batch rows as f32 (what the engine gets) and a noise draw.
struct Data {
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    discounts: Vec<f32>,
    next_obs: Vec<f32>,
    noise: UpdateNoise,
}

impl Data {
    fn new(seed: u64) -> Data {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut uniform = |n: usize| (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
        let (obs, actions, next_obs) = (uniform(B * S), uniform(B * A), uniform(B * S));
        let mut rng = Pcg64::seed_from_u64(seed ^ 0xfeed);
        let rewards = (0..B)
            .map(|i| if i % 3 == 0 { 0.0 } else { -1.0 })
            .collect();
        // One-, two- and three-step rows: γ^k.
        let discounts = (0..B).map(|i| 0.98f32.powi(1 + (i % 3) as i32)).collect();
        let mut normal = |n: usize| (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
        let noise = UpdateNoise {
            next: normal(B * A),
            current: normal(B * A),
        };
        Data {
            obs,
            actions,
            rewards,
            discounts,
            next_obs,
            noise,
        }
    }

    fn batch(&self) -> Batch<'_> {
        Batch {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            discounts: &self.discounts,
            next_obs: &self.next_obs,
        }
    }

    fn row(v: &[f32], i: usize, w: usize) -> Vec<f64> {
        v[i * w..(i + 1) * w]
            .iter()
            .map(|&x| f64::from(x))
            .collect()
    }
}

/// An MLP's forward pass in f64 from its flat parameters (PyTorch's layout: each layer's weight
/// `[out, in]` row-major, then its bias).
fn forward(net: &Mlp, params: &[f64], x: &[f64]) -> Vec<f64> {
    let spec = net.spec();
    let mut h = x.to_vec();
    let mut at = 0;
    let last = spec.sizes.len() - 2;
    for (l, w) in spec.sizes.windows(2).enumerate() {
        let (fan_in, fan_out) = (w[0], w[1]);
        let (weight, bias) = (
            &params[at..at + fan_in * fan_out],
            &params[at + fan_in * fan_out..],
        );
        at += fan_in * fan_out + fan_out;
        let act = if l == last { spec.output } else { spec.hidden };
        h = (0..fan_out)
            .map(|o| {
                let z = bias[o]
                    + (0..fan_in)
                        .map(|i| weight[o * fan_in + i] * h[i])
                        .sum::<f64>();
                match act {
                    Activation::Relu => z.max(0.0),
                    Activation::Tanh => z.tanh(),
                    Activation::Identity => z,
                }
            })
            .collect();
    }
    h
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

fn sa(s: &[f64], a: &[f64]) -> Vec<f64> {
    s.iter().chain(a).copied().collect()
}

/// Q of `critic` (its parameters `p`) at (s, a).
fn q(critic: &Mlp, p: &[f64], s: &[f64], a: &[f64]) -> f64 {
    forward(critic, p, &sa(s, a))[0]
}

/// The return range TD targets are clipped to: [−1/(1−γ), 0] for −1/0 rewards.
fn clip(y: f64, gamma: f64) -> f64 {
    y.clamp(-1.0 / (1.0 - gamma), 0.0)
}

/// SAC's squashed Gaussian from its head `[mean, log_std]` and noise ξ: the action tanh(u),
/// u = mean + σξ with log σ clamped to [−20, 2], and log π(a|s) = Σ [−ξ²/2 − log σ − ½ ln 2π −
/// log(1 − tanh² u)] (the paper's appendix C), the last term as 2(ln 2 − u − softplus(−2u)).
fn squashed(head: &[f64], xi: &[f64]) -> (Vec<f64>, f64) {
    let softplus = |x: f64| x.max(0.0) + (-x.abs()).exp().ln_1p();
    let mut logp = 0.0;
    let mut action = Vec::new();
    for j in 0..xi.len() {
        let log_std = head[xi.len() + j].clamp(-20.0, 2.0);
        let u = head[j] + log_std.exp() * xi[j];
        action.push(u.tanh());
        let correction = 2.0 * (std::f64::consts::LN_2 - u - softplus(-2.0 * u));
        logp +=
            -0.5 * xi[j] * xi[j] - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln() - correction;
    }
    (action, logp)
}

/// ∂loss/∂p by central differences at `p`, every parameter in turn.
fn finite_differences(p: &[f64], loss: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    let mut x = p.to_vec();
    (0..p.len())
        .map(|i| {
            let h = 1e-6 * p[i].abs().max(1.0);
            x[i] = p[i] + h;
            let up = loss(&x);
            x[i] = p[i] - h;
            let down = loss(&x);
            x[i] = p[i];
            (up - down) / (2.0 * h)
        })
        .collect()
}

/// The engine's gradient (f32) against the finite differences: the largest difference relative to
/// the largest finite difference.
fn assert_close(what: &str, ours: &[f32], reference: &[f64]) {
    assert_eq!(ours.len(), reference.len(), "{what}: lengths");
    let scale = reference.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(
        scale > 1e-6,
        "{what}: the reference gradient is zero: nothing is checked"
    );
    let worst = ours
        .iter()
        .zip(reference)
        .map(|(&g, &r)| (f64::from(g) - r).abs())
        .fold(0.0f64, f64::max);
    assert!(
        worst / scale < 2e-4,
        "{what}: gradient differs from finite differences by {:.2e} of its scale {scale:.3e}",
        worst / scale
    );
}

/// (s, a, r, γ, s') of row `i` in f64.
fn row(d: &Data, i: usize) -> (Vec<f64>, Vec<f64>, f64, f64, Vec<f64>) {
    (
        Data::row(&d.obs, i, S),
        Data::row(&d.actions, i, A),
        f64::from(d.rewards[i]),
        f64::from(d.discounts[i]),
        Data::row(&d.next_obs, i, S),
    )
}

/// Σ_k mean_i (Q_k(s_i, a_i) − y_i)² over `critics[k]` with parameters `p` (all critics' parameters
/// one after another) against fixed targets `y`.
fn critic_loss(critics: &[Mlp], p: &[f64], d: &Data, y: &[f64]) -> f64 {
    let n = critics[0].num_params();
    let mut loss = 0.0;
    for (k, c) in critics.iter().enumerate() {
        for (i, yi) in y.iter().enumerate() {
            let (s, a, ..) = row(d, i);
            let e = q(c, &p[k * n..(k + 1) * n], &s, &a) - yi;
            loss += e * e / B as f64;
        }
    }
    loss
}

/// −mean_{i<m} Q(s_i, μ(s_i)) + action_l2 · mean(μ²): DDPG's and TD3's actor loss.
fn deterministic_actor_loss(
    cfg: &AgentConfig,
    actor: &Mlp,
    p: &[f64],
    critic: &Mlp,
    qp: &[f64],
    d: &Data,
) -> f64 {
    let m = cfg.actor_rows();
    let mut loss = 0.0;
    for i in 0..m {
        let s = Data::row(&d.obs, i, S);
        let pi = forward(actor, p, &s);
        loss -= q(critic, qp, &s, &pi) / m as f64;
        loss += cfg.action_l2 * pi.iter().map(|x| x * x).sum::<f64>() / (m * A) as f64;
    }
    loss
}

fn critic_params(nets: &Nets) -> Vec<f64> {
    nets.critics.iter().flat_map(|c| f64s(c.params())).collect()
}

fn critic_grads(agent: &Agent) -> Vec<f32> {
    agent
        .last_grads()
        .critics
        .iter()
        .flatten()
        .copied()
        .collect()
}

#[test]
fn ddpg_gradients_match_finite_differences() {
    // The actor's loss on half the batch: its first rows (one thread).
    let mut cfg = config(Algo::Ddpg);
    cfg.actor_batch_fraction = 0.5;
    let mut agent = Agent::new(cfg.clone(), 1).unwrap();
    let before = agent.nets().clone();
    let d = Data::new(2);
    agent.update_with_noise(&d.batch(), &d.noise);

    // y = clip(r + γ Q'(s', μ'(s'))), from the target networks before the update.
    let (target, critic_target) = (before.actor_target().unwrap(), &before.critic_targets[0]);
    let y: Vec<f64> = (0..B)
        .map(|i| {
            let (_, _, r, g, s2) = row(&d, i);
            let a2 = forward(target, &f64s(target.params()), &s2);
            clip(
                r + g * q(critic_target, &f64s(critic_target.params()), &s2, &a2),
                cfg.gamma,
            )
        })
        .collect();
    let critics = &before.critics;
    let fd = finite_differences(&critic_params(&before), |p| critic_loss(critics, p, &d, &y));
    assert_close("ddpg critic", &critic_grads(&agent), &fd);

    // Both losses on the critic before the update.
    let (actor, critic) = (&before.actor, &before.critics[0]);
    let qp = f64s(critic.params());
    let fd = finite_differences(&f64s(actor.params()), |p| {
        deterministic_actor_loss(&cfg, actor, p, critic, &qp, &d)
    });
    assert_close("ddpg actor", &agent.last_grads().actor, &fd);
}

#[test]
fn td3_gradients_match_finite_differences() {
    let cfg = config(Algo::Td3);
    let mut agent = Agent::new(cfg.clone(), 3).unwrap();
    // The first update steps the critics only (policy_delay 2); the second both.
    agent.update_with_noise(&Data::new(4).batch(), &Data::new(4).noise);
    let before = agent.nets().clone();
    let d = Data::new(5);
    agent.update_with_noise(&d.batch(), &d.noise);
    let after = agent.nets().clone();

    // Target smoothing a' = clip(μ'(s') + clip(σξ, −c, c), −1, 1); y = clip(r + γ min(Q'1, Q'2)).
    let target = before.actor_target().unwrap();
    let (sigma, c) = (cfg.td3.policy_noise, cfg.td3.noise_clip);
    let y: Vec<f64> = (0..B)
        .map(|i| {
            let (_, _, r, g, s2) = row(&d, i);
            let xi = Data::row(&d.noise.next, i, A);
            let mu = forward(target, &f64s(target.params()), &s2);
            let a2: Vec<f64> = mu
                .iter()
                .zip(&xi)
                .map(|(m, x)| (m + (sigma * x).clamp(-c, c)).clamp(-1.0, 1.0))
                .collect();
            let q2 = before
                .critic_targets
                .iter()
                .map(|t| q(t, &f64s(t.params()), &s2, &a2))
                .fold(f64::INFINITY, f64::min);
            clip(r + g * q2, cfg.gamma)
        })
        .collect();
    let critics = &before.critics;
    let fd = finite_differences(&critic_params(&before), |p| critic_loss(critics, p, &d, &y));
    assert_close("td3 critics", &critic_grads(&agent), &fd);

    // The delayed actor step climbs the just-updated critic 1.
    let (actor, critic) = (&before.actor, &after.critics[0]);
    let qp = f64s(critic.params());
    let fd = finite_differences(&f64s(actor.params()), |p| {
        deterministic_actor_loss(&cfg, actor, p, critic, &qp, &d)
    });
    assert_close("td3 actor", &agent.last_grads().actor, &fd);
}

#[test]
fn sac_gradients_match_finite_differences() {
    let cfg = config(Algo::Sac);
    assert!(cfg.sac.autotune);
    let mut agent = Agent::new(cfg.clone(), 6).unwrap();
    let before = agent.nets().clone();
    let d = Data::new(7);
    agent.update_with_noise(&d.batch(), &d.noise);
    let after = agent.nets().clone();
    let alpha = before.temperature().unwrap().log_alpha.exp();
    let actor = &before.actor;

    // Soft target: a' ~ π(·|s'), y = clip(r + γ (min Q'(s', a') − α log π(a'|s'))).
    let y: Vec<f64> = (0..B)
        .map(|i| {
            let (_, _, r, g, s2) = row(&d, i);
            let head = forward(actor, &f64s(actor.params()), &s2);
            let (a2, logp) = squashed(&head, &Data::row(&d.noise.next, i, A));
            let q2 = before
                .critic_targets
                .iter()
                .map(|t| q(t, &f64s(t.params()), &s2, &a2))
                .fold(f64::INFINITY, f64::min);
            clip(r + g * (q2 - alpha * logp), cfg.gamma)
        })
        .collect();
    let critics = &before.critics;
    let fd = finite_differences(&critic_params(&before), |p| critic_loss(critics, p, &d, &y));
    assert_close("sac critics", &critic_grads(&agent), &fd);

    // The actor with the updated critics: mean(α log π(a|s) − min Q(s, a)), a reparameterised.
    let actor_loss = |p: &[f64]| -> (f64, f64) {
        let (mut loss, mut logp_sum) = (0.0, 0.0);
        for i in 0..B {
            let s = Data::row(&d.obs, i, S);
            let (a, logp) = squashed(&forward(actor, p, &s), &Data::row(&d.noise.current, i, A));
            let min_q = after
                .critics
                .iter()
                .map(|c| q(c, &f64s(c.params()), &s, &a))
                .fold(f64::INFINITY, f64::min);
            loss += (alpha * logp - min_q) / B as f64;
            logp_sum += logp;
        }
        (loss, logp_sum / B as f64)
    };
    let fd = finite_differences(&f64s(actor.params()), |p| actor_loss(p).0);
    assert_close("sac actor", &agent.last_grads().actor, &fd);

    // Temperature: d/d log α of −log α · (mean log π + H̄), H̄ = −|A|.
    let mean_logp = actor_loss(&f64s(actor.params())).1;
    let want = -(mean_logp - A as f64);
    let got = agent.last_grads().log_alpha;
    assert!(
        (got - want).abs() < 1e-4 * want.abs().max(1.0),
        "sac temperature: {got} vs {want}"
    );
}
