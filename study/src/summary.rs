//! The tables of README.md, results/README.md and results/study/README.md, generated from the
//! committed runs (`fetchrl report --summary results --write FILE…`): each file holds blocks
//! between `<!-- generated: NAME -->` and `<!-- end: NAME -->`, which this replaces; `--check`
//! (and the docs test) fails when a committed block differs from what the runs give.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use agents::Algo;
use anyhow::{bail, Context, Result};
use fetch_env::Task;
use run_dir::eval::EvalReport;
use run_dir::starts::Start;
use run_dir::EpochMetrics;
use serde::Deserialize;
use train_config::{Preset, TrainConfig};

use crate::report::study;
use crate::report::{ALGOS, TASKS};

/// One cell of a study grid, as committed.
struct Cell {
    name: String,
    cfg: TrainConfig,
    epochs: Vec<EpochMetrics>,
    tested: Option<EvalReport>,
    target: Option<EvalReport>,
    starts: Vec<Start>,
    /// The sweep's wall time for the cell (training and tests), from sweep.json.
    wall_s: Option<f64>,
}

impl Cell {
    fn solved_at(&self) -> Option<usize> {
        run_dir::metrics::solved_at(&self.epochs).map(|m| m.epoch)
    }
    fn last_epoch(&self) -> usize {
        self.epochs.last().map_or(0, |m| m.epoch)
    }
    fn commit(&self) -> Option<&str> {
        run_dir::starts::one_commit(&self.starts)
    }
    fn host(&self) -> String {
        self.starts.first().map_or("?".into(), |s| {
            s.host_class.clone().unwrap_or_else(|| s.cpu.clone())
        })
    }
}

fn optional(path: &Path) -> Result<Option<EvalReport>> {
    match run_dir::eval::read(path) {
        Ok(r) => Ok(Some(r)),
        Err(e) if e.is_not_found() => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// A grid's cells (`GRID/<cell>/`), in task, algorithm, seed order.
fn grid(dir: &Path) -> Result<Vec<Cell>> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let walls: BTreeMap<String, f64> = match run_dir::sweep::read(dir)? {
        Some(m) => m.cells.into_iter().map(|c| (c.name, c.wall_s)).collect(),
        None => BTreeMap::new(),
    };
    let mut cells = Vec::new();
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| run_dir::config::path(p).is_file())
        .collect();
    dirs.sort();
    for d in dirs {
        let name = d
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        cells.push(Cell {
            cfg: run_dir::config::read(&d)?,
            epochs: run_dir::metrics::read(&d)?,
            tested: optional(&run_dir::eval::path(&d))?,
            target: optional(&run_dir::eval::target_path(&d))?,
            starts: run_dir::starts::read(&d)?,
            wall_s: walls.get(&name).copied().filter(|w| *w > 0.0),
            name,
        });
    }
    cells.sort_by_key(|c| {
        (
            TASKS.iter().position(|t| *t == c.cfg.task),
            ALGOS.iter().position(|a| *a == c.cfg.agent.algo),
            c.cfg.seed,
        )
    });
    Ok(cells)
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    crate::median(&mut v)
}

/// "0.91 (0.89, 0.90, 0.93)": the median and each value.
fn median_and_each(v: &[f64], digits: usize) -> String {
    match median(v.to_vec()) {
        None => "—".into(),
        Some(_) if v.len() == 1 => format!("{:.digits$}", v[0]),
        Some(m) => {
            let each: Vec<String> = v.iter().map(|x| format!("{x:.digits$}")).collect();
            format!("{m:.digits$} ({})", each.join(", "))
        }
    }
}

/// The commits of a grid's cells: one, or each that appears.
fn commits(cells: &[Cell]) -> String {
    let mut all: Vec<String> = cells
        .iter()
        .map(|c| c.commit().map_or("mixed".into(), short))
        .collect();
    all.sort();
    all.dedup();
    all.join(", ")
}

fn short(commit: &str) -> String {
    let (hash, dirty) = commit
        .strip_suffix("-dirty")
        .map_or((commit, ""), |h| (h, "-dirty"));
    format!("{}{dirty}", &hash[..hash.len().min(7)])
}

