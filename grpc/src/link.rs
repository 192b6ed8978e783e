//! The gRPC link of an actor on another host: episodes over one bidirectional stream with a window
//! of unacknowledged records (resent after a reconnect; the learner drops duplicates), weights from
//! a server stream kept in a last-value slot by a background task that reconnects by itself.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tonic::transport::{Channel, Endpoint};
use transport::{ActorLink, TransportError};

use crate::client::Bearer;
use crate::pb;
use crate::pb::transport_client::TransportClient;

type Client = TransportClient<tonic::service::interceptor::InterceptedService<Channel, Bearer>>;

fn terr(what: &'static str) -> impl FnOnce(&dyn std::fmt::Display) -> TransportError {
    move |e| TransportError::Grpc {
        what,
        message: e.to_string(),
    }
}

/// The newest weights (version, encoded record) the background task received.
type WeightsSlot = Arc<Mutex<Option<(u64, Vec<u8>)>>>;

struct Stream {
    tx: mpsc::Sender<pb::EpisodeMessage>,
    acks: tonic::Streaming<pb::EpisodeAck>,
}

pub struct GrpcLink {
    /// Always Some until drop, which shuts it down without waiting on the reconnect loop.
    rt: Option<tokio::runtime::Runtime>,
    endpoint: Endpoint,
    bearer: Bearer,
    actor_id: u32,
    incarnation: u64,
    host: String,
    /// Sent but not yet acknowledged, oldest first.
    pending: VecDeque<(u64, Vec<u8>)>,
    window: usize,
    stream: Option<Stream>,
    weights: WeightsSlot,
    seen_version: u64,
    shutdown: Arc<AtomicBool>,
    waited: Duration,
    /// Episodes the learner refused (malformed): not resent.
    pub refused: u64,
    /// Episodes the learner acknowledged as stored (or as already stored, after a resend).
    pub acknowledged: u64,
    pub reconnects: u64,
    reported_outage: bool,
}

impl GrpcLink {
    /// Prepares a link to `url` (`http://host:port`); connections are made (and remade) lazily.
    pub fn new(
        url: &str,
        token: Option<&str>,
        actor_id: u32,
        shutdown: Arc<AtomicBool>,
    ) -> Result<Self, TransportError> {
        Self::with_tls(url, token, None, actor_id, shutdown)
    }

    /// As `new`, trusting the PEM CA certificate `ca` for an https URL.
    pub fn with_tls(
        url: &str,
        token: Option<&str>,
        ca: Option<&std::path::Path>,
        actor_id: u32,
        shutdown: Arc<AtomicBool>,
    ) -> Result<Self, TransportError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(|e| terr("runtime")(&e))?;
        let endpoint = Endpoint::from_shared(url.to_string())
            .map_err(|e| terr("learner url")(&e))?
            .connect_timeout(Duration::from_secs(3))
            .http2_keep_alive_interval(Duration::from_secs(10));
        let endpoint = match ca {
            Some(ca) => {
                let tls = crate::client::tls_config(ca).map_err(|e| terr("tls")(&e))?;
                endpoint.tls_config(tls).map_err(|e| terr("tls")(&e))?
            }
            None => endpoint,
        };
        let bearer = Bearer(match token {
            Some(t) => Some(
                format!("Bearer {t}")
                    .parse()
                    .map_err(|_| terr("token")(&"not ASCII"))?,
            ),
            None => None,
        });
        let incarnation = {
            let t = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or_default();
            (t.as_nanos() as u64) ^ (u64::from(std::process::id()) << 32)
        };
        // The kernel's host name (this UTS namespace's: a container's, a cluster node's), not
        // /etc/hostname, which a namespace without its own mounts shares with the host.
        let host = ["/proc/sys/kernel/hostname", "/etc/hostname"]
            .iter()
            .find_map(|f| std::fs::read_to_string(f).ok())
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty())
            .unwrap_or_else(|| "unknown".into());
        let weights = Arc::new(Mutex::new(None));
        let link = GrpcLink {
            rt: Some(rt),
            endpoint,
            bearer,
            actor_id,
            incarnation,
            host,
            pending: VecDeque::new(),
            window: 8,
            stream: None,
            weights,
            seen_version: 0,
            shutdown,
            waited: Duration::ZERO,
            refused: 0,
            acknowledged: 0,
            reconnects: 0,
            reported_outage: false,
        };
        link.spawn_weights_task();
        Ok(link)
    }

    /// The learner's latest weights said the run is over: nothing more will be taken.
    fn learner_finished(&self) -> bool {
        let slot = self.weights.lock().unwrap_or_else(|p| p.into_inner());
        slot.as_ref()
            .is_some_and(|(_, rec)| transport::wire::WeightsRecord::peek_stop(rec))
    }

    fn rt(&self) -> &tokio::runtime::Runtime {
        self.rt.as_ref().expect("the runtime lives until drop")
    }

    fn spawn_weights_task(&self) {
        let (endpoint, bearer, slot, shutdown, actor_id) = (
            self.endpoint.clone(),
            self.bearer.clone(),
            self.weights.clone(),
            self.shutdown.clone(),
            self.actor_id,
        );
        self.rt().spawn(async move {
            let mut reported = false;
            while !shutdown.load(Ordering::Relaxed) {
                let outcome = match endpoint.connect().await {
                    Ok(ch) => {
                        let mut client = TransportClient::with_interceptor(ch, bearer.clone());
                        match client
                            .subscribe_weights(pb::SubscribeWeightsRequest { actor_id })
                            .await
                        {
                            Ok(resp) => {
                                reported = false;
                                let mut stream = resp.into_inner();
                                while let Ok(Some(w)) = stream.message().await {
                                    *slot.lock().unwrap_or_else(|p| p.into_inner()) =
                                        Some((w.version, w.record));
                                }
                                Ok(())
                            }
                            Err(e) => Err(e.to_string()),
                        }
                    }
                    Err(e) => Err(format!("{e}: {:?}", std::error::Error::source(&e))),
                };
                if let Err(e) = outcome {
                    if !reported {
                        eprintln!("actor: weights stream unavailable ({e}); retrying");
                        reported = true;
                    }
                }
                tokio::time::sleep(Duration::from_millis(300)).await;
            }
        });
    }

    fn connect(&mut self) -> Result<(), TransportError> {
        let ch = self.rt().block_on(self.endpoint.connect()).map_err(|e| {
            let cause = std::error::Error::source(&e).map_or(String::new(), |c| format!(" ({c})"));
            terr("connect")(&format!("{}: {e}{cause}", self.endpoint.uri()))
        })?;
        let mut client: Client = TransportClient::with_interceptor(ch, self.bearer.clone());
        let (tx, rx) = mpsc::channel(self.window + 1);
        let acks = self
            .rt()
            .block_on(client.stream_episodes(tokio_stream::wrappers::ReceiverStream::new(rx)))
            .map_err(|e| match e.code() {
                tonic::Code::Unauthenticated | tonic::Code::PermissionDenied => {
                    TransportError::Refused(e.message().to_string())
                }
                _ => terr("stream")(&e),
            })?
            .into_inner();
        // Everything not acknowledged goes again; the learner drops what it already stored.
        for (seq, rec) in &self.pending {
            let msg = self.message(*seq, rec.clone());
            self.rt()
                .block_on(tx.send(msg))
                .map_err(|e| terr("send")(&e))?;
        }
        self.stream = Some(Stream { tx, acks });
        Ok(())
    }

    fn message(&self, sequence: u64, record: Vec<u8>) -> pb::EpisodeMessage {
        pb::EpisodeMessage {
            actor_id: self.actor_id,
            incarnation: self.incarnation,
            sequence,
            host: self.host.clone(),
            record,
        }
    }

    /// Waits up to `limit` for one acknowledgement and applies it.
    fn take_ack(&mut self, limit: Duration) -> Result<(), TransportError> {
        let rt = self.rt.as_ref().expect("the runtime lives until drop");
        let Some(stream) = self.stream.as_mut() else {
            return Ok(());
        };
        match rt.block_on(async { tokio::time::timeout(limit, stream.acks.message()).await }) {
            Err(_) => Ok(()),
            Ok(Ok(Some(ack))) => {
                if ack.accepted || ack.reason.is_empty() {
                    self.acknowledged += 1;
                } else {
                    self.refused += 1;
                    eprintln!(
                        "actor: the learner refused episode {}: {}",
                        ack.sequence, ack.reason
                    );
                }
                self.pending.retain(|(s, _)| *s != ack.sequence);
                Ok(())
            }
            Ok(Ok(None)) | Ok(Err(_)) => {
                self.stream = None;
                Err(terr("stream")(&"closed by the learner"))
            }
        }
    }
}

