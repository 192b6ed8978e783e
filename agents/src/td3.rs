//! TD3 (Fujimoto et al. 2018): twin critics with the minimum in the target, target policy smoothing
//! (clipped Gaussian noise on the target action), and delayed actor and target updates.

use mlp::Mlp;

use crate::common::{
    actor_share, deterministic_actor, fill_sa, regress_critics, rows, target_bounds, Batch, Dims,
    Metrics, UpdateNoise,
};
use crate::update::{Online, UpdateCtx};

/// One TD3 update; `actor_target` is μ', the Polyak average of the actor.
pub(crate) fn update(
    ctx: &mut UpdateCtx,
    nets: &mut Online,
    actor_target: &mut Mlp,
    batch: &Batch<'_>,
    noise: &UpdateNoise,
) -> Metrics {
    let (critic_loss, q_mean) = critic_step(ctx, nets, actor_target, batch, noise);
    let cfg = ctx.cfg;
    // Delayed policy step: every policy_delay critic updates, with the just-updated critic 1.
    let mut actor_loss = None;
    if ctx.every(cfg.td3.policy_delay) {
        actor_loss = Some(actor_step(ctx, nets, batch));
        // Targets move on the delayed schedule too (and no more often than target_update_every).
        if ctx.every(cfg.target_update_every) {
            nets.update_targets(cfg.tau, Some(actor_target));
        }
    }
    Metrics {
        critic_loss,
        actor_loss,
        q_mean,
        alpha: None,
    }
}

/// Both critics onto the clipped double-Q target; returns the mean critic loss and mean Q1.
fn critic_step(
    ctx: &mut UpdateCtx,
    nets: &mut Online,
    actor_target: &Mlp,
    batch: &Batch<'_>,
    noise: &UpdateNoise,
) -> (f64, f64) {
    let cfg = ctx.cfg;
    let d = Dims::of(cfg);
    let (lo, hi) = target_bounds(cfg.gamma, cfg.clip_target);
    let (sigma, c) = (cfg.td3.policy_noise as f32, cfg.td3.noise_clip as f32);
    let (critics, targets) = (&*nets.critics, &*nets.critic_targets);
    ctx.for_each_shard(|r, sh| {
        let n = r.len();
        let (s, s_next, a) = (
            rows(batch.obs, &r, d.s),
            rows(batch.next_obs, &r, d.s),
            rows(batch.actions, &r, d.a),
        );
        let (reward, discount) = (&batch.rewards[r.clone()], &batch.discounts[r.clone()]);
        let xi = rows(&noise.next, &r, d.a);

        // Target policy smoothing: a' = clip(μ'(s') + clip(σ·ξ, −c, c), −1, 1).
        let mu_next = actor_target.forward(s_next, n, &mut sh.actor_aux);
        for ((a2, &m), &x) in sh.act.iter_mut().zip(mu_next).zip(xi) {
            *a2 = (m + (sigma * x).clamp(-c, c)).clamp(-1.0, 1.0);
        }
        fill_sa(&mut sh.sa_next, s_next, &sh.act, d.s, d.a, n);
        let sa_next = &sh.sa_next[..n * (d.s + d.a)];
        let [t0, t1] = &mut sh.critic_target;
        let q1 = targets[0].forward(sa_next, n, t0);
        let q2 = targets[1].forward(sa_next, n, t1);
        // Clipped double-Q: y = clip(r + γ min(Q'1, Q'2)); no done mask (time-limit-only episodes).
        let ys = sh.y.iter_mut().zip(reward).zip(discount).zip(q1).zip(q2);
        for ((((y, &r), &g), &q1), &q2) in ys {
            *y = (r + g * q1.min(q2)).clamp(lo, hi);
        }
        // Both critics regress onto the same target: loss = MSE(Q1, y) + MSE(Q2, y).
        sh.stats = regress_critics(critics, sh, s, a, n, d);
    });
    ctx.reduce_critics(2);
    nets.step_critics(ctx.grads);
    let critic_loss = ctx.stat(|s| s.critic_loss) / (2 * d.b) as f64;
    (critic_loss, ctx.stat(|s| s.q_sum) / d.b as f64)
}

/// The actor up critic 1 over the actor's rows; returns its mean loss.
fn actor_step(ctx: &mut UpdateCtx, nets: &mut Online, batch: &Batch<'_>) -> f64 {
    let cfg = ctx.cfg;
    let d = Dims::of(cfg);
    let (actor, critic) = (&*nets.actor, &nets.critics[0]);
    ctx.for_each_shard(|r, sh| {
        let n = actor_share(&r, d.b, d.m);
        let s = &rows(batch.obs, &r, d.s)[..n * d.s];
        sh.stats.actor_loss = deterministic_actor(actor, critic, sh, s, n, cfg.action_l2, d);
    });
    ctx.reduce_actor();
    nets.step_actor(ctx.grads);
    ctx.stat(|s| s.actor_loss) / d.m as f64
}
