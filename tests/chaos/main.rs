//! The chaos soak: a Reach run with three actors (two over iceoryx2, one over gRPC), an evaluator
//! and a learner, where a seeded schedule every few seconds SIGKILLs (then restarts) or
//! SIGSTOPs (then continues) one of them, the learner restarting with `--continue`, or asks the
//! learner over gRPC for its status and a checkpoint (`fetchrl status --checkpoint`), so restarts
//! come from every checkpoint path. Afterwards it checks the run from the processes' own counters
//! and files, against the same run without faults.
//!
//! `fetchrl-chaos --minutes M --seed S [--out DIR]` (or `scripts/chaos.sh`); exit status 1 names
//! every check that failed. The figures go to DIR/summary.json.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fetchrl_tests::{
    free_port, learner_books, metrics, weights_at_exit, write_config, ActorBooks, Proc,
};

/// Fault-free epochs per soak minute: the chaos run is sized so faults land throughout it.
const EPOCHS_PER_MINUTE: f64 = 45.0;
const SETS: &[&str] = &[
    // An epoch takes longer than its evaluation (as in real runs), so the evaluator keeps up.
    "episodes_per_epoch=20",
    "updates_per_episode=20",
    "eval_episodes=5",
    "agent.batch_size=64",
    "agent.hidden=[64, 64]",
    "agent.threads=1",
    // Every third epoch: a restart often comes back from a checkpoint asked for over gRPC.
    "checkpoint_every=3",
];
/// Roles by index: what a fault picks from.
const ROLES: [&str; 5] = ["learner", "evaluator", "actor-0", "actor-1", "actor-2"];

struct Args {
    minutes: f64,
    seed: u64,
    out: PathBuf,
    /// Epochs of each run (default: `minutes` × [`EPOCHS_PER_MINUTE`]); a slower machine needs
    /// fewer for the faulted run to last about the fault window.
    epochs: Option<usize>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        minutes: 2.0,
        seed: 1,
        out: std::env::temp_dir().join(format!("fetchrl-chaos-{}", std::process::id())),
        epochs: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or(format!("{flag} needs a value"))?;
        let bad = |e: &dyn std::fmt::Display| format!("{flag} {value:?}: {e}");
        match flag.as_str() {
            "--minutes" => a.minutes = value.parse().map_err(|e| bad(&e))?,
            "--seed" => a.seed = value.parse().map_err(|e| bad(&e))?,
            "--out" => a.out = value.into(),
            "--epochs" => a.epochs = Some(value.parse().map_err(|e| bad(&e))?),
            _ => {
                return Err(format!(
                    "unknown flag {flag} (--minutes M --seed S --out DIR --epochs N)"
                ))
            }
        }
    }
    Ok(a)
}

/// splitmix64: the fault schedule from the seed, no dependency needed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// What a role is waiting for after a fault.
#[derive(Clone, Copy, PartialEq)]
enum Pending {
    None,
    Restart(Instant),
    Continue(Instant),
}

/// One process of the run, restarted after each kill, each life logged apart.
struct Role {
    name: &'static str,
    args: Vec<String>,
    proc: Option<Proc>,
    lives: u32,
    pending: Pending,
    /// Its last life ended because the run did.
    finished: bool,
    kills: u32,
    stops: u32,
    /// Logs of the lives that ended on their own (not killed).
    ended: Vec<(PathBuf, bool)>,
    unexpected: Vec<String>,
}

impl Role {
    fn start(&mut self, logs: &Path) {
        self.lives += 1;
        let log = logs.join(format!("{}-{}.log", self.name, self.lives));
        let args: Vec<&str> = self.args.iter().map(String::as_str).collect();
        self.proc = Some(Proc::spawn(&args, log));
        self.pending = Pending::None;
    }

    fn kill(&mut self) {
        if let Some(mut p) = self.proc.take() {
            p.signal(libc::SIGKILL);
            let _ = p.child.wait();
        }
        self.kills += 1;
    }

