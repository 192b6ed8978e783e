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
use transport::wire::{EpochStats, WeightsRecord};
use transport::IpcConfig;

mod actors;
mod lag;
mod source;
mod state;
mod status;
mod versions;

use state::LearnerState;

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
    /// When the configured gRPC address is taken, serve on a free port of the same host instead
    /// (written to `grpc.addr`): for local runs side by side, which would otherwise race for the
    /// default port. Off for a learner that remote actors find at a fixed address.
    pub grpc_fallback: bool,
    /// The core was restored from the run's checkpoint: so is the learner's view of its actors.
    pub resumed: bool,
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
    /// The epochs this learner started from (a restarted or resumed learner starts past 0) and
    /// ended at.
    pub first_epoch: usize,
    pub last_epoch: usize,
    pub times: LearnerTimes,
}

/// Where the learner's time went over its life (`fetchrl profile`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LearnerTimes {
    /// Gradient updates (sampling the replay batch included).
    pub updates: Duration,
    /// Taking episodes from the actors and storing them with HER.
    pub ingest: Duration,
    /// Broadcasting weights, publishing status, taking evaluations, checkpoints.
    pub housekeeping: Duration,
    /// No update owed and no episode waiting: waiting for the actors.
    pub idle: Duration,
    /// After the last epoch: waiting for the evaluator's verdict, saying goodbye.
    pub closing: Duration,
    pub total: Duration,
}

impl ServeReport {
    /// This life's line of the run's profile, phase by phase.
    pub fn life(&self) -> run_dir::profile::Life {
        let t = &self.times;
        run_dir::profile::Life::new("learner", (self.first_epoch, self.last_epoch), t.total)
            .phase("updates", t.updates)
            .phase("ingest (episodes into the HER replay)", t.ingest)
            .phase(
                "broadcasts, status, evaluations, checkpoints",
                t.housekeeping,
            )
            .phase("idle: no update owed, no episode waiting", t.idle)
            .phase("after the last epoch", t.closing)
    }
}

/// Saves a checkpoint: the one way a serving learner writes one (periodic, on stop, asked for
/// over gRPC), always with where each actor's sequence stands. A failure (a full disk) leaves the
/// previous one intact: it is said and counted, and training goes on; the next checkpoint tries
/// again. The error is returned for a caller that must answer with it.
pub(crate) fn save_checkpoint(
    core: &LearnerCore,
    run_dir: &Path,
    actors: &[run_dir::ActorMark],
    report: &mut ServeReport,
) -> Result<(), Error> {
    let epoch = core.counters().epoch;
    let saved = checkpoint::save(core, run_dir, actors);
    match &saved {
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
    saved
}

pub(crate) fn weights_record(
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
    core: LearnerCore,
    opts: &ServeOptions,
    shutdown: Arc<AtomicBool>,
) -> Result<ServeReport, Error> {
    let mut s = LearnerState::open(core, opts)?;
    // A run resumed at or past its last epoch is over before it starts: say so at once, so actors
    // and the evaluator leave instead of waiting for weights that never come.
    let epoch = s.core.counters().epoch;
    let finished_before = epoch >= s.cfg.epochs;
    s.publish(epoch as u32, finished_before)?;
    let mut done = finished_before;
    let born = Instant::now();
    let mut times = LearnerTimes::default();
    while !done && !s.stopping && !shutdown.load(Ordering::Relaxed) {
        // Updates owed come first; episodes wait in their queues meanwhile (the rate limit).
        let started = Instant::now();
        let busy = if s.core.updates_owed() > 0 {
            s.update()?;
            times.updates += started.elapsed();
            true
        } else if let Some(arrival) = s.take_episode()? {
            let epoch_in = s.ingest(arrival)?;
            times.ingest += started.elapsed();
            if epoch_in {
                let updating = Instant::now();
                s.catch_up();
                times.updates += updating.elapsed();
                // Epoch-end work (broadcast, spool, checkpoint) is housekeeping, not ingest.
                let ending = Instant::now();
                done = s.end_epoch()?;
                times.housekeeping += ending.elapsed();
            }
            true
        } else {
            false
        };
        let ticking = Instant::now();
        s.tick()?;
        times.housekeeping += ticking.elapsed();
        if !busy {
            let sleeping = Instant::now();
            std::thread::sleep(Duration::from_micros(200));
            // Looking for an episode that was not there counts as waiting too.
            times.idle += (ticking - started) + sleeping.elapsed();
        }
    }
    let closing = Instant::now();
    let mut after_end = 0;
    if done && !finished_before {
        // The evaluator's verdict on the last epoch, for the report and status.
        after_end += s.await_final_eval(opts.final_eval_timeout, &shutdown);
    }
    if !done {
        s.stop_early()?;
    }
    after_end += s.farewell();
    if after_end > 0 {
        eprintln!("learner: {after_end} episodes arrived after the run ended (not stored)");
    }
    times.closing = closing.elapsed();
    times.total = born.elapsed();
    let last_epoch = s.core.counters().epoch;
    let mut report = s.finish();
    report.first_epoch = epoch;
    report.last_epoch = last_epoch;
    report.times = times;
    Ok(report)
}

/// Starts the gRPC server when configured (`write_grpc_addr` publishes its address).
pub(crate) fn start_grpc(
    cfg: &TrainConfig,
    opts: &ServeOptions,
    shape: &replay::EpisodeShape,
) -> Result<Option<(grpc::StatusServer, std::sync::mpsc::Receiver<grpc::Control>)>, Error> {
    let run_dir = &opts.run_dir;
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
    let remote = grpc::RemoteOptions {
        queue: cfg.transport.episode_queue,
        max_record: transport::wire::episode_len(shape),
    };
    let started = match grpc::StatusServer::start(bind, token.clone(), remote, tls.clone()) {
        Err(grpc::ServerError::Bind { source, .. })
            if opts.grpc_fallback
                && bind.port() != 0
                && source.kind() == std::io::ErrorKind::AddrInUse =>
        {
            eprintln!(
                "learner: gRPC port {bind} is in use (another run?): serving on a free port; \
                 `fetchrl status --run-dir {}` finds it",
                run_dir.display()
            );
            let free = std::net::SocketAddr::new(bind.ip(), 0);
            grpc::StatusServer::start(free, token, remote, tls)
        }
        other => other,
    };
    let (server, control) = started.map_err(|e| Error::Grpc(e.to_string()))?;
    Ok(Some((server, control)))
}

/// Writes the bound address to `run_dir/grpc.addr`: only once the first status is filled, since
/// whoever reads the file may ask for the status (and the run id in it) at once.
pub(crate) fn write_grpc_addr(
    run_dir: &std::path::Path,
    addr: std::net::SocketAddr,
) -> Result<(), Error> {
    run_dir::addr::write(run_dir, addr)?;
    eprintln!("learner: gRPC status on {addr}");
    Ok(())
}
