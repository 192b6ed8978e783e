//! `fetchrl dev dump-updates`: runs K updates from a fixed initial state and batch and writes
//! everything (config, initial weights, batches, noise, first-update gradients, final weights) to a
//! safetensors file, for the PyTorch cross-check in tests/crosscheck.

use std::collections::HashMap;
use std::path::PathBuf;

use agents::{Agent, AgentConfig, Algo, Nets, UpdateNoise};
use anyhow::{Context, Result};
use clap::Subcommand;
use mlp::io::{mlp_tensors, to_bytes, Tensor};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use bench::RandomBatch;

#[derive(Subcommand)]
pub enum DevCommand {
    /// Dump K updates for the PyTorch cross-check.
    DumpUpdates {
        #[arg(long)]
        algo: Algo,
        #[arg(long, default_value_t = 4)]
        updates: usize,
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// `agent.actor_batch_fraction`: the fraction of each batch the actor's loss takes.
        #[arg(long, default_value_t = 1.0)]
        actor_batch_fraction: f64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Trains one tiny epoch, then checkpoints `--saves` times into `--run-dir`, saying
    /// "saved N" after each: a test kills it mid-write and checks what is left restores.
    CheckpointLoop {
        #[arg(long)]
        run_dir: PathBuf,
        #[arg(long, default_value_t = 1000)]
        saves: usize,
    },
}

pub fn run(cmd: DevCommand) -> Result<()> {
    match cmd {
        DevCommand::DumpUpdates {
            algo,
            updates,
            threads,
            actor_batch_fraction,
            out,
        } => dump(algo, updates, threads, actor_batch_fraction, out),
        DevCommand::CheckpointLoop { run_dir, saves } => checkpoint_loop(&run_dir, saves),
    }
}

fn checkpoint_loop(run: &std::path::Path, saves: usize) -> Result<()> {
    let sets: Vec<String> = [
        "episodes_per_epoch=2",
        "updates_per_episode=2",
        "eval_episodes=1",
    ]
    .map(String::from)
    .to_vec();
    let cfg = learner::TrainConfig::resolve(
        learner::Preset::Baselines,
        fetch_env::Task::Push,
        Algo::Sac,
        None,
        &sets,
    )?;
    let assets = fetch_env::Assets::locate()?;
    let mut t = learner::Trainer::new(cfg, &assets)?;
    t.run_epoch(|_, _| {})?;
    std::fs::create_dir_all(run).with_context(|| format!("creating {}", run.display()))?;
    for i in 1..=saves {
        // The epoch counter tells the saves apart.
        t.core_mut().counters_mut().epoch = i;
        learner::checkpoint::save(t.core(), run, &[])?;
        println!("saved {i}");
    }
    Ok(())
}

/// The networks under `prefix` (and log α: SAC's, else the fixed one the cross-check's agent
/// starts from).
fn net_tensors(nets: &Nets, cfg: &AgentConfig, prefix: &str) -> Vec<Tensor> {
    let mut t = mlp_tensors(&nets.actor, nets.actor.params(), &format!("{prefix}actor."));
    if let Some(at) = nets.actor_target() {
        t.extend(mlp_tensors(
            at,
            at.params(),
            &format!("{prefix}actor_target."),
        ));
    }
    for (k, (c, ct)) in nets.critics.iter().zip(&nets.critic_targets).enumerate() {
        t.extend(mlp_tensors(c, c.params(), &format!("{prefix}critic{k}.")));
        t.extend(mlp_tensors(
            ct,
            ct.params(),
            &format!("{prefix}critic_target{k}."),
        ));
    }
    t.push(Tensor::from_slice(
        format!("{prefix}log_alpha"),
        vec![1],
        &[nets
            .temperature()
            .map_or(cfg.sac.alpha.ln(), |t| t.log_alpha)],
    ));
    t
}

fn dump(
    algo: Algo,
    updates: usize,
    threads: usize,
    actor_batch_fraction: f64,
    out: PathBuf,
) -> Result<()> {
    let mut cfg = AgentConfig::baselines(algo);
    if algo == Algo::Sac {
        cfg.hidden = vec![256, 256];
    }
    cfg.threads = threads;
    cfg.actor_batch_fraction = actor_batch_fraction;
    // Exercise every moving part within a few updates: targets every update, a lively α.
    cfg.target_update_every = 1;
    cfg.sac.autotune = true;
    let mut agent = Agent::new(cfg.clone(), 7)?;
    // Targets differ from the online nets in practice; start them apart so the test sees it.
    {
        let nets = agent.nets_mut();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let mut jitter = |p: &mut [f32]| {
            for x in p {
                *x += 0.01 * Distribution::<f32>::sample(&StandardNormal, &mut rng);
            }
        };
        if let Some(t) = nets.actor_target_mut() {
            jitter(t.params_mut());
        }
        for t in &mut nets.critic_targets {
            jitter(t.params_mut());
        }
    }
    let mut tensors = net_tensors(agent.nets(), &cfg, "init.");
    let (b, s, a) = (cfg.batch_size, cfg.input_dim, cfg.action_dim);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    for k in 0..updates {
        let data = RandomBatch::new(&mut rng, b, s, a);
        let mut normal = |n: usize| {
            (0..n)
                .map(|_| StandardNormal.sample(&mut rng))
                .collect::<Vec<f32>>()
        };
        let noise = UpdateNoise {
            next: normal(b * a),
            current: normal(b * a),
        };
        agent.update_with_noise(&data.batch(), &noise);
        tensors.push(Tensor::from_slice(
            format!("batch{k}.obs"),
            vec![b, s],
            &data.obs,
        ));
        tensors.push(Tensor::from_slice(
            format!("batch{k}.actions"),
            vec![b, a],
            &data.actions,
        ));
        tensors.push(Tensor::from_slice(
            format!("batch{k}.rewards"),
            vec![b, 1],
            &data.rewards,
        ));
        tensors.push(Tensor::from_slice(
            format!("batch{k}.discounts"),
            vec![b, 1],
            &data.discounts,
        ));
        tensors.push(Tensor::from_slice(
            format!("batch{k}.next_obs"),
            vec![b, s],
            &data.next_obs,
        ));
        tensors.push(Tensor::from_slice(
            format!("noise{k}.next"),
            vec![b, a],
            &noise.next,
        ));
        tensors.push(Tensor::from_slice(
            format!("noise{k}.current"),
            vec![b, a],
            &noise.current,
        ));
        if k == 0 {
            let g = agent.last_grads();
            let nets = agent.nets();
            tensors.extend(mlp_tensors(&nets.actor, &g.actor, "grad0.actor."));
            for (i, c) in nets.critics.iter().enumerate() {
                tensors.extend(mlp_tensors(c, &g.critics[i], &format!("grad0.critic{i}.")));
            }
        }
    }
    tensors.extend(net_tensors(agent.nets(), &cfg, "after."));
    let mut meta = HashMap::new();
    meta.insert("config".to_string(), serde_json::to_string(&cfg)?);
    meta.insert("updates".to_string(), updates.to_string());
    let bytes = to_bytes(&tensors, Some(meta))?;
    std::fs::write(&out, bytes).with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
