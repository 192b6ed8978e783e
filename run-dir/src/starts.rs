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
    /// The CPU's class from its vendor, family and model (`zen3`, `icx`, …; see [`host_class`]);
    /// absent in runs started before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host_class: Option<String>,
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
            host_class: Some(host_class()),
            cores,
            mujoco,
            resume,
            argv: std::env::args().collect(),
        }
    }
}

/// The CPU's class, from /proc/cpuinfo's vendor, family and model: `zen1` … `zen5` for AMD's
/// families 23 (Zen 1, 2), 25 (Zen 3, 4) and 26 (Zen 5); `skx` (Skylake-SP and Cascade Lake),
/// `icx` (Ice Lake-SP), `spr` (Sapphire Rapids), `emr` (Emerald Rapids) for Intel's; else
/// `VENDOR-fFAMILY-mMODEL`. A VM's model name is often just "AMD EPYC"; its family is not.
pub fn host_class() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
            .unwrap_or_default()
    };
    let (vendor, family, model) = (field("vendor_id"), field("cpu family"), field("model"));
    let (f, m): (u32, u32) = (family.parse().unwrap_or(0), model.parse().unwrap_or(0));
    classify(&vendor, f, m)
}

fn classify(vendor: &str, family: u32, model: u32) -> String {
    let class = match (vendor, family, model) {
        ("AuthenticAMD", 23, 49 | 96 | 113 | 144 | 160) => "zen2",
        ("AuthenticAMD", 23, _) => "zen1",
        ("AuthenticAMD", 25, 0..=15 | 32..=47 | 64..=79) => "zen3",
        ("AuthenticAMD", 25, _) => "zen4",
        ("AuthenticAMD", 26, _) => "zen5",
        ("GenuineIntel", 6, 85) => "skx",
        ("GenuineIntel", 6, 106 | 108) => "icx",
        ("GenuineIntel", 6, 143) => "spr",
        ("GenuineIntel", 6, 207) => "emr",
        _ => return format!("{vendor}-f{family}-m{model}"),
    };
    class.into()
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
    fn cpus_are_classed_by_vendor_family_and_model() {
        assert_eq!(classify("AuthenticAMD", 23, 49), "zen2");
        assert_eq!(classify("AuthenticAMD", 25, 1), "zen3");
        assert_eq!(classify("AuthenticAMD", 25, 17), "zen4");
        assert_eq!(classify("AuthenticAMD", 26, 2), "zen5");
        assert_eq!(classify("GenuineIntel", 6, 106), "icx");
        assert_eq!(classify("GenuineIntel", 6, 85), "skx");
        assert_eq!(classify("Cyrix", 5, 4), "Cyrix-f5-m4");
        assert!(!host_class().is_empty());
    }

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
