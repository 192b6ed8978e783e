//! The run's per-epoch record: one line of `metrics.jsonl` per epoch, and the same values as
//! TensorBoard scalars under `tb/` (step = env steps), so `tensorboard --logdir runs/` shows runs
//! side by side. Written by whichever process evaluates: the evaluator, or the single-process
//! trainer.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use tfevents::EventWriter;
use transport::wire::ActorEpisodes;

use crate::EpochMetrics;

/// The TensorBoard directory of a run directory.
pub fn tb_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("tb")
}

pub struct RunLog {
    path: PathBuf,
    jsonl: File,
    /// None once TensorBoard writing failed: training goes on without it (said once on stderr).
    tb: Option<EventWriter>,
    /// The last epoch written (from the file on open), for rates and for skipping epochs.
    last: Option<EpochMetrics>,
    /// The first epoch whose solve check passed (from the file on open): no check after it.
    solved_at: Option<usize>,
    /// Lines not yet in the file (a full disk): written, in order, at the next append.
    pending: Vec<String>,
    /// The file's length after its last whole line: a line cut short by a full disk is cut
    /// back to here, so the file only ever holds whole lines.
    good_len: u64,
}

impl RunLog {
    /// Opens `run_dir/metrics.jsonl` for appending and a new event file under `run_dir/tb`;
    /// `writer` names the process in the event file's name.
    pub fn open(run_dir: &Path, writer: &str) -> std::io::Result<Self> {
        let path = run_dir.join("metrics.jsonl");
        let logged: Vec<EpochMetrics> = std::fs::read_to_string(&path)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<EpochMetrics>(l).ok())
            .collect();
        let solved_at = solved_at(&logged);
        let last = logged.into_iter().last();
        let jsonl = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        let good_len = jsonl.metadata()?.len();
        let tb = EventWriter::create(&tb_dir(run_dir), writer)
            .map_err(|e| eprintln!("{writer}: no TensorBoard log: {e}"))
            .ok();
        Ok(RunLog {
            path,
            jsonl,
            tb,
            last,
            solved_at,
            pending: Vec::new(),
            good_len,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The first epoch whose solve check passed, if one has.
    pub fn solved_at(&self) -> Option<usize> {
        self.solved_at
    }

    /// The last epoch in `metrics.jsonl` (0 for a fresh run).
    pub fn last_epoch(&self) -> usize {
        self.last.as_ref().map_or(0, |m| m.epoch)
    }

    /// Appends the epoch's line and its scalars; `actors` are the episodes each actor delivered
    /// (empty in a single-process run).
    ///
    /// A line that cannot be written (a full disk) is kept and written before the next one: the
    /// error is returned (to be said), the epoch is not lost, and the file never holds half a line.
    pub fn append(&mut self, m: &EpochMetrics, actors: &[ActorEpisodes]) -> std::io::Result<()> {
        let text = serde_json::to_string(m).expect("metrics serialise");
        self.pending.push(format!("{text}\n"));
        let written = self.flush_pending();
        if let Some(tb) = &mut self.tb {
            if let Err(e) = write_scalars(tb, m, self.last.as_ref(), actors) {
                eprintln!("TensorBoard log stopped: {e}");
                self.tb = None;
            }
        }
        if m.solve.is_some_and(|c| c.solved) {
            self.solved_at.get_or_insert(m.epoch);
        }
        self.last = Some(m.clone());
        written
    }

    /// Lines waiting for the disk.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Tries once more to write the lines a full disk held back (before a process exits).
    pub fn retry(&mut self) -> std::io::Result<()> {
        self.flush_pending()
    }

    fn flush_pending(&mut self) -> std::io::Result<()> {
        while let Some(line) = self.pending.first() {
            if let Err(e) = self
                .jsonl
                .write_all(line.as_bytes())
                .and_then(|()| self.jsonl.flush())
            {
                // Appends go to the end whatever the offset: cutting back is enough.
                let _ = self.jsonl.set_len(self.good_len);
                return Err(e);
            }
            self.good_len += line.len() as u64;
            self.pending.remove(0);
        }
        Ok(())
    }
}

/// The first epoch of `epochs` whose solve check passed.
fn solved_at(epochs: &[EpochMetrics]) -> Option<usize> {
    epochs
        .iter()
        .find(|m| m.solve.is_some_and(|c| c.solved))
        .map(|m| m.epoch)
}

/// The epoch's scalars, tagged as CleanRL does (`charts/`, `losses/`), in one event.
fn write_scalars(
    tb: &mut EventWriter,
    m: &EpochMetrics,
    prev: Option<&EpochMetrics>,
    actors: &[ActorEpisodes],
) -> Result<(), tfevents::Error> {
    let (steps0, updates0, wall0) =
        prev.map_or((0, 0, 0.0), |p| (p.env_steps, p.updates, p.wall_s));
    let dt = (m.wall_s - wall0).max(1e-9);
    let mut values: Vec<(String, f64)> = vec![
        ("eval/success_rate".into(), m.success_rate),
        ("eval/mean_final_distance".into(), m.mean_final_distance),
        ("losses/critic_loss".into(), m.critic_loss),
        ("losses/actor_loss".into(), m.actor_loss),
        ("losses/q_mean".into(), m.q_mean),
        ("charts/epoch".into(), m.epoch as f64),
        ("charts/episodes".into(), m.episodes as f64),
        ("charts/updates".into(), m.updates as f64),
        (
            "charts/env_steps_per_s".into(),
            m.env_steps.saturating_sub(steps0) as f64 / dt,
        ),
        (
            "charts/updates_per_s".into(),
            m.updates.saturating_sub(updates0) as f64 / dt,
        ),
    ];
    if let Some(a) = m.alpha {
        values.push(("losses/alpha".into(), a));
    }
    if let Some(lag) = m.policy_lag {
        values.push(("charts/policy_lag".into(), lag));
    }
    if let Some(c) = m.solve {
        values.push(("eval/solve_check_success_rate".into(), c.success_rate));
    }
    for a in actors {
        values.push((format!("actors/{}/episodes", a.actor_id), a.episodes as f64));
    }
    let tagged: Vec<(&str, f64)> = values.iter().map(|(t, v)| (t.as_str(), *v)).collect();
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    tb.scalars(m.env_steps as i64, now, &tagged)?;
    tb.flush()
}
