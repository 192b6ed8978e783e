//! The user-facing text is checked against the code: every relative link in README.md, docs/
//! and the results' index resolves (anchors included), every `fetchrl …` command line in them
//! parses with this binary's own parser, the configuration reference is what `fetchrl config
//! --list` prints, the generated tables are what the committed runs give, and the study's
//! reproduction commands resolve to exactly the configs of its committed cells.

use std::path::{Path, PathBuf};

use clap::Parser;

use crate::{Cli, Command};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The files a user reads: README.md, docs/*.md and the results' READMEs that index them.
fn user_docs() -> Vec<PathBuf> {
    let root = root();
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    for f in [
        "results/README.md",
        "results/study/README.md",
        "results/solve/README.md",
    ] {
        files.push(root.join(f));
    }
    files
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// The targets of a file's Markdown links `[text](target)` and images, outside code.
fn links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_fence = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            in_fence = !in_fence;
            continue;
        }
        if in_fence {
            continue;
        }
        // Inline code is not a link: drop the spans between backticks.
        let prose: String = line.split('`').step_by(2).collect::<Vec<_>>().join(" ");
        let mut rest = prose.as_str();
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            let Some(j) = after.find(')') else { break };
            out.push(after[..j].trim().to_string());
            rest = &after[j..];
        }
    }
    out
}

/// GitHub's anchor of a heading: lower case, spaces to hyphens, other punctuation dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            '-' | '_' => Some(c),
            c if c.is_alphanumeric() => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(text: &str) -> Vec<String> {
    let mut in_fence = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            in_fence = !in_fence;
        } else if !in_fence && line.starts_with('#') {
            out.push(anchor(line.trim_start_matches('#')));
        }
    }
    out
}

/// What is wrong with one link of `file`, if anything.
fn broken(file: &Path, target: &str) -> Option<String> {
    if target.contains("://") || target.starts_with("mailto:") {
        return None;
    }
    let (path, fragment) = target.split_once('#').unwrap_or((target, ""));
    let resolved = if path.is_empty() {
        file.to_path_buf()
    } else {
        file.parent().unwrap_or(Path::new(".")).join(path)
    };
    if !resolved.exists() {
        return Some(format!("{target}: {} does not exist", resolved.display()));
    }
    if !fragment.is_empty() && resolved.extension().is_some_and(|e| e == "md") {
        let heads = anchors(&read(&resolved));
        if !heads.iter().any(|h| h == fragment) {
            return Some(format!(
                "{target}: no heading #{fragment} in {}",
                resolved.display()
            ));
        }
    }
    None
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let mut bad = Vec::new();
    let mut seen = 0;
    for file in user_docs() {
        for target in links(&read(&file)) {
            seen += 1;
            if let Some(why) = broken(&file, &target) {
                bad.push(format!("{}: {why}", file.display()));
            }
        }
    }
    assert!(
        seen > 100,
        "only {seen} links found: is the extraction broken?"
    );
    assert!(bad.is_empty(), "broken links:\n{}", bad.join("\n"));
}

#[test]
fn the_link_checker_finds_a_broken_link_and_a_missing_anchor() {
    let readme = root().join("README.md");
    assert!(broken(&readme, "docs/guide.md#solved").is_none());
    assert!(broken(&readme, "docs/nope.md").is_some());
    assert!(broken(&readme, "docs/guide.md#no-such-heading").is_some());
    assert_eq!(
        anchor(" Dependencies, and why each"),
        "dependencies-and-why-each"
    );
    assert_eq!(links("a [b](c.md) `[d](e)` [f](g#h)"), ["c.md", "g#h"]);
}

/// Words of a shell line, quotes honoured (no expansion: `$VAR` stays a word).
fn words(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut word = String::new();
    let mut quote: Option<char> = None;
    let mut started = false;
    for c in line.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => word.push(c),
            (None, '\'' | '"') => {
                quote = Some(c);
                started = true;
            }
            (None, c) if c.is_whitespace() => {
                if started || !word.is_empty() {
                    out.push(std::mem::take(&mut word));
                }
                started = false;
            }
            (None, c) => word.push(c),
        }
    }
    if started || !word.is_empty() {
        out.push(word);
    }
    out
}

/// Every `fetchrl …` command of a file: the lines of its shell code blocks (continuations
/// joined, comments cut, split at `&&`, `|`, `;`, `>`) and its inline code spans (a span may
/// wrap), where the first word but for `VAR=value` ones is `fetchrl` or a path ending in it.
fn commands(text: &str) -> Vec<Vec<String>> {
    let mut lines = Vec::new();
    let mut fence: Option<bool> = None; // Some(is a shell block) inside a fence
    let mut pending = String::new();
    let mut paragraph = String::new();
    let spans = |paragraph: &mut String, lines: &mut Vec<String>| {
        lines.extend(paragraph.split('`').skip(1).step_by(2).map(str::to_string));
        paragraph.clear();
    };
    for line in text.lines() {
        let trimmed = line.trim_start();
        if let Some(info) = trimmed.strip_prefix("```") {
            fence = match fence {
                Some(_) => None,
                None => {
                    spans(&mut paragraph, &mut lines);
                    Some(matches!(info.trim(), "sh" | "bash" | "shell"))
                }
            };
            continue;
        }
        match fence {
            Some(true) => {
                let line = line.trim_end();
                if let Some(head) = line.strip_suffix('\\') {
                    pending += head;
                    continue;
                }
                lines.push(std::mem::take(&mut pending) + line);
            }
            Some(false) => {}
            None if trimmed.is_empty() => spans(&mut paragraph, &mut lines),
            None => {
                paragraph.push(' ');
                paragraph.push_str(trimmed);
            }
        }
    }
    spans(&mut paragraph, &mut lines);
    let mut out = Vec::new();
    for line in lines {
        let line = line.split(" # ").next().unwrap_or("");
        for part in line.split("&&").flat_map(|p| p.split(['|', ';', '>'])) {
            let w = words(part);
            let Some(i) = w.iter().position(|x| !x.contains('=')) else {
                continue;
            };
            if (w[i] == "fetchrl" || w[i].ends_with("/fetchrl")) && w.len() > i + 1 {
                out.push(w[i..].to_vec());
            }
        }
    }
    out
}

/// Whether clap's refusal is only that a mention leaves out required values (`fetchrl bench
/// solve` in a sentence): every flag it gives exists.
fn only_incomplete(e: &clap::Error) -> bool {
    use clap::error::ErrorKind;
    matches!(
        e.kind(),
        ErrorKind::MissingRequiredArgument | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    )
}

/// The files whose command lines are checked: the guide a user follows (results/solve/README.md
/// is a record of what was run then, with that day's flags).
fn command_docs() -> Vec<PathBuf> {
    user_docs()
        .into_iter()
        .filter(|f| !f.ends_with("results/solve/README.md"))
        .collect()
}

#[test]
fn every_fetchrl_command_in_the_docs_parses() {
    let mut bad = Vec::new();
    let mut seen = 0;
    for file in command_docs() {
        for argv in commands(&read(&file)) {
            seen += 1;
            if let Err(e) = Cli::try_parse_from(&argv).map(|_| ()).or_else(|e| {
                if only_incomplete(&e) {
                    Ok(())
                } else {
                    Err(e)
                }
            }) {
                let first = e.to_string().lines().next().unwrap_or("").to_string();
                bad.push(format!("{}: `{}`: {first}", file.display(), argv.join(" ")));
            }
        }
    }
    assert!(
        seen > 50,
        "only {seen} commands found: is the extraction broken?"
    );
    assert!(
        bad.is_empty(),
        "commands the CLI refuses:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_command_extraction_sees_flags_that_do_not_exist() {
    let text = "```sh\nFETCHRL_TOKEN=x fetchrl status --watch \\\n  --json  # follow\ncp target/release/fetchrl bin\n```\n\
                ```text\nfetchrl 47000b9 → runs/x\n```\n\
                and `fetchrl train\n--no-such-flag`, `fetchrl bench solve`";
    let cmds = commands(text);
    assert_eq!(cmds.len(), 3, "{cmds:?}");
    assert_eq!(cmds[0], ["fetchrl", "status", "--watch", "--json"]);
    assert!(Cli::try_parse_from(&cmds[0]).is_ok());
    let wrong = Cli::try_parse_from(&cmds[1]).map(|_| ()).unwrap_err();
    assert!(!only_incomplete(&wrong));
    let mention = Cli::try_parse_from(&cmds[2]).map(|_| ()).unwrap_err();
    assert!(only_incomplete(&mention));
}

#[test]
fn the_configuration_reference_is_what_config_list_prints() {
    let committed = read(&root().join("docs/configuration.md"));
    assert!(
        committed == train_config::reference::markdown(),
        "docs/configuration.md differs from `fetchrl config --list`: run \
         `target/release/fetchrl config --list > docs/configuration.md`"
    );
}

#[test]
fn the_generated_tables_are_what_the_committed_runs_give() {
    let root = root();
    let files: Vec<PathBuf> = [
        "README.md",
        "results/README.md",
        "results/study/README.md",
        "results/solve/README.md",
    ]
    .iter()
    .map(|f| root.join(f))
    .collect();
    let stale = study::summary::update(&root.join("results"), &files, false).expect("summary");
    assert!(
        stale.is_empty(),
        "generated tables differ from the runs in {stale:?}: run `fetchrl report --summary \
         results --write README.md results/README.md results/study/README.md results/solve/README.md`"
    );
}

#[test]
fn the_study_s_reproduction_commands_give_its_committed_cells_configs() {
    let root = root();
    let mut checked = 0;
    for file in ["results/study/README.md", "docs/study.md"] {
        for argv in commands(&read(&root.join(file))) {
            let Ok(Cli {
                command: Command::Sweep(mut args),
            }) = Cli::try_parse_from(&argv)
            else {
                continue;
            };
            if !args.out.starts_with("results/study") {
                continue;
            }
            args.out = root.join(&args.out);
            args.check = true;
            study::sweep::run(args, Path::new("fetchrl"))
                .unwrap_or_else(|e| panic!("{file}: `{}`: {e:#}", argv.join(" ")));
            checked += 1;
        }
    }
    assert!(checked >= 2, "only {checked} reproduction commands found");
}
