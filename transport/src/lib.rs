//! What crosses process boundaries in fetchrl, and how: fixed, validated wire records
//! ([`wire`]), the iceoryx2 shared-memory transport for one host ([`ipc`]) and the on-disk
//! spool of epoch-end weights for the evaluator ([`spool`]). The data flows one
//! way: episodes from actors to the learner, weights from the learner to actors and the evaluator.

pub mod ipc;
pub mod link;
pub mod spool;
pub mod wire;

pub use ipc::{Ipc, IpcConfig, TransportError};
pub use link::{ActorLink, IpcLink, TransportKind};
pub use spool::EpochSpool;
pub use wire::{
    EpisodeRecord, EpochStats, EvalRecord, RunState, StatusRecord, WeightsRecord, WireError,
};
