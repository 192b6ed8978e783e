//! The episode ring buffer and HER's 'future' relabelling (Andrychowicz et al. 2017; baselines'
//! `make_sample_her_transitions`).

use documented::DocumentedFields;
use fetch_env::GoalReward;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::energy::{trajectory_energy, EnergyPriority, Prioritization, SumTree};
use crate::episode::{Episode, EpisodeError, EpisodeShape};
use crate::normalizer::Normalizer;

/// Replay and normalisation settings; defaults are baselines' HER.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// Capacity in transitions (whole episodes are kept). Valid: at least one episode (50), and
    /// what fits in this machine's memory.
    pub capacity: usize,
    /// Relabelled goals per real one: a sampled transition gets a future goal with probability
    /// 1 − 1/(1 + replay_k) (0.8 at 4). Valid: 0 to 64.
    pub replay_k: usize,
    /// Observations and goals are clipped to ±obs_clip before normalising. Valid: > 0.
    pub obs_clip: f32,
    /// The normalisers' std floor. Valid: > 0.
    pub norm_eps: f64,
    /// Normalised values are clipped to ±norm_clip. Valid: > 0.
    pub norm_clip: f32,
    /// Rewards summed per sampled row before bootstrapping: the target is
    /// Σ_{j<k} γ^j r_{t+j} + γ^k Q'(s_{t+k}) with k = min(n_step, T − t), every reward taken
    /// against the row's (relabelled) goal. 1 is HER's one-step target; larger n carries a sparse
    /// success back faster at the cost of bias from the exploring behaviour policy (MHER,
    /// Yang et al. 2021). Valid: 1 to 50.
    pub n_step: usize,
    /// How a batch's episodes are drawn: "none" (uniformly, HER) or "energy" (in proportion to
    /// the energy the object gained over the episode: EBP, Zhao & Tresp 2018). Valid: none,
    /// energy.
    pub prioritization: Prioritization,
    /// EBP: each step's energy gain is clipped to [0, clip_energy] before the episode's sum.
    /// Valid: > 0.
    pub clip_energy: f64,
    /// EBP: an episode's weight is its energy^(1 / (energy_temperature + 0.01)). Valid: ≥ 0.
    pub energy_temperature: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            capacity: 1_000_000,
            replay_k: 4,
            obs_clip: 200.0,
            norm_eps: 0.01,
            norm_clip: 5.0,
            n_step: 1,
            prioritization: Prioritization::None,
            clip_energy: 0.5,
            energy_temperature: 1.0,
        }
    }
}

impl ReplayConfig {
    /// EBP's settings when episodes are drawn by energy, else None.
    pub fn energy_priority(&self) -> Option<EnergyPriority> {
        (self.prioritization == Prioritization::Energy).then_some(EnergyPriority {
            clip: self.clip_energy,
            temperature: self.energy_temperature,
        })
    }

    /// Probability that a sampled transition's goal is replaced by a future achieved goal.
    pub fn future_p(&self) -> f64 {
        1.0 - 1.0 / (1.0 + self.replay_k as f64)
    }
}

/// Draws (t, goal step) for one HER sample from an episode of `steps` steps: t ~ U{0..T−1}; with
/// probability `future_p` the goal is the achieved goal at future_t = t + 1 + ⌊U·(T − t)⌋ ∈ [t+1, T]
/// (an index into the T+1 achieved goals), else `None` (keep the episode's goal).
#[inline]
pub fn her_indices(rng: &mut impl Rng, steps: usize, future_p: f64) -> (usize, Option<usize>) {
    let t = rng.gen_range(0..steps);
    let relabel = rng.gen::<f64>() < future_p;
    let offset = (rng.gen::<f64>() * (steps - t) as f64) as usize;
    (t, relabel.then_some(t + 1 + offset))
}

/// A sampled batch before normalisation, `rows` rows (buffers sized once, reused).
#[derive(Debug, Clone, Default)]
pub struct RawBatch {
    pub rows: usize,
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub goal: Vec<f32>,
    pub actions: Vec<f32>,
    /// The n-step reward sum Σ_{j<k} γ^j r_{t+j} (the one-step reward when n_step is 1).
    pub rewards: Vec<f32>,
    /// γ^k: the bootstrap's discount for `next_obs`, which is step t + k.
    pub discounts: Vec<f32>,
    /// Achieved goal after the action, step t + 1 (the one-step reward is computed from it).
    pub achieved_next: Vec<f32>,
    /// Scratch: (episode slot, t) of each row, and one step's rewards.
    origin: Vec<(usize, usize)>,
    step_rewards: Vec<f32>,
}

