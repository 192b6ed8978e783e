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
use transport::ipc::{Receiver, Sender};
use transport::wire::{EvalRecord, WeightsRecord};
use transport::{Ipc, IpcConfig, TransportError};

mod runlog;
pub mod video;
pub use runlog::{tb_dir, RunLog};

/// When a run counts as solved — the one definition the evaluator, `bench solve` and the report
/// use: success over `episodes` deterministic test episodes (100) of one epoch's weights is at
/// least `success` (0.9), and so is the success of the same weights over `confirm` (100) more
/// on seeds no check used. Ten test episodes per epoch are too few to call it (one lucky epoch
/// passes), so an epoch whose own test reaches `success` gets the longer check; and a run
/// checks epoch after epoch until one passes, so the passing check is the luckiest of several
/// and flatters the policy: the confirmation, on fresh episodes, does not. A policy whose true
/// success is 0.85 passes a confirmation of 100 at 0.9 with probability 0.10; one of 0.9, 0.58;
/// one of 0.95, 0.99.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveRule {
    /// 0 = never check.
    pub episodes: usize,
    pub success: f64,
    /// 0 = the check alone.
    pub confirm: usize,
}

impl From<train_config::SolveConfig> for SolveRule {
    fn from(c: train_config::SolveConfig) -> SolveRule {
        SolveRule {
            episodes: c.episodes,
            success: c.success,
            confirm: c.confirm,
        }
    }
}

/// The first test-episode index of a confirmation: far past any epoch's test and check (and
/// `fetchrl eval`'s), so no confirmation episode was seen by a check.
pub const CONFIRM_FROM: usize = 1 << 19;

/// A check, and the confirmation of a passing one.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Checked {
    pub check: EvalResult,
    pub confirm: Option<EvalResult>,
}

impl SolveRule {
    /// Whether an epoch whose own test gave `test` gets the check (until the run is solved).
    pub fn wants_check(&self, already_solved: bool, test: &EvalResult) -> bool {
        !already_solved && self.episodes > 0 && test.success_rate >= self.success
    }

