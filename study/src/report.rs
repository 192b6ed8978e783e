//! `fetchrl report`: what the seed study shows (its Figures 2–6 and Table 1), drawn from our runs
//! with the study's own numbers beside ours: success against epoch per task (median over seeds,
//! min–max band), time per epoch, total training time, and a results table — Markdown, CSV,
//! PNG, SVG and an index.html that shows them all.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use agents::Algo;
use anyhow::{bail, Context, Result};
use clap::Args;
use fetch_env::Task;
use run_dir::EpochMetrics;
use train_config::{Preset, TrainConfig};

pub use crate::median;

mod figures;
pub mod study;

#[derive(Args)]
pub struct ReportArgs {
    /// Run directories, or directories of them (a sweep's --out); with --summary, the results
    /// directory.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Where the report goes (created).
    #[arg(long, required_unless_present = "summary")]
    pub out: Option<PathBuf>,
    /// Print the generated tables of the README files from the committed results instead
    /// (`fetchrl report --summary results`).
    #[arg(long)]
    pub summary: bool,
    /// With --summary: write them into these files, between their `<!-- generated: NAME -->`
    /// and `<!-- end: NAME -->` markers.
    #[arg(long, requires = "summary", num_args = 1..)]
    pub write: Vec<PathBuf>,
    /// With --summary: fail, naming them, when these files' generated tables differ from what
    /// the results give.
    #[arg(long, requires = "summary", num_args = 1.., conflicts_with = "write")]
    pub check: Vec<PathBuf>,
    /// Runs timed on a quiet machine (e.g. a short `fetchrl sweep --epochs 5`): time per epoch
    /// comes from these. Without it, from the runs themselves (marked as such).
    #[arg(long)]
    pub timings: Vec<PathBuf>,
}

/// One run directory.
pub struct Run {
    pub dir: PathBuf,
    pub cfg: TrainConfig,
    pub epochs: Vec<EpochMetrics>,
    /// Success over the deterministic test episodes of eval.json, and how many.
    pub eval: Option<(f64, usize)>,
    /// The same of the target actor (eval-target.json; DDPG and TD3 cells of a sweep).
    pub target_eval: Option<f64>,
}

impl Run {
    fn load(dir: &Path) -> Result<Run> {
        let read = |path: &Path| match run_dir::eval::read(path) {
            Ok(r) => Ok(Some((r.success_rate, r.episodes))),
            Err(e) if e.is_not_found() => Ok(None),
            Err(e) => Err(e),
        };
        Ok(Run {
            dir: dir.to_path_buf(),
            cfg: run_dir::config::read(dir)?,
            epochs: run_dir::metrics::read(dir)?,
            eval: read(&run_dir::eval::path(dir))?,
            target_eval: read(&run_dir::eval::target_path(dir))?.map(|t| t.0),
        })
    }

    /// The first epoch whose trailing 5-epoch mean success is at least `level`.
    pub fn first_mean_at_least(&self, level: f64) -> Option<usize> {
        self.epochs.windows(5).find_map(|w| {
            let mean = w.iter().map(|m| m.success_rate).sum::<f64>() / 5.0;
            (mean >= level).then(|| w[4].epoch)
        })
    }

    /// Median seconds per epoch (epoch-to-epoch wall time, the first epoch left out: it holds
    /// the start-up).
    pub fn epoch_seconds(&self) -> Option<f64> {
        let mut d: Vec<f64> = self
            .epochs
            .windows(2)
            .map(|w| w[1].wall_s - w[0].wall_s)
            .filter(|d| *d > 0.0)
            .collect();
        median(&mut d)
    }
}

/// The runs under `paths`: each path a run directory (has metrics.jsonl) or a directory of them.
fn discover(paths: &[PathBuf]) -> Result<Vec<Run>> {
    let mut runs = Vec::new();
    for p in paths {
        if run_dir::metrics::path(p).is_file() {
            runs.push(Run::load(p)?);
            continue;
        }
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(p)
            .with_context(|| format!("reading {}", p.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|d| run_dir::metrics::path(d).is_file() && run_dir::config::path(d).is_file())
            .collect();
        dirs.sort();
        if dirs.is_empty() {
            bail!(
                "{}: neither a run directory (metrics.jsonl) nor a directory of runs",
                p.display()
            );
        }
        for d in dirs {
            runs.push(Run::load(&d)?);
        }
    }
    Ok(runs)
}

/// What a group's runs were trained with: the preset, and where a run departs from that preset's
/// own settings for its task and algorithm (today's `TrainConfig::preset`), each departure —
/// grasped starts, the return horizon, relabelled goals per real one, energy-prioritised replay,
/// the networks, the share of the batch the actor's loss takes, the updates' count and batch —
/// so runs that differ in any never share a row or a curve, and a grid of today's defaults is
/// one setup whatever the preset does on each task.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Setup {
    pub preset: Preset,
    /// `grasped_starts` in thousandths (a share in [0, 1] as an orderable key).
    grasped_permille: Option<u16>,
    n_step: Option<usize>,
    replay_k: Option<usize>,
    /// With energy-prioritised replay (EBP): its clip and temperature in thousandths.
    energy: Option<(u32, u32)>,
    hidden: Option<Vec<usize>>,
    /// `agent.actor_batch_fraction` in thousandths.
    actor_batch_permille: Option<u16>,
    updates_per_episode: Option<usize>,
    batch_size: Option<usize>,
}

