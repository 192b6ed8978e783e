//! Synthetic gRPC actors for `fetchrl bench ingest`: many actors in one process, each a stream of
//! a recorded episode record sent as fast as the learner acknowledges it (the real actor's window
//! of 8 unacknowledged episodes), so the learner's ingest ceiling can be measured without
//! stepping a simulator per actor.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;
use tonic::transport::Endpoint;

use crate::pb;
use crate::pb::transport_client::TransportClient;

/// Unacknowledged episodes an actor keeps in flight (as `GrpcLink`).
const WINDOW: usize = 8;

/// Encodes the episode record an actor sends as its `sequence`-th.
pub type Record = Arc<dyn Fn(u32, u64) -> Vec<u8> + Send + Sync>;

/// What each synthetic actor got acknowledged; shared with the caller while it runs.
pub struct Flood {
    rt: tokio::runtime::Runtime,
    stop: Arc<AtomicBool>,
    pub acked: Vec<Arc<AtomicU64>>,
    pub errors: Arc<AtomicU64>,
}

impl Flood {
    /// Starts `actors` synthetic actors against `url`, ids from `first_id`, on `threads` threads;
    /// `record(actor, sequence)` encodes each episode they send.
    pub fn start(
        url: &str,
        actors: usize,
        first_id: u32,
        record: Record,
        threads: usize,
    ) -> Result<Flood, String> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(threads.max(1))
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?;
        let endpoint = Endpoint::from_shared(url.to_string()).map_err(|e| e.to_string())?;
        let stop = Arc::new(AtomicBool::new(false));
        let errors = Arc::new(AtomicU64::new(0));
        let acked: Vec<Arc<AtomicU64>> = (0..actors).map(|_| Arc::new(AtomicU64::new(0))).collect();
        for (i, counter) in acked.iter().enumerate() {
            let (endpoint, record, stop, counter, errors) = (
                endpoint.clone(),
                record.clone(),
                stop.clone(),
                counter.clone(),
                errors.clone(),
            );
            let id = first_id + i as u32;
            rt.spawn(async move {
                while !stop.load(Ordering::Relaxed) {
                    if actor(&endpoint, id, &record, &stop, &counter)
                        .await
                        .is_err()
                    {
                        errors.fetch_add(1, Ordering::Relaxed);
                        tokio::time::sleep(Duration::from_millis(200)).await;
                    }
                }
            });
        }
        Ok(Flood {
            rt,
            stop,
            acked,
            errors,
        })
    }

    /// Episodes acknowledged so far, over all actors.
    pub fn total(&self) -> u64 {
        self.acked.iter().map(|a| a.load(Ordering::Relaxed)).sum()
    }

    pub fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rt.shutdown_timeout(Duration::from_secs(2));
    }
}

/// One actor's stream: send while fewer than WINDOW are unacknowledged, count acks.
async fn actor(
    endpoint: &Endpoint,
    id: u32,
    record: &Record,
    stop: &AtomicBool,
    acked: &AtomicU64,
) -> Result<(), String> {
    let ch = endpoint.connect().await.map_err(|e| e.to_string())?;
    let mut client = TransportClient::new(ch);
    let (tx, rx) = mpsc::channel(WINDOW + 1);
    // A new incarnation per connection: its sequence starts again at 0.
    static CONNECTIONS: AtomicU64 = AtomicU64::new(1);
    let incarnation = u64::from(id) << 32 | CONNECTIONS.fetch_add(1, Ordering::Relaxed);
    let mut acks = client
        .stream_episodes(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .map_err(|e| e.to_string())?
        .into_inner();
    let (mut sent, mut done) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        while sent - done < WINDOW as u64 {
            let msg = pb::EpisodeMessage {
                actor_id: id,
                incarnation,
                sequence: sent,
                host: "bench".into(),
                record: record(id, sent),
            };
            tx.send(msg).await.map_err(|e| e.to_string())?;
            sent += 1;
        }
        match tokio::time::timeout(Duration::from_millis(500), acks.message()).await {
            Err(_) => continue,
            Ok(Ok(Some(_))) => {
                done += 1;
                acked.fetch_add(1, Ordering::Relaxed);
            }
            Ok(Ok(None)) => return Err("stream closed".into()),
            Ok(Err(e)) => return Err(e.to_string()),
        }
    }
    Ok(())
}
