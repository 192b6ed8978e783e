//! `fetchrl bench ingest`: the learner's load ceiling. A real learner process on loopback takes
//! episodes from N synthetic gRPC actors (a recorded Push episode, resent as fast as it is
//! acknowledged) and M shared-memory actors; the bench reports episodes and env steps stored per
//! second, the learner's peak RSS, GetStatus latency under that load, and — with a real actor
//! process SIGSTOPped in the middle — whether one stalled actor slows the others.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;

#[derive(Args)]
pub struct IngestArgs {
    /// Synthetic gRPC actors.
    #[arg(long, default_value_t = 8)]
    pub grpc_actors: usize,
    /// Shared-memory (iceoryx2) actors, each a thread of this process.
    #[arg(long, default_value_t = 0)]
    pub ipc_actors: usize,
    /// Whether the learner also runs its updates (on: the paper preset's 40 per episode, as in
    /// training; off: ingest alone).
    #[arg(long, default_value = "on")]
    pub updates: OnOff,
    /// Seconds measured in each phase (before and after the stalled actor).
    #[arg(long, default_value_t = 15)]
    pub seconds: u64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// A child killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(fetchrl: &Path, args: &[String], log: &Path) -> Result<Proc> {
    let f = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let child = Command::new(fetchrl)
        .args(args)
        .stdin(Stdio::null())
        .stdout(f.try_clone()?)
        .stderr(f)
        .spawn()?;
    Ok(Proc(child))
}