impl Setup {
    pub fn of(cfg: &TrainConfig) -> Self {
        let preset = TrainConfig::preset(cfg.preset, cfg.task, cfg.agent.algo);
        fn unless<T: PartialEq>(v: T, own: T) -> Option<T> {
            (v != own).then_some(v)
        }
        let permille = |x: f64| (x * 1000.0).round() as u16;
        Setup {
            preset: cfg.preset,
            grasped_permille: unless(
                permille(cfg.grasped_starts),
                permille(preset.grasped_starts),
            ),
            n_step: unless(cfg.replay.n_step, preset.replay.n_step),
            replay_k: unless(cfg.replay.replay_k, preset.replay.replay_k),
            energy: cfg.replay.energy_priority().map(|p| {
                let permille = |x: f64| (x * 1000.0).round() as u32;
                (permille(p.clip), permille(p.temperature))
            }),
            hidden: unless(cfg.agent.hidden.clone(), preset.agent.hidden),
            actor_batch_permille: unless(
                permille(cfg.agent.actor_batch_fraction),
                permille(preset.agent.actor_batch_fraction),
            ),
            updates_per_episode: unless(cfg.updates_per_episode, preset.updates_per_episode),
            batch_size: unless(cfg.agent.batch_size, preset.agent.batch_size),
        }
    }

    /// The name in figure files: `fast`, `fast-grasped500`, `fast-grasped500-n3`,
    /// `fast-n3-k8`, `fast-n3-h128-128-128`, `fast-u10-b256`.
    pub fn slug(&self) -> String {
        let mut s = self.preset.to_string();
        if let Some(g) = self.grasped_permille {
            s += &format!("-grasped{g}");
        }
        if let Some(n) = self.n_step {
            s += &format!("-n{n}");
        }
        if let Some(k) = self.replay_k {
            s += &format!("-k{k}");
        }
        if let Some((clip, temperature)) = self.energy {
            s += &format!("-ebp{clip}-{temperature}");
        }
        if let Some(h) = &self.hidden {
            s += &format!("-h{}", join(h, "-"));
        }
        if let Some(f) = self.actor_batch_permille {
            s += &format!("-actor{f}");
        }
        if let Some(u) = self.updates_per_episode {
            s += &format!("-u{u}");
        }
        if let Some(b) = self.batch_size {
            s += &format!("-b{b}");
        }
        s
    }

    /// The name in captions: `fast preset`, `fast preset, grasped starts 0.5, 3-step returns`.
    pub fn title(&self) -> String {
        format!("{} preset{}", self.preset, self.qualifiers())
    }

    /// What sets this setup apart from its preset's plain runs: `, grasped starts 0.5`,
    /// `, 3 × 128 networks`.
    fn qualifiers(&self) -> String {
        let mut s = String::new();
        match self.grasped_permille {
            Some(0) => s += ", no grasped starts",
            Some(g) => s += &format!(", grasped starts {}", f64::from(g) / 1000.0),
            None => {}
        }
        if let Some(n) = self.n_step {
            s += &format!(", {n}-step returns");
        }
        if let Some(k) = self.replay_k {
            s += &format!(", {k} relabelled goals per real one");
        }
        if let Some((clip, temperature)) = self.energy {
            s += &format!(
                ", energy-prioritised replay (clip {}, temperature {})",
                f64::from(clip) / 1000.0,
                f64::from(temperature) / 1000.0
            );
        }
        if let Some(h) = &self.hidden {
            s += &format!(", {} networks", widths(h));
        }
        match self.actor_batch_permille {
            Some(1000) => s += ", the actor's loss on the whole batch",
            Some(f) => {
                s += &format!(
                    ", the actor's loss on {} of the batch",
                    f64::from(f) / 1000.0
                )
            }
            None => {}
        }
        if let Some(u) = self.updates_per_episode {
            s += &format!(", {u} updates per episode");
        }
        if let Some(b) = self.batch_size {
            s += &format!(", batches of {b}");
        }
        s
    }
}

fn join(widths: &[usize], sep: &str) -> String {
    let w: Vec<String> = widths.iter().map(usize::to_string).collect();
    w.join(sep)
}

/// `3 × 128` where every layer is as wide, else `400-300`.
fn widths(h: &[usize]) -> String {
    match h {
        [first, rest @ ..] if rest.iter().all(|w| w == first) => format!("{} × {first}", h.len()),
        _ => join(h, "-"),
    }
}

impl std::fmt::Display for Setup {
    /// `fast`, or `fast, grasped starts 0.5, 3-step returns`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}{}", self.preset, self.qualifiers())
    }
}

/// Runs of one setup, task and algorithm (its seeds).
pub type Groups<'a> = BTreeMap<(Setup, Task, Algo), Vec<&'a Run>>;

fn group(runs: &[Run]) -> Groups<'_> {
    let mut g: Groups = BTreeMap::new();
    for r in runs.iter().filter(|r| !r.epochs.is_empty()) {
        g.entry((Setup::of(&r.cfg), r.cfg.task, r.cfg.agent.algo))
            .or_default()
            .push(r);
    }
    g
}

pub const TASKS: [Task; 4] = [Task::Reach, Task::Push, Task::Slide, Task::PickAndPlace];
pub const ALGOS: [Algo; 3] = [Algo::Ddpg, Algo::Td3, Algo::Sac];

