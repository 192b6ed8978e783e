//! SAC (Haarnoja et al. 2018): twin critics, a tanh-squashed Gaussian actor trained through the
//! reparameterisation trick, soft TD targets with the current policy's next action, and an entropy
//! temperature α that is fixed (the study) or tuned towards a target entropy.

use mlp::{gaussian, Adam};

use crate::common::{
    action_grad, fill_sa, regress_critics, rows, target_bounds, Batch, Dims, Metrics, UpdateNoise,
};
use crate::update::{Online, UpdateCtx};

/// SAC's entropy temperature: log α and its optimiser (one parameter).
#[derive(Debug, Clone, PartialEq)]
pub struct Temperature {
    pub log_alpha: f64,
    pub opt: Adam<f64>,
}

/// One SAC update.
pub(crate) fn update(
    ctx: &mut UpdateCtx,
    nets: &mut Online,
    temperature: &mut Temperature,
    batch: &Batch<'_>,
    noise: &UpdateNoise,
) -> Metrics {
    // α as it stands before this update's temperature step (Stable-Baselines3's order).
    let alpha = temperature.log_alpha.exp() as f32;
    let (critic_loss, q_mean) = critic_step(ctx, nets, alpha, batch, noise);
    let (actor_loss, mean_logp) = actor_step(ctx, nets, alpha, batch, noise);
    if ctx.cfg.sac.autotune {
        temperature_step(ctx, temperature, mean_logp);
    }
    if ctx.every(ctx.cfg.target_update_every) {
        nets.update_targets(ctx.cfg.tau, None);
    }
    Metrics {
        critic_loss,
        actor_loss: Some(actor_loss),
        q_mean,
        alpha: Some(f64::from(alpha)),
    }
}

/// Both critics onto the soft target; returns the mean critic loss and mean Q1.
fn critic_step(
    ctx: &mut UpdateCtx,
    nets: &mut Online,
    alpha: f32,
    batch: &Batch<'_>,
    noise: &UpdateNoise,
) -> (f64, f64) {
    let cfg = ctx.cfg;
    let d = Dims::of(cfg);
    let (lo, hi) = target_bounds(cfg.gamma, cfg.clip_target);
    let (actor, critics, targets) = (&*nets.actor, &*nets.critics, &*nets.critic_targets);
    ctx.for_each_shard(|r, sh| {
        let n = r.len();
        let (s, s_next, a) = (
            rows(batch.obs, &r, d.s),
            rows(batch.next_obs, &r, d.s),
            rows(batch.actions, &r, d.a),
        );
        let (reward, discount) = (&batch.rewards[r.clone()], &batch.discounts[r.clone()]);
        let xi = rows(&noise.next, &r, d.a);

        // a' ~ π(·|s') with its log-probability.
        let head = actor.forward(s_next, n, &mut sh.actor_aux);
        for i in 0..n {
            sh.logp[i] = gaussian::sample(
                &head[i * 2 * d.a..(i + 1) * 2 * d.a],
                &xi[i * d.a..(i + 1) * d.a],
                &mut sh.act[i * d.a..(i + 1) * d.a],
            );
        }
        fill_sa(&mut sh.sa_next, s_next, &sh.act, d.s, d.a, n);
        let sa_next = &sh.sa_next[..n * (d.s + d.a)];
        let [t0, t1] = &mut sh.critic_target;
        let q1 = targets[0].forward(sa_next, n, t0);
        let q2 = targets[1].forward(sa_next, n, t1);
        // Soft target: y = clip(r + γ (min Q'(s', a') − α log π(a'|s'))); no done mask.
        for i in 0..n {
            sh.y[i] =
                (reward[i] + discount[i] * (q1[i].min(q2[i]) - alpha * sh.logp[i])).clamp(lo, hi);
        }
        sh.stats = regress_critics(critics, sh, s, a, n, d);
    });
    ctx.reduce_critics(2);
    nets.step_critics(ctx.grads);
    let critic_loss = ctx.stat(|s| s.critic_loss) / (2 * d.b) as f64;
    (critic_loss, ctx.stat(|s| s.q_sum) / d.b as f64)
}

