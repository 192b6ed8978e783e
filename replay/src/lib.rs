//! Replay for goal-conditioned off-policy learning: whole episodes in a ring buffer, hindsight
//! relabelling with the 'future' strategy, rewards recomputed in batches, and the running
//! observation/goal normaliser — all allocation-free per batch after warm-up. Episodes are drawn
//! uniformly, or by their energy (EBP).

mod buffer;
mod energy;
mod episode;
mod normalizer;

pub use buffer::{
    her_indices, Normalizers, RawBatch, ReplayBuffer, ReplayConfig, Returns, TrainBatch,
};
pub use energy::{trajectory_energy, EnergyPriority, Prioritization, STEP_SECONDS};
pub use episode::{Episode, EpisodeError, EpisodeShape};
pub use normalizer::Normalizer;
