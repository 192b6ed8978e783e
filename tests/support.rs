//! Helpers for the cross-process tests: the fetchrl binary, run directories, processes that are
//! killed when a test ends, and waiting on a run's status.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use learner::serve::ipc_config;
use learner::TrainConfig;
use transport::wire::StatusRecord;
use transport::Ipc;

/// The release binary the workspace build produced (override with FETCHRL_BIN).
pub fn fetchrl_bin() -> PathBuf {
    if let Ok(p) = std::env::var("FETCHRL_BIN") {
        return PathBuf::from(p);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf();
    for profile in ["release", "debug"] {
        let p = root.join("target").join(profile).join("fetchrl");
        if p.is_file() {
            return p;
        }
    }
    panic!(
        "no fetchrl binary under target/: run `cargo build --release` first (or set FETCHRL_BIN)"
    );
}

/// A loopback port free when asked (a learner that must keep its address across restarts
/// binds it; port 0 would move).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A fresh run directory under the system temp dir.
pub fn run_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fetchrl-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create run dir");
    d
}

/// Writes a resolved config for `task`/`algo` with `sets` overrides into `dir/config.toml`.
pub fn write_config(dir: &Path, task: &str, algo: &str, sets: &[&str]) -> TrainConfig {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let cfg = TrainConfig::resolve(
        learner::Preset::Baselines,
        task.parse().expect("task"),
        algo.parse().expect("algo"),
        None,
        &sets,
    )
    .expect("config");
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).expect("write config");
    std::fs::write(dir.join("metrics.jsonl"), "").expect("metrics");
    cfg
}

/// A child process that is killed when dropped, with its output in a log file.
pub struct Proc {
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    /// Starts `fetchrl ARGS`; it gets SIGKILL if the test process dies first (a killed test
    /// run leaves no learner or actor behind, a stopped one included).
    pub fn spawn(args: &[&str], log: PathBuf) -> Proc {
        use std::os::unix::process::CommandExt;
        let f = std::fs::File::create(&log).expect("log file");
        let mut cmd = Command::new(fetchrl_bin());
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(f.try_clone().expect("dup"))
            .stderr(f);
        // SAFETY: prctl(2) only, between fork and exec; it touches no memory of this process.
        unsafe {
            cmd.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.spawn().expect("spawn fetchrl");
        Proc { child, log }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.pid(), sig);
        }
    }

    /// Waits up to `limit` for exit; returns the exit status.
    pub fn wait_for(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    pub fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Reads a run's status from the learner over iceoryx2.
pub struct StatusWatch {
    _ipc: Ipc,
    rx: transport::ipc::Receiver,
    run_id: u64,
}

impl StatusWatch {
    pub fn new(cfg: &TrainConfig, run_id: u64) -> StatusWatch {
        let ipc = Ipc::open("test-watch", ipc_config(cfg, run_id)).expect("ipc");
        let rx = ipc.status_subscriber().expect("status");
        StatusWatch {
            _ipc: ipc,
            rx,
            run_id,
        }
    }

    pub fn latest(&self) -> Option<StatusRecord> {
        let mut s = None;
        self.rx
            .receive_latest(|b| s = StatusRecord::decode(b).ok())
            .ok()?;
        s.filter(|s| s.run_id == self.run_id)
    }

    /// Polls until `pred` holds for the newest status, up to `limit`.
    pub fn wait_until(
        &self,
        limit: Duration,
        mut pred: impl FnMut(&StatusRecord) -> bool,
    ) -> StatusRecord {
        let deadline = Instant::now() + limit;
        let mut last = None;
        while Instant::now() < deadline {
            if let Some(s) = self.latest() {
                if pred(&s) {
                    return s;
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("status condition not reached within {limit:?}; last status {last:?}");
    }
}

/// The metrics lines of a run.
pub fn metrics(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Episodes an actor reported sending in its exit line (`actor N: E episodes, ...`).
pub fn episodes_sent(log: &str) -> u64 {
    log.lines()
        .find(|l| l.contains(" episodes, "))
        .and_then(|l| l.split(": ").nth(1))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

/// (version held, weights ignored as older than held) from an actor's exit line
/// (`... weight updates to version V (R refused, K older than held) ...`).
pub fn weights_at_exit(log: &str) -> Option<(u64, u64)> {
    let line = log
        .lines()
        .find(|l| l.contains(" weight updates to version "))?;
    let rest = line.split(" weight updates to version ").nth(1)?;
    let version = rest.split_whitespace().next()?.parse().ok()?;
    let older = rest
        .split(" refused, ")
        .nth(1)?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some((version, older))
}

/// One actor's line of the learner's books at exit (`learner: actor N over T: S sequence numbers:
/// A stored, R rejected, G lost in gaps, L lost in a learner restart; D resent duplicates`).
#[derive(Debug, Clone, PartialEq)]
pub struct ActorBooks {
    /// `actor N over T`.
    pub actor: String,
    pub sequences: u64,
    pub stored: u64,
    pub rejected: u64,
    pub gaps: u64,
    pub lost_in_restart: u64,
    pub duplicates: u64,
}

impl ActorBooks {
    /// Every sequence number is stored, refused, lost in a gap or lost in a restart.
    pub fn balances(&self) -> bool {
        self.sequences == self.stored + self.rejected + self.gaps + self.lost_in_restart
    }
}

/// The learner's books at exit, one entry per actor, from its log.
pub fn learner_books(log: &str) -> Vec<ActorBooks> {
    log.lines()
        .filter_map(|l| {
            let (head, counts) = l.split_once(" sequence numbers: ")?;
            let (actor, sequences) = head.strip_prefix("learner: ")?.rsplit_once(": ")?;
            let n: Vec<u64> = counts
                .split(|c: char| !c.is_ascii_digit())
                .filter_map(|x| x.parse().ok())
                .collect();
            let [stored, rejected, gaps, lost_in_restart, duplicates] = *n.get(..5)? else {
                return None;
            };
            Some(ActorBooks {
                actor: actor.to_string(),
                sequences: sequences.parse().ok()?,
                stored,
                rejected,
                gaps,
                lost_in_restart,
                duplicates,
            })
        })
        .collect()
}
