//! `fetchrl train` and `fetchrl eval`: their arguments, the run's config resolved and written,
//! and what they print. The training itself is the learner crate's: a local run of processes
//! (`learner::local`, by way of `launch`) or one process (`learner::solo`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use agents::Algo;
use anyhow::Result;
use clap::Args;
use fetch_env::{Assets, Task};
use indicatif::{ProgressBar, ProgressStyle};
use learner::solo::{Progress, SoloEnd};
use learner::{checkpoint, EpochMetrics, Preset, TrainConfig, Trainer};
use run_dir::eval::TestedPolicy;

/// What a fresh run trains: preset, task, algorithm and every override. Shared by `train` and by
/// `learner --init` (compose and Kubernetes start the learner directly), hence the env variables.
#[derive(Args, Clone)]
pub struct RunSpec {
    /// The Fetch task: reach, push, slide or pick_and_place.
    #[arg(long, env = "FETCHRL_TASK", default_value = "push")]
    pub task: Task,
    /// The algorithm: ddpg, td3 or sac (each with hindsight experience replay).
    #[arg(long, env = "FETCHRL_ALGO", default_value = "ddpg")]
    pub algo: Algo,
    /// The settings to start from: fast, paper (the study's) or baselines (OpenAI baselines'
    /// HER); every field of each: `fetchrl config --list`.
    #[arg(long, env = "FETCHRL_PRESET", default_value = "fast")]
    pub preset: Preset,
    /// A TOML file with any subset of the config's fields (applied over the preset).
    #[arg(long, env = "FETCHRL_CONFIG")]
    pub config: Option<String>,
    /// Override any field: `--set agent.actor_lr=1e-3 --set replay.replay_k=8` (applied last,
    /// after those in FETCHRL_SET, a whitespace-separated list).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Epochs to train, each `episodes_per_epoch` episodes (default: the config's; 400 × 50 in
    /// every preset).
    #[arg(long, env = "FETCHRL_EPOCHS")]
    pub epochs: Option<usize>,
    /// The run's seed (default: the config's, 0); actor i and the test episodes derive theirs.
    #[arg(long, env = "FETCHRL_SEED")]
    pub seed: Option<u64>,
    /// Threads for the learner's updates (default: the cores the actors leave, and one more
    /// where its updates bound an epoch; a config's own count wins).
    #[arg(long, env = "FETCHRL_THREADS")]
    pub threads: Option<usize>,
}

#[derive(Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub spec: RunSpec,
    /// Run directory: config.toml, metrics.jsonl, checkpoint/.
    #[arg(long, default_value = "runs/latest")]
    pub out: PathBuf,
    /// Continue the run in this directory from its checkpoint.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// No progress bar; one line per epoch on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Run env, replay and updates in this one process instead of learner + actors + evaluator.
    #[arg(long)]
    pub single_process: bool,
    /// Actor processes (default: one per core left after the learner, at least one).
    #[arg(long)]
    pub actors: Option<usize>,
    /// Environments per actor process.
    #[arg(long, default_value_t = 1)]
    pub envs_per_actor: usize,
    /// End with one JSON object on stdout (the last epoch, best success, run directory) instead
    /// of the summary for people.
    #[arg(long)]
    pub json: bool,
    /// Stop once solved (a passing solve check: 100 test episodes of one epoch at ≥ 0.9),
    /// checkpointed; the epochs stay the limit. For a policy that works, not a fixed budget.
    #[arg(long)]
    pub until_solved: bool,
}

#[derive(Args)]
pub struct EvalArgs {
    /// A run directory with a checkpoint.
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Test the policy that passed the run's solve check (`solved-policy.safetensors`), not the
    /// checkpoint's: a run with actors trains on past the solved epoch until it is stopped.
    #[arg(long, conflicts_with = "target")]
    pub solved: bool,
    /// Test the checkpoint's target actor (DDPG, TD3): the Polyak average of the actor over its
    /// last ~1/τ target steps (~3 epochs with the fast preset), which swings less between epochs
    /// than the actor does.
    #[arg(long)]
    pub target: bool,
    /// Also render the test episodes into this video (`.gif`, or `.mp4` with ffmpeg on PATH):
    /// MuJoCo's renderer offscreen (EGL; Mesa's software rasteriser without a GPU), the
    /// gymnasium-robotics Fetch camera, a green/red bar on top while the goal is/isn't reached.
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Video frame width and height in pixels (gymnasium renders 480).
    #[arg(long, default_value_t = 480)]
    pub video_size: usize,
}

pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// `--resume` takes the run's own config: nothing to layer over it.
pub fn check_resume(args: &TrainArgs) -> Result<()> {
    anyhow::ensure!(
        args.resume.is_none() || (args.spec.config.is_none() && args.spec.overrides.is_empty()),
        "--resume continues a run with its own config.toml: drop --config and --set"
    );
    Ok(())
}

/// `train --single-process`: env, replay and updates in this one process.
pub fn train_single(args: TrainArgs) -> Result<()> {
    check_resume(&args)?;
    let assets = Assets::locate()?;
    let (mut trainer, run) = match &args.resume {
        Some(run) => {
            let mut cfg = checkpoint::load_config(run)?;
            if let Some(e) = args.spec.epochs {
                cfg.epochs = e;
            }
            let mut t = Trainer::new(cfg, &assets)?;
            checkpoint::restore(t.core_mut(), run)?;
            t.sync_policy();
            eprintln!("resuming {} at epoch {}", run.display(), t.counters().epoch);
            (t, run.clone())
        }
        None => {
            let cfg = prepare_run(&args.spec, &args.out, cores())?;
            (Trainer::new(cfg, &assets)?, args.out.clone())
        }
    };
    record_start(&run, args.resume.is_some())?;
    let started = std::time::Instant::now();
    let cfg = trainer.config().clone();
    eprintln!(
        "training {} with {} ({} preset), seed {}, {} epochs × {} episodes, {} updates per episode, {} thread(s), {}, MuJoCo {} → {}",
        cfg.task, cfg.agent.algo, cfg.preset, cfg.seed, cfg.epochs, cfg.episodes_per_epoch,
        cfg.updates_per_episode, cfg.agent.threads, products(cfg.agent.matmul),
        mujoco::version_string(), run.display()
    );
    let mut bar = EpochBar::new(&cfg, trainer.counters().epoch, args.quiet);
    match learner::solo::run_epochs(&mut trainer, &run, args.until_solved, &mut bar)? {
        SoloEnd::Finished => {}
        SoloEnd::Solved { epoch } => eprintln!("epoch {epoch}: {STOPPED_SOLVED}"),
        SoloEnd::SolvedBefore { epoch } => {
            eprintln!("solved at epoch {epoch} already: {STOPPED_SOLVED}")
        }
    }
    bar.bar.finish_and_clear();
    summarise(&run, started.elapsed(), args.json)
}

/// Appends this start to the run's `starts.jsonl` (which code, on which machine, trained it).
pub fn record_start(run: &Path, resume: bool) -> Result<()> {
    let start = run_dir::starts::Start::now(
        env!("CARGO_PKG_VERSION"),
        mujoco::version_string(),
        cores(),
        resume,
    );
    Ok(run_dir::starts::record(run, &start)?)
}

/// A single-process run's progress bar (or, `--quiet`, one line per epoch).
struct EpochBar {
    bar: ProgressBar,
    quiet: bool,
    updates_per_episode: usize,
    last_success: f64,
    /// The last epoch's env steps and updates, for its rates.
    before: (u64, u64),
}

impl EpochBar {
    fn new(cfg: &TrainConfig, first: usize, quiet: bool) -> EpochBar {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new((cfg.epochs - first.min(cfg.epochs)) as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} epochs  {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        EpochBar {
            bar,
            quiet,
            updates_per_episode: cfg.updates_per_episode,
            last_success: f64::NAN,
            before: (0, 0),
        }
    }
}

impl Progress for EpochBar {
    fn episode(&mut self, epoch: usize, done: usize, of: usize, elapsed: Duration) {
        let secs = elapsed.as_secs_f64().max(1e-9);
        self.bar.set_message(format!(
            "epoch {epoch} episode {done}/{of}  success {:.2}  {:.0} env steps/s  {:.0} updates/s",
            self.last_success,
            (done * fetch_env::MAX_EPISODE_STEPS) as f64 / secs,
            (done * self.updates_per_episode) as f64 / secs,
        ));
    }

