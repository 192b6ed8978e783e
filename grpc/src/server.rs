//! The learner's gRPC server: `Training` (status, watch, checkpoint, stop), gRPC health and server
//! reflection, behind a token check that gives each token its roles (actor, status, control). It runs on its own tokio runtime thread; the learner's
//! synchronous loop publishes snapshots into it and polls the control commands it queues.

use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use tokio::sync::oneshot;
use tokio_stream::Stream;
use tonic::{Request, Response, Status as RpcStatus};

use crate::pb;
use crate::pb::training_server::{Training, TrainingServer};

/// Largest request the server decodes: every request here is tiny, so anything bigger is refused
/// before it is allocated.
pub const MAX_REQUEST_BYTES: usize = 64 * 1024;

/// What the learner is asked to do.
#[derive(Debug)]
pub enum Control {
    /// Save a checkpoint now and reply with where (or why not).
    Save(oneshot::Sender<Result<pb::SaveCheckpointReply, String>>),
    /// Stop gracefully.
    Stop,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServerError {
    #[error(
        "refusing to serve gRPC on {0} without a token: any non-loopback address requires one \
         (FETCHRL_TOKEN or --token-file)"
    )]
    PublicWithoutToken(SocketAddr),
    #[error(
        "cannot bind gRPC on {addr}: {source} (choose another with --set grpc.bind=HOST:PORT)"
    )]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("cannot start the gRPC runtime: {0}")]
    Runtime(std::io::Error),
    #[error("TLS: {0}")]
    Tls(String),
}

/// The tokens the server accepts. A call presents one (`authorization: Bearer <token>`) and may
/// do what its token's roles allow: the shared token is the actors' (episodes, weights, the
/// run's config) and holds every role that has no token of its own; the status token reads the
/// status; the control token checkpoints and stops the run, and reads the status. No token at
/// all: every call may do everything (loopback only).
#[derive(Debug, Clone, Default)]
pub struct Tokens {
    pub shared: Option<String>,
    pub status: Option<String>,
    pub control: Option<String>,
}

impl Tokens {
    /// Only the shared token, as compose and Swarm give one secret.
    pub fn shared(token: Option<String>) -> Self {
        Tokens {
            shared: token,
            ..Default::default()
        }
    }

    fn none(&self) -> bool {
        self.shared.is_none() && self.status.is_none() && self.control.is_none()
    }

    /// The roles `got` holds, or None for a token that is none of them.
    fn roles(&self, got: Option<&str>) -> Option<Roles> {
        if self.none() {
            return Some(Roles::ALL);
        }
        let is = |t: &Option<String>| matches!((t, got), (Some(want), Some(got)) if constant_time_eq(got.as_bytes(), want.as_bytes()));
        if is(&self.control) {
            return Some(Roles {
                actor: false,
                status: true,
                control: true,
            });
        }
        if is(&self.status) {
            return Some(Roles {
                actor: false,
                status: true,
                control: false,
            });
        }
        is(&self.shared).then_some(Roles {
            actor: true,
            status: self.status.is_none(),
            control: self.control.is_none(),
        })
    }
}

/// What a call may do, set on the request by the token check and asked by each method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Roles {
    actor: bool,
    status: bool,
    control: bool,
}

impl Roles {
    const ALL: Roles = Roles {
        actor: true,
        status: true,
        control: true,
    };
}

/// A power a method needs.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Role {
    Actor,
    Status,
    Control,
}

/// Refuses, with PERMISSION_DENIED and counted, a call whose token lacks `role`.
#[derive(Clone)]
pub(crate) struct Guard {
    denied: Arc<AtomicU64>,
}

impl Guard {
    pub(crate) fn require<T>(&self, req: &Request<T>, role: Role) -> Result<(), RpcStatus> {
        let roles = req.extensions().get::<Roles>().copied().unwrap_or(Roles {
            actor: false,
            status: false,
            control: false,
        });
        let ok = match role {
            Role::Actor => roles.actor,
            Role::Status => roles.status,
            Role::Control => roles.control,
        };
        if ok {
            return Ok(());
        }
        self.denied.fetch_add(1, Ordering::Relaxed);
        Err(RpcStatus::permission_denied(format!(
            "this token may not {}",
            match role {
                Role::Actor => "act (send episodes, take weights or the run's config)",
                Role::Status => "read the status",
                Role::Control => "checkpoint or stop the run",
            }
        )))
    }
}

