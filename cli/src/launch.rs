//! `fetchrl train` as the embedded local default: one learner, N actors and one evaluator as child
//! processes on this host over iceoryx2, one progress bar, Ctrl-C forwarded to every child, and a
//! non-zero exit when any child fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use learner::serve::ipc_config;
use learner::{checkpoint, TrainConfig};
use transport::wire::{RunState, StatusRecord};
use transport::Ipc;

use crate::roles_cmd::shutdown_flag;
use crate::train_cmd::{cores, prepare_run, TrainArgs};

struct Role {
    name: String,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

fn spawn(name: &str, args: &[String], logs: &Path) -> Result<Role> {
    let log = logs.join(format!("{name}.log"));
    let file =
        std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let exe = std::env::current_exe().context("locating the fetchrl binary")?;
    let child = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(file.try_clone()?)
        .stderr(file)
        .spawn()
        .with_context(|| format!("starting the {name}"))?;
    Ok(Role {
        name: name.to_string(),
        child,
        log,
        status: None,
    })
}

fn terminate(roles: &mut [Role]) {
    for r in roles.iter_mut().filter(|r| r.status.is_none()) {
        // SAFETY: kill(2) on our own child's pid; no memory is touched.
        unsafe {
            libc::kill(r.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    for r in roles.iter_mut().filter(|r| r.status.is_none()) {
        while Instant::now() < deadline {
            if let Ok(Some(s)) = r.child.try_wait() {
                r.status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if r.status.is_none() {
            let _ = r.child.kill();
            r.status = r.child.wait().ok();
        }
    }
}

/// Several local runs at once (seeds side by side, a sweep's cells) must not collide on the
/// default gRPC port: when the run asked for nothing else, the learner takes a free port if the
/// default is taken (`fetchrl status --run-dir DIR` finds it in DIR/grpc.addr). The learner decides
/// at bind time, as a check here would race with another run binding between. An explicitly
/// configured address is left alone, so a clash there still fails loudly.
fn grpc_fallback(cfg: &TrainConfig) -> bool {
    cfg.grpc.enabled && cfg.grpc.bind == learner::GrpcConfig::default().bind
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

pub fn train_distributed(args: &TrainArgs) -> Result<()> {
    let started = Instant::now();
    let actors = args
        .actors
        .unwrap_or_else(|| cores().saturating_sub(1).max(1));
    let (cfg, run, resume): (TrainConfig, PathBuf, bool) = match &args.resume {
        Some(run) => {
            let mut cfg = checkpoint::load_config(run)?;
            if let Some(e) = args.spec.epochs {
                cfg.epochs = e;
            }
            std::fs::write(run.join("config.toml"), cfg.to_toml())?;
            (cfg, run.clone(), true)
        }
        None => {
            // The learner gets the cores the actors leave plus one it shares with them: actors
            // spend most of an epoch waiting for room in the learner's queue (the replay ratio
            // holds them back), so on 2 cores with 1 actor a 2-thread learner gives 1.3× (paper)
            // and 1.4× (fast) shorter Push epochs than 1 thread (results/benchmarks/profile.md).
            let threads = (cores() + 1).saturating_sub(actors).clamp(1, cores());
            let cfg = prepare_run(&args.spec, &args.out, threads)?;
            (cfg, args.out.clone(), false)
        }
    };
    if args.until_solved && resume && crate::train_cmd::solved(&run) {
        eprintln!(
            "{} is solved already: {}",
            run.display(),
            crate::train_cmd::STOPPED_SOLVED
        );
        return crate::train_cmd::summarise(&run, started.elapsed(), args.json);
    }
    anyhow::ensure!(actors >= 1, "--actors must be at least 1");
    anyhow::ensure!(
        actors <= cfg.transport.max_actors,
        "--actors {actors} exceeds transport.max_actors = {} (raise it with --set transport.max_actors=N)",
        cfg.transport.max_actors
    );
    let shutdown = shutdown_flag()?;
    let run_id = {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        (t.as_nanos() as u64) ^ (u64::from(std::process::id()) << 40)
    };
    let hex = format!("{run_id:016x}");
    let logs = run.join("logs");
    std::fs::create_dir_all(&logs)?;
    let dir = run.display().to_string();
    let base = |role: &str| {
        vec![
            role.to_string(),
            "--run-dir".into(),
            dir.clone(),
            "--run-id".into(),
            hex.clone(),
        ]
    };

    let mut roles = Vec::new();
    let mut learner_args = base("learner");
    if resume {
        learner_args.push("--resume".into());
    }
    if grpc_fallback(&cfg) {
        learner_args.push("--grpc-fallback".into());
    }
    roles.push(spawn("learner", &learner_args, &logs)?);
    roles.push(spawn("evaluator", &base("evaluator"), &logs)?);
    for i in 0..actors {
        let mut a = base("actor");
        a.extend([
            "--actor-id".into(),
            i.to_string(),
            "--envs".into(),
            args.envs_per_actor.to_string(),
        ]);
        roles.push(spawn(&format!("actor-{i}"), &a, &logs)?);
    }
    eprintln!(
        "training {} with {} ({:?} preset), seed {}, {} epochs: learner ({} thread(s), {}) + {actors} actor(s) + evaluator, run {hex} → {} (logs in {})",
        cfg.task, cfg.agent.algo, cfg.preset, cfg.seed, cfg.epochs, cfg.agent.threads,
        crate::train_cmd::products(cfg.agent.matmul), run.display(), logs.display()
    );

    let ipc =
        Ipc::open("train-cli", ipc_config(&cfg, run_id)).context("opening the status channel")?;
    let status_rx = ipc.status_subscriber()?;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.epochs as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} epochs  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let mut last: Option<(Instant, StatusRecord)> = None;
    let mut shown_epoch = 0u32;
    let mut failure: Option<String> = None;
    let mut learner_done = false;
    // --until-solved: the evaluator's metrics are read at most once a second.
    let mut solved_looked = Instant::now();
    let mut stopped_solved = false;
    loop {
        if shutdown.load(Ordering::Relaxed) {
            failure = Some("interrupted".into());
            break;
        }
        let mut status = None;
        status_rx.receive_latest(|b| status = StatusRecord::decode(b).ok())?;
        if let Some(s) = status.filter(|s| s.run_id == run_id) {
            let now = Instant::now();
            if let Some((t0, s0)) = &last {
                let dt = now.duration_since(*t0).as_secs_f64().max(1e-3);
                if dt > 1.0 || s.epoch != s0.epoch {
                    bar.set_position(u64::from(s.epoch));
                    bar.set_message(format!(
                        "success {:.2}  {:.0} env steps/s  {:.0} updates/s  refused {} dropped {}",
                        s.last_success,
                        (s.env_steps - s0.env_steps) as f64 / dt,
                        (s.updates - s0.updates) as f64 / dt,
                        s.rejected,
                        s.dropped
                    ));
                    if args.quiet && s.epoch != shown_epoch {
                        eprintln!(
                            "epoch {} of {}: {} env steps, {} updates, last success {:.2}",
                            s.epoch, s.epochs, s.env_steps, s.updates, s.last_success
                        );
                        shown_epoch = s.epoch;
                    }
                    last = Some((now, s));
                }
            } else {
                last = Some((now, s));
            }
            if s.state == RunState::Done {
                learner_done = true;
            }
        }
        for r in roles.iter_mut().filter(|r| r.status.is_none()) {
            if let Some(st) = r.child.try_wait()? {
                r.status = Some(st);
                if !st.success() {
                    failure = Some(format!(
                        "{} exited with {st}; its log ends:\n{}",
                        r.name,
                        tail(&r.log, 15)
                    ));
                } else if r.name == "learner" {
                    learner_done = true;
                }
            }
        }
        if failure.is_some() {
            break;
        }
        if args.until_solved && solved_looked.elapsed() >= Duration::from_secs(1) {
            solved_looked = Instant::now();
            if crate::train_cmd::solved(&run) {
                // SIGTERM below: the learner checkpoints on its way out.
                stopped_solved = true;
                break;
            }
        }
        let learner_exited = roles
            .iter()
            .any(|r| r.name == "learner" && r.status.is_some());
        let evaluator_exited = roles
            .iter()
            .any(|r| r.name == "evaluator" && r.status.is_some());
        if learner_done && learner_exited && evaluator_exited {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    terminate(&mut roles);
    bar.finish_and_clear();
    if let Some(f) = failure {
        bail!("training stopped: {f}");
    }
    if stopped_solved {
        eprintln!("{}", crate::train_cmd::STOPPED_SOLVED);
    }
    crate::train_cmd::summarise(&run, started.elapsed(), args.json)
}