/// The actor with the updated critics: mean(α log π(a|s) − min Q(s, a)), a = tanh(μ + σξ).
/// Returns its mean loss and the mean log π (for the temperature).
fn actor_step(
    ctx: &mut UpdateCtx,
    nets: &mut Online,
    alpha: f32,
    batch: &Batch<'_>,
    noise: &UpdateNoise,
) -> (f64, f64) {
    let d = Dims::of(ctx.cfg);
    let (actor, critics) = (&*nets.actor, &*nets.critics);
    ctx.for_each_shard(|r, sh| {
        let n = r.len();
        let s = rows(batch.obs, &r, d.s);
        let xi = rows(&noise.current, &r, d.a);
        let head = actor.forward(s, n, &mut sh.actor);
        let mut logp_sum = 0.0f64;
        for i in 0..n {
            sh.logp[i] = gaussian::sample(
                &head[i * 2 * d.a..(i + 1) * 2 * d.a],
                &xi[i * d.a..(i + 1) * d.a],
                &mut sh.act[i * d.a..(i + 1) * d.a],
            );
            logp_sum += f64::from(sh.logp[i]);
        }
        fill_sa(&mut sh.sa, s, &sh.act, d.s, d.a, n);
        let sa = &sh.sa[..n * (d.s + d.a)];
        let [c0, c1] = &mut sh.critic;
        let q1 = critics[0].forward(sa, n, c0);
        let q2 = critics[1].forward(sa, n, c1);
        // d/dQ of −min(Q1, Q2) goes to whichever critic is smaller on that row.
        let mut min_q = 0.0f64;
        for i in 0..n {
            let first = q1[i] <= q2[i];
            sh.d_q[0][i] = if first { -1.0 / d.b as f32 } else { 0.0 };
            sh.d_q[1][i] = if first { 0.0 } else { -1.0 / d.b as f32 };
            min_q += f64::from(q1[i].min(q2[i]));
        }
        let w = d.s + d.a;
        critics[0].backward(
            sa,
            n,
            c0,
            &sh.d_q[0][..n],
            None,
            false,
            Some(&mut sh.d_sa[..n * w]),
        );
        action_grad(&mut sh.d_act, &sh.d_sa, d.s, d.a, n);
        critics[1].backward(
            sa,
            n,
            c1,
            &sh.d_q[1][..n],
            None,
            false,
            Some(&mut sh.d_sa[..n * w]),
        );
        for i in 0..n {
            for j in 0..d.a {
                sh.d_act[i * d.a + j] += sh.d_sa[i * w + d.s + j];
            }
        }
        // Through the squashed Gaussian ("Enforcing Action Bound": the tanh correction is in
        // log π): dL/d head from dL/da and dL/d log π = α / B.
        let head = sh.actor.output(n);
        let d_logp = alpha / d.b as f32;
        for i in 0..n {
            let (h, x) = (2 * d.a * i, d.a * i);
            gaussian::backward(
                &head[h..h + 2 * d.a],
                &xi[x..x + d.a],
                &sh.act[x..x + d.a],
                &sh.d_act[x..x + d.a],
                d_logp,
                &mut sh.d_head[h..h + 2 * d.a],
            );
        }
        actor.backward(
            s,
            n,
            &mut sh.actor,
            &sh.d_head[..n * 2 * d.a],
            Some(&mut sh.g_actor),
            false,
            None,
        );
        sh.stats.actor_loss = f64::from(alpha) * logp_sum - min_q;
        sh.stats.logp_sum = logp_sum;
    });
    ctx.reduce_actor();
    nets.step_actor(ctx.grads);
    let actor_loss = ctx.stat(|s| s.actor_loss) / d.b as f64;
    (actor_loss, ctx.stat(|s| s.logp_sum) / d.b as f64)
}

/// Temperature: loss −log α · (log π + H̄), so d/d log α = −mean(log π) − H̄.
fn temperature_step(ctx: &mut UpdateCtx, t: &mut Temperature, mean_logp: f64) {
    let target_entropy = ctx
        .cfg
        .sac
        .target_entropy
        .unwrap_or(-(ctx.cfg.action_dim as f64));
    ctx.grads.log_alpha = -(mean_logp + target_entropy);
    let mut p = [t.log_alpha];
    t.opt.update(&mut p, &[ctx.grads.log_alpha]);
    t.log_alpha = p[0];
}
