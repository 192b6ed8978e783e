//! Checkpoints: everything a run needs to continue exactly — networks (PyTorch names), targets,
//! Adam moments, α, normaliser sums, counters, RNG states and the replay buffer.
//!
//! `DIR/checkpoint/state.safetensors` (tensors), `state.json` (counters and RNGs),
//! `replay.safetensors` (the buffer). Written to a temporary directory and renamed into place, so
//! a crash mid-write leaves the previous checkpoint intact.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mlp::io::{mlp_tensors, read_mlp, read_tensor, to_bytes, Tensor};
use mlp::{Adam, Mlp};
use rand_pcg::Pcg64;
use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};

use crate::core::{Counters, LearnerCore};
use crate::{Error, TrainConfig};

/// Bumped when the layout changes; older checkpoints are refused with a clear message.
pub const FORMAT_VERSION: u32 = 1;

#[derive(Debug, Serialize, Deserialize)]
struct State {
    format_version: u32,
    counters: Counters,
    updates: u64,
    trainer_rng: Pcg64,
    agent_rng: Pcg64,
    actor_opt_step: u64,
    critic_opt_steps: Vec<u64>,
    alpha_opt_step: u64,
    obs_count: f64,
    goal_count: f64,
    replay_stored: u64,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.display().to_string(),
        source,
    }
}

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// The checkpoint directory of a run directory.
pub fn dir_of(run: &Path) -> PathBuf {
    run.join("checkpoint")
}

fn adam_tensors(name: &str, opt: &Adam) -> [Tensor; 2] {
    [
        Tensor::from_slice(format!("opt.{name}.m"), vec![opt.m.len()], &opt.m),
        Tensor::from_slice(format!("opt.{name}.v"), vec![opt.v.len()], &opt.v),
    ]
}

/// Writes the trainer's full state under `run/checkpoint`.
pub fn save(trainer: &LearnerCore, run: &Path) -> Result<(), Error> {
    let nets = trainer.agent.nets();
    let mut t: Vec<Tensor> = mlp_tensors(&nets.actor, nets.actor.params(), "actor.");
    if let Some(at) = &nets.actor_target {
        t.extend(mlp_tensors(at, at.params(), "actor_target."));
    }
    for (k, (c, ct)) in nets.critics.iter().zip(&nets.critic_targets).enumerate() {
        t.extend(mlp_tensors(c, c.params(), &format!("critic{k}.")));
        t.extend(mlp_tensors(ct, ct.params(), &format!("critic_target{k}.")));
    }
    t.extend(adam_tensors("actor", &nets.actor_opt));
    for (k, o) in nets.critic_opts.iter().enumerate() {
        t.extend(adam_tensors(&format!("critic{k}"), o));
    }
    // f64 values go in tensors, not JSON, so they round-trip bit for bit.
    t.push(Tensor::from_slice("log_alpha", vec![1], &[nets.log_alpha]));
    t.push(Tensor::from_slice(
        "opt.alpha.m",
        vec![1],
        &nets.alpha_opt.m,
    ));
    t.push(Tensor::from_slice(
        "opt.alpha.v",
        vec![1],
        &nets.alpha_opt.v,
    ));
    let (osum, osq, ocount) = trainer.norm.obs.sums();
    let (gsum, gsq, gcount) = trainer.norm.goal.sums();
    t.push(Tensor::from_slice("norm.obs.sum", vec![osum.len()], osum));
    t.push(Tensor::from_slice("norm.obs.sumsq", vec![osq.len()], osq));
    t.push(Tensor::from_slice("norm.goal.sum", vec![gsum.len()], gsum));
    t.push(Tensor::from_slice("norm.goal.sumsq", vec![gsq.len()], gsq));
    // Mean/std as actors use them, for users loading the policy elsewhere.
    t.push(Tensor::from_slice(
        "norm.obs.mean",
        vec![osum.len()],
        trainer.norm.obs.mean(),
    ));
    t.push(Tensor::from_slice(
        "norm.obs.std",
        vec![osum.len()],
        trainer.norm.obs.std(),
    ));
    t.push(Tensor::from_slice(
        "norm.goal.mean",
        vec![gsum.len()],
        trainer.norm.goal.mean(),
    ));
    t.push(Tensor::from_slice(
        "norm.goal.std",
        vec![gsum.len()],
        trainer.norm.goal.std(),
    ));

    let (obs, ach, des, act, stored) = trainer.buffer.raw();
    let replay = vec![
        Tensor::from_slice("obs", vec![obs.len()], obs),
        Tensor::from_slice("achieved", vec![ach.len()], ach),
        Tensor::from_slice("desired", vec![des.len()], des),
        Tensor::from_slice("actions", vec![act.len()], act),
    ];
    let state = State {
        format_version: FORMAT_VERSION,
        counters: trainer.counters,
        updates: trainer.agent.updates(),
        trainer_rng: trainer.rng.clone(),
        agent_rng: trainer.agent.rng().clone(),
        actor_opt_step: nets.actor_opt.step,
        critic_opt_steps: nets.critic_opts.iter().map(|o| o.step).collect(),
        alpha_opt_step: nets.alpha_opt.step,
        obs_count: ocount,
        goal_count: gcount,
        replay_stored: stored,
    };
    let mut meta = HashMap::new();
    meta.insert("algo".to_string(), trainer.cfg.agent.algo.to_string());
    meta.insert("task".to_string(), trainer.cfg.task.to_string());

    let final_dir = dir_of(run);
    let tmp = run.join("checkpoint.tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let err = |e: mlp::io::IoError| bad(&tmp, e.to_string());
    std::fs::write(
        tmp.join("state.safetensors"),
        to_bytes(&t, Some(meta)).map_err(err)?,
    )
    .map_err(io(&tmp))?;
    std::fs::write(
        tmp.join("replay.safetensors"),
        to_bytes(&replay, None).map_err(err)?,
    )
    .map_err(io(&tmp))?;
    let json = serde_json::to_string_pretty(&state).map_err(|e| bad(&tmp, e.to_string()))?;
    std::fs::write(tmp.join("state.json"), json).map_err(io(&tmp))?;
    std::fs::write(tmp.join("config.toml"), trainer.cfg.to_toml()).map_err(io(&tmp))?;
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(io(&final_dir))?;
    }
    std::fs::rename(&tmp, &final_dir).map_err(io(&final_dir))?;
    Ok(())
}

