//! `eval.json` and `eval-target.json`: a cell's deterministic test episodes after training, as
//! `fetchrl eval` prints them (one JSON object) and a sweep keeps them.

use std::path::{Path, PathBuf};

use agents::Algo;
use fetch_env::Task;
use serde::{Deserialize, Serialize};

use crate::Error;

/// The test of the policy the run ended with (or of the solved one, for a run stopped once
/// solved).
pub const FILE: &str = "eval.json";
/// The same test of the target actor (DDPG, TD3).
pub const TARGET_FILE: &str = "eval-target.json";

pub fn path(run: &Path) -> PathBuf {
    run.join(FILE)
}

pub fn target_path(run: &Path) -> PathBuf {
    run.join(TARGET_FILE)
}

/// Which weights acted in the test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TestedPolicy {
    /// The checkpoint's target actor (DDPG, TD3: the Polyak average of its actor).
    Target,
    /// The policy that passed the run's solve check (`solved-policy.safetensors`).
    Solved,
}

/// Success over the test episodes whose goal is in the air, or on the table (Pick-and-Place).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GoalShare {
    pub episodes: usize,
    /// None where no episode had such a goal.
    pub success_rate: Option<f64>,
}

/// The check a solved policy passed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CheckPassed {
    pub episodes: usize,
    pub success_rate: f64,
}

/// What `fetchrl eval` reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub task: Task,
    pub algo: Algo,
    /// The epoch of the weights tested.
    pub epoch: usize,
    pub episodes: usize,
    pub success_rate: f64,
    pub mean_final_distance: f64,
    /// The actor the run ended with when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<TestedPolicy>,
    /// With the solved policy: the check it passed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solve_check: Option<CheckPassed>,
    /// Pick-and-Place: goals in the air (only a policy that lifts reaches those).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_in_the_air: Option<GoalShare>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_on_the_table: Option<GoalShare>,
}

impl EvalReport {
    /// The report as `fetchrl eval` prints it: one line.
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("an eval report serialises")
    }

    /// The report in what `fetchrl eval` printed: its last line (`source` names where the text
    /// came from, for the error).
    pub fn from_output(text: &str, source: &Path) -> Result<EvalReport, Error> {
        let line = text.lines().last().unwrap_or_default();
        serde_json::from_str(line)
            .map_err(|e| Error::bad(source, format!("no eval report ({e}) in {line:?}")))
    }
}

/// A test file (`eval.json` or `eval-target.json`).
pub fn read(path: &Path) -> Result<EvalReport, Error> {
    crate::read_json(path)
}

/// Writes a test file whole or not at all.
pub fn write(path: &Path, report: &EvalReport) -> Result<(), Error> {
    crate::write_json(path, report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_round_trips_and_reads_files_written_before_the_type() {
        let dir = crate::scratch("eval");
        let old = r#"{"algo":"ddpg","episodes":100,"epoch":300,"mean_final_distance":0.05,"success_rate":0.79,"task":"pick_and_place","goal_in_the_air":{"episodes":47,"success_rate":0.6},"goal_on_the_table":{"episodes":53,"success_rate":null}}"#;
        std::fs::write(path(&dir), old).unwrap();
        let r = read(&path(&dir)).unwrap();
        assert_eq!(
            (r.task, r.algo, r.epoch),
            (Task::PickAndPlace, Algo::Ddpg, 300)
        );
        assert_eq!(r.goal_on_the_table.map(|g| g.success_rate), Some(None));
        let mut t = r.clone();
        t.policy = Some(TestedPolicy::Target);
        write(&target_path(&dir), &t).unwrap();
        assert_eq!(read(&target_path(&dir)).unwrap(), t);
        let printed = format!("video: x.gif\n{}\n", t.to_line());
        assert_eq!(EvalReport::from_output(&printed, &dir).unwrap(), t);
        assert!(t.to_line().contains(r#""policy":"target""#));
        let err = EvalReport::from_output("eval: error\n", &dir).unwrap_err();
        assert!(err.to_string().contains("no eval report"), "{err}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