fn rss_mb(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb: f64 = s
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// One measured phase: stored episodes per second (learner's count), status latencies, RSS.
struct Phase {
    episodes_per_s: f64,
    acked_per_s: f64,
    status_ms: Vec<f64>,
    rss_max_mb: f64,
}

fn measure(
    status: &mut grpc::Client,
    pid: u32,
    flood: &grpc::load::Flood,
    secs: u64,
) -> Result<Phase> {
    let start = Instant::now();
    let s0 = status.status()?.episodes;
    let a0 = flood.total();
    let (mut lat, mut rss) = (Vec::new(), 0f64);
    while start.elapsed() < Duration::from_secs(secs) {
        let t = Instant::now();
        status.status()?;
        lat.push(t.elapsed().as_secs_f64() * 1e3);
        rss = rss.max(rss_mb(pid).unwrap_or(0.0));
        std::thread::sleep(Duration::from_millis(100));
    }
    let dt = start.elapsed().as_secs_f64();
    Ok(Phase {
        episodes_per_s: (status.status()?.episodes - s0) as f64 / dt,
        acked_per_s: (flood.total() - a0) as f64 / dt,
        status_ms: lat,
        rss_max_mb: rss,
    })
}

/// Runs the ingest bench against a learner of the `fetchrl` binary.
pub fn run(args: IngestArgs, fetchrl: &Path) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("fetchrl-bench-ingest-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let result = bench(&args, fetchrl, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn bench(args: &IngestArgs, fetchrl: &Path, dir: &Path) -> Result<()> {
    let record = crate::recorded_episode()?;
    let run = dir.join("run");
    let updates = if args.updates == OnOff::On { 40 } else { 0 };
    let mut learner_args: Vec<String> = [
        "learner", "--init", "--task", "push", "--algo", "ddpg", "--preset", "paper", "--epochs",
        "1000000",
    ]
    .map(String::from)
    .to_vec();
    for s in [
        "grpc.bind=127.0.0.1:0".to_string(),
        format!("updates_per_episode={updates}"),
        "episodes_per_epoch=1000000".into(),
        format!("transport.max_actors={}", args.ipc_actors + 2),
    ] {
        learner_args.extend(["--set".into(), s]);
    }
    learner_args.extend(["--run-dir".into(), run.display().to_string()]);
    let learner = spawn(fetchrl, &learner_args, &dir.join("learner.log"))?;
    let pid = learner.0.id();
    let deadline = Instant::now() + Duration::from_secs(60);
    let addr = loop {
        if let Ok(a) = run_dir::addr::read(&run) {
            break a;
        }
        if Instant::now() > deadline {
            bail!(
                "the learner did not start: {}",
                std::fs::read_to_string(dir.join("learner.log"))?
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut status = grpc::Client::connect(&addr, None)?;
    let url = format!("http://{addr}");
    let flood = grpc::load::Flood::start(&url, args.grpc_actors, 1000, record.clone(), 1)
        .map_err(|e| anyhow::anyhow!("synthetic actors: {e}"))?;
    let stop_ipc = Arc::new(AtomicBool::new(false));
    let ipc = start_ipc_actors(
        args.ipc_actors,
        &run,
        &status.status()?.run_id,
        &record,
        &stop_ipc,
    )?;
    // Warm-up: connections made, the learner's queues full.
    std::thread::sleep(Duration::from_secs(3));
    let before = measure(&mut status, pid, &flood, args.seconds)?;
    // One real actor process over gRPC, stopped once it delivers: the others must not notice.
    let stalled = spawn(
        fetchrl,
        &[
            "actor".into(),
            "--learner".into(),
            url.clone(),
            "--run-dir".into(),
            dir.join("stalled").display().to_string(),
        ],
        &dir.join("stalled.log"),
    )?;
    let deadline = Instant::now() + Duration::from_secs(120);
    while !status
        .status()?
        .actors
        .iter()
        .any(|a| a.id >= 0x8000_0000 && a.episodes > 0 && a.transport == "grpc")
    {
        if Instant::now() > deadline {
            bail!(
                "the real actor never delivered: {}",
                std::fs::read_to_string(dir.join("stalled.log"))?
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(stalled.0.id() as libc::pid_t, libc::SIGSTOP);
    }
    let after = measure(&mut status, pid, &flood, args.seconds)?;
    stop_ipc.store(true, Ordering::Relaxed);
    for t in ipc {
        let _ = t.join();
    }
    let errors = flood.errors.load(Ordering::Relaxed);
    flood.stop();
    let _ = status.stop();
    drop(stalled);
    drop(learner);
    report(args, &before, &after, errors)
}

fn start_ipc_actors(
    n: usize,
    run: &Path,
    run_id_hex: &str,
    record: &grpc::load::Record,
    stop: &Arc<AtomicBool>,
) -> Result<Vec<std::thread::JoinHandle<()>>> {
    if n == 0 {
        return Ok(Vec::new());
    }
    let cfg = run_dir::config::read(run)?;
    // The learner's run id namespaces its services; the status says it in hex.
    let run_id = u64::from_str_radix(run_id_hex, 16).context("the learner's run id")?;
    let mut threads = Vec::new();
    for i in 0..n {
        let (cfg, stop, record) = (cfg.clone(), stop.clone(), record.clone());
        threads.push(std::thread::spawn(move || {
            let ipc = learner::serve::ipc_config(&cfg, run_id);
            let Ok(mut link) =
                transport::IpcLink::open(&format!("bench-ipc-{i}"), ipc, stop.clone())
            else {
                return;
            };
            let mut seq = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let bytes = record(100 + i as u32, seq);
                if transport::ActorLink::send_episode(&mut link, seq, &bytes).is_err() {
                    return;
                }
                seq += 1;
            }
        }));
    }
    Ok(threads)
}

fn report(args: &IngestArgs, before: &Phase, after: &Phase, errors: u64) -> Result<()> {
    let mut lat: Vec<f64> = before
        .status_ms
        .iter()
        .chain(&after.status_ms)
        .copied()
        .collect();
    let (p50, p99) = (percentile(&mut lat, 0.5), percentile(&mut lat, 0.99));
    let steps = fetch_env::MAX_EPISODE_STEPS as f64;
    // How the synthetic gRPC actors fared once a real one was stopped (none: nothing to compare).
    let ratio = (args.grpc_actors > 0).then(|| after.acked_per_s / before.acked_per_s.max(1e-9));
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "grpc_actors": args.grpc_actors, "ipc_actors": args.ipc_actors,
                "updates": args.updates == OnOff::On,
                "episodes_per_s": before.episodes_per_s, "env_steps_per_s": before.episodes_per_s * steps,
                "rss_max_mb": before.rss_max_mb.max(after.rss_max_mb),
                "status_p50_ms": p50, "status_p99_ms": p99,
                "synthetic_acked_per_s_before_stall": before.acked_per_s,
                "synthetic_acked_per_s_with_one_stalled": after.acked_per_s,
                "stall_ratio": ratio, "reconnects": errors,
            })
        );
    } else {
        println!(
            "ingest: {} gRPC + {} iceoryx2 actors, updates {}: {:.0} episodes/s ({:.0} env steps/s) stored; \
             learner RSS ≤ {:.0} MB; GetStatus p50 {p50:.1} ms, p99 {p99:.1} ms; \
             with one actor SIGSTOPped the others' rate is {} ({:.0} → {:.0}/s); {errors} reconnects",
            args.grpc_actors,
            args.ipc_actors,
            if args.updates == OnOff::On { "on" } else { "off" },
            before.episodes_per_s,
            before.episodes_per_s * steps,
            before.rss_max_mb.max(after.rss_max_mb),
            ratio.map_or("n/a".into(), |r| format!("{r:.2}×")),
            before.acked_per_s,
            after.acked_per_s,
        );
    }
    Ok(())
}
