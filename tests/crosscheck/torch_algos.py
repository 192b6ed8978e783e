"""DDPG, TD3 and SAC updates written in plain PyTorch, the way Stable-Baselines3 / CleanRL /
baselines-HER write them, on nn.Sequential networks whose parameter names match fetchrl's
safetensors files. Used as the reference for the cross-check and as the peer in the benchmark.

Every update takes the noise it needs as arguments, so it is a function of (state, batch, noise),
exactly like fetchrl's `Agent::update_with_noise`.
"""
import math

import torch
import torch.nn as nn

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def mlp(sizes, out_act=None):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class Agent:
    """All nets of one algorithm plus their Adam optimisers."""

    def __init__(self, cfg, fused=False):
        self.cfg = cfg
        s, a, h = cfg["input_dim"], cfg["action_dim"], cfg["hidden"]
        algo = cfg["algo"]
        if algo == "sac":
            self.actor = mlp([s] + h + [2 * a])
            self.actor_target = None
        else:
            self.actor = mlp([s] + h + [a], nn.Tanh())
            self.actor_target = mlp([s] + h + [a], nn.Tanh())
        n = 1 if algo == "ddpg" else 2
        self.critics = [mlp([s + a] + h + [1]) for _ in range(n)]
        self.critic_targets = [mlp([s + a] + h + [1]) for _ in range(n)]
        for t, c in zip(self.critic_targets, self.critics):
            t.load_state_dict(c.state_dict())
        if self.actor_target is not None:
            self.actor_target.load_state_dict(self.actor.state_dict())
        betas = tuple(cfg.get("adam_betas", (0.9, 0.999)))
        eps = cfg.get("adam_eps", 1e-8)
        kw = dict(betas=betas, eps=eps, fused=True) if fused else dict(betas=betas, eps=eps, foreach=False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg["actor_lr"], **kw)
        self.critic_opts = [torch.optim.Adam(c.parameters(), lr=cfg["critic_lr"], **kw) for c in self.critics]
        self.log_alpha = torch.tensor([math.log(cfg["sac"]["alpha"])], requires_grad=True)
        alpha_lr = cfg["sac"].get("alpha_lr") or cfg["actor_lr"]
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=alpha_lr, betas=betas, eps=eps)
        self.updates = 0

    def actor_rows(self, obs):
        """The rows the actor's loss takes: m = round(b · actor_batch_fraction) of b rows over
        `threads` shards, the first (cumulative, floored) b_i·m/b rows of each shard i — written out
        here from the definition, not shared with fetchrl's code."""
        b, threads = obs.shape[0], self.cfg["threads"]
        m = math.floor(b * self.cfg["actor_batch_fraction"] + 0.5)
        if m == b:
            return obs
        base, extra = divmod(b, threads)
        idx, start = [], 0
        for i in range(threads):
            end = start + base + (1 if i < extra else 0)
            idx += range(start, start + end * m // b - start * m // b)
            start = end
        return obs[torch.tensor(idx)]

    def bounds(self):
        g = self.cfg["gamma"]
        return (-1.0 / (1.0 - g), 0.0) if self.cfg["clip_target"] else (-math.inf, math.inf)

    def polyak(self):
        tau = self.cfg["tau"]
        with torch.no_grad():
            pairs = list(zip(self.critic_targets, self.critics))
            if self.actor_target is not None:
                pairs.append((self.actor_target, self.actor))
            for t, o in pairs:
                for pt, po in zip(t.parameters(), o.parameters()):
                    pt.mul_(1.0 - tau).add_(po, alpha=tau)

    def update(self, obs, act, rew, disc, next_obs, noise_next, noise_cur):
        """`disc` is each row's bootstrap discount: γ for a one-step row, γ^k for a k-step sum."""
        self.updates += 1
        algo = self.cfg["algo"]
        return {"ddpg": self._ddpg, "td3": self._td3, "sac": self._sac}[algo](
            obs, act, rew, disc, next_obs, noise_next, noise_cur)

    def _ddpg(self, obs, act, rew, disc, next_obs, *_):
        cfg, (lo, hi) = self.cfg, self.bounds()
        critic, actor = self.critics[0], self.actor
        with torch.no_grad():
            a2 = self.actor_target(next_obs)
            y = (rew + disc * self.critic_targets[0](torch.cat([next_obs, a2], 1))).clamp(lo, hi)
        q = critic(torch.cat([obs, act], 1))
        critic_loss = (q - y).pow(2).mean()
        obs_a = self.actor_rows(obs)
        pi = actor(obs_a)
        actor_loss = -critic(torch.cat([obs_a, pi], 1)).mean() + cfg["action_l2"] * pi.pow(2).mean()
        # baselines: both gradients from the same (pre-update) critic, then both applied.
        self.actor_opt.zero_grad()
        self.critic_opts[0].zero_grad()
        actor_loss.backward(inputs=list(actor.parameters()))
        critic_loss.backward(inputs=list(critic.parameters()))
        self.actor_opt.step()
        self.critic_opts[0].step()
        if self.updates % cfg["target_update_every"] == 0:
            self.polyak()

    def _critic_step(self, obs, act, y):
        for c, opt in zip(self.critics, self.critic_opts):
            opt.zero_grad()
        q = [c(torch.cat([obs, act], 1)) for c in self.critics]
        loss = sum((qi - y).pow(2).mean() for qi in q)
        loss.backward()
        for opt in self.critic_opts:
            opt.step()

    def _td3(self, obs, act, rew, disc, next_obs, noise_next, _):
        cfg, (lo, hi) = self.cfg, self.bounds()
        t = cfg["td3"]
        with torch.no_grad():
            smooth = (t["policy_noise"] * noise_next).clamp(-t["noise_clip"], t["noise_clip"])
            a2 = (self.actor_target(next_obs) + smooth).clamp(-1.0, 1.0)
            sa2 = torch.cat([next_obs, a2], 1)
            q2 = torch.min(self.critic_targets[0](sa2), self.critic_targets[1](sa2))
            y = (rew + disc * q2).clamp(lo, hi)
        self._critic_step(obs, act, y)
        if self.updates % t["policy_delay"] == 0:
            obs_a = self.actor_rows(obs)
            pi = self.actor(obs_a)
            actor_loss = -self.critics[0](torch.cat([obs_a, pi], 1)).mean() + cfg["action_l2"] * pi.pow(2).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward(inputs=list(self.actor.parameters()))
            self.actor_opt.step()
            if self.updates % cfg["target_update_every"] == 0:
                self.polyak()

    def _sample(self, head, eps):
        a_dim = head.shape[1] // 2
        mean, log_std = head[:, :a_dim], head[:, a_dim:].clamp(LOG_STD_MIN, LOG_STD_MAX)
        u = mean + log_std.exp() * eps
        a = torch.tanh(u)
        # Normal log-density under reparameterisation, minus the exact tanh correction.
        logp = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(1, keepdim=True)
        logp = logp - (2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(1, keepdim=True)
        return a, logp

    def _sac(self, obs, act, rew, disc, next_obs, noise_next, noise_cur):
        cfg, (lo, hi) = self.cfg, self.bounds()
        s = cfg["sac"]
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            a2, logp2 = self._sample(self.actor(next_obs), noise_next)
            sa2 = torch.cat([next_obs, a2], 1)
            q2 = torch.min(self.critic_targets[0](sa2), self.critic_targets[1](sa2))
            y = (rew + disc * (q2 - alpha * logp2)).clamp(lo, hi)
        self._critic_step(obs, act, y)
        a, logp = self._sample(self.actor(obs), noise_cur)
        sa = torch.cat([obs, a], 1)
        q = torch.min(self.critics[0](sa), self.critics[1](sa))
        actor_loss = (alpha * logp - q).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward(inputs=list(self.actor.parameters()))
        self.actor_opt.step()
        if s["autotune"]:
            target = s.get("target_entropy")
            target = -float(cfg["action_dim"]) if target is None else target
            alpha_loss = -(self.log_alpha * (logp.detach() + target)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
        if self.updates % cfg["target_update_every"] == 0:
            self.polyak()

    def named_nets(self):
        nets = {"actor": self.actor}
        if self.actor_target is not None:
            nets["actor_target"] = self.actor_target
        for k, (c, t) in enumerate(zip(self.critics, self.critic_targets)):
            nets[f"critic{k}"] = c
            nets[f"critic_target{k}"] = t
        return nets
