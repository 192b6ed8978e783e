//! The iceoryx2 transport for one host: episodes actor → learner, weights learner → actors and
//! evaluator (last value), evaluations evaluator → learner, status learner → anyone.
//!
//! iceoryx2's defaults silently overwrite samples when a subscriber is slow (safe overflow), keep
//! no history and allow two publishers. Every service here sets those explicitly: episodes and
//! evaluations never overwrite — a full learner queue makes the actor wait (counted as throttled)
//! instead of losing the episode — while weights and status overwrite on purpose, since only the
//! latest value matters, and keep a history of one so a late subscriber gets it at once.

use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;

/// The publish-subscribe service of raw byte records.
type PubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>;

/// What a transport call can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    #[error("iceoryx2 {what}: {message}")]
    Ipc { what: &'static str, message: String },
    /// The same failures on a gRPC link (actors on other hosts).
    #[error("gRPC {what}: {message}")]
    Grpc { what: &'static str, message: String },
    #[error("shutting down")]
    Shutdown,
    /// The learner refused this actor's token (missing, wrong, or without the actor's role):
    /// retrying cannot help.
    #[error("the learner refused this actor: {0}")]
    Refused(String),
    #[error("record of {len} bytes exceeds the service's {max}-byte slots")]
    TooLarge { len: usize, max: usize },
}

fn ipc<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> TransportError {
    move |e| TransportError::Ipc {
        what,
        message: format!("{e:?}"),
    }
}

/// Samples a last-value subscriber may hold at once: the newest so far and the next one.
const LATEST_BORROWS: usize = 2;

/// Epoch-end weight records a subscriber keeps queued.
const EPOCH_QUEUE: usize = 8;

/// Sizes shared by every process of a run (they must agree for services to open).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IpcConfig {
    /// Namespaces every service, so runs on one host never mix.
    pub run_id: u64,
    /// Most actor processes (episode publishers, weight subscribers) the services admit.
    pub max_actors: usize,
    /// Episodes the learner's queue holds before actors wait.
    pub episode_queue: usize,
    /// Largest encoded episode and weights record.
    pub episode_bytes: usize,
    pub weights_bytes: usize,
}

/// iceoryx2 writes each file of a node (its details, its service and port tags) owner read-write,
/// and makes it read-only once complete; its listings skip files still read-write as being written.
const WRITING_MODE: u32 = 0o600;
const COMPLETE_MODE: u32 = 0o400;

fn node_dir_of(config: &Config, node_id: u128) -> PathBuf {
    let root = config.global.node_dir();
    PathBuf::from(root.as_str()).join(node_id.to_string())
}

/// The environment variable that sets the prefix of every iceoryx2 file this process makes
/// (default iceoryx2's `iox2_`): runs, tests or other iceoryx2 programs on one host that use
/// different prefixes never see, clean up or count each other's nodes and shared memory.
pub const PREFIX_ENV: &str = "FETCHRL_IPC_PREFIX";

/// iceoryx2's global configuration with the prefix of [`PREFIX_ENV`] where it is set.
fn iceoryx2_config() -> Result<&'static Config, TransportError> {
    static CONFIG: OnceLock<Result<Config, String>> = OnceLock::new();
    let made = CONFIG.get_or_init(|| {
        let mut config = Config::global_config().clone();
        match std::env::var(PREFIX_ENV) {
            Ok(prefix) if !prefix.is_empty() => {
                config.global.prefix = SemanticString::new(prefix.as_bytes()).map_err(|e| {
                    format!("{PREFIX_ENV}={prefix:?} is not a valid file-name prefix: {e:?}")
                })?;
            }
            _ => {}
        }
        Ok(config)
    });
    made.as_ref().map_err(|message| TransportError::Ipc {
        what: "config",
        message: message.clone(),
    })
}

