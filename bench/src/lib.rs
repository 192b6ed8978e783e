//! The engine's benchmarks, each printing what it measured (a table, or one JSON object):
//! learner updates beside PyTorch on the same batch shapes and the machine's measured fp32 FMA
//! peak (`fetchrl bench learner`), the transports' episode throughput and broadcast latency
//! (`bench transport`), the learner's ingest ceiling ([`ingest`]) and env steps ([`env`]). Time
//! to solve is the study's (`study::solve`).

pub mod env;
pub mod ingest;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use agents::{Agent, AgentConfig, Algo, Batch};
use anyhow::{Context, Result};
use mlp::Matmul;
use rand::{Rng, SeedableRng};

/// `fetchrl bench learner`'s options.
#[derive(clap::Args)]
pub struct LearnerArgs {
    #[arg(long, default_value = "ddpg")]
    pub algo: Algo,
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Hidden widths; default: the study's (3 × 256, SAC 2 × 256).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Fraction of each batch the actor's loss takes (`agent.actor_batch_fraction`; DDPG, TD3).
    #[arg(long, default_value_t = 1.0)]
    pub actor_batch_fraction: f64,
    /// Timed updates per round.
    #[arg(long, default_value_t = 200)]
    pub updates: usize,
    /// Interleaved rounds; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Also time the same update in PyTorch with this Python (eager, and fused Adam).
    #[arg(long)]
    pub torch: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// Random inputs shaped like a normalised Fetch batch (obs ++ goal clipped to ±5, rewards −1/0) of
/// 3-step rows: discounts γ^k, k ∈ {1, 2, 3}, γ = 0.98 (k < 3 where an episode's end cuts the sum).
pub struct RandomBatch {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub discounts: Vec<f32>,
    pub next_obs: Vec<f32>,
}

impl RandomBatch {
    pub fn new(rng: &mut impl Rng, b: usize, s: usize, a: usize) -> Self {
        let mut gauss = |n: usize| {
            (0..n)
                .map(|_| (rng.gen::<f32>() - 0.5) * 4.0)
                .collect::<Vec<f32>>()
        };
        let obs = gauss(b * s);
        let next_obs = gauss(b * s);
        let actions = gauss(b * a)
            .into_iter()
            .map(|x| (x / 2.0).clamp(-1.0, 1.0))
            .collect();
        let rewards = gauss(b)
            .into_iter()
            .map(|x| if x > 0.5 { 0.0 } else { -1.0 })
            .collect();
        let discounts = (0..b)
            .map(|_| 0.98_f32.powi(rng.gen_range(1..=3)))
            .collect();
        RandomBatch {
            obs,
            actions,
            rewards,
            discounts,
            next_obs,
        }
    }
    pub fn batch(&self) -> Batch<'_> {
        Batch {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            discounts: &self.discounts,
            next_obs: &self.next_obs,
        }
    }
}

/// The median of measured rounds (there is always at least one: the options ask for it).
fn median(mut xs: Vec<f64>) -> f64 {
    study::median(&mut xs).unwrap_or(f64::NAN)
}

/// Measured fp32 FMA peak in GFLOP/s of `threads` cores running independent FMA chains at once
/// (so shared cores or a shared power budget show up), with the widest FMA the CPU has: AVX-512,
/// else AVX2 (whose 256-bit FMAs some cores, AMD's Zen 1 among them, split in two).
pub fn fma_peak_gflops(threads: usize) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        let peak: fn() -> f64 = if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked here).
            || unsafe { fma_peak_avx512() }
        } else if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked here).
            || unsafe { fma_peak_avx2() }
        } else {
            return None;
        };
        // The threads start together, so each runs while the others do.
        let start = std::sync::Barrier::new(threads);
        let per: Vec<f64> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..threads)
                .map(|_| {
                    s.spawn(|| {
                        start.wait();
                        peak()
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap_or(0.0)).collect()
        });
        return Some(per.iter().sum());
    }
    #[allow(unreachable_code)]
    None
}

/// How long each thread runs its FMA chains: long enough that the first milliseconds (clock
/// ramp-up, the threads starting apart) do not count. A few milliseconds read as low as 60 % of
/// the rate a GEMM then sustains.
const PEAK_WINDOW: std::time::Duration = std::time::Duration::from_millis(300);