/// A server certificate and key (PEM), to serve TLS instead of plaintext.
#[derive(Debug, Clone)]
pub struct TlsFiles {
    pub cert: std::path::PathBuf,
    pub key: std::path::PathBuf,
}

/// Sizing of the remote-actor transport.
#[derive(Debug, Clone, Copy)]
pub struct RemoteOptions {
    /// Remote episodes queued for the learner before streams stop being read.
    pub queue: usize,
    /// Largest episode record (bytes) accepted.
    pub max_record: usize,
}

struct Shared {
    status: Mutex<pb::Status>,
    run_config: Mutex<Option<pb::RunConfig>>,
    control: Mutex<mpsc::Sender<Control>>,
    unauthenticated: AtomicU64,
    permission_denied: Arc<AtomicU64>,
}

/// A running server; dropping it shuts it down.
pub struct StatusServer {
    shared: Arc<Shared>,
    addr: SocketAddr,
    remote: Option<tokio::sync::mpsc::Receiver<crate::remote::RemoteEpisode>>,
    weights: tokio::sync::watch::Sender<Option<Arc<pb::WeightsMessage>>>,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl StatusServer {
    /// Binds `bind` and serves until dropped. Returns the server and the control commands.
    pub fn start(
        bind: SocketAddr,
        tokens: Tokens,
        remote: RemoteOptions,
        tls: Option<TlsFiles>,
    ) -> Result<(StatusServer, mpsc::Receiver<Control>), ServerError> {
        let tls = match tls {
            Some(t) => {
                let read = |p: &std::path::Path| {
                    std::fs::read(p).map_err(|e| ServerError::Tls(format!("{}: {e}", p.display())))
                };
                let identity = tonic::transport::Identity::from_pem(read(&t.cert)?, read(&t.key)?);
                Some(tonic::transport::ServerTlsConfig::new().identity(identity))
            }
            None => None,
        };
        if !bind.ip().is_loopback() && tokens.none() {
            return Err(ServerError::PublicWithoutToken(bind));
        }
        let (ctl_tx, ctl_rx) = mpsc::channel();
        let shared = Arc::new(Shared {
            // Until the learner fills it: a caller on a known port gets the protocol and
            // "starting", not an all-default record that reads as another protocol.
            status: Mutex::new(pb::Status {
                protocol_version: pb::ProtocolVersion::ProtocolVersion1 as i32,
                state: pb::RunState::Starting as i32,
                ..Default::default()
            }),
            run_config: Mutex::new(None),
            control: Mutex::new(ctl_tx),
            unauthenticated: AtomicU64::new(0),
            permission_denied: Arc::new(AtomicU64::new(0)),
        });
        let guard = Guard {
            denied: shared.permission_denied.clone(),
        };
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("grpc")
            .enable_all()
            .build()
            .map_err(ServerError::Runtime)?;
        let listener = rt
            .block_on(tokio::net::TcpListener::bind(bind))
            .map_err(|source| ServerError::Bind { addr: bind, source })?;
        let addr = listener
            .local_addr()
            .map_err(|source| ServerError::Bind { addr: bind, source })?;
        let (stop_tx, stop_rx) = oneshot::channel::<()>();
        let svc = TrainingService {
            shared: shared.clone(),
            guard: guard.clone(),
        };
        let (episodes_tx, episodes_rx) = tokio::sync::mpsc::channel(remote.queue.max(1));
        let (weights_tx, weights_rx) = tokio::sync::watch::channel(None);
        let transport = crate::remote::TransportService {
            episodes: episodes_tx,
            weights: weights_rx,
            max_record: remote.max_record,
            guard,
        };
        let check = TokenCheck {
            tokens: Arc::new(tokens),
            shared: shared.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("grpc-server".into())
            .spawn(move || {
                rt.block_on(async move {
                    let (reporter, health) = tonic_health::server::health_reporter();
                    reporter
                        .set_serving::<TrainingServer<TrainingService>>()
                        .await;
                    let reflection = tonic_reflection::server::Builder::configure()
                        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
                        .build_v1()
                        .expect("the embedded descriptor set is valid");
                    let training =
                        TrainingServer::new(svc).max_decoding_message_size(MAX_REQUEST_BYTES);
                    let transport = crate::pb::transport_server::TransportServer::new(transport)
                        .max_decoding_message_size(remote.max_record + 1024);
                    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
                    let mut builder = tonic::transport::Server::builder();
                    if let Some(tls) = tls {
                        builder = match builder.tls_config(tls) {
                            Ok(b) => b,
                            Err(e) => {
                                eprintln!("grpc: TLS configuration refused: {e}");
                                return;
                            }
                        };
                    }
                    let _ = builder
                        .add_service(tonic::service::interceptor::InterceptedService::new(
                            training,
                            check.clone(),
                        ))
                        .add_service(tonic::service::interceptor::InterceptedService::new(
                            transport,
                            check.clone(),
                        ))
                        // Health answers without the token: orchestrators' probes
                        // (Kubernetes' grpc probe, compose health checks) send none, and it
                        // tells nothing beyond "serving".
                        .add_service(health)
                        .add_service(tonic::service::interceptor::InterceptedService::new(
                            reflection, check,
                        ))
                        .serve_with_incoming_shutdown(incoming, async {
                            let _ = stop_rx.await;
                        })
                        .await;
                });
            })
            .map_err(ServerError::Runtime)?;
        Ok((
            StatusServer {
                shared,
                addr,
                remote: Some(episodes_rx),
                weights: weights_tx,
                stop: Some(stop_tx),
                thread: Some(thread),
            },
            ctl_rx,
        ))
    }

    /// The bound address (the real port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Replaces parts of the published status.
    pub fn update(&self, f: impl FnOnce(&mut pb::Status)) {
        let mut s = self.shared.status.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut s);
        s.unauthenticated = self.shared.unauthenticated.load(Ordering::Relaxed);
        s.permission_denied = self.shared.permission_denied.load(Ordering::Relaxed);
    }

    /// What `GetRunConfig` answers: the run's resolved config and id.
    pub fn set_run_config(&self, config_toml: String, run_id: u64) {
        *self
            .shared
            .run_config
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = Some(pb::RunConfig {
            config_toml,
            run_id,
        });
    }

    /// The queue of remote actors' episodes (taken once, by the learner loop).
    pub fn take_remote(
        &mut self,
    ) -> Option<tokio::sync::mpsc::Receiver<crate::remote::RemoteEpisode>> {
        self.remote.take()
    }

    /// Makes `record` (encoded weights) the current version for remote subscribers.
    pub fn publish_weights(&self, version: u64, record: &[u8]) {
        let _ = self.weights.send(Some(Arc::new(pb::WeightsMessage {
            version,
            record: record.to_vec(),
        })));
    }

    /// Calls refused for a missing or wrong token.
    pub fn unauthenticated(&self) -> u64 {
        self.shared.unauthenticated.load(Ordering::Relaxed)
    }

    /// Calls refused because their token lacks the role the call needs.
    pub fn permission_denied(&self) -> u64 {
        self.shared.permission_denied.load(Ordering::Relaxed)
    }
}

impl Drop for StatusServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        // Graceful shutdown waits for open connections; a client that keeps one open must not
        // keep the learner from exiting, so wait two seconds at most.
        if let Some(t) = self.thread.take() {
            let deadline = std::time::Instant::now() + Duration::from_secs(2);
            while !t.is_finished() && std::time::Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            if t.is_finished() {
                let _ = t.join();
            }
        }
    }
}

