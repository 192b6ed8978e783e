//! `profile/<process>.jsonl`: where each process's time went. Every process of a run adds one
//! line per life when it exits (its phase times, the epochs it covered); [`read`] sums the lives
//! of each process into seconds per epoch.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::Error;

pub fn dir(run: &Path) -> PathBuf {
    run.join("profile")
}

/// One process life's times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Life {
    /// "learner", "actor-3", "evaluator", "trainer".
    pub process: String,
    /// The run's epochs this life covered: from `first_epoch` to `last_epoch`.
    pub first_epoch: usize,
    pub last_epoch: usize,
    pub wall_s: f64,
    /// The process's CPU time (user and system, all its threads) over this life: its core-seconds,
    /// which move less between machines and loads than wall time. Absent in runs before it was
    /// recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    pub phases: Vec<Phase>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Phase {
    pub name: String,
    pub seconds: f64,
}

impl Life {
    pub fn new(process: &str, epochs: (usize, usize), wall: Duration) -> Self {
        Life {
            process: process.to_string(),
            first_epoch: epochs.0,
            last_epoch: epochs.1,
            wall_s: wall.as_secs_f64(),
            cpu_s: None,
            phases: Vec::new(),
        }
    }

    pub fn phase(mut self, name: &str, time: Duration) -> Self {
        self.phases.push(Phase {
            name: name.to_string(),
            seconds: time.as_secs_f64(),
        });
        self
    }

    /// The wall time no phase accounts for, as a phase of its own.
    fn with_rest(self) -> Self {
        let named: f64 = self.phases.iter().map(|p| p.seconds).sum();
        let rest = Duration::from_secs_f64((self.wall_s - named).max(0.0));
        self.phase("other", rest)
    }

    /// Appends this life to the run's profile, with the process's CPU time so far (a life is
    /// recorded as its process ends); a failure is said, never fatal (the run's own results are
    /// written already).
    pub fn record(self, run: &Path) {
        let mut life = self.with_rest();
        life.cpu_s = life.cpu_s.or_else(process_cpu_s);
        let path = dir(run).join(format!("{}.jsonl", life.process));
        if let Err(e) = crate::append_line(&path, &life) {
            eprintln!("{}: profile not written: {e}", life.process);
        }
    }
}

/// This process's CPU time so far, user and system, every thread (`getrusage(RUSAGE_SELF)`).
pub fn process_cpu_s() -> Option<f64> {
    // SAFETY: getrusage writes one rusage into the zeroed value we own.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } == 0;
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    ok.then(|| secs(u.ru_utime) + secs(u.ru_stime))
}

/// A process's lives summed: seconds per epoch of each phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessProfile {
    pub process: String,
    pub lives: usize,
    pub epochs: usize,
    pub wall_s: f64,
    /// CPU seconds over its lives, where every life recorded them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// (phase, seconds per epoch), in the order the process names them.
    pub per_epoch: Vec<Phase>,
}

/// The profile of every process of a run, learner (or trainer) first, then actors, then the
/// evaluator.
pub fn read(run: &Path) -> Result<Vec<ProcessProfile>, Error> {
    let d = dir(run);
    let entries = std::fs::read_dir(&d).map_err(|e| {
        Error::bad(
            &d,
            format!("no profile (its processes write one when they exit): {e}"),
        )
    })?;
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .collect();
    files.sort_by_key(|p| (rank(p), p.clone()));
    files.iter().map(|f| summed(f)).collect()
}

fn rank(path: &Path) -> u8 {
    let name = path.file_stem().unwrap_or_default().to_string_lossy();
    match name.as_ref() {
        "learner" | "trainer" => 0,
        "evaluator" => 2,
        _ => 1,
    }
}

