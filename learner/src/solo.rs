//! A single-process run's epochs (`fetchrl train --single-process`): the trainer's epochs to the
//! run's last, or to its first passing solve check; each epoch's metrics line, the solved policy
//! when a check passes, checkpoints through the one [`checkpoint::save`], and the process's
//! profile line at the end. What is shown while it runs is the caller's, through [`Progress`].

use std::path::Path;
use std::time::{Duration, Instant};

use evaluator::RunLog;
use run_dir::solved::SolvedAt;
use run_dir::EpochMetrics;

use crate::{checkpoint, Error, Trainer};

/// Whoever shows a single-process run's progress.
pub trait Progress {
    /// After each training episode: `done` of `of` episodes of `epoch`, `elapsed` into it.
    fn episode(&mut self, epoch: usize, done: usize, of: usize, elapsed: Duration);
    /// After each epoch: its line, and the epoch's time.
    fn epoch(&mut self, m: &EpochMetrics, took: Duration);
    /// Something worth saying that does not stop the run (a full disk, say).
    fn note(&mut self, line: &str);
}

/// How a single-process run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SoloEnd {
    /// It trained to its last epoch.
    Finished,
    /// A solve check passed and the run was to stop there.
    Solved { epoch: usize },
    /// It was solved before this process started (and was to stop there).
    SolvedBefore { epoch: usize },
}

/// Trains `trainer` (fresh or restored) in `run` to its last epoch, or with `until_solved` to
/// its first passing solve check.
pub fn run_epochs(
    trainer: &mut Trainer,
    run: &Path,
    until_solved: bool,
    progress: &mut dyn Progress,
) -> Result<SoloEnd, Error> {
    let cfg = trainer.config().clone();
    let mut log = RunLog::open(run, "trainer")?;
    let first = trainer.counters().epoch;
    if let Some(epoch) = log.solved_at() {
        trainer.mark_solved();
        if until_solved {
            // No later epoch gets a check: there is nothing left to stop at.
            return Ok(SoloEnd::SolvedBefore { epoch });
        }
    }
    let born = Instant::now();
    // The last checkpoint written, and the error of the last attempt if it failed.
    let mut saved: (Option<usize>, Option<Error>) = (None, None);
    let mut end = SoloEnd::Finished;
    while trainer.counters().epoch < cfg.epochs {
        let t0 = Instant::now();
        let epoch = trainer.counters().epoch + 1;
        let m = trainer.run_epoch(|i, n| progress.episode(epoch, i, n, t0.elapsed()))?;
        if let Err(e) = log.append(&m, &[]) {
            progress.note(&format!(
                "trainer: {e}; {} epoch(s) kept in memory until the disk has room",
                log.pending()
            ));
        }
        progress.epoch(&m, t0.elapsed());
        let passed = m.solve.filter(|c| c.solved);
        if let Some(c) = passed {
            if let Err(e) = trainer.save_solved_policy(run, &SolvedAt::of(m.epoch, &c)) {
                progress.note(&format!("trainer: saving the solved policy: {e}"));
            }
        }
        let stop = until_solved && passed.is_some();
        if m.epoch % cfg.checkpoint_every == 0 || m.epoch == cfg.epochs || stop {
            // A failure (a full disk) leaves the previous checkpoint intact; training goes on.
            match checkpoint::save(trainer.core(), run, &[]) {
                Ok(()) => saved = (Some(m.epoch), None),
                Err(e) => {
                    let kept = saved
                        .0
                        .map_or("no earlier checkpoint of this session".into(), |ep| {
                            format!("the checkpoint of epoch {ep} is intact")
                        });
                    progress.note(&format!(
                        "trainer: checkpoint at epoch {} failed: {e}; {kept}; training goes on",
                        m.epoch
                    ));
                    saved.1 = Some(e);
                }
            }
        }
        if stop {
            end = SoloEnd::Solved { epoch: m.epoch };
            break;
        }
    }
    let epochs = (first, trainer.counters().epoch);
    trainer.times().life(epochs, born.elapsed()).record(run);
    // The last checkpoint must be on disk: its error ends the run as a failure.
    if let Some(e) = saved.1 {
        return Err(e);
    }
    if log.pending() > 0 {
        log.retry()?;
    }
    Ok(end)
}
