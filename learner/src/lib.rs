//! The learner: HER replay feeding DDPG/TD3/SAC updates. This crate holds the learning core, the
//! learner process serving actors ([`serve`]), the single-process trainer with its epoch loop,
//! and checkpoints of the core that resume a run exactly.

pub mod checkpoint;
mod core;
pub mod eval;
pub mod local;
mod memory;
pub mod placement;
pub mod serve;
pub mod solo;
mod trainer;

pub use crate::core::{shape_of, EpochLosses, LearnerCore};
pub use actor::{eval_seed, run_episode, EpisodeTimes};
pub use run_dir::{Counters, EpochMetrics};
pub use train_config::{GrpcConfig, Preset, TrainConfig, TransportConfig};
pub use trainer::{evaluate, EvalResult, Trainer, TrainerTimes};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(transparent)]
    ConfigFile(#[from] train_config::ConfigError),
    /// A file of the run directory.
    #[error(transparent)]
    RunDir(#[from] run_dir::Error),
    #[error("transport: {0}")]
    Transport(#[from] transport::TransportError),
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
    /// A checkpoint's tensors that do not fit the run's networks.
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: String, message: String },
    /// The I/O error is part of the message, not a source, so a chain prints it once.
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("gRPC: {0}")]
    Grpc(String),
    #[error("video: {0}")]
    Video(String),
}