/// A process killed between creating a node file and completing it (during its `fsync`) leaves
/// a file iceoryx2's dead-node cleanup never lists, so that node's directory is never empty and
/// the node is never removed (seen in the chaos soak: an evaluator killed a second after it
/// started). Nobody else finishes a dead node's file: complete it (tags are empty files; a
/// partial details file is discarded by the cleanup), so the cleanup that follows sees it.
fn finish_half_written_files_of_dead_nodes(config: &Config) {
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view.id().value());
        }
        CallbackProgression::Continue
    });
    for node_id in dead {
        let Ok(entries) = std::fs::read_dir(node_dir_of(config, node_id)) else {
            continue;
        };
        for entry in entries.flatten() {
            let Ok(meta) = entry.metadata() else { continue };
            if meta.is_file() && meta.permissions().mode() & 0o777 == WRITING_MODE {
                let complete = std::fs::Permissions::from_mode(COMPLETE_MODE);
                let _ = std::fs::set_permissions(entry.path(), complete);
            }
        }
    }
}

/// The services of one run, through one iceoryx2 node of this process.
pub struct Ipc {
    node: Node<ipc::Service>,
    cfg: IpcConfig,
}

/// Silences iceoryx2's own logging below errors: backpressure retries are expected here.
pub fn quiet_logging() {
    set_log_level(LogLevel::Error);
}

impl Ipc {
    /// Creates this process's node and removes what crashed participants left behind (dead nodes
    /// and their shared memory), so a restart after SIGKILL opens cleanly.
    pub fn open(name: &str, cfg: IpcConfig) -> Result<Self, TransportError> {
        quiet_logging();
        let node_name = NodeName::new(name).map_err(ipc("node name"))?;
        let config = iceoryx2_config()?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc("node"))?;
        finish_half_written_files_of_dead_nodes(config);
        let _ = node.try_cleanup_dead_nodes();
        Ok(Ipc { node, cfg })
    }

    /// The directory of this process's node (its details and service and port tags).
    pub fn node_dir(&self) -> PathBuf {
        node_dir_of(self.node.config(), self.node.id().value())
    }

    pub fn config(&self) -> &IpcConfig {
        &self.cfg
    }

    fn name(&self, what: &str) -> Result<ServiceName, TransportError> {
        ServiceName::new(&format!("fetchrl/{:016x}/{what}", self.cfg.run_id))
            .map_err(ipc("service name"))
    }

    fn episodes_service(&self) -> Result<PubSub, TransportError> {
        let c = &self.cfg;
        self.node
            .service_builder(&self.name("episodes")?)
            .publish_subscribe::<[u8]>()
            .max_publishers(c.max_actors + 4)
            .max_subscribers(2)
            .history_size(0)
            .subscriber_max_buffer_size(c.episode_queue)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(false)
            .max_nodes(c.max_actors + 8)
            .open_or_create()
            .map_err(ipc("episodes service"))
    }

    fn latest_service(
        &self,
        what: &str,
        subscribers: usize,
        buffer: usize,
    ) -> Result<PubSub, TransportError> {
        self.node
            .service_builder(&self.name(what)?)
            .publish_subscribe::<[u8]>()
            .max_publishers(2)
            .max_subscribers(subscribers)
            .history_size(1)
            .subscriber_max_buffer_size(buffer)
            // `Receiver::receive_latest` holds the newest record while it takes the next one.
            .subscriber_max_borrowed_samples(LATEST_BORROWS)
            .enable_safe_overflow(true)
            .max_nodes(self.cfg.max_actors + 8)
            .open_or_create()
            .map_err(ipc("service"))
    }

    fn evals_service(&self) -> Result<PubSub, TransportError> {
        self.node
            .service_builder(&self.name("evaluations")?)
            .publish_subscribe::<[u8]>()
            .max_publishers(2)
            .max_subscribers(4)
            .history_size(0)
            .subscriber_max_buffer_size(16)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(false)
            .max_nodes(self.cfg.max_actors + 8)
            .open_or_create()
            .map_err(ipc("evaluations service"))
    }

    /// Actor side of the episode stream.
    pub fn episode_sender(&self, shutdown: Arc<AtomicBool>) -> Result<Sender, TransportError> {
        Sender::new(&self.episodes_service()?, self.cfg.episode_bytes, shutdown)
    }
    /// Learner side of the episode stream.
    pub fn episode_receiver(&self) -> Result<Receiver, TransportError> {
        Receiver::new(&self.episodes_service()?)
    }
    pub fn weights_publisher(&self) -> Result<Latest, TransportError> {
        Latest::publisher(
            &self.latest_service("weights", self.cfg.max_actors + 4, 1)?,
            self.cfg.weights_bytes,
        )
    }
    pub fn weights_subscriber(&self) -> Result<Receiver, TransportError> {
        Receiver::new(&self.latest_service("weights", self.cfg.max_actors + 4, 1)?)
    }
    /// Epoch-end weights for the evaluator: the last 8 are kept, so a busy evaluator misses none
    /// of them while per-cycle weights keep flowing on the other service.
    pub fn epoch_weights_publisher(&self) -> Result<Latest, TransportError> {
        Latest::publisher(
            &self.latest_service("epoch-weights", 4, EPOCH_QUEUE)?,
            self.cfg.weights_bytes,
        )
    }
    pub fn epoch_weights_subscriber(&self) -> Result<Receiver, TransportError> {
        Receiver::new(&self.latest_service("epoch-weights", 4, EPOCH_QUEUE)?)
    }
    pub fn eval_sender(&self, shutdown: Arc<AtomicBool>) -> Result<Sender, TransportError> {
        Sender::new(&self.evals_service()?, 256, shutdown)
    }
    pub fn eval_receiver(&self) -> Result<Receiver, TransportError> {
        Receiver::new(&self.evals_service()?)
    }
    pub fn status_publisher(&self) -> Result<Latest, TransportError> {
        Latest::publisher(&self.latest_service("status", 8, 1)?, 256)
    }
    pub fn status_subscriber(&self) -> Result<Receiver, TransportError> {
        Receiver::new(&self.latest_service("status", 8, 1)?)
    }
}

