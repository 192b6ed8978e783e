//! `fetchrl bench solve`: wall time to a solved task, per seed and median. Each seed is a real
//! `fetchrl train` (learner, actors, evaluator), timed from its start until its metrics say
//! solved — 100 deterministic test episodes of one epoch's weights at ≥ 0.9, the evaluator's
//! check (`solve` in `metrics.jsonl`) — and then stopped. Seeds run one after another (side by
//! side they would share the cores and slow each other); a seed with `solve.json` is not run
//! again, so a killed bench resumes.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use agents::Algo;
use anyhow::{bail, Context, Result};
use clap::Args;
use fetch_env::Task;
use run_dir::profile::ProcessProfile;
use run_dir::EpochMetrics;
use serde::{Deserialize, Serialize};
use train_config::Preset;

#[derive(Args)]
pub struct SolveArgs {
    #[arg(long)]
    pub task: Task,
    #[arg(long)]
    pub algo: Algo,
    /// Seeds, comma-separated; each is a fresh run.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    pub seeds: Vec<u64>,
    #[arg(long, default_value = "fast")]
    pub preset: Preset,
    /// Wall minutes a seed may take before it counts as not solved.
    #[arg(long, default_value_t = 30.0)]
    pub budget_min: f64,
    /// Override any config field (as `train --set`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Actor processes per run (default: train's).
    #[arg(long)]
    pub actors: Option<usize>,
    /// Where the runs go: `<task>-<algo>-s<seed>/` with `solve.json`, and `solve.json` of all.
    #[arg(long, default_value = "runs/bench-solve")]
    pub out: PathBuf,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// One seed's outcome (`solve.json` in its run directory).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SeedOutcome {
    pub seed: u64,
    pub solved: bool,
    /// From `fetchrl train` starting to the solve check being in `metrics.jsonl` (or to the
    /// budget's end): what a user waits.
    pub wall_s: f64,
    /// The run's own clock at the end of the passing check (training and evaluation only).
    pub run_wall_s: Option<f64>,
    /// The epoch whose check passed, else the last epoch reached.
    pub epochs: usize,
    pub env_steps: u64,
    /// The passing check's success (or the best check's, when none passed).
    pub check_success: Option<f64>,
    pub check_episodes: Option<usize>,
    /// The success of the passing check's confirmation, on episodes no check used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm_success: Option<f64>,
    /// The first check that passed, confirmed or not (the solve as the check alone calls it):
    /// its epoch and the run's clock then.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_check: Option<FirstCheck>,
    /// The CPU seconds of all the run's processes (their profiles), where each recorded them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub core_s: Option<f64>,
    /// Why it is not solved (budget, run ended, run failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub why_not: Option<String>,
    /// Where the run's time went (`fetchrl profile`), once its processes had stopped.
    #[serde(default)]
    pub profile: Vec<ProcessProfile>,
}

/// A run's first passing check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FirstCheck {
    pub epoch: usize,
    pub run_wall_s: f64,
}

/// The bench's result (`OUT/solve.json`, or `--json`).
#[derive(Debug, Serialize)]
struct Summary<'a> {
    task: Task,
    algo: Algo,
    preset: Preset,
    overrides: &'a [String],
    budget_min: f64,
    definition: String,
    seeds: &'a [SeedOutcome],
    solved: usize,
    /// Medians over all seeds, an unsolved seed counting as above every solved one (None when
    /// the median seed is unsolved).
    median_wall_s: Option<f64>,
    median_epochs: Option<f64>,
    median_env_steps: Option<f64>,
    worst_wall_s: Option<f64>,
    /// How the medians compare with the published target for this task and algorithm, if any.
    target: Option<Verdict>,
    /// What bounds the median seed's epoch (its profile's busiest phase), and which seed that is.
    bound: Option<(u64, crate::profile::Bound)>,
}

/// Issue 49's time-to-solve targets on the project's 2 vCPUs: medians (and the slowest seed,
/// where named) over 5 seeds never used before.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Target {
    pub median_min: f64,
    /// The slowest seed's limit, where the target names one.
    pub worst_min: Option<f64>,
}

