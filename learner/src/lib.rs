//! The learner: HER replay feeding DDPG/TD3/SAC updates. This crate holds the run configuration
//! (presets, TOML, overrides), the single-process trainer with its per-epoch metrics, and
//! checkpoints that resume a run exactly.

pub mod checkpoint;
pub mod config;
mod core;
mod memory;
pub mod serve;
mod trainer;

pub use crate::core::{shape_of, Counters, EpochLosses, LearnerCore};
pub use actor::{eval_seed, run_episode, EpisodeTimes};
pub use config::{GrpcConfig, Preset, TrainConfig, TransportConfig};
pub use trainer::{evaluate, EpochMetrics, EvalResult, Trainer, TrainerTimes};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(transparent)]
    ConfigFile(#[from] config::ConfigError),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Env(fetch_env::EnvError),
    #[error(
        "replay.capacity = {capacity} transitions needs {needed_gib:.1} GiB when full, but this \
         machine has {available_gib:.1} GiB available ({limit}): lower replay.capacity"
    )]
    ReplayTooLarge {
        capacity: usize,
        needed_gib: f64,
        available_gib: f64,
        limit: &'static str,
    },
    #[error("episode refused: {0}")]
    Episode(replay::EpisodeError),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: String, message: String },
    /// The I/O error is part of the message, not a source, so a chain prints it once.
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
}