    fn epoch(&mut self, m: &EpochMetrics, took: Duration) {
        self.last_success = m.success_rate;
        let secs = took.as_secs_f64().max(1e-9);
        let (steps0, updates0) = self.before;
        let line = format!(
            "epoch {:>3}  success {:.2}  dist {:.3}  critic {:.4}  q {:.2}  {:.0} env steps/s  {:.0} updates/s  {:.1} s",
            m.epoch, m.success_rate, m.mean_final_distance, m.critic_loss, m.q_mean,
            m.env_steps.saturating_sub(steps0) as f64 / secs,
            m.updates.saturating_sub(updates0) as f64 / secs, secs
        );
        self.before = (m.env_steps, m.updates);
        self.note(&line);
        self.bar.inc(1);
    }

    fn note(&mut self, line: &str) {
        if self.quiet {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }
}

/// What the learner's matrix products run as here, in words: `bf16` asks for AMX or
/// AVX512-BF16, which a CPU with neither replaces with f32.
pub fn products(asked: mlp::Matmul) -> String {
    let kernel = mlp::f32_kernel(mlp::F32Kernels::Auto);
    match (asked, mlp::bf16_kernel()) {
        (mlp::Matmul::Bf16, Some(bf16)) => format!("bf16 products on {bf16}"),
        (mlp::Matmul::Bf16, None) => {
            format!("f32 products on {kernel}: bf16 asked, but this CPU has neither AMX nor AVX512-BF16")
        }
        _ => format!("f32 products on {kernel}"),
    }
}

/// The end of `train`: what the run reached, where it is, and what to run next (or, with
/// `--json`, the same as one JSON object on stdout).
pub fn summarise(run: &Path, took: Duration, json: bool) -> Result<()> {
    let epochs = run_dir::metrics::read(run)?;
    let solved = run_dir::metrics::solved_at(&epochs);
    let best = epochs.iter().max_by(|a, b| {
        a.success_rate
            .total_cmp(&b.success_rate)
            .then(b.epoch.cmp(&a.epoch))
    });
    let last = epochs.last();
    let profile = run_dir::profile::read(run);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "run_dir": run,
                "epochs": last.map(|m| m.epoch),
                "last": last,
                "best_success_rate": best.map(|m| m.success_rate),
                "best_epoch": best.map(|m| m.epoch),
                "solved_epoch": solved.map(|m| m.epoch),
                "wall_s": took.as_secs_f64(),
                "profile": profile.ok(),
            })
        );
        return Ok(());
    }
    let (Some(last), Some(best)) = (last, best) else {
        eprintln!("no epoch finished; run directory {}", run.display());
        return Ok(());
    };
    let r = run.display();
    eprintln!(
        "\ntrained {} epochs ({} env steps, {} updates) in {:.1} min this session, {:.1} min in all",
        last.epoch,
        last.env_steps,
        last.updates,
        took.as_secs_f64() / 60.0,
        last.wall_s / 60.0
    );
    eprintln!(
        "  success (deterministic test episodes): last {:.2}, best {:.2} at epoch {}",
        last.success_rate, best.success_rate, best.epoch
    );
    match solved.and_then(|m| m.solve.map(|c| (m, c))) {
        Some((m, c)) => eprintln!(
            "  solved at epoch {} after {:.1} min: {:.2} over {} test episodes",
            m.epoch,
            c.wall_s / 60.0,
            c.success_rate,
            c.episodes
        ),
        None => eprintln!("  not solved (100 test episodes of one epoch at ≥ 0.9) yet"),
    }
    if let Ok(profile) = profile {
        eprint!("{}", study::profile::table(&profile));
    }
    let has_solved = run_dir::solved::path(run).is_file();
    eprintln!(
        "  run directory: {r} (config.toml, metrics.jsonl, checkpoint/, tb/, profile/, logs{})",
        if has_solved {
            ", solved-policy.safetensors"
        } else {
            ""
        }
    );
    eprintln!("next:");
    eprintln!("  fetchrl eval --checkpoint {r} --episodes 100   # success over 100 new episodes");
    if has_solved {
        eprintln!(
            "  fetchrl eval --checkpoint {r} --solved         # the policy that passed the check"
        );
    }
    eprintln!("  fetchrl eval --checkpoint {r} --episodes 3 --video {r}/policy.gif");
    eprintln!("  fetchrl plot {r} --out {r}/curve.svg");
    eprintln!(
        "  tensorboard --logdir {}",
        run.parent().unwrap_or(run).display()
    );
    Ok(())
}

