//! The learner process: ingests episodes from any number of actors over iceoryx2, keeps the replay
//! ratio fixed (updates owed per ingested episode), broadcasts versioned weights every cycle and at
//! every epoch end, collects the evaluator's results and publishes its status.
//!
//! Rate limiting: while updates are owed the learner updates and leaves new episodes queued;
//! once the queue is full, actors wait (they never drop). When no update is owed it waits for
//! data. So the ratio — and the results — do not depend on how many actors run.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use actor::weights::algo_code;
use transport::wire::{
    EpisodeRecord, EpochStats, EvalRecord, RunState, StatusRecord, WeightsRecord,
};
use transport::{Ipc, IpcConfig};

use crate::core::LearnerCore;
use crate::{checkpoint, Error, TrainConfig};

/// How the learner process runs.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub run_dir: PathBuf,
    pub ipc: IpcConfig,
    /// Updates between weight broadcasts (default: one cycle = `updates_per_episode`).
    pub broadcast_every: u64,
    /// How long to wait for the evaluator's verdict on the last epoch before exiting.
    pub final_eval_timeout: Duration,
}

/// Counts of refused input, by reason class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refusals {
    pub rejected: u64,
    pub dropped: u64,
}

/// What the learner did.
#[derive(Debug, Clone, Default)]
pub struct ServeReport {
    /// (epoch, success rate) from the evaluator, in arrival order.
    pub history: Vec<(u32, f64)>,
    pub epochs: usize,
    pub episodes: u64,
    pub updates: u64,
    pub refusals: Refusals,
    pub last_success: Option<f64>,
    pub weight_version: u64,
    /// Checkpoints that could not be written (a full disk): said, counted, training went on.
    pub checkpoint_failures: u64,
    /// The epoch of the last checkpoint written, and whether the last attempt failed.
    pub last_checkpoint_epoch: Option<usize>,
    pub last_checkpoint_failed: bool,
}

/// Saves a checkpoint. A failure (a full disk) leaves the previous one intact: it is said and
/// counted, and training goes on; the next checkpoint tries again.
fn save_checkpoint(core: &LearnerCore, run_dir: &Path, report: &mut ServeReport) {
    let epoch = core.counters().epoch;
    match checkpoint::save(core, run_dir) {
        Ok(()) => {
            report.last_checkpoint_epoch = Some(epoch);
            report.last_checkpoint_failed = false;
        }
        Err(e) => {
            report.checkpoint_failures += 1;
            report.last_checkpoint_failed = true;
            let kept = report.last_checkpoint_epoch.map_or(
                "there is no earlier checkpoint of this session".to_string(),
                |ep| format!("the checkpoint of epoch {ep} is intact"),
            );
            eprintln!("learner: checkpoint at epoch {epoch} failed: {e}; {kept}; training goes on");
        }
    }
}

/// The learner's view of one actor, for drop detection.
#[derive(Debug, Clone)]
struct ActorSeen {
    id: u32,
    /// 0 for shared-memory actors; random per process for gRPC actors.
    incarnation: u64,
    transport: &'static str,
    host: String,
    next_sequence: u64,
    episodes: u64,
    last_seen: Instant,
    /// Episodes of this actor refused (gRPC actors; a malformed shared-memory record names no
    /// actor reliably) and lost (sequence gaps).
    rejected: u64,
    dropped: u64,
    /// Episodes resent after a reconnect that were already stored: acknowledged, not stored.
    duplicates: u64,
}

/// Where an episode came from.
enum Source {
    Ipc,
    Remote(grpc::RemoteEpisode),
}

