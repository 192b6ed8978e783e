//! Where a run's time went (`fetchrl profile RUN`): the processes' lives summed
//! ([`run_dir::profile`]) as seconds per epoch of each phase, and the busiest work of the run.

use std::path::PathBuf;

use anyhow::Result;
use run_dir::profile::{read, ProcessProfile};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct ProfileArgs {
    /// The run directory (of `fetchrl train`, or any run whose processes have exited).
    pub run: PathBuf,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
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
        let cpu = p.cpu_s.map_or(String::new(), |c| {
            format!(", {:.1} core-s", c / p.epochs.max(1) as f64)
        });
        out += &format!(
            "  {} ({} epochs, {:.1} s{cpu} per epoch{lives})\n",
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
    let cpus: Option<f64> = profiles.iter().map(|p| p.cpu_s).sum();
    let epochs = profiles.iter().map(|p| p.epochs).max().unwrap_or(0);
    if let (Some(c), true) = (cpus, epochs > 0) {
        out += &format!(
            "  all processes: {:.0} core-seconds, {:.2} per epoch\n",
            c,
            c / epochs as f64
        );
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
            let cpu = p.cpu_s.map_or(String::new(), |c| {
                format!(", {:.1} core-s", c / p.epochs.max(1) as f64)
            });
            Some(format!(
                "{}: {} {:.1} s of {:.1} s{cpu}",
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

#[cfg(test)]
mod tests {
    use super::*;
    use run_dir::profile::Life;
    use std::time::Duration;

    fn secs(s: f64) -> Duration {
        Duration::from_secs_f64(s)
    }

    #[test]
    fn the_bound_is_the_busiest_work_and_never_a_wait() {
        let run = std::env::temp_dir().join(format!("fetchrl-profile-{}", std::process::id()));
        std::fs::remove_dir_all(&run).ok();
        Life::new("learner", (0, 3), secs(10.0))
            .phase("updates", secs(6.0))
            .phase("idle", secs(1.0))
            .record(&run);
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
        // The actor's stepping outlasts the learner's updates; waits never count.
        let b = bound(&p).unwrap();
        assert_eq!(
            (b.process.as_str(), b.phase.as_str()),
            ("actor-1", "env stepping")
        );
        assert_eq!(b.seconds_per_epoch, 4.0);
        assert!(bound(&p[..1]).is_some_and(|b| b.phase == "updates"));
        let idle_only = [ProcessProfile {
            per_epoch: vec![run_dir::profile::Phase {
                name: "idle".into(),
                seconds: 9.0,
            }],
            ..p[0].clone()
        }];
        assert_eq!(bound(&idle_only), None);
        let table = table(&p);
        // Each life records the core-seconds its process had spent (this test's, here).
        assert!(
            table.contains("learner (5 epochs, 3.0 s, ")
                && table.contains(" core-s per epoch, 2 lives)")
                && table.contains("all processes: "),
            "{table}"
        );
        std::fs::remove_dir_all(&run).ok();
    }
}
