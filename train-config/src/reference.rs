//! The configuration's reference (`docs/configuration.md`, `fetchrl config --list`): every field of
//! `config.toml`, its default in each preset, what it means and what it may be — the last two
//! from the field's own doc comment ("… Valid: …"), so the reference cannot drift from the code.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use agents::{AgentConfig, Algo, SacConfig, Td3Config};
use documented::DocumentedFields;
use fetch_env::Task;
use replay::ReplayConfig;

use crate::{GrpcConfig, Preset, SolveConfig, TrainConfig, TransportConfig};

/// A struct of the configuration: its TOML section, its fields and their doc comments.
struct Section {
    path: &'static str,
    title: &'static str,
    names: &'static [&'static str],
    docs: &'static [&'static str],
}

const SECTIONS: [Section; 8] = [
    Section {
        path: "",
        title: "The run",
        names: TrainConfig::FIELD_NAMES,
        docs: TrainConfig::FIELD_DOCS,
    },
    Section {
        path: "agent",
        title: "`[agent]`: networks, learning, exploration",
        names: AgentConfig::FIELD_NAMES,
        docs: AgentConfig::FIELD_DOCS,
    },
    Section {
        path: "agent.td3",
        title: "`[agent.td3]`",
        names: Td3Config::FIELD_NAMES,
        docs: Td3Config::FIELD_DOCS,
    },
    Section {
        path: "agent.sac",
        title: "`[agent.sac]`",
        names: SacConfig::FIELD_NAMES,
        docs: SacConfig::FIELD_DOCS,
    },
    Section {
        path: "replay",
        title: "`[replay]`: HER replay and normalisers",
        names: ReplayConfig::FIELD_NAMES,
        docs: ReplayConfig::FIELD_DOCS,
    },
    Section {
        path: "transport",
        title: "`[transport]`: the processes of a local run",
        names: TransportConfig::FIELD_NAMES,
        docs: TransportConfig::FIELD_DOCS,
    },
    Section {
        path: "grpc",
        title: "`[grpc]`: status, control and remote actors",
        names: GrpcConfig::FIELD_NAMES,
        docs: GrpcConfig::FIELD_DOCS,
    },
    Section {
        path: "solve",
        title: "`[solve]`: when a run counts as solved",
        names: SolveConfig::FIELD_NAMES,
        docs: SolveConfig::FIELD_DOCS,
    },
];

/// The fields a run's command sets rather than its preset.
const FROM_THE_COMMAND: [(&str, &str); 4] = [
    ("task", "`--task`"),
    ("preset", "`--preset`"),
    ("seed", "`--seed` (0)"),
    ("agent.algo", "`--algo`"),
];

const PRESETS: [Preset; 3] = [Preset::Paper, Preset::Baselines, Preset::Fast];
const ALGOS: [Algo; 3] = [Algo::Ddpg, Algo::Td3, Algo::Sac];

/// One documented field: its dotted key, what it means, what it may be.
pub struct Field {
    pub key: String,
    pub meaning: String,
    pub valid: Option<String>,
}

/// Every leaf field of the configuration, in the order of its structs.
pub fn fields() -> Vec<Field> {
    let mut out = Vec::new();
    for section in &SECTIONS {
        for (name, doc) in section.names.iter().zip(section.docs) {
            let key = join(section.path, name);
            if SECTIONS.iter().any(|s| s.path == key) {
                continue;
            }
            let text = doc.split_whitespace().collect::<Vec<_>>().join(" ");
            let (meaning, valid) = match text.split_once("Valid:") {
                Some((m, v)) => (m.trim().to_string(), Some(v.trim().to_string())),
                None => (text, None),
            };
            out.push(Field {
                key,
                meaning,
                valid,
            });
        }
    }
    out
}

fn join(path: &str, name: &str) -> String {
    if path.is_empty() {
        name.to_string()
    } else {
        format!("{path}.{name}")
    }
}

/// The value at a dotted key of a config's TOML tree, as TOML writes it (`unset` when absent).
fn value_at(tree: &toml::Value, key: &str) -> String {
    let mut node = tree;
    for part in key.split('.') {
        match node.get(part) {
            Some(v) => node = v,
            None => return "unset".into(),
        }
    }
    match node {
        // Small rates as 1e-4, the rest as written.
        toml::Value::Float(f) if *f != 0.0 && f.abs() < 1e-3 => format!("{f:e}"),
        toml::Value::Float(f) => f.to_string(),
        v => v.to_string(),
    }
}

