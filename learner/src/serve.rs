//! The learner process: ingests episodes from any number of actors over iceoryx2, keeps the replay
//! ratio fixed (updates owed per ingested episode), broadcasts versioned weights every cycle and at
//! every epoch end, collects the evaluator's results and publishes its status.
//!
//! Rate limiting: while updates are owed the learner updates and leaves new episodes queued;
//! once the queue is full, actors wait (they never drop). When no update is owed it waits for
//! data. So the ratio — and the results — do not depend on how many actors run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use transport::wire::WeightsRecord;
use transport::IpcConfig;

mod actors;
mod lag;
mod remote;
mod report;
mod source;
mod state;
mod status;
mod versions;

pub use report::{LearnerTimes, Refusals, ServeOptions, ServeReport};
use state::LearnerState;

use crate::core::LearnerCore;
use crate::{Error, TrainConfig};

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
