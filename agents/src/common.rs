//! Pieces the three algorithms share: the batch, per-thread scratch, critic inputs, TD targets,
//! and the two steps more than one of them takes — critics regressing onto a target (all three),
//! and a deterministic actor climbing its critic (DDPG, TD3).

use mlp::{F32Kernels, Matmul, Mlp, Workspace};
use serde::Serialize;

/// A training batch, already normalised: row i is (s_i, a_i, r_i, s'_i, γ_i), the goal part of s;
/// the TD target is r_i + γ_i · V'(s'_i). γ_i is the config's γ for one-step rows and γ^k when r_i
/// sums k rewards and s'_i is k steps on. `obs` and `next_obs` are `len × input_dim`, `actions`
/// `len × action_dim`, `rewards` and `discounts` `len`.
#[derive(Debug, Clone, Copy)]
pub struct Batch<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub rewards: &'a [f32],
    pub discounts: &'a [f32],
    pub next_obs: &'a [f32],
}

impl Batch<'_> {
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// Noise for one update, drawn before it so an update is a function of (state, batch, noise):
/// standard normals, `batch × action_dim` each. TD3 uses `next` for target smoothing; SAC uses
/// `next` for a' ~ π(s') and `current` for a ~ π(s).
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateNoise {
    pub next: Vec<f32>,
    pub current: Vec<f32>,
}

/// What one update reports; the same keys for every algorithm.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Mean squared TD error, averaged over the critics.
    pub critic_loss: f64,
    /// Actor loss, when the actor was updated in this step.
    pub actor_loss: Option<f64>,
    /// Mean Q(s, a) of the first critic on the batch.
    pub q_mean: f64,
    /// SAC's entropy temperature.
    pub alpha: Option<f64>,
}

/// One thread's scratch for the rows it owns: workspaces per network and every intermediate the
/// losses need. Sized once for the whole batch, so an update allocates nothing.
pub(crate) struct Shard {
    pub actor: Workspace,
    pub actor_aux: Workspace,
    pub critic: [Workspace; 2],
    pub critic_target: [Workspace; 2],
    /// `[s, a]` rows for the critics.
    pub sa: Vec<f32>,
    /// `[s', a']` rows for the target critics.
    pub sa_next: Vec<f32>,
    /// Actions: a' (next state) or π(s).
    pub act: Vec<f32>,
    pub logp: Vec<f32>,
    /// TD targets.
    pub y: Vec<f32>,
    pub d_q: [Vec<f32>; 2],
    pub d_sa: Vec<f32>,
    pub d_act: Vec<f32>,
    pub d_head: Vec<f32>,
    pub g_actor: Vec<f32>,
    pub g_critic: [Vec<f32>; 2],
    pub stats: ShardStats,
}

#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ShardStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_sum: f64,
    pub logp_sum: f64,
}

impl Shard {
    pub fn new(
        actor: &Mlp,
        critic: &Mlp,
        rows: usize,
        action_dim: usize,
        (matmul, kernels): (Matmul, F32Kernels),
    ) -> Self {
        let sa_dim = critic.input_dim();
        let ws = |net: &Mlp| Workspace::new(net, rows).with_kernels(matmul, kernels);
        Shard {
            actor: ws(actor),
            actor_aux: ws(actor),
            critic: [ws(critic), ws(critic)],
            critic_target: [ws(critic), ws(critic)],
            sa: vec![0.0; rows * sa_dim],
            sa_next: vec![0.0; rows * sa_dim],
            act: vec![0.0; rows * action_dim],
            logp: vec![0.0; rows],
            y: vec![0.0; rows],
            d_q: [vec![0.0; rows], vec![0.0; rows]],
            d_sa: vec![0.0; rows * sa_dim],
            d_act: vec![0.0; rows * action_dim],
            d_head: vec![0.0; rows * 2 * action_dim],
            g_actor: vec![0.0; actor.num_params()],
            g_critic: [
                vec![0.0; critic.num_params()],
                vec![0.0; critic.num_params()],
            ],
            stats: ShardStats::default(),
        }
    }
}

/// The rows `range` of a row-major matrix with `width` columns.
#[inline]
pub(crate) fn rows<'a>(m: &'a [f32], range: &std::ops::Range<usize>, width: usize) -> &'a [f32] {
    &m[range.start * width..range.end * width]
}

/// How many of a shard's rows `r` (its first ones) the actor's loss takes when `m` of the batch's
/// `b` rows do: the shards' shares sum to exactly `m`.
#[inline]
pub(crate) fn actor_share(r: &std::ops::Range<usize>, b: usize, m: usize) -> usize {
    r.end * m / b - r.start * m / b
}

/// Writes `[s_i, a_i]` rows: the critic's input.
pub(crate) fn fill_sa(sa: &mut [f32], s: &[f32], a: &[f32], s_dim: usize, a_dim: usize, n: usize) {
    for i in 0..n {
        let row = &mut sa[i * (s_dim + a_dim)..(i + 1) * (s_dim + a_dim)];
        row[..s_dim].copy_from_slice(&s[i * s_dim..(i + 1) * s_dim]);
        row[s_dim..].copy_from_slice(&a[i * a_dim..(i + 1) * a_dim]);
    }
}