/// One line of the results table.
struct Row {
    setup: Setup,
    task: Task,
    algo: Algo,
    seeds: Vec<u64>,
    epochs: String,
    /// Test success (eval.json) per seed, mean.
    success: String,
    study_success: &'static str,
    target: String,
    /// Spread over seeds and swing once solved.
    stability: String,
    /// The target actor's test success (DDPG, TD3), median and each.
    target_actor: String,
    /// Whether the median test success meets the target ("not tested yet" before eval.json).
    met: &'static str,
    first_05: String,
    first_09: String,
    /// The first epoch whose solve check passed, and when (median over seeds).
    solved: String,
    study_first: &'static str,
    wall_min: String,
    env_steps: String,
}

/// The median over seeds of their test success.
fn median_success(evals: &[(f64, usize)]) -> Option<f64> {
    median(&mut evals.iter().map(|e| e.0).collect::<Vec<_>>())
}

/// How steady a cell's runs are, as the study judges it: the spread of the test success over
/// seeds, and the median over seeds of the epoch-to-epoch swing once solved.
pub struct Stability {
    pub spread: Option<f64>,
    pub swing: Option<f64>,
    /// Seeds with a swing (solved, and trained at least two epochs after).
    pub swung: usize,
}

pub fn stability(runs: &[&Run]) -> Stability {
    let tested: Vec<f64> = runs.iter().filter_map(|r| r.eval.map(|e| e.0)).collect();
    let spread = (tested.len() >= 2).then(|| {
        let (lo, hi) = tested
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        hi - lo
    });
    let mut swings: Vec<f64> = runs
        .iter()
        .filter_map(|r| crate::swing_once_solved(&r.epochs))
        .collect();
    Stability {
        spread,
        swung: swings.len(),
        swing: median(&mut swings),
    }
}

fn stability_text(s: &Stability) -> String {
    let spread = s.spread.map_or("—".into(), |x| format!("{x:.2}"));
    let swing = s.swing.map_or("— (stopped once solved)".into(), |x| {
        format!("{x:.3} ({} seeds)", s.swung)
    });
    format!("spread {spread}; swing {swing}")
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("—".into(), |x| format!("{x:.digits$}"))
}

/// "median (reached/seeds)" of a per-seed epoch, or "not reached (0/n)".
fn first_epochs(runs: &[&Run], level: f64) -> String {
    let mut hit: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.first_mean_at_least(level).map(|e| e as f64))
        .collect();
    let n = hit.len();
    match median(&mut hit) {
        Some(m) => format!("{m:.0} ({n}/{})", runs.len()),
        None => format!("not reached (0/{})", runs.len()),
    }
}

/// "epoch N after M min (solved/seeds)", medians over the seeds that were solved — by the one
/// definition (`solve` in metrics.jsonl: 100 test episodes of one epoch ≥ 0.9).
fn solved_at(runs: &[&Run]) -> String {
    // A check runs once an epoch's own test reaches the bar; a run whose tests did and that
    // holds no check was trained before the check existed (or with it off).
    let unchecked = |r: &&Run| {
        let bar = r.cfg.solve.success;
        r.epochs.iter().all(|m| m.solve.is_none())
            && (r.cfg.solve.episodes == 0 || r.epochs.iter().any(|m| m.success_rate >= bar))
    };
    if runs.iter().all(unchecked) {
        return "not checked (run predates the check)".into();
    }
    let (mut epochs, mut mins): (Vec<f64>, Vec<f64>) = runs
        .iter()
        .filter_map(|r| {
            let m = r
                .epochs
                .iter()
                .find(|m| m.solve.is_some_and(|c| c.solved))?;
            Some((m.epoch as f64, m.solve?.wall_s / 60.0))
        })
        .unzip();
    let n = epochs.len();
    match (median(&mut epochs), median(&mut mins)) {
        (Some(e), Some(t)) => format!("epoch {e:.0} after {t:.1} min ({n}/{})", runs.len()),
        _ => format!("not solved (0/{})", runs.len()),
    }
}

fn rows(groups: &Groups) -> Vec<Row> {
    groups
        .iter()
        .map(|(&(ref setup, task, algo), runs)| {
            let evals: Vec<(f64, usize)> = runs.iter().filter_map(|r| r.eval).collect();
            let success = if evals.is_empty() {
                let last: Vec<String> = runs
                    .iter()
                    .map(|r| format!("{:.2}", last_mean(r, 10)))
                    .collect();
                format!("not tested yet; last-10 mean {}", last.join(", "))
            } else {
                let each: Vec<String> = evals.iter().map(|e| format!("{:.2}", e.0)).collect();
                format!(
                    "{:.2} (median of {} × {} episodes: {})",
                    median_success(&evals).unwrap_or(0.0),
                    evals.len(),
                    evals[0].1,
                    each.join(", ")
                )
            };
            let s = study::of(task, algo);
            let met = match (median_success(&evals), s.target) {
                (None, _) => "not tested yet",
                (Some(_), None) => "no target",
                (Some(m), Some(t)) if m >= t - 1e-9 => "met",
                (Some(_), Some(_)) => "missed",
            };
            let mut walls: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.epochs.last().map(|m| m.wall_s / 60.0))
                .collect();
            let epochs: Vec<String> = runs.iter().map(|r| epochs_trained(r)).collect();
            Row {
                setup: setup.clone(),
                task,
                algo,
                seeds: runs.iter().map(|r| r.cfg.seed).collect(),
                epochs: epochs.join(", "),
                success,
                study_success: s.success,
                target: s.target.map_or("—".into(), |t| format!("≥ {t}")),
                stability: stability_text(&stability(runs)),
                target_actor: {
                    let mut t: Vec<f64> = runs.iter().filter_map(|r| r.target_eval).collect();
                    let each: Vec<String> = t.iter().map(|x| format!("{x:.2}")).collect();
                    match median(&mut t) {
                        Some(m) => format!("{m:.2} ({})", each.join(", ")),
                        None => "—".into(),
                    }
                },
                met,
                first_05: first_epochs(runs, 0.5),
                first_09: first_epochs(runs, 0.9),
                solved: solved_at(runs),
                study_first: s.first,
                wall_min: fmt_opt(median(&mut walls), 1),
                env_steps: runs
                    .iter()
                    .filter_map(|r| r.epochs.last().map(|m| m.env_steps.to_string()))
                    .collect::<Vec<_>>()
                    .join(", "),
            }
        })
        .collect()
}

