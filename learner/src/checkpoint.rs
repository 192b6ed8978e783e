//! Checkpoints: everything a run needs to continue exactly — networks (PyTorch names), targets,
//! Adam moments, α, normaliser sums, counters, RNG states and the replay buffer.
//!
//! `DIR/checkpoint/state.safetensors` (tensors), `state.json` (counters and RNGs),
//! `replay.safetensors` (the buffer). Written to a temporary directory and renamed into place, so
//! a crash mid-write leaves the previous checkpoint intact.

use std::collections::{BTreeMap, HashMap};
use std::io::Write as _;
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
    /// CRC-32C of every other file of the checkpoint, checked on restore: a truncated or
    /// corrupted file is refused by name (absent in checkpoints written before it was added).
    #[serde(default)]
    files: BTreeMap<String, u32>,
    /// What the learner had stored from each actor (absent in older checkpoints): a restarted
    /// learner knows a resend of a checkpointed episode as a duplicate, and counts what was
    /// stored after the checkpoint (and lost with the process) as lost in the restart.
    #[serde(default)]
    actors: Vec<ActorMark>,
}

/// One actor's place in its episode sequence, as of a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActorMark {
    pub id: u32,
    /// "iceoryx2" or "grpc".
    pub transport: String,
    pub incarnation: u64,
    pub next_sequence: u64,
    /// Sequence numbers of earlier processes of this actor (restarted ones).
    pub earlier_sequences: u64,
    pub episodes: u64,
    pub rejected: u64,
    pub dropped: u64,
    pub duplicates: u64,
    pub lost_in_restart: u64,
}

/// The checkpoint's files besides state.json, in the order they are written.
const FILES: [&str; 3] = ["state.safetensors", "replay.safetensors", "config.toml"];

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |error| Error::Io {
        path: path.display().to_string(),
        error,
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
    save_with_actors(trainer, run, &[])
}

/// As `save`, with where each actor's episode sequence stood (a learner serving actors).
pub fn save_with_actors(
    trainer: &LearnerCore,
    run: &Path,
    actors: &[ActorMark],
) -> Result<(), Error> {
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
    t.extend(evaluator::solved::norm_tensors(&trainer.norm));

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
    let tmp = run.join("checkpoint.tmp");
    let err = |e: mlp::io::IoError| bad(&tmp, e.to_string());
    let contents: [Vec<u8>; 3] = [
        to_bytes(&t, Some(meta)).map_err(err)?,
        to_bytes(&replay, None).map_err(err)?,
        trainer.cfg.to_toml().into_bytes(),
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
        files: FILES
            .iter()
            .zip(&contents)
            .map(|(name, bytes)| (name.to_string(), crc32c::crc32c(bytes)))
            .collect(),
        actors: actors.to_vec(),
    };
    let json = serde_json::to_string_pretty(&state).map_err(|e| bad(&tmp, e.to_string()))?;
    let written = write_dir(&tmp, &contents, json.as_bytes());
    if let Err(e) = written.and_then(|()| swap_in(&tmp, &dir_of(run), run)) {
        // Frees what the attempt took (a full disk); the previous checkpoint is untouched.
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(())
}

/// Writes the checkpoint's files into a fresh `tmp` and makes them durable.
fn write_dir(tmp: &Path, contents: &[Vec<u8>; 3], state_json: &[u8]) -> Result<(), Error> {
    if tmp.exists() {
        std::fs::remove_dir_all(tmp).map_err(io(tmp))?;
    }
    std::fs::create_dir_all(tmp).map_err(io(tmp))?;
    let names = FILES.iter().chain(std::iter::once(&"state.json"));
    for (name, bytes) in names.zip(contents.iter().map(Vec::as_slice).chain([state_json])) {
        let path = tmp.join(name);
        let mut f = std::fs::File::create(&path).map_err(io(&path))?;
        f.write_all(bytes)
            .and_then(|()| f.sync_all())
            .map_err(io(&path))?;
    }
    sync_dir(tmp)
}

/// Puts `tmp` in place of `dest` in one step: at every instant `dest` is either the previous
/// checkpoint or the new one (a kill or a power cut mid-way leaves one of the two).
fn swap_in(tmp: &Path, dest: &Path, run: &Path) -> Result<(), Error> {
    if dest.exists() {
        exchange(tmp, dest).map_err(io(dest))?;
        // `tmp` now holds the previous checkpoint.
        std::fs::remove_dir_all(tmp).map_err(io(tmp))?;
    } else {
        std::fs::rename(tmp, dest).map_err(io(dest))?;
    }
    sync_dir(run)
}

/// renameat2(RENAME_EXCHANGE): swaps two paths atomically (Linux ≥ 3.15).
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::other("a path with a NUL byte"))
    };
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: two valid NUL-terminated paths; the call reads them and touches no other memory.
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

fn sync_dir(dir: &Path) -> Result<(), Error> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io(dir))
}

/// Reads a checkpoint file and checks it against the CRC recorded in state.json.
fn read_checked(dir: &Path, name: &str, files: &BTreeMap<String, u32>) -> Result<Vec<u8>, Error> {
    let path = dir.join(name);
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    if let Some(&want) = files.get(name) {
        let got = crc32c::crc32c(&bytes);
        if got != want {
            return Err(bad(
                &path,
                format!(
                    "CRC-32C {got:#010x} of {} bytes is not the {want:#010x} recorded in \
                     state.json: the file is truncated or corrupt",
                    bytes.len()
                ),
            ));
        }
    }
    Ok(bytes)
}

fn read_state(dir: &Path) -> Result<State, Error> {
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
    Ok(state)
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

/// Where each actor's episode sequence stood at the checkpoint (empty for older checkpoints).
pub fn actor_marks(run: &Path) -> Result<Vec<ActorMark>, Error> {
    Ok(read_state(&dir_of(run))?.actors)
}

/// The run configuration saved with a checkpoint.
pub fn load_config(run: &Path) -> Result<TrainConfig, Error> {
    let dir = dir_of(run);
    let path = dir.join("config.toml");
    let state = read_state(&dir)?;
    let bytes = read_checked(&dir, "config.toml", &state.files)?;
    let text = String::from_utf8(bytes).map_err(|e| bad(&path, e.to_string()))?;
    TrainConfig::from_toml(&text).map_err(|e| bad(&path, e.to_string()))
}

/// Restores a learner core built from the checkpoint's config (`cfg` may extend `epochs`). A
/// single-process trainer must `sync_policy` afterwards.
pub fn restore(trainer: &mut LearnerCore, run: &Path) -> Result<(), Error> {
    let dir = dir_of(run);
    let state_path = dir.join("state.json");
    let state = read_state(&dir)?;
    let path = dir.join("state.safetensors");
    let bytes = read_checked(&dir, "state.safetensors", &state.files)?;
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
    let rbytes = read_checked(&dir, "replay.safetensors", &state.files)?;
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
