//! Fixed, validated byte layouts for everything that crosses a process boundary. Little-endian; each
//! record starts with a 4-byte magic and a format version, so a record from another program or
//! another version is refused with a reason instead of misread.

use fetch_env::Task;
use replay::{Episode, EpisodeShape};

/// Version of every layout in this module; bumped on any change.
pub const FORMAT_VERSION: u16 = 3;

const EPISODE_MAGIC: [u8; 4] = *b"FRLE";
const WEIGHTS_MAGIC: [u8; 4] = *b"FRLW";
const EVAL_MAGIC: [u8; 4] = *b"FRLV";
const STATUS_MAGIC: [u8; 4] = *b"FRLS";

/// Why a record was refused. Every variant names what was wrong, for the log and the counters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    #[error("record too short: {len} bytes, need at least {need}")]
    Truncated { len: usize, need: usize },
    #[error("not a {expected} record (magic {found:?})")]
    Magic {
        expected: &'static str,
        found: [u8; 4],
    },
    #[error("format version {found}, this build speaks {FORMAT_VERSION}")]
    Version { found: u16 },
    #[error("unknown {what} code {code}")]
    Code { what: &'static str, code: u8 },
    #[error("dimensions {found:?} do not match the run's {expected:?}")]
    Shape {
        found: EpisodeShape,
        expected: EpisodeShape,
    },
    #[error("record has {found} bytes, its header implies {expected}")]
    Length { found: usize, expected: usize },
    #[error("{field} holds a non-finite value at index {index}")]
    NotFinite { field: &'static str, index: usize },
    #[error("{0}")]
    Invalid(String),
}

/// Reads little-endian fields from a byte slice, failing cleanly on short input.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        let end = self.pos + n;
        if end > self.buf.len() {
            return Err(WireError::Truncated {
                len: self.buf.len(),
                need: end,
            });
        }
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(
            self.take(2)?.try_into().expect("2 bytes"),
        ))
    }
    fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn u64(&mut self) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn f64(&mut self) -> Result<f64, WireError> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    /// `n` f32 values appended to `out` (cleared first), each checked finite.
    fn f32s(&mut self, n: usize, field: &'static str, out: &mut Vec<f32>) -> Result<(), WireError> {
        let bytes = self.take(n * 4)?;
        out.clear();
        out.reserve(n);
        for (i, c) in bytes.chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !v.is_finite() {
                return Err(WireError::NotFinite { field, index: i });
            }
            out.push(v);
        }
        Ok(())
    }
    fn header(&mut self, magic: [u8; 4], name: &'static str) -> Result<(), WireError> {
        let found: [u8; 4] = self.take(4)?.try_into().expect("4 bytes");
        if found != magic {
            return Err(WireError::Magic {
                expected: name,
                found,
            });
        }
        let v = self.u16()?;
        if v != FORMAT_VERSION {
            return Err(WireError::Version { found: v });
        }
        Ok(())
    }
    fn finish(&self) -> Result<(), WireError> {
        if self.pos != self.buf.len() {
            return Err(WireError::Length {
                found: self.buf.len(),
                expected: self.pos,
            });
        }
        Ok(())
    }
}

/// Appends little-endian fields to a byte buffer.
struct Writer<'a>(&'a mut Vec<u8>);

impl Writer<'_> {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
}

pub fn task_code(task: Task) -> u8 {
    match task {
        Task::Reach => 0,
        Task::Push => 1,
        Task::Slide => 2,
        Task::PickAndPlace => 3,
    }
}

pub fn task_from_code(code: u8) -> Result<Task, WireError> {
    Ok(match code {
        0 => Task::Reach,
        1 => Task::Push,
        2 => Task::Slide,
        3 => Task::PickAndPlace,
        _ => return Err(WireError::Code { what: "task", code }),
    })
}

/// A whole episode from an actor.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeRecord {
    pub run_id: u64,
    pub actor_id: u32,
    /// Version of the weights the actor acted with.
    pub weight_version: u64,
    pub task: Option<Task>,
    /// The env seed of the episode.
    pub seed: u64,
    /// Counts this actor's episodes from 0, so the learner sees gaps (drops) and restarts.
    pub sequence: u64,
    pub shape: Option<EpisodeShape>,
    pub episode: Episode,
}

/// Size of an episode record's fixed header.
pub const EPISODE_HEADER: usize = 4 + 2 + 1 + 1 + 8 + 4 + 8 + 8 + 8 + 2 * 4;

