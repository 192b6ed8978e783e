//! What an actor needs from a transport, whichever it is: send an episode (waiting rather than
//! dropping), and look for newer weights. iceoryx2 implements it here; gRPC in the `grpc` crate.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::ipc::{Ipc, IpcConfig, Receiver, Sender, TransportError};

pub trait ActorLink {
    /// Delivers one encoded episode record; `sequence` counts this actor's episodes from 0.
    fn send_episode(&mut self, sequence: u64, record: &[u8]) -> Result<(), TransportError>;
    /// Calls `f` with the newest weights record that arrived since the last call, if any.
    fn poll_weights(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError>;
    /// Milliseconds spent waiting for the learner to take episodes.
    fn throttled_ms(&self) -> u64;
    /// "iceoryx2" or "grpc".
    fn name(&self) -> &'static str;
    /// Link-specific counters for the actor's exit report.
    fn describe(&self) -> String {
        String::new()
    }
}

/// The shared-memory link of an actor on the learner's host.
pub struct IpcLink {
    _ipc: Ipc,
    episodes: Sender,
    weights: Receiver,
}

impl IpcLink {
    pub fn open(
        node_name: &str,
        cfg: IpcConfig,
        shutdown: Arc<AtomicBool>,
    ) -> Result<Self, TransportError> {
        let ipc = Ipc::open(node_name, cfg)?;
        let weights = ipc.weights_subscriber()?;
        let episodes = ipc.episode_sender(shutdown)?;
        Ok(IpcLink {
            _ipc: ipc,
            episodes,
            weights,
        })
    }
}

impl ActorLink for IpcLink {
    fn send_episode(&mut self, _sequence: u64, record: &[u8]) -> Result<(), TransportError> {
        self.episodes.send(record)
    }
    fn poll_weights(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        self.weights.receive_latest(|b| f(b))
    }
    fn throttled_ms(&self) -> u64 {
        self.episodes.throttled_ms()
    }
    fn name(&self) -> &'static str {
        "iceoryx2"
    }
}