/// A publisher that never drops: when the receiver's queue is full it waits (1 ms naps, counted
/// as `throttled`), and when no receiver is connected it keeps the record and retries.
pub struct Sender {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    max: usize,
    shutdown: Arc<AtomicBool>,
    throttled: Arc<AtomicU64>,
}

impl Sender {
    fn new(
        service: &PubSub,
        max: usize,
        shutdown: Arc<AtomicBool>,
    ) -> Result<Self, TransportError> {
        let throttled = Arc::new(AtomicU64::new(0));
        let (flag, count) = (shutdown.clone(), throttled.clone());
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(max)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |_info: &iceoryx2::port::BackpressureInfo| {
                if flag.load(Ordering::Relaxed) {
                    return BackpressureAction::DiscardDataAndFail;
                }
                count.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(1));
                BackpressureAction::Retry
            })
            .create()
            .map_err(ipc("publisher"))?;
        Ok(Sender {
            publisher,
            max,
            shutdown,
            throttled,
        })
    }

    /// Milliseconds spent waiting on a full receiver queue.
    pub fn throttled_ms(&self) -> u64 {
        self.throttled.load(Ordering::Relaxed)
    }

    /// Delivers `bytes` to at least one receiver, waiting as long as it takes; fails only on
    /// shutdown or an iceoryx2 error.
    pub fn send(&self, bytes: &[u8]) -> Result<(), TransportError> {
        // No receiver yet (learner starting or restarting): keep the record, retry.
        while !self.try_send(bytes)? {
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }

    /// One delivery attempt: waits on a full receiver queue as `send` does, but returns false at
    /// once when no receiver is connected, so the caller can look elsewhere (has the run ended?)
    /// before it retries.
    pub fn try_send(&self, bytes: &[u8]) -> Result<bool, TransportError> {
        if bytes.len() > self.max {
            return Err(TransportError::TooLarge {
                len: bytes.len(),
                max: self.max,
            });
        }
        if self.shutdown.load(Ordering::Relaxed) {
            return Err(TransportError::Shutdown);
        }
        let sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(ipc("loan"))?;
        let sample = sample.write_from_slice(bytes);
        match sample.send() {
            Ok(n) => Ok(n > 0),
            Err(_) if self.shutdown.load(Ordering::Relaxed) => Err(TransportError::Shutdown),
            Err(e) => Err(TransportError::Ipc {
                what: "send",
                message: format!("{e:?}"),
            }),
        }
    }
}

