//! DDPG (Lillicrap et al. 2016) as HER's baselines runs it: one critic, a tanh actor, TD targets from
//! the target networks clipped to the return range, and an action-magnitude penalty on the actor.
//! Both losses are taken on the same pre-update critic (baselines computes both gradients, then
//! applies them), so one pass over the batch and one reduction serve both.

use crate::agent::Agent;
use crate::common::{
    action_grad, actor_share, fill_sa, mse_grad, rows, target_bounds, Batch, Metrics, ShardStats,
};

pub(crate) fn update(agent: &mut Agent, batch: &Batch<'_>) -> Metrics {
    let cfg = &agent.cfg;
    let (b, s_dim, a_dim) = (cfg.batch_size, cfg.input_dim, cfg.action_dim);
    let m = cfg.actor_rows();
    let (lo, hi) = target_bounds(cfg.gamma, cfg.clip_target);
    let l2 = (2.0 * cfg.action_l2 / (m * a_dim) as f64) as f32;
    let nets = &agent.nets;
    let actor_target = nets.actor_target.as_ref().expect("DDPG has a target actor");
    let (actor, critic, critic_target) = (&nets.actor, &nets.critics[0], &nets.critic_targets[0]);

    agent
        .threads
        .for_each_shard(b, &mut agent.shards, |_, r, sh| {
            let n = r.len();
            let (s, s_next, a) = (
                rows(batch.obs, &r, s_dim),
                rows(batch.next_obs, &r, s_dim),
                rows(batch.actions, &r, a_dim),
            );
            let (reward, discount) = (&batch.rewards[r.clone()], &batch.discounts[r.clone()]);

            // y = clip(r + γ Q'(s', μ'(s'))), γ per row. No (1 − done) factor: Fetch episodes end only at the time
            // limit, so every transition bootstraps.
            let a_next = actor_target.forward(s_next, n, &mut sh.actor_aux);
            fill_sa(&mut sh.sa_next, s_next, a_next, s_dim, a_dim, n);
            let q_next = critic_target.forward(
                &sh.sa_next[..n * (s_dim + a_dim)],
                n,
                &mut sh.critic_target[0],
            );
            for (((y, &r), &g), &q) in sh.y.iter_mut().zip(reward).zip(discount).zip(q_next) {
                *y = (r + g * q).clamp(lo, hi);
            }

            // Critic: mean (Q(s, a) − y)².
            fill_sa(&mut sh.sa, s, a, s_dim, a_dim, n);
            let sa = &sh.sa[..n * (s_dim + a_dim)];
            let q = critic.forward(sa, n, &mut sh.critic[0]);
            let (sq, q_sum) = mse_grad(q, &sh.y[..n], b, &mut sh.d_q[0]);
            critic.backward(
                sa,
                n,
                &mut sh.critic[0],
                &sh.d_q[0][..n],
                Some(&mut sh.g_critic[0]),
                false,
                None,
            );

            // Actor: −mean Q(s, μ(s)) + action_l2 · mean(μ(s)²) over the shard's share of the m
            // actor rows; dQ/da through the critic without its weight gradients.
            let n = actor_share(&r, b, m);
            let s = &s[..n * s_dim];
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
            let pi = sh.actor.output(n);
            let mut l2_sum = 0.0f64;
            for (d, &p) in sh.d_act[..n * a_dim].iter_mut().zip(pi) {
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

            sh.stats = ShardStats {
                critic_loss: sq,
                actor_loss: actor_q + cfg.action_l2 * l2_sum / a_dim as f64,
                q_sum,
                logp_sum: 0.0,
            };
        });

    agent.reduce_critics(1);
    agent.reduce_actor();
    agent.step_critics(1);
    agent.step_actor();
    if agent
        .updates
        .is_multiple_of(agent.cfg.target_update_every as u64)
    {
        agent.update_targets();
    }
    Metrics {
        critic_loss: agent.stat(|s| s.critic_loss) / b as f64,
        actor_loss: Some(agent.stat(|s| s.actor_loss) / m as f64),
        q_mean: agent.stat(|s| s.q_sum) / b as f64,
        alpha: None,
    }
}