/// Bytes of an encoded episode of `shape`.
pub fn episode_len(shape: &EpisodeShape) -> usize {
    let t = shape.steps;
    EPISODE_HEADER
        + 4 * ((t + 1) * (shape.obs_dim + shape.goal_dim)
            + t * (shape.goal_dim + shape.action_dim + 1))
}

impl EpisodeRecord {
    /// Encodes into `out` (cleared first; reuse it to avoid allocating).
    pub fn encode(&self, task: Task, shape: &EpisodeShape, out: &mut Vec<u8>) {
        out.clear();
        out.reserve(episode_len(shape));
        let mut w = Writer(out);
        w.0.extend_from_slice(&EPISODE_MAGIC);
        w.u16(FORMAT_VERSION);
        w.u8(task_code(task));
        w.u8(0);
        w.u64(self.run_id);
        w.u32(self.actor_id);
        w.u64(self.weight_version);
        w.u64(self.seed);
        w.u64(self.sequence);
        for d in [shape.steps, shape.obs_dim, shape.goal_dim, shape.action_dim] {
            w.u16(d as u16);
        }
        let e = &self.episode;
        w.f32s(&e.obs);
        w.f32s(&e.achieved);
        w.f32s(&e.desired);
        w.f32s(&e.actions);
        w.f32s(&e.success);
    }

    /// Decodes and validates `bytes` against the run's task and shape into `self` (reusing its
    /// buffers). Checks magic, version, dimensions, length, finiteness, actions in [−1, 1] and
    /// success flags in {0, 1}.
    pub fn decode_into(
        &mut self,
        bytes: &[u8],
        task: Task,
        expected: &EpisodeShape,
    ) -> Result<(), WireError> {
        let mut r = Reader::new(bytes);
        r.header(EPISODE_MAGIC, "episode")?;
        let found_task = task_from_code(r.u8()?)?;
        r.u8()?;
        self.run_id = r.u64()?;
        self.actor_id = r.u32()?;
        self.weight_version = r.u64()?;
        self.seed = r.u64()?;
        self.sequence = r.u64()?;
        let shape = EpisodeShape {
            steps: r.u16()? as usize,
            obs_dim: r.u16()? as usize,
            goal_dim: r.u16()? as usize,
            action_dim: r.u16()? as usize,
        };
        if shape != *expected {
            return Err(WireError::Shape {
                found: shape,
                expected: *expected,
            });
        }
        if found_task != task {
            return Err(WireError::Invalid(format!(
                "episode of task {found_task}, this run trains {task}"
            )));
        }
        let want = episode_len(&shape);
        if bytes.len() != want {
            return Err(WireError::Length {
                found: bytes.len(),
                expected: want,
            });
        }
        let t = shape.steps;
        let e = &mut self.episode;
        r.f32s((t + 1) * shape.obs_dim, "obs", &mut e.obs)?;
        r.f32s((t + 1) * shape.goal_dim, "achieved", &mut e.achieved)?;
        r.f32s(t * shape.goal_dim, "desired", &mut e.desired)?;
        r.f32s(t * shape.action_dim, "actions", &mut e.actions)?;
        r.f32s(t, "success", &mut e.success)?;
        r.finish()?;
        if let Some(i) = e.actions.iter().position(|a| !(-1.0..=1.0).contains(a)) {
            return Err(WireError::Invalid(format!(
                "action {i} = {} is outside [-1, 1]",
                e.actions[i]
            )));
        }
        if let Some(i) = e.success.iter().position(|&s| s != 0.0 && s != 1.0) {
            return Err(WireError::Invalid(format!(
                "success flag {i} = {} is not 0 or 1",
                e.success[i]
            )));
        }
        self.task = Some(found_task);
        self.shape = Some(shape);
        Ok(())
    }
}

/// Algorithm codes on the wire.
pub const ALGO_DDPG: u8 = 0;
pub const ALGO_TD3: u8 = 1;
pub const ALGO_SAC: u8 = 2;

/// Statistics of the epoch that just ended, carried by epoch-end weights so the evaluator can
/// write complete metrics lines.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpochStats {
    pub env_steps: u64,
    pub episodes: u64,
    pub wall_s: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_mean: f64,
    /// NaN when the algorithm has no temperature.
    pub alpha: f64,
    /// Mean gradient updates between the weights the epoch's episodes were acted with and their
    /// storage; NaN when none was measured.
    pub policy_lag: f64,
}