fn weights_record(
    core: &LearnerCore,
    run_id: u64,
    version: u64,
    epoch: u32,
    stop: bool,
    stats: EpochStats,
    out: &mut WeightsRecord,
) {
    let nets = core.agent().nets();
    let norm = core.normalizers();
    out.run_id = run_id;
    out.version = version;
    out.algo = algo_code(core.config().agent.algo);
    out.updates = core.agent().updates();
    out.epoch = epoch;
    out.stop = stop;
    out.sizes.clear();
    out.sizes
        .extend(nets.actor.spec().sizes.iter().map(|&s| s as u32));
    out.params.clear();
    out.params.extend_from_slice(nets.actor.params());
    for (dst, src) in [
        (&mut out.obs_mean, norm.obs.mean()),
        (&mut out.obs_std, norm.obs.std()),
        (&mut out.goal_mean, norm.goal.mean()),
        (&mut out.goal_std, norm.goal.std()),
    ] {
        dst.clear();
        dst.extend_from_slice(src);
    }
    out.stats = stats;
}

/// Bytes of the weights record of a run's actor network (sizes the shared-memory slots; every
/// process computes the same from config.toml).
pub fn weights_bytes(cfg: &TrainConfig) -> usize {
    let a = cfg.agent.action_dim;
    let out = if cfg.agent.algo == agents::Algo::Sac {
        2 * a
    } else {
        a
    };
    let mut sizes = vec![cfg.agent.input_dim as u32];
    sizes.extend(cfg.agent.hidden.iter().map(|&h| h as u32));
    sizes.push(out as u32);
    let params: usize = sizes
        .windows(2)
        .map(|w| (w[0] as usize + 1) * w[1] as usize)
        .sum();
    let od = cfg.task.obs_dim();
    let gd = fetch_env::GOAL_DIM;
    let rec = WeightsRecord {
        sizes,
        params: vec![0.0; params],
        obs_mean: vec![0.0; od],
        obs_std: vec![1.0; od],
        goal_mean: vec![0.0; gd],
        goal_std: vec![1.0; gd],
        ..Default::default()
    };
    let mut b = Vec::new();
    rec.encode(&mut b);
    b.len() + WeightsRecord::actor_list_len(transport::wire::MAX_LISTED_ACTORS)
        - WeightsRecord::actor_list_len(0)
}

/// The transport sizing of a run.
pub fn ipc_config(cfg: &TrainConfig, run_id: u64) -> IpcConfig {
    IpcConfig {
        run_id,
        max_actors: cfg.transport.max_actors,
        episode_queue: cfg.transport.episode_queue,
        episode_bytes: transport::wire::episode_len(&crate::core::shape_of(cfg)),
        weights_bytes: weights_bytes(cfg),
    }
}