impl RawBatch {
    pub fn new(rows: usize, shape: &EpisodeShape) -> Self {
        RawBatch {
            rows,
            obs: vec![0.0; rows * shape.obs_dim],
            next_obs: vec![0.0; rows * shape.obs_dim],
            goal: vec![0.0; rows * shape.goal_dim],
            actions: vec![0.0; rows * shape.action_dim],
            rewards: vec![0.0; rows],
            discounts: vec![0.0; rows],
            achieved_next: vec![0.0; rows * shape.goal_dim],
            origin: vec![(0, 0); rows],
            step_rewards: vec![0.0; rows],
        }
    }
}

/// How sampled rows' targets are formed: the rewards summed before bootstrapping, and γ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Returns {
    pub n_step: usize,
    pub gamma: f64,
}

/// Episodes in a ring: once full, the oldest episode is overwritten.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    shape: EpisodeShape,
    /// Episode slots; `capacity / T`.
    slots: usize,
    obs: Vec<f32>,
    achieved: Vec<f32>,
    desired: Vec<f32>,
    actions: Vec<f32>,
    /// Episodes stored since creation (the next slot is `stored % slots`).
    stored: u64,
    /// With EBP: the settings, and each slot's weight.
    energy: Option<(EnergyPriority, SumTree)>,
}

impl ReplayBuffer {
    /// Memory is reserved as episodes arrive, up to `capacity` transitions.
    pub fn new(shape: EpisodeShape, capacity: usize) -> Self {
        let slots = (capacity / shape.steps).max(1);
        ReplayBuffer {
            shape,
            slots,
            obs: Vec::new(),
            achieved: Vec::new(),
            desired: Vec::new(),
            actions: Vec::new(),
            stored: 0,
            energy: None,
        }
    }

    /// Draws episodes by their energy (EBP) instead of uniformly; episodes already held get
    /// their weights now.
    pub fn with_energy_priority(mut self, priority: Option<EnergyPriority>) -> Self {
        self.energy = priority.map(|p| (p, SumTree::new(self.slots)));
        self.weigh_held();
        self
    }

    /// The trajectory energy of the episode in `slot` (EBP's measure, with its clip).
    fn slot_energy(&self, slot: usize, clip: f64) -> f64 {
        let per = (self.shape.steps + 1) * self.shape.goal_dim;
        trajectory_energy(
            &self.achieved[slot * per..(slot + 1) * per],
            self.shape.goal_dim,
            clip,
        )
    }

    /// Sets the EBP weight of the episode in `slot` (nothing without EBP).
    fn weigh(&mut self, slot: usize) {
        let Some(p) = self.energy.as_ref().map(|(p, _)| *p) else {
            return;
        };
        let w = p.weight(self.slot_energy(slot, p.clip));
        if let Some((_, tree)) = self.energy.as_mut() {
            tree.set(slot, w);
        }
    }

    fn weigh_held(&mut self) {
        for slot in 0..self.episodes() {
            self.weigh(slot);
        }
    }

    pub fn shape(&self) -> &EpisodeShape {
        &self.shape
    }
    /// Bytes the buffer holds once every slot is filled (it grows to this as episodes arrive).
    pub fn bytes_when_full(&self) -> u64 {
        let (s, t) = (self.shape, self.shape.steps);
        let per = (t + 1) * s.obs_dim + (t + 1) * s.goal_dim + t * s.goal_dim + t * s.action_dim;
        self.slots as u64 * per as u64 * std::mem::size_of::<f32>() as u64
    }
    /// Episodes currently held.
    pub fn episodes(&self) -> usize {
        (self.stored as usize).min(self.slots)
    }
    /// Transitions currently held.
    pub fn transitions(&self) -> usize {
        self.episodes() * self.shape.steps
    }
    /// Episodes stored since creation.
    pub fn stored(&self) -> u64 {
        self.stored
    }

    /// Validates and stores an episode; a bad one is refused and nothing is changed.
    pub fn store(&mut self, ep: &Episode) -> Result<(), EpisodeError> {
        ep.validate(&self.shape)?;
        let slot = (self.stored % self.slots as u64) as usize;
        let s = self.shape;
        let t = s.steps;
        let put = |buf: &mut Vec<f32>, src: &[f32], per: usize| {
            let start = slot * per;
            if buf.len() < start + per {
                buf.resize(start + per, 0.0);
            }
            buf[start..start + per].copy_from_slice(src);
        };
        put(&mut self.obs, &ep.obs, (t + 1) * s.obs_dim);
        put(&mut self.achieved, &ep.achieved, (t + 1) * s.goal_dim);
        put(&mut self.desired, &ep.desired, t * s.goal_dim);
        put(&mut self.actions, &ep.actions, t * s.action_dim);
        self.stored += 1;
        self.weigh(slot);
        Ok(())
    }

