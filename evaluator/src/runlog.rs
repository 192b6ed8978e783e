//! The run's per-epoch record: one line of `metrics.jsonl` per epoch, and the same values as
//! TensorBoard scalars under `tb/` (step = env steps), so `tensorboard --logdir runs/` shows runs
//! side by side. Written by whichever process evaluates: the evaluator, or the single-process
//! trainer.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use run_dir::metrics::{self, EpochMetrics, MetricsWriter};
use tfevents::EventWriter;
use transport::wire::ActorEpisodes;

/// The TensorBoard directory of a run directory.
pub fn tb_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("tb")
}

pub struct RunLog {
    metrics: MetricsWriter,
    /// None once TensorBoard writing failed: training goes on without it (said once on stderr).
    tb: Option<EventWriter>,
    /// The last epoch written (from the file on open), for rates and for skipping epochs.
    last: Option<EpochMetrics>,
    /// The first epoch whose solve check passed (from the file on open): no check after it.
    solved_at: Option<usize>,
}

impl RunLog {
    /// Opens `run_dir/metrics.jsonl` for appending and a new event file under `run_dir/tb`;
    /// `writer` names the process in the event file's name. A line of the file that does not
    /// parse is an error naming it.
    pub fn open(run_dir: &Path, writer: &str) -> Result<Self, run_dir::Error> {
        let logged = metrics::read_or_none(run_dir)?;
        let solved_at = metrics::solved_at(&logged).map(|m| m.epoch);
        let last = logged.into_iter().last();
        let metrics = MetricsWriter::open(run_dir)?;
        let tb = EventWriter::create(&tb_dir(run_dir), writer)
            .map_err(|e| eprintln!("{writer}: no TensorBoard log: {e}"))
            .ok();
        Ok(RunLog {
            metrics,
            tb,
            last,
            solved_at,
        })
    }

    pub fn path(&self) -> &Path {
        self.metrics.path()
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
    pub fn append(
        &mut self,
        m: &EpochMetrics,
        actors: &[ActorEpisodes],
    ) -> Result<(), run_dir::Error> {
        let written = self.metrics.append(m);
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
        self.metrics.pending()
    }

    /// Tries once more to write the lines a full disk held back (before a process exits).
    pub fn retry(&mut self) -> Result<(), run_dir::Error> {
        self.metrics.retry()
    }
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
        if let Some(k) = c.confirm {
            values.push(("eval/solve_confirm_success_rate".into(), k.success_rate));
        }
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