/// The learning table: each task and algorithm of a grid, over its seeds.
fn learning(cells: &[Cell], link: &str) -> String {
    let mut out = String::from(
        "| task | algorithm | seeds solved | epochs to solve, median (each) | test success, \
         100 episodes | target actor | the study (its 400 epochs) |\n|---|---|---|---|---|---|---|\n",
    );
    for task in TASKS {
        for algo in ALGOS {
            let group: Vec<&Cell> = cells
                .iter()
                .filter(|c| c.cfg.task == task && c.cfg.agent.algo == algo)
                .collect();
            let s = study::of(task, algo);
            if group.is_empty() {
                let _ = writeln!(out, "| {task} | {algo} | pending | | | | {} |", s.success);
                continue;
            }
            let solved: Vec<f64> = group
                .iter()
                .filter_map(|c| c.solved_at().map(|e| e as f64))
                .collect();
            let tested: Vec<f64> = group
                .iter()
                .filter_map(|c| c.tested.as_ref().map(|t| t.success_rate))
                .collect();
            let target: Vec<f64> = group
                .iter()
                .filter_map(|c| c.target.as_ref().map(|t| t.success_rate))
                .collect();
            let unsolved_at: Vec<String> = group
                .iter()
                .filter(|c| c.solved_at().is_none())
                .map(|c| c.last_epoch().to_string())
                .collect();
            let epochs = match (solved.is_empty(), unsolved_at.is_empty()) {
                (true, _) => format!("not solved in {}", unsolved_at.join(", ")),
                (false, true) => median_and_each(&solved, 0),
                (false, false) => format!(
                    "{}; not solved in {}",
                    median_and_each(&solved, 0),
                    unsolved_at.join(", ")
                ),
            };
            let _ = writeln!(
                out,
                "| {task} | {algo} | {} of {} | {epochs} | {} | {} | {} |",
                solved.len(),
                group.len(),
                median_and_each(&tested, 2),
                median_and_each(&target, 2),
                s.success
            );
        }
    }
    match cells.first() {
        None => out += "\nNo cell of this grid is committed yet.",
        Some(first) => {
            let _ = write!(
                out,
                "\nCells of commit {} on {} ({} cells; [runs]({link})).",
                commits(cells),
                first.host(),
                cells.len()
            );
        }
    }
    out
}

/// The study's settings beside the study's numbers, with the swing of a solved run.
fn paper(cells: &[Cell], link: &str) -> String {
    let mut out = String::from(
        "| task | algorithm | epochs | test success, 100 episodes | target actor | swing once solved | \
         the study |\n|---|---|---|---|---|---|---|\n",
    );
    for task in TASKS {
        for algo in ALGOS {
            let s = study::of(task, algo);
            let cell = cells
                .iter()
                .find(|c| c.cfg.task == task && c.cfg.agent.algo == algo);
            let Some(c) = cell else {
                let _ = writeln!(out, "| {task} | {algo} | pending | | | | {} |", s.success);
                continue;
            };
            let fmt = |r: &Option<EvalReport>| {
                r.as_ref()
                    .map_or("—".into(), |r| format!("{:.2}", r.success_rate))
            };
            let _ = writeln!(
                out,
                "| {task} | {algo} | {} of {} | {} | {} | {} | {} |",
                c.last_epoch(),
                c.cfg.epochs,
                fmt(&c.tested),
                fmt(&c.target),
                crate::swing_once_solved(&c.epochs).map_or("—".into(), |x| format!("{x:.3}")),
                s.success
            );
        }
    }
    match cells.first() {
        None => out += "\nNo cell of this grid is committed yet.",
        Some(first) => {
            let _ = write!(
                out,
                "\nCells of commit {} on {} (seed 0, as the study; [runs]({link})).",
                commits(cells),
                first.host()
            );
        }
    }
    out
}