impl Target {
    /// The target for `task` and `algo` with the fast preset, if one was set.
    pub fn of(task: Task, algo: Algo) -> Option<Target> {
        let t = |median_min, worst_min| {
            Some(Target {
                median_min,
                worst_min,
            })
        };
        match (task, algo) {
            (Task::Push, Algo::Ddpg) => t(5.0, Some(6.0)),
            (Task::Push, Algo::Td3 | Algo::Sac) => t(8.0, None),
            (Task::PickAndPlace, Algo::Ddpg) => t(10.0, None),
            _ => None,
        }
    }
}

/// A bench's medians against its [`Target`]: met, or how many times over.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Verdict {
    pub target: Target,
    pub met: bool,
    /// Median wall over the target's median (> 1 = missed); None when the median seed is unsolved.
    pub median_ratio: Option<f64>,
    /// Worst seed's wall over its limit; None without a limit or with an unsolved seed.
    pub worst_ratio: Option<f64>,
}

impl Verdict {
    fn judge(target: Target, median_wall_s: Option<f64>, worst_wall_s: Option<f64>) -> Verdict {
        let median_ratio = median_wall_s.map(|s| s / 60.0 / target.median_min);
        let worst_ratio = target
            .worst_min
            .and_then(|w| worst_wall_s.map(|s| s / 60.0 / w));
        let worst_ok = target.worst_min.is_none() || worst_ratio.is_some_and(|r| r <= 1.0);
        Verdict {
            target,
            met: median_ratio.is_some_and(|r| r <= 1.0) && worst_ok,
            median_ratio,
            worst_ratio,
        }
    }

    fn describe(&self) -> String {
        let over = |r: Option<f64>| match r {
            Some(r) if r <= 1.0 => "met".to_string(),
            Some(r) => format!("{r:.2}x over"),
            None => "a seed unsolved".to_string(),
        };
        let mut line = format!(
            "target: median <= {:.0} min: {}",
            self.target.median_min,
            over(self.median_ratio)
        );
        if let Some(w) = self.target.worst_min {
            line += &format!("; worst seed <= {w:.0} min: {}", over(self.worst_ratio));
        }
        line += if self.met { " (met)" } else { " (not met)" };
        line
    }
}

