//! Which code, on which machine, trained a run: `RUN/starts.jsonl` gets one line each time
//! `train` starts on the run directory (fresh or resumed), so a study can tell a cell trained at
//! one commit from one resumed by another binary.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

/// The commit this binary was built from (`-dirty` when tracked files differed; see build.rs).
pub const COMMIT: &str = env!("FETCHRL_COMMIT");

/// `fetchrl --version`: the crate's version and the commit.
pub const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (", env!("FETCHRL_COMMIT"), ")");

/// One start of `train` on a run directory.
#[derive(Serialize)]
struct Start<'a> {
    /// Seconds since the Unix epoch.
    unix_s: u64,
    commit: &'a str,
    version: &'a str,
    /// The CPU's model name as /proc/cpuinfo gives it.
    cpu: String,
    cores: usize,
    /// MuJoCo as `mj_versionString` reports it.
    mujoco: String,
    resume: bool,
    argv: Vec<String>,
}

/// The CPU's model name (`model name` in /proc/cpuinfo), or `unknown`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find_map(|l| l.strip_prefix("model name"))
                .and_then(|rest| rest.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Appends this process's start to `run/starts.jsonl`.
pub fn record_start(run: &Path, resume: bool) -> Result<()> {
    let start = Start {
        unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        commit: COMMIT,
        version: env!("CARGO_PKG_VERSION"),
        cpu: cpu_model(),
        cores: crate::train_cmd::cores(),
        mujoco: mujoco::version_string(),
        resume,
        argv: std::env::args().collect(),
    };
    let path = run.join("starts.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    writeln!(f, "{}", serde_json::to_string(&start)?)
        .with_context(|| format!("writing {}", path.display()))
}
