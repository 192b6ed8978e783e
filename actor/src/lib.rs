//! The actor role: run episodes with the newest policy and hand them on. [`rollout`] is the
//! episode loop every role shares; [`process`] is the actor process over iceoryx2.

pub mod process;
pub mod rollout;
pub mod weights;

pub use process::{run, ActorError, ActorOptions, ActorReport, ActorTimes};
pub use rollout::{eval_seed, run_episode, run_episode_observed, EpisodeTimes};