fn summed(file: &Path) -> Result<ProcessProfile, Error> {
    let lives: Vec<Life> = crate::read_lines(file)?;
    let process = file.file_stem().unwrap_or_default().to_string_lossy();
    let epochs: usize = lives
        .iter()
        .map(|l| l.last_epoch.saturating_sub(l.first_epoch))
        .sum();
    let mut per_epoch: Vec<Phase> = Vec::new();
    for p in lives.iter().flat_map(|l| &l.phases) {
        match per_epoch.iter_mut().find(|q| q.name == p.name) {
            Some(q) => q.seconds += p.seconds,
            None => per_epoch.push(p.clone()),
        }
    }
    for p in &mut per_epoch {
        p.seconds /= epochs.max(1) as f64;
    }
    Ok(ProcessProfile {
        process: process.into_owned(),
        lives: lives.len(),
        epochs,
        wall_s: lives.iter().map(|l| l.wall_s).sum(),
        cpu_s: lives.iter().map(|l| l.cpu_s).sum(),
        per_epoch,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn secs(s: f64) -> Duration {
        Duration::from_secs_f64(s)
    }

    #[test]
    fn a_life_records_the_cpu_time_its_process_spent() {
        let before = process_cpu_s().expect("getrusage");
        // Work until the kernel has counted 50 ms of it (however busy the machine is).
        let deadline = std::time::Instant::now() + Duration::from_secs(120);
        let mut x = 0u64;
        while process_cpu_s().unwrap() - before < 0.05 {
            for i in 0..100_000u64 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
            }
            assert!(std::time::Instant::now() < deadline, "no CPU time counted");
        }
        std::hint::black_box(x);
        let run = crate::scratch("profile-cpu");
        Life::new("learner", (0, 1), secs(1.0)).record(&run);
        let p = read(&run).unwrap();
        let cpu = p[0].cpu_s.expect("recorded");
        assert!(cpu >= before + 0.05, "{cpu} after {before}");
        // A life written before CPU time was recorded leaves the sum unknown, not low.
        let old =
            r#"{"process":"learner","first_epoch":1,"last_epoch":2,"wall_s":1.0,"phases":[]}"#;
        let mut text = std::fs::read_to_string(dir(&run).join("learner.jsonl")).unwrap();
        text += old;
        text += "\n";
        std::fs::write(dir(&run).join("learner.jsonl"), text).unwrap();
        assert_eq!(read(&run).unwrap()[0].cpu_s, None);
    }

    #[test]
    fn lives_add_up_and_divide_by_the_epochs_they_covered() {
        let run = crate::scratch("profile");
        Life::new("learner", (0, 3), secs(10.0))
            .phase("updates", secs(6.0))
            .phase("idle", secs(1.0))
            .record(&run);
        // A restarted learner: another life, from epoch 3 to 5.
        Life::new("learner", (3, 5), secs(5.0))
            .phase("updates", secs(4.0))
            .phase("idle", secs(1.0))
            .record(&run);
        Life::new("evaluator", (0, 5), secs(15.0))
            .phase("test episodes", secs(2.5))
            .record(&run);
        Life::new("actor-1", (0, 5), secs(15.0))
            .phase("env stepping", secs(20.0))
            .record(&run);
        let p = read(&run).unwrap();
        let names: Vec<_> = p.iter().map(|p| p.process.as_str()).collect();
        assert_eq!(names, ["learner", "actor-1", "evaluator"]);
        let learner = &p[0];
        assert_eq!((learner.lives, learner.epochs), (2, 5));
        let per: Vec<(&str, f64)> = learner
            .per_epoch
            .iter()
            .map(|q| (q.name.as_str(), q.seconds))
            .collect();
        // 10 s and 4 s of updates over 5 epochs; the 3 s no phase named is "other".
        assert_eq!(per, [("updates", 2.0), ("idle", 0.4), ("other", 0.6)]);
        // Phases that overrun the wall time (clock granularity) leave no negative rest.
        assert_eq!(p[1].per_epoch[1].name, "other");
        assert_eq!(p[1].per_epoch[1].seconds, 0.0);

        std::fs::write(dir(&run).join("evaluator.jsonl"), "{not json\n").unwrap();
        let err = read(&run).unwrap_err().to_string();
        assert!(err.contains("evaluator.jsonl:1: "), "{err}");
        std::fs::remove_dir_all(&run).ok();
    }

    #[test]
    fn a_run_without_a_profile_says_so() {
        let err = read(Path::new("/nonexistent-run")).unwrap_err().to_string();
        assert!(
            err.contains("/nonexistent-run/profile: no profile"),
            "{err}"
        );
    }
}
