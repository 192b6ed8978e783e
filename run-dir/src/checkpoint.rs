//! `checkpoint/`: everything a run needs to continue exactly — `state.json` (counters, RNG
//! states, optimiser steps, where each actor's episode sequence stood, and a CRC-32C of every
//! other file), `state.safetensors` (networks with PyTorch names, targets, Adam moments, α,
//! normaliser sums), `replay.safetensors` (the buffer) and `config.toml`. Written to a
//! temporary directory and swapped into place, so a crash mid-write leaves the previous
//! checkpoint intact; read back only when every file matches its CRC. What goes into the tensors
//! is the learner's business (`learner::checkpoint`); this module keeps the files.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use train_config::TrainConfig;
use transport::TransportKind;

use crate::Error;

/// Bumped when the layout changes; older checkpoints are refused with a clear message.
pub const FORMAT_VERSION: u32 = 1;
pub const STATE: &str = "state.json";
pub const TENSORS: &str = "state.safetensors";
pub const REPLAY: &str = "replay.safetensors";
pub const CONFIG: &str = "config.toml";
/// The files besides state.json, in the order they are written.
const FILES: [&str; 3] = [TENSORS, REPLAY, CONFIG];

/// The checkpoint directory of a run directory.
pub fn dir_of(run: &Path) -> PathBuf {
    run.join("checkpoint")
}

/// Where a checkpoint is written before it is swapped in.
pub fn tmp_of(run: &Path) -> PathBuf {
    run.join("checkpoint.tmp")
}

/// Whether the run has a checkpoint to continue from.
pub fn exists(run: &Path) -> bool {
    dir_of(run).join(STATE).is_file()
}

/// Counters that advance with training.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub epoch: usize,
    pub env_steps: u64,
    pub episodes: u64,
    pub wall_s: f64,
}

/// One actor's place in its episode sequence, as of a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActorMark {
    pub id: u32,
    pub transport: TransportKind,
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

/// `state.json`: the learner's values that are not tensors, the format, and the other files'
/// checksums.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct State {
    /// Set by [`write`] ([`FORMAT_VERSION`]); a checkpoint of another is refused on read.
    pub format_version: u32,
    pub counters: Counters,
    pub updates: u64,
    pub trainer_rng: Pcg64,
    pub agent_rng: Pcg64,
    pub actor_opt_step: u64,
    pub critic_opt_steps: Vec<u64>,
    pub alpha_opt_step: u64,
    pub obs_count: f64,
    pub goal_count: f64,
    pub replay_stored: u64,
    /// What the learner had stored from each actor (absent in older checkpoints): a restarted
    /// learner knows a resend of a checkpointed episode as a duplicate, and counts what was
    /// stored after the checkpoint (and lost with the process) as lost in the restart.
    #[serde(default)]
    pub actors: Vec<ActorMark>,
    /// Set by [`write`]: the CRC-32C of every other file, checked on read, so a truncated or
    /// corrupted file is refused by name (absent in checkpoints written before it was added).
    #[serde(default)]
    pub files: BTreeMap<String, u32>,
}

/// A whole checkpoint, read back.
pub struct Checkpoint {
    pub state: State,
    /// `state.safetensors`' bytes.
    pub tensors: Vec<u8>,
    /// `replay.safetensors`' bytes.
    pub replay: Vec<u8>,
    pub config: TrainConfig,
}