/// Versioned actor weights plus the normaliser statistics actors need.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WeightsRecord {
    pub run_id: u64,
    /// Increases with every broadcast.
    pub version: u64,
    pub algo: u8,
    pub updates: u64,
    /// The epoch these weights end (0 while an epoch is under way).
    pub epoch: u32,
    /// Set on the learner's last broadcast: actors and evaluator exit after it.
    pub stop: bool,
    /// Layer widths of the actor, input to output.
    pub sizes: Vec<u32>,
    pub params: Vec<f32>,
    pub obs_mean: Vec<f32>,
    pub obs_std: Vec<f32>,
    pub goal_mean: Vec<f32>,
    pub goal_std: Vec<f32>,
    pub stats: EpochStats,
    /// Episodes stored per actor id at the last epoch end (for the run's TensorBoard log).
    pub actor_episodes: Vec<ActorEpisodes>,
}

/// One actor's stored episodes, as the learner counted them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActorEpisodes {
    pub actor_id: u32,
    pub episodes: u64,
}

/// Most actors a weights record lists.
pub const MAX_LISTED_ACTORS: usize = 1024;

impl WeightsRecord {
    /// Whether an encoded weights record carries the stop flag, without decoding it.
    pub fn peek_stop(bytes: &[u8]) -> bool {
        bytes.len() > 7 && bytes[..4] == WEIGHTS_MAGIC && bytes[7] != 0
    }

    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        let mut w = Writer(out);
        w.0.extend_from_slice(&WEIGHTS_MAGIC);
        w.u16(FORMAT_VERSION);
        w.u8(self.algo);
        w.u8(u8::from(self.stop));
        w.u64(self.run_id);
        w.u64(self.version);
        w.u64(self.updates);
        w.u32(self.epoch);
        w.u16(self.sizes.len() as u16);
        for &s in &self.sizes {
            w.u32(s);
        }
        w.u32(self.params.len() as u32);
        w.f32s(&self.params);
        w.u16(self.obs_mean.len() as u16);
        w.f32s(&self.obs_mean);
        w.f32s(&self.obs_std);
        w.u16(self.goal_mean.len() as u16);
        w.f32s(&self.goal_mean);
        w.f32s(&self.goal_std);
        let s = &self.stats;
        w.u64(s.env_steps);
        w.u64(s.episodes);
        for v in [
            s.wall_s,
            s.critic_loss,
            s.actor_loss,
            s.q_mean,
            s.alpha,
            s.policy_lag,
        ] {
            w.f64(v);
        }
        let listed = &self.actor_episodes[..self.actor_episodes.len().min(MAX_LISTED_ACTORS)];
        w.u16(listed.len() as u16);
        for a in listed {
            w.u32(a.actor_id);
            w.u64(a.episodes);
        }
    }

    /// Encoded size of the per-actor list with `actors` entries.
    pub fn actor_list_len(actors: usize) -> usize {
        2 + 12 * actors.min(MAX_LISTED_ACTORS)
    }

    /// Decodes into `self`, reusing its buffers. The parameter count must match the layer widths.
    pub fn decode_into(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        let mut r = Reader::new(bytes);
        r.header(WEIGHTS_MAGIC, "weights")?;
        self.algo = r.u8()?;
        if self.algo > ALGO_SAC {
            return Err(WireError::Code {
                what: "algorithm",
                code: self.algo,
            });
        }
        self.stop = r.u8()? != 0;
        self.run_id = r.u64()?;
        self.version = r.u64()?;
        self.updates = r.u64()?;
        self.epoch = r.u32()?;
        let n = r.u16()? as usize;
        if !(2..=64).contains(&n) {
            return Err(WireError::Invalid(format!("{n} layer sizes")));
        }
        self.sizes.clear();
        for _ in 0..n {
            self.sizes.push(r.u32()?);
        }
        let want: usize = self
            .sizes
            .windows(2)
            .map(|w| (w[0] as usize + 1) * w[1] as usize)
            .sum();
        let count = r.u32()? as usize;
        if count != want {
            return Err(WireError::Invalid(format!(
                "{count} parameters for layer sizes {:?} (need {want})",
                self.sizes
            )));
        }
        r.f32s(count, "params", &mut self.params)?;
        let od = r.u16()? as usize;
        r.f32s(od, "obs_mean", &mut self.obs_mean)?;
        r.f32s(od, "obs_std", &mut self.obs_std)?;
        let gd = r.u16()? as usize;
        r.f32s(gd, "goal_mean", &mut self.goal_mean)?;
        r.f32s(gd, "goal_std", &mut self.goal_std)?;
        if od + gd != self.sizes[0] as usize {
            return Err(WireError::Invalid(format!(
                "normaliser {od}+{gd} does not match input {}",
                self.sizes[0]
            )));
        }
        if self.obs_std.iter().chain(&self.goal_std).any(|&s| s <= 0.0) {
            return Err(WireError::Invalid("normaliser std must be positive".into()));
        }
        self.stats = EpochStats {
            env_steps: r.u64()?,
            episodes: r.u64()?,
            wall_s: r.f64()?,
            critic_loss: r.f64()?,
            actor_loss: r.f64()?,
            q_mean: r.f64()?,
            alpha: r.f64()?,
            policy_lag: r.f64()?,
        };
        let n = r.u16()? as usize;
        if n > MAX_LISTED_ACTORS {
            return Err(WireError::Invalid(format!("{n} actors listed")));
        }
        self.actor_episodes.clear();
        for _ in 0..n {
            self.actor_episodes.push(ActorEpisodes {
                actor_id: r.u32()?,
                episodes: r.u64()?,
            });
        }
        r.finish()
    }
}

