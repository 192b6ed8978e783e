//! How stale the policy behind each stored episode was: the gradient updates between the weights
//! an actor acted with and the episode's storage in the replay. The synchronous loops users know
//! (Stable-Baselines3, baselines' HER) have none; here it is about one cycle where the actors are
//! the bound and grows with the episode queue where the learner is.

use std::collections::VecDeque;

/// Versions remembered: far more than can be in flight (queues of 8 episodes per actor).
const REMEMBERED: usize = 4096;

/// The updates at each version this learner sent, and this epoch's lags.
#[derive(Debug, Default)]
pub(crate) struct PolicyLag {
    /// (version, updates when it was sent), oldest first.
    sent: VecDeque<(u64, u64)>,
    epoch_sum: u64,
    epoch_count: u64,
}

impl PolicyLag {
    /// A version went out with `updates` done; a version sent again is not new.
    pub fn sent(&mut self, version: u64, updates: u64) {
        if self.sent.back().is_some_and(|&(v, _)| v >= version) {
            return;
        }
        if self.sent.len() == REMEMBERED {
            self.sent.pop_front();
        }
        self.sent.push_back((version, updates));
    }

    /// An episode acted with `acted_with` was stored with `updates` done. Episodes acted with a
    /// version this learner did not send (an earlier learner's, before a restart) or forgot are
    /// not counted: their lag is unknown.
    pub fn stored(&mut self, acted_with: u64, updates: u64) {
        if let Ok(i) = self.sent.binary_search_by_key(&acted_with, |&(v, _)| v) {
            self.epoch_sum += updates.saturating_sub(self.sent[i].1);
            self.epoch_count += 1;
        }
    }

    /// The mean lag, in updates, of the episodes stored since the last call; NaN if none was
    /// counted.
    pub fn take_epoch_mean(&mut self) -> f64 {
        let mean = if self.epoch_count == 0 {
            f64::NAN
        } else {
            self.epoch_sum as f64 / self.epoch_count as f64
        };
        self.epoch_sum = 0;
        self.epoch_count = 0;
        mean
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lag_counts_the_updates_since_the_version_acted_with() {
        let mut lag = PolicyLag::default();
        lag.sent(7, 0);
        lag.sent(8, 5);
        lag.sent(8, 9); // sent again: still the version of update 5
        lag.sent(9, 10);
        lag.stored(7, 10);
        lag.stored(8, 12);
        assert_eq!(lag.take_epoch_mean(), (10.0 + 7.0) / 2.0);
        assert!(lag.take_epoch_mean().is_nan(), "a new epoch starts empty");
    }

    #[test]
    fn versions_this_learner_never_sent_are_not_counted() {
        let mut lag = PolicyLag::default();
        lag.sent(1 << 20, 100); // a restarted learner leases a new block of versions
        lag.stored(3, 150); // acted with the previous learner's weights
        assert!(lag.take_epoch_mean().is_nan());
        for v in 0..(REMEMBERED as u64 + 1) {
            lag.sent((1 << 20) + 1 + v, 200 + v);
        }
        lag.stored(1 << 20, 10_000); // forgotten
        lag.stored(
            (1 << 20) + 1 + REMEMBERED as u64,
            200 + REMEMBERED as u64 + 3,
        );
        assert_eq!(lag.take_epoch_mean(), 3.0);
    }
}
