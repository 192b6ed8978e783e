//! `fetchrl sweep`: a grid of runs (task × algorithm × seed), one run directory per cell, each
//! trained by a `fetchrl train` child process and then tested on deterministic episodes
//! (`eval.json`; DDPG and TD3 also with the target actor, `eval-target.json`). Resumable from the
//! files alone: a cell with its tests is done, one with a checkpoint resumes from it, one that
//! failed is reported and the grid goes on.

use std::path::{Path, PathBuf};
use std::process::Child;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use agents::Algo;
use anyhow::{bail, Context, Result};
use clap::Args;
use fetch_env::Task;
use indicatif::{ProgressBar, ProgressStyle};
use run_dir::eval::{self as test_files, EvalReport};
use run_dir::sweep::{cell_name, Cell, CellState, Manifest};
use train_config::{Preset, TrainConfig};

#[derive(Args)]
pub struct SweepArgs {
    /// Tasks, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub tasks: Vec<Task>,
    /// Algorithms, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub algos: Vec<Algo>,
    /// Seeds, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub seeds: Vec<u64>,
    #[arg(long, default_value = "fast")]
    pub preset: Preset,
    /// Epochs per cell (default: the preset's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override any config field in every cell (as `train --set`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// The grid's directory: one run directory per cell, `<task>-<algo>-s<seed>`, and sweep.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Cells trained at once.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Actor processes per cell (default: train's).
    #[arg(long)]
    pub actors: Option<usize>,
    /// Deterministic test episodes of each finished cell (eval.json).
    #[arg(long, default_value_t = 100)]
    pub eval_episodes: usize,
    /// Stop each cell at its first passing solve check (as `train --until-solved`); --epochs
    /// stays the cap for a cell that is never solved.
    #[arg(long)]
    pub until_solved: bool,
    /// Train nothing: resolve every cell's config, compare it with the cell's directory when
    /// there is one, and say which cells are there, of this config, and which are missing; fail
    /// when a directory holds another config (a reproduction command that does not reproduce).
    #[arg(long)]
    pub check: bool,
}

/// What a fresh `fetchrl train` of one cell trains.
pub struct FreshRun<'a> {
    pub task: Task,
    pub algo: Algo,
    pub preset: Preset,
    pub seed: u64,
    pub overrides: &'a [String],
}

impl FreshRun<'_> {
    /// `train` arguments for `epochs` epochs into `dir`.
    pub fn train_args(&self, epochs: &str, dir: &Path) -> Vec<String> {
        let mut a: Vec<String> = vec![
            "train".into(),
            "--task".into(),
            self.task.to_string(),
            "--algo".into(),
            self.algo.to_string(),
            "--preset".into(),
            self.preset.to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--epochs".into(),
            epochs.into(),
            "--out".into(),
            dir.display().to_string(),
        ];
        for o in self.overrides {
            a.extend(["--set".into(), o.clone()]);
        }
        a
    }
}

/// A cell's epochs and tests as its files hold them: what a fresh sweep over the same
/// directory finds. A file there that cannot be read fails the cell, naming it.
fn state_of(run: &Path, algo: Algo, epochs: usize, until_solved: bool) -> CellState {
    match files_of(run, algo, epochs, until_solved) {
        Ok(state) => state,
        Err(e) => CellState::Failed {
            error: e.to_string(),
        },
    }
}

/// A test file's report, none when it is not there yet.
fn test_of(path: &Path) -> Result<Option<EvalReport>, run_dir::Error> {
    match test_files::read(path) {
        Ok(r) => Ok(Some(r)),
        Err(e) if e.is_not_found() => Ok(None),
        Err(e) => Err(e),
    }
}

/// See [`state_of`]. With `until_solved`, a run whose solve check passed is trained whatever its
/// epoch.
fn files_of(
    run: &Path,
    algo: Algo,
    epochs: usize,
    until_solved: bool,
) -> Result<CellState, run_dir::Error> {
    let checkpointed = run_dir::checkpoint::exists(run);
    if let Some(tested) = test_of(&test_files::path(run))? {
        let target = test_of(&test_files::target_path(run))?.map(|t| t.success_rate);
        if algo.has_target_actor() && target.is_none() && checkpointed {
            return Ok(CellState::Tested);
        }
        return Ok(CellState::Done {
            success_rate: tested.success_rate,
            episodes: tested.episodes,
            target_success_rate: target,
        });
    }
    if !checkpointed {
        return Ok(CellState::Pending);
    }
    let logged = run_dir::metrics::read_or_none(run)?;
    let epochs_done = logged.last().map_or(0, |m| m.epoch);
    let solved = run_dir::metrics::solved_at(&logged).is_some();
    Ok(if epochs_done >= epochs || (until_solved && solved) {
        CellState::Trained
    } else {
        CellState::Interrupted { epochs_done }
    })
}

