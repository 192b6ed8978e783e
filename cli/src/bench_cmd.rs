//! `fetchrl bench learner`: milliseconds per update of our engine, beside PyTorch on the same batch
//! shapes when a Python with torch is given, and the machine's measured fp32 FMA peak.

use std::path::PathBuf;
use std::time::Instant;

use agents::{Agent, AgentConfig, Algo, Batch};
use anyhow::{Context, Result};
use clap::Subcommand;
use rand::{Rng, SeedableRng};

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Time learner updates (batch 256 by default) for one algorithm.
    Learner {
        #[arg(long, default_value = "ddpg")]
        algo: Algo,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[arg(long, default_value_t = 256)]
        batch: usize,
        /// Hidden widths; default: the study's (3 × 256, SAC 2 × 256).
        #[arg(long, value_delimiter = ',')]
        hidden: Option<Vec<usize>>,
        /// Timed updates per round.
        #[arg(long, default_value_t = 200)]
        updates: usize,
        /// Interleaved rounds; medians are reported.
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Also time the same update in PyTorch with this Python (eager, and fused Adam).
        #[arg(long)]
        torch: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Learner {
            algo,
            threads,
            batch,
            hidden,
            updates,
            rounds,
            torch,
            json,
        } => learner(algo, threads, batch, hidden, updates, rounds, torch, json),
    }
}

/// Random inputs shaped like a normalised Fetch batch (obs ++ goal clipped to ±5, rewards −1/0).
pub struct RandomBatch {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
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
        RandomBatch {
            obs,
            actions,
            rewards,
            next_obs,
        }
    }
    pub fn batch(&self) -> Batch<'_> {
        Batch {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            next_obs: &self.next_obs,
        }
    }
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[xs.len() / 2]
}

/// Measured fp32 FMA peak in GFLOP/s of `threads` cores running independent AVX-512 FMA chains at
/// once (so shared cores or a shared power budget show up).
pub fn fma_peak_gflops(threads: usize) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            let per: Vec<f64> = std::thread::scope(|s| {
                let hs: Vec<_> = (0..threads)
                    // SAFETY: the CPU supports AVX-512F (checked above).
                    .map(|_| s.spawn(|| unsafe { fma_peak_avx512() }))
                    .collect();
                hs.into_iter().map(|h| h.join().unwrap_or(0.0)).collect()
            });
            return Some(per.iter().sum());
        }
    }
    None
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_peak_avx512() -> f64 {
    use std::arch::x86_64::*;
    const CHAINS: usize = 16;
    let iters = 20_000_000usize / CHAINS;
    let mut acc = [_mm512_set1_ps(0.0); CHAINS];
    let (x, y) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let t0 = Instant::now();
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, x, y);
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let mut sum = 0.0f32;
    for a in acc {
        sum += _mm512_reduce_add_ps(a);
    }
    std::hint::black_box(sum);
    (iters * CHAINS * 16 * 2) as f64 / secs / 1e9
}

fn ours_round(agent: &mut Agent, data: &RandomBatch, updates: usize) -> f64 {
    let batch = data.batch();
    let t0 = Instant::now();
    for _ in 0..updates {
        std::hint::black_box(agent.update(&batch));
    }
    t0.elapsed().as_secs_f64() * 1e3 / updates as f64
}

fn torch_round(py: &PathBuf, cfg: &AgentConfig, updates: usize, fused: bool) -> Result<f64> {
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

#[allow(clippy::too_many_arguments)]
fn learner(
    algo: Algo,
    threads: usize,
    batch: usize,
    hidden: Option<Vec<usize>>,
    updates: usize,
    rounds: usize,
    torch: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    anyhow::ensure!(
        updates > 0 && rounds > 0,
        "--updates and --rounds must be positive"
    );
    let mut cfg = AgentConfig::paper(algo);
    cfg.threads = threads;
    cfg.batch_size = batch;
    cfg.target_update_every = 1;
    if let Some(h) = hidden {
        cfg.hidden = h;
    }
    let mut agent = Agent::new(cfg.clone(), 0)?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    let data = RandomBatch::new(&mut rng, batch, cfg.input_dim, cfg.action_dim);
    ours_round(&mut agent, &data, 20.min(updates));
    let (mut ours, mut eager, mut fused) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        ours.push(ours_round(&mut agent, &data, updates));
        if let Some(py) = &torch {
            eager.push(torch_round(py, &cfg, updates, false)?);
            fused.push(torch_round(py, &cfg, updates, true)?);
        }
    }
    let ms = median(ours);
    let gflops = agent.update_flops() as f64 / (ms * 1e-3) / 1e9;
    let peak = fma_peak_gflops(threads);
    let torch_eager = (!eager.is_empty()).then(|| median(eager));
    let torch_fused = (!fused.is_empty()).then(|| median(fused));
    let result = serde_json::json!({
        "algo": algo,
        "threads": threads,
        "batch": batch,
        "hidden": cfg.hidden,
        "ms_per_update": ms,
        "gflops": gflops,
        "mflop_per_update": agent.update_flops() as f64 / 1e6,
        "fma_peak_gflops": peak,
        "fraction_of_peak": peak.map(|p| gflops / p),
        "torch_eager_ms": torch_eager,
        "torch_fused_adam_ms": torch_fused,
        "speedup_vs_torch_eager": torch_eager.map(|t| t / ms),
        "speedup_vs_torch_fused": torch_fused.map(|t| t / ms),
    });
    if json {
        println!("{result}");
    } else {
        println!("{algo} update, batch {batch}, hidden {:?}, {threads} thread(s), median of {rounds} rounds:", cfg.hidden);
        println!(
            "  fetchrl            {ms:>7.2} ms  ({gflops:.0} GFLOP/s of {:.0} MFLOP)",
            agent.update_flops() as f64 / 1e6
        );
        if let Some(p) = peak {
            println!(
                "  fp32 FMA peak      {p:>7.0} GFLOP/s measured ({:.0}% used)",
                100.0 * gflops / p
            );
        }
        if let (Some(e), Some(f)) = (torch_eager, torch_fused) {
            println!("  PyTorch eager      {e:>7.2} ms  (fetchrl {:.2}×)", e / ms);
            println!("  PyTorch fused Adam {f:>7.2} ms  (fetchrl {:.2}×)", f / ms);
        }
    }
    Ok(())
}
