//! Training configuration: presets, a TOML file, and `section.field=value` overrides, resolved in
//! that order into one typed [`TrainConfig`] (a run's `config.toml`, whose reader and writer are
//! the `run-dir` crate's).

use agents::{AgentConfig, Algo};
use documented::DocumentedFields;
use fetch_env::{RewardType, Task};
use replay::ReplayConfig;
use serde::{Deserialize, Serialize};

pub mod reference;

/// Named starting points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The seed study: lr 1e-4, γ 0.98, polyak 0.05, 3×256 (SAC 2×256), fixed α, 400 × 50 episodes.
    Paper,
    /// OpenAI baselines' HER: lr 1e-3, 3×256, α auto-tuned for SAC.
    Baselines,
    /// `baselines` at the data-to-update ratio of baselines' multi-worker runs (batch 1024, 5
    /// updates per episode instead of one worker's 40 × 256, which stalls on Push) with bf16
    /// products (AMX or AVX512-BF16): the quickest way we know to solve Push on a small machine.
    Fast,
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Preset::Paper),
            "baselines" => Ok(Preset::Baselines),
            "fast" => Ok(Preset::Fast),
            _ => Err(format!(
                "unknown preset {s:?}: expected paper, baselines or fast"
            )),
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Preset::Paper => "paper",
            Preset::Baselines => "baselines",
            Preset::Fast => "fast",
        })
    }
}

/// The overrides in `FETCHRL_SET` (compose, Kubernetes, a sweep's cells), split on whitespace:
/// applied before the command line's `--set`.
pub fn env_overrides() -> Vec<String> {
    let env = std::env::var("FETCHRL_SET").unwrap_or_default();
    env.split_whitespace().map(str::to_owned).collect()
}

/// Bounds that catch a typo (an extra zero) rather than a choice.
const MAX_UPDATES_PER_EPISODE: usize = 100_000;
const MAX_REPLAY_K: usize = 64;
/// Longer sums than an episode's 50 steps are the same as 50.
const MAX_N_STEP: usize = fetch_env::MAX_EPISODE_STEPS;

/// Everything a training run is made of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The Fetch task (`--task`). Valid: reach, push, slide, pick_and_place.
    pub task: Task,
    /// The preset the run started from (`--preset`). Valid: paper, baselines, fast.
    pub preset: Preset,
    /// Run seed: networks, exploration, replay sampling, episode seeds (`--seed`).
    /// Valid: any u64.
    pub seed: u64,
    /// Epochs to train (the study: 400). Valid: ≥ 1.
    pub epochs: usize,
    /// Episodes collected per epoch (the study: 50). Valid: ≥ 1.
    pub episodes_per_epoch: usize,
    /// Gradient updates per collected episode: the replay ratio the learner keeps, however many
    /// actors feed it. Valid: 0 to 100 000.
    pub updates_per_episode: usize,
    /// Deterministic test episodes per epoch (the study: 10). Valid: ≥ 1.
    pub eval_episodes: usize,
    /// Epochs between checkpoints (one is also written at the end and on a stop).
    /// Valid: ≥ 1.
    pub checkpoint_every: usize,
    /// Sparse (−1 until the goal is reached, then 0) or dense (−distance) rewards.
    /// Valid: sparse, dense.
    pub reward_type: RewardType,
    /// The share of training episodes that start with the object already in the closed gripper
    /// (Andrychowicz et al. 2017 use 0.5); test episodes never do. Valid: 0 to 1, and above 0
    /// only on pick_and_place.
    #[serde(default)]
    pub grasped_starts: f64,
    /// The agent: networks, learning rates, exploration.
    pub agent: AgentConfig,
    /// The HER replay and the normalisers.
    pub replay: ReplayConfig,
    /// How the processes of a distributed run talk (every process reads it from config.toml, so
    /// they agree).
    #[serde(default)]
    pub transport: TransportConfig,
    /// The learner's gRPC status and control service.
    #[serde(default)]
    pub grpc: GrpcConfig,
    /// When the run counts as solved.
    #[serde(default)]
    pub solve: SolveConfig,
}

