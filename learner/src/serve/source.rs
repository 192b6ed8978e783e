//! Where the learner's episodes come from: the learner-side mirror of the actor's link. Each
//! source hands out the next queued episode decoded into the learner's record, with what the
//! learner needs to know of its sender, and takes the learner's verdict back to it.

use fetch_env::Task;
use replay::EpisodeShape;
use transport::wire::EpisodeRecord;
use transport::TransportKind;

use crate::Error;

/// What became of an episode.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Ingested {
    Stored,
    /// Resent after a reconnect and already stored: acknowledged, not stored again.
    Duplicate,
    /// Malformed, of the wrong shape, or not accepted by the replay buffer.
    Refused(String),
}

/// One episode taken from a source, already decoded (or not, with the reason).
pub(crate) struct Arrival {
    pub decoded: Result<(), String>,
    pub transport: TransportKind,
    /// 0 for shared-memory actors; random per process for gRPC actors.
    pub incarnation: u64,
    pub host: String,
    /// The gRPC sender's id as its message says (a refused record may name none reliably).
    pub remote_actor: Option<u32>,
    reply: Option<grpc::RemoteEpisode>,
}

impl Arrival {
    /// Tells the sender, where it waits for an answer (gRPC actors acknowledge and resend).
    pub fn settle(&self, outcome: &Ingested) {
        if let Some(ep) = &self.reply {
            match outcome {
                Ingested::Stored | Ingested::Duplicate => ep.reply(true, ""),
                Ingested::Refused(reason) => ep.reply(false, reason),
            }
        }
    }
}

pub(crate) trait EpisodeSource {
    /// Takes the next queued episode, decoding it into `into`; None when none is queued.
    fn take(
        &mut self,
        into: &mut EpisodeRecord,
        task: Task,
        shape: &EpisodeShape,
    ) -> Result<Option<Arrival>, Error>;
    /// Drops every queued episode (the run has ended); returns how many.
    fn discard(&mut self) -> u64;
}

/// Actors on this host, over iceoryx2 shared memory.
pub(crate) struct IpcSource(pub transport::ipc::Inbox);

impl EpisodeSource for IpcSource {
    fn take(
        &mut self,
        into: &mut EpisodeRecord,
        task: Task,
        shape: &EpisodeShape,
    ) -> Result<Option<Arrival>, Error> {
        let mut decoded = None;
        self.0.receive(|b| {
            decoded = Some(into.decode_into(b, task, shape).map_err(|e| e.to_string()))
        })?;
        Ok(decoded.map(|decoded| Arrival {
            decoded,
            transport: TransportKind::Iceoryx2,
            incarnation: 0,
            host: "localhost".into(),
            remote_actor: None,
            reply: None,
        }))
    }

    fn discard(&mut self) -> u64 {
        let mut n = 0;
        while let Ok(true) = self.0.receive(|_| {}) {
            n += 1;
        }
        n
    }
}

/// Actors on other hosts, over gRPC: the server's bounded queue of their messages.
pub(crate) struct RemoteSource(pub grpc::RemoteQueue);

impl EpisodeSource for RemoteSource {
    fn take(
        &mut self,
        into: &mut EpisodeRecord,
        task: Task,
        shape: &EpisodeShape,
    ) -> Result<Option<Arrival>, Error> {
        let Ok(ep) = self.0.try_recv() else {
            return Ok(None);
        };
        Ok(Some(Arrival {
            decoded: into
                .decode_into(&ep.record, task, shape)
                .map_err(|e| e.to_string()),
            transport: TransportKind::Grpc,
            incarnation: ep.incarnation,
            host: ep.host.clone(),
            remote_actor: Some(ep.actor_id),
            reply: Some(ep),
        }))
    }

    /// Left queued, unanswered: their actors stop on the run's stop record and resend nothing.
    fn discard(&mut self) -> u64 {
        0
    }
}