/// Measures every seed of `args` not measured yet, training each with the `fetchrl` binary.
pub fn run(args: SolveArgs, fetchrl: &Path) -> Result<()> {
    anyhow::ensure!(!args.seeds.is_empty(), "--seeds needs at least one seed");
    anyhow::ensure!(
        args.budget_min > 0.0 && args.budget_min.is_finite(),
        "--budget-min must be positive"
    );
    let shutdown = learner::local::shutdown_flag()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut outcomes = Vec::new();
    for &seed in &args.seeds {
        let dir = args
            .out
            .join(run_dir::sweep::cell_name(args.task, args.algo, seed));
        let outcome = match read_outcome(&dir) {
            Some(o) => {
                eprintln!(
                    "bench solve: seed {seed} already measured ({})",
                    dir.display()
                );
                o
            }
            None => run_seed(&args, fetchrl, seed, &dir, &shutdown)?,
        };
        eprintln!("bench solve: {}", describe(&outcome));
        outcomes.push(outcome);
    }
    let summary = summarise(&args, &outcomes);
    let text = serde_json::to_string_pretty(&summary)?;
    let path = args.out.join("solve.json");
    std::fs::write(&path, format!("{text}\n"))
        .with_context(|| format!("writing {}", path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_table(&summary);
    }
    Ok(())
}

fn read_outcome(dir: &Path) -> Option<SeedOutcome> {
    let text = std::fs::read_to_string(dir.join("solve.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Trains one seed from scratch until solved, the budget ends or the run does.
fn run_seed(
    args: &SolveArgs,
    fetchrl: &Path,
    seed: u64,
    dir: &Path,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<SeedOutcome> {
    // A half-done seed's time cannot be resumed honestly: it starts again.
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let run = crate::sweep::FreshRun {
        task: args.task,
        algo: args.algo,
        preset: args.preset,
        seed,
        overrides: &args.overrides,
    };
    // The budget, not the epoch count, ends an unsolved run.
    let mut train = run.train_args("100000", dir);
    train.extend(["--quiet".into(), "--until-solved".into()]);
    if let Some(n) = args.actors {
        train.extend(["--actors".into(), n.to_string()]);
    }
    eprintln!(
        "bench solve: seed {seed}: fetchrl {} (budget {} min)",
        train.join(" "),
        args.budget_min
    );
    let started = Instant::now();
    let budget = Duration::from_secs_f64(args.budget_min * 60.0);
    let mut child = learner::local::spawn_fetchrl(
        fetchrl,
        &train,
        &dir.join("train.out"),
        &dir.join("train.log"),
    )?;
    let why_not = loop {
        if shutdown.load(std::sync::atomic::Ordering::Relaxed) {
            stop(&mut child);
            bail!("interrupted; seed {seed} starts again when the bench is rerun");
        }
        if learner::local::solved(dir) {
            break None;
        }
        if let Some(status) = child.try_wait()? {
            break Some(format!(
                "the run ended ({status}) unsolved; see {}",
                dir.join("train.log").display()
            ));
        }
        if started.elapsed() >= budget {
            break Some(format!("not solved within {} min", args.budget_min));
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let wall_s = started.elapsed().as_secs_f64();
    match why_not {
        // The run stops itself once solved (--until-solved); a generous wait, then SIGTERM.
        None => stop_after(&mut child, Duration::from_secs(600))?,
        Some(_) => stop(&mut child),
    }
    let mut outcome = outcome_of(seed, wall_s, &run_dir::metrics::read_or_none(dir)?, why_not);
    outcome.profile = run_dir::profile::read(dir).unwrap_or_default();
    outcome.core_s = (!outcome.profile.is_empty())
        .then(|| outcome.profile.iter().map(|p| p.cpu_s).sum::<Option<f64>>())
        .flatten();
    let text = serde_json::to_string_pretty(&outcome)?;
    std::fs::write(dir.join("solve.json"), format!("{text}\n"))
        .with_context(|| format!("writing {}", dir.join("solve.json").display()))?;
    Ok(outcome)
}

/// Waits up to `grace` for the run to end by itself, then [`stop`]s it.
fn stop_after(child: &mut std::process::Child, grace: Duration) -> Result<()> {
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if child.try_wait()?.is_some() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    eprintln!("bench solve: the run did not stop by itself once solved; stopping it");
    stop(child);
    Ok(())
}

/// SIGTERM (the run checkpoints and stops its roles), then waits.
fn stop(child: &mut std::process::Child) {
    // SAFETY: kill(2) on our own child's pid; no memory is touched.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let _ = child.wait();
}

/// A seed's outcome from its metrics: the first passing check, else the best check.
fn outcome_of(
    seed: u64,
    wall_s: f64,
    metrics: &[EpochMetrics],
    why_not: Option<String>,
) -> SeedOutcome {
    let passed = metrics.iter().find(|m| m.solve.is_some_and(|c| c.solved));
    let best = metrics
        .iter()
        .filter_map(|m| m.solve.map(|c| (m, c)))
        .max_by(|a, b| a.1.success_rate.total_cmp(&b.1.success_rate));
    let at = passed.or(metrics.last());
    let check = passed.and_then(|m| m.solve).or(best.map(|(_, c)| c));
    SeedOutcome {
        seed,
        solved: passed.is_some(),
        wall_s,
        run_wall_s: passed.and_then(|m| m.solve).map(|c| c.wall_s),
        epochs: at.map_or(0, |m| m.epoch),
        env_steps: at.map_or(0, |m| m.env_steps),
        check_success: check.map(|c| c.success_rate),
        check_episodes: check.map(|c| c.episodes),
        confirm_success: passed
            .and_then(|m| m.solve)
            .and_then(|c| c.confirm)
            .map(|k| k.success_rate),
        // A confirmation runs only after a passing check; before confirmations, a pass is solved.
        first_check: metrics
            .iter()
            .find_map(|m| {
                m.solve
                    .filter(|c| c.solved || c.confirm.is_some())
                    .map(|c| (m.epoch, c.wall_s))
            })
            .map(|(epoch, run_wall_s)| FirstCheck { epoch, run_wall_s }),
        core_s: None,
        why_not: if passed.is_some() { None } else { why_not },
        profile: Vec::new(),
    }
}

/// The median of `values` where `None` (unsolved) ranks above every number; None when the
/// median itself is unsolved.
fn median_ranked(values: &[Option<f64>]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().map(|x| x.unwrap_or(f64::INFINITY)).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let m = if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    };
    m.is_finite().then_some(m)
}

fn summarise<'a>(args: &'a SolveArgs, seeds: &'a [SeedOutcome]) -> Summary<'a> {
    let of = |f: &dyn Fn(&SeedOutcome) -> f64| -> Vec<Option<f64>> {
        seeds.iter().map(|o| o.solved.then(|| f(o))).collect()
    };
    let walls = of(&|o| o.wall_s);
    let solved = seeds.iter().filter(|o| o.solved).count();
    let median_wall_s = median_ranked(&walls);
    let worst_wall_s =
        (solved == seeds.len()).then(|| walls.iter().flatten().copied().fold(0.0, f64::max));
    let target =
        Target::of(args.task, args.algo).map(|t| Verdict::judge(t, median_wall_s, worst_wall_s));
    Summary {
        task: args.task,
        algo: args.algo,
        preset: args.preset,
        overrides: &args.overrides,
        budget_min: args.budget_min,
        definition: "success over 100 deterministic test episodes of one epoch's weights ≥ 0.9, \
                     confirmed by 100 more on seeds no check used (solve.episodes, solve.success, \
                     solve.confirm)"
            .into(),
        seeds,
        solved,
        median_wall_s,
        median_epochs: median_ranked(&of(&|o| o.epochs as f64)),
        median_env_steps: median_ranked(&of(&|o| o.env_steps as f64)),
        worst_wall_s,
        target,
        bound: median_seed(seeds)
            .and_then(|o| crate::profile::bound(&o.profile).map(|b| (o.seed, b))),
    }
}

/// The seed of the median wall time among those with a profile (the lower of two middles).
fn median_seed(seeds: &[SeedOutcome]) -> Option<&SeedOutcome> {
    let mut with: Vec<&SeedOutcome> = seeds.iter().filter(|o| !o.profile.is_empty()).collect();
    with.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
    with.get(with.len().saturating_sub(1) / 2).copied()
}

fn describe(o: &SeedOutcome) -> String {
    match (&o.why_not, o.check_success) {
        (None, Some(s)) => format!(
            "seed {}: solved at epoch {} ({} env steps) in {:.1} min ({:.2} over {} test episodes)",
            o.seed,
            o.epochs,
            o.env_steps,
            o.wall_s / 60.0,
            s,
            o.check_episodes.unwrap_or(0)
        ),
        (why, best) => format!(
            "seed {}: not solved: {} (epoch {}, best check {})",
            o.seed,
            why.as_deref().unwrap_or("unknown"),
            o.epochs,
            best.map_or("none".into(), |s| format!("{s:.2}"))
        ),
    }
}

fn print_table(s: &Summary) {
    let min = |x: Option<f64>| x.map_or("—".into(), |v| format!("{:.1}", v / 60.0));
    println!(
        "bench solve: {} {} (preset {:?}{}), solved = {}; budget {} min per seed",
        s.task,
        s.algo,
        s.preset,
        if s.overrides.is_empty() {
            String::new()
        } else {
            format!(", {}", s.overrides.join(" "))
        },
        s.definition,
        s.budget_min
    );
    println!(
        "{:>9} {:>7} {:>9} {:>8} {:>7} {:>10} {:>7} {:>8} {:>7} {:>15}",
        "seed",
        "solved",
        "wall min",
        "run min",
        "epoch",
        "env steps",
        "check",
        "confirm",
        "core-s",
        "first check at"
    );
    let two = |x: Option<f64>| x.map_or("—".into(), |c| format!("{c:.2}"));
    for o in s.seeds {
        println!(
            "{:>9} {:>7} {:>9.1} {:>8} {:>7} {:>10} {:>7} {:>8} {:>7} {:>15}",
            o.seed,
            if o.solved { "yes" } else { "no" },
            o.wall_s / 60.0,
            min(o.run_wall_s),
            o.epochs,
            o.env_steps,
            two(o.check_success),
            two(o.confirm_success),
            o.core_s.map_or("—".into(), |c| format!("{c:.0}")),
            o.first_check.map_or("—".into(), |f| format!(
                "{}, {:.1} min",
                f.epoch,
                f.run_wall_s / 60.0
            )),
        );
    }
    println!(
        "{:>6} {:>7} {:>9} {:>8} {:>7} {:>10}",
        "median",
        format!("{}/{}", s.solved, s.seeds.len()),
        min(s.median_wall_s),
        "",
        s.median_epochs.map_or("—".into(), |e| format!("{e:.0}")),
        s.median_env_steps.map_or("—".into(), |e| format!("{e:.0}")),
    );
    if let Some(w) = s.worst_wall_s {
        println!("worst seed: {:.1} min", w / 60.0);
    }
    if let Some(v) = &s.target {
        println!("{}", v.describe());
    }
    if let Some((seed, b)) = &s.bound {
        println!("bound (seed {seed}, the median): {b}");
    }
    for o in s.seeds.iter().filter(|o| !o.profile.is_empty()) {
        println!("seed {}: {}", o.seed, crate::profile::headline(&o.profile));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unsolved_seed_ranks_above_every_solved_one() {
        assert_eq!(median_ranked(&[Some(3.0), None, Some(1.0)]), Some(3.0));
        assert_eq!(median_ranked(&[None, None, Some(1.0)]), None);
        assert_eq!(median_ranked(&[Some(2.0), Some(4.0)]), Some(3.0));
        assert_eq!(median_ranked(&[]), None);
    }

    #[test]
    fn a_verdict_says_how_far_each_limit_is() {
        let push_ddpg = Target::of(Task::Push, Algo::Ddpg).unwrap();
        // the Zen 4 of 2026-12-21 (742f35a): median 8.9 min, worst 9.6.
        let v = Verdict::judge(push_ddpg, Some(8.9 * 60.0), Some(9.6 * 60.0));
        assert!(!v.met);
        assert!((v.median_ratio.unwrap() - 1.78).abs() < 1e-9);
        assert!((v.worst_ratio.unwrap() - 9.6 / 6.0).abs() < 1e-9);
        assert!(v.describe().contains("1.78x over"), "{}", v.describe());
        // Inside the median but past the worst seed's limit: not met.
        let v = Verdict::judge(push_ddpg, Some(4.0 * 60.0), Some(6.5 * 60.0));
        assert!(!v.met && v.median_ratio.unwrap() < 1.0);
        let v = Verdict::judge(push_ddpg, Some(4.0 * 60.0), Some(5.5 * 60.0));
        assert!(v.met, "{}", v.describe());
        // An unsolved median seed has no ratio and never meets the target.
        let v = Verdict::judge(push_ddpg, None, None);
        assert!(!v.met && v.median_ratio.is_none());
        assert!(v.describe().contains("a seed unsolved"));
        // No worst-seed limit for TD3: the median alone decides.
        let td3 = Target::of(Task::Push, Algo::Td3).unwrap();
        assert!(Verdict::judge(td3, Some(7.5 * 60.0), None).met);
        assert!(!Verdict::judge(td3, Some(8.5 * 60.0), None).met);
        assert_eq!(Target::of(Task::Slide, Algo::Sac), None);
    }
}