/// `authorization: Bearer <token>` on every call when a token is set: an unknown or missing one
/// is refused (UNAUTHENTICATED, counted); a known one's roles go with the request.
#[derive(Clone)]
struct TokenCheck {
    tokens: Arc<Tokens>,
    shared: Arc<Shared>,
}

impl tonic::service::Interceptor for TokenCheck {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, RpcStatus> {
        let got = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        match self.tokens.roles(got) {
            Some(roles) => {
                req.extensions_mut().insert(roles);
                Ok(req)
            }
            None => {
                self.shared.unauthenticated.fetch_add(1, Ordering::Relaxed);
                Err(RpcStatus::unauthenticated("missing or wrong token"))
            }
        }
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

struct TrainingService {
    shared: Arc<Shared>,
    guard: Guard,
}

impl TrainingService {
    fn snapshot(&self) -> pb::Status {
        let mut s = self
            .shared
            .status
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        s.unauthenticated = self.shared.unauthenticated.load(Ordering::Relaxed);
        s.permission_denied = self.shared.permission_denied.load(Ordering::Relaxed);
        s
    }
    fn send(&self, c: Control) -> Result<(), RpcStatus> {
        self.shared
            .control
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .send(c)
            .map_err(|_| RpcStatus::failed_precondition("the learner is no longer running"))
    }
}

type StatusStream = Pin<Box<dyn Stream<Item = Result<pb::Status, RpcStatus>> + Send>>;

#[tonic::async_trait]
impl Training for TrainingService {
    async fn get_status(
        &self,
        req: Request<pb::GetStatusRequest>,
    ) -> Result<Response<pb::Status>, RpcStatus> {
        self.guard.require(&req, Role::Status)?;
        Ok(Response::new(self.snapshot()))
    }

