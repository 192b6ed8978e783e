//! The seed study's own numbers (`shared/seed-study.tex`), to print beside ours: its Table 1
//! (400 epochs' training time), the success it reports in the text of its Figures 2–5, and the
//! targets we hold ourselves to (issue 48: the study's findings or better, as the median over
//! seeds of success over 100 test episodes at the end of the run).

use agents::Algo;
use fetch_env::Task;

/// The study's epochs a run (its Table 1 is the time of 400).
pub const EPOCHS: usize = 400;

pub struct Study {
    /// What the study says of the final success rate (read off its curves, in its words).
    pub success: &'static str,
    /// When it says the success reached ~100 %, where it says so.
    pub first: &'static str,
    /// Our target: the median over seeds of success over 100 test episodes at the end.
    pub target: Option<f64>,
    /// Table 1: seconds for [`EPOCHS`] epochs.
    pub total_s: f64,
}

const fn hms(h: u32, m: u32, s: u32) -> f64 {
    (h * 3600 + m * 60 + s) as f64
}

pub fn of(task: Task, algo: Algo) -> Study {
    use Algo::*;
    use Task::*;
    let (success, first, target, total_s) = match (task, algo) {
        (Reach, Ddpg) => ("≈ 1.0 from the first epoch", "1", Some(1.0), hms(2, 56, 23)),
        (Reach, Td3) => ("≈ 1.0 from the first epoch", "1", Some(1.0), hms(3, 18, 32)),
        (Reach, Sac) => ("≈ 0.8, fluctuating", "—", Some(1.0), hms(3, 46, 20)),
        (Push, Ddpg) => ("≈ 1.0", "≈ 50", Some(0.95), hms(3, 10, 46)),
        (Push, Td3) => ("≈ 1.0, most stable", "≈ 80", Some(0.95), hms(3, 31, 14)),
        (Push, Sac) => ("> 0.8, highly fluctuating", "—", Some(0.95), hms(4, 1, 2)),
        (Slide, Ddpg) => ("> 0.5", "—", Some(0.6), hms(3, 13, 41)),
        (Slide, Td3) => (
            "> 0.5, higher than DDPG at the end",
            "—",
            Some(0.6),
            hms(3, 37, 38),
        ),
        (Slide, Sac) => ("fails (≈ 0)", "—", Some(0.5), hms(4, 5, 38)),
        (PickAndPlace, Ddpg) => ("≈ 1.0 after 250 epochs", "≈ 250", Some(0.9), hms(3, 11, 55)),
        (PickAndPlace, Td3) => ("≈ 0.9, unstable", "—", Some(0.9), hms(3, 25, 56)),
        (PickAndPlace, Sac) => ("≈ 0.4, rising", "—", Some(0.9), hms(3, 55, 47)),
    };
    Study {
        success,
        first,
        target,
        total_s,
    }
}

/// "3h 13m 41s", as the study's Table 1 writes it.
pub fn hms_text(total_s: f64) -> String {
    let s = total_s.round() as u64;
    format!("{}h {}m {}s", s / 3600, s % 3600 / 60, s % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_1_round_trips_as_the_study_prints_it() {
        assert_eq!(hms_text(of(Task::Slide, Algo::Ddpg).total_s), "3h 13m 41s");
        assert_eq!(hms_text(of(Task::Reach, Algo::Sac).total_s), "3h 46m 20s");
        // Its Figure 6 text: DDPG ~29 s per epoch on Slide, ~26 s on Reach.
        assert!((of(Task::Slide, Algo::Ddpg).total_s / 400.0 - 29.0).abs() < 0.5);
        assert!((of(Task::Reach, Algo::Ddpg).total_s / 400.0 - 26.5).abs() < 0.5);
    }
}