    /// Reaps a life that ended by itself: expected only as the run ends (the learner's last
    /// epoch done, an actor or the evaluator told so by the learner's last weights).
    fn reap(&mut self) {
        let Some(p) = self.proc.as_mut() else { return };
        let Ok(Some(status)) = p.child.try_wait() else {
            return;
        };
        let log = p.log.clone();
        self.ended.push((log.clone(), status.success()));
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let said_done = match self.name {
            "learner" => text.contains("learner: done after"),
            "evaluator" => text.contains("evaluator: evaluated"),
            _ => text.contains("; run finished"),
        };
        self.finished = status.success() && said_done;
        if !self.finished {
            let tail: Vec<&str> = text.lines().rev().take(4).collect();
            self.unexpected.push(format!(
                "{} exited unasked ({status}) in {}: {}",
                self.name,
                log.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
            ));
        }
        self.proc = None;
    }
}

/// One run (with or without faults) and what it showed.
struct Outcome {
    epochs: usize,
    wall_s: f64,
    success: f64,
    failures: Vec<String>,
    figures: serde_json::Value,
}

fn roles(dir: &Path, run_hex: &str, port: u16) -> Vec<Role> {
    let d = dir.display().to_string();
    let base = |role: &str| {
        vec![
            role.into(),
            "--run-dir".into(),
            d.clone(),
            "--run-id".into(),
            run_hex.into(),
        ]
    };
    ROLES
        .iter()
        .map(|&name| {
            let mut args = match name {
                "learner" => base("learner"),
                "evaluator" => base("evaluator"),
                _ => base("actor"),
            };
            match name {
                "learner" => args.push("--continue".into()),
                "evaluator" => {}
                actor => {
                    let id = &actor["actor-".len()..];
                    args.extend(["--actor-id".into(), id.into()]);
                    if id == "2" {
                        args.extend(["--learner".into(), format!("http://127.0.0.1:{port}")]);
                    }
                }
            }
            Role {
                name,
                args,
                proc: None,
                lives: 0,
                pending: Pending::None,
                finished: false,
                kills: 0,
                stops: 0,
                ended: Vec::new(),
                unexpected: Vec::new(),
            }
        })
        .collect()
}

/// The prefix of every iceoryx2 file this soak's processes make: its own, so that what other
/// iceoryx2 users on the host (a training run, another test) make is neither counted as left over
/// nor cleaned up by the soak's processes.
fn ipc_prefix() -> String {
    format!("fetchrl_chaos_{}_", std::process::id())
}

/// Whether `path` is node or service state of this soak's iceoryx2 processes. iceoryx2 keeps one
/// 16-byte `…global_mgmt` record per prefix and host for good: not state of a node, so not
/// counted (the soak removes its own at the end).
fn is_own(path: &Path, prefix: &str) -> bool {
    let name = path.to_string_lossy();
    name.contains(prefix) && !name.ends_with(".global_mgmt")
}

/// Removes this soak's `…global_mgmt` records, once its processes have all ended.
fn remove_own_global_records() {
    let prefix = ipc_prefix();
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(&prefix) && name.ends_with(".global_mgmt") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// This soak's shared-memory and iceoryx2 files (named with [`ipc_prefix`]) made after `marker`.
fn ipc_left(marker: &Path) -> Vec<String> {
    let prefix = ipc_prefix();
    let since = std::fs::metadata(marker).and_then(|m| m.modified()).ok();
    let mut left = Vec::new();
    let mut walk = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
    while let Some(d) = walk.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                walk.push(p);
            } else if is_own(&p, &prefix)
                && since.is_some_and(|s| m.modified().is_ok_and(|t| t > s))
            {
                left.push(p.display().to_string());
            }
        }
    }
    left
}

/// What asking the learner over gRPC came to.
enum Asked {
    /// The status named this run and the checkpoint was written.
    Checkpointed,
    /// No answer in time, or a refusal (the learner between lives): counted, not a failure.
    Unanswered,
    /// An answer that is wrong: a failure of the run.
    Wrong(String),
}

/// `fetchrl status --json`, then `fetchrl status --checkpoint`, each given `limit` to answer.
fn ask_learner(dir: &Path, logs: &Path, run_hex: &str, n: u32, limit: Duration) -> Asked {
    let d = dir.display().to_string();
    let call = |what: &str, flag: &str| {
        let log = logs.join(format!("status-{n}-{what}.log"));
        let mut p = Proc::spawn(&["status", "--run-dir", &d, flag], log);
        let answered = p.wait_for(limit).is_some_and(|s| s.success());
        (answered, p.output())
    };
    let (answered, out) = call("json", "--json");
    if !answered {
        return Asked::Unanswered;
    }
    // The log holds stderr too: the JSON object is the last line.
    let json = out.lines().last().unwrap_or_default();
    match serde_json::from_str::<serde_json::Value>(json) {
        Ok(s) if s["run_id"] == run_hex => {}
        Ok(s) => return Asked::Wrong(format!("status names run {}, not {run_hex}", s["run_id"])),
        Err(e) => return Asked::Wrong(format!("status --json printed no JSON ({e}): {out}")),
    }
    match call("checkpoint", "--checkpoint") {
        (true, _) => Asked::Checkpointed,
        _ => Asked::Unanswered,
    }
}

