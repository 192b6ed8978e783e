//! What an actor needs from a transport, whichever it is: send an episode (waiting rather than
//! dropping), and look for newer weights. iceoryx2 implements it here; gRPC in the `grpc` crate.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::ipc::{Ipc, IpcConfig, Receiver, Sender, TransportError};

/// Which transport carries an actor's episodes to the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// Shared memory on the learner's host.
    Iceoryx2,
    /// gRPC from another host (or container).
    Grpc,
}

impl TransportKind {
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Grpc => "grpc",
        }
    }

    /// Whether an actor on it resends what was not acknowledged after a reconnect, so that a
    /// sequence number it sent before can arrive again (a duplicate). A shared-memory actor
    /// never resends: its sequence starting again means a restarted process.
    pub fn resends(self) -> bool {
        self == TransportKind::Grpc
    }
}

impl std::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

pub trait ActorLink {
    /// Delivers one encoded episode record; `sequence` counts this actor's episodes from 0.
    fn send_episode(&mut self, sequence: u64, record: &[u8]) -> Result<(), TransportError>;
    /// Calls `f` with the newest weights record that arrived since the last call, if any.
    fn poll_weights(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError>;
    /// Milliseconds spent waiting for the learner to take episodes.
    fn throttled_ms(&self) -> u64;
    fn kind(&self) -> TransportKind;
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
    /// Weights taken while waiting for a learner, handed out by the next `poll_weights`.
    stash: Vec<u8>,
    stashed: bool,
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
            stash: Vec::new(),
            stashed: false,
        })
    }
}

impl ActorLink for IpcLink {
    fn send_episode(&mut self, _sequence: u64, record: &[u8]) -> Result<(), TransportError> {
        while !self.episodes.try_send(record)? {
            // No learner listens: it is starting, restarting, or done. A finished learner left
            // a stop record behind; without one, keep the episode and wait.
            let (stash, stashed) = (&mut self.stash, &mut self.stashed);
            self.weights.receive_latest(|b| {
                stash.clear();
                stash.extend_from_slice(b);
                *stashed = true;
            })?;
            if self.stashed && crate::wire::WeightsRecord::peek_stop(&self.stash) {
                return Err(TransportError::Shutdown);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        Ok(())
    }
    fn poll_weights(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        if self.weights.receive_latest(|b| f(b))? {
            self.stashed = false;
            return Ok(true);
        }
        if std::mem::take(&mut self.stashed) {
            f(&self.stash);
            return Ok(true);
        }
        Ok(false)
    }
    fn throttled_ms(&self) -> u64 {
        self.episodes.throttled_ms()
    }
    fn kind(&self) -> TransportKind {
        TransportKind::Iceoryx2
    }
}
