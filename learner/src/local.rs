//! A local run: the learner, its actors and the evaluator as child processes of this one on this
//! host, over iceoryx2 — what `fetchrl train` runs by default. The processes are `fetchrl`'s own
//! roles (`fetchrl learner | actor | evaluator`), started from the binary's path; this module
//! starts them, watches them until the run ends, and stops them.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use train_config::{GrpcConfig, TrainConfig};
use transport::wire::{RunState, StatusRecord};
use transport::Ipc;

use crate::serve::ipc_config;
use crate::Error;

/// SIGTERM and SIGINT set the returned flag; a role or launcher checks it between steps.
pub fn shutdown_flag() -> std::io::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, flag.clone())?;
    }
    Ok(flag)
}

/// Starts `fetchrl ARGS` (the binary at `fetchrl`) with stdout and stderr into files, and
/// SIGTERM to the child if this process dies (a killed sweep or bench leaves no training
/// behind).
pub fn spawn_fetchrl(
    fetchrl: &Path,
    args: &[String],
    stdout: &Path,
    stderr: &Path,
) -> Result<Child, Error> {
    use std::os::unix::process::CommandExt;
    let create = |p: &Path| {
        std::fs::File::create(p).map_err(|error| Error::Io {
            path: p.display().to_string(),
            error,
        })
    };
    let (out, err) = (create(stdout)?, create(stderr)?);
    let mut cmd = Command::new(fetchrl);
    cmd.args(args).stdin(Stdio::null()).stdout(out).stderr(err);
    // SAFETY: prctl(2) only, between fork and exec; it touches no memory of this process.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.spawn().map_err(|error| Error::Io {
        path: format!("{} {}", fetchrl.display(), args.join(" ")),
        error,
    })
}

/// What a local run is made of.
pub struct LocalRun<'a> {
    /// The `fetchrl` binary the roles are started from.
    pub fetchrl: &'a Path,
    /// The run directory, holding the run's `config.toml`.
    pub run: &'a Path,
    pub cfg: &'a TrainConfig,
    /// The learner continues from the run's checkpoint.
    pub resume: bool,
    pub actors: usize,
    pub envs_per_actor: usize,
    /// Stop once a solve check has passed.
    pub until_solved: bool,
}

/// Why the launcher stopped watching its roles.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// The learner trained its epochs and it and the evaluator exited.
    Finished,
    /// `until_solved`, and a solve check passed.
    Solved,
    /// A role failed, or the launcher was interrupted.
    Failed(String),
}

/// One role's process.
struct Role {
    name: String,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

impl LocalRun<'_> {
    /// A fresh id for the run's shared-memory services (every role gets it).
    fn run_id() -> u64 {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        (t.as_nanos() as u64) ^ (u64::from(std::process::id()) << 40)
    }