/// "300", "226 of 400" for a run stopped short, or "99 (solved at 98)" for one stopped after its
/// solve check passed (`bench solve` trains until then: its configured epochs mean nothing). A
/// paper-preset run configured shorter than the study is "25 of the study's 400": its row
/// stands beside the study's numbers, which are of 400.
fn epochs_trained(r: &Run) -> String {
    let last = r.epochs.last().map_or(0, |m| m.epoch);
    let solved = r.epochs.iter().find(|m| m.solve.is_some_and(|c| c.solved));
    match solved {
        _ if r.cfg.preset == Preset::Paper && last >= r.cfg.epochs && last < study::EPOCHS => {
            format!("{last} of the study's {}", study::EPOCHS)
        }
        _ if last >= r.cfg.epochs => last.to_string(),
        Some(m) => format!("{last} (solved at {})", m.epoch),
        None => format!("{last} of {}", r.cfg.epochs),
    }
}

/// Mean success of a run's last `n` epochs (10 test episodes each).
pub fn last_mean(r: &Run, n: usize) -> f64 {
    let tail = &r.epochs[r.epochs.len().saturating_sub(n)..];
    tail.iter().map(|m| m.success_rate).sum::<f64>() / tail.len().max(1) as f64
}

const RESULT_HEADER: [&str; 17] = [
    "preset",
    "task",
    "algorithm",
    "seeds",
    "epochs",
    "test success (ours)",
    "target actor (ours)",
    "study: success",
    "our aim",
    "met",
    "stability: test success spread over seeds; swing once solved (median over seeds)",
    "first epoch, 5-epoch mean ≥ 0.5",
    "first epoch, 5-epoch mean ≥ 0.9",
    "solved: 100 test episodes ≥ 0.9",
    "study: first epoch ≈ 1.0",
    "wall time, min (median)",
    "env steps",
];

fn result_cells(r: &Row) -> [String; 17] {
    [
        r.setup.to_string(),
        r.task.to_string(),
        r.algo.to_string(),
        r.seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(" "),
        r.epochs.clone(),
        r.success.clone(),
        r.target_actor.clone(),
        r.study_success.into(),
        r.target.clone(),
        r.met.into(),
        r.stability.clone(),
        r.first_05.clone(),
        r.first_09.clone(),
        r.solved.clone(),
        r.study_first.into(),
        r.wall_min.clone(),
        r.env_steps.clone(),
    ]
}

/// Time per epoch and total training time (the study's Figure 6 and Table 1).
pub struct Timing {
    pub task: Task,
    pub algo: Algo,
    /// Seconds per epoch: ours (median over the timing runs), and where it came from.
    pub epoch_s: Option<f64>,
    pub source: String,
    /// Our total training wall time (median over seeds of the curve runs), minutes.
    pub total_min: Option<f64>,
    pub total_epochs: Option<usize>,
}

/// The presets of a task's and algorithm's runs in `g`, e.g. "fast preset" (a timing run's epoch
/// is the work of its preset, which need not be the study's).
fn presets_of(g: &Groups, task: Task, algo: Algo) -> String {
    let names: Vec<String> = g
        .keys()
        .filter(|(_, t, a)| *t == task && *a == algo)
        .map(|(s, _, _)| s.to_string())
        .collect();
    format!("{} preset", names.join(" + "))
}