/// FMAs of each chain between looks at the clock.
const PEAK_BLOCK: usize = 100_000;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_peak_avx2() -> f64 {
    use std::arch::x86_64::*;
    // 12 chains: two FMA pipes × a 5-cycle latency (Zen 2) need 10 in flight, plus slack.
    const CHAINS: usize = 12;
    let mut acc = [_mm256_set1_ps(0.0); CHAINS];
    let (x, y) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let t0 = Instant::now();
    let mut blocks = 0usize;
    while t0.elapsed() < PEAK_WINDOW {
        for _ in 0..PEAK_BLOCK {
            for a in acc.iter_mut() {
                *a = _mm256_fmadd_ps(*a, x, y);
            }
        }
        blocks += 1;
    }
    let secs = t0.elapsed().as_secs_f64();
    let mut lanes = [0.0f32; 8];
    for a in acc {
        _mm256_storeu_ps(lanes.as_mut_ptr(), a);
        std::hint::black_box(lanes);
    }
    (blocks * PEAK_BLOCK * CHAINS * 8 * 2) as f64 / secs / 1e9
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_peak_avx512() -> f64 {
    use std::arch::x86_64::*;
    const CHAINS: usize = 16;
    let mut acc = [_mm512_set1_ps(0.0); CHAINS];
    let (x, y) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let t0 = Instant::now();
    let mut blocks = 0usize;
    while t0.elapsed() < PEAK_WINDOW {
        for _ in 0..PEAK_BLOCK {
            for a in acc.iter_mut() {
                *a = _mm512_fmadd_ps(*a, x, y);
            }
        }
        blocks += 1;
    }
    let secs = t0.elapsed().as_secs_f64();
    let mut sum = 0.0f32;
    for a in acc {
        sum += _mm512_reduce_add_ps(a);
    }
    std::hint::black_box(sum);
    (blocks * PEAK_BLOCK * CHAINS * 16 * 2) as f64 / secs / 1e9
}

fn ours_round(agent: &mut Agent, data: &RandomBatch, updates: usize) -> f64 {
    let batch = data.batch();
    let t0 = Instant::now();
    for _ in 0..updates {
        std::hint::black_box(agent.update(&batch));
    }
    t0.elapsed().as_secs_f64() * 1e3 / updates as f64
}

fn torch_round(
    py: &PathBuf,
    cfg: &AgentConfig,
    updates: usize,
    fused: bool,
    bf16: bool,
) -> Result<f64> {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/crosscheck/torch_bench.py"
    );
    let hidden: Vec<String> = cfg.hidden.iter().map(|h| h.to_string()).collect();
    let mut cmd = std::process::Command::new(py);
    cmd.args([
        script,
        "--algo",
        &cfg.algo.to_string(),
        "--threads",
        &cfg.threads.to_string(),
    ])
    .args([
        "--batch",
        &cfg.batch_size.to_string(),
        "--hidden",
        &hidden.join(","),
    ])
    .args([
        "--updates",
        &updates.to_string(),
        "--input",
        &cfg.input_dim.to_string(),
    ]);
    if fused {
        cmd.arg("--fused");
    }
    if bf16 {
        cmd.arg("--bf16");
    }
    let out = cmd
        .output()
        .with_context(|| format!("running {}", py.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "torch bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).context("torch bench output")?;
    v["ms_per_update"].as_f64().context("ms_per_update missing")
}

pub fn learner(args: LearnerArgs) -> Result<()> {
    let LearnerArgs {
        algo,
        threads,
        batch,
        hidden,
        actor_batch_fraction,
        updates,
        rounds,
        torch,
        json,
    } = args;
    anyhow::ensure!(
        updates > 0 && rounds > 0,
        "--updates and --rounds must be positive"
    );
    anyhow::ensure!(
        actor_batch_fraction == 1.0 || torch.is_none(),
        "--actor-batch-fraction with --torch: the PyTorch update takes its actor loss on the whole batch"
    );
    let mut cfg = AgentConfig::paper(algo);
    cfg.threads = threads;
    cfg.batch_size = batch;
    cfg.actor_batch_fraction = actor_batch_fraction;
    cfg.target_update_every = 1;
    if let Some(h) = hidden {
        cfg.hidden = h;
    }
    let kernel = mlp::f32_kernel(mlp::F32Kernels::Auto);
    let mut agent = Agent::new(cfg.clone(), 0)?;
    // The other f32 path beside the engine's choice: matrixmultiply where it runs one of our
    // kernels, ours where it leaves this CPU to matrixmultiply (if the CPU runs one of ours).
    let other = if kernel == "matrixmultiply" {
        mlp::F32Kernels::Own
    } else {
        mlp::F32Kernels::Matrixmultiply
    };
    let other_kernel = mlp::f32_kernel(other);
    let agent_other = (other_kernel != kernel)
        .then(|| Agent::new(cfg.clone(), 0).map(|a| a.with_f32_kernels(other)));
    let mut agent_other = agent_other.transpose()?;
    // The same update with bf16 products (AMX or AVX512-BF16), where this CPU has them, alongside.
    let mut agent_bf16 = (Matmul::Bf16.effective() == Matmul::Bf16)
        .then(|| {
            Agent::new(
                AgentConfig {
                    matmul: Matmul::Bf16,
                    ..cfg.clone()
                },
                0,
            )
        })
        .transpose()?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    let data = RandomBatch::new(&mut rng, batch, cfg.input_dim, cfg.action_dim);
    ours_round(&mut agent, &data, 20.min(updates));
    if let Some(a) = agent_other.as_mut() {
        ours_round(a, &data, 20.min(updates));
    }
    if let Some(a) = agent_bf16.as_mut() {
        ours_round(a, &data, 20.min(updates));
    }
    let (mut ours, mut other, mut eager, mut fused, mut bf16, mut torch_bf16) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    for _ in 0..rounds {
        ours.push(ours_round(&mut agent, &data, updates));
        if let Some(a) = agent_other.as_mut() {
            other.push(ours_round(a, &data, updates));
        }
        if let Some(a) = agent_bf16.as_mut() {
            bf16.push(ours_round(a, &data, updates));
        }
        if let Some(py) = &torch {
            eager.push(torch_round(py, &cfg, updates, false, false)?);
            fused.push(torch_round(py, &cfg, updates, true, false)?);
            if agent_bf16.is_some() {
                torch_bf16.push(torch_round(py, &cfg, updates, true, true)?);
            }
        }
    }
    let ms = median(ours);
    let gflops = agent.update_flops() as f64 / (ms * 1e-3) / 1e9;
    let peak = fma_peak_gflops(threads);
    let other_ms = (!other.is_empty()).then(|| median(other));
    let torch_eager = (!eager.is_empty()).then(|| median(eager));
    let torch_fused = (!fused.is_empty()).then(|| median(fused));
    let bf16_ms = (!bf16.is_empty()).then(|| median(bf16));
    let torch_bf16_ms = (!torch_bf16.is_empty()).then(|| median(torch_bf16));
    let result = serde_json::json!({
        "algo": algo,
        "threads": threads,
        "batch": batch,
        "hidden": cfg.hidden,
        "actor_rows": cfg.actor_rows(),
        "ms_per_update": ms,
        "f32_kernel": kernel,
        "other_f32_kernel": other_ms.map(|_| other_kernel),
        "other_f32_ms_per_update": other_ms,
        "speedup_vs_other_f32": other_ms.map(|t| t / ms),
        "gflops": gflops,
        "mflop_per_update": agent.update_flops() as f64 / 1e6,
        "fma_peak_gflops": peak,
        "fraction_of_peak": peak.map(|p| gflops / p),
        "torch_eager_ms": torch_eager,
        "torch_fused_adam_ms": torch_fused,
        "speedup_vs_torch_eager": torch_eager.map(|t| t / ms),
        "speedup_vs_torch_fused": torch_fused.map(|t| t / ms),
        "bf16_ms_per_update": bf16_ms,
        "bf16_speedup": bf16_ms.map(|b| ms / b),
        "bf16_speedup_vs_torch_fused": bf16_ms.zip(torch_fused).map(|(b, t)| t / b),
        "torch_bf16_autocast_ms": torch_bf16_ms,
        "bf16_speedup_vs_torch_bf16": bf16_ms.zip(torch_bf16_ms).map(|(b, t)| t / b),
    });
    if json {
        println!("{result}");
    } else {
        let actor_rows = if cfg.actor_rows() == batch {
            String::new()
        } else {
            format!(" (actor loss on {})", cfg.actor_rows())
        };
        println!("{algo} update, batch {batch}{actor_rows}, hidden {:?}, {threads} thread(s), median of {rounds} rounds:", cfg.hidden);
        println!(
            "  fetchrl            {ms:>7.2} ms  ({gflops:.0} GFLOP/s of {:.0} MFLOP; f32 products on {kernel})",
            agent.update_flops() as f64 / 1e6
        );
        if let Some(t) = other_ms {
            let label = format!("on {other_kernel}");
            println!(
                "  {label:<18} {t:>7.2} ms  (fetchrl's {kernel} {:.2}×)",
                t / ms
            );
        }
        if let Some(p) = peak {
            println!(
                "  fp32 FMA peak      {p:>7.0} GFLOP/s measured ({:.0}% used)",
                100.0 * gflops / p
            );
        }
        match (bf16_ms, mlp::bf16_kernel()) {
            (Some(b), Some(kernel)) => println!(
                "  fetchrl bf16       {b:>7.2} ms  ({:.2}× f32; bf16 products on {kernel}, f32 sums \
                 and weights)",
                ms / b
            ),
            _ => println!("  fetchrl bf16             -  (neither AMX nor AVX512-BF16 on this CPU)"),
        }
        if let (Some(e), Some(f)) = (torch_eager, torch_fused) {
            println!("  PyTorch eager      {e:>7.2} ms  (fetchrl {:.2}×)", e / ms);
            println!("  PyTorch fused Adam {f:>7.2} ms  (fetchrl {:.2}×)", f / ms);
            if let (Some(b), Some(t)) = (bf16_ms, torch_bf16_ms) {
                println!(
                    "  PyTorch bf16 autocast + fused Adam {t:>7.2} ms  (fetchrl bf16 {:.2}×)",
                    t / b
                );
                println!("  PyTorch fused Adam (f32) vs fetchrl bf16: {:.2}×", f / b);
            }
        }
    }
    Ok(())
}

/// Episode throughput and broadcast latency over iceoryx2.
pub fn transport(episodes: usize, broadcasts: usize, json: bool) -> Result<()> {
    use fetch_env::Task;
    use learner::serve::ipc_config;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    use transport::wire::{EpisodeRecord, WeightsRecord};

    let TransportFixture {
        cfg,
        shape,
        episode: bytes,
        weights: mut w,
    } = transport_fixture()?;
    let run_id = std::process::id() as u64 ^ 0xbe4c_0000_0000_0000;
    let mut ipc_cfg = ipc_config(&cfg, run_id);
    ipc_cfg.episode_queue = 64;
    w.run_id = run_id;

    // Episodes: a sender thread (the actor) and this thread (the learner) over one service.
    let learner_ipc = transport::Ipc::open("bench-learner", ipc_cfg)?;
    let rx = learner_ipc.episode_receiver()?;
    let shutdown = Arc::new(AtomicBool::new(false));
    let payload = bytes.clone();
    let t0 = Instant::now();
    let sender = std::thread::spawn(move || -> Result<u64> {
        let ipc = transport::Ipc::open("bench-actor", ipc_cfg)?;
        let tx = ipc.episode_sender(shutdown)?;
        for _ in 0..episodes {
            tx.send(&payload)?;
        }
        Ok(tx.throttled_ms())
    });
    let mut got = 0usize;
    let mut decoded = EpisodeRecord::default();
    let mut bad = 0usize;
    while got < episodes {
        let mut ok = true;
        if rx.receive(|b| ok = decoded.decode_into(b, Task::Push, &shape).is_ok())? {
            got += 1;
            bad += usize::from(!ok);
        } else {
            std::thread::yield_now();
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let throttled = sender
        .join()
        .map_err(|_| anyhow::anyhow!("sender thread panicked"))??;
    anyhow::ensure!(bad == 0, "{bad} episodes failed to decode");

    // Weights: publish a 3×256 actor with the normaliser; a subscriber decodes and applies it.
    let wpub = learner_ipc.weights_publisher()?;
    let sub_ipc = transport::Ipc::open("bench-sub", ipc_cfg)?;
    let wsub = sub_ipc.weights_subscriber()?;
    let mut wbytes = Vec::new();
    let mut latencies = Vec::with_capacity(broadcasts);
    let mut target = actor::weights::policy_from(&w, 0.2, 0.3).map_err(anyhow::Error::msg)?;
    let mut target_norm = replay::Normalizers::new(&shape, &cfg.replay);
    let mut back = WeightsRecord::default();
    for v in 1..=broadcasts as u64 {
        w.version = v;
        let t = Instant::now();
        w.encode(&mut wbytes);
        wpub.publish(&wbytes)?;
        let mut done = false;
        while !done {
            wsub.receive_latest(|b| {
                if back.decode_into(b).is_ok() && back.version == v {
                    done = actor::weights::apply(&back, &mut target, &mut target_norm).is_ok();
                }
            })?;
        }
        latencies.push(t.elapsed().as_secs_f64() * 1e6);
    }
    latencies.sort_by(|a, b| a.total_cmp(b));
    let p50 = latencies[latencies.len() / 2];
    let p99 = latencies[(latencies.len() * 99) / 100];
    let result = serde_json::json!({
        "episode_bytes": bytes.len(),
        "episodes": episodes,
        "episodes_per_s": episodes as f64 / secs,
        "env_steps_per_s": (episodes * shape.steps) as f64 / secs,
        "mb_per_s": (episodes * bytes.len()) as f64 / secs / 1e6,
        "sender_throttled_ms": throttled,
        "weights_bytes": wbytes.len(),
        "broadcast_latency_us_p50": p50,
        "broadcast_latency_us_p99": p99,
    });
    if json {
        println!("{result}");
    } else {
        println!(
            "iceoryx2 transport, Push episodes of {} bytes, DDPG 3×256 weights of {} bytes:",
            bytes.len(),
            wbytes.len()
        );
        println!("  episodes        {:>9.0} episodes/s  ({:.0} env steps/s, {:.0} MB/s, decode + validation included)",
            episodes as f64 / secs, (episodes * shape.steps) as f64 / secs, (episodes * bytes.len()) as f64 / secs / 1e6);
        println!("  weights         p50 {p50:.0} µs, p99 {p99:.0} µs (encode, publish, receive, decode, apply)");
    }
    Ok(())
}

/// The same over gRPC on loopback, plus status-call latency.
pub fn grpc(episodes: usize, broadcasts: usize, json: bool) -> Result<()> {
    use fetch_env::Task;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    use transport::wire::{EpisodeRecord, WeightsRecord};
    use transport::ActorLink;

    let TransportFixture {
        cfg,
        shape,
        episode: bytes,
        weights: mut w,
    } = transport_fixture()?;
    let remote = grpc::RemoteOptions {
        queue: 64,
        max_record: bytes.len(),
    };
    let (mut server, _control) = grpc::StatusServer::start(
        "127.0.0.1:0".parse()?,
        grpc::Tokens::default(),
        remote,
        None,
    )?;
    let addr = server.local_addr();
    let mut queue = server.take_remote().context("remote queue")?;
    // The learner side: decode + validate + acknowledge every episode.
    let drain = std::thread::spawn(move || {
        let mut decoded = EpisodeRecord::default();
        let mut n = 0usize;
        while n < episodes {
            match queue.blocking_recv() {
                Some(ep) => {
                    let ok = decoded.decode_into(&ep.record, Task::Push, &shape).is_ok();
                    ep.reply(ok, if ok { "" } else { "bad" });
                    n += 1;
                }
                None => break,
            }
        }
        n
    });
    let shutdown = Arc::new(AtomicBool::new(false));
    let mut link = grpc::GrpcLink::new(&format!("http://{addr}"), None, 1, shutdown)?;
    let t0 = Instant::now();
    for seq in 0..episodes as u64 {
        link.send_episode(seq, &bytes)?;
    }
    let received = drain
        .join()
        .map_err(|_| anyhow::anyhow!("drain thread panicked"))?;
    let secs = t0.elapsed().as_secs_f64();
    anyhow::ensure!(
        received == episodes,
        "{received} of {episodes} episodes arrived"
    );

    // Weights: learner publishes, the actor's link sees the new version.
    let mut wbytes = Vec::new();
    let mut back = WeightsRecord::default();
    let mut target = actor::weights::policy_from(&w, 0.2, 0.3).map_err(anyhow::Error::msg)?;
    let mut target_norm = replay::Normalizers::new(&shape, &cfg.replay);
    let mut lat = Vec::new();
    for v in 1..=broadcasts as u64 {
        w.version = v;
        let t = Instant::now();
        w.encode(&mut wbytes);
        server.publish_weights(v, &wbytes);
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut done = false;
        while !done && Instant::now() < deadline {
            link.poll_weights(&mut |b| {
                done = back.decode_into(b).is_ok()
                    && back.version == v
                    && actor::weights::apply(&back, &mut target, &mut target_norm).is_ok();
            })?;
            if !done {
                std::thread::yield_now();
            }
        }
        anyhow::ensure!(done, "weights version {v} never arrived");
        lat.push(t.elapsed().as_secs_f64() * 1e6);
    }
    lat.sort_by(|a, b| a.total_cmp(b));
    // Status calls.
    let mut client = grpc::Client::connect(&addr.to_string(), None)?;
    let mut st = Vec::new();
    for _ in 0..200 {
        let t = Instant::now();
        let _ = client.status();
        st.push(t.elapsed().as_secs_f64() * 1e6);
    }
    st.sort_by(|a, b| a.total_cmp(b));
    let result = serde_json::json!({
        "transport": "grpc",
        "episodes_per_s": episodes as f64 / secs,
        "env_steps_per_s": (episodes * shape.steps) as f64 / secs,
        "broadcast_latency_us_p50": lat[lat.len() / 2],
        "broadcast_latency_us_p99": lat[lat.len() * 99 / 100],
        "status_latency_us_p50": st[st.len() / 2],
        "status_latency_us_p99": st[st.len() * 99 / 100],
    });
    if json {
        println!("{result}");
    } else {
        println!(
            "gRPC on loopback, Push episodes of {} bytes, weights of {} bytes:",
            bytes.len(),
            wbytes.len()
        );
        println!(
            "  episodes        {:>9.0} episodes/s (acknowledged, decode + validation included)",
            episodes as f64 / secs
        );
        println!(
            "  weights         p50 {:.0} µs, p99 {:.0} µs",
            lat[lat.len() / 2],
            lat[lat.len() * 99 / 100]
        );
        println!(
            "  GetStatus       p50 {:.0} µs, p99 {:.0} µs",
            st[st.len() / 2],
            st[st.len() * 99 / 100]
        );
    }
    Ok(())
}

/// What both transport benchmarks send: a real Push episode (encoded) and the 3×256 DDPG actor's
/// weights record, with the config and shape they belong to.
/// A recorded Push episode (paper preset shapes) as a template and an encoder that gives it
/// any actor id and sequence: what `bench ingest`'s synthetic actors send.
pub fn recorded_episode() -> Result<grpc::load::Record> {
    use transport::wire::EpisodeRecord;
    let f = transport_fixture()?;
    let mut template = EpisodeRecord::default();
    template.decode_into(&f.episode, fetch_env::Task::Push, &f.shape)?;
    let shape = f.shape;
    Ok(std::sync::Arc::new(move |actor_id, sequence| {
        let mut r = template.clone();
        r.actor_id = actor_id;
        r.sequence = sequence;
        let mut out = Vec::new();
        r.encode(fetch_env::Task::Push, &shape, &mut out);
        out
    }))
}

struct TransportFixture {
    cfg: learner::TrainConfig,
    shape: replay::EpisodeShape,
    episode: Vec<u8>,
    weights: transport::wire::WeightsRecord,
}

fn transport_fixture() -> Result<TransportFixture> {
    use fetch_env::Task;
    use learner::{Preset, TrainConfig};
    use transport::wire::{EpisodeRecord, WeightsRecord};
    let cfg = TrainConfig::preset(Preset::Paper, Task::Push, Algo::Ddpg);
    let shape = learner::shape_of(&cfg);
    let assets = fetch_env::Assets::locate()?;
    let mut env = fetch_env::FetchEnv::new(Task::Push, &assets)?;
    let agent = Agent::new(cfg.agent.clone(), 0)?;
    let mut policy = agent.policy();
    let norm = replay::Normalizers::new(&shape, &cfg.replay);
    let mut rec = EpisodeRecord::default();
    let mut input = vec![0.0; cfg.agent.input_dim];
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    actor::run_episode(
        &mut env,
        &mut policy,
        &norm,
        &mut input,
        &mut rng,
        1,
        agents::ActMode::Explore,
        &mut rec.episode,
        &mut actor::EpisodeTimes::default(),
    );
    let mut episode = Vec::new();
    rec.encode(Task::Push, &shape, &mut episode);
    let nets = agent.nets();
    let weights = WeightsRecord {
        algo: actor::weights::algo_code(Algo::Ddpg),
        sizes: nets.actor.spec().sizes.iter().map(|&s| s as u32).collect(),
        params: nets.actor.params().to_vec(),
        obs_mean: vec![0.0; shape.obs_dim],
        obs_std: vec![1.0; shape.obs_dim],
        goal_mean: vec![0.0; 3],
        goal_std: vec![1.0; 3],
        ..Default::default()
    };
    Ok(TransportFixture {
        cfg,
        shape,
        episode,
        weights,
    })
}
