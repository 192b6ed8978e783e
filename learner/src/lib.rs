//! The learner: HER replay feeding DDPG/TD3/SAC updates. This crate holds the run configuration
//! (presets, TOML, overrides), the single-process trainer with its per-epoch metrics, and
//! checkpoints that resume a run exactly.

pub mod checkpoint;
pub mod config;
mod core;
pub mod serve;
mod trainer;

pub use crate::core::{shape_of, Counters, EpochLosses, LearnerCore};
pub use actor::{eval_seed, run_episode};
pub use config::{GrpcConfig, Preset, TrainConfig, TransportConfig};
pub use trainer::{evaluate, EpochMetrics, EvalResult, Trainer};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(transparent)]
    ConfigFile(#[from] config::ConfigError),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Env(fetch_env::EnvError),
    #[error("episode refused: {0}")]
    Episode(replay::EpisodeError),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}