fn timings(curves: &Groups, timed: &Groups) -> Vec<Timing> {
    let mut out = Vec::new();
    for task in TASKS {
        for algo in ALGOS {
            let per = |g: &Groups, paper_only: bool| -> Option<f64> {
                let mut v: Vec<f64> = g
                    .iter()
                    .filter(|((p, t, a), _)| {
                        *t == task && *a == algo && (!paper_only || p.preset == Preset::Paper)
                    })
                    .flat_map(|(_, rs)| rs.iter().filter_map(|r| r.epoch_seconds()))
                    .collect();
                median(&mut v)
            };
            let (epoch_s, source) = match per(timed, false) {
                Some(s) => (
                    Some(s),
                    format!("quiet timing run, {}", presets_of(timed, task, algo)),
                ),
                None => (
                    per(curves, false),
                    "curve runs (machine shared: not a speed figure)".to_string(),
                ),
            };
            // Totals of the runs of the timed setup(s): a paper-preset run's 400 epochs are
            // not a fast-preset run's 300 (each has its row in the results table).
            let timed_setups: Vec<Setup> = timed
                .keys()
                .filter(|(_, t, a)| *t == task && *a == algo)
                .map(|k| k.0.clone())
                .collect();
            let of_cell = |(s, t, a): &(Setup, Task, Algo)| {
                *t == task && *a == algo && (timed_setups.is_empty() || timed_setups.contains(s))
            };
            let mut totals: Vec<f64> = curves
                .iter()
                .filter(|(k, _)| of_cell(k))
                .flat_map(|(_, rs)| {
                    rs.iter()
                        .filter_map(|r| r.epochs.last().map(|m| m.wall_s / 60.0))
                })
                .collect();
            let total_epochs = curves
                .iter()
                .filter(|(k, _)| of_cell(k))
                .flat_map(|(_, rs)| rs.iter().filter_map(|r| r.epochs.last().map(|m| m.epoch)))
                .max();
            out.push(Timing {
                task,
                algo,
                epoch_s,
                source,
                total_min: median(&mut totals),
                total_epochs,
            });
        }
    }
    out
}

fn markdown_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!(
        "| {} |\n|{}\n",
        header.join(" | "),
        "---|".repeat(header.len())
    );
    for r in rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s
}

fn csv_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let q = |c: &str| {
        if c.contains([',', '"', '\n']) {
            format!("\"{}\"", c.replace('"', "\"\""))
        } else {
            c.to_string()
        }
    };
    let mut s = header.iter().map(|h| q(h)).collect::<Vec<_>>().join(",") + "\n";
    for r in rows {
        s += &(r.iter().map(|c| q(c)).collect::<Vec<_>>().join(",") + "\n");
    }
    s
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn html_table(id: &str, header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!("<table id=\"{id}\"><thead><tr>");
    for h in header {
        let _ = write!(s, "<th>{}</th>", html_escape(h));
    }
    s += "</tr></thead><tbody>\n";
    for r in rows {
        s += "<tr>";
        for c in r {
            let _ = write!(s, "<td>{}</td>", html_escape(c));
        }
        s += "</tr>\n";
    }
    s + "</tbody></table>\n"
}

const TIME_HEADER: [&str; 7] = [
    "task",
    "algorithm",
    "s per epoch (ours)",
    "from",
    "study: s per epoch",
    "training time (ours, median over seeds)",
    "study: 400 epochs",
];

fn time_cells(t: &Timing) -> Vec<String> {
    let s = study::of(t.task, t.algo);
    vec![
        t.task.to_string(),
        t.algo.to_string(),
        fmt_opt(t.epoch_s, 2),
        t.source.clone(),
        format!("{:.1}", s.total_s / study::EPOCHS as f64),
        match (t.total_min, t.total_epochs) {
            (Some(m), Some(e)) => format!("{m:.1} min ({e} epochs)"),
            _ => "—".into(),
        },
        study::hms_text(s.total_s),
    ]
}

/// `--summary`: the README files' tables.
fn summary(args: &ReportArgs) -> Result<()> {
    let results = &args.runs[0];
    if !args.check.is_empty() {
        let stale = crate::summary::update(results, &args.check, false)?;
        anyhow::ensure!(
            stale.is_empty(),
            "generated tables out of date in {} (run fetchrl report --summary {} --write {})",
            stale
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            results.display(),
            stale
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(" ")
        );
        println!(
            "report: the generated tables of {} files agree with {}",
            args.check.len(),
            results.display()
        );
        return Ok(());
    }
    if !args.write.is_empty() {
        let changed = crate::summary::update(results, &args.write, true)?;
        println!(
            "report: {} of {} files rewritten",
            changed.len(),
            args.write.len()
        );
        return Ok(());
    }
    print!("{}", crate::summary::print_all(results)?);
    Ok(())
}

