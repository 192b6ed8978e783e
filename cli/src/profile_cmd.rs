//! Where a run's time goes. Every process of a run adds one line per life to
//! `RUN/profile/<process>.jsonl` when it exits (its phase times, the epochs it covered);
//! `fetchrl profile RUN` sums the lives of each process and shows the seconds per epoch.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

#[derive(Debug, clap::Args)]
pub struct ProfileArgs {
    /// The run directory (of `fetchrl train`, or any run whose processes have exited).
    pub run: PathBuf,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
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

    /// Appends this life to the run's profile; a failure is said, never fatal (the run's own
    /// results are written already).
    pub fn record(self, run: &Path) {
        let life = self.with_rest();
        let path = profile_dir(run).join(format!("{}.jsonl", life.process));
        let appended = std::fs::create_dir_all(profile_dir(run))
            .and_then(|()| {
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&path)
            })
            .and_then(|mut f| {
                let line = serde_json::to_string(&life).map_err(std::io::Error::other)?;
                writeln!(f, "{line}")
            });
        if let Err(e) = appended {
            eprintln!(
                "{}: profile not written: {}: {e}",
                life.process,
                path.display()
            );
        }
    }
}

fn profile_dir(run: &Path) -> PathBuf {
    run.join("profile")
}

/// A process's lives summed: seconds per epoch of each phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessProfile {
    pub process: String,
    pub lives: usize,
    pub epochs: usize,
    pub wall_s: f64,
    /// (phase, seconds per epoch), in the order the process names them.
    pub per_epoch: Vec<Phase>,
}

/// The profile of every process of a run, learner (or trainer) first.
pub fn read(run: &Path) -> Result<Vec<ProcessProfile>> {
    let dir = profile_dir(run);
    let entries = std::fs::read_dir(&dir).with_context(|| {
        format!(
            "{}: no profile (its processes write one when they exit)",
            dir.display()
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

fn summed(file: &Path) -> Result<ProcessProfile> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let lives: Vec<Life> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l).with_context(|| format!("{} line {}", file.display(), i + 1))
        })
        .collect::<Result<_>>()?;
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
        per_epoch,
    })
}

/// The table `fetchrl profile` prints (and `fetchrl train` after a run).
pub fn table(profiles: &[ProcessProfile]) -> String {
    let mut out =
        String::from("where the time went, seconds per epoch (share of the process's time):\n");
    for p in profiles {
        let lives = if p.lives > 1 {
            format!(", {} lives", p.lives)
        } else {
            String::new()
        };
        out += &format!(
            "  {} ({} epochs, {:.1} s per epoch{lives})\n",
            p.process,
            p.epochs,
            p.wall_s / p.epochs.max(1) as f64
        );
        let total: f64 = p.per_epoch.iter().map(|q| q.seconds).sum();
        for q in &p.per_epoch {
            out += &format!(
                "    {:<44} {:>8.3}  {:>3.0} %\n",
                q.name,
                q.seconds,
                100.0 * q.seconds / total.max(f64::MIN_POSITIVE)
            );
        }
    }
    out
}

/// One line: each process's largest phase per epoch ("learner: updates 44.9 s of 46.7 s; …").
pub fn headline(profiles: &[ProcessProfile]) -> String {
    let parts: Vec<String> = profiles
        .iter()
        .filter_map(|p| {
            let top = p
                .per_epoch
                .iter()
                .max_by(|a, b| a.seconds.total_cmp(&b.seconds))?;
            let total: f64 = p.per_epoch.iter().map(|q| q.seconds).sum();
            Some(format!(
                "{}: {} {:.1} s of {:.1} s",
                p.process, top.name, top.seconds, total
            ))
        })
        .collect();
    format!("per epoch, {}", parts.join("; "))
}

/// The busiest work of a run: the phase, over all its processes, that takes the most seconds of an
/// epoch, leaving out waits (a process waiting is bound by another one).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bound {
    pub process: String,
    pub phase: String,
    pub seconds_per_epoch: f64,
    /// The phase's share of its process's epoch.
    pub share: f64,
}

impl std::fmt::Display for Bound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}, {:.1} s an epoch ({:.0} % of its time)",
            self.process,
            self.phase,
            self.seconds_per_epoch,
            100.0 * self.share
        )
    }
}

/// Phases in which a process waits on another one, or that no work is named for.
fn is_wait(phase: &str) -> bool {
    phase.starts_with("waiting")
        || phase.starts_with("idle")
        || phase == "other"
        || phase == "after the last epoch"
}