/// Solved = success over `episodes` deterministic test episodes of one epoch's weights ≥
/// `success`, and over `confirm` more on seeds no check used; the check runs on the epochs whose
/// own test reaches `success`, until one passes and is confirmed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct SolveConfig {
    /// Test episodes of the check (the epoch's own test counts toward them); 0 = no check.
    /// Valid: ≥ 0.
    pub episodes: usize,
    /// The success over the check's episodes that counts as solved. Valid: 0 to 1.
    pub success: f64,
    /// Test episodes on seeds no check used that a passing check's weights must also pass (at
    /// `success`) to count as solved: the passing check is the luckiest of several, so its own
    /// score flatters. 0 = the check alone. Valid: ≥ 0.
    // A config.toml without it was written before confirmations: its runs had none.
    #[serde(default)]
    pub confirm: usize,
}

impl Default for SolveConfig {
    fn default() -> Self {
        SolveConfig {
            episodes: 100,
            success: 0.9,
            confirm: 100,
        }
    }
}

/// Where the learner serves gRPC and how callers prove who they are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct GrpcConfig {
    /// Serve gRPC at all. Valid: true, false.
    pub enabled: bool,
    /// Bind address; port 0 picks a free one (written to `grpc.addr` in the run directory).
    /// Valid: HOST:PORT; a non-loopback address requires a token.
    pub bind: String,
    /// File holding the shared token (else the FETCHRL_TOKEN environment variable, else none):
    /// the actors' token, and every other role's that has no file of its own.
    /// Valid: a readable, non-empty file; unset.
    pub token_file: Option<String>,
    /// File holding the read-only status token (GetStatus, WatchStatus); with it set, the
    /// shared token no longer reads the status. Valid: a readable, non-empty file; unset.
    pub status_token_file: Option<String>,
    /// File holding the control token (SaveCheckpoint, Stop; it reads the status too); with it
    /// set, the shared token can no longer stop the run. Valid: a readable, non-empty file;
    /// unset.
    pub control_token_file: Option<String>,
    /// PEM certificate: serve TLS. Valid: a path, set together with `tls_key`; unset.
    pub tls_cert: Option<String>,
    /// PEM private key of `tls_cert`. Valid: a path, set together with `tls_cert`; unset.
    pub tls_key: Option<String>,
}

impl Default for GrpcConfig {
    fn default() -> Self {
        GrpcConfig {
            enabled: true,
            bind: "127.0.0.1:50051".into(),
            token_file: None,
            status_token_file: None,
            control_token_file: None,
            tls_cert: None,
            tls_key: None,
        }
    }
}

/// The tokens the learner accepts, one per power: the shared one (actors, and every role
/// without a token of its own), the read-only status one and the control one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RoleTokens {
    pub shared: Option<String>,
    pub status: Option<String>,
    pub control: Option<String>,
}

impl GrpcConfig {
    /// The token from `token_file` or `FETCHRL_TOKEN`, trimmed; None when neither is set.
    pub fn token(&self) -> Result<Option<String>, ConfigError> {
        if let Some(path) = &self.token_file {
            return read_token(path).map(Some);
        }
        Ok(std::env::var("FETCHRL_TOKEN")
            .ok()
            .map(|t| t.trim().to_string())
            .filter(|t| !t.is_empty()))
    }

    /// Every role's token: the shared one, and those of `status_token_file` and
    /// `control_token_file`. Two roles with the same token are refused: one would hold both.
    pub fn role_tokens(&self) -> Result<RoleTokens, ConfigError> {
        let file = |f: &Option<String>| f.as_deref().map(read_token).transpose();
        let tokens = RoleTokens {
            shared: self.token()?,
            status: file(&self.status_token_file)?,
            control: file(&self.control_token_file)?,
        };
        let all = [&tokens.shared, &tokens.status, &tokens.control];
        for (i, a) in all.iter().enumerate() {
            if let Some(a) = a {
                if all[i + 1..]
                    .iter()
                    .any(|b| b.as_deref() == Some(a.as_str()))
                {
                    return Err(ConfigError::Invalid(
                        "two of the shared, status and control tokens are the same: each role \
                         needs a token of its own"
                            .into(),
                    ));
                }
            }
        }
        Ok(tokens)
    }
}

