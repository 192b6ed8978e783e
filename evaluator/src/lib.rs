//! The evaluator role: deterministic test episodes (seeds disjoint from training) and the
//! `metrics.jsonl` line per epoch. [`evaluate`] is shared with the single-process trainer;
//! [`run`] is the evaluator process over iceoryx2.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use actor::weights::{apply, policy_from};
use actor::{eval_seed, run_episode_observed};
use agents::{ActMode, Policy};
use fetch_env::{Assets, FetchEnv, RewardType, Task};
use rand::SeedableRng;
use replay::{Episode, EpisodeShape, Normalizers, ReplayConfig};
use run_dir::metrics::{EpochMetrics, SolveCheck};
use run_dir::solved::{self, SolvedAt};
use transport::wire::{EvalRecord, WeightsRecord};
use transport::{Ipc, IpcConfig, TransportError};

mod runlog;
pub mod video;
pub use runlog::{tb_dir, RunLog};

/// When a run counts as solved — the one definition the evaluator, `bench solve` and the report
/// use: success over `episodes` deterministic test episodes (100) of one epoch's weights is at
/// least `success` (0.9). Ten test episodes per epoch are too few to call it (one lucky epoch
/// passes), so an epoch whose own test reaches `success` gets the longer check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveRule {
    /// 0 = never check.
    pub episodes: usize,
    pub success: f64,
}

impl From<train_config::SolveConfig> for SolveRule {
    fn from(c: train_config::SolveConfig) -> SolveRule {
        SolveRule {
            episodes: c.episodes,
            success: c.success,
        }
    }
}

impl SolveRule {
    /// Whether an epoch whose own test gave `test` gets the check (until the run is solved).
    pub fn wants_check(&self, already_solved: bool, test: &EvalResult) -> bool {
        !already_solved && self.episodes > 0 && test.success_rate >= self.success
    }

    /// The check of an epoch whose own test gave `test`: the episodes after those, up to the
    /// rule's count, with the same epoch's test seeds; returns the result over all of them. A
    /// check that can no longer pass stops there (11 failures of 100 at 0.9): a failing check
    /// then costs about half, and a passing one runs in full.
    #[allow(clippy::too_many_arguments)]
    pub fn check(
        &self,
        env: &mut FetchEnv,
        policy: &mut Policy,
        norm: &Normalizers,
        rng: &mut rand_pcg::Pcg64,
        epoch: usize,
        test: &EvalResult,
        scratch: &mut Episode,
    ) -> EvalResult {
        let total = self.episodes.max(test.episodes);
        let more = match self.failures_allowed(total).checked_sub(test.failures()) {
            Some(allowed) => evaluate_episodes(
                env,
                policy,
                norm,
                rng,
                epoch,
                test.episodes..total,
                allowed,
                scratch,
                &mut |_, _, _| {},
            ),
            // The epoch's own test already failed more than the bar allows.
            None => EvalResult::default(),
        };
        test.and(&more)
    }

    /// How many of `total` episodes may fail with the run still at the bar.
    fn failures_allowed(&self, total: usize) -> usize {
        // 1e-9: 0.9 × 100 is 90.00000000000001 in f64, and 90 successes pass.
        let needed = (self.success * total as f64 - 1e-9).ceil().max(0.0) as usize;
        total - needed.min(total)
    }

    /// The check's record, `wall_s` being the run's seconds when it ended. A check that stopped
    /// early (fewer episodes than the rule's) did not pass.
    pub fn outcome(&self, r: &EvalResult, wall_s: f64) -> SolveCheck {
        SolveCheck {
            episodes: r.episodes,
            success_rate: r.success_rate,
            solved: r.episodes >= self.episodes && r.success_rate >= self.success,
            wall_s,
        }
    }
}

/// Result of a batch of deterministic test episodes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EvalResult {
    pub episodes: usize,
    /// Episodes successful at their last step; counts, so that 90 of 100 is exactly the bar.
    pub successes: usize,
    /// `successes / episodes` (0 for no episodes).
    pub success_rate: f64,
    pub mean_final_distance: f64,
}