/// A subscriber handing out borrowed byte slices.
pub struct Receiver {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ()>,
}

impl Receiver {
    fn new(service: &PubSub) -> Result<Self, TransportError> {
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(ipc("subscriber"))?;
        Ok(Receiver { subscriber })
    }

    /// Calls `f` with the next record, if any; returns whether there was one.
    pub fn receive(&self, f: impl FnOnce(&[u8])) -> Result<bool, TransportError> {
        match self.subscriber.receive().map_err(ipc("receive"))? {
            Some(sample) => {
                f(sample.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Calls `f` with only the newest pending record (older ones are skipped). It holds at most
    /// two samples at once — the newest so far while it takes the next — so it works only on
    /// services that allow `LATEST_BORROWS` (the last-value ones); with a limit of one, a record
    /// arriving between the two receives was an `ExceedsMaxBorrows` error (issue 11).
    pub fn receive_latest(&self, f: impl FnOnce(&[u8])) -> Result<bool, TransportError> {
        let mut last = None;
        while let Some(sample) = self.subscriber.receive().map_err(ipc("receive"))? {
            // Assigning drops the older sample only after the newer is taken: two borrowed.
            last = Some(sample);
        }
        match last {
            Some(sample) => {
                f(sample.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }
}

/// Episodes from many publishers, taken in turn. iceoryx2 hands a subscriber's samples out
/// publisher by publisher, so a learner reading one at a time would serve the first actor's queue
/// whenever it is non-empty and starve the rest. The inbox instead takes everything queued (at
/// most `episode_queue` per actor) in one sweep and hands it out before the next sweep, so every
/// actor's queue is emptied once per sweep. Buffers are reused: nothing is allocated per episode
/// once each slot has held a record.
pub struct Inbox {
    rx: Receiver,
    slots: Vec<Vec<u8>>,
    filled: usize,
    next: usize,
}

impl Inbox {
    pub fn new(rx: Receiver) -> Self {
        Inbox {
            rx,
            slots: Vec::new(),
            filled: 0,
            next: 0,
        }
    }

    /// Calls `f` with the next episode record, sweeping the queues when the last sweep is used
    /// up; returns whether there was one.
    pub fn receive(&mut self, f: impl FnOnce(&[u8])) -> Result<bool, TransportError> {
        if self.next == self.filled {
            self.next = 0;
            self.filled = 0;
            loop {
                if self.filled == self.slots.len() {
                    self.slots.push(Vec::new());
                }
                let slot = &mut self.slots[self.filled];
                let got = self.rx.receive(|b| {
                    slot.clear();
                    slot.extend_from_slice(b);
                })?;
                if !got {
                    break;
                }
                self.filled += 1;
            }
        }
        if self.next == self.filled {
            return Ok(false);
        }
        f(&self.slots[self.next]);
        self.next += 1;
        Ok(true)
    }

    /// Records taken from the queues but not yet handed out.
    pub fn staged(&self) -> usize {
        self.filled - self.next
    }
}

/// A last-value publisher (weights, status): overwrites, never waits.
pub struct Latest {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    max: usize,
}

impl Latest {
    fn publisher(service: &PubSub, max: usize) -> Result<Self, TransportError> {
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(max)
            .max_loaned_samples(1)
            .create()
            .map_err(ipc("publisher"))?;
        Ok(Latest { publisher, max })
    }

    /// Connects subscribers that arrived since the last call and hands them the latest value
    /// (iceoryx2 delivers history only when the publisher looks): call it often.
    pub fn update_connections(&self) -> Result<(), TransportError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(ipc("update connections"))
    }

    pub fn publish(&self, bytes: &[u8]) -> Result<(), TransportError> {
        if bytes.len() > self.max {
            return Err(TransportError::TooLarge {
                len: bytes.len(),
                max: self.max,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(ipc("loan"))?;
        sample.write_from_slice(bytes).send().map_err(ipc("send"))?;
        Ok(())
    }
}
