//! Checkpoints of a learner core: everything a run needs to continue exactly — networks
//! (PyTorch names), targets, Adam moments, α, normaliser sums, counters, RNG states and the replay
//! buffer. This module maps the core to tensors and back; the files and their integrity are
//! `run_dir::checkpoint`'s.

use std::collections::HashMap;
use std::path::Path;

use mlp::io::{mlp_tensors, read_mlp, read_tensor, to_bytes, Tensor};
use mlp::{Adam, Mlp};
use run_dir::checkpoint::{self as files, ActorMark, State};
use safetensors::SafeTensors;

use crate::core::LearnerCore;
use crate::Error;

pub use files::{actor_marks, config as load_config, dir_of, exists};

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.display().to_string(),
        message: message.into(),
    }
}

fn adam_tensors(name: &str, opt: &Adam) -> [Tensor; 2] {
    [
        Tensor::from_slice(format!("opt.{name}.m"), vec![opt.m.len()], &opt.m),
        Tensor::from_slice(format!("opt.{name}.v"), vec![opt.v.len()], &opt.v),
    ]
}

/// Writes the core's full state under `run/checkpoint`, with where each actor's episode
/// sequence stood (none in a single-process run): the one way a checkpoint is written.
pub fn save(trainer: &LearnerCore, run: &Path, actors: &[ActorMark]) -> Result<(), Error> {
    let nets = trainer.agent.nets();
    let mut t: Vec<Tensor> = mlp_tensors(&nets.actor, nets.actor.params(), "actor.");
    if let Some(at) = nets.actor_target() {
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
    if let Some(temp) = nets.temperature() {
        // f64 values go in tensors, not JSON, so they round-trip bit for bit.
        t.push(Tensor::from_slice("log_alpha", vec![1], &[temp.log_alpha]));
        t.push(Tensor::from_slice("opt.alpha.m", vec![1], &temp.opt.m));
        t.push(Tensor::from_slice("opt.alpha.v", vec![1], &temp.opt.v));
    }
    let (osum, osq, ocount) = trainer.norm.obs.sums();
    let (gsum, gsq, gcount) = trainer.norm.goal.sums();
    t.push(Tensor::from_slice("norm.obs.sum", vec![osum.len()], osum));
    t.push(Tensor::from_slice("norm.obs.sumsq", vec![osq.len()], osq));
    t.push(Tensor::from_slice("norm.goal.sum", vec![gsum.len()], gsum));
    t.push(Tensor::from_slice("norm.goal.sumsq", vec![gsq.len()], gsq));
    t.extend(run_dir::solved::norm_tensors(&trainer.norm));

    let (obs, ach, des, act, stored) = trainer.buffer.raw();
    let replay = vec![
        Tensor::from_slice("obs", vec![obs.len()], obs),
        Tensor::from_slice("achieved", vec![ach.len()], ach),
        Tensor::from_slice("desired", vec![des.len()], des),
        Tensor::from_slice("actions", vec![act.len()], act),
    ];
    let mut meta = HashMap::new();
    meta.insert("algo".to_string(), trainer.cfg.agent.algo.to_string());
    meta.insert("task".to_string(), trainer.cfg.task.to_string());
    let tmp = files::tmp_of(run);
    let err = |e: mlp::io::IoError| bad(&tmp, e.to_string());
    let tensors = to_bytes(&t, Some(meta)).map_err(err)?;
    let replay = to_bytes(&replay, None).map_err(err)?;
    let state = State {
        format_version: files::FORMAT_VERSION,
        files: Default::default(),
        counters: trainer.counters,
        updates: trainer.agent.updates(),
        trainer_rng: trainer.rng.clone(),
        agent_rng: trainer.agent.rng().clone(),
        actor_opt_step: nets.actor_opt.step,
        critic_opt_steps: nets.critic_opts.iter().map(|o| o.step).collect(),
        alpha_opt_step: nets.temperature().map_or(0, |t| t.opt.step),
        obs_count: ocount,
        goal_count: gcount,
        replay_stored: stored,
        actors: actors.to_vec(),
    };
    Ok(files::write(run, &state, &tensors, &replay, &trainer.cfg)?)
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

/// Restores a learner core built from the checkpoint's config (`cfg` may extend `epochs`). A
/// single-process trainer must `sync_policy` afterwards.
pub fn restore(trainer: &mut LearnerCore, run: &Path) -> Result<(), Error> {
    let dir = dir_of(run);
    let state_path = dir.join(files::STATE);
    let files::Checkpoint {
        state,
        tensors,
        replay,
        ..
    } = files::read(run)?;
    let path = dir.join(files::TENSORS);
    let st = SafeTensors::deserialize(&tensors).map_err(|e| bad(&path, e.to_string()))?;
    {
        let nets = trainer.agent.nets_mut();
        read_net(&st, &mut nets.actor, "actor.", &path)?;
        if let Some(at) = nets.actor_target_mut() {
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
        // (Checkpoints from before each algorithm kept its own state hold these for all three.)
        if let Some(temp) = nets.temperature_mut() {
            temp.opt.m = read_flat(&st, "opt.alpha.m", 1, &path)?;
            temp.opt.v = read_flat(&st, "opt.alpha.v", 1, &path)?;
            temp.opt.step = state.alpha_opt_step;
            temp.log_alpha = read_flat::<f64>(&st, "log_alpha", 1, &path)?[0];
        }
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

    let rpath = dir.join(files::REPLAY);
    let rst = SafeTensors::deserialize(&replay).map_err(|e| bad(&rpath, e.to_string()))?;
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