/// One evaluation from the evaluator.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EvalRecord {
    pub run_id: u64,
    pub epoch: u32,
    pub weight_version: u64,
    pub episodes: u32,
    pub success_rate: f64,
    pub mean_final_distance: f64,
}

impl EvalRecord {
    pub const LEN: usize = 4 + 2 + 8 + 4 + 8 + 4 + 8 + 8;

    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        let mut w = Writer(out);
        w.0.extend_from_slice(&EVAL_MAGIC);
        w.u16(FORMAT_VERSION);
        w.u64(self.run_id);
        w.u32(self.epoch);
        w.u64(self.weight_version);
        w.u32(self.episodes);
        w.f64(self.success_rate);
        w.f64(self.mean_final_distance);
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader::new(bytes);
        r.header(EVAL_MAGIC, "evaluation")?;
        let rec = EvalRecord {
            run_id: r.u64()?,
            epoch: r.u32()?,
            weight_version: r.u64()?,
            episodes: r.u32()?,
            success_rate: r.f64()?,
            mean_final_distance: r.f64()?,
        };
        r.finish()?;
        if !(0.0..=1.0).contains(&rec.success_rate) {
            return Err(WireError::Invalid(format!(
                "success rate {}",
                rec.success_rate
            )));
        }
        Ok(rec)
    }
}

/// Learner state codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RunState {
    #[default]
    Starting,
    Training,
    Done,
}

/// A compact snapshot of the learner, published a few times a second.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatusRecord {
    pub run_id: u64,
    pub state: RunState,
    pub epoch: u32,
    pub epochs: u32,
    pub env_steps: u64,
    pub episodes: u64,
    pub updates: u64,
    pub weight_version: u64,
    pub replay_transitions: u64,
    pub rejected: u64,
    pub dropped: u64,
    /// NaN before the first evaluation.
    pub last_success: f64,
    pub wall_s: f64,
}

impl StatusRecord {
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        let mut w = Writer(out);
        w.0.extend_from_slice(&STATUS_MAGIC);
        w.u16(FORMAT_VERSION);
        w.u8(self.state as u8);
        w.u64(self.run_id);
        w.u32(self.epoch);
        w.u32(self.epochs);
        for v in [
            self.env_steps,
            self.episodes,
            self.updates,
            self.weight_version,
            self.replay_transitions,
            self.rejected,
            self.dropped,
        ] {
            w.u64(v);
        }
        w.f64(self.last_success);
        w.f64(self.wall_s);
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader::new(bytes);
        r.header(STATUS_MAGIC, "status")?;
        let state = match r.u8()? {
            0 => RunState::Starting,
            1 => RunState::Training,
            2 => RunState::Done,
            code => {
                return Err(WireError::Code {
                    what: "run state",
                    code,
                })
            }
        };
        let s = StatusRecord {
            state,
            run_id: r.u64()?,
            epoch: r.u32()?,
            epochs: r.u32()?,
            env_steps: r.u64()?,
            episodes: r.u64()?,
            updates: r.u64()?,
            weight_version: r.u64()?,
            replay_transitions: r.u64()?,
            rejected: r.u64()?,
            dropped: r.u64()?,
            last_success: r.f64()?,
            wall_s: r.f64()?,
        };
        r.finish()?;
        Ok(s)
    }
}
