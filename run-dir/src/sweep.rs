//! `sweep.json` in a grid's directory: the sweep's command and every cell's state, rewritten at
//! each change. Cells of earlier sweeps into the same directory that a grid does not hold are
//! kept as they were, and those sweeps' commands are in `more_commands`: a sweep of some cells
//! never drops another grid's record.

use std::path::{Path, PathBuf};

use agents::Algo;
use fetch_env::Task;
use serde::{Deserialize, Serialize};
use train_config::Preset;

use crate::Error;

pub const FILE: &str = "sweep.json";

pub fn path(grid: &Path) -> PathBuf {
    grid.join(FILE)
}

/// A cell's directory name in its grid.
pub fn cell_name(task: Task, algo: Algo, seed: u64) -> String {
    format!("{task}-{algo}-s{seed}")
}

/// Where a cell stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum CellState {
    Pending,
    /// Has a checkpoint: training resumes from it.
    Interrupted {
        epochs_done: usize,
    },
    Running {
        epochs_done: usize,
    },
    /// Trained to its last epoch; the test episodes remain.
    Trained,
    /// Tested (`eval.json`); the target actor's test episodes remain (DDPG, TD3).
    Tested,
    Done {
        success_rate: f64,
        episodes: usize,
        /// The target actor's success over as many episodes (DDPG, TD3; none for SAC, or for a
        /// cell whose checkpoint is gone).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target_success_rate: Option<f64>,
    },
    Failed {
        error: String,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub name: String,
    pub task: Task,
    pub algo: Algo,
    pub seed: u64,
    #[serde(flatten)]
    pub state: CellState,
    /// Wall time the sweep spent on the cell (training and test episodes).
    pub wall_s: f64,
}

/// The manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub command: Vec<String>,
    pub preset: Preset,
    pub epochs: Option<usize>,
    pub overrides: Vec<String>,
    pub cells: Vec<Cell>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub more_commands: Vec<Vec<String>>,
}

impl Manifest {
    /// This grid's manifest over an earlier one in the same directory: the earlier cells this
    /// grid does not hold follow this grid's, and the earlier commands (less this one) are kept.
    pub fn over(mut self, earlier: Option<Manifest>) -> Manifest {
        let Some(old) = earlier else {
            return self;
        };
        let ours = |c: &Cell| self.cells.iter().any(|g| g.name == c.name);
        let kept: Vec<Cell> = old.cells.into_iter().filter(|c| !ours(c)).collect();
        for c in std::iter::once(old.command).chain(old.more_commands) {
            if !c.is_empty() && c != self.command && !self.more_commands.contains(&c) {
                self.more_commands.push(c);
            }
        }
        self.cells.extend(kept);
        self
    }
}

/// The grid's manifest, none when it has none yet. One that does not parse is kept beside as
/// `sweep.json.unreadable` rather than overwritten, and said.
pub fn read(grid: &Path) -> Result<Option<Manifest>, Error> {
    let p = path(grid);
    match crate::read_json::<Manifest>(&p) {
        Ok(m) => Ok(Some(m)),
        Err(e) if e.is_not_found() => Ok(None),
        Err(Error::Bad { message, .. }) => {
            let keep = p.with_extension("json.unreadable");
            eprintln!(
                "sweep: {} does not parse ({message}); kept as {}, written anew",
                p.display(),
                keep.display()
            );
            std::fs::rename(&p, &keep).map_err(Error::io(&p))?;
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

/// Writes the manifest whole or not at all.
pub fn write(grid: &Path, m: &Manifest) -> Result<(), Error> {
    crate::write_json(&path(grid), m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(name: &str, state: CellState) -> Cell {
        Cell {
            name: name.into(),
            task: Task::Reach,
            algo: Algo::Sac,
            seed: 0,
            state,
            wall_s: 1.0,
        }
    }

    fn manifest(command: &str, cells: Vec<Cell>) -> Manifest {
        Manifest {
            command: vec!["fetchrl".into(), command.into()],
            preset: Preset::Fast,
            epochs: Some(5),
            overrides: vec![],
            cells,
            more_commands: vec![],
        }
    }

    #[test]
    fn a_grid_keeps_an_earlier_grids_other_cells_and_commands() {
        let grid = crate::scratch("sweep");
        assert_eq!(read(&grid).unwrap(), None);
        let first = manifest(
            "a",
            vec![cell("x", CellState::Pending), cell("y", CellState::Trained)],
        );
        write(&grid, &first).unwrap();
        let earlier = read(&grid).unwrap();
        assert_eq!(earlier.as_ref(), Some(&first));
        let second = manifest("b", vec![cell("y", CellState::Tested)]).over(earlier);
        let names: Vec<&str> = second.cells.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["y", "x"]);
        assert_eq!(second.cells[0].state, CellState::Tested);
        assert_eq!(second.more_commands, std::slice::from_ref(&first.command));
        std::fs::write(path(&grid), "{ not json").unwrap();
        assert_eq!(read(&grid).unwrap(), None);
        assert!(grid.join("sweep.json.unreadable").is_file());
        std::fs::remove_dir_all(grid).unwrap();
    }

    /// The manifests committed under results/ were written before these types: they still read.
    #[test]
    fn committed_manifests_read() {
        let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
        let mut found = 0;
        let mut dirs = vec![results];
        while let Some(d) = dirs.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                let p = e.path();
                if p.is_dir() {
                    dirs.push(p);
                } else if p.file_name().is_some_and(|n| n == FILE) {
                    let m: Manifest = crate::read_json(&p).unwrap();
                    assert!(!m.cells.is_empty(), "{}", p.display());
                    found += 1;
                }
            }
        }
        assert!(found > 0, "no sweep.json under results/");
    }
}
