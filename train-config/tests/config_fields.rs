//! Every config field, table-driven: a value of the wrong type, a value out of range and an
//! unknown field beside it are each refused with a message that names the field. The table must
//! list every field the config has, so a new field without a range fails here.

use agents::Algo;
use fetch_env::Task;
use train_config::{Preset, TrainConfig};

/// Each field and a value out of its range, or `None` with why any well-typed value is valid.
const FIELDS: &[(&str, Result<&str, &str>)] = &[
    ("task", Ok("\"cube\"")),
    ("preset", Ok("\"slow\"")),
    ("seed", Err("any u64 is a seed")),
    ("epochs", Ok("0")),
    ("episodes_per_epoch", Ok("0")),
    ("updates_per_episode", Ok("100001")),
    ("eval_episodes", Ok("0")),
    ("checkpoint_every", Ok("0")),
    ("reward_type", Ok("\"shaped\"")),
    ("grasped_starts", Ok("1.5")),
    ("agent.algo", Ok("\"ppo\"")),
    ("agent.input_dim", Ok("27")),
    ("agent.action_dim", Ok("3")),
    ("agent.hidden", Ok("[]")),
    ("agent.actor_lr", Ok("0.0")),
    ("agent.critic_lr", Ok("-1e-3")),
    ("agent.gamma", Ok("1.0")),
    ("agent.tau", Ok("0.0")),
    ("agent.target_update_every", Ok("0")),
    ("agent.clip_target", Err("a boolean")),
    ("agent.action_l2", Ok("-1.0")),
    ("agent.batch_size", Ok("0")),
    ("agent.actor_batch_fraction", Ok("0.0")),
    ("agent.threads", Ok("0")),
    ("agent.matmul", Ok("\"f16\"")),
    ("agent.noise_eps", Ok("-0.1")),
    ("agent.random_eps", Ok("1.5")),
    ("agent.adam_betas", Ok("[1.0, 0.999]")),
    ("agent.adam_eps", Ok("0.0")),
    ("agent.td3.policy_noise", Ok("-0.2")),
    ("agent.td3.noise_clip", Ok("-0.5")),
    ("agent.td3.policy_delay", Ok("0")),
    ("agent.sac.alpha", Ok("0.0")),
    ("agent.sac.autotune", Err("a boolean")),
    ("agent.sac.alpha_lr", Ok("-1e-3")),
    ("agent.sac.target_entropy", Err("any entropy is a target")),
    ("replay.capacity", Ok("10")),
    ("replay.replay_k", Ok("65")),
    ("replay.obs_clip", Ok("0.0")),
    ("replay.norm_eps", Ok("0.0")),
    ("replay.norm_clip", Ok("-5.0")),
    ("replay.n_step", Ok("0")),
    ("replay.prioritization", Ok("\"tderror\"")),
    ("replay.clip_energy", Ok("0.0")),
    ("replay.energy_temperature", Ok("-1.0")),
    ("transport.max_actors", Ok("0")),
    ("transport.episode_queue", Ok("0")),
    (
        "transport.broadcast_every",
        Err("0 = once per cycle; any count is a choice"),
    ),
    ("grpc.enabled", Err("a boolean")),
    ("grpc.bind", Ok("\"nowhere\"")),
    (
        "grpc.token_file",
        Err("a path, read when the learner starts (a missing file is refused then)"),
    ),
    (
        "grpc.status_token_file",
        Err("a path, read when the learner starts (a missing file is refused then)"),
    ),
    (
        "grpc.control_token_file",
        Err("a path, read when the learner starts (a missing file is refused then)"),
    ),
    ("grpc.tls_cert", Ok("\"/cert.pem\"")),
    ("grpc.tls_key", Ok("\"/key.pem\"")),
    ("solve.episodes", Err("0 = no check; any count is a choice")),
    ("solve.success", Ok("1.5")),
    (
        "solve.confirm",
        Err("0 = the check alone; any count is a choice"),
    ),
];

fn resolve(overrides: &[String]) -> Result<TrainConfig, String> {
    TrainConfig::resolve_layers(Preset::Paper, Task::Push, Algo::Td3, &[], None, overrides)
        .map_err(|e| e.to_string())
}

/// Every leaf of the config as TOML (path, value).
fn leaves(v: &toml::Value, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaves(v, &path, out);
            }
        }
        v => out.push((prefix.to_string(), v.clone())),
    }
}

/// The optional fields whose value, when set, is a number.
const NUMERIC_OPTIONS: [&str; 2] = ["agent.sac.alpha_lr", "agent.sac.target_entropy"];

fn config_leaves() -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    for algo in [Algo::Ddpg, Algo::Td3, Algo::Sac] {
        for preset in [Preset::Paper, Preset::Baselines, Preset::Fast] {
            let cfg = TrainConfig::preset(preset, Task::Push, algo);
            let tree: toml::Value = toml::from_str(&cfg.to_toml()).expect("config TOML");
            leaves(&tree, "", &mut out);
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out.dedup_by(|a, b| a.0 == b.0);
    out
}

#[test]
fn the_table_lists_every_field() {
    for (key, _) in config_leaves() {
        assert!(
            FIELDS.iter().any(|(k, _)| *k == key),
            "config field {key} is not in the table"
        );
    }
    assert!(resolve(&[]).is_ok());
}

#[test]
fn a_value_of_the_wrong_type_names_the_field() {
    let types: std::collections::HashMap<String, toml::Value> =
        config_leaves().into_iter().collect();
    for (key, _) in FIELDS {
        // Optional fields (absent by default) are strings, but for the numeric ones.
        let wrong = match types.get(*key) {
            None if NUMERIC_OPTIONS.contains(key) => "\"many\"",
            Some(toml::Value::String(_)) | None => "42",
            Some(toml::Value::Boolean(_)) => "\"yes\"",
            Some(_) => "\"many\"",
        };
        let e = resolve(&[format!("{key}={wrong}")]).expect_err(key);
        assert!(e.contains(&format!("`{key}`")), "{key}={wrong}: {e}");
    }
}

#[test]
fn a_value_out_of_range_names_the_field() {
    for (key, range) in FIELDS {
        let Ok(bad) = range else { continue };
        let e = resolve(&[format!("{key}={bad}")]).expect_err(key);
        let leaf = key.rsplit('.').next().expect("a name");
        assert!(e.contains(leaf), "{key}={bad}: {e}");
    }
}

#[test]
fn an_unknown_field_in_every_section_is_refused_by_name() {
    for section in [
        "",
        "agent.",
        "agent.td3.",
        "agent.sac.",
        "replay.",
        "transport.",
        "grpc.",
    ] {
        let e = resolve(&[format!("{section}learning_rate=1")]).expect_err(section);
        assert!(
            e.contains("unknown field `learning_rate`"),
            "{section}: {e}"
        );
    }
}