impl EvalResult {
    /// The result of `episodes` episodes, `successes` of them successful, whose final distances
    /// sum to `distance`.
    pub fn from_counts(episodes: usize, successes: usize, distance: f64) -> EvalResult {
        let n = episodes.max(1) as f64;
        EvalResult {
            episodes,
            successes,
            success_rate: successes as f64 / n,
            mean_final_distance: distance / n,
        }
    }

    pub fn failures(&self) -> usize {
        self.episodes.saturating_sub(self.successes)
    }

    /// This result and `more`'s, as one over all their episodes.
    pub fn and(&self, more: &EvalResult) -> EvalResult {
        let distance = |r: &EvalResult| r.mean_final_distance * r.episodes as f64;
        EvalResult::from_counts(
            self.episodes + more.episodes,
            self.successes + more.successes,
            distance(self) + distance(more),
        )
    }
}

/// `episodes` deterministic test episodes of `policy` with the test seeds of `epoch`. Success is
/// `is_success` at the last step, as in the HER papers.
pub fn evaluate(
    env: &mut FetchEnv,
    policy: &mut Policy,
    norm: &Normalizers,
    rng: &mut rand_pcg::Pcg64,
    epoch: usize,
    episodes: usize,
    scratch: &mut Episode,
) -> EvalResult {
    evaluate_observed(
        env,
        policy,
        norm,
        rng,
        epoch,
        episodes,
        scratch,
        &mut |_, _, _| {},
    )
}

/// [`evaluate`], calling `observe(env, episode index, is_success)` after every reset and step
/// (videos render here).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_observed(
    env: &mut FetchEnv,
    policy: &mut Policy,
    norm: &Normalizers,
    rng: &mut rand_pcg::Pcg64,
    epoch: usize,
    episodes: usize,
    scratch: &mut Episode,
    observe: &mut dyn FnMut(&mut FetchEnv, usize, bool),
) -> EvalResult {
    let all = usize::MAX;
    evaluate_episodes(
        env,
        policy,
        norm,
        rng,
        epoch,
        0..episodes,
        all,
        scratch,
        observe,
    )
}

/// Test episodes `range` of `epoch` (each index has its own seed, so a range continues a test),
/// stopping after the episode that fails for the `max_failures + 1`-th time.
#[allow(clippy::too_many_arguments)]
fn evaluate_episodes(
    env: &mut FetchEnv,
    policy: &mut Policy,
    norm: &Normalizers,
    rng: &mut rand_pcg::Pcg64,
    epoch: usize,
    range: std::ops::Range<usize>,
    max_failures: usize,
    scratch: &mut Episode,
    observe: &mut dyn FnMut(&mut FetchEnv, usize, bool),
) -> EvalResult {
    let mut input = vec![0.0f32; norm.input_dim()];
    let (mut ran, mut successes, mut dist) = (0usize, 0usize, 0.0);
    for i in range {
        dist += run_episode_observed(
            env,
            policy,
            norm,
            &mut input,
            rng,
            eval_seed(epoch, i),
            ActMode::Deterministic,
            scratch,
            &mut actor::EpisodeTimes::default(),
            &mut |env, success| observe(env, i, success),
        );
        ran += 1;
        successes += usize::from(scratch.final_success());
        if ran - successes > max_failures {
            break;
        }
    }
    EvalResult::from_counts(ran, successes, dist)
}

#[derive(Debug, Clone)]
pub struct EvaluatorOptions {
    pub ipc: IpcConfig,
    pub task: Task,
    pub reward_type: RewardType,
    pub episodes: usize,
    /// `metrics.jsonl` is appended here.
    pub run_dir: PathBuf,
    pub replay: ReplayConfig,
    pub solve: SolveRule,
}

