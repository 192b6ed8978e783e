//! `fetchrl train` (single process for now) and `fetchrl eval`.

use std::path::{Path, PathBuf};

use agents::Algo;
use anyhow::{Context, Result};
use clap::Args;
use fetch_env::{Assets, FetchEnv, Task};
use indicatif::{ProgressBar, ProgressStyle};
use learner::{checkpoint, Preset, TrainConfig, Trainer};

/// What a fresh run trains: preset, task, algorithm and every override. Shared by `train` and by
/// `learner --init` (compose and Kubernetes start the learner directly), hence the env variables.
#[derive(Args, Clone)]
pub struct RunSpec {
    #[arg(long, env = "FETCHRL_TASK", default_value = "push")]
    pub task: Task,
    #[arg(long, env = "FETCHRL_ALGO", default_value = "ddpg")]
    pub algo: Algo,
    #[arg(long, env = "FETCHRL_PRESET", default_value = "fast")]
    pub preset: Preset,
    /// A TOML file with any subset of the config's fields (applied over the preset).
    #[arg(long, env = "FETCHRL_CONFIG")]
    pub config: Option<String>,
    /// Override any field: `--set agent.actor_lr=1e-3 --set replay.replay_k=8` (applied last,
    /// after those in FETCHRL_SET, a whitespace-separated list).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    #[arg(long, env = "FETCHRL_EPOCHS")]
    pub epochs: Option<usize>,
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

pub fn train(args: TrainArgs) -> Result<()> {
    anyhow::ensure!(
        args.resume.is_none() || (args.spec.config.is_none() && args.spec.overrides.is_empty()),
        "--resume continues a run with its own config.toml: drop --config and --set"
    );
    if !args.single_process {
        return crate::launch::train_distributed(&args);
    }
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
    crate::provenance::record_start(&run, args.resume.is_some())?;
    let started = std::time::Instant::now();
    run_epochs(&mut trainer, &run, args.quiet, args.until_solved)?;
    summarise(&run, started.elapsed(), args.json)
}

/// What the learner's matrix products run as here, in words: `bf16` asks for AMX or
/// AVX512-BF16, which a CPU with neither replaces with f32.
pub fn products(asked: mlp::Matmul) -> String {
    let kernel = mlp::f32_kernel();
    match (asked, mlp::bf16_kernel()) {
        (mlp::Matmul::Bf16, Some(bf16)) => format!("bf16 products on {bf16}"),
        (mlp::Matmul::Bf16, None) => {
            format!("f32 products on {kernel}: bf16 asked, but this CPU has neither AMX nor AVX512-BF16")
        }
        _ => format!("f32 products on {kernel}"),
    }
}

/// The epochs in a run's `metrics.jsonl` (none when it is missing); a line that does not parse
/// is skipped.
pub fn metrics_of(run: &Path) -> Vec<learner::EpochMetrics> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The end of `train`: what the run reached, where it is, and what to run next (or, with
/// `--json`, the same as one JSON object on stdout).
pub fn summarise(run: &Path, took: std::time::Duration, json: bool) -> Result<()> {
    std::fs::metadata(run.join("metrics.jsonl"))
        .with_context(|| format!("reading {}", run.join("metrics.jsonl").display()))?;
    let epochs = metrics_of(run);
    let solved = epochs.iter().find(|m| m.solve.is_some_and(|c| c.solved));
    let best = epochs.iter().max_by(|a, b| {
        a.success_rate
            .total_cmp(&b.success_rate)
            .then(b.epoch.cmp(&a.epoch))
    });
    let last = epochs.last();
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
                "profile": crate::profile_cmd::read(run).ok(),
            })
        );
        return Ok(());
    }
    let Some(last) = last else {
        eprintln!("no epoch finished; run directory {}", run.display());
        return Ok(());
    };
    let best = best.expect("a last epoch implies a best one");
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
    if let Ok(profile) = crate::profile_cmd::read(run) {
        eprint!("{}", crate::profile_cmd::table(&profile));
    }
    let has_solved = evaluator::solved::path(run).is_file();
    eprintln!(
        "  run directory: {r} (config.toml, metrics.jsonl, checkpoint/, tb/, profile/, logs{})",
        if has_solved {
            ", solved-policy.safetensors"
        } else {
            ""
        }
    );
    eprintln!("next:");
    eprintln!(
        "  fetchrl eval --checkpoint {r} --episodes 100        # success over 100 new episodes"
    );
    if has_solved {
        eprintln!(
            "  fetchrl eval --checkpoint {r} --solved            # the policy that passed the check"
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

/// The overrides in FETCHRL_SET (compose, Kubernetes), split on whitespace.
pub fn env_overrides() -> Vec<String> {
    let env = std::env::var("FETCHRL_SET").unwrap_or_default();
    env.split_whitespace().map(str::to_owned).collect()
}

/// Resolves the config of a fresh run and writes `config.toml` and an empty `metrics.jsonl` into
/// `out`.
/// `threads`: the learner's thread count unless the file or `--set` say otherwise (all cores
/// for a learner alone; beside actors, what `launch::learner_threads` gives).
pub fn prepare_run(spec: &RunSpec, out: &Path, threads: usize) -> Result<TrainConfig> {
    let cfg = resolve_run(spec, threads)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("config.toml");
    cfg.write(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    // A fresh run starts a fresh metrics file.
    std::fs::write(out.join("metrics.jsonl"), "")?;
    Ok(cfg)
}

/// The config a fresh run of `spec` gets with `threads` as this host's learner threads, written
/// nowhere.
pub fn resolve_run(spec: &RunSpec, threads: usize) -> Result<TrainConfig> {
    // FETCHRL_SET (compose, Kubernetes) first, then the command line's.
    let mut overrides = env_overrides();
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

/// Whether a run's metrics hold a passing solve check.
pub fn solved(run: &Path) -> bool {
    metrics_of(run)
        .iter()
        .any(|m| m.solve.is_some_and(|c| c.solved))
}

/// What `--until-solved` says when it ends a run.
pub const STOPPED_SOLVED: &str = "stopped once solved (--until-solved)";

fn run_epochs(trainer: &mut Trainer, run: &Path, quiet: bool, until_solved: bool) -> Result<()> {
    let cfg = trainer.config().clone();
    let mut log = evaluator::RunLog::open(run, "trainer")
        .with_context(|| format!("opening {}", run.join("metrics.jsonl").display()))?;
    let first = trainer.counters().epoch;
    if let Some(epoch) = log.solved_at() {
        trainer.mark_solved();
        if until_solved {
            // No later epoch gets a check: there is nothing left to stop at.
            eprintln!("solved at epoch {epoch} already: {STOPPED_SOLVED}");
            return Ok(());
        }
    }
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
    eprintln!(
        "training {} with {} ({:?} preset), seed {}, {} epochs × {} episodes, {} updates per episode, {} thread(s), {} → {}",
        cfg.task, cfg.agent.algo, cfg.preset, cfg.seed, cfg.epochs, cfg.episodes_per_epoch,
        cfg.updates_per_episode, cfg.agent.threads, products(cfg.agent.matmul), run.display()
    );
    let mut last_success = f64::NAN;
    let born = std::time::Instant::now();
    // The last checkpoint written, and the error of the last attempt if it failed.
    let mut saved: (Option<usize>, Option<learner::Error>) = (None, None);
    while trainer.counters().epoch < cfg.epochs {
        let t0 = std::time::Instant::now();
        let (steps0, updates0) = (trainer.counters().env_steps, trainer.agent().updates());
        let epoch = trainer.counters().epoch + 1;
        let m = trainer.run_epoch(|i, n| {
            let secs = t0.elapsed().as_secs_f64().max(1e-9);
            bar.set_message(format!(
                "epoch {epoch} episode {i}/{n}  success {last_success:.2}  {:.0} env steps/s  {:.0} updates/s",
                (i * fetch_env::MAX_EPISODE_STEPS) as f64 / secs,
                (i * cfg.updates_per_episode) as f64 / secs,
            ));
        })?;
        last_success = m.success_rate;
        if let Err(e) = log.append(&m, &[]) {
            eprintln!(
                "trainer: {}: {e}; {} epoch(s) kept in memory until the disk has room",
                log.path().display(),
                log.pending()
            );
        }
        let secs = t0.elapsed().as_secs_f64();
        let line = format!(
            "epoch {:>3}  success {:.2}  dist {:.3}  critic {:.4}  q {:.2}  {:.0} env steps/s  {:.0} updates/s  {:.1} s",
            m.epoch, m.success_rate, m.mean_final_distance, m.critic_loss, m.q_mean,
            (m.env_steps - steps0) as f64 / secs, (m.updates - updates0) as f64 / secs, secs
        );
        if quiet {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
        bar.inc(1);
        if let Some(c) = m.solve.filter(|c| c.solved) {
            if let Err(e) = trainer.save_solved_policy(run, &evaluator::SolvedAt::of(m.epoch, &c)) {
                eprintln!("trainer: saving the solved policy: {e}");
            }
        }
        let stop = until_solved && m.solve.is_some_and(|c| c.solved);
        if m.epoch % cfg.checkpoint_every == 0 || m.epoch == cfg.epochs || stop {
            // A failure (a full disk) leaves the previous checkpoint intact; training goes on.
            match checkpoint::save(trainer.core(), run) {
                Ok(()) => saved = (Some(m.epoch), None),
                Err(e) => {
                    eprintln!(
                        "trainer: checkpoint at epoch {} failed: {e}; {}; training goes on",
                        m.epoch,
                        saved.0.map_or(
                            "no earlier checkpoint of this session".into(),
                            |ep| format!("the checkpoint of epoch {ep} is intact")
                        )
                    );
                    saved.1 = Some(e);
                }
            }
        }
        if stop {
            break;
        }
    }
    bar.finish_and_clear();
    if until_solved && trainer.counters().epoch < cfg.epochs {
        eprintln!("epoch {}: {STOPPED_SOLVED}", trainer.counters().epoch);
    }
    let epochs = (first, trainer.counters().epoch);
    crate::profile_cmd::trainer_life(epochs, born.elapsed(), &trainer.times()).record(run);
    if let Some(e) = saved.1 {
        anyhow::bail!("the last checkpoint could not be written: {e}");
    }
    anyhow::ensure!(
        log.pending() == 0,
        "{} epoch(s) could not be written to {}",
        log.pending(),
        log.path().display()
    );
    Ok(())
}

pub fn eval(args: EvalArgs) -> Result<()> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be positive");
    let assets = Assets::locate()?;
    let cfg = checkpoint::load_config(&args.checkpoint)?;
    let mut trainer = Trainer::new(cfg, &assets)?;
    checkpoint::restore(trainer.core_mut(), &args.checkpoint)?;
    trainer.sync_policy();
    let solved = if args.solved {
        Some(trainer.use_solved_policy(&args.checkpoint)?)
    } else {
        None
    };
    anyhow::ensure!(
        !args.target || trainer.use_target_policy(),
        "--target: {} keeps no target actor (SAC acts with its actor only)",
        trainer.config().agent.algo
    );
    // Test seeds of an epoch past the run's own, so these episodes are new to it.
    let epoch = usize::MAX >> 24;
    let mut split = GoalSplit::default();
    let r = match &args.video {
        None => {
            let (r, ()) =
                trainer.evaluate_observed(epoch, args.episodes, |_| (), &mut |_, env, i, s| {
                    split.observe(env, i, s)
                });
            r
        }
        Some(path) => record(&mut trainer, epoch, &args, path, &mut split)?,
    };
    let mut out = serde_json::json!({
        "task": trainer.config().task,
        "algo": trainer.config().agent.algo,
        "epoch": solved.map_or(trainer.counters().epoch, |at| at.epoch),
        "episodes": args.episodes,
        "success_rate": r.success_rate,
        "mean_final_distance": r.mean_final_distance,
    });
    if args.target {
        out["policy"] = "target".into();
    }
    if let Some(at) = solved {
        out["policy"] = "solved".into();
        out["solve_check"] =
            serde_json::json!({"episodes": at.episodes, "success_rate": at.success_rate});
    }
    if trainer.config().task.spec().target_in_the_air && trainer.config().task.spec().has_object {
        out["goal_in_the_air"] = split.of(true);
        out["goal_on_the_table"] = split.of(false);
    }
    println!("{out}");
    Ok(())
}

/// Each test episode's goal (in the air or on the table) and final success: Pick-and-Place's
/// success split so says whether a policy lifts at all, or only pushes.
#[derive(Debug, Default)]
struct GoalSplit {
    /// Per episode: (goal in the air, success at the last step seen).
    episodes: Vec<(bool, bool)>,
}

impl GoalSplit {
    /// Called after each reset and step of test episode `i`.
    fn observe(&mut self, env: &FetchEnv, i: usize, success: bool) {
        match self.episodes.get_mut(i) {
            Some(e) => e.1 = success,
            None => self.episodes.push((env.goal_in_the_air(), success)),
        }
    }

    /// {"episodes", "success_rate"} of the episodes whose goal is (or is not) in the air.
    fn of(&self, air: bool) -> serde_json::Value {
        let (n, ok) = self
            .episodes
            .iter()
            .filter(|e| e.0 == air)
            .fold((0usize, 0usize), |(n, ok), e| {
                (n + 1, ok + usize::from(e.1))
            });
        serde_json::json!({
            "episodes": n,
            "success_rate": if n == 0 { None } else { Some(ok as f64 / n as f64) },
        })
    }
}

/// The test episodes of `eval`, rendered into a video as they run.
fn record(
    trainer: &mut Trainer,
    epoch: usize,
    args: &EvalArgs,
    path: &Path,
    split: &mut GoalSplit,
) -> Result<learner::EvalResult> {
    let size = args.video_size;
    anyhow::ensure!(
        (16..=2048).contains(&size),
        "--video-size {size}: between 16 and 2048 pixels"
    );
    let video = crate::video::Video::create(path, size, size)?;
    let (r, state) = trainer.evaluate_observed(
        epoch,
        args.episodes,
        |env| env.renderer(size, size).map(|r| (r, video)),
        &mut |state: &mut Result<(mujoco::Renderer, crate::video::Video), mujoco::RenderError>,
              env,
              episode,
              success| {
            split.observe(env, episode, success);
            if let Ok((renderer, video)) = state {
                let t = std::time::Instant::now();
                let frame = env.render(renderer);
                video.push(frame, episode, success, t.elapsed());
            }
        },
    );
    let (_, video) = state.context("offscreen rendering")?;
    let (frames, render, encode) = (video.frames, video.render_time, video.encode_time);
    let path = video.finish()?;
    let per = |d: std::time::Duration| d.as_secs_f64() * 1e3 / frames.max(1) as f64;
    eprintln!(
        "video: {} ({frames} frames of {size}x{size}: {:.1} ms to render, {:.1} ms to encode per frame)",
        path.display(),
        per(render),
        per(encode)
    );
    Ok(r)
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