pub fn bound(profiles: &[ProcessProfile]) -> Option<Bound> {
    profiles
        .iter()
        .flat_map(|p| {
            let total: f64 = p.per_epoch.iter().map(|q| q.seconds).sum();
            p.per_epoch
                .iter()
                .filter(|q| !is_wait(&q.name))
                .map(move |q| Bound {
                    process: p.process.clone(),
                    phase: q.name.clone(),
                    seconds_per_epoch: q.seconds,
                    share: if total > 0.0 { q.seconds / total } else { 0.0 },
                })
        })
        .max_by(|a, b| a.seconds_per_epoch.total_cmp(&b.seconds_per_epoch))
}

pub fn run(args: ProfileArgs) -> Result<()> {
    let profiles = read(&args.run)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&profiles)?);
    } else {
        print!("{}", table(&profiles));
    }
    Ok(())
}

/// The lives of each role, phase by phase.
pub fn actor_life(process: &str, r: &actor::ActorReport) -> Life {
    let t = &r.times;
    Life::new(
        process,
        (r.first_epoch as usize, r.last_epoch as usize),
        t.total,
    )
    .phase("waiting for the first weights", t.first_weights)
    .phase("env stepping (MuJoCo)", t.episodes.stepping)
    .phase("inference (policy forward passes)", t.episodes.inference)
    .phase("sending episodes (queue waits included)", t.sending)
    .phase("taking up new weights", t.weights)
}

pub fn learner_life(r: &learner::serve::ServeReport) -> Life {
    let t = &r.times;
    Life::new("learner", (r.first_epoch, r.last_epoch), t.total)
        .phase("updates", t.updates)
        .phase("ingest (episodes into the HER replay)", t.ingest)
        .phase(
            "broadcasts, status, evaluations, checkpoints",
            t.housekeeping,
        )
        .phase("idle: no update owed, no episode waiting", t.idle)
        .phase("after the last epoch", t.closing)
}

pub fn evaluator_life(r: &evaluator::EvaluatorReport) -> Life {
    let t = &r.times;
    Life::new("evaluator", (r.first_epoch, r.last_epoch), t.total)
        .phase("test episodes", t.testing)
        .phase("solve checks", t.solve_checks)
        .phase("waiting for an epoch's weights", t.waiting)
}

pub fn trainer_life(epochs: (usize, usize), wall: Duration, t: &learner::TrainerTimes) -> Life {
    Life::new("trainer", epochs, wall)
        .phase("env stepping (MuJoCo)", t.episodes.stepping)
        .phase("inference (policy forward passes)", t.episodes.inference)
        .phase("ingest (episodes into the HER replay)", t.ingest)
        .phase("updates", t.updates)
        .phase("test episodes and solve checks", t.testing)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn secs(s: f64) -> Duration {
        Duration::from_secs_f64(s)
    }

    #[test]
    fn lives_add_up_and_divide_by_the_epochs_they_covered() {
        let run = std::env::temp_dir().join(format!("fetchrl-profile-{}", std::process::id()));
        std::fs::remove_dir_all(&run).ok();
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
        // The actor's stepping outlasts the learner's updates; waits never count.
        let b = bound(&p).unwrap();
        assert_eq!(
            (b.process.as_str(), b.phase.as_str()),
            ("actor-1", "env stepping")
        );
        assert_eq!(b.seconds_per_epoch, 4.0);
        assert!(bound(&p[..1]).is_some_and(|b| b.phase == "updates"));
        let idle_only = [ProcessProfile {
            per_epoch: vec![Phase {
                name: "idle".into(),
                seconds: 9.0,
            }],
            ..p[0].clone()
        }];
        assert_eq!(bound(&idle_only), None);
        let table = table(&p);
        assert!(
            table.contains("learner (5 epochs, 3.0 s per epoch, 2 lives)"),
            "{table}"
        );

        std::fs::write(run.join("profile/evaluator.jsonl"), "{not json\n").unwrap();
        let err = format!("{:#}", read(&run).unwrap_err());
        assert!(err.contains("evaluator.jsonl line 1"), "{err}");
        std::fs::remove_dir_all(&run).ok();
    }

    #[test]
    fn a_run_without_a_profile_says_so() {
        let err = format!("{:#}", read(Path::new("/nonexistent-run")).unwrap_err());
        assert!(
            err.contains("/nonexistent-run/profile: no profile"),
            "{err}"
        );
    }
}
