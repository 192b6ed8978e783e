//! DDPG (Lillicrap et al. 2016) as HER's baselines runs it: one critic, a tanh actor, TD targets from
//! the target networks clipped to the return range, and an action-magnitude penalty on the actor.
//! Both losses are taken on the same pre-update critic (baselines computes both gradients, then
//! applies them), so one pass over the batch and one reduction serve both.

use mlp::Mlp;

use crate::common::{
    actor_share, deterministic_actor, fill_sa, regress_critics, rows, target_bounds, Batch, Dims,
    Metrics,
};
use crate::update::{Online, UpdateCtx};

/// One DDPG update; `actor_target` is μ', the Polyak average of the actor.
pub(crate) fn update(
    ctx: &mut UpdateCtx,
    nets: &mut Online,
    actor_target: &mut Mlp,
    batch: &Batch<'_>,
) -> Metrics {
    let cfg = ctx.cfg;
    let d = Dims::of(cfg);
    let (lo, hi) = target_bounds(cfg.gamma, cfg.clip_target);
    let (actor, critic, critic_target) = (&*nets.actor, &nets.critics[0], &nets.critic_targets[0]);
    let target = &*actor_target;

    ctx.for_each_shard(|r, sh| {
        let n = r.len();
        let (s, s_next, a) = (
            rows(batch.obs, &r, d.s),
            rows(batch.next_obs, &r, d.s),
            rows(batch.actions, &r, d.a),
        );
        let (reward, discount) = (&batch.rewards[r.clone()], &batch.discounts[r.clone()]);

        // y = clip(r + γ Q'(s', μ'(s'))), γ per row. No (1 − done) factor: Fetch episodes end only
        // at the time limit, so every transition bootstraps.
        let a_next = target.forward(s_next, n, &mut sh.actor_aux);
        fill_sa(&mut sh.sa_next, s_next, a_next, d.s, d.a, n);
        let sa_next = &sh.sa_next[..n * (d.s + d.a)];
        let q_next = critic_target.forward(sa_next, n, &mut sh.critic_target[0]);
        for (((y, &r), &g), &q) in sh.y.iter_mut().zip(reward).zip(discount).zip(q_next) {
            *y = (r + g * q).clamp(lo, hi);
        }
        // Critic: mean (Q(s, a) − y)².
        let mut stats = regress_critics(std::slice::from_ref(critic), sh, s, a, n, d);
        // Actor, on the same pre-update critic, over the shard's share of the actor's rows.
        let n = actor_share(&r, d.b, d.m);
        stats.actor_loss =
            deterministic_actor(actor, critic, sh, &s[..n * d.s], n, cfg.action_l2, d);
        sh.stats = stats;
    });

    ctx.reduce_critics(1);
    ctx.reduce_actor();
    nets.step_critics(ctx.grads);
    nets.step_actor(ctx.grads);
    if ctx.every(cfg.target_update_every) {
        nets.update_targets(cfg.tau, Some(actor_target));
    }
    Metrics {
        critic_loss: ctx.stat(|s| s.critic_loss) / d.b as f64,
        actor_loss: Some(ctx.stat(|s| s.actor_loss) / d.m as f64),
        q_mean: ctx.stat(|s| s.q_sum) / d.b as f64,
        alpha: None,
    }
}
