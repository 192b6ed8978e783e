//! `fetchrl learner | actor | evaluator`: the three processes of a distributed run. Each reads the
//! run's resolved `config.toml` from the run directory, so they agree on every size.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use fetch_env::Assets;
use learner::serve::{default_run_id, ipc_config, serve, ServeOptions};
use learner::{checkpoint, LearnerCore, TrainConfig};

/// Arguments every role takes.
#[derive(Args, Clone)]
pub struct RunArgs {
    /// The run directory holding config.toml (and metrics.jsonl, checkpoint/).
    #[arg(long, env = "FETCHRL_RUN_DIR")]
    pub run_dir: PathBuf,
    /// Namespaces the shared-memory services (hex). Default: derived from the run directory and
    /// its config, the same for every process of the run.
    #[arg(long, env = "FETCHRL_RUN_ID")]
    pub run_id: Option<String>,
}

impl RunArgs {
    pub fn load(&self) -> Result<(TrainConfig, u64)> {
        let path = self.run_dir.join("config.toml");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let cfg =
            TrainConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?;
        let run_id = match &self.run_id {
            Some(hex) => u64::from_str_radix(hex.trim_start_matches("0x"), 16)
                .with_context(|| format!("--run-id {hex:?} is not hexadecimal"))?,
            None => default_run_id(&self.run_dir, &text),
        };
        Ok((cfg, run_id))
    }
}

#[derive(Args)]
pub struct LearnerArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Continue from the run directory's checkpoint.
    #[arg(long)]
    pub resume: bool,
}

#[derive(Args)]
pub struct ActorArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// This actor's index; its seed is the run seed + index. Default: from the process id.
    #[arg(long, env = "FETCHRL_ACTOR_ID")]
    pub actor_id: Option<u32>,
    /// Environments stepped by this process.
    #[arg(long, default_value_t = 1)]
    pub envs: usize,
    /// Reach the learner over gRPC at this URL (e.g. http://10.0.0.5:50051) instead of iceoryx2
    /// shared memory on this host.
    #[arg(long, env = "FETCHRL_LEARNER")]
    pub learner: Option<String>,
    /// File with the shared token for a gRPC learner (else FETCHRL_TOKEN).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Reach a TLS learner (https URL), trusting this PEM CA certificate.
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
}

#[derive(Args)]
pub struct EvaluatorArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Test episodes per epoch (default: the config's eval_episodes).
    #[arg(long)]
    pub episodes: Option<usize>,
}

/// SIGTERM and SIGINT set the returned flag; the roles check it between steps.
pub fn shutdown_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, flag.clone()).context("installing signal handlers")?;
    }
    Ok(flag)
}

pub fn learner(args: LearnerArgs) -> Result<()> {
    let (cfg, run_id) = args.run.load()?;
    let shutdown = shutdown_flag()?;
    let mut core = LearnerCore::new(cfg.clone())?;
    if args.resume {
        checkpoint::restore(&mut core, &args.run.run_dir)?;
        eprintln!("learner: resumed at epoch {}", core.counters().epoch);
    }
    let opts = ServeOptions {
        run_dir: args.run.run_dir.clone(),
        ipc: ipc_config(&cfg, run_id),
        broadcast_every: if cfg.transport.broadcast_every == 0 {
            cfg.updates_per_episode as u64
        } else {
            cfg.transport.broadcast_every
        },
        final_eval_timeout: Duration::from_secs(120),
    };
    eprintln!(
        "learner: run {run_id:016x}, {} with {}, {} epochs",
        cfg.task, cfg.agent.algo, cfg.epochs
    );
    let report = serve(core, &opts, shutdown)?;
    eprintln!(
        "learner: done after {} episodes, {} updates; {} episodes refused, {} dropped; last success {}",
        report.episodes,
        report.updates,
        report.refusals.rejected,
        report.refusals.dropped,
        report.last_success.map_or("n/a".into(), |s| format!("{s:.2}"))
    );
    Ok(())
}

pub fn actor(args: ActorArgs) -> Result<()> {
    let (cfg, run_id) = args.run.load()?;
    let shutdown = shutdown_flag()?;
    let assets = Assets::locate()?;
    let actor_id = args.actor_id.unwrap_or_else(std::process::id);
    let opts = actor::ActorOptions {
        run_id,
        actor_id,
        task: cfg.task,
        reward_type: cfg.reward_type,
        seed: cfg.seed.wrapping_add(u64::from(actor_id)),
        envs: args.envs,
        noise_eps: cfg.agent.noise_eps,
        random_eps: cfg.agent.random_eps,
        replay: cfg.replay.clone(),
    };
    let mut link: Box<dyn transport::ActorLink> = match &args.learner {
        Some(url) => {
            let token = match &args.token_file {
                Some(p) => Some(
                    std::fs::read_to_string(p)
                        .with_context(|| format!("reading {}", p.display()))?
                        .trim()
                        .to_string(),
                ),
                None => std::env::var("FETCHRL_TOKEN")
                    .ok()
                    .filter(|t| !t.is_empty()),
            };
            Box::new(grpc::GrpcLink::with_tls(
                url,
                token.as_deref(),
                args.tls_ca.as_deref(),
                actor_id,
                shutdown.clone(),
            )?)
        }
        None => Box::new(transport::IpcLink::open(
            &format!("actor-{actor_id}"),
            ipc_config(&cfg, run_id),
            shutdown.clone(),
        )?),
    };
    eprintln!("actor {actor_id}: over {}", link.name());
    let report = actor::run(link.as_mut(), &opts, &assets, shutdown)?;
    let extra = link.describe();
    if !extra.is_empty() {
        eprintln!("actor {actor_id}: {} link: {extra}", link.name());
    }
    eprintln!(
        "actor {actor_id}: {} episodes, {} weight updates, waited {} ms on a full learner queue{}",
        report.episodes,
        report.weight_updates,
        report.throttled_ms,
        if report.run_finished {
            "; run finished"
        } else {
            ""
        }
    );
    Ok(())
}

pub fn evaluator(args: EvaluatorArgs) -> Result<()> {
    let (cfg, run_id) = args.run.load()?;
    let shutdown = shutdown_flag()?;
    let assets = Assets::locate()?;
    let opts = evaluator::EvaluatorOptions {
        ipc: ipc_config(&cfg, run_id),
        task: cfg.task,
        reward_type: cfg.reward_type,
        episodes: args.episodes.unwrap_or(cfg.eval_episodes),
        run_dir: args.run.run_dir.clone(),
        replay: cfg.replay.clone(),
    };
    let epochs = evaluator::run(&opts, &assets, shutdown)?;
    eprintln!(
        "evaluator: evaluated {epochs} epochs into {}",
        Path::new(&args.run.run_dir).join("metrics.jsonl").display()
    );
    Ok(())
}