/// A preset's default for `key` over every task and algorithm: the common value, then the ones
/// that differ, named by task, algorithm, or both.
fn default_in(preset: Preset, key: &str) -> String {
    let mut by_value: BTreeMap<String, Vec<(Task, Algo)>> = BTreeMap::new();
    for task in Task::ALL {
        for algo in ALGOS {
            let cfg = TrainConfig::preset(preset, task, algo);
            let tree = toml::Value::try_from(&cfg).expect("the config serialises");
            by_value
                .entry(value_at(&tree, key))
                .or_default()
                .push((task, algo));
        }
    }
    let mut groups: Vec<(String, Vec<(Task, Algo)>)> = by_value.into_iter().collect();
    groups.sort_by_key(|(_, combos)| std::cmp::Reverse(combos.len()));
    let mut text = format!("`{}`", groups[0].0);
    for (value, combos) in &groups[1..] {
        let _ = write!(text, "; {}: `{value}`", who(combos));
    }
    text
}

/// Names a set of (task, algorithm) cells as briefly as it can.
fn who(combos: &[(Task, Algo)]) -> String {
    let tasks: Vec<Task> = Task::ALL
        .into_iter()
        .filter(|t| combos.iter().any(|c| c.0 == *t))
        .collect();
    let whole_tasks = tasks
        .iter()
        .all(|t| ALGOS.iter().all(|a| combos.contains(&(*t, *a))));
    if whole_tasks {
        return tasks
            .iter()
            .map(|t| t.to_string())
            .collect::<Vec<_>>()
            .join(", ");
    }
    let algos: Vec<Algo> = ALGOS
        .into_iter()
        .filter(|a| combos.iter().any(|c| c.1 == *a))
        .collect();
    if algos
        .iter()
        .all(|a| Task::ALL.iter().all(|t| combos.contains(&(*t, *a))))
    {
        return algos
            .iter()
            .map(|a| a.to_string())
            .collect::<Vec<_>>()
            .join(", ");
    }
    combos
        .iter()
        .map(|(t, a)| format!("{t} {a}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `docs/configuration.md`.
pub fn markdown() -> String {
    let mut out = String::from(
        "# Configuration reference\n\n\
         <!-- Generated by `fetchrl config --list > docs/configuration.md` from the fields' doc \
         comments and the presets; a test fails when this file differs. Edit the code. -->\n\n\
         Every run writes its resolved configuration to `RUN/config.toml`, and every process of \
         the run reads it from there. It is resolved in this order, each layer over the one \
         before: the preset (`--preset paper | baselines | fast`, default `fast`) for the task \
         and algorithm, this machine's learner threads, a TOML file with any subset of the \
         fields (`--config FILE`), `FETCHRL_SET` (whitespace-separated), and `--set KEY=VALUE` \
         (repeatable; the value is TOML, else taken as a string). `fetchrl config --task push \
         --algo td3 --set replay.replay_k=4` prints what a run would get. A value out of its range, \
         of the wrong type or under an unknown name is refused with the field's name.\n\n\
         The preset columns give each field's default; where it differs between tasks or \
         algorithms, the common value comes first and the others after it, named.\n",
    );
    let fields = fields();
    for section in &SECTIONS {
        let own: Vec<&Field> = fields
            .iter()
            .filter(|f| f.key.rsplit_once('.').map_or("", |(p, _)| p) == section.path)
            .collect();
        let _ = write!(
            out,
            "\n## {}\n\n| field | paper | baselines | fast | meaning | valid |\n|---|---|---|---|---|---|\n",
            section.title
        );
        for f in own {
            let defaults: Vec<String> = match FROM_THE_COMMAND.iter().find(|(k, _)| *k == f.key) {
                Some((_, how)) => vec![how.to_string(); 3],
                None => PRESETS.iter().map(|p| default_in(*p, &f.key)).collect(),
            };
            let _ = writeln!(
                out,
                "| `{}` | {} | {} | {} | {} | {} |",
                f.key,
                defaults[0],
                defaults[1],
                defaults[2],
                f.meaning.replace('|', "\\|"),
                f.valid.as_deref().unwrap_or("").replace('|', "\\|")
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A new field without a meaning and a range in its doc comment fails here.
    #[test]
    fn every_field_says_what_it_means_and_what_it_may_be() {
        let fields = fields();
        assert!(fields.len() > 40, "{} fields", fields.len());
        for f in &fields {
            assert!(!f.meaning.is_empty(), "{}: no meaning", f.key);
            assert!(
                f.valid.is_some(),
                "{}: no \"Valid:\" in its doc comment",
                f.key
            );
        }
    }

    #[test]
    fn defaults_name_the_cells_that_differ() {
        assert_eq!(default_in(Preset::Paper, "epochs"), "`400`");
        assert_eq!(
            default_in(Preset::Fast, "agent.hidden"),
            "`[256, 256, 256]`; push: `[128, 128, 128]`"
        );
        assert_eq!(
            default_in(Preset::Paper, "agent.hidden"),
            "`[256, 256, 256]`; sac: `[256, 256]`"
        );
        assert_eq!(
            default_in(Preset::Fast, "agent.actor_batch_fraction"),
            "`1`; push ddpg: `0.5`"
        );
        assert_eq!(default_in(Preset::Fast, "grpc.token_file"), "`unset`");
    }
}