    /// Samples `out.rows` transitions over stored episodes (uniformly, or by weight with EBP; an
    /// EBP buffer whose episodes all have no energy draws uniformly) and uniformly over steps,
    /// relabels goals with HER 'future', and recomputes each row's rewards against its goal with `reward` (batched,
    /// one call per step of the n-step sum). Allocates nothing.
    ///
    /// # Panics
    /// When the buffer is empty or `returns.n_step` is 0.
    pub fn sample(
        &self,
        rng: &mut impl Rng,
        future_p: f64,
        reward: &GoalReward,
        returns: Returns,
        out: &mut RawBatch,
    ) {
        assert!(self.episodes() > 0, "sampling from an empty replay buffer");
        assert!(returns.n_step > 0, "n_step must be at least 1");
        let n = self.episodes();
        let tree = self
            .energy
            .as_ref()
            .map(|(_, tree)| tree)
            .filter(|tree| tree.total() > 0.0);
        for i in 0..out.rows {
            let e = match tree {
                Some(tree) => tree.find(rng.gen::<f64>() * tree.total()),
                None => rng.gen_range(0..n),
            };
            let (t, future) = her_indices(rng, self.shape.steps, future_p);
            self.write_row(e, t, future, i, out);
            out.origin[i] = (e, t);
        }
        if returns.n_step == 1 {
            reward.compute_reward(&out.achieved_next, &out.goal, &mut out.rewards);
            out.discounts.fill(returns.gamma as f32);
        } else {
            self.n_step_returns(reward, returns, out);
        }
    }

    /// Rewards r_{t+j} for j = n−1 down to 0 (so `achieved_next` ends at step t + 1), summed with
    /// γ^j where t + j is still inside the episode; `next_obs` moved to step t + k.
    fn n_step_returns(&self, reward: &GoalReward, returns: Returns, out: &mut RawBatch) {
        let s = self.shape;
        let (od, gd) = (s.obs_dim, s.goal_dim);
        let horizon = |t: usize| returns.n_step.min(s.steps - t);
        out.rewards.fill(0.0);
        for j in (0..returns.n_step).rev() {
            for (i, &(e, t)) in out.origin.iter().enumerate() {
                if j < horizon(t) {
                    let src = (e * (s.steps + 1) + t + 1 + j) * gd;
                    out.achieved_next[i * gd..(i + 1) * gd]
                        .copy_from_slice(&self.achieved[src..src + gd]);
                }
            }
            reward.compute_reward(&out.achieved_next, &out.goal, &mut out.step_rewards);
            let discount = returns.gamma.powi(j as i32) as f32;
            for (i, &(_, t)) in out.origin.iter().enumerate() {
                if j < horizon(t) {
                    out.rewards[i] += discount * out.step_rewards[i];
                }
            }
        }
        for (i, &(e, t)) in out.origin.iter().enumerate() {
            let k = horizon(t);
            let src = (e * (s.steps + 1) + t + k) * od;
            out.next_obs[i * od..(i + 1) * od].copy_from_slice(&self.obs[src..src + od]);
            out.discounts[i] = returns.gamma.powi(k as i32) as f32;
        }
    }

    fn write_row(&self, e: usize, t: usize, future: Option<usize>, i: usize, out: &mut RawBatch) {
        let s = self.shape;
        let steps = s.steps;
        let (od, gd, ad) = (s.obs_dim, s.goal_dim, s.action_dim);
        let obs = &self.obs[e * (steps + 1) * od..(e + 1) * (steps + 1) * od];
        let ag = &self.achieved[e * (steps + 1) * gd..(e + 1) * (steps + 1) * gd];
        out.obs[i * od..(i + 1) * od].copy_from_slice(&obs[t * od..(t + 1) * od]);
        out.next_obs[i * od..(i + 1) * od].copy_from_slice(&obs[(t + 1) * od..(t + 2) * od]);
        out.achieved_next[i * gd..(i + 1) * gd].copy_from_slice(&ag[(t + 1) * gd..(t + 2) * gd]);
        out.actions[i * ad..(i + 1) * ad]
            .copy_from_slice(&self.actions[(e * steps + t) * ad..(e * steps + t + 1) * ad]);
        let goal = match future {
            Some(f) => &ag[f * gd..(f + 1) * gd],
            None => &self.desired[(e * steps + t) * gd..(e * steps + t + 1) * gd],
        };
        out.goal[i * gd..(i + 1) * gd].copy_from_slice(goal);
    }

    /// Raw storage for checkpoints: (obs, achieved, desired, actions) of the held slots, and the
    /// stored counter.
    pub fn raw(&self) -> (&[f32], &[f32], &[f32], &[f32], u64) {
        (
            &self.obs,
            &self.achieved,
            &self.desired,
            &self.actions,
            self.stored,
        )
    }