/// Resolves the config of a fresh run and writes `config.toml` and an empty `metrics.jsonl` into
/// `out`.
/// `threads`: the learner's thread count unless the file or `--set` say otherwise (all cores
/// for a learner alone; beside actors, what `learner::placement` gives).
pub fn prepare_run(spec: &RunSpec, out: &Path, threads: usize) -> Result<TrainConfig> {
    let cfg = resolve_run(spec, threads)?;
    run_dir::config::write(out, &cfg)?;
    // A fresh run starts a fresh metrics file.
    run_dir::metrics::start(out)?;
    Ok(cfg)
}

/// The config a fresh run of `spec` gets with `threads` as this host's learner threads, written
/// nowhere.
pub fn resolve_run(spec: &RunSpec, threads: usize) -> Result<TrainConfig> {
    // FETCHRL_SET (compose, Kubernetes) first, then the command line's.
    let mut overrides = train_config::env_overrides();
    overrides.extend(spec.overrides.iter().cloned());
    if let Some(e) = spec.epochs {
        overrides.push(format!("epochs={e}"));
    }
    if let Some(s) = spec.seed {
        overrides.push(format!("seed={s}"));
    }
    if let Some(t) = spec.threads {
        overrides.push(format!("agent.threads={t}"));
    }
    // This host's cores sit under the file and `--set`, so a configured thread count wins.
    let machine = [format!("agent.threads={threads}")];
    Ok(TrainConfig::resolve_layers(
        spec.preset,
        spec.task,
        spec.algo,
        &machine,
        spec.config.as_deref().filter(|c| !c.is_empty()),
        &overrides,
    )?)
}

/// What `--until-solved` says when it ends a run.
pub const STOPPED_SOLVED: &str = "stopped once solved (--until-solved)";

pub fn eval(args: EvalArgs) -> Result<()> {
    let policy = match (args.solved, args.target) {
        (true, _) => Some(TestedPolicy::Solved),
        (_, true) => Some(TestedPolicy::Target),
        _ => None,
    };
    let opts = learner::eval::EvalOptions {
        episodes: args.episodes,
        policy,
        video: args.video.clone().map(|p| (p, args.video_size)),
    };
    let (report, video) =
        learner::eval::eval_checkpoint(&args.checkpoint, &opts, &Assets::locate()?)?;
    if let Some(v) = video {
        let per = |d: Duration| d.as_secs_f64() * 1e3 / v.frames.max(1) as f64;
        eprintln!(
            "video: {} ({} frames of {}x{}: {:.1} ms to render, {:.1} ms to encode per frame)",
            v.path.display(),
            v.frames,
            v.size,
            v.size,
            per(v.render),
            per(v.encode)
        );
    }
    println!("{}", report.to_line());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        spec: RunSpec,
    }

    #[test]
    fn a_plain_run_takes_the_fast_preset_and_paper_is_asked_for() {
        // The environment variable would override the default; this test's process sets none.
        if std::env::var_os("FETCHRL_PRESET").is_none() {
            let plain = Cli::try_parse_from(["t", "--task", "push"]).expect("parses");
            assert_eq!(plain.spec.preset, Preset::Fast);
        }
        let paper = Cli::try_parse_from(["t", "--preset", "paper"]).expect("parses");
        assert_eq!(paper.spec.preset, Preset::Paper);
    }
}