/// Copies the action columns of dL/d[s, a] into `d_act` (overwriting).
pub(crate) fn action_grad(d_act: &mut [f32], d_sa: &[f32], s_dim: usize, a_dim: usize, n: usize) {
    for i in 0..n {
        let src = &d_sa[i * (s_dim + a_dim) + s_dim..(i + 1) * (s_dim + a_dim)];
        d_act[i * a_dim..(i + 1) * a_dim].copy_from_slice(src);
    }
}

/// Range TD targets are clipped to: returns of −1/0 rewards lie in [−1/(1−γ), 0].
pub(crate) fn target_bounds(gamma: f64, clip: bool) -> (f32, f32) {
    if clip {
        ((-1.0 / (1.0 - gamma)) as f32, 0.0)
    } else {
        (f32::NEG_INFINITY, f32::INFINITY)
    }
}

/// The critic's squared-error loss on its rows: writes dL/dQ = 2(Q − y)/B (B the whole batch) and
/// returns Σ (Q − y)² and Σ Q over the rows.
pub(crate) fn mse_grad(q: &[f32], y: &[f32], batch: usize, d_q: &mut [f32]) -> (f64, f64) {
    let scale = 2.0 / batch as f32;
    let (mut sq, mut qs) = (0.0f64, 0.0f64);
    for ((d, &q), &y) in d_q.iter_mut().zip(q).zip(y) {
        let e = q - y;
        *d = scale * e;
        sq += f64::from(e) * f64::from(e);
        qs += f64::from(q);
    }
    (sq, qs)
}

/// The shapes of one update: the batch's rows, the rows the actor's loss takes, and the
/// observation (with goal) and action widths.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dims {
    pub b: usize,
    pub m: usize,
    pub s: usize,
    pub a: usize,
}

impl Dims {
    pub fn of(cfg: &crate::AgentConfig) -> Dims {
        Dims {
            b: cfg.batch_size,
            m: cfg.actor_rows(),
            s: cfg.input_dim,
            a: cfg.action_dim,
        }
    }
}

/// The critics' step on a shard's `n` rows (`s`, `a`) once `sh.y` holds their TD targets: each
/// critic regresses onto the same target, loss Σ_k mean over the batch (Q_k(s, a) − y)², its
/// weight gradients into `sh.g_critic[k]`. Returns the shard's squared errors (summed over the
/// critics) and the first critic's Q sum.
pub(crate) fn regress_critics(
    critics: &[Mlp],
    sh: &mut Shard,
    s: &[f32],
    a: &[f32],
    n: usize,
    d: Dims,
) -> ShardStats {
    let (b, s_dim, a_dim) = (d.b, d.s, d.a);
    fill_sa(&mut sh.sa, s, a, s_dim, a_dim, n);
    let sa = &sh.sa[..n * (s_dim + a_dim)];
    let mut stats = ShardStats::default();
    for (k, critic) in critics.iter().enumerate() {
        let q = critic.forward(sa, n, &mut sh.critic[k]);
        let (sq, q_sum) = mse_grad(q, &sh.y[..n], b, &mut sh.d_q[k]);
        stats.critic_loss += sq;
        if k == 0 {
            stats.q_sum = q_sum;
        }
        critic.backward(
            sa,
            n,
            &mut sh.critic[k],
            &sh.d_q[k][..n],
            Some(&mut sh.g_critic[k]),
            false,
            None,
        );
    }
    stats
}

/// A deterministic actor's step on a shard's `n` actor rows `s` (of the batch's `m`): loss
/// −mean Q(s, μ(s)) + action_l2 · mean(μ(s)²), dQ/da through `critic` without its weight
/// gradients, the actor's gradients into `sh.g_actor`. Returns the shard's part of the loss,
/// summed over its rows (the caller divides by `m`).
pub(crate) fn deterministic_actor(
    actor: &Mlp,
    critic: &Mlp,
    sh: &mut Shard,
    s: &[f32],
    n: usize,
    action_l2: f64,
    d: Dims,
) -> f64 {
    let (m, s_dim, a_dim) = (d.m, d.s, d.a);
    let l2 = (2.0 * action_l2 / (m * a_dim) as f64) as f32;
    let pi = actor.forward(s, n, &mut sh.actor);
    fill_sa(&mut sh.sa, s, pi, s_dim, a_dim, n);
    let sa = &sh.sa[..n * (s_dim + a_dim)];
    let q_pi = critic.forward(sa, n, &mut sh.critic[0]);
    let actor_q: f64 = q_pi.iter().map(|&q| -f64::from(q)).sum();
    sh.d_q[1][..n].fill(-1.0 / m as f32);
    critic.backward(
        sa,
        n,
        &mut sh.critic[0],
        &sh.d_q[1][..n],
        None,
        false,
        Some(&mut sh.d_sa[..n * (s_dim + a_dim)]),
    );
    action_grad(&mut sh.d_act, &sh.d_sa, s_dim, a_dim, n);
    let mut l2_sum = 0.0f64;
    for (d, &p) in sh.d_act[..n * a_dim].iter_mut().zip(sh.actor.output(n)) {
        *d += l2 * p;
        l2_sum += f64::from(p) * f64::from(p);
    }
    actor.backward(
        s,
        n,
        &mut sh.actor,
        &sh.d_act[..n * a_dim],
        Some(&mut sh.g_actor),
        false,
        None,
    );
    actor_q + action_l2 * l2_sum / a_dim as f64
}
