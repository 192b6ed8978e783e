//! TD3 (Fujimoto et al. 2018): twin critics with the minimum in the target, target policy smoothing
//! (clipped Gaussian noise on the target action), and delayed actor and target updates.

use crate::agent::Agent;
use crate::common::{
    action_grad, actor_share, fill_sa, mse_grad, rows, target_bounds, Batch, Metrics, ShardStats,
    UpdateNoise,
};

pub(crate) fn update(agent: &mut Agent, batch: &Batch<'_>, noise: &UpdateNoise) -> Metrics {
    let cfg = &agent.cfg;
    let (b, s_dim, a_dim) = (cfg.batch_size, cfg.input_dim, cfg.action_dim);
    let (lo, hi) = target_bounds(cfg.gamma, cfg.clip_target);
    let (sigma, c) = (cfg.td3.policy_noise as f32, cfg.td3.noise_clip as f32);
    let nets = &agent.nets;
    let actor_target = nets.actor_target.as_ref().expect("TD3 has a target actor");

    // Critic step, every update.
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
            let xi = rows(&noise.next, &r, a_dim);

            // Target policy smoothing: a' = clip(μ'(s') + clip(σ·ξ, −c, c), −1, 1).
            let mu_next = actor_target.forward(s_next, n, &mut sh.actor_aux);
            for ((a2, &m), &x) in sh.act.iter_mut().zip(mu_next).zip(xi) {
                *a2 = (m + (sigma * x).clamp(-c, c)).clamp(-1.0, 1.0);
            }
            fill_sa(&mut sh.sa_next, s_next, &sh.act, s_dim, a_dim, n);
            let sa_next = &sh.sa_next[..n * (s_dim + a_dim)];
            let [t0, t1] = &mut sh.critic_target;
            let q1 = nets.critic_targets[0].forward(sa_next, n, t0);
            let q2 = nets.critic_targets[1].forward(sa_next, n, t1);
            // Clipped double-Q: y = clip(r + γ min(Q'1, Q'2)); no done mask (time-limit-only episodes).
            let targets = sh.y.iter_mut().zip(reward).zip(discount).zip(q1).zip(q2);
            for ((((y, &r), &g), &q1), &q2) in targets {
                *y = (r + g * q1.min(q2)).clamp(lo, hi);
            }

            // Both critics regress onto the same target: loss = MSE(Q1, y) + MSE(Q2, y).
            fill_sa(&mut sh.sa, s, a, s_dim, a_dim, n);
            let sa = &sh.sa[..n * (s_dim + a_dim)];
            let mut stats = ShardStats::default();
            for k in 0..2 {
                let q = nets.critics[k].forward(sa, n, &mut sh.critic[k]);
                let (sq, q_sum) = mse_grad(q, &sh.y[..n], b, &mut sh.d_q[k]);
                stats.critic_loss += sq;
                if k == 0 {
                    stats.q_sum = q_sum;
                }
                nets.critics[k].backward(
                    sa,
                    n,
                    &mut sh.critic[k],
                    &sh.d_q[k][..n],
                    Some(&mut sh.g_critic[k]),
                    false,
                    None,
                );
            }
            sh.stats = stats;
        });
    agent.reduce_critics(2);
    agent.step_critics(2);
    let critic_loss = agent.stat(|s| s.critic_loss) / (2 * b) as f64;
    let q_mean = agent.stat(|s| s.q_sum) / b as f64;

    // Delayed policy step: every policy_delay critic updates, with the just-updated critic 1.
    let mut actor_loss = None;
    if agent
        .updates
        .is_multiple_of(agent.cfg.td3.policy_delay as u64)
    {
        let cfg = &agent.cfg;
        let m = cfg.actor_rows();
        let l2 = (2.0 * cfg.action_l2 / (m * a_dim) as f64) as f32;
        let (actor, critic) = (&agent.nets.actor, &agent.nets.critics[0]);
        agent
            .threads
            .for_each_shard(b, &mut agent.shards, |_, r, sh| {
                // −mean Q1(s, μ(s)) + action_l2 · mean(μ(s)²) over the shard's share of the m
                // actor rows.
                let n = actor_share(&r, b, m);
                let s = &rows(batch.obs, &r, s_dim)[..n * s_dim];
                let pi = actor.forward(s, n, &mut sh.actor);
                fill_sa(&mut sh.sa, s, pi, s_dim, a_dim, n);
                let sa = &sh.sa[..n * (s_dim + a_dim)];
                let q_pi = critic.forward(sa, n, &mut sh.critic[0]);
                let actor_q: f64 = q_pi.iter().map(|&q| -f64::from(q)).sum();
                sh.d_q[0][..n].fill(-1.0 / m as f32);
                critic.backward(
                    sa,
                    n,
                    &mut sh.critic[0],
                    &sh.d_q[0][..n],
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
                sh.stats.actor_loss = actor_q + cfg.action_l2 * l2_sum / a_dim as f64;
            });
        agent.reduce_actor();
        agent.step_actor();
        actor_loss = Some(agent.stat(|s| s.actor_loss) / m as f64);
        // Targets move on the delayed schedule too (and no more often than target_update_every).
        if agent
            .updates
            .is_multiple_of(agent.cfg.target_update_every as u64)
        {
            agent.update_targets();
        }
    }
    Metrics {
        critic_loss,
        actor_loss,
        q_mean,
        alpha: None,
    }
}