    type WatchStatusStream = StatusStream;

    async fn watch_status(
        &self,
        req: Request<pb::WatchStatusRequest>,
    ) -> Result<Response<StatusStream>, RpcStatus> {
        self.guard.require(&req, Role::Status)?;
        let ms = match req.into_inner().interval_ms {
            0 => 1000,
            n => n.clamp(100, 60_000),
        };
        let (shared, guard) = (self.shared.clone(), self.guard.clone());
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(u64::from(ms)));
            loop {
                tick.tick().await;
                let s = TrainingService {
                    shared: shared.clone(),
                    guard: guard.clone(),
                }
                .snapshot();
                let done = s.state == pb::RunState::Done as i32;
                if tx.send(Ok(s)).await.is_err() || done {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn save_checkpoint(
        &self,
        req: Request<pb::SaveCheckpointRequest>,
    ) -> Result<Response<pb::SaveCheckpointReply>, RpcStatus> {
        self.guard.require(&req, Role::Control)?;
        let (tx, rx) = oneshot::channel();
        self.send(Control::Save(tx))?;
        match tokio::time::timeout(Duration::from_secs(120), rx).await {
            Ok(Ok(Ok(reply))) => Ok(Response::new(reply)),
            Ok(Ok(Err(e))) => Err(RpcStatus::internal(e)),
            Ok(Err(_)) => Err(RpcStatus::failed_precondition(
                "the learner stopped before saving",
            )),
            Err(_) => Err(RpcStatus::deadline_exceeded(
                "the learner did not save within 120 s",
            )),
        }
    }

    async fn stop(
        &self,
        req: Request<pb::StopRequest>,
    ) -> Result<Response<pb::StopReply>, RpcStatus> {
        self.guard.require(&req, Role::Control)?;
        let state = self.snapshot().state;
        let already = state == pb::RunState::Stopping as i32 || state == pb::RunState::Done as i32;
        if !already {
            self.send(Control::Stop)?;
        }
        Ok(Response::new(pb::StopReply { stopping: !already }))
    }

    async fn get_run_config(
        &self,
        req: Request<pb::GetRunConfigRequest>,
    ) -> Result<Response<pb::RunConfig>, RpcStatus> {
        self.guard.require(&req, Role::Actor)?;
        let cfg = self
            .shared
            .run_config
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        cfg.map(Response::new)
            .ok_or_else(|| RpcStatus::unavailable("the learner has not published its config yet"))
    }
}

#[cfg(test)]
mod role_tests {
    use super::*;

    fn t(s: &str) -> Option<String> {
        Some(s.to_string())
    }

    #[test]
    fn the_shared_token_holds_every_role_without_a_token_of_its_own() {
        let all = Roles::ALL;
        assert_eq!(Tokens::default().roles(None), Some(all));
        let one = Tokens::shared(t("a"));
        assert_eq!(one.roles(Some("a")), Some(all));
        assert_eq!(one.roles(Some("b")), None);
        assert_eq!(one.roles(None), None);
        let with_control = Tokens {
            control: t("c"),
            ..Tokens::shared(t("a"))
        };
        let shared = with_control.roles(Some("a")).unwrap();
        assert!(shared.actor && shared.status && !shared.control);
        let control = with_control.roles(Some("c")).unwrap();
        assert!(!control.actor && control.status && control.control);
        let three = Tokens {
            shared: t("a"),
            status: t("s"),
            control: t("c"),
        };
        let shared = three.roles(Some("a")).unwrap();
        assert!(shared.actor && !shared.status && !shared.control);
        let status = three.roles(Some("s")).unwrap();
        assert!(!status.actor && status.status && !status.control);
        // A status token alone, no shared one: actors are refused, not let in.
        let no_shared = Tokens {
            status: t("s"),
            ..Default::default()
        };
        assert_eq!(no_shared.roles(None), None);
    }
}
