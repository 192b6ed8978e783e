//! `metrics.jsonl`: one line per epoch, the same for single- and multi-process runs, appended by
//! whoever scores the epoch (the evaluator, or the single-process trainer).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::Error;

pub const FILE: &str = "metrics.jsonl";

pub fn path(run: &Path) -> PathBuf {
    run.join(FILE)
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    /// Fraction of deterministic test episodes successful at their last step.
    pub success_rate: f64,
    /// Mean achieved-to-desired distance at the end of the test episodes.
    pub mean_final_distance: f64,
    /// Training env steps so far (test episodes not counted).
    pub env_steps: u64,
    pub episodes: u64,
    pub updates: u64,
    /// Seconds since the run started (resumes continue the clock).
    pub wall_s: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_mean: f64,
    /// SAC's entropy temperature, else null.
    pub alpha: Option<f64>,
    /// Version of the weights evaluated (multi-process runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_version: Option<u64>,
    /// Mean gradient updates between the weights the epoch's training episodes were acted with
    /// and their storage (multi-process runs; a synchronous loop has none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_lag: Option<f64>,
    /// The check behind "solved", on the epochs whose own test reached the threshold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solve: Option<SolveCheck>,
}

/// The outcome of a solve check (in `metrics.jsonl` as `"solve"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolveCheck {
    /// Test episodes of the check: the epoch's own and as many more as the rule asks, or fewer
    /// when it stopped once it could no longer pass.
    pub episodes: usize,
    pub success_rate: f64,
    /// The check passed and, where the rule asks for one, so did its confirmation.
    pub solved: bool,
    /// The run's seconds when the check (and its confirmation) ended: its time counts toward
    /// time to solve.
    pub wall_s: f64,
    /// The confirmation of a passing check: test episodes of the same weights on seeds no check
    /// or test used. Absent where the check failed or the rule asks for none (and in runs
    /// before confirmations, whose `solved` is the check's alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm: Option<Confirmation>,
}

/// Test episodes that confirm a passing solve check, and their success.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Confirmation {
    /// As many as the rule asks, or fewer when it stopped once it could no longer pass.
    pub episodes: usize,
    pub success_rate: f64,
}

/// The run's epochs. A missing file is an error (see [`read_or_none`]).
pub fn read(run: &Path) -> Result<Vec<EpochMetrics>, Error> {
    crate::read_lines(&path(run))
}

/// The run's epochs, none when it has no `metrics.jsonl` yet.
pub fn read_or_none(run: &Path) -> Result<Vec<EpochMetrics>, Error> {
    crate::read_lines_or_none(&path(run))
}

/// The first epoch whose solve check passed: the one definition of when a run was solved.
pub fn solved_at(epochs: &[EpochMetrics]) -> Option<&EpochMetrics> {
    epochs.iter().find(|m| m.solve.is_some_and(|c| c.solved))
}

/// A fresh run's empty `metrics.jsonl` (an earlier run's lines in the directory are gone).
pub fn start(run: &Path) -> Result<(), Error> {
    std::fs::write(path(run), "").map_err(Error::io(&path(run)))
}

/// Appends epochs to `metrics.jsonl`, keeping what a full disk refused for the next append: the
/// epoch is not lost, and the file only ever holds whole lines.
pub struct MetricsWriter {
    path: PathBuf,
    file: File,
    /// Lines not yet in the file, written in order at the next append.
    pending: Vec<String>,
    /// The file's length after its last whole line: a line cut short by a full disk is cut
    /// back to here.
    good_len: u64,
}

impl MetricsWriter {
    /// Opens the run's `metrics.jsonl` for appending (made when missing).
    pub fn open(run: &Path) -> Result<MetricsWriter, Error> {
        let path = path(run);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(Error::io(&path))?;
        let good_len = file.metadata().map_err(Error::io(&path))?.len();
        Ok(MetricsWriter {
            path,
            file,
            pending: Vec::new(),
            good_len,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends the epoch's line (after any the disk refused before). On an error the line is
    /// kept: it is written, in order, at the next append or [`MetricsWriter::retry`].
    pub fn append(&mut self, m: &EpochMetrics) -> Result<(), Error> {
        let text = serde_json::to_string(m).map_err(|e| Error::bad(&self.path, e.to_string()))?;
        self.pending.push(format!("{text}\n"));
        self.flush_pending()
    }

    /// Lines waiting for the disk.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Tries once more to write the lines a full disk held back (before a process exits).
    pub fn retry(&mut self) -> Result<(), Error> {
        self.flush_pending()
    }

    fn flush_pending(&mut self) -> Result<(), Error> {
        while let Some(line) = self.pending.first() {
            if let Err(e) = self
                .file
                .write_all(line.as_bytes())
                .and_then(|()| self.file.flush())
            {
                // Appends go to the end whatever the offset: cutting back is enough.
                let _ = self.file.set_len(self.good_len);
                return Err(Error::io(&self.path)(e));
            }
            self.good_len += line.len() as u64;
            self.pending.remove(0);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn epoch(epoch: usize, solved: Option<bool>) -> EpochMetrics {
        EpochMetrics {
            epoch,
            success_rate: 0.5,
            mean_final_distance: 0.1,
            env_steps: 50 * epoch as u64,
            episodes: epoch as u64,
            updates: 10,
            wall_s: epoch as f64,
            critic_loss: 0.1,
            actor_loss: 0.2,
            q_mean: -1.0,
            alpha: None,
            weight_version: None,
            policy_lag: None,
            solve: solved.map(|solved| SolveCheck {
                episodes: 100,
                success_rate: 0.9,
                solved,
                wall_s: epoch as f64,
                confirm: None,
            }),
        }
    }

    #[test]
    fn epochs_written_are_read_back_and_the_first_passing_check_is_the_solve() {
        let run = crate::scratch("metrics");
        assert!(read(&run).unwrap_err().is_not_found());
        assert!(read_or_none(&run).unwrap().is_empty());
        start(&run).unwrap();
        let mut w = MetricsWriter::open(&run).unwrap();
        let lines = [
            epoch(1, None),
            epoch(2, Some(false)),
            epoch(3, Some(true)),
            epoch(4, Some(true)),
        ];
        for m in &lines {
            w.append(m).unwrap();
        }
        let back = read(&run).unwrap();
        assert_eq!(back, lines);
        assert_eq!(solved_at(&back).map(|m| m.epoch), Some(3));
        std::fs::remove_dir_all(run).unwrap();
    }
}
