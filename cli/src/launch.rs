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

/// The learner (with `learner_flags`), the evaluator and `actors` actors of run `hex` in `run`,
/// each logging to `run/logs/<role>.log`.
fn spawn_roles(
    run: &Path,
    hex: &str,
    learner_flags: &[Option<&str>],
    actors: usize,
    envs_per_actor: usize,
) -> Result<Vec<Role>> {
    let logs = run.join("logs");
    let dir = run.display().to_string();
    let base = |role: &str| -> Vec<String> {
        vec![
            role.into(),
            "--run-dir".into(),
            dir.clone(),
            "--run-id".into(),
            hex.into(),
        ]
    };
    let mut learner = base("learner");
    learner.extend(learner_flags.iter().flatten().map(|f| f.to_string()));
    let mut roles = vec![
        spawn("learner", &learner, &logs)?,
        spawn("evaluator", &base("evaluator"), &logs)?,
    ];
    for i in 0..actors {
        let mut a = base("actor");
        a.extend([
            "--actor-id".into(),
            i.to_string(),
            "--envs".into(),
            envs_per_actor.to_string(),
        ]);
        roles.push(spawn(&format!("actor-{i}"), &a, &logs)?);
    }
    Ok(roles)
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

/// Update FLOPs per env step at and above which a learner's updates, not its actors' MuJoCo,
/// bound an epoch on the CPUs measured (an env step is 20 substeps, 0.75-1.1 ms of a core; one
/// core runs these updates at 60-100 GFLOP/s in f32). Push's fast preset (3 × 128) is 76 (DDPG),
/// 87 (TD3) and 121 (SAC) MFLOP a step; 3 × 256 at batch 1024 × 5 an episode is ~285, the
/// paper preset ~570.
const LEARNER_BOUND_FLOP_PER_STEP: f64 = 100e6;

/// The learner's threads beside `actors` actors on `cores` cores (the config or `--threads` can
/// say otherwise): the cores the actors leave, and one it shares with them where its updates
/// bound an epoch. There the actors wait for room in its queue, and on 2 cores with 1 actor a
/// second thread gave 1.3× (paper) and 1.4× (fast, 3 × 256) shorter Push epochs
/// (results/benchmarks/profile.md). Where the actor's MuJoCo bounds it, a second thread only
/// takes core time from the actor, at 1.3× the core time an update (Push DDPG at 3 × 128, Ice
/// Lake-SP: epochs 0.88× as long with 1 thread, the median of 7 interleaved pairs,
/// results/benchmarks/placement-icx.txt).
fn learner_threads(cfg: &TrainConfig, cores: usize, actors: usize) -> usize {
    let own = cores.saturating_sub(actors).max(1);
    let per_step = cfg.agent.update_flops() as f64 * cfg.updates_per_episode as f64
        / fetch_env::MAX_EPISODE_STEPS as f64;
    if per_step >= LEARNER_BOUND_FLOP_PER_STEP {
        (own + 1).min(cores.max(1))
    } else {
        own
    }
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
            let path = run.join("config.toml");
            cfg.write(&path)
                .with_context(|| format!("writing {}", path.display()))?;
            (cfg, run.clone(), true)
        }
        None => {
            let probe = crate::train_cmd::resolve_run(&args.spec, 1)?;
            let threads = learner_threads(&probe, cores(), actors);
            let cfg = prepare_run(&args.spec, &args.out, threads)?;
            (cfg, args.out.clone(), false)
        }
    };
    crate::provenance::record_start(&run, resume)?;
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
    let learner_flags = [
        resume.then_some("--resume"),
        grpc_fallback(&cfg).then_some("--grpc-fallback"),
    ];
    let mut roles = spawn_roles(&run, &hex, &learner_flags, actors, args.envs_per_actor)?;
    eprintln!(
        "training {} with {} ({:?} preset), seed {}, {} epochs: learner ({} thread(s), {}) + {actors} actor(s) + evaluator, MuJoCo {}, fetchrl {}, run {hex} → {} (logs in {})",
        cfg.task, cfg.agent.algo, cfg.preset, cfg.seed, cfg.epochs, cfg.agent.threads,
        crate::train_cmd::products(cfg.agent.matmul), mujoco::version_string(),
        crate::provenance::COMMIT, run.display(), logs.display()
    );

    let ipc =
        Ipc::open("train-cli", ipc_config(&cfg, run_id)).context("opening the status channel")?;
    let status_rx = ipc.status_subscriber()?;
    let mut watch = Watch::new(args, &cfg, &run);
    let ending = loop {
        if shutdown.load(Ordering::Relaxed) {
            break Ending::Failed("interrupted".into());
        }
        let mut status = None;
        status_rx.receive_latest(|b| status = StatusRecord::decode(b).ok())?;
        if let Some(s) = status.filter(|s| s.run_id == run_id) {
            watch.show(s);
        }
        if let Some(ending) = watch.reap(&mut roles)? {
            break ending;
        }
        if watch.solved_now() {
            break Ending::Solved;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    // SIGTERM to the roles still running: the learner checkpoints on its way out.
    terminate(&mut roles);
    watch.bar.finish_and_clear();
    match ending {
        Ending::Failed(f) => bail!("training stopped: {f}"),
        Ending::Solved => eprintln!("{}", crate::train_cmd::STOPPED_SOLVED),
        Ending::Finished => {}
    }
    crate::train_cmd::summarise(&run, started.elapsed(), args.json)
}

/// Why the launcher stopped watching its roles.
enum Ending {
    /// The learner trained its epochs and it and the evaluator exited.
    Finished,
    /// `--until-solved`, and a solve check passed.
    Solved,
    /// A role failed, or the launcher was interrupted.
    Failed(String),
}

/// The launcher's view of a running run: a progress line from the learner's status records,
/// its roles' exits, and (with `--until-solved`) whether the evaluator has found it solved.
struct Watch<'a> {
    run: &'a Path,
    quiet: bool,
    until_solved: bool,
    bar: ProgressBar,
    /// The status record the progress line last showed, and when.
    last: Option<(Instant, StatusRecord)>,
    /// The last epoch printed with `--quiet`.
    shown_epoch: u32,
    learner_done: bool,
    /// When the metrics were last read for a passing check (at most once a second).
    solved_looked: Instant,
}