    /// The check of an epoch whose own test gave `test` (the check alone below), and
    /// when it passes, its confirmation: the rule's `confirm` episodes from [`CONFIRM_FROM`],
    /// stopping too once it can no longer pass.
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
    ) -> Checked {
        let check = self.check_only(env, policy, norm, rng, epoch, test, scratch);
        let passed = self.passes(&check, self.episodes);
        let confirm = (passed && self.confirm > 0).then(|| {
            evaluate_episodes(
                env,
                policy,
                norm,
                rng,
                epoch,
                CONFIRM_FROM..CONFIRM_FROM + self.confirm,
                self.failures_allowed(self.confirm),
                scratch,
                &mut |_, _, _| {},
            )
        });
        Checked { check, confirm }
    }

    /// The check alone: the episodes after the epoch's own test, up to the rule's count, with
    /// the same epoch's test seeds; the result over all of them. A check that can no longer pass
    /// stops there (11 failures of 100 at 0.9): a failing check then costs about half, and a
    /// passing one runs in full.
    #[allow(clippy::too_many_arguments)]
    fn check_only(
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

    /// Whether `r` reached the bar over the `count` episodes asked (one that stopped early, with
    /// fewer, did not).
    fn passes(&self, r: &EvalResult, count: usize) -> bool {
        r.episodes >= count && r.success_rate >= self.success
    }

    /// The record of a check and its confirmation, `wall_s` being the run's seconds when they
    /// ended: solved when the check passed and, where the rule asks for one, the confirmation.
    pub fn outcome(&self, c: &Checked, wall_s: f64) -> SolveCheck {
        let checked = self.passes(&c.check, self.episodes);
        let confirmed =
            self.confirm == 0 || c.confirm.is_some_and(|r| self.passes(&r, self.confirm));
        SolveCheck {
            episodes: c.check.episodes,
            success_rate: c.check.success_rate,
            solved: checked && confirmed,
            wall_s,
            confirm: c.confirm.map(|r| run_dir::Confirmation {
                episodes: r.episodes,
                success_rate: r.success_rate,
            }),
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

/// The evaluator's ports to the learner: epochs and the learner's stop in, verdicts out.
///
/// The stop comes two ways. On the weights service a record is read once, so the stop it
/// carries is kept until a newer record says otherwise (a restarted learner). But iceoryx2 hands
/// a record only to subscribers connected before its publisher left, and an evaluator busy with a
/// long solve check can miss a short learner life whole (a restart with `--continue` that is
/// stopped at once): so the learner also leaves its stop in the spool, which counts once this
/// evaluator has heard of nothing newer (a marker left by an earlier life is older than anything
/// the next life sends, and that life removes it).
struct LearnerLink {
    _ipc: Ipc,
    epochs: Receiver,
    verdicts: Sender,
    weights: Receiver,
    spool: transport::EpochSpool,
    latest: WeightsRecord,
    stop_at: Option<usize>,
    /// The newest weight version received on any port; 0 before the first.
    newest: u64,
    marker: WeightsRecord,
}

impl LearnerLink {
    fn open(opts: &EvaluatorOptions, shutdown: Arc<AtomicBool>) -> Result<Self, TransportError> {
        let ipc = Ipc::open("evaluator", opts.ipc)?;
        Ok(LearnerLink {
            epochs: ipc.epoch_weights_subscriber()?,
            verdicts: ipc.eval_sender(shutdown)?,
            weights: ipc.weights_subscriber()?,
            _ipc: ipc,
            spool: transport::EpochSpool::new(&opts.run_dir),
            latest: WeightsRecord::default(),
            stop_at: None,
            newest: 0,
            marker: WeightsRecord::default(),
        })
    }

    /// Notes a record taken from the epochs (queue or spool).
    fn heard(&mut self, version: u64) {
        self.newest = self.newest.max(version);
    }

    /// The epoch the learner stopped at, if its latest word is a stop.
    fn stopped_at(&mut self) -> Result<Option<usize>, TransportError> {
        let (latest, at, newest) = (&mut self.latest, &mut self.stop_at, &mut self.newest);
        self.weights.receive_latest(|b| {
            let ok = latest.decode_into(b).is_ok();
            *at = (ok && latest.stop).then_some(latest.epoch as usize);
            if ok {
                *newest = (*newest).max(latest.version);
            }
        })?;
        if self.stop_at.is_some() || self.newest == 0 {
            return Ok(self.stop_at);
        }
        let marked = self
            .spool
            .stop()
            .is_some_and(|b| self.marker.decode_into(&b).is_ok());
        Ok(
            (marked && self.marker.stop && self.marker.version >= self.newest)
                .then_some(self.marker.epoch as usize),
        )
    }

    /// The stop has ended this evaluator: its record on disk has done its work, and left there
    /// it could end the evaluator of a resumed run that starts before its learner.
    fn stop_taken(&self) {
        let _ = self.spool.clear_stop();
    }

    /// Hands the learner an epoch's verdict, waiting for a learner that is restarting. A learner
    /// that stopped at or after this epoch takes no more verdicts: metrics.jsonl already holds
    /// this one, so the evaluator goes on rather than wait for a receiver that will not come.
    fn send_verdict(&mut self, bytes: &[u8], epoch: usize) -> Result<(), EvaluatorError> {
        loop {
            match self.verdicts.try_send(bytes) {
                Ok(true) | Err(TransportError::Shutdown) => return Ok(()),
                Ok(false) => {}
                Err(e) => return Err(e.into()),
            }
            if self.stopped_at()?.is_some_and(|at| epoch <= at) {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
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
    let mut log = RunLog::open(&opts.run_dir, "evaluator")?;

    let mut norm = Normalizers::new(&shape, &opts.replay);
    let mut policy: Option<Policy> = None;
    let mut record = WeightsRecord::default();
    let mut link = LearnerLink::open(opts, shutdown.clone())?;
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
                link.epochs.receive(decode)?;
            }
        }
        if let Some(e) = bad {
            eprintln!("evaluator: refused a weights record: {e}");
            // A damaged spool file is not read twice; the queue may still bring that epoch.
            spool.done_through(evaluated as u32 + 1);
            continue;
        }
        if pending && record.run_id == opts.ipc.run_id {
            link.heard(record.version);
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
            link.send_verdict(&bytes, epoch)?;
            evaluated = epoch;
            if log.pending() == 0 {
                spool.done_through(epoch as u32);
            }
            if record.stop {
                link.stop_taken();
                return Ok(log.retry().map(|()| ended(evaluated, report))?);
            }
            continue;
        }
        // A stop without a new epoch (the run was interrupted) also ends the evaluator.
        if link.stopped_at()?.is_some_and(|at| at <= evaluated) {
            link.stop_taken();
            return Ok(log.retry().map(|()| ended(evaluated, report))?);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