/// A token file's content, trimmed; empty is refused.
fn read_token(path: &str) -> Result<String, ConfigError> {
    let t = std::fs::read_to_string(path).map_err(|source| ConfigError::TokenFile {
        path: path.into(),
        source,
    })?;
    let t = t.trim().to_string();
    if t.is_empty() {
        return Err(ConfigError::Invalid(format!("token file {path} is empty")));
    }
    Ok(t)
}

/// Sizing of the one-host transport.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct TransportConfig {
    /// Most actor processes the shared-memory services admit. Valid: ≥ 1.
    pub max_actors: usize,
    /// Episodes queued per actor at the learner before the actor waits. The learner sweeps a
    /// queue into its own slots before it reads them, so up to twice this is in flight, each
    /// episode acted with weights a cycle older than the next (`policy_lag` in the metrics).
    /// Valid: ≥ 1.
    pub episode_queue: usize,
    /// Updates between weight broadcasts; 0 = once per cycle (`updates_per_episode`).
    /// Valid: ≥ 0.
    pub broadcast_every: u64,
}

impl Default for TransportConfig {
    fn default() -> Self {
        TransportConfig {
            max_actors: 16,
            episode_queue: 8,
            broadcast_every: 0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("cannot read token file {path}: {source}")]
    TokenFile {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config file {path} is not valid TOML: {source}")]
    Parse {
        path: String,
        source: toml::de::Error,
    },
    #[error("override {0:?} must look like section.field=value")]
    OverrideSyntax(String),
    #[error("override {key}: {message}")]
    Override { key: String, message: String },
    #[error("configuration is invalid: {0}")]
    Invalid(String),
}

impl TrainConfig {
    /// The agent a preset starts from on every task, before its per-task changes: the study's
    /// networks and rates (`paper`) or OpenAI baselines' (`baselines`, `fast`).
    pub fn preset_agent(preset: Preset, algo: Algo) -> AgentConfig {
        match preset {
            Preset::Paper => AgentConfig::paper(algo),
            Preset::Baselines | Preset::Fast => AgentConfig::baselines(algo),
        }
    }

    /// The preset for `task` and `algo`.
    pub fn preset(preset: Preset, task: Task, algo: Algo) -> Self {
        let mut agent = Self::preset_agent(preset, algo);
        let mut updates_per_episode = 40;
        let mut grasped_starts = 0.0;
        let mut replay = ReplayConfig::default();
        if preset == Preset::Fast {
            agent.batch_size = 1024;
            agent.matmul = mlp::Matmul::Bf16;
            updates_per_episode = 5;
            // Andrychowicz et al. (2017): half of Pick-and-Place's training episodes start with
            // the box in the hand. Without them this preset never solved it in 300 epochs; with
            // them DDPG was solved on 3 seeds of 3 (epochs 92-101), TD3 on 2 of 2 (143, 148).
            if task.can_hold_object() {
                grasped_starts = 0.5;
            }
            // Push (results/recipes/README.md). 3-step returns, DDPG and TD3: solved at
            // epochs 133, 132, 101 against 189, 235+, 121 (DDPG) and 147, 126, 147 against 172,
            // 190, - (TD3); not on Pick-and-Place (DDPG: 155 against 84-117); not SAC (with
            // 3 x 128, seed 0 stalled at 0.09 by epoch 125); Slide is not measured. 3 x 128
            // networks, at 2.1-2.4x less time an epoch side by side: DDPG (3-step) at 117, 133,
            // 124; TD3 (3-step) at 127, 185, 160; SAC (1-step) at 162, 112, 164 against
            // 3 x 256's 117, 105-115, not in 105: sooner on the clock for all three. 8
            // relabelled goals per real one instead of 4, DDPG: solved at 105, 119, 89 where 15
            // runs of the same seeds took 105-155 (each seed before all five of its own); TD3:
            // 113, 126, 119 against 127-147, 148-185, 91-170 (median 119 against 147.5); SAC
            // (1-step): 130, 114, 142 against seven runs' 162-188+, 112-174, 164-173 (median 130
            // against 173).
            // DDPG's actor loss on half the batch: its update 1.35x cheaper, solved at 98, 99,
            // 101, 109, 122, 132 where 27 runs of the whole batch took 84-142 (median 109).
            if task == Task::Push {
                agent.hidden = vec![128, 128, 128];
                replay.replay_k = 8;
                if algo != Algo::Sac {
                    replay.n_step = 3;
                }
                if algo == Algo::Ddpg {
                    agent.actor_batch_fraction = 0.5;
                }
            }
        }
        agent.input_dim = task.obs_dim() + fetch_env::GOAL_DIM;
        agent.action_dim = fetch_env::ACTION_DIM;
        TrainConfig {
            task,
            preset,
            seed: 0,
            epochs: 400,
            episodes_per_epoch: 50,
            updates_per_episode,
            eval_episodes: 10,
            checkpoint_every: 10,
            reward_type: RewardType::Sparse,
            grasped_starts,
            agent,
            replay,
            transport: TransportConfig::default(),
            grpc: GrpcConfig::default(),
            solve: SolveConfig::default(),
        }
    }

    /// Resolves preset → `file` (TOML, any subset of fields) → `overrides` (`a.b=value`, value
    /// parsed as TOML, else taken as a string), then validates.
    pub fn resolve(
        preset: Preset,
        task: Task,
        algo: Algo,
        file: Option<&str>,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        Self::resolve_layers(preset, task, algo, &[], file, overrides)
    }

    /// As `resolve`, with `machine` overrides (e.g. threads = this host's cores) applied between
    /// the preset and the file, so the file and the command line still win over them.
    pub fn resolve_layers(
        preset: Preset,
        task: Task,
        algo: Algo,
        machine: &[String],
        file: Option<&str>,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        let base = Self::preset(preset, task, algo);
        let mut tree =
            toml::Value::try_from(&base).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        apply_overrides(&mut tree, machine)?;
        if let Some(path) = file {
            let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                path: path.into(),
                source,
            })?;
            let layer: toml::Value =
                toml::from_str(&text).map_err(|source| ConfigError::Parse {
                    path: path.into(),
                    source,
                })?;
            merge(&mut tree, layer);
        }
        apply_overrides(&mut tree, overrides)?;
        let cfg: TrainConfig = tree
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Invalid(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses a resolved config written by a run (`config.toml`).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: TrainConfig =
            toml::from_str(text).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The fields where `other` differs from `self`, as `key: ours, theirs`, leaving out keys
    /// under any of `ignore` (dotted prefixes such as `agent.threads` or `grpc`). What a sweep
    /// compares before it takes an existing run directory for one of its cells.
    pub fn differences(&self, other: &TrainConfig, ignore: &[&str]) -> Vec<String> {
        self.changes(other, ignore)
            .into_iter()
            .map(|c| format!("{}: {}, {}", c.field, c.value, c.other))
            .collect()
    }

    /// The fields whose values differ from `other`'s, in key order, but for `ignore`.
    pub fn changes(&self, other: &TrainConfig, ignore: &[&str]) -> Vec<Change> {
        let tree = |c: &TrainConfig| toml::Value::try_from(c).expect("the config serialises");
        let mut out = Vec::new();
        diff_tree("", &tree(self), &tree(other), ignore, &mut out);
        out
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the config serialises to TOML")
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        // The agent's checks name its fields; here they get their section.
        self.agent
            .validate()
            .map_err(|e| ConfigError::Invalid(format!("agent.{}", e.0)))?;
        let want = self.task.obs_dim() + fetch_env::GOAL_DIM;
        if self.agent.input_dim != want {
            return Err(ConfigError::Invalid(format!(
                "agent.input_dim = {} but {} needs {want} (observation + goal)",
                self.agent.input_dim, self.task
            )));
        }
        if self.agent.action_dim != fetch_env::ACTION_DIM {
            return Err(ConfigError::Invalid(format!(
                "agent.action_dim must be {}",
                fetch_env::ACTION_DIM
            )));
        }
        for (name, v) in [
            ("epochs", self.epochs),
            ("episodes_per_epoch", self.episodes_per_epoch),
            ("eval_episodes", self.eval_episodes),
            ("checkpoint_every", self.checkpoint_every),
        ] {
            if v == 0 {
                return Err(ConfigError::Invalid(format!("{name} must be positive")));
            }
        }
        if !(0.0..=1.0).contains(&self.grasped_starts) {
            return Err(ConfigError::Invalid(format!(
                "grasped_starts = {} is not a share in [0, 1]",
                self.grasped_starts
            )));
        }
        if self.grasped_starts > 0.0 && !self.task.can_hold_object() {
            let can: Vec<&str> = Task::ALL
                .iter()
                .filter(|t| t.can_hold_object())
                .map(|t| t.name())
                .collect();
            return Err(ConfigError::Invalid(format!(
                "grasped_starts = {}: {} has no object the gripper can hold (only {})",
                self.grasped_starts,
                self.task,
                can.join(", ")
            )));
        }
        let r = &self.replay;
        if r.clip_energy.is_nan() || r.clip_energy <= 0.0 {
            return Err(ConfigError::Invalid(format!(
                "replay.clip_energy = {} must be positive (it caps each step's energy gain)",
                r.clip_energy
            )));
        }
        if !r.energy_temperature.is_finite() || r.energy_temperature < 0.0 {
            return Err(ConfigError::Invalid(format!(
                "replay.energy_temperature = {} must be a finite number ≥ 0",
                r.energy_temperature
            )));
        }
        if self.updates_per_episode > MAX_UPDATES_PER_EPISODE {
            return Err(ConfigError::Invalid(format!(
                "updates_per_episode = {} is more than {MAX_UPDATES_PER_EPISODE}",
                self.updates_per_episode
            )));
        }
        if self.grpc.enabled && self.grpc.bind.parse::<std::net::SocketAddr>().is_err() {
            return Err(ConfigError::Invalid(format!(
                "grpc.bind = {:?} is not HOST:PORT",
                self.grpc.bind
            )));
        }
        if self.grpc.tls_cert.is_some() != self.grpc.tls_key.is_some() {
            return Err(ConfigError::Invalid(
                "grpc.tls_cert and grpc.tls_key go together".into(),
            ));
        }
        if self.transport.max_actors == 0 || self.transport.episode_queue == 0 {
            return Err(ConfigError::Invalid(
                "transport.max_actors and transport.episode_queue must be positive".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.solve.success) {
            return Err(ConfigError::Invalid(format!(
                "solve.success = {} must be in [0, 1]",
                self.solve.success
            )));
        }
        if self.replay.capacity < fetch_env::MAX_EPISODE_STEPS {
            return Err(ConfigError::Invalid(
                "replay.capacity must hold at least one episode".into(),
            ));
        }
        if self.replay.replay_k > MAX_REPLAY_K {
            return Err(ConfigError::Invalid(format!(
                "replay.replay_k = {} is more than {MAX_REPLAY_K} (k = 4 relabels 80 % of goals)",
                self.replay.replay_k
            )));
        }
        if !(1..=MAX_N_STEP).contains(&self.replay.n_step) {
            return Err(ConfigError::Invalid(format!(
                "replay.n_step = {} must be in 1..={MAX_N_STEP} (1 is HER's one-step target)",
                self.replay.n_step
            )));
        }
        for (name, v) in [
            ("replay.obs_clip", f64::from(self.replay.obs_clip)),
            ("replay.norm_eps", self.replay.norm_eps),
            ("replay.norm_clip", f64::from(self.replay.norm_clip)),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ConfigError::Invalid(format!(
                    "{name} = {v} must be positive"
                )));
            }
        }
        Ok(())
    }
}

fn parse_value(raw: &str) -> toml::Value {
    let raw = raw.trim();
    toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

/// Applies `key=value` overrides in order.
fn apply_overrides(tree: &mut toml::Value, overrides: &[String]) -> Result<(), ConfigError> {
    for o in overrides {
        let (key, raw) = o
            .split_once('=')
            .ok_or_else(|| ConfigError::OverrideSyntax(o.clone()))?;
        let value = parse_value(raw);
        set_path(tree, key.trim(), value).map_err(|message| ConfigError::Override {
            key: key.into(),
            message,
        })?;
    }
    Ok(())
}

/// Appends `key: a, b` for every leaf where `a` and `b` differ (a key on one side only reads
/// `unset` on the other).
/// One field in which two configs differ: its dotted name, this config's value and the other's.
#[derive(Clone, Debug, PartialEq)]
pub struct Change {
    pub field: String,
    pub value: toml::Value,
    pub other: toml::Value,
}

fn diff_tree(key: &str, a: &toml::Value, b: &toml::Value, ignore: &[&str], out: &mut Vec<Change>) {
    let ignored = ignore
        .iter()
        .any(|i| key == *i || key.starts_with(&format!("{i}.")));
    if ignored {
        return;
    }
    if let (toml::Value::Table(ta), toml::Value::Table(tb)) = (a, b) {
        let mut keys: Vec<&String> = ta.keys().chain(tb.keys()).collect();
        keys.sort();
        keys.dedup();
        let unset = toml::Value::String("unset".into());
        for k in keys {
            let sub = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            let (va, vb) = (ta.get(k).unwrap_or(&unset), tb.get(k).unwrap_or(&unset));
            diff_tree(&sub, va, vb, ignore, out);
        }
    } else if a != b {
        out.push(Change {
            field: key.to_string(),
            value: a.clone(),
            other: b.clone(),
        });
    }
}

fn merge(base: &mut toml::Value, layer: toml::Value) {
    match (base, layer) {
        (toml::Value::Table(b), toml::Value::Table(l)) => {
            for (k, v) in l {
                match b.get_mut(&k) {
                    Some(existing) => merge(existing, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, l) => *b = l,
    }
}

fn set_path(tree: &mut toml::Value, key: &str, value: toml::Value) -> Result<(), String> {
    let mut node = tree;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let table = node
            .as_table_mut()
            .ok_or_else(|| format!("{} is not a section", parts[..i].join(".")))?;
        if i + 1 == parts.len() {
            // Unset optional fields are absent from the tree; a misspelt field is caught when the
            // tree is turned back into the typed config (unknown fields are refused).
            table.insert(part.to_string(), value);
            return Ok(());
        }
        node = table
            .get_mut(*part)
            .ok_or_else(|| format!("no section {part:?}"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_carry_the_papers_values() {
        let p = TrainConfig::preset(Preset::Paper, Task::Push, Algo::Sac);
        assert_eq!(p.agent.hidden, vec![256, 256]);
        assert_eq!(
            (p.agent.actor_lr, p.agent.gamma, p.agent.tau),
            (1e-4, 0.98, 0.05)
        );
        assert_eq!(p.agent.input_dim, 28);
        assert!(!p.agent.sac.autotune);
        let b = TrainConfig::preset(Preset::Baselines, Task::Reach, Algo::Ddpg);
        assert_eq!((b.agent.actor_lr, b.agent.input_dim), (1e-3, 13));
        assert_eq!(b.replay.replay_k, 4);
        let f = TrainConfig::preset(Preset::Fast, Task::Push, Algo::Td3);
        assert_eq!(f.agent.actor_lr, 1e-3);
        assert_eq!((f.agent.batch_size, f.updates_per_episode), (1024, 5));
        assert_eq!(f.agent.matmul, mlp::Matmul::Bf16);
        assert_eq!("fast".parse::<Preset>(), Ok(Preset::Fast));
        // 3-step returns: the fast preset's, on Push with DDPG and TD3 only.
        let n_step = |p, t, a| TrainConfig::preset(p, t, a).replay.n_step;
        assert_eq!(n_step(Preset::Fast, Task::Push, Algo::Ddpg), 3);
        assert_eq!(n_step(Preset::Fast, Task::Push, Algo::Td3), 3);
        assert_eq!(n_step(Preset::Fast, Task::Push, Algo::Sac), 1);
        assert_eq!(n_step(Preset::Fast, Task::PickAndPlace, Algo::Ddpg), 1);
        assert_eq!(n_step(Preset::Fast, Task::Slide, Algo::Td3), 1);
        assert_eq!(n_step(Preset::Paper, Task::Push, Algo::Ddpg), 1);
        assert_eq!(n_step(Preset::Baselines, Task::Push, Algo::Td3), 1);
        // The actor's loss on half the batch: the fast preset's, on Push with DDPG only.
        let fraction = |p, t, a| TrainConfig::preset(p, t, a).agent.actor_batch_fraction;
        assert_eq!(fraction(Preset::Fast, Task::Push, Algo::Ddpg), 0.5);
        assert_eq!(fraction(Preset::Fast, Task::Push, Algo::Td3), 1.0);
        assert_eq!(fraction(Preset::Fast, Task::PickAndPlace, Algo::Ddpg), 1.0);
        assert_eq!(fraction(Preset::Paper, Task::Push, Algo::Ddpg), 1.0);
        // A smaller batch keeps the fraction valid (a row count would pass the batch).
        let small = TrainConfig::resolve(
            Preset::Fast,
            Task::Push,
            Algo::Ddpg,
            None,
            &["agent.batch_size=256".to_string()],
        );
        assert_eq!(small.map(|c| c.agent.actor_rows()).ok(), Some(128));
        // 8 relabelled goals per real one: the fast preset's, on Push with DDPG and TD3 only.
        let replay_k = |p, t, a| TrainConfig::preset(p, t, a).replay.replay_k;
        assert_eq!(replay_k(Preset::Fast, Task::Push, Algo::Ddpg), 8);
        assert_eq!(replay_k(Preset::Fast, Task::Push, Algo::Td3), 8);
        assert_eq!(replay_k(Preset::Fast, Task::Push, Algo::Sac), 8);
        assert_eq!(replay_k(Preset::Fast, Task::PickAndPlace, Algo::Ddpg), 4);
        assert_eq!(replay_k(Preset::Paper, Task::Push, Algo::Ddpg), 4);
        assert_eq!(replay_k(Preset::Baselines, Task::Push, Algo::Td3), 4);
        let hidden = |p, t, a| TrainConfig::preset(p, t, a).agent.hidden;
        assert_eq!(hidden(Preset::Fast, Task::Push, Algo::Ddpg), [128; 3]);
        assert_eq!(hidden(Preset::Fast, Task::Push, Algo::Td3), [128; 3]);
        assert_eq!(hidden(Preset::Fast, Task::Push, Algo::Sac), [128; 3]);
        assert_eq!(hidden(Preset::Fast, Task::Slide, Algo::Sac), [256; 3]);
        assert_eq!(
            hidden(Preset::Fast, Task::PickAndPlace, Algo::Ddpg),
            [256; 3]
        );
        assert_eq!(hidden(Preset::Paper, Task::Push, Algo::Ddpg), [256; 3]);
        assert_eq!(hidden(Preset::Baselines, Task::Push, Algo::Ddpg), [256; 3]);
        // Grasped starts: the fast preset's, on the one task whose gripper can hold the object;
        // the study's and baselines' settings never had them.
        let grasped = |p, t| TrainConfig::preset(p, t, Algo::Ddpg).grasped_starts;
        assert_eq!(grasped(Preset::Fast, Task::PickAndPlace), 0.5);
        for t in [Task::Reach, Task::Push, Task::Slide] {
            assert_eq!(grasped(Preset::Fast, t), 0.0, "{t}");
        }
        assert_eq!(grasped(Preset::Paper, Task::PickAndPlace), 0.0);
        assert_eq!(grasped(Preset::Baselines, Task::PickAndPlace), 0.0);
    }

    #[test]
    fn differences_name_each_field_that_differs_and_skip_the_ignored() {
        let fast = TrainConfig::preset(Preset::Fast, Task::Push, Algo::Ddpg);
        assert!(fast.differences(&fast.clone(), &[]).is_empty());
        let mut other = fast.clone();
        other.epochs += 1;
        other.agent.threads += 1;
        other.agent.batch_size = 256;
        other.grasped_starts = 0.5;
        let d = fast.differences(&other, &["epochs", "agent.threads"]);
        assert_eq!(
            d,
            ["agent.batch_size: 1024, 256", "grasped_starts: 0.0, 0.5"],
            "{d:?}"
        );
        let paper = TrainConfig::preset(Preset::Paper, Task::Push, Algo::Ddpg);
        let d = fast.differences(&paper, &["epochs"]);
        assert!(
            d.contains(&r#"preset: "fast", "paper""#.to_string()),
            "{d:?}"
        );
        assert!(d.iter().any(|l| l.starts_with("agent.actor_lr: ")), "{d:?}");
    }

    #[test]
    fn machine_defaults_sit_under_the_file_and_the_command_line() {
        let dir = std::env::temp_dir().join(format!("fetchrl-cfg-m-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(&file, "[agent]\nthreads = 3\nbatch_size = 64\n").unwrap();
        let machine = [
            "agent.threads=2".to_string(),
            "agent.batch_size=32".to_string(),
        ];
        let (p, t, a) = (Preset::Baselines, Task::Reach, Algo::Ddpg);
        let bare = TrainConfig::resolve_layers(p, t, a, &machine, None, &[]).unwrap();
        assert_eq!((bare.agent.threads, bare.agent.batch_size), (2, 32));
        let f = file.to_str();
        let filed = TrainConfig::resolve_layers(p, t, a, &machine, f, &[]).unwrap();
        assert_eq!(filed.agent.threads, 3, "the file beats the machine default");
        let set = ["agent.threads=1".to_string()];
        let cli = TrainConfig::resolve_layers(p, t, a, &machine, f, &set).unwrap();
        assert_eq!(cli.agent.threads, 1, "--set beats both");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn file_then_overrides_win() {
        let dir = std::env::temp_dir().join(format!("fetchrl-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(
            &file,
            "epochs = 7\n[agent]\nactor_lr = 0.0005\n[agent.td3]\npolicy_delay = 3\n",
        )
        .unwrap();
        let sets = vec![
            "agent.actor_lr=2e-4".to_string(),
            "seed=9".into(),
            "reward_type=dense".into(),
        ];
        let c = TrainConfig::resolve(Preset::Paper, Task::Push, Algo::Td3, file.to_str(), &sets)
            .unwrap();
        assert_eq!(
            (c.epochs, c.seed, c.agent.actor_lr, c.agent.td3.policy_delay),
            (7, 9, 2e-4, 3)
        );
        assert_eq!(c.reward_type, RewardType::Dense);
        assert_eq!(TrainConfig::from_toml(&c.to_toml()).unwrap(), c);
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn bad_configs_say_what_is_wrong() {
        let r = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            TrainConfig::resolve(Preset::Paper, Task::Push, Algo::Ddpg, None, &sets)
                .unwrap_err()
                .to_string()
        };
        assert!(r(&["agent.gamma=1.5"]).contains("gamma"));
        assert!(r(&["agent.learning_rate=1"]).contains("learning_rate"));
        assert!(r(&["epochs"]).contains("section.field=value"));
        assert!(r(&["agent.input_dim=10"]).contains("input_dim"));
        assert!(r(&["replay.n_step=0"]).contains("replay.n_step = 0"));
        assert!(r(&["replay.n_step=51"]).contains("replay.n_step = 51"));
        assert!(r(&["replay.clip_energy=0"]).contains("replay.clip_energy = 0"));
        assert!(r(&["replay.energy_temperature=-1"]).contains("replay.energy_temperature = -1"));
        assert!(r(&["replay.prioritization=\"td\""]).contains("prioritization"));
        // Push's gripper is blocked: nothing to start holding.
        assert!(r(&["grasped_starts=0.5"]).contains("(only pick_and_place)"));
        let pnp = |v: &str| {
            let sets = vec![format!("grasped_starts={v}")];
            TrainConfig::resolve(Preset::Fast, Task::PickAndPlace, Algo::Ddpg, None, &sets)
        };
        assert_eq!(pnp("0.5").map(|c| c.grasped_starts).ok(), Some(0.5));
        assert_eq!(pnp("0").map(|c| c.grasped_starts).ok(), Some(0.0));
        assert!(pnp("1.5")
            .unwrap_err()
            .to_string()
            .contains("grasped_starts"));
        assert!(
            r(&["epochs=\"many\""]).contains("epochs")
                || r(&["epochs=\"many\""]).contains("invalid")
        );
    }
}