pub fn run(args: ReportArgs) -> Result<()> {
    if args.summary {
        return summary(&args);
    }
    let out = args.out.clone().context("--out is required")?;
    let runs = discover(&args.runs)?;
    let timed_runs = if args.timings.is_empty() {
        Vec::new()
    } else {
        discover(&args.timings)?
    };
    let groups = group(&runs);
    anyhow::ensure!(
        !groups.is_empty(),
        "no run with at least one epoch in {:?}",
        args.runs
    );
    let timed = group(&timed_runs);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let font = crate::plot::load_font()?;
    plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, font)
        .map_err(|_| anyhow::anyhow!("the font for the figure labels could not be parsed"))?;

    let mut images: Vec<(String, String)> = Vec::new();
    let setups: Vec<Setup> = {
        let mut v: Vec<Setup> = groups.keys().map(|k| k.0.clone()).collect();
        v.dedup();
        v
    };
    for setup in &setups {
        let tasks: Vec<Task> = TASKS
            .into_iter()
            .filter(|&t| groups.keys().any(|k| k.0 == *setup && k.1 == t))
            .collect();
        let slug = setup.slug();
        // The 2×2 grid where the setup spans tasks; one that exists for one task (grasped
        // starts: Pick-and-Place) gets that task's figure alone.
        if tasks.len() > 1 {
            let name = format!("success-{slug}");
            figures::success_grid(&groups, setup, &out, &name)?;
            images.push((name, format!("Success rate against epoch, {}: median over seeds, min–max band (the study's Figures 2–5)", setup.title())));
        }
        for task in tasks {
            let name = format!("success-{slug}-{task}");
            figures::success_task(&groups, setup, task, &out, &name)?;
            images.push((name, format!("{task}, {}", setup.title())));
        }
        let name = format!("stability-{slug}");
        figures::stability(&groups, setup, &out, &name)?;
        images.push((
            name,
            format!(
                "Stability, {}: the swing of the per-epoch test success once solved (median over seeds) and the spread of the final test success over seeds",
                setup.title()
            ),
        ));
    }
    let times = timings(&groups, &timed);
    figures::epoch_times(&times, &out, "epoch-time")?;
    images.push((
        "epoch-time".into(),
        "Seconds per epoch per task and algorithm, ours beside the study's (its Figure 6)".into(),
    ));

    let result_rows: Vec<Vec<String>> = rows(&groups)
        .iter()
        .map(|r| result_cells(r).to_vec())
        .collect();
    let time_rows: Vec<Vec<String>> = times.iter().map(time_cells).collect();
    let write = |name: &str, text: &str| -> Result<()> {
        let p = out.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    write("results.csv", &csv_table(&RESULT_HEADER, &result_rows))?;
    write("times.csv", &csv_table(&TIME_HEADER, &time_rows))?;
    let sources: Vec<String> = runs.iter().map(|r| r.dir.display().to_string()).collect();
    let mut md = String::from("# fetchrl: the study, reproduced\n\n");
    let _ = writeln!(
        md,
        "Runs: {} ({} groups). Test success is over each cell's `eval.json` (deterministic test \
         episodes after the last epoch); the curves are the per-epoch test episodes. Solved: \
         success over 100 deterministic test episodes of one epoch's weights ≥ 0.9 (the \
         evaluator's check, run on epochs whose own test reaches 0.9).\n",
        runs.len(),
        groups.len()
    );
    md += "## Results\n\n";
    md += &markdown_table(&RESULT_HEADER, &result_rows);
    md += "\n## Time (the study's Table 1 and Figure 6)\n\n";
    md += &markdown_table(&TIME_HEADER, &time_rows);
    md += "\n## Figures\n\n";
    for (name, caption) in &images {
        let _ = writeln!(md, "![{caption}]({name}.png)\n");
    }
    write("report.md", &md)?;
    write(
        "index.html",
        &index_html(&images, &result_rows, &time_rows, &sources),
    )?;
    println!(
        "report: {} runs in {} groups → {} (index.html, report.md, results.csv, times.csv, {} figures as PNG + SVG)",
        runs.len(),
        groups.len(),
        out.display(),
        images.len()
    );
    Ok(())
}