impl Drop for GrpcLink {
    fn drop(&mut self) {
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

impl ActorLink for GrpcLink {
    fn send_episode(&mut self, sequence: u64, record: &[u8]) -> Result<(), TransportError> {
        let started = Instant::now();
        self.pending.push_back((sequence, record.to_vec()));
        let mut sent = false;
        loop {
            if self.shutdown.load(Ordering::Relaxed) || self.learner_finished() {
                return Err(TransportError::Shutdown);
            }
            if self.stream.is_none() {
                self.reconnects += 1;
                if let Err(e) = self.connect() {
                    if matches!(e, TransportError::Refused(_)) {
                        return Err(e);
                    }
                    // Say why once per outage, not on every retry.
                    if !self.reported_outage {
                        eprintln!("actor: cannot reach the learner ({e}); retrying");
                        self.reported_outage = true;
                    }
                    std::thread::sleep(Duration::from_millis(300));
                    continue;
                }
                self.reported_outage = false;
                sent = true; // connect() resent everything pending, this record included
            }
            if !sent {
                let msg = self.message(sequence, record.to_vec());
                let tx = self
                    .stream
                    .as_ref()
                    .map(|s| s.tx.clone())
                    .expect("connected above");
                if self.rt().block_on(tx.send(msg)).is_err() {
                    self.stream = None;
                    continue;
                }
                sent = true;
            }
            // Within the window: done for now. Beyond it: wait for the learner (backpressure).
            let _ = self.take_ack(Duration::from_millis(0));
            if self.pending.len() <= self.window {
                self.waited += started.elapsed();
                return Ok(());
            }
            if self.take_ack(Duration::from_millis(500)).is_err() {
                std::thread::sleep(Duration::from_millis(200));
            }
        }
    }

    fn poll_weights(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        let slot = self.weights.lock().unwrap_or_else(|p| p.into_inner());
        match slot.as_ref() {
            Some((v, rec)) if *v != self.seen_version => {
                self.seen_version = *v;
                f(rec);
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    fn throttled_ms(&self) -> u64 {
        self.waited.as_millis() as u64
    }

    fn kind(&self) -> transport::TransportKind {
        transport::TransportKind::Grpc
    }

    fn describe(&self) -> String {
        format!(
            "{} connection attempts, {} episodes acknowledged, {} refused by the learner, \
             {} unacknowledged at exit",
            self.reconnects,
            self.acknowledged,
            self.refused,
            self.pending.len()
        )
    }
}
