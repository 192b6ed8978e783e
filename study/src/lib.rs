//! The study's tools, over run directories read through `run-dir`: a grid of cells trained one
//! after another and tested ([`sweep`]), the report beside the study's own numbers ([`report`]),
//! learning curves ([`plot`]), where a run's time went ([`profile`]) and time to solve from
//! scratch ([`solve`]). They start training as `fetchrl train` child processes (the binary's
//! path is theirs to be given). Their errors end at the terminal, so they are `anyhow`'s.

pub mod plot;
pub mod profile;
pub mod report;
pub mod solve;
pub mod summary;
pub mod sweep;

/// Sorts `v` and returns its median (the mean of the middle two for an even count); none for
/// none.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// The mean epoch-to-epoch change of the per-epoch test success once the run was solved (or,
/// unsolved, once its 5-epoch mean first reached 0.9): how much a solved policy swings, the
/// study's "stability" (it calls TD3 "most stable"). None before then, or with fewer than
/// [`SWING_EPOCHS`] epochs after (a run stopped once solved has no swing to tell). Ten test episodes an epoch swing by themselves: at a true 0.9 the mean change
/// from sampling alone is about 0.10.
pub const SWING_EPOCHS: usize = 10;

pub fn swing_once_solved(epochs: &[run_dir::EpochMetrics]) -> Option<f64> {
    let from = run_dir::metrics::solved_at(epochs)
        .map(|m| m.epoch)
        .or_else(|| {
            epochs.windows(5).find_map(|w| {
                let mean = w.iter().map(|m| m.success_rate).sum::<f64>() / 5.0;
                (mean >= 0.9).then(|| w[4].epoch)
            })
        })?;
    let after: Vec<f64> = epochs
        .iter()
        .filter(|m| m.epoch >= from)
        .map(|m| m.success_rate)
        .collect();
    (after.len() >= SWING_EPOCHS).then(|| {
        after.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (after.len() - 1) as f64
    })
}