/// The last epoch a run logged (0 when it has none, or none can be read).
fn epochs_logged(run: &Path) -> usize {
    run_dir::metrics::read_or_none(run)
        .ok()
        .and_then(|m| m.last().map(|m| m.epoch))
        .unwrap_or(0)
}

/// Fields that say how a run was carried out rather than what it trains: a sweep may train a
/// cell on to more epochs, on a host with other cores.
pub const HOW_NOT_WHAT: [&str; 5] = [
    "epochs",
    "checkpoint_every",
    "agent.threads",
    "grpc",
    "transport",
];

/// Why a cell's existing run directory is not this sweep's cell: its `config.toml` trains
/// something else (another preset or `--set`). None when it agrees or has no readable config
/// (then resuming it says what is wrong). Taking it would report another grid's result, or
/// resume it with settings the sweep did not ask for.
fn trained_otherwise(dir: &Path, want: &TrainConfig) -> Option<String> {
    let had = run_dir::config::read(dir).ok()?;
    let diff = had.differences(want, &HOW_NOT_WHAT);
    (!diff.is_empty()).then(|| {
        format!(
            "{} holds a run of another config (field: the run's, this sweep's: {}); \
             sweep into another --out, or remove the directory to train the cell anew",
            dir.display(),
            diff.join("; ")
        )
    })
}

/// A cell of the grid as its directory finds it, and the epochs it trains to. A directory that
/// holds a run of another config is a failed cell, never taken for this one.
fn cell_from_files(
    args: &SweepArgs,
    overrides: &[String],
    task: Task,
    algo: Algo,
    seed: u64,
) -> Result<(Cell, usize)> {
    let name = cell_name(task, algo, seed);
    let seeded = [overrides, &[format!("seed={seed}")]].concat();
    let cfg = TrainConfig::resolve_layers(args.preset, task, algo, &[], None, &seeded)
        .with_context(|| format!("the config of cell {name}"))?;
    let target = args.epochs.unwrap_or(cfg.epochs);
    let dir = args.out.join(&name);
    let mut state = state_of(&dir, algo, target, args.until_solved);
    if state != CellState::Pending {
        if let Some(error) = trained_otherwise(&dir, &cfg) {
            state = CellState::Failed { error };
        }
    }
    let cell = Cell {
        name,
        task,
        algo,
        seed,
        state,
        wall_s: 0.0,
    };
    Ok((cell, target))
}

/// One cell's child process: training, then the test episodes.
struct Job {
    cell: usize,
    child: Child,
    stage: Stage,
    started: Instant,
}

#[derive(PartialEq)]
enum Stage {
    Train,
    Eval,
    /// The target actor's test episodes (DDPG, TD3).
    EvalTarget,
}

struct Sweep<'a> {
    args: SweepArgs,
    /// The `fetchrl` binary the cells are trained and tested with.
    fetchrl: &'a Path,
    cells: Vec<Cell>,
    jobs: Vec<Job>,
    /// The epochs a cell trains to (--epochs, else the preset's for the cell).
    targets: Vec<usize>,
    /// The manifest an earlier sweep left in this directory: its cells and commands are kept.
    earlier: Option<Manifest>,
    bar: ProgressBar,
}