#[derive(Debug, thiserror::Error)]
pub enum EvaluatorError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Env(#[from] fetch_env::EnvError),
    #[error("weights from the learner are unusable: {0}")]
    Weights(String),
    #[error(transparent)]
    RunDir(#[from] run_dir::Error),
}

/// Where the evaluator's time went over its life (`fetchrl profile`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EvaluatorTimes {
    /// Each epoch's test episodes.
    pub testing: Duration,
    /// The longer checks behind "solved".
    pub solve_checks: Duration,
    /// Waiting for the next epoch's weights.
    pub waiting: Duration,
    pub total: Duration,
}

/// What an evaluator did: the last epoch in `metrics.jsonl` when it started and when it ended,
/// and the epochs this process scored.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EvaluatorReport {
    pub first_epoch: usize,
    pub last_epoch: usize,
    pub scored: usize,
    pub times: EvaluatorTimes,
}

impl EvaluatorReport {
    /// This life's line of the run's profile, phase by phase.
    pub fn life(&self) -> run_dir::profile::Life {
        let t = &self.times;
        run_dir::profile::Life::new("evaluator", (self.first_epoch, self.last_epoch), t.total)
            .phase("test episodes", t.testing)
            .phase("solve checks", t.solve_checks)
            .phase("waiting for an epoch's weights", t.waiting)
    }
}

