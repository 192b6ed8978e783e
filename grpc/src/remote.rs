//! The learner side of the cross-host transport: episode streams feed a bounded queue the learner
//! drains when it wants data (a full queue stops reading the streams, so HTTP/2 flow control makes
//! remote actors wait, as shared memory does for local ones); weights go out through a watch
//! channel, so a subscriber gets the current version at once.

use std::pin::Pin;
use std::sync::Arc;

use tokio::sync::{mpsc, watch};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status as RpcStatus, Streaming};

use crate::pb;
use crate::pb::transport_server::Transport;

/// An episode from a remote actor, waiting for the learner.
#[derive(Debug)]
pub struct RemoteEpisode {
    pub actor_id: u32,
    pub incarnation: u64,
    pub sequence: u64,
    pub host: String,
    pub record: Vec<u8>,
    /// Where the learner's verdict goes.
    pub ack: mpsc::Sender<Result<pb::EpisodeAck, RpcStatus>>,
}

impl RemoteEpisode {
    /// Acknowledges (accepted, or refused with a reason); a gone stream is not an error.
    pub fn reply(&self, accepted: bool, reason: &str) {
        let _ = self.ack.try_send(Ok(pb::EpisodeAck {
            sequence: self.sequence,
            accepted,
            reason: reason.to_string(),
        }));
    }
}

pub(crate) struct TransportService {
    pub(crate) episodes: mpsc::Sender<RemoteEpisode>,
    pub(crate) weights: watch::Receiver<Option<Arc<pb::WeightsMessage>>>,
    /// Largest episode record accepted (bigger ones are refused before they are queued).
    pub(crate) max_record: usize,
    pub(crate) guard: crate::server::Guard,
}

type AckStream = Pin<Box<dyn Stream<Item = Result<pb::EpisodeAck, RpcStatus>> + Send>>;
type WeightsStream = Pin<Box<dyn Stream<Item = Result<pb::WeightsMessage, RpcStatus>> + Send>>;

#[tonic::async_trait]
impl Transport for TransportService {
    type StreamEpisodesStream = AckStream;

    async fn stream_episodes(
        &self,
        req: Request<Streaming<pb::EpisodeMessage>>,
    ) -> Result<Response<AckStream>, RpcStatus> {
        self.guard.require(&req, crate::server::Role::Actor)?;
        let mut inbound = req.into_inner();
        // Acks for at most the learner's queue plus a margin; the reader waits when it is full.
        let (ack_tx, ack_rx) = mpsc::channel(64);
        let queue = self.episodes.clone();
        let max = self.max_record;
        tokio::spawn(async move {
            while let Some(msg) = inbound.next().await {
                let msg = match msg {
                    Ok(m) => m,
                    Err(status) => {
                        let _ = ack_tx.send(Err(status)).await;
                        return;
                    }
                };
                if msg.record.len() > max {
                    let _ = ack_tx
                        .send(Ok(pb::EpisodeAck {
                            sequence: msg.sequence,
                            accepted: false,
                            reason: format!("record of {} bytes exceeds {max}", msg.record.len()),
                        }))
                        .await;
                    continue;
                }
                let ep = RemoteEpisode {
                    actor_id: msg.actor_id,
                    incarnation: msg.incarnation,
                    sequence: msg.sequence,
                    host: msg.host,
                    record: msg.record,
                    ack: ack_tx.clone(),
                };
                // Waits while the learner's queue is full: that is the backpressure.
                if queue.send(ep).await.is_err() {
                    let _ = ack_tx
                        .send(Err(RpcStatus::unavailable("the learner is shutting down")))
                        .await;
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(ack_rx),
        )))
    }

    type SubscribeWeightsStream = WeightsStream;

    async fn subscribe_weights(
        &self,
        req: Request<pb::SubscribeWeightsRequest>,
    ) -> Result<Response<WeightsStream>, RpcStatus> {
        self.guard.require(&req, crate::server::Role::Actor)?;
        let mut rx = self.weights.clone();
        let (tx, out) = mpsc::channel(2);
        tokio::spawn(async move {
            loop {
                let current = rx.borrow_and_update().clone();
                if let Some(w) = current {
                    if tx.send(Ok((*w).clone())).await.is_err() {
                        return;
                    }
                }
                if rx.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(out),
        )))
    }
}

/// The learner's end of the remote actors' episodes (bounded: a full queue holds them back).
pub type RemoteQueue = mpsc::Receiver<RemoteEpisode>;