impl<'a> Sweep<'a> {
    fn new(args: SweepArgs, fetchrl: &'a Path) -> Result<Sweep<'a>> {
        anyhow::ensure!(args.jobs > 0, "--jobs must be at least 1");
        anyhow::ensure!(args.eval_episodes > 0, "--eval-episodes must be positive");
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        let (mut cells, mut targets) = (Vec::new(), Vec::new());
        // What each cell's `train` resolves: FETCHRL_SET, then --set.
        let mut overrides = train_config::env_overrides();
        overrides.extend(args.overrides.iter().cloned());
        for &task in &args.tasks {
            for &algo in &args.algos {
                for &seed in &args.seeds {
                    let (cell, target) = cell_from_files(&args, &overrides, task, algo, seed)?;
                    cells.push(cell);
                    targets.push(target);
                }
            }
        }
        let earlier = run_dir::sweep::read(&args.out)?;
        let bar = ProgressBar::new(cells.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:20}] {pos}/{len} cells  {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Ok(Sweep {
            args,
            fetchrl,
            cells,
            jobs: Vec::new(),
            targets,
            earlier,
            bar,
        })
    }

    fn dir(&self, cell: usize) -> PathBuf {
        self.args.out.join(&self.cells[cell].name)
    }

    fn write_manifest(&self) -> Result<()> {
        let m = Manifest {
            command: std::env::args().collect(),
            preset: self.args.preset,
            epochs: self.args.epochs,
            overrides: self.args.overrides.clone(),
            cells: self.cells.clone(),
            more_commands: Vec::new(),
        };
        Ok(run_dir::sweep::write(
            &self.args.out,
            &m.over(self.earlier.clone()),
        )?)
    }

    /// The next cell that needs work and has no job.
    fn next_cell(&self) -> Option<usize> {
        (0..self.cells.len()).find(|&i| {
            !self.jobs.iter().any(|j| j.cell == i)
                && matches!(
                    self.cells[i].state,
                    CellState::Pending
                        | CellState::Interrupted { .. }
                        | CellState::Trained
                        | CellState::Tested
                )
        })
    }

    fn start(&mut self, cell: usize) -> Result<()> {
        let dir = self.dir(cell);
        let c = &self.cells[cell];
        let epochs = self.targets[cell].to_string();
        let (args, stage): (Vec<String>, Stage) = match &c.state {
            CellState::Trained => {
                let mut eval = vec![
                    "eval".into(),
                    "--checkpoint".into(),
                    dir.display().to_string(),
                    "--episodes".into(),
                    self.args.eval_episodes.to_string(),
                ];
                // Stopped once solved: the policy that passed, not the weights trained after it.
                if self.args.until_solved && run_dir::solved::path(&dir).is_file() {
                    eval.push("--solved".into());
                }
                (eval, Stage::Eval)
            }
            CellState::Tested => (
                vec![
                    "eval".into(),
                    "--checkpoint".into(),
                    dir.display().to_string(),
                    "--episodes".into(),
                    self.args.eval_episodes.to_string(),
                    "--target".into(),
                ],
                Stage::EvalTarget,
            ),
            CellState::Interrupted { .. } => (
                vec![
                    "train".into(),
                    "--resume".into(),
                    dir.display().to_string(),
                    "--epochs".into(),
                    epochs,
                ],
                Stage::Train,
            ),
            _ => {
                let what = FreshRun {
                    task: c.task,
                    algo: c.algo,
                    preset: self.args.preset,
                    seed: c.seed,
                    overrides: &self.args.overrides,
                };
                (what.train_args(&epochs, &dir), Stage::Train)
            }
        };
        let mut args = args;
        if stage == Stage::Train {
            args.extend(["--quiet".into(), "--json".into()]);
            if self.args.until_solved {
                args.push("--until-solved".into());
            }
            if let Some(n) = self.args.actors {
                args.extend(["--actors".into(), n.to_string()]);
            }
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let child = spawn_child(self.fetchrl, &args, &dir, &stage)?;
        let epochs_done = epochs_logged(&dir);
        if stage == Stage::Train {
            self.cells[cell].state = CellState::Running { epochs_done };
        }
        self.jobs.push(Job {
            cell,
            child,
            stage,
            started: Instant::now(),
        });
        self.write_manifest()
    }

    /// Reaps finished jobs and moves their cells on.
    fn poll(&mut self) -> Result<bool> {
        let mut changed = false;
        let mut i = 0;
        while i < self.jobs.len() {
            let Some(status) = self.jobs[i].child.try_wait()? else {
                let dir = self.dir(self.jobs[i].cell);
                if let CellState::Running { epochs_done } = &mut self.cells[self.jobs[i].cell].state
                {
                    *epochs_done = epochs_logged(&dir);
                }
                i += 1;
                continue;
            };
            let job = self.jobs.swap_remove(i);
            let dir = self.dir(job.cell);
            let cell = &mut self.cells[job.cell];
            cell.wall_s += job.started.elapsed().as_secs_f64();
            cell.state = if status.success() {
                match job.stage {
                    Stage::Train => {
                        let (algo, target) = (cell.algo, self.targets[job.cell]);
                        match state_of(&dir, algo, target, self.args.until_solved) {
                            CellState::Trained => CellState::Trained,
                            s => CellState::Failed {
                                error: format!("train exited cleanly but the cell is {s:?}"),
                            },
                        }
                    }
                    Stage::Eval | Stage::EvalTarget => {
                        let target = self.targets[job.cell];
                        match finish_eval(&dir, &job.stage)? {
                            Some(error) => CellState::Failed { error },
                            None => match state_of(&dir, cell.algo, target, self.args.until_solved)
                            {
                                s @ (CellState::Tested | CellState::Done { .. }) => s,
                                s => CellState::Failed {
                                    error: format!("eval exited cleanly but the cell is {s:?}"),
                                },
                            },
                        }
                    }
                }
            } else {
                let log = dir.join(log_name(&job.stage));
                CellState::Failed {
                    error: format!(
                        "{} {status}; last lines of {}: {}",
                        log_name(&job.stage).trim_end_matches(".log"),
                        log.display(),
                        tail(&log, 3)
                    ),
                }
            };
            if let CellState::Failed { error } = &cell.state {
                say(&self.bar, format!("sweep: {} failed: {error}", cell.name));
            }
            if let CellState::Done {
                success_rate,
                target_success_rate,
                ..
            } = &cell.state
            {
                let target = target_success_rate
                    .map_or(String::new(), |t| format!(" (target actor {t:.2})"));
                say(
                    &self.bar,
                    format!(
                        "sweep: {} done: success {success_rate:.2}{target} over {} test episodes, {:.1} min",
                        cell.name,
                        self.args.eval_episodes,
                        cell.wall_s / 60.0
                    ),
                );
            }
            changed = true;
        }
        if changed {
            self.write_manifest()?;
        }
        Ok(changed)
    }

    fn progress(&self) {
        let finished = self
            .cells
            .iter()
            .filter(|c| matches!(c.state, CellState::Done { .. } | CellState::Failed { .. }))
            .count();
        let failed = self
            .cells
            .iter()
            .filter(|c| matches!(c.state, CellState::Failed { .. }))
            .count();
        let running: Vec<String> = self
            .jobs
            .iter()
            .map(|j| {
                let c = &self.cells[j.cell];
                match (&c.state, &j.stage) {
                    (CellState::Running { epochs_done }, _) => {
                        format!("{} epoch {epochs_done}/{}", c.name, self.targets[j.cell])
                    }
                    _ => format!("{} testing", c.name),
                }
            })
            .collect();
        self.bar.set_position(finished as u64);
        self.bar.set_message(format!(
            "{}{}",
            running.join(", "),
            if failed > 0 {
                format!("  ({failed} failed)")
            } else {
                String::new()
            }
        ));
    }

    /// SIGTERM to every child (a training child checkpoints and stops its roles), then waits.
    fn stop_children(&mut self) {
        for j in &self.jobs {
            // SAFETY: kill(2) on our own child's pid; no memory is touched.
            unsafe {
                libc::kill(j.child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
        for j in &mut self.jobs {
            let _ = j.child.wait();
        }
        self.jobs.clear();
    }
}

/// A line above the progress bar, or on stderr when there is no bar (not a terminal).
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

fn log_name(stage: &Stage) -> &'static str {
    match stage {
        Stage::Train => "sweep-train.log",
        Stage::Eval => "sweep-eval.log",
        Stage::EvalTarget => "sweep-eval-target.log",
    }
}

/// Where an eval stage's report lands once it parses (its output is written beside it first).
fn eval_file(stage: &Stage) -> &'static str {
    match stage {
        Stage::EvalTarget => test_files::TARGET_FILE,
        _ => test_files::FILE,
    }
}

/// Starts `fetchrl ARGS` for a cell: stderr to the cell's log, stdout to a file beside it.
fn spawn_child(fetchrl: &Path, args: &[String], dir: &Path, stage: &Stage) -> Result<Child> {
    let log = dir.join(log_name(stage));
    let out_path = match stage {
        Stage::Train => dir.join("sweep-train.json"),
        Stage::Eval | Stage::EvalTarget => dir.join(format!("{}.out", eval_file(stage))),
    };
    Ok(learner::local::spawn_fetchrl(
        fetchrl, args, &out_path, &log,
    )?)
}

/// Keeps a finished eval's report as the cell's test file once it parses; else the cell's
/// error: what it printed.
fn finish_eval(dir: &Path, stage: &Stage) -> Result<Option<String>> {
    let name = eval_file(stage);
    let out = dir.join(format!("{name}.out"));
    let text =
        std::fs::read_to_string(&out).with_context(|| format!("reading {}", out.display()))?;
    let report = match EvalReport::from_output(&text, &out) {
        Ok(r) => r,
        Err(e) => return Ok(Some(e.to_string())),
    };
    test_files::write(&dir.join(name), &report)?;
    std::fs::remove_file(&out).with_context(|| format!("removing {}", out.display()))?;
    Ok(None)
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let v: Vec<&str> = text.lines().collect();
    v[v.len().saturating_sub(lines)..].join(" | ")
}

/// `--check`: the grid's cells against the directories in `--out`, nothing trained or written.
fn check(args: &SweepArgs) -> Result<()> {
    let mut overrides = train_config::env_overrides();
    overrides.extend(args.overrides.iter().cloned());
    let (mut present, mut missing, mut other) = (0, Vec::new(), Vec::new());
    for &task in &args.tasks {
        for &algo in &args.algos {
            for &seed in &args.seeds {
                let name = cell_name(task, algo, seed);
                let seeded = [overrides.as_slice(), &[format!("seed={seed}")]].concat();
                let cfg = TrainConfig::resolve_layers(args.preset, task, algo, &[], None, &seeded)
                    .with_context(|| format!("the config of cell {name}"))?;
                let dir = args.out.join(&name);
                if !run_dir::config::path(&dir).is_file() {
                    missing.push(name);
                } else if let Some(why) = trained_otherwise(&dir, &cfg) {
                    other.push(why);
                } else {
                    present += 1;
                }
            }
        }
    }
    println!(
        "sweep --check: {present} cells of this config in {}, {} missing{}",
        args.out.display(),
        missing.len(),
        if missing.is_empty() {
            String::new()
        } else {
            format!(" ({})", missing.join(", "))
        }
    );
    anyhow::ensure!(other.is_empty(), "{}", other.join("\n"));
    Ok(())
}

/// Runs the grid of `args`, training and testing each cell with the `fetchrl` binary.
pub fn run(args: SweepArgs, fetchrl: &Path) -> Result<()> {
    if args.check {
        return check(&args);
    }
    let shutdown = learner::local::shutdown_flag()?;
    let mut sweep = Sweep::new(args, fetchrl)?;
    let done_before = sweep
        .cells
        .iter()
        .filter(|c| matches!(c.state, CellState::Done { .. }))
        .count();
    eprintln!(
        "sweep: {} cells in {} ({done_before} done already), {} at a time",
        sweep.cells.len(),
        sweep.args.out.display(),
        sweep.args.jobs
    );
    for c in &sweep.cells {
        if let CellState::Failed { error } = &c.state {
            eprintln!("sweep: {} failed: {error}", c.name);
        }
    }
    sweep.write_manifest()?;
    loop {
        if shutdown.load(Ordering::Relaxed) {
            say(
                &sweep.bar,
                "sweep: stopping: the running cells checkpoint and stop".into(),
            );
            sweep.stop_children();
            for c in &mut sweep.cells {
                if let CellState::Running { epochs_done } = c.state {
                    c.state = CellState::Interrupted { epochs_done };
                }
            }
            sweep.write_manifest()?;
            bail!("interrupted; run the same command again to resume");
        }
        while sweep.jobs.len() < sweep.args.jobs {
            match sweep.next_cell() {
                Some(cell) => sweep.start(cell)?,
                None => break,
            }
        }
        if sweep.jobs.is_empty() {
            break;
        }
        sweep.poll()?;
        sweep.progress();
        std::thread::sleep(Duration::from_millis(500));
    }
    sweep.bar.finish_and_clear();
    let failed: Vec<&Cell> = sweep
        .cells
        .iter()
        .filter(|c| matches!(c.state, CellState::Failed { .. }))
        .collect();
    for c in &sweep.cells {
        let what = match &c.state {
            CellState::Done {
                success_rate,
                episodes,
                target_success_rate,
            } => format!(
                "success {success_rate:.2}{} over {episodes} test episodes",
                target_success_rate.map_or(String::new(), |t| format!(", target actor {t:.2}"))
            ),
            CellState::Failed { error } => format!("FAILED: {error}"),
            s => format!("{s:?}"),
        };
        eprintln!("  {:<28} {what}", c.name);
    }
    eprintln!(
        "sweep: {} of {} cells done; manifest {}; next: fetchrl report {} --out REPORT_DIR",
        sweep.cells.len() - failed.len(),
        sweep.cells.len(),
        run_dir::sweep::path(&sweep.args.out).display(),
        sweep.args.out.display()
    );
    if !failed.is_empty() {
        bail!(
            "{} cell(s) failed: {} (each one's error above; a rerun retries them)",
            failed.len(),
            failed
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epoch_line(epoch: usize, solved: Option<bool>) -> String {
        let solve = solved.map_or(String::new(), |s| {
            format!(r#","solve":{{"episodes":100,"success_rate":0.9,"solved":{s},"wall_s":1.0}}"#)
        });
        format!(
            r#"{{"epoch":{epoch},"success_rate":0.9,"mean_final_distance":0.01,"env_steps":100,"episodes":2,"updates":10,"wall_s":1.0,"critic_loss":0.1,"actor_loss":0.1,"q_mean":-1.0,"alpha":null,"weight_version":3{solve}}}"#
        )
    }

    fn run_with(lines: &[String]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "fetchrl-sweep-state-{}-{}",
            std::process::id(),
            lines.len()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(run_dir::checkpoint::dir_of(&dir)).unwrap();
        std::fs::write(run_dir::checkpoint::dir_of(&dir).join("state.json"), "{}").unwrap();
        std::fs::write(dir.join("metrics.jsonl"), lines.join("\n") + "\n").unwrap();
        dir
    }

    #[test]
    fn a_solved_cell_is_trained_before_its_last_epoch_only_with_until_solved() {
        let failed = run_with(&[epoch_line(1, None), epoch_line(2, Some(false))]);
        let solved = run_with(&[
            epoch_line(1, None),
            epoch_line(2, Some(false)),
            epoch_line(3, Some(true)),
        ]);
        assert_eq!(epochs_logged(&solved), 3);
        assert_eq!(
            state_of(&solved, Algo::Sac, 10, false),
            CellState::Interrupted { epochs_done: 3 }
        );
        assert_eq!(state_of(&solved, Algo::Sac, 10, true), CellState::Trained);
        assert_eq!(
            state_of(&failed, Algo::Sac, 10, true),
            CellState::Interrupted { epochs_done: 2 }
        );
        assert_eq!(state_of(&failed, Algo::Sac, 2, false), CellState::Trained);
        for d in [failed, solved] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn a_tested_ddpg_cell_is_done_once_its_target_actor_is_tested_or_its_checkpoint_is_gone() {
        // Four lines: a directory of its own beside the other test's (named by the line count).
        let lines: Vec<String> = (1..=4).map(|e| epoch_line(e, None)).collect();
        let dir = run_with(&lines);
        let eval = |success: f64| {
            format!(
                r#"{{"task":"push","algo":"ddpg","epoch":4,"episodes":100,"success_rate":{success},"mean_final_distance":0.01}}"#
            )
        };
        std::fs::write(dir.join("eval.json"), eval(0.8)).unwrap();
        assert_eq!(state_of(&dir, Algo::Ddpg, 4, false), CellState::Tested);
        let sac = state_of(&dir, Algo::Sac, 4, false);
        assert!(
            matches!(
                sac,
                CellState::Done {
                    target_success_rate: None,
                    ..
                }
            ),
            "{sac:?}"
        );
        std::fs::write(test_files::target_path(&dir), eval(0.7)).unwrap();
        let done = CellState::Done {
            success_rate: 0.8,
            episodes: 100,
            target_success_rate: Some(0.7),
        };
        assert_eq!(state_of(&dir, Algo::Td3, 4, false), done);
        std::fs::remove_file(test_files::target_path(&dir)).unwrap();
        std::fs::remove_dir_all(run_dir::checkpoint::dir_of(&dir)).unwrap();
        let kept = state_of(&dir, Algo::Ddpg, 4, false);
        assert!(
            matches!(
                kept,
                CellState::Done {
                    target_success_rate: None,
                    ..
                }
            ),
            "{kept:?}"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