/// Writes a checkpoint of `run`: `tensors` and `replay` are safetensors files' bytes.
pub fn write(
    run: &Path,
    state: &State,
    tensors: &[u8],
    replay: &[u8],
    config: &TrainConfig,
) -> Result<(), Error> {
    let config = config.to_toml();
    let contents: [&[u8]; 3] = [tensors, replay, config.as_bytes()];
    let file = State {
        format_version: FORMAT_VERSION,
        files: FILES
            .iter()
            .zip(contents)
            .map(|(name, bytes)| (name.to_string(), crc32c::crc32c(bytes)))
            .collect(),
        ..state.clone()
    };
    let tmp = tmp_of(run);
    let json = serde_json::to_string_pretty(&file).map_err(|e| Error::bad(&tmp, e.to_string()))?;
    let written = write_dir(&tmp, &contents, json.as_bytes());
    if let Err(e) = written.and_then(|()| swap_in(&tmp, &dir_of(run), run)) {
        // Frees what the attempt took (a full disk); the previous checkpoint is untouched.
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(())
}

/// The whole checkpoint of `run`, every file checked against its CRC.
pub fn read(run: &Path) -> Result<Checkpoint, Error> {
    let dir = dir_of(run);
    let state = read_state_file(&dir)?;
    Ok(Checkpoint {
        tensors: read_checked(&dir, TENSORS, &state.files)?,
        replay: read_checked(&dir, REPLAY, &state.files)?,
        config: config_in(&dir, &state.files)?,
        state,
    })
}

/// The checkpoint's `state.json` alone.
pub fn read_state(run: &Path) -> Result<State, Error> {
    read_state_file(&dir_of(run))
}

/// Where each actor's episode sequence stood at the checkpoint (empty for older checkpoints).
pub fn actor_marks(run: &Path) -> Result<Vec<ActorMark>, Error> {
    Ok(read_state(run)?.actors)
}

/// The run configuration saved with the checkpoint.
pub fn config(run: &Path) -> Result<TrainConfig, Error> {
    let dir = dir_of(run);
    config_in(&dir, &read_state_file(&dir)?.files)
}

fn config_in(dir: &Path, files: &BTreeMap<String, u32>) -> Result<TrainConfig, Error> {
    let path = dir.join(CONFIG);
    let bytes = read_checked(dir, CONFIG, files)?;
    let text = String::from_utf8(bytes).map_err(|e| Error::bad(&path, e.to_string()))?;
    TrainConfig::from_toml(&text).map_err(|e| Error::bad(&path, e.to_string()))
}

fn read_state_file(dir: &Path) -> Result<State, Error> {
    let path = dir.join(STATE);
    let file: State = crate::read_json(&path)?;
    if file.format_version != FORMAT_VERSION {
        return Err(Error::bad(
            &path,
            format!(
                "format {} is not the supported {FORMAT_VERSION}",
                file.format_version
            ),
        ));
    }
    Ok(file)
}

/// Reads a checkpoint file and checks it against the CRC recorded in state.json.
fn read_checked(dir: &Path, name: &str, files: &BTreeMap<String, u32>) -> Result<Vec<u8>, Error> {
    let path = dir.join(name);
    let bytes = std::fs::read(&path).map_err(Error::io(&path))?;
    if let Some(&want) = files.get(name) {
        let got = crc32c::crc32c(&bytes);
        if got != want {
            return Err(Error::bad(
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

/// Writes the checkpoint's files into a fresh `tmp` and makes them durable.
fn write_dir(tmp: &Path, contents: &[&[u8]; 3], state_json: &[u8]) -> Result<(), Error> {
    if tmp.exists() {
        std::fs::remove_dir_all(tmp).map_err(Error::io(tmp))?;
    }
    std::fs::create_dir_all(tmp).map_err(Error::io(tmp))?;
    let names = FILES.iter().chain(std::iter::once(&STATE));
    for (name, bytes) in names.zip(contents.iter().copied().chain([state_json])) {
        let path = tmp.join(name);
        let mut f = std::fs::File::create(&path).map_err(Error::io(&path))?;
        f.write_all(bytes)
            .and_then(|()| f.sync_all())
            .map_err(Error::io(&path))?;
    }
    sync_dir(tmp)
}

/// Puts `tmp` in place of `dest` in one step: at every instant `dest` is either the previous
/// checkpoint or the new one (a kill or a power cut mid-way leaves one of the two).
fn swap_in(tmp: &Path, dest: &Path, run: &Path) -> Result<(), Error> {
    if dest.exists() {
        exchange(tmp, dest).map_err(Error::io(dest))?;
        // `tmp` now holds the previous checkpoint.
        std::fs::remove_dir_all(tmp).map_err(Error::io(tmp))?;
    } else {
        std::fs::rename(tmp, dest).map_err(Error::io(dest))?;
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
        .map_err(Error::io(dir))
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::Algo;
    use fetch_env::Task;
    use rand::SeedableRng;
    use train_config::Preset;

    fn state() -> State {
        State {
            format_version: 0,
            files: BTreeMap::new(),
            counters: Counters {
                epoch: 3,
                env_steps: 150,
                episodes: 3,
                wall_s: 1.5,
            },
            updates: 30,
            trainer_rng: Pcg64::seed_from_u64(1),
            agent_rng: Pcg64::seed_from_u64(2),
            actor_opt_step: 15,
            critic_opt_steps: vec![30, 30],
            alpha_opt_step: 0,
            obs_count: 150.0,
            goal_count: 150.0,
            replay_stored: 3,
            actors: vec![ActorMark {
                id: 7,
                transport: TransportKind::Grpc,
                incarnation: 9,
                next_sequence: 3,
                earlier_sequences: 0,
                episodes: 3,
                rejected: 0,
                dropped: 0,
                duplicates: 1,
                lost_in_restart: 0,
            }],
        }
    }

    #[test]
    fn a_checkpoint_reads_back_and_a_corrupt_file_is_refused_by_name() {
        let run = crate::scratch("ckpt");
        assert!(!exists(&run));
        let cfg = TrainConfig::preset(Preset::Fast, Task::Reach, Algo::Td3);
        write(&run, &state(), b"tensors", b"replay", &cfg).unwrap();
        assert!(exists(&run) && !tmp_of(&run).exists());
        let c = read(&run).unwrap();
        assert_eq!(
            (c.tensors.as_slice(), c.replay.as_slice()),
            (&b"tensors"[..], &b"replay"[..])
        );
        assert_eq!(c.config, cfg);
        assert_eq!(c.state.counters, state().counters);
        assert_eq!(actor_marks(&run).unwrap(), state().actors);
        let text = std::fs::read_to_string(dir_of(&run).join(STATE)).unwrap();
        assert!(text.contains(r#""transport": "grpc""#), "{text}");
        // A second write swaps in whole.
        write(&run, &state(), b"tensors 2", b"replay", &cfg).unwrap();
        assert_eq!(read(&run).unwrap().tensors, b"tensors 2");
        std::fs::write(dir_of(&run).join(REPLAY), b"replaz").unwrap();
        let err = read(&run)
            .err()
            .expect("a corrupt replay is refused")
            .to_string();
        assert!(
            err.contains("replay.safetensors") && err.contains("CRC-32C"),
            "{err}"
        );
        std::fs::remove_dir_all(run).unwrap();
    }
}