impl<'a> Watch<'a> {
    fn new(args: &TrainArgs, cfg: &TrainConfig, run: &'a Path) -> Watch<'a> {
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
        Watch {
            run,
            quiet: args.quiet,
            until_solved: args.until_solved,
            bar,
            last: None,
            shown_epoch: 0,
            learner_done: false,
            solved_looked: Instant::now(),
        }
    }

    /// Takes in the run's latest status: rates over at least a second, or a new epoch.
    fn show(&mut self, s: StatusRecord) {
        let now = Instant::now();
        if s.state == RunState::Done {
            self.learner_done = true;
        }
        let Some((t0, s0)) = &self.last else {
            self.last = Some((now, s));
            return;
        };
        let dt = now.duration_since(*t0).as_secs_f64().max(1e-3);
        if dt <= 1.0 && s.epoch == s0.epoch {
            return;
        }
        self.bar.set_position(u64::from(s.epoch));
        self.bar.set_message(format!(
            "success {:.2}  {:.0} env steps/s  {:.0} updates/s  refused {} dropped {}",
            s.last_success,
            (s.env_steps - s0.env_steps) as f64 / dt,
            (s.updates - s0.updates) as f64 / dt,
            s.rejected,
            s.dropped
        ));
        if self.quiet && s.epoch != self.shown_epoch {
            eprintln!(
                "epoch {} of {}: {} env steps, {} updates, last success {:.2}",
                s.epoch, s.epochs, s.env_steps, s.updates, s.last_success
            );
            self.shown_epoch = s.epoch;
        }
        self.last = Some((now, s));
    }

    /// Notes the roles that exited: a failure ends the run, as does a learner that is done once
    /// it and the evaluator have exited.
    fn reap(&mut self, roles: &mut [Role]) -> Result<Option<Ending>> {
        for r in roles.iter_mut().filter(|r| r.status.is_none()) {
            let Some(st) = r.child.try_wait()? else {
                continue;
            };
            r.status = Some(st);
            if !st.success() {
                let log = tail(&r.log, 15);
                return Ok(Some(Ending::Failed(format!(
                    "{} exited with {st}; its log ends:\n{log}",
                    r.name
                ))));
            }
            if r.name == "learner" {
                self.learner_done = true;
            }
        }
        let exited = |name: &str| roles.iter().any(|r| r.name == name && r.status.is_some());
        let finished = self.learner_done && exited("learner") && exited("evaluator");
        Ok(finished.then_some(Ending::Finished))
    }

    /// With `--until-solved`: whether a solve check has passed.
    fn solved_now(&mut self) -> bool {
        if !self.until_solved || self.solved_looked.elapsed() < Duration::from_secs(1) {
            return false;
        }
        self.solved_looked = Instant::now();
        crate::train_cmd::solved(self.run)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::Algo;
    use fetch_env::Task;
    use learner::Preset;

    fn threads(preset: Preset, task: Task, algo: Algo, cores: usize, actors: usize) -> usize {
        learner_threads(&TrainConfig::preset(preset, task, algo), cores, actors)
    }

    #[test]
    fn the_learner_shares_the_actors_core_only_where_its_updates_bound_an_epoch() {
        // Push's fast 3 × 128 updates: the actor's MuJoCo is the bound.
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Ddpg, 2, 1), 1);
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Td3, 2, 1), 1);
        // SAC's twice-critic actor phase, 3 × 256 and the paper's 2000 updates: the learner.
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Sac, 2, 1), 2);
        assert_eq!(
            threads(Preset::Fast, Task::PickAndPlace, Algo::Ddpg, 2, 1),
            2
        );
        assert_eq!(threads(Preset::Paper, Task::Push, Algo::Ddpg, 2, 1), 2);
        // More cores: the ones the actors leave, and the shared one where the learner bounds.
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Ddpg, 8, 2), 6);
        assert_eq!(threads(Preset::Paper, Task::Push, Algo::Ddpg, 8, 2), 7);
        // Never more threads than cores, never none.
        assert_eq!(threads(Preset::Paper, Task::Push, Algo::Ddpg, 1, 1), 1);
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Ddpg, 2, 3), 1);
    }
}