    /// Restores what `raw` returned.
    pub fn restore(
        &mut self,
        obs: Vec<f32>,
        achieved: Vec<f32>,
        desired: Vec<f32>,
        actions: Vec<f32>,
        stored: u64,
    ) {
        self.obs = obs;
        self.achieved = achieved;
        self.desired = desired;
        self.actions = actions;
        self.stored = stored;
        self.weigh_held();
    }
}

/// The observation and goal normalisers with the clipping that precedes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizers {
    pub obs: Normalizer,
    pub goal: Normalizer,
    pub obs_clip: f32,
}

impl Normalizers {
    pub fn new(shape: &EpisodeShape, cfg: &ReplayConfig) -> Self {
        Normalizers {
            obs: Normalizer::new(shape.obs_dim, cfg.norm_eps, cfg.norm_clip),
            goal: Normalizer::new(shape.goal_dim, cfg.norm_eps, cfg.norm_clip),
            obs_clip: cfg.obs_clip,
        }
    }

    /// Network input width: observation ++ goal.
    pub fn input_dim(&self) -> usize {
        self.obs.size() + self.goal.size()
    }

    /// Updates both normalisers from T HER-resampled transitions of a new episode (baselines'
    /// `_update_normalizer`), then recomputes their statistics. `scratch` is reused.
    pub fn update_from_episode(
        &mut self,
        ep: &Episode,
        shape: &EpisodeShape,
        rng: &mut impl Rng,
        future_p: f64,
        scratch: &mut RawBatch,
    ) {
        let steps = shape.steps;
        let (od, gd) = (shape.obs_dim, shape.goal_dim);
        for i in 0..steps.min(scratch.rows) {
            let (t, future) = her_indices(rng, steps, future_p);
            scratch.obs[i * od..(i + 1) * od].copy_from_slice(&ep.obs[t * od..(t + 1) * od]);
            let goal = match future {
                Some(f) => &ep.achieved[f * gd..(f + 1) * gd],
                None => &ep.desired[t * gd..(t + 1) * gd],
            };
            scratch.goal[i * gd..(i + 1) * gd].copy_from_slice(goal);
        }
        let n = steps.min(scratch.rows);
        let c = self.obs_clip;
        for x in scratch.obs[..n * od]
            .iter_mut()
            .chain(scratch.goal[..n * gd].iter_mut())
        {
            *x = x.clamp(-c, c);
        }
        self.obs.update(&scratch.obs[..n * od]);
        self.goal.update(&scratch.goal[..n * gd]);
        self.obs.recompute();
        self.goal.recompute();
    }

    /// Writes the network input `[norm(clip(obs)), norm(clip(goal))]` for one row.
    #[inline]
    pub fn input(&self, obs: &[f32], goal: &[f32], out: &mut [f32]) {
        let (o_out, g_out) = out.split_at_mut(self.obs.size());
        self.obs.normalize_clipped(obs, self.obs_clip, o_out);
        self.goal.normalize_clipped(goal, self.obs_clip, g_out);
    }

    /// Normalises a raw batch into network inputs: `obs`/`next_obs` rows are `input_dim` wide
    /// (the same relabelled goal on both), actions and rewards copied.
    pub fn batch(&self, raw: &RawBatch, out: &mut TrainBatch) {
        let (od, gd, w) = (self.obs.size(), self.goal.size(), self.input_dim());
        for i in 0..raw.rows {
            let g = &raw.goal[i * gd..(i + 1) * gd];
            self.input(
                &raw.obs[i * od..(i + 1) * od],
                g,
                &mut out.obs[i * w..(i + 1) * w],
            );
            self.input(
                &raw.next_obs[i * od..(i + 1) * od],
                g,
                &mut out.next_obs[i * w..(i + 1) * w],
            );
        }
        out.actions.copy_from_slice(&raw.actions);
        out.rewards.copy_from_slice(&raw.rewards);
        out.discounts.copy_from_slice(&raw.discounts);
    }
}

/// A normalised training batch, ready for an agent update.
#[derive(Debug, Clone, Default)]
pub struct TrainBatch {
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    /// Per-row bootstrap discount γ^k.
    pub discounts: Vec<f32>,
}

impl TrainBatch {
    pub fn new(rows: usize, input_dim: usize, action_dim: usize) -> Self {
        TrainBatch {
            obs: vec![0.0; rows * input_dim],
            next_obs: vec![0.0; rows * input_dim],
            actions: vec![0.0; rows * action_dim],
            rewards: vec![0.0; rows],
            discounts: vec![0.0; rows],
        }
    }
}