/// Every cell: its commit, machine, command and wall time.
fn cell_list(fast: &[Cell], paper: &[Cell], base: &str) -> String {
    let mut out = String::from(
        "| grid | cell | commit | machine | epochs | solved at | wall, min | command |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for (grid, cells) in [("fast", fast), ("paper", paper)] {
        for c in cells {
            // The binary and the run directory as a reader would have them, not this machine's.
            let command = c.starts.first().map_or(String::new(), |s| {
                let mut argv = s.argv.clone();
                if let Some(first) = argv.first_mut() {
                    *first = "fetchrl".into();
                }
                for i in 1..argv.len() {
                    if argv[i - 1] == "--out" || argv[i - 1] == "--resume" {
                        argv[i] = format!("RUNS/{grid}/{}", c.name);
                    }
                }
                argv.join(" ")
            });
            let _ = writeln!(
                out,
                "| {grid} | [{}]({base}study/{grid}/{}/) | {} | {} | {} | {} | {} | `{}` |",
                c.name,
                c.name,
                c.commit().map_or("mixed".into(), short),
                c.host(),
                c.last_epoch(),
                c.solved_at().map_or("—".into(), |e| e.to_string()),
                c.wall_s.map_or("—".into(), |w| format!("{:.1}", w / 60.0)),
                command
            );
        }
    }
    out
}

/// `solve.json` of a `bench solve` directory: what the table needs of it.
#[derive(Deserialize)]
struct Solve {
    task: Task,
    algo: Algo,
    preset: Preset,
    overrides: Vec<String>,
    solved: usize,
    seeds: Vec<serde_json::Value>,
    median_wall_s: Option<f64>,
    worst_wall_s: Option<f64>,
    median_epochs: Option<f64>,
}