fn read_net(st: &SafeTensors<'_>, net: &mut Mlp, prefix: &str, path: &Path) -> Result<(), Error> {
    let mut values = vec![0.0f32; net.num_params()];
    read_mlp(st, net, prefix, &mut values).map_err(|e| bad(path, e.to_string()))?;
    net.params_mut().copy_from_slice(&values);
    Ok(())
}

fn read_flat<T: mlp::Scalar + mlp::io::ToLeBytes>(
    st: &SafeTensors<'_>,
    name: &str,
    len: usize,
    path: &Path,
) -> Result<Vec<T>, Error> {
    read_tensor::<T>(st, name, &[len]).map_err(|e| bad(path, e.to_string()))
}

/// The run configuration saved with a checkpoint.
pub fn load_config(run: &Path) -> Result<TrainConfig, Error> {
    let path = dir_of(run).join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    TrainConfig::from_toml(&text).map_err(|e| bad(&path, e.to_string()))
}

/// Restores a learner core built from the checkpoint's config (`cfg` may extend `epochs`). A
/// single-process trainer must `sync_policy` afterwards.
pub fn restore(trainer: &mut LearnerCore, run: &Path) -> Result<(), Error> {
    let dir = dir_of(run);
    let state_path = dir.join("state.json");
    let state: State =
        serde_json::from_str(&std::fs::read_to_string(&state_path).map_err(io(&state_path))?)
            .map_err(|e| bad(&state_path, e.to_string()))?;
    if state.format_version != FORMAT_VERSION {
        return Err(bad(
            &state_path,
            format!(
                "format {} is not the supported {FORMAT_VERSION}",
                state.format_version
            ),
        ));
    }
    let path = dir.join("state.safetensors");
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(&path, e.to_string()))?;
    {
        let nets = trainer.agent.nets_mut();
        read_net(&st, &mut nets.actor, "actor.", &path)?;
        if let Some(at) = nets.actor_target.as_mut() {
            read_net(&st, at, "actor_target.", &path)?;
        }
        for k in 0..nets.critics.len() {
            read_net(&st, &mut nets.critics[k], &format!("critic{k}."), &path)?;
            read_net(
                &st,
                &mut nets.critic_targets[k],
                &format!("critic_target{k}."),
                &path,
            )?;
        }
        let n = nets.actor_opt.m.len();
        nets.actor_opt.m = read_flat(&st, "opt.actor.m", n, &path)?;
        nets.actor_opt.v = read_flat(&st, "opt.actor.v", n, &path)?;
        nets.actor_opt.step = state.actor_opt_step;
        for k in 0..nets.critic_opts.len() {
            let n = nets.critic_opts[k].m.len();
            nets.critic_opts[k].m = read_flat(&st, &format!("opt.critic{k}.m"), n, &path)?;
            nets.critic_opts[k].v = read_flat(&st, &format!("opt.critic{k}.v"), n, &path)?;
            nets.critic_opts[k].step = *state
                .critic_opt_steps
                .get(k)
                .ok_or_else(|| bad(&state_path, "missing critic optimiser step"))?;
        }
        nets.alpha_opt.m = read_flat(&st, "opt.alpha.m", 1, &path)?;
        nets.alpha_opt.v = read_flat(&st, "opt.alpha.v", 1, &path)?;
        nets.alpha_opt.step = state.alpha_opt_step;
        nets.log_alpha = read_flat::<f64>(&st, "log_alpha", 1, &path)?[0];
    }
    let od = trainer.norm.obs.size();
    let gd = trainer.norm.goal.size();
    let (os, oq) = (
        read_flat::<f64>(&st, "norm.obs.sum", od, &path)?,
        read_flat::<f64>(&st, "norm.obs.sumsq", od, &path)?,
    );
    let (gs, gq) = (
        read_flat::<f64>(&st, "norm.goal.sum", gd, &path)?,
        read_flat::<f64>(&st, "norm.goal.sumsq", gd, &path)?,
    );
    trainer.norm.obs.set_sums(&os, &oq, state.obs_count);
    trainer.norm.goal.set_sums(&gs, &gq, state.goal_count);

    let rpath = dir.join("replay.safetensors");
    let rbytes = std::fs::read(&rpath).map_err(io(&rpath))?;
    let rst = SafeTensors::deserialize(&rbytes).map_err(|e| bad(&rpath, e.to_string()))?;
    let get = |name: &str| -> Result<Vec<f32>, Error> {
        let len = rst
            .tensor(name)
            .map_err(|_| bad(&rpath, format!("{name} missing")))?
            .shape()
            .iter()
            .product();
        read_flat(&rst, name, len, &rpath)
    };
    trainer.buffer.restore(
        get("obs")?,
        get("achieved")?,
        get("desired")?,
        get("actions")?,
        state.replay_stored,
    );

    trainer.agent.set_updates(state.updates);
    trainer.agent.set_rng(state.agent_rng);
    trainer.rng = state.trainer_rng;
    trainer.counters = state.counters;
    Ok(())
}