    /// Starts the roles and watches them until the run ends, `shutdown` is set or a role fails;
    /// `progress` gets every status record of the run. The roles still running are then sent
    /// SIGTERM (the learner checkpoints on its way out).
    pub fn run(
        &self,
        shutdown: &AtomicBool,
        progress: &mut dyn FnMut(&StatusRecord),
    ) -> Result<Ending, Error> {
        check_sizes(self)?;
        let run_id = Self::run_id();
        let hex = format!("{run_id:016x}");
        let mut roles = self.spawn_roles(&hex)?;
        let ipc = Ipc::open("train-cli", ipc_config(self.cfg, run_id))?;
        let status_rx = ipc.status_subscriber()?;
        let mut watch = Watch::new(self.run, self.until_solved);
        let ending = loop {
            if shutdown.load(Ordering::Relaxed) {
                break Ending::Failed("interrupted".into());
            }
            let mut status = None;
            status_rx.receive_latest(|b| status = StatusRecord::decode(b).ok())?;
            if let Some(s) = status.filter(|s| s.run_id == run_id) {
                watch.learner_done |= s.state == RunState::Done;
                progress(&s);
            }
            if let Some(ending) = watch.reap(&mut roles) {
                break ending;
            }
            if watch.solved_now() {
                break Ending::Solved;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        terminate(&mut roles);
        Ok(ending)
    }

    /// The learner, the evaluator and the actors, each logging to `run/logs/<role>.log`.
    fn spawn_roles(&self, hex: &str) -> Result<Vec<Role>, Error> {
        let logs = self.run.join("logs");
        std::fs::create_dir_all(&logs).map_err(|error| Error::Io {
            path: logs.display().to_string(),
            error,
        })?;
        let dir = self.run.display().to_string();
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
        if self.resume {
            learner.push("--resume".into());
        }
        if grpc_fallback(self.cfg) {
            learner.push("--grpc-fallback".into());
        }
        let spawn = |name: &str, args: &[String]| -> Result<Role, Error> {
            let log = logs.join(format!("{name}.log"));
            let child = spawn_fetchrl(self.fetchrl, args, &log, &log)?;
            Ok(Role {
                name: name.to_string(),
                child,
                log,
                status: None,
            })
        };
        let mut roles = vec![
            spawn("learner", &learner)?,
            spawn("evaluator", &base("evaluator"))?,
        ];
        for i in 0..self.actors {
            let mut a = base("actor");
            a.extend([
                "--actor-id".into(),
                i.to_string(),
                "--envs".into(),
                self.envs_per_actor.to_string(),
            ]);
            roles.push(spawn(&format!("actor-{i}"), &a)?);
        }
        Ok(roles)
    }
}

/// The run's sizes that a launch cannot start with, said before anything is started.
fn check_sizes(r: &LocalRun) -> Result<(), Error> {
    if r.actors == 0 || r.actors > r.cfg.transport.max_actors {
        return Err(Error::Config(format!(
            "{} actor(s): between 1 and transport.max_actors = {} (raise it with --set \
             transport.max_actors=N)",
            r.actors, r.cfg.transport.max_actors
        )));
    }
    Ok(())
}

/// Several local runs at once (seeds side by side, a sweep's cells) must not collide on the
/// default gRPC port: when the run asked for nothing else, the learner takes a free port if the
/// default is taken (`fetchrl status --run-dir DIR` finds it in DIR/grpc.addr). The learner decides
/// at bind time, as a check here would race with another run binding between. An explicitly
/// configured address is left alone, so a clash there still fails loudly.
fn grpc_fallback(cfg: &TrainConfig) -> bool {
    cfg.grpc.enabled && cfg.grpc.bind == GrpcConfig::default().bind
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

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// The launcher's view of a running run: its roles' exits, and (with `until_solved`) whether
/// the evaluator has found it solved.
struct Watch<'a> {
    run: &'a Path,
    until_solved: bool,
    learner_done: bool,
    /// When the metrics were last read for a passing check (at most once a second).
    solved_looked: Instant,
}

impl<'a> Watch<'a> {
    fn new(run: &'a Path, until_solved: bool) -> Watch<'a> {
        Watch {
            run,
            until_solved,
            learner_done: false,
            solved_looked: Instant::now(),
        }
    }

    /// Notes the roles that exited: a failure ends the run, as does a learner that is done once
    /// it and the evaluator have exited.
    fn reap(&mut self, roles: &mut [Role]) -> Option<Ending> {
        for r in roles.iter_mut().filter(|r| r.status.is_none()) {
            let st = match r.child.try_wait() {
                Ok(Some(st)) => st,
                Ok(None) => continue,
                Err(e) => return Some(Ending::Failed(format!("waiting for the {}: {e}", r.name))),
            };
            r.status = Some(st);
            if !st.success() {
                let log = tail(&r.log, 15);
                return Some(Ending::Failed(format!(
                    "{} exited with {st}; its log ends:\n{log}",
                    r.name
                )));
            }
            if r.name == "learner" {
                self.learner_done = true;
            }
        }
        let exited = |name: &str| roles.iter().any(|r| r.name == name && r.status.is_some());
        let finished = self.learner_done && exited("learner") && exited("evaluator");
        finished.then_some(Ending::Finished)
    }

    /// With `until_solved`: whether a solve check has passed.
    fn solved_now(&mut self) -> bool {
        if !self.until_solved || self.solved_looked.elapsed() < Duration::from_secs(1) {
            return false;
        }
        self.solved_looked = Instant::now();
        solved(self.run)
    }
}

/// Whether the run's metrics hold a passing solve check (a file that cannot be read holds none).
pub fn solved(run: &Path) -> bool {
    run_dir::metrics::read_or_none(run)
        .is_ok_and(|epochs| run_dir::metrics::solved_at(&epochs).is_some())
}
