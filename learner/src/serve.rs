//! The learner process: ingests episodes from any number of actors over iceoryx2, keeps the replay
//! ratio fixed (updates owed per ingested episode), broadcasts versioned weights every cycle and at
//! every epoch end, collects the evaluator's results and publishes its status.
//!
//! Rate limiting: while updates are owed the learner updates and leaves new episodes queued;
//! once the queue is full, actors wait (they never drop). When no update is owed it waits for
//! data. So the ratio — and the results — do not depend on how many actors run.

use std::path::PathBuf;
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
    pub epochs: usize,
    pub episodes: u64,
    pub updates: u64,
    pub refusals: Refusals,
    pub last_success: Option<f64>,
    pub weight_version: u64,
}

/// The learner's view of one actor, for drop detection.
#[derive(Debug, Clone, Copy)]
struct ActorSeen {
    id: u32,
    next_sequence: u64,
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
    b.len()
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
    let episodes_rx = ipc.episode_receiver().map_err(ipc_err)?;
    let weights_tx = ipc.weights_publisher().map_err(ipc_err)?;
    let epoch_tx = ipc.epoch_weights_publisher().map_err(ipc_err)?;
    let evals_rx = ipc.eval_receiver().map_err(ipc_err)?;
    let status_tx = ipc.status_publisher().map_err(ipc_err)?;

    let cfg = core.config().clone();
    let shape = *core.shape();
    let run_id = opts.ipc.run_id;
    let started = Instant::now();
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
        weights_tx.publish(bytes).map_err(ipc_err)
    };
    publish(
        &core,
        version,
        core.counters().epoch as u32,
        false,
        last_epoch_stats,
        &mut record,
        &mut bytes,
    )?;

    let mut done = core.counters().epoch >= cfg.epochs;
    while !done && !shutdown.load(Ordering::Relaxed) {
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
            // Ingest the next queued episode, if any.
            let mut outcome: Option<Result<(), String>> = None;
            episodes_rx
                .receive(|b| {
                    outcome = Some(
                        incoming
                            .decode_into(b, cfg.task, &shape)
                            .map_err(|e| e.to_string()),
                    )
                })
                .map_err(ipc_err)?;
            if let Some(result) = outcome {
                busy = true;
                match result
                    .and_then(|()| core.ingest(&incoming.episode).map_err(|e| e.to_string()))
                {
                    Err(reason) => {
                        report.refusals.rejected += 1;
                        eprintln!(
                            "learner: refused an episode from actor {}: {reason}",
                            incoming.actor_id
                        );
                    }
                    Ok(()) => {
                        track_actor(&mut actors, &incoming, &mut report.refusals);
                        let c = core.counters();
                        if c.episodes.is_multiple_of(cfg.episodes_per_epoch as u64) {
                            // The epoch's updates are owed but not yet done: finish them first, so
                            // the epoch's weights have exactly 2,000 (by default) more updates.
                            while core.updates_owed() > 0 {
                                core.update();
                            }
                            let losses = core.take_epoch_losses();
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
                                checkpoint::save(&core, &opts.run_dir)?;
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
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    // Wait (bounded) for the evaluator's verdict on the last epoch, for the report and status.
    let final_epoch = core.counters().epoch;
    let deadline = Instant::now() + opts.final_eval_timeout;
    while done && Instant::now() < deadline && !shutdown.load(Ordering::Relaxed) {
        drain_evals(&evals_rx, run_id, &mut report);
        if report.epochs >= final_epoch {
            break;
        }
        let _ = epoch_tx.update_connections();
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
            checkpoint::save(&core, &opts.run_dir)?;
        }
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
    Ok(report)
}

/// Counts sequence gaps per actor as drops; a sequence that restarts from 0 is a restarted actor.
fn track_actor(actors: &mut Vec<ActorSeen>, rec: &EpisodeRecord, refusals: &mut Refusals) {
    match actors.iter_mut().find(|a| a.id == rec.actor_id) {
        Some(a) => {
            if rec.sequence > a.next_sequence {
                refusals.dropped += rec.sequence - a.next_sequence;
            }
            a.next_sequence = rec.sequence + 1;
        }
        None => actors.push(ActorSeen {
            id: rec.actor_id,
            next_sequence: rec.sequence + 1,
        }),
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
