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