fn index_html(
    images: &[(String, String)],
    results: &[Vec<String>],
    times: &[Vec<String>],
    sources: &[String],
) -> String {
    let mut s = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>fetchrl: the study, reproduced</title>\n\
         <style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;margin:1em 0}\
         td,th{border:1px solid #999;padding:3px 6px;font-size:13px}th{background:#eee}img{max-width:100%;border:1px solid #ddd}\
         figure{margin:1em 0}</style></head><body>\n<h1>fetchrl: the study, reproduced</h1>\n",
    );
    s += "<h2>Results</h2>\n";
    s += &html_table("results", &RESULT_HEADER, results);
    s += "<h2>Time (the study's Table 1 and Figure 6)</h2>\n";
    s += &html_table("times", &TIME_HEADER, times);
    s += "<h2>Figures</h2>\n";
    for (name, caption) in images {
        let _ = writeln!(
            s,
            "<figure><img src=\"{name}.png\" alt=\"{c}\"><figcaption>{c} (<a href=\"{name}.svg\">SVG</a>)</figcaption></figure>",
            c = html_escape(caption)
        );
    }
    s += "<h2>Runs</h2>\n<ul>";
    for r in sources {
        let _ = write!(s, "<li>{}</li>", html_escape(r));
    }
    // What a headless browser's test reads back: how many images decoded, how many table cells.
    s += "</ul>\n<script>window.addEventListener('load',()=>{const imgs=[...document.images];\
         document.body.dataset.images=imgs.length;\
         document.body.dataset.imagesLoaded=imgs.filter(i=>i.complete&&i.naturalWidth>0).length;\
         document.body.dataset.resultCells=document.querySelectorAll('#results td').length;\
         document.body.dataset.timeCells=document.querySelectorAll('#times td').length;});</script>\n";
    s + "</body></html>\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_with(success: &[f64], epoch_s: f64) -> Run {
        let epochs = success
            .iter()
            .enumerate()
            .map(|(i, s)| {
                serde_json::from_value(serde_json::json!({
                    "epoch": i + 1, "success_rate": s, "mean_final_distance": 0.1,
                    "env_steps": (i + 1) * 2500, "episodes": (i + 1) * 50, "updates": 0,
                    "wall_s": 3.0 + epoch_s * i as f64, "critic_loss": 0.0, "actor_loss": 0.0,
                    "q_mean": 0.0, "alpha": null, "weight_version": 0,
                }))
                .expect("metrics")
            })
            .collect();
        // Today's Push DDPG (3-step returns, 8 relabelled goals, 3 x 128, the actor's loss on
        // half the batch): the plain setup of the tests below.
        let cfg = TrainConfig::preset(Preset::Fast, Task::Push, Algo::Ddpg);
        Run {
            dir: PathBuf::from("x"),
            cfg,
            epochs,
            eval: None,
            target_eval: None,
        }
    }

    #[test]
    fn first_epoch_of_a_5_epoch_mean_and_seconds_per_epoch() {
        let r = run_with(&[0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0, 1.0], 2.5);
        // Means of epochs 1–5: 0.4; 2–6: 0.6; 4–8: 0.88; 5–9: 0.96.
        assert_eq!(r.first_mean_at_least(0.5), Some(6));
        assert_eq!(r.first_mean_at_least(0.9), Some(9));
        assert_eq!(r.first_mean_at_least(1.0), None);
        assert_eq!(run_with(&[1.0; 4], 1.0).first_mean_at_least(0.5), None);
        assert_eq!(r.epoch_seconds(), Some(2.5));
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), Some(2.5));
    }

    #[test]
    fn a_run_whose_tests_never_reached_the_bar_is_not_solved_rather_than_unchecked() {
        let never = run_with(&[0.0, 0.3, 0.6], 1.0);
        assert_eq!(solved_at(&[&never]), "not solved (0/1)");
        let reached = run_with(&[0.0, 0.6, 0.9], 1.0);
        assert_eq!(
            solved_at(&[&reached]),
            "not checked (run predates the check)"
        );
    }

    #[test]
    fn an_epoch_time_says_whether_it_is_a_quiet_timing_and_of_which_preset() {
        let curve = [run_with(&[0.5; 4], 9.0)];
        let timed = [run_with(&[0.0; 4], 2.0)];
        let push_ddpg = |t: &[Timing]| {
            let row = t
                .iter()
                .find(|t| t.task == Task::Push && t.algo == Algo::Ddpg)
                .map(|t| (t.epoch_s, t.source.clone()));
            row.expect("a push / ddpg row")
        };
        let with = timings(&group(&curve), &group(&timed));
        assert_eq!(
            push_ddpg(&with),
            (Some(2.0), "quiet timing run, fast preset".to_string())
        );
        let without = timings(&group(&curve), &group(&[]));
        let (s, from) = push_ddpg(&without);
        assert_eq!(s, Some(9.0));
        assert!(from.starts_with("curve runs"), "{from}");
        // A paper-preset curve beside the fast one: the fast-preset timing's total is the fast
        // runs' alone (4 epochs, the last at 3 + 3 × 9 = 30 s), not a median with the paper run's.
        let mut paper = run_with(&[0.5; 8], 30.0);
        paper.cfg = TrainConfig::preset(Preset::Paper, Task::Push, Algo::Ddpg);
        let both = [run_with(&[0.5; 4], 9.0), paper];
        let t = timings(&group(&both), &group(&timed));
        let row = t
            .iter()
            .find(|t| t.task == Task::Push && t.algo == Algo::Ddpg)
            .unwrap();
        assert_eq!((row.total_min, row.total_epochs), (Some(0.5), Some(4)));
    }

    #[test]
    fn a_run_stopped_short_says_so_and_says_when_it_was_solved() {
        let mut r = run_with(&[0.5, 0.9, 0.9], 1.0);
        r.cfg.epochs = 3;
        assert_eq!(epochs_trained(&r), "3");
        r.cfg.epochs = 400;
        assert_eq!(epochs_trained(&r), "3 of 400");
        r.epochs[1].solve = serde_json::from_value(serde_json::json!(
            {"episodes": 100, "success_rate": 0.93, "solved": true, "wall_s": 9.0}
        ))
        .ok();
        assert_eq!(epochs_trained(&r), "3 (solved at 2)");
    }

    #[test]
    fn a_paper_preset_run_shorter_than_the_study_says_the_study_s_epochs() {
        let mut r = run_with(&[0.5, 0.9, 0.9], 1.0);
        r.cfg.epochs = 3;
        r.cfg.preset = Preset::Paper;
        assert_eq!(epochs_trained(&r), "3 of the study's 400");
        r.cfg.epochs = 400;
        assert_eq!(epochs_trained(&r), "3 of 400");
        r.cfg.preset = Preset::Fast;
        r.cfg.epochs = 3;
        assert_eq!(epochs_trained(&r), "3");
    }

    #[test]
    fn grasped_starts_runs_are_a_group_of_their_own() {
        let plain = run_with(&[0.5; 4], 9.0);
        let mut grasped = run_with(&[0.9; 4], 9.0);
        grasped.cfg.grasped_starts = 0.5;
        let runs = [plain, grasped];
        let g = group(&runs);
        let names: Vec<(String, String, usize)> = g
            .iter()
            .map(|((s, _, _), rs)| (s.to_string(), s.slug(), rs.len()))
            .collect();
        assert_eq!(
            names,
            [
                ("fast".to_string(), "fast".to_string(), 1),
                (
                    "fast, grasped starts 0.5".to_string(),
                    "fast-grasped500".to_string(),
                    1
                ),
            ]
        );
        let table: Vec<String> = rows(&g)
            .iter()
            .map(|r| result_cells(r)[0].clone())
            .collect();
        assert_eq!(table, ["fast", "fast, grasped starts 0.5"]);
    }

    /// Each group's caption and file name, with how many runs it holds.
    fn titles_and_slugs(runs: &[Run]) -> Vec<(String, String, usize)> {
        group(runs)
            .iter()
            .map(|((s, _, _), rs)| (s.title(), s.slug(), rs.len()))
            .collect()
    }

    /// A group of one run.
    fn row(title: &str, slug: &str) -> (String, String, usize) {
        (title.to_string(), slug.to_string(), 1)
    }

    #[test]
    fn runs_with_other_networks_are_a_group_of_their_own() {
        let default = run_with(&[0.5; 4], 9.0);
        let mut narrow = run_with(&[0.9; 4], 9.0);
        narrow.cfg.agent.hidden = vec![256, 256, 256];
        let mut tapered = run_with(&[0.9; 4], 9.0);
        tapered.cfg.agent.hidden = vec![400, 300];
        tapered.cfg.replay.n_step = 1;
        let runs = [default, narrow, tapered];
        assert_eq!(
            titles_and_slugs(&runs),
            [
                row("fast preset", "fast"),
                row("fast preset, 3 × 256 networks", "fast-h256-256-256"),
                row(
                    "fast preset, 1-step returns, 400-300 networks",
                    "fast-n1-h400-300"
                ),
            ]
        );
    }

    #[test]
    fn runs_with_other_update_counts_or_batches_are_a_group_of_their_own() {
        let default = run_with(&[0.5; 4], 9.0);
        let mut more = run_with(&[0.9; 4], 9.0);
        more.cfg.updates_per_episode = 10;
        let mut both = run_with(&[0.9; 4], 9.0);
        both.cfg.updates_per_episode = 10;
        both.cfg.agent.batch_size = 256;
        let runs = [default, more, both];
        assert_eq!(
            titles_and_slugs(&runs),
            [
                row("fast preset", "fast"),
                row("fast preset, 10 updates per episode", "fast-u10"),
                row(
                    "fast preset, 10 updates per episode, batches of 256",
                    "fast-u10-b256"
                ),
            ]
        );
    }

    #[test]
    fn runs_with_other_relabelling_shares_are_a_group_of_their_own() {
        let default = run_with(&[0.5; 4], 9.0);
        assert_eq!(default.cfg.replay.replay_k, 8);
        let mut fewer = run_with(&[0.9; 4], 9.0);
        fewer.cfg.replay.replay_k = 4;
        // Push DDPG as the fast preset had it on 2026-12-18: every departure named.
        let mut earlier = run_with(&[0.9; 4], 9.0);
        earlier.cfg.replay.replay_k = 4;
        earlier.cfg.replay.n_step = 1;
        earlier.cfg.agent.hidden = vec![256, 256, 256];
        earlier.cfg.agent.actor_batch_fraction = 1.0;
        let runs = [default, fewer, earlier];
        assert_eq!(
            titles_and_slugs(&runs),
            [
                row("fast preset", "fast"),
                row("fast preset, 4 relabelled goals per real one", "fast-k4"),
                row(
                    "fast preset, 1-step returns, 4 relabelled goals per real one, 3 × 256 \
                     networks, the actor's loss on the whole batch",
                    "fast-n1-k4-h256-256-256-actor1000"
                ),
            ]
        );
    }

    #[test]
    fn runs_with_energy_prioritised_replay_are_a_group_of_their_own() {
        let uniform = run_with(&[0.5; 4], 9.0);
        let mut ebp = run_with(&[0.9; 4], 9.0);
        ebp.cfg.replay.prioritization = replay::Prioritization::Energy;
        let mut hotter = run_with(&[0.9; 4], 9.0);
        hotter.cfg.replay.prioritization = replay::Prioritization::Energy;
        hotter.cfg.replay.energy_temperature = 2.5;
        // Energy settings of a run that does not prioritise do not set it apart.
        let mut unused = run_with(&[0.5; 4], 9.0);
        unused.cfg.replay.clip_energy = 2.0;
        let runs = [uniform, ebp, hotter, unused];
        assert_eq!(
            titles_and_slugs(&runs),
            [
                ("fast preset".to_string(), "fast".to_string(), 2),
                row(
                    "fast preset, energy-prioritised replay (clip 0.5, temperature 1)",
                    "fast-ebp500-1000"
                ),
                row(
                    "fast preset, energy-prioritised replay (clip 0.5, temperature 2.5)",
                    "fast-ebp500-2500"
                ),
            ]
        );
    }

    #[test]
    fn runs_with_other_return_horizons_are_a_group_of_their_own() {
        let three_step = run_with(&[0.5; 4], 9.0);
        let mut one_step = run_with(&[0.9; 4], 9.0);
        one_step.cfg.replay.n_step = 1;
        let mut both = run_with(&[0.9; 4], 9.0);
        both.cfg.replay.n_step = 1;
        both.cfg.grasped_starts = 0.5;
        let runs = [one_step, three_step, both];
        let g = group(&runs);
        let names: Vec<(String, String, String, usize)> = g
            .iter()
            .map(|((s, _, _), rs)| (s.to_string(), s.slug(), s.title(), rs.len()))
            .collect();
        let row = |a: &str, b: &str, c: &str| (a.to_string(), b.to_string(), c.to_string(), 1);
        assert_eq!(
            names,
            [
                row("fast", "fast", "fast preset"),
                row(
                    "fast, 1-step returns",
                    "fast-n1",
                    "fast preset, 1-step returns"
                ),
                row(
                    "fast, grasped starts 0.5, 1-step returns",
                    "fast-grasped500-n1",
                    "fast preset, grasped starts 0.5, 1-step returns"
                ),
            ]
        );
    }
}
