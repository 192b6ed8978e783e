//! `fetchrl learner | actor | evaluator`: the three processes of a distributed run. Each reads the
//! run's resolved `config.toml` from the run directory, so they agree on every size.

use std::path::{Path, PathBuf};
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
    /// Seconds to wait for the run's config.toml to appear (written by `learner --init`).
    #[arg(long, env = "FETCHRL_WAIT_CONFIG_S", default_value_t = 0)]
    pub wait_config_s: u64,
}

impl RunArgs {
    pub fn load(&self) -> Result<(TrainConfig, u64)> {
        // A learner started beside us (compose, Kubernetes) may still be writing the config.
        let wait = Duration::from_secs(self.wait_config_s);
        let (text, cfg) = run_dir::config::read_text_waiting(&self.run_dir, wait)?;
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
    /// Continue from the checkpoint when the run directory has one, else start afresh (for a
    /// learner that its orchestrator restarts).
    #[arg(long = "continue", env = "FETCHRL_CONTINUE", conflicts_with = "resume")]
    pub continue_run: bool,
    /// Start a fresh run: resolve the config from the flags below (or FETCHRL_* variables) and
    /// write it into the run directory, as `fetchrl train` does for the processes it launches.
    #[arg(long, env = "FETCHRL_INIT")]
    pub init: bool,
    /// When grpc.bind is taken, serve on a free port instead (what `fetchrl train` asks for runs
    /// side by side; the address goes to grpc.addr).
    #[arg(long, hide = true)]
    pub grpc_fallback: bool,
    #[command(flatten)]
    pub spec: crate::train_cmd::RunSpec,
}

#[derive(Args)]
pub struct ActorArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// This actor's index; its seed is the run seed + index. Default: from the process id.
    #[arg(long, env = "FETCHRL_ACTOR_ID")]
    pub actor_id: Option<u32>,
    /// Environments stepped by this process.
    #[arg(long, env = "FETCHRL_ENVS", default_value_t = 1)]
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

/// An actor id unique across hosts and containers (where every process may be pid 1): a hash of
/// the host name and the pid. A restarted container keeps its host name, so it keeps its id.
fn default_actor_id() -> u32 {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .unwrap_or_default();
    // FNV-1a: stable across builds, unlike std's hasher.
    let mut h: u32 = 0x811c_9dc5;
    for b in host.trim().bytes().chain(std::process::id().to_le_bytes()) {
        h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
    }
    // Small ids stay free for `fetchrl train`'s own actors (0..N).
    h | 0x8000_0000
}

pub fn learner(args: LearnerArgs) -> Result<()> {
    let dir = &args.run.run_dir;
    let resume = args.resume || (args.continue_run && checkpoint::exists(dir));
    if resume {
        // The run's config.toml stays as it is (`train --resume --epochs N` extends it there);
        // only a lost one is recovered from the checkpoint.
        if !run_dir::config::path(dir).exists() {
            run_dir::config::write(dir, &checkpoint::load_config(dir)?)?;
        }
    } else if args.init {
        crate::train_cmd::prepare_run(&args.spec, dir, crate::train_cmd::cores())?;
    }
    let (cfg, run_id) = args.run.load()?;
    let shutdown = learner::local::shutdown_flag()?;
    let mut core = LearnerCore::new(cfg.clone())?;
    if resume {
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
        grpc_fallback: args.grpc_fallback,
        resumed: resume,
    };
    eprintln!(
        "learner: run {run_id:016x}, {} with {}, {} epochs",
        cfg.task, cfg.agent.algo, cfg.epochs
    );
    let report = serve(core, &opts, shutdown)?;
    report.life().record(dir);
    eprintln!(
        "learner: done after {} episodes, {} updates; {} episodes refused, {} dropped; last success {}",
        report.episodes,
        report.updates,
        report.refusals.rejected,
        report.refusals.dropped,
        report.last_success.map_or("n/a".into(), |s| format!("{s:.2}"))
    );
    anyhow::ensure!(
        !report.last_checkpoint_failed,
        "the last checkpoint could not be written ({} failed in all); {} holds {}",
        report.checkpoint_failures,
        checkpoint::dir_of(dir).display(),
        report
            .last_checkpoint_epoch
            .map_or("no checkpoint of this session".into(), |e| format!(
                "the checkpoint of epoch {e}"
            ))
    );
    Ok(())
}

/// The shared token of a gRPC learner: `--token-file`, else FETCHRL_TOKEN.
pub(crate) fn read_token(file: Option<&Path>) -> Result<Option<String>> {
    match file {
        Some(p) => Ok(Some(
            std::fs::read_to_string(p)
                .with_context(|| format!("reading {}", p.display()))?
                .trim()
                .to_string(),
        )),
        None => Ok(std::env::var("FETCHRL_TOKEN")
            .ok()
            .filter(|t| !t.is_empty())),
    }
}

/// Asks a gRPC learner for its resolved config and run id (an actor on another host has no run
/// directory of the learner's), retrying for `wait_s` while the learner starts; the config is
/// written into this actor's run directory for the record.
fn fetch_run_config(
    url: &str,
    token: Option<&str>,
    ca: Option<&Path>,
    run_dir: &Path,
    wait_s: u64,
) -> Result<(TrainConfig, u64)> {
    let deadline = std::time::Instant::now() + Duration::from_secs(wait_s);
    let reply = loop {
        let attempt = grpc::Client::connect_tls(url, token, ca).and_then(|mut c| c.run_config());
        match attempt {
            Ok(r) => break r,
            // A refused token stays refused: say so now rather than after the wait.
            Err(e) if e.is_refused() => {
                anyhow::bail!("{url} refused this actor's token: {e}")
            }
            Err(e) if std::time::Instant::now() >= deadline => {
                return Err(e).with_context(|| format!("asking {url} for the run's config"))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(500)),
        }
    };
    let cfg = run_dir::config::write_text(run_dir, &reply.config_toml)
        .with_context(|| format!("the config served by {url}"))?;
    Ok((cfg, reply.run_id))
}

pub fn actor(args: ActorArgs) -> Result<()> {
    let token = read_token(args.token_file.as_deref())?;
    let (cfg, run_id) = match &args.learner {
        Some(url) if !run_dir::config::path(&args.run.run_dir).exists() => fetch_run_config(
            url,
            token.as_deref(),
            args.tls_ca.as_deref(),
            &args.run.run_dir,
            args.run.wait_config_s,
        )?,
        _ => args.run.load()?,
    };
    let shutdown = learner::local::shutdown_flag()?;
    let assets = Assets::locate()?;
    let actor_id = args.actor_id.unwrap_or_else(default_actor_id);
    let opts = actor::ActorOptions {
        run_id,
        actor_id,
        task: cfg.task,
        reward_type: cfg.reward_type,
        grasped_starts: cfg.grasped_starts,
        seed: cfg.seed.wrapping_add(u64::from(actor_id)),
        envs: args.envs,
        noise_eps: cfg.agent.noise_eps,
        random_eps: cfg.agent.random_eps,
        replay: cfg.replay.clone(),
    };
    let mut link: Box<dyn transport::ActorLink> = match &args.learner {
        Some(url) => Box::new(grpc::GrpcLink::with_tls(
            url,
            token.as_deref(),
            args.tls_ca.as_deref(),
            actor_id,
            shutdown.clone(),
        )?),
        None => Box::new(transport::IpcLink::open(
            &format!("actor-{actor_id}"),
            ipc_config(&cfg, run_id),
            shutdown.clone(),
        )?),
    };
    eprintln!("actor {actor_id}: over {}", link.kind());
    let report = actor::run(link.as_mut(), &opts, &assets, shutdown)?;
    report
        .life(&format!("actor-{actor_id}"))
        .record(&args.run.run_dir);
    let extra = link.describe();
    if !extra.is_empty() {
        eprintln!("actor {actor_id}: {} link: {extra}", link.kind());
    }
    eprintln!(
        "actor {actor_id}: {} episodes, {} weight updates to version {} ({} refused, {} older than held), waited {} ms on a full learner queue{}",
        report.episodes,
        report.weight_updates,
        report.weight_version,
        report.refused_weights,
        report.older_weights,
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
    let shutdown = learner::local::shutdown_flag()?;
    let assets = Assets::locate()?;
    let opts = evaluator::EvaluatorOptions {
        ipc: ipc_config(&cfg, run_id),
        task: cfg.task,
        reward_type: cfg.reward_type,
        episodes: args.episodes.unwrap_or(cfg.eval_episodes),
        run_dir: args.run.run_dir.clone(),
        replay: cfg.replay.clone(),
        solve: evaluator::SolveRule::from(cfg.solve),
    };
    let report = evaluator::run(&opts, &assets, shutdown)?;
    report.life().record(&args.run.run_dir);
    eprintln!(
        "evaluator: evaluated to epoch {} ({} scored by this process) into {}",
        report.last_epoch,
        report.scored,
        run_dir::metrics::path(&args.run.run_dir).display()
    );
    Ok(())
}
