//! The study's three off-policy algorithms — DDPG, TD3, SAC — on the `mlp` engine.
//!
//! [`Agent`] holds all learner state (online and target networks, optimiser moments, step count,
//! RNG) and does `update(batch) → Metrics`; [`Policy`] is the part actors need. Each algorithm's
//! update reads top to bottom in its own file (`ddpg.rs`, `td3.rs`, `sac.rs`).

mod agent;
mod common;
pub mod config;
mod ddpg;
mod policy;
mod sac;
mod td3;
mod update;

pub use agent::{Agent, AlgoNets, Nets};
pub use common::{Batch, Metrics, UpdateNoise};
pub use config::{AgentConfig, Algo, ConfigError, SacConfig, Td3Config};
pub use policy::{ActMode, Policy};
pub use sac::Temperature;
pub use update::Grads;