/// Evaluates every epoch's weights as they arrive, until the learner says stop (or `shutdown`).
pub fn run(
    opts: &EvaluatorOptions,
    assets: &Assets,
    shutdown: Arc<AtomicBool>,
) -> Result<EvaluatorReport, EvaluatorError> {
    let born = Instant::now();
    let mut report = EvaluatorReport::default();
    let ended = |evaluated: usize, mut report: EvaluatorReport| {
        report.last_epoch = evaluated;
        report.times.total = born.elapsed();
        report.times.waiting = report
            .times
            .total
            .saturating_sub(report.times.testing + report.times.solve_checks);
        report
    };
    let shape = EpisodeShape {
        steps: fetch_env::MAX_EPISODE_STEPS,
        obs_dim: opts.task.obs_dim(),
        goal_dim: fetch_env::GOAL_DIM,
        action_dim: fetch_env::ACTION_DIM,
    };
    let mut env = FetchEnv::with_reward(opts.task, assets, opts.reward_type)?;
    let ipc = Ipc::open("evaluator", opts.ipc)?;
    let epochs_rx = ipc.epoch_weights_subscriber()?;
    let weights_rx = ipc.weights_subscriber()?;
    let eval_tx = ipc.eval_sender(shutdown.clone())?;
    let mut log = RunLog::open(&opts.run_dir, "evaluator")?;

    let mut norm = Normalizers::new(&shape, &opts.replay);
    let mut policy: Option<Policy> = None;
    let mut record = WeightsRecord::default();
    let mut latest = WeightsRecord::default();
    let mut scratch = Episode::with_shape(shape);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    // Epochs already in metrics.jsonl (a restarted evaluator, a resumed run) are not evaluated
    // again, and a stop for one of them ends this evaluator too.
    let mut evaluated = log.last_epoch();
    report.first_epoch = evaluated;
    let spool = transport::EpochSpool::new(&opts.run_dir);
    let mut bytes = Vec::new();
    loop {
        if shutdown.load(Ordering::Relaxed) {
            return Ok(log.retry().map(|()| ended(evaluated, report))?);
        }
        // The next epoch from the spool when the learner kept it there, else every queued
        // epoch-end record, oldest first.
        let mut pending = false;
        let mut bad = None;
        let mut decode = |b: &[u8]| match record.decode_into(b) {
            Ok(()) => pending = true,
            Err(e) => bad = Some(e.to_string()),
        };
        match spool.take(evaluated as u32 + 1) {
            Some(b) => decode(&b),
            None => {
                epochs_rx.receive(decode)?;
            }
        }
        if let Some(e) = bad {
            eprintln!("evaluator: refused a weights record: {e}");
            // A damaged spool file is not read twice; the queue may still bring that epoch.
            spool.done_through(evaluated as u32 + 1);
            continue;
        }
        if pending && record.epoch as usize > evaluated && record.run_id == opts.ipc.run_id {
            let received = Instant::now();
            let p = match policy.as_mut() {
                Some(p) => p,
                None => {
                    policy.insert(policy_from(&record, 0.0, 0.0).map_err(EvaluatorError::Weights)?)
                }
            };
            apply(&record, p, &mut norm).map_err(EvaluatorError::Weights)?;
            let epoch = record.epoch as usize;
            let testing = Instant::now();
            let r = evaluate(
                &mut env,
                p,
                &norm,
                &mut rng,
                epoch,
                opts.episodes,
                &mut scratch,
            );
            report.times.testing += testing.elapsed();
            let checking = Instant::now();
            let s = record.stats;
            // A check waits for an evaluator that has caught up: with later epochs waiting it
            // would fall further behind, and past the spool's bound epochs go unscored. Time to
            // solve then comes from a later epoch — the evaluator could not have checked sooner.
            let behind = spool.has_after(epoch as u32);
            let solve =
                (!behind && opts.solve.wants_check(log.solved_at().is_some(), &r)).then(|| {
                    let c = opts
                        .solve
                        .check(&mut env, p, &norm, &mut rng, epoch, &r, &mut scratch);
                    opts.solve
                        .outcome(&c, s.wall_s + received.elapsed().as_secs_f64())
                });
            report.times.solve_checks += checking.elapsed();
            if let Some(c) = solve.filter(|c| c.solved) {
                // Before the line that says solved: a launcher stopping on it finds the file.
                if let Err(e) =
                    solved::save(&opts.run_dir, p, &norm, opts.task, &SolvedAt::of(epoch, &c))
                {
                    eprintln!("evaluator: saving the solved policy: {e}; the checkpoint holds later weights only");
                }
            }
            report.scored += 1;
            let line = EpochMetrics {
                epoch,
                success_rate: r.success_rate,
                mean_final_distance: r.mean_final_distance,
                env_steps: s.env_steps,
                episodes: s.episodes,
                updates: record.updates,
                wall_s: s.wall_s,
                critic_loss: s.critic_loss,
                actor_loss: s.actor_loss,
                q_mean: s.q_mean,
                alpha: (!s.alpha.is_nan()).then_some(s.alpha),
                weight_version: Some(record.version),
                policy_lag: (!s.policy_lag.is_nan()).then_some(s.policy_lag),
                solve,
            };
            if let Err(e) = log.append(&line, &record.actor_episodes) {
                eprintln!(
                    "evaluator: {}: {e}; {} epoch(s) kept in memory until the disk has room",
                    log.path().display(),
                    log.pending()
                );
            }
            EvalRecord {
                run_id: opts.ipc.run_id,
                epoch: epoch as u32,
                weight_version: record.version,
                episodes: opts.episodes as u32,
                success_rate: r.success_rate,
                mean_final_distance: r.mean_final_distance,
            }
            .encode(&mut bytes);
            match eval_tx.send(&bytes) {
                Ok(()) | Err(TransportError::Shutdown) => {}
                Err(e) => return Err(e.into()),
            }
            evaluated = epoch;
            if log.pending() == 0 {
                spool.done_through(epoch as u32);
            }
            if record.stop {
                return Ok(log.retry().map(|()| ended(evaluated, report))?);
            }
            continue;
        }
        // A stop without a new epoch (the run was interrupted) also ends the evaluator.
        let mut stop = false;
        weights_rx.receive_latest(|b| {
            stop =
                latest.decode_into(b).is_ok() && latest.stop && latest.epoch as usize <= evaluated
        })?;
        if stop {
            return Ok(log.retry().map(|()| ended(evaluated, report))?);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
