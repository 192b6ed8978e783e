//! `starts.jsonl`: which code, on which machine, trained a run — one line each time `train`
//! starts on the run directory (fresh or resumed), so a study can tell a cell trained at one
//! commit from one resumed by another binary.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::Error;

pub const FILE: &str = "starts.jsonl";

/// The commit this code was built from (`-dirty` when tracked files differed; see build.rs).
pub const COMMIT: &str = env!("FETCHRL_COMMIT");

/// The version and the commit, as `fetchrl --version` says them.
pub const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (", env!("FETCHRL_COMMIT"), ")");

pub fn path(run: &Path) -> PathBuf {
    run.join(FILE)
}

/// One start of `train` on a run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Start {
    /// Seconds since the Unix epoch.
    pub unix_s: u64,
    pub commit: String,
    pub version: String,
    /// The CPU's model name as /proc/cpuinfo gives it.
    pub cpu: String,
    pub cores: usize,
    /// MuJoCo as `mj_versionString` reports it.
    pub mujoco: String,
    pub resume: bool,
    pub argv: Vec<String>,
}

impl Start {
    /// This process's start, now, with this code's commit.
    pub fn now(version: &str, mujoco: String, cores: usize, resume: bool) -> Start {
        Start {
            unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
            commit: COMMIT.into(),
            version: version.into(),
            cpu: cpu_model(),
            cores,
            mujoco,
            resume,
            argv: std::env::args().collect(),
        }
    }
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

pub fn record(run: &Path, start: &Start) -> Result<(), Error> {
    crate::append_line(&path(run), start)
}

/// Every start of the run, first first; none for a run trained before the file existed.
pub fn read(run: &Path) -> Result<Vec<Start>, Error> {
    crate::read_lines_or_none(&path(run))
}

/// The one commit every start of the run was built from, if they agree.
pub fn one_commit(starts: &[Start]) -> Option<&str> {
    let first = starts.first()?.commit.as_str();
    starts.iter().all(|s| s.commit == first).then_some(first)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_append_and_agree_on_a_commit_only_when_they_share_it() {
        let run = crate::scratch("starts");
        assert!(read(&run).unwrap().is_empty());
        let first = Start::now("0.1.0", "2.2.2".into(), 2, false);
        record(&run, &first).unwrap();
        let mut again = Start::now("0.1.0", "2.2.2".into(), 2, true);
        record(&run, &again).unwrap();
        let back = read(&run).unwrap();
        assert_eq!(back, [first.clone(), again.clone()]);
        assert_eq!(one_commit(&back), Some(COMMIT));
        again.commit = "another".into();
        assert_eq!(one_commit(&[first, again]), None);
        assert_eq!(one_commit(&[]), None);
        std::fs::remove_dir_all(run).unwrap();
    }
}