fn soak(dir: &Path, epochs: usize, seed: u64, fault_window: Option<Duration>) -> Outcome {
    let _ = std::fs::remove_dir_all(dir);
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).expect("run directory");
    let marker = dir.join("started");
    std::fs::write(&marker, "").expect("marker");
    std::thread::sleep(Duration::from_millis(20));
    let port = free_port();
    let bind = format!("grpc.bind=127.0.0.1:{port}");
    let ep = format!("epochs={epochs}");
    let seed_set = format!("seed={seed}");
    let mut sets = SETS.to_vec();
    sets.extend([bind.as_str(), ep.as_str(), seed_set.as_str()]);
    write_config(dir, "reach", "ddpg", &sets);
    let run_hex = format!(
        "{:016x}",
        0xc4a0_5000_0000_0000u64 ^ (u64::from(std::process::id()) << 8) ^ seed
    );
    let mut roles = roles(dir, &run_hex, port);
    for r in roles.iter_mut() {
        r.start(&logs);
    }
    let mut rng = Rng(seed);
    let started = Instant::now();
    // Generous: four times the planned length (a busy machine) plus ten minutes.
    let planned = Duration::from_secs_f64(epochs as f64 / EPOCHS_PER_MINUTE * 60.0);
    let deadline =
        started + Duration::from_secs(600) + planned.max(fault_window.unwrap_or_default()) * 4;
    let mut next_fault = started + Duration::from_secs(3);
    let mut faults = serde_json::Map::new();
    // The learner asked over gRPC (status, then a checkpoint): not faults, counted apart.
    let mut asked = serde_json::Map::new();
    let (mut asks, mut wrong_answers) = (0u32, Vec::<String>::new());
    let mut last_fault_time = Duration::ZERO;
    // The leftover check below looks at files with this soak's prefix only: it is vacuous unless
    // the processes really name their files with it, so that is checked once they run.
    let mut saw_own_files = false;
    while Instant::now() < deadline {
        let now = Instant::now();
        let done_epochs = metrics(dir).len();
        if !saw_own_files && done_epochs > 0 {
            saw_own_files = !ipc_left(&marker).is_empty();
        }
        for r in roles.iter_mut() {
            match r.pending {
                Pending::Restart(t) if now >= t => r.start(&logs),
                Pending::Continue(t) if now >= t => {
                    if let Some(p) = &r.proc {
                        p.signal(libc::SIGCONT);
                    }
                    r.pending = Pending::None;
                }
                _ => {}
            }
            if r.pending == Pending::None {
                r.reap();
            }
            // What ended unasked comes back (and is reported); what the run ended stays ended.
            if r.proc.is_none() && r.pending == Pending::None && !r.finished {
                r.start(&logs);
            }
        }
        let run_over = roles[0].finished;
        if run_over
            && roles
                .iter()
                .all(|r| r.proc.is_none() && r.pending == Pending::None)
        {
            break;
        }
        let faulting = fault_window.is_some_and(|w| now - started < w) && done_epochs < epochs;
        if faulting {
            last_fault_time = now - started;
        }
        if faulting && now >= next_fault && !run_over {
            // One pick in six asks the learner instead of faulting a role.
            let pick = rng.below(ROLES.len() + 1);
            if pick == ROLES.len() {
                if roles[0].pending == Pending::None && roles[0].proc.is_some() {
                    asks += 1;
                    let key = match ask_learner(dir, &logs, &run_hex, asks, Duration::from_secs(30))
                    {
                        Asked::Checkpointed => "checkpoint over gRPC",
                        Asked::Unanswered => "gRPC ask unanswered",
                        Asked::Wrong(e) => {
                            wrong_answers.push(e);
                            "gRPC ask answered wrongly"
                        }
                    };
                    let n = asked.get(key).and_then(|v| v.as_u64()).unwrap_or(0);
                    asked.insert(key.into(), (n + 1).into());
                }
                next_fault = now + Duration::from_secs_f64(rng.uniform(1.0, 4.0));
                continue;
            }
            let r = &mut roles[pick];
            if r.pending == Pending::None && r.proc.is_some() {
                let kill = rng.below(2) == 0;
                let what = if kill { "kill" } else { "stop" };
                if kill {
                    r.kill();
                    r.pending =
                        Pending::Restart(now + Duration::from_secs_f64(rng.uniform(0.2, 2.0)));
                } else {
                    if let Some(p) = &r.proc {
                        p.signal(libc::SIGSTOP);
                    }
                    r.stops += 1;
                    r.pending =
                        Pending::Continue(now + Duration::from_secs_f64(rng.uniform(0.5, 3.0)));
                }
                let key = format!("{what} {}", r.name);
                let n = faults.get(&key).and_then(|v| v.as_u64()).unwrap_or(0);
                faults.insert(key, (n + 1).into());
            }
            next_fault = now + Duration::from_secs_f64(rng.uniform(1.0, 4.0));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let wall_s = started.elapsed().as_secs_f64();
    let mut failures = wrong_answers;
    if !saw_own_files {
        failures.push(format!(
            "no iceoryx2 file named with this soak's prefix {} while it ran",
            ipc_prefix()
        ));
    }
    if !roles[0].finished {
        failures.push(format!("the run did not finish within {:.0} s", wall_s));
    }
    for r in roles.iter_mut() {
        if let Some(p) = r.proc.as_mut() {
            p.signal(libc::SIGCONT);
            failures.push(format!("{} still running at the end", r.name));
        }
        failures.append(&mut r.unexpected);
    }
    drop(roles.iter_mut().map(|r| r.proc.take()).collect::<Vec<_>>());
    check_run(dir, epochs, &roles, &marker, &mut failures);
    let m = metrics(dir);
    let tail: Vec<f64> = m
        .iter()
        .rev()
        .take(3)
        .filter_map(|l| l["success_rate"].as_f64())
        .collect();
    let success = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
    let mut figures = figures(dir, &roles, faults, wall_s, success);
    figures["faults_over_s"] = last_fault_time.as_secs_f64().into();
    figures["grpc_asks"] = asked.into();
    Outcome {
        epochs: m.len(),
        wall_s,
        success,
        failures,
        figures,
    }
}

/// The checks that need no reference: epochs, books, weight versions, leftovers.
fn check_run(dir: &Path, epochs: usize, roles: &[Role], marker: &Path, failures: &mut Vec<String>) {
    let seen: Vec<u64> = metrics(dir)
        .iter()
        .filter_map(|l| l["epoch"].as_u64())
        .collect();
    let want: Vec<u64> = (1..=epochs as u64).collect();
    if seen != want {
        failures.push(format!(
            "metrics.jsonl epochs are {seen:?}, not 1..={epochs} once each in order"
        ));
    }
    let learner_log = roles[0]
        .ended
        .last()
        .map(|(l, _)| std::fs::read_to_string(l).unwrap_or_default());
    let books = learner_books(learner_log.as_deref().unwrap_or(""));
    if books.len() != 3 {
        failures.push(format!(
            "the learner's exit books list {} actors, not 3",
            books.len()
        ));
    }
    let stored: u64 = books.iter().map(|b| b.stored).sum();
    let final_episodes = metrics(dir)
        .last()
        .and_then(|l| l["episodes"].as_u64())
        .unwrap_or(0);
    if stored != final_episodes {
        failures.push(format!(
            "actors' stored episodes sum to {stored}, the run stored {final_episodes}"
        ));
    }
    for b in &books {
        if !b.balances() {
            failures.push(format!(
                "{}: {} sequence numbers ≠ {} stored + {} rejected + {} in gaps + {} lost in restarts",
                b.actor, b.sequences, b.stored, b.rejected, b.gaps, b.lost_in_restart
            ));
        }
        if b.rejected != 0 {
            failures.push(format!(
                "{}: {} episodes rejected (nothing here is malformed)",
                b.actor, b.rejected
            ));
        }
    }
    for r in roles.iter().skip(2) {
        for (log, _) in &r.ended {
            let text = std::fs::read_to_string(log).unwrap_or_default();
            match weights_at_exit(&text) {
                Some((_, 0)) => {}
                Some((_, older)) => failures.push(format!(
                    "{}: weight versions went backwards {older} times ({})",
                    r.name,
                    log.display()
                )),
                None => failures.push(format!("{}: no exit line in {}", r.name, log.display())),
            }
        }
    }
    let left = ipc_left(marker);
    if !left.is_empty() {
        failures.push(format!("iceoryx2 state left after the run: {left:?}"));
    }
}

fn figures(
    dir: &Path,
    roles: &[Role],
    faults: serde_json::Map<String, serde_json::Value>,
    wall_s: f64,
    success: f64,
) -> serde_json::Value {
    let learner_log = roles[0]
        .ended
        .last()
        .map(|(l, _)| std::fs::read_to_string(l).unwrap_or_default());
    let books = learner_books(learner_log.as_deref().unwrap_or(""));
    let sum = |field: fn(&ActorBooks) -> u64| books.iter().map(field).sum::<u64>();
    let sent: u64 = roles
        .iter()
        .skip(2)
        .flat_map(|r| &r.ended)
        .map(|(l, _)| fetchrl_tests::episodes_sent(&std::fs::read_to_string(l).unwrap_or_default()))
        .sum();
    serde_json::json!({
        "run_dir": dir.display().to_string(),
        "wall_s": wall_s,
        "final_success_last_3_epochs": success,
        "faults": faults,
        "faults_injected": faults.values().filter_map(|v| v.as_u64()).sum::<u64>(),
        "episode_sequence_numbers": sum(|b| b.sequences),
        "episodes_stored": sum(|b| b.stored),
        "episodes_lost_in_gaps": sum(|b| b.gaps),
        "episodes_lost_in_learner_restarts": sum(|b| b.lost_in_restart),
        "episodes_resent_as_duplicates": sum(|b| b.duplicates),
        "episodes_sent_by_lives_that_ended_on_their_own": sent,
        "lives": roles.iter().map(|r| (r.name.to_string(), r.lives.into())).collect::<serde_json::Map<_, _>>(),
    })
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("fetchrl-chaos: {e}");
            std::process::exit(2);
        }
    };
    let epochs = args
        .epochs
        .unwrap_or((args.minutes * EPOCHS_PER_MINUTE).round() as usize)
        .max(10);
    std::fs::create_dir_all(&args.out).expect("output directory");
    // Before any thread starts: the children inherit it.
    std::env::set_var(transport::ipc::PREFIX_ENV, ipc_prefix());
    eprintln!(
        "chaos: seed {}, {} min of faults, {epochs} epochs; runs in {}",
        args.seed,
        args.minutes,
        args.out.display()
    );
    let reference = soak(&args.out.join("reference"), epochs, args.seed, None);
    eprintln!(
        "chaos: reference (no faults): {} epochs in {:.0} s, success {:.2}",
        reference.epochs, reference.wall_s, reference.success
    );
    let window = Duration::from_secs_f64(args.minutes * 60.0);
    let chaos = soak(&args.out.join("chaos"), epochs, args.seed, Some(window));
    eprintln!(
        "chaos: with faults: {} epochs in {:.0} s, success {:.2}",
        chaos.epochs, chaos.wall_s, chaos.success
    );
    let mut failures: Vec<String> = reference
        .failures
        .iter()
        .map(|f| format!("reference: {f}"))
        .collect();
    failures.extend(chaos.failures.iter().map(|f| format!("chaos: {f}")));
    // Within noise: 15 test episodes each side; Reach is solved by both or the soak broke it.
    if chaos.success < reference.success - 0.25 {
        failures.push(format!(
            "final success with faults {:.2} is below the fault-free {:.2} by more than noise",
            chaos.success, reference.success
        ));
    }
    let summary = serde_json::json!({
        "seed": args.seed,
        "minutes": args.minutes,
        "epochs": epochs,
        "reference": reference.figures,
        "chaos": chaos.figures,
        "failures": failures,
    });
    remove_own_global_records();
    let path = args.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    let _ = std::fs::write(&path, &text);
    println!("{text}");
    if failures.is_empty() {
        eprintln!("chaos: passed ({})", path.display());
    } else {
        for f in &failures {
            eprintln!("chaos: FAILED: {f}");
        }
        std::process::exit(1);
    }
}