/// Time to solve: the newest `bench solve` of each task and algorithm with today's preset and
/// nothing changed (`results/solve/DATE-HOST-COMMIT-…`).
fn time_to_solve(results: &Path, link: &str) -> Result<String> {
    let mut newest: BTreeMap<(usize, usize), (String, Solve)> = BTreeMap::new();
    let dir = results.join("solve");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    for name in names {
        let path = dir.join(&name).join("solve.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        // The first bench (2026-12-16) wrote one seed's outcome in another layout: not a summary.
        let Ok(s) = serde_json::from_str::<Solve>(&text) else {
            continue;
        };
        if s.preset != Preset::Fast || !s.overrides.is_empty() || name.contains("beside-ci") {
            continue;
        }
        if !of_today(&dir.join(&name), s.task, s.algo)? {
            continue;
        }
        let key = (
            TASKS.iter().position(|t| *t == s.task).unwrap_or(9),
            ALGOS.iter().position(|a| *a == s.algo).unwrap_or(9),
        );
        newest.insert(key, (name, s));
    }
    let mut out = String::from(
        "| task | algorithm | seeds solved | time to solve, median | worst seed | epochs, median | \
         host | commit | run |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let min = |s: Option<f64>| s.map_or("—".into(), |s| format!("{:.1} min", s / 60.0));
    for (name, s) in newest.values() {
        // DATE-HOST-COMMIT-…: the date is three fields.
        let parts: Vec<&str> = name.splitn(6, '-').collect();
        let (host, commit) = (
            parts.get(3).copied().unwrap_or("?"),
            parts.get(4).copied().unwrap_or("?"),
        );
        let _ = writeln!(
            out,
            "| {} | {} | {} of {} | {} | {} | {} | {host} | {commit} | [{}]({link}solve/{name}/) |",
            s.task,
            s.algo,
            s.solved,
            s.seeds.len(),
            min(s.median_wall_s),
            min(s.worst_wall_s),
            s.median_epochs.map_or("—".into(), |e| format!("{e:.0}")),
            &name[..10]
        );
    }
    Ok(out.trim_end().to_string())
}

/// Every `bench solve` directory (`results/solve/DATE-HOST-COMMIT-…`), oldest first: what it
/// trained, its outcome, and whether its config is today's preset.
fn solve_runs(results: &Path, link: &str) -> Result<String> {
    let dir = results.join("solve");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut out = String::from(
        "| run | task | algorithm | preset | changed | seeds solved | median | worst seed | \
         epochs, median | today's defaults |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let min = |s: Option<f64>| s.map_or("—".into(), |s| format!("{:.1} min", s / 60.0));
    for name in names {
        let path = dir.join(&name).join("solve.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            let empty = " |".repeat(9);
            let _ = writeln!(
                out,
                "| [{name}]({link}solve/{name}/) |{empty} no solve.json: the seeds' runs only |"
            );
            continue;
        };
        let row = match serde_json::from_str::<Solve>(&text) {
            Ok(s) => format!(
                "{} | {} | {} | {} | {} of {} | {} | {} | {} | {}",
                s.task,
                s.algo,
                s.preset,
                if s.overrides.is_empty() {
                    "—".into()
                } else {
                    format!("`{}`", s.overrides.join(" "))
                },
                s.solved,
                s.seeds.len(),
                min(s.median_wall_s),
                min(s.worst_wall_s),
                s.median_epochs.map_or("—".into(), |e| format!("{e:.0}")),
                if s.preset == Preset::Fast
                    && s.overrides.is_empty()
                    && of_today(&dir.join(&name), s.task, s.algo)?
                {
                    "yes"
                } else {
                    "no"
                }
            ),
            // The first bench (2026-12-16) wrote one seed's outcome in another layout.
            Err(_) => format!("{} no (an earlier layout)", " |".repeat(9)),
        };
        let _ = writeln!(out, "| [{name}]({link}solve/{name}/) | {row} |");
    }
    Ok(out.trim_end().to_string())
}

/// Whether a bench's runs trained today's defaults: their config is the fast preset's for the
/// task and algorithm (but for how they were run: epochs, threads, seeds, addresses).
fn of_today(bench: &Path, task: Task, algo: Algo) -> Result<bool> {
    let Some(seed_dir) = std::fs::read_dir(bench)
        .with_context(|| format!("reading {}", bench.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| run_dir::config::path(p).is_file())
        .min()
    else {
        return Ok(false);
    };
    let ran = run_dir::config::read(&seed_dir)?;
    let today = TrainConfig::preset(Preset::Fast, task, algo);
    let mut ignore = crate::sweep::HOW_NOT_WHAT.to_vec();
    ignore.push("seed");
    Ok(today.differences(&ran, &ignore).is_empty())
}

/// What a generated block is named and holds, for a file at `base` (its path to `results/`).
fn block(results: &Path, name: &str, base: &str) -> Result<String> {
    let fast = grid(&results.join("study/fast"))?;
    let paper_cells = grid(&results.join("study/paper"))?;
    Ok(match name {
        "learning" => learning(&fast, &format!("{base}study/fast/")),
        "time-to-solve" => time_to_solve(results, base)?,
        "paper" => paper(&paper_cells, &format!("{base}study/paper/")),
        "cells" => cell_list(&fast, &paper_cells, base),
        "solve-runs" => solve_runs(results, base)?,
        _ => bail!(
            "no generated table is named {name:?} (learning, time-to-solve, paper, cells, solve-runs)"
        ),
    })
}

/// `file`'s path to `results/` (README.md: `results/`; results/README.md: ``).
fn base_of(file: &Path, results: &Path) -> String {
    let dir = match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (dir, results) = (abs(dir), abs(results));
    if let Ok(rest) = results.strip_prefix(&dir) {
        let s = rest.display().to_string();
        return if s.is_empty() {
            String::new()
        } else {
            format!("{s}/")
        };
    }
    let up = dir
        .strip_prefix(&results)
        .map_or(0, |r| r.components().count());
    "../".repeat(up)
}

/// `text` with every generated block made anew.
fn regenerate(text: &str, results: &Path, base: &str) -> Result<String> {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find("<!-- generated: ") {
        let (before, from) = rest.split_at(i);
        out += before;
        let end_name = from
            .find(" -->")
            .context("an unclosed <!-- generated: marker")?;
        let name = from["<!-- generated: ".len()..end_name].trim().to_string();
        let close = format!("<!-- end: {name} -->");
        let j = from
            .find(&close)
            .with_context(|| format!("no {close} after its <!-- generated: {name} -->"))?;
        let _ = write!(
            out,
            "<!-- generated: {name} -->\n{}\n{close}",
            block(results, &name, base)?
        );
        rest = &from[j + close.len()..];
    }
    out += rest;
    Ok(out)
}

/// Writes the blocks of `files` anew (`write`), or returns the files whose blocks differ.
pub fn update(results: &Path, files: &[PathBuf], write: bool) -> Result<Vec<PathBuf>> {
    let mut stale = Vec::new();
    for f in files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        let new = regenerate(&text, results, &base_of(f, results))?;
        if new != text {
            if write {
                std::fs::write(f, &new).with_context(|| format!("writing {}", f.display()))?;
            }
            stale.push(f.clone());
        }
    }
    Ok(stale)
}

/// Every block, as printed by `fetchrl report --summary` (links relative to the results).
pub fn print_all(results: &Path) -> Result<String> {
    let mut out = String::new();
    for name in ["learning", "time-to-solve", "paper", "cells", "solve-runs"] {
        let _ = writeln!(
            out,
            "<!-- generated: {name} -->\n{}\n<!-- end: {name} -->\n",
            block(results, name, "")?
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(epoch: usize, success: f64, solved: bool) -> EpochMetrics {
        serde_json::from_value(serde_json::json!({
            "epoch": epoch, "success_rate": success, "mean_final_distance": 0.0, "env_steps": 0,
            "episodes": 0, "updates": 0, "wall_s": 0.0, "critic_loss": 0.0, "actor_loss": 0.0,
            "q_mean": 0.0, "alpha": null,
            "solve": if solved { serde_json::json!({"episodes": 100, "success_rate": 0.9, "solved": true, "wall_s": 1.0}) } else { serde_json::Value::Null },
        }))
        .unwrap()
    }

    #[test]
    fn the_swing_counts_from_the_solve() {
        // Solved at epoch 2, then 1.0 and 0.8 by turns: nine changes of 0.2 after a first of 0.1.
        let mut e = vec![m(1, 0.2, false), m(2, 0.9, true)];
        e.extend((3..=11).map(|i| m(i, if i % 2 == 1 { 1.0 } else { 0.8 }, false)));
        let swing = crate::swing_once_solved(&e).unwrap();
        assert!((swing - (0.1 + 8.0 * 0.2) / 9.0).abs() < 1e-12, "{swing}");
        // Stopped soon after it was solved: no swing to tell.
        assert_eq!(crate::swing_once_solved(&e[..9]), None);
        assert_eq!(crate::swing_once_solved(&e[..1]), None);
    }

    #[test]
    fn a_block_is_replaced_between_its_markers_and_an_unknown_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("fetchrl-summary-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("solve")).unwrap();
        let text = "a\n<!-- generated: paper -->\nold\n<!-- end: paper -->\nb\n";
        let new = regenerate(text, &dir, "results/").unwrap();
        assert!(
            new.starts_with("a\n<!-- generated: paper -->\n| task |"),
            "{new}"
        );
        assert!(new.ends_with("<!-- end: paper -->\nb\n"), "{new}");
        assert!(new.contains("| push | td3 | pending |"), "{new}");
        assert_eq!(regenerate(&new, &dir, "results/").unwrap(), new);
        let err = regenerate("<!-- generated: nope -->\n<!-- end: nope -->", &dir, "").unwrap_err();
        assert!(err.to_string().contains("nope"), "{err}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn links_are_relative_to_the_file_that_holds_them() {
        let dir = std::env::temp_dir().join(format!("fetchrl-base-{}", std::process::id()));
        let results = dir.join("results");
        std::fs::create_dir_all(results.join("study")).unwrap();
        assert_eq!(base_of(&dir.join("README.md"), &results), "results/");
        assert_eq!(base_of(&results.join("README.md"), &results), "");
        assert_eq!(base_of(&results.join("study/README.md"), &results), "../");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