/// A run id for processes started without one: the same for every process that reads the same
/// config in the same run directory.
pub fn default_run_id(run_dir: &std::path::Path, config_text: &str) -> u64 {
    // FNV-1a over the directory and the config.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let dir = std::fs::canonicalize(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    for b in dir
        .as_os_str()
        .as_encoded_bytes()
        .iter()
        .chain(config_text.as_bytes())
    {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Runs the learner until the configured epochs are done or `shutdown` is set; saves a
/// checkpoint on the way out.
pub fn serve(
    mut core: LearnerCore,
    opts: &ServeOptions,
    shutdown: Arc<AtomicBool>,
) -> Result<ServeReport, Error> {
    let ipc_err = |e: transport::TransportError| Error::Config(format!("transport: {e}"));
    let ipc = Ipc::open("learner", opts.ipc).map_err(ipc_err)?;
    let mut episodes_rx = transport::ipc::Inbox::new(ipc.episode_receiver().map_err(ipc_err)?);
    let weights_tx = ipc.weights_publisher().map_err(ipc_err)?;
    let epoch_tx = ipc.epoch_weights_publisher().map_err(ipc_err)?;
    let evals_rx = ipc.eval_receiver().map_err(ipc_err)?;
    let status_tx = ipc.status_publisher().map_err(ipc_err)?;

    let cfg = core.config().clone();
    let shape = *core.shape();
    let run_id = opts.ipc.run_id;
    let started = Instant::now();
    let mut grpc = start_grpc(&cfg, &opts.run_dir, &shape)?;
    if let Some((server, _)) = &grpc {
        server.set_run_config(cfg.to_toml(), run_id);
    }
    let mut remote_rx = grpc.as_mut().and_then(|(server, _)| server.take_remote());
    let mut rates = Rates::new(&core);
    let mut last_losses = crate::core::EpochLosses::default();
    let mut stopping = false;
    let wall0 = core.counters().wall_s;
    let mut report = ServeReport::default();
    let mut version = 1u64;
    let mut record = WeightsRecord::default();
    let mut bytes = Vec::new();
    let mut incoming = EpisodeRecord::default();
    let mut actors: Vec<ActorSeen> = Vec::new();
    let mut last_status = Instant::now() - Duration::from_secs(1);
    let mut last_epoch_stats = EpochStats {
        alpha: f64::NAN,
        ..Default::default()
    };

    let publish = |core: &LearnerCore,
                   version: u64,
                   epoch: u32,
                   stop: bool,
                   stats: EpochStats,
                   record: &mut WeightsRecord,
                   bytes: &mut Vec<u8>|
     -> Result<(), Error> {
        weights_record(core, run_id, version, epoch, stop, stats, record);
        record.encode(bytes);
        if let Some((server, _)) = &grpc {
            server.publish_weights(version, bytes);
        }
        weights_tx.publish(bytes).map_err(ipc_err)
    };
    // A run resumed at or past its last epoch is over before it starts: say so at once, so actors
    // and the evaluator leave instead of waiting for weights that never come.
    let finished_before = core.counters().epoch >= cfg.epochs;
    publish(
        &core,
        version,
        core.counters().epoch as u32,
        finished_before,
        last_epoch_stats,
        &mut record,
        &mut bytes,
    )?;

    let mut done = finished_before;
    while !done && !stopping && !shutdown.load(Ordering::Relaxed) {
        let mut busy = false;
        if core.updates_owed() > 0 {
            core.update();
            busy = true;
            if core
                .agent()
                .updates()
                .is_multiple_of(opts.broadcast_every.max(1))
            {
                version += 1;
                publish(
                    &core,
                    version,
                    core.counters().epoch as u32,
                    false,
                    last_epoch_stats,
                    &mut record,
                    &mut bytes,
                )?;
            }
        } else {
            // Ingest the next queued episode, if any: shared memory first, then remote actors.
            let mut outcome: Option<(Result<(), String>, Source)> = None;
            episodes_rx
                .receive(|b| {
                    outcome = Some((
                        incoming
                            .decode_into(b, cfg.task, &shape)
                            .map_err(|e| e.to_string()),
                        Source::Ipc,
                    ))
                })
                .map_err(ipc_err)?;
            if outcome.is_none() {
                if let Some(ep) = remote_rx.as_mut().and_then(|rx| rx.try_recv().ok()) {
                    let r = incoming
                        .decode_into(&ep.record, cfg.task, &shape)
                        .map_err(|e| e.to_string());
                    outcome = Some((r, Source::Remote(ep)));
                }
            }
            if let Some((result, source)) = outcome {
                busy = true;
                let (transport_name, incarnation, host) = match &source {
                    Source::Ipc => ("iceoryx2", 0, "localhost".to_string()),
                    Source::Remote(ep) => ("grpc", ep.incarnation, ep.host.clone()),
                };
                let fresh = result.is_err()
                    || track_actor(
                        &mut actors,
                        incoming.actor_id,
                        incarnation,
                        transport_name,
                        &host,
                        incoming.sequence,
                        &mut report.refusals,
                    );
                let result = if fresh {
                    result.and_then(|()| core.ingest(&incoming.episode).map_err(|e| e.to_string()))
                } else {
                    Err(String::new()) // a duplicate: acknowledged, not stored
                };
                if let Source::Remote(ep) = &source {
                    match &result {
                        Ok(()) => ep.reply(true, ""),
                        Err(r) if r.is_empty() => ep.reply(true, ""),
                        Err(r) => ep.reply(false, r),
                    }
                }
                match result {
                    Err(reason) if reason.is_empty() => {}
                    Err(reason) => {
                        report.refusals.rejected += 1;
                        if let Source::Remote(ep) = &source {
                            if let Some(a) = actors
                                .iter_mut()
                                .find(|a| a.id == ep.actor_id && a.transport == "grpc")
                            {
                                a.rejected += 1;
                            }
                        }
                        eprintln!(
                            "learner: refused an episode from actor {} ({transport_name}): {reason}",
                            incoming.actor_id
                        );
                    }
                    Ok(()) => {
                        let c = core.counters();
                        if c.episodes.is_multiple_of(cfg.episodes_per_epoch as u64) {
                            // The epoch's updates are owed but not yet done: finish them first, so
                            // the epoch's weights have exactly 2,000 (by default) more updates.
                            while core.updates_owed() > 0 {
                                core.update();
                            }
                            let losses = core.take_epoch_losses();
                            last_losses = losses;
                            let epoch = c.epoch + 1;
                            core.counters_mut().epoch = epoch;
                            core.counters_mut().wall_s = wall0 + started.elapsed().as_secs_f64();
                            let c = core.counters();
                            last_epoch_stats = EpochStats {
                                env_steps: c.env_steps,
                                episodes: c.episodes,
                                wall_s: c.wall_s,
                                critic_loss: losses.critic_loss,
                                actor_loss: losses.actor_loss,
                                q_mean: losses.q_mean,
                                alpha: losses.alpha.unwrap_or(f64::NAN),
                            };
                            done = epoch >= cfg.epochs;
                            list_actor_episodes(&actors, &mut record.actor_episodes);
                            version += 1;
                            publish(
                                &core,
                                version,
                                epoch as u32,
                                done,
                                last_epoch_stats,
                                &mut record,
                                &mut bytes,
                            )?;
                            epoch_tx.publish(&bytes).map_err(ipc_err)?;
                            if epoch.is_multiple_of(cfg.checkpoint_every) || done {
                                save_checkpoint(&core, &opts.run_dir, &mut report);
                            }
                        }
                    }
                }
            }
        }
        if last_status.elapsed() > Duration::from_millis(200) {
            last_status = Instant::now();
            weights_tx.update_connections().map_err(ipc_err)?;
            epoch_tx.update_connections().map_err(ipc_err)?;
            status_tx.update_connections().map_err(ipc_err)?;
            drain_evals(&evals_rx, run_id, &mut report);
            publish_status(
                &status_tx,
                &core,
                run_id,
                RunState::Training,
                &report,
                version,
                wall0 + started.elapsed().as_secs_f64(),
            );
            if let Some((server, control)) = &grpc {
                let view = GrpcView {
                    core: &core,
                    report: &report,
                    actors: &actors,
                    losses: &last_losses,
                    version,
                    run_id,
                };
                let (ups, sps) = rates.sample(&core);
                server.update(|s| {
                    fill_status(s, &view, grpc::pb::RunState::Training, ups, sps, started)
                });
                while let Ok(c) = control.try_recv() {
                    match c {
                        grpc::Control::Save(reply) => {
                            let r = checkpoint::save(&core, &opts.run_dir)
                                .map(|()| grpc::pb::SaveCheckpointReply {
                                    path: checkpoint::dir_of(&opts.run_dir).display().to_string(),
                                    epoch: core.counters().epoch as u32,
                                    updates: core.agent().updates(),
                                })
                                .map_err(|e| e.to_string());
                            let _ = reply.send(r);
                        }
                        grpc::Control::Stop => {
                            eprintln!("learner: stop requested over gRPC");
                            stopping = true;
                            server.update(|s| s.state = grpc::pb::RunState::Stopping as i32);
                        }
                    }
                }
            }
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    // Wait (bounded) for the evaluator's verdict on the last epoch, for the report and status.
    let final_epoch = core.counters().epoch;
    let deadline = Instant::now() + opts.final_eval_timeout;
    let mut after_end = 0u64;
    while done && !finished_before && Instant::now() < deadline && !shutdown.load(Ordering::Relaxed)
    {
        drain_evals(&evals_rx, run_id, &mut report);
        if report.epochs >= final_epoch {
            break;
        }
        let _ = epoch_tx.update_connections();
        after_end += discard_episodes(&mut episodes_rx);
        std::thread::sleep(Duration::from_millis(20));
    }
    if !done {
        // Interrupted: tell actors and the evaluator to stop, keep what was learned.
        version += 1;
        publish(
            &core,
            version,
            core.counters().epoch as u32,
            true,
            last_epoch_stats,
            &mut record,
            &mut bytes,
        )?;
        core.counters_mut().wall_s = wall0 + started.elapsed().as_secs_f64();
        if core.counters().episodes > 0 {
            save_checkpoint(&core, &opts.run_dir, &mut report);
        }
    }
    // Farewell: actors waiting on a full queue get through, see the stop record between
    // episodes and exit; without this they would wait for a learner that is gone.
    let farewell = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < farewell {
        let _ = weights_tx.update_connections();
        after_end += discard_episodes(&mut episodes_rx);
        std::thread::sleep(Duration::from_millis(20));
    }
    if after_end > 0 {
        eprintln!("learner: {after_end} episodes arrived after the run ended (not stored)");
    }
    report.episodes = core.counters().episodes;
    report.updates = core.agent().updates();
    report.weight_version = version;
    publish_status(
        &status_tx,
        &core,
        run_id,
        RunState::Done,
        &report,
        version,
        wall0 + started.elapsed().as_secs_f64(),
    );
    if let Some((server, _)) = &grpc {
        let view = GrpcView {
            core: &core,
            report: &report,
            actors: &actors,
            losses: &last_losses,
            version,
            run_id,
        };
        server.update(|s| fill_status(s, &view, grpc::pb::RunState::Done, 0.0, 0.0, started));
        // Let watchers see the final state before the server goes away.
        std::thread::sleep(Duration::from_millis(300));
    }
    Ok(report)
}

/// Episodes stored per actor id (an id seen over both transports is summed), for the epoch-end
/// weights record.
fn list_actor_episodes(actors: &[ActorSeen], out: &mut Vec<transport::wire::ActorEpisodes>) {
    out.clear();
    for a in actors {
        match out.iter_mut().find(|e| e.actor_id == a.id) {
            Some(e) => e.episodes += a.episodes,
            None => out.push(transport::wire::ActorEpisodes {
                actor_id: a.id,
                episodes: a.episodes,
            }),
        }
    }
    out.sort_by_key(|e| e.actor_id);
}

/// Takes and drops every queued episode (the run has ended); returns how many.
fn discard_episodes(rx: &mut transport::ipc::Inbox) -> u64 {
    let mut n = 0;
    while let Ok(true) = rx.receive(|_| {}) {
        n += 1;
    }
    n
}

/// Starts the gRPC server when configured; writes the bound address to `run_dir/grpc.addr`.
fn start_grpc(
    cfg: &TrainConfig,
    run_dir: &std::path::Path,
    shape: &replay::EpisodeShape,
) -> Result<Option<(grpc::StatusServer, std::sync::mpsc::Receiver<grpc::Control>)>, Error> {
    if !cfg.grpc.enabled {
        return Ok(None);
    }
    let bind: std::net::SocketAddr =
        cfg.grpc.bind.parse().map_err(|_| {
            Error::Config(format!("grpc.bind = {:?} is not HOST:PORT", cfg.grpc.bind))
        })?;
    let token = cfg.grpc.token()?;
    let tls = match (&cfg.grpc.tls_cert, &cfg.grpc.tls_key) {
        (Some(cert), Some(key)) => Some(grpc::TlsFiles {
            cert: cert.into(),
            key: key.into(),
        }),
        _ => None,
    };
    let (server, control) = grpc::StatusServer::start(
        bind,
        token,
        grpc::RemoteOptions {
            queue: cfg.transport.episode_queue,
            max_record: transport::wire::episode_len(shape),
        },
        tls,
    )
    .map_err(|e| Error::Config(e.to_string()))?;
    let addr = server.local_addr();
    let path = run_dir.join("grpc.addr");
    std::fs::write(&path, format!("{addr}\n")).map_err(|error| Error::Io {
        path: path.display().to_string(),
        error,
    })?;
    eprintln!("learner: gRPC status on {addr}");
    Ok(Some((server, control)))
}

/// Updates/s and env steps/s over the last few seconds.
struct Rates {
    at: Instant,
    updates: u64,
    steps: u64,
    ups: f64,
    sps: f64,
}

impl Rates {
    fn new(core: &LearnerCore) -> Self {
        Rates {
            at: Instant::now(),
            updates: core.agent().updates(),
            steps: core.counters().env_steps,
            ups: 0.0,
            sps: 0.0,
        }
    }
    fn sample(&mut self, core: &LearnerCore) -> (f64, f64) {
        let dt = self.at.elapsed().as_secs_f64();
        if dt >= 2.0 {
            self.ups = (core.agent().updates() - self.updates) as f64 / dt;
            self.sps = (core.counters().env_steps - self.steps) as f64 / dt;
            *self = Rates {
                at: Instant::now(),
                updates: core.agent().updates(),
                steps: core.counters().env_steps,
                ..*self
            };
        }
        (self.ups, self.sps)
    }
}

/// What the gRPC status is made from.
struct GrpcView<'a> {
    core: &'a LearnerCore,
    report: &'a ServeReport,
    actors: &'a [ActorSeen],
    losses: &'a crate::core::EpochLosses,
    version: u64,
    run_id: u64,
}

fn fill_status(
    s: &mut grpc::pb::Status,
    v: &GrpcView<'_>,
    state: grpc::pb::RunState,
    ups: f64,
    sps: f64,
    started: Instant,
) {
    use grpc::pb;
    let c = v.core.counters();
    let cfg = v.core.config();
    s.protocol_version = pb::ProtocolVersion::ProtocolVersion1 as i32;
    s.run_id = format!("{:016x}", v.run_id);
    s.task = cfg.task.to_string();
    s.algorithm = cfg.agent.algo.to_string();
    if s.state != pb::RunState::Stopping as i32 || state == pb::RunState::Done {
        s.state = state as i32;
    }
    s.epoch = c.epoch as u32;
    s.epochs = cfg.epochs as u32;
    s.env_steps = c.env_steps;
    s.episodes = c.episodes;
    s.updates = v.core.agent().updates();
    s.updates_per_s = ups;
    s.env_steps_per_s = sps;
    s.replay_transitions = v.core.buffer().transitions() as u64;
    s.weight_version = v.version;
    s.latest_success = v.report.last_success;
    s.best_success = v.report.history.iter().map(|h| h.1).reduce(f64::max);
    s.success_history = v
        .report
        .history
        .iter()
        .map(|&(epoch, success_rate)| pb::EpochSuccess {
            epoch,
            success_rate,
        })
        .collect();
    s.recent_losses = Some(pb::Losses {
        critic: v.losses.critic_loss,
        actor: v.losses.actor_loss,
        q_mean: v.losses.q_mean,
        alpha: v.losses.alpha,
    });
    s.actors = v
        .actors
        .iter()
        .map(|a| pb::ActorInfo {
            id: a.id,
            host: a.host.clone(),
            transport: a.transport.into(),
            episodes: a.episodes,
            last_seen_s: a.last_seen.elapsed().as_secs_f64(),
            rejected: a.rejected,
            dropped: a.dropped,
            duplicates: a.duplicates,
        })
        .collect();
    s.rejected = v.report.refusals.rejected;
    s.dropped = v.report.refusals.dropped;
    s.uptime_s = started.elapsed().as_secs_f64();
}

/// Counts sequence gaps per actor as drops and returns false for a duplicate (a gRPC actor
/// resending after a reconnect what was already stored). A shared-memory actor whose sequence
/// restarts is a restarted process, not a duplicate.
fn track_actor(
    actors: &mut Vec<ActorSeen>,
    id: u32,
    incarnation: u64,
    transport: &'static str,
    host: &str,
    sequence: u64,
    refusals: &mut Refusals,
) -> bool {
    match actors
        .iter_mut()
        .find(|a| a.id == id && a.transport == transport)
    {
        Some(a)
            if a.incarnation == incarnation
                && transport == "grpc"
                && sequence < a.next_sequence =>
        {
            a.duplicates += 1;
            a.last_seen = Instant::now();
            false
        }
        Some(a) => {
            if a.incarnation == incarnation && sequence > a.next_sequence {
                refusals.dropped += sequence - a.next_sequence;
                a.dropped += sequence - a.next_sequence;
            }
            a.incarnation = incarnation;
            a.next_sequence = sequence + 1;
            a.episodes += 1;
            a.last_seen = Instant::now();
            true
        }
        None => {
            actors.push(ActorSeen {
                id,
                incarnation,
                transport,
                host: host.to_string(),
                next_sequence: sequence + 1,
                episodes: 1,
                last_seen: Instant::now(),
                rejected: 0,
                dropped: 0,
                duplicates: 0,
            });
            true
        }
    }
}

fn drain_evals(rx: &transport::ipc::Receiver, run_id: u64, report: &mut ServeReport) {
    loop {
        let mut got = None;
        match rx.receive(|b| got = Some(EvalRecord::decode(b))) {
            Ok(true) => {}
            _ => return,
        }
        match got {
            Some(Ok(e)) if e.run_id == run_id => {
                report.epochs = report.epochs.max(e.epoch as usize);
                report.last_success = Some(e.success_rate);
                report.history.push((e.epoch, e.success_rate));
            }
            Some(Ok(_)) => report.refusals.rejected += 1,
            Some(Err(e)) => {
                report.refusals.rejected += 1;
                eprintln!("learner: refused an evaluation record: {e}");
            }
            None => return,
        }
    }
}

fn publish_status(
    tx: &transport::ipc::Latest,
    core: &LearnerCore,
    run_id: u64,
    state: RunState,
    report: &ServeReport,
    version: u64,
    wall_s: f64,
) {
    let c = core.counters();
    let s = StatusRecord {
        run_id,
        state,
        epoch: c.epoch as u32,
        epochs: core.config().epochs as u32,
        env_steps: c.env_steps,
        episodes: c.episodes,
        updates: core.agent().updates(),
        weight_version: version,
        replay_transitions: core.buffer().transitions() as u64,
        rejected: report.refusals.rejected,
        dropped: report.refusals.dropped,
        last_success: report.last_success.unwrap_or(f64::NAN),
        wall_s,
    };
    let mut b = Vec::with_capacity(128);
    s.encode(&mut b);
    let _ = tx.publish(&b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resent_episode_is_a_counted_duplicate_and_a_gap_a_drop() {
        let (mut actors, mut refusals) = (Vec::new(), Refusals::default());
        let mut see =
            |inc: u64, seq: u64| track_actor(&mut actors, 7, inc, "grpc", "h", seq, &mut refusals);
        assert!(see(1, 0) && see(1, 1) && see(1, 2));
        // A reconnect resends 1 and 2: already stored.
        assert!(!see(1, 1) && !see(1, 2));
        // 3 lost, 4 arrives.
        assert!(see(1, 4));
        // A restarted process (new incarnation) starts again at 0.
        assert!(see(2, 0));
        let a = &actors[0];
        assert_eq!((a.episodes, a.duplicates, a.dropped), (5, 2, 1));
        assert_eq!(refusals.dropped, 1);
    }
}
