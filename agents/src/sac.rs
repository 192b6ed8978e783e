//! SAC (Haarnoja et al. 2018): twin critics, a tanh-squashed Gaussian actor trained through the
//! reparameterisation trick, soft TD targets with the current policy's next action, and an entropy
//! temperature α that is fixed (the study) or tuned towards a target entropy.

use mlp::gaussian;

use crate::agent::Agent;
use crate::common::{
    action_grad, fill_sa, mse_grad, rows, target_bounds, Batch, Metrics, ShardStats, UpdateNoise,
};

pub(crate) fn update(agent: &mut Agent, batch: &Batch<'_>, noise: &UpdateNoise) -> Metrics {
    let cfg = &agent.cfg;
    let (b, s_dim, a_dim) = (cfg.batch_size, cfg.input_dim, cfg.action_dim);
    let (lo, hi) = target_bounds(cfg.gamma, cfg.clip_target);
    // α as it stands before this update's temperature step (Stable-Baselines3's order).
    let alpha = agent.nets.log_alpha.exp() as f32;
    let nets = &agent.nets;

    // Critic step.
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

            // a' ~ π(·|s') with its log-probability.
            let head = nets.actor.forward(s_next, n, &mut sh.actor_aux);
            for i in 0..n {
                sh.logp[i] = gaussian::sample(
                    &head[i * 2 * a_dim..(i + 1) * 2 * a_dim],
                    &xi[i * a_dim..(i + 1) * a_dim],
                    &mut sh.act[i * a_dim..(i + 1) * a_dim],
                );
            }
            fill_sa(&mut sh.sa_next, s_next, &sh.act, s_dim, a_dim, n);
            let sa_next = &sh.sa_next[..n * (s_dim + a_dim)];
            let [t0, t1] = &mut sh.critic_target;
            let q1 = nets.critic_targets[0].forward(sa_next, n, t0);
            let q2 = nets.critic_targets[1].forward(sa_next, n, t1);
            // Soft target: y = clip(r + γ (min Q'(s', a') − α log π(a'|s'))); no done mask.
            for i in 0..n {
                sh.y[i] = (reward[i] + discount[i] * (q1[i].min(q2[i]) - alpha * sh.logp[i]))
                    .clamp(lo, hi);
            }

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

    // Actor step, with the updated critics: mean(α log π(a|s) − min Q(s, a)), a = tanh(μ + σξ).
    let nets = &agent.nets;
    agent
        .threads
        .for_each_shard(b, &mut agent.shards, |_, r, sh| {
            let n = r.len();
            let s = rows(batch.obs, &r, s_dim);
            let xi = rows(&noise.current, &r, a_dim);
            let head = nets.actor.forward(s, n, &mut sh.actor);
            let mut logp_sum = 0.0f64;
            for i in 0..n {
                sh.logp[i] = gaussian::sample(
                    &head[i * 2 * a_dim..(i + 1) * 2 * a_dim],
                    &xi[i * a_dim..(i + 1) * a_dim],
                    &mut sh.act[i * a_dim..(i + 1) * a_dim],
                );
                logp_sum += f64::from(sh.logp[i]);
            }
            fill_sa(&mut sh.sa, s, &sh.act, s_dim, a_dim, n);
            let sa = &sh.sa[..n * (s_dim + a_dim)];
            let [c0, c1] = &mut sh.critic;
            let q1 = nets.critics[0].forward(sa, n, c0);
            let q2 = nets.critics[1].forward(sa, n, c1);
            // d/dQ of −min(Q1, Q2) goes to whichever critic is smaller on that row.
            let mut min_q = 0.0f64;
            for i in 0..n {
                let first = q1[i] <= q2[i];
                sh.d_q[0][i] = if first { -1.0 / b as f32 } else { 0.0 };
                sh.d_q[1][i] = if first { 0.0 } else { -1.0 / b as f32 };
                min_q += f64::from(q1[i].min(q2[i]));
            }
            let w = s_dim + a_dim;
            nets.critics[0].backward(
                sa,
                n,
                c0,
                &sh.d_q[0][..n],
                None,
                false,
                Some(&mut sh.d_sa[..n * w]),
            );
            action_grad(&mut sh.d_act, &sh.d_sa, s_dim, a_dim, n);
            nets.critics[1].backward(
                sa,
                n,
                c1,
                &sh.d_q[1][..n],
                None,
                false,
                Some(&mut sh.d_sa[..n * w]),
            );
            for i in 0..n {
                for j in 0..a_dim {
                    sh.d_act[i * a_dim + j] += sh.d_sa[i * w + s_dim + j];
                }
            }
            let head = sh.actor.output(n);
            let d_logp = alpha / b as f32;
            for i in 0..n {
                let (h, x) = (2 * a_dim * i, a_dim * i);
                gaussian::backward(
                    &head[h..h + 2 * a_dim],
                    &xi[x..x + a_dim],
                    &sh.act[x..x + a_dim],
                    &sh.d_act[x..x + a_dim],
                    d_logp,
                    &mut sh.d_head[h..h + 2 * a_dim],
                );
            }
            nets.actor.backward(
                s,
                n,
                &mut sh.actor,
                &sh.d_head[..n * 2 * a_dim],
                Some(&mut sh.g_actor),
                false,
                None,
            );
            sh.stats.actor_loss = f64::from(alpha) * logp_sum - min_q;
            sh.stats.logp_sum = logp_sum;
        });
    agent.reduce_actor();
    agent.step_actor();
    let actor_loss = agent.stat(|s| s.actor_loss) / b as f64;

    // Temperature: loss −log α · (log π + H̄), so d/d log α = −mean(log π) − H̄.
    if agent.cfg.sac.autotune {
        let target_entropy = agent.cfg.sac.target_entropy.unwrap_or(-(a_dim as f64));
        let mean_logp = agent.stat(|s| s.logp_sum) / b as f64;
        agent.grads.log_alpha = -(mean_logp + target_entropy);
        let mut p = [agent.nets.log_alpha];
        agent
            .nets
            .alpha_opt
            .update(&mut p, &[agent.grads.log_alpha]);
        agent.nets.log_alpha = p[0];
    }
    if agent
        .updates
        .is_multiple_of(agent.cfg.target_update_every as u64)
    {
        agent.update_targets();
    }
    Metrics {
        critic_loss,
        actor_loss: Some(actor_loss),
        q_mean,
        alpha: Some(f64::from(alpha)),
    }
}
