//! Goal rewards, shared by the environments and by HER relabelling (which needs them in batches).

use serde::{Deserialize, Serialize};

/// Sparse (−1/0, the study's) or dense (−distance) reward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardType {
    #[default]
    Sparse,
    Dense,
}

/// Euclidean distance between two 3-D goals, summed in the same order as numpy's `norm(axis=-1)`.
#[inline]
pub fn goal_distance<T: Copy + Into<f64>>(a: &[T], b: &[T]) -> f64 {
    let d0 = a[0].into() - b[0].into();
    let d1 = a[1].into() - b[1].into();
    let d2 = a[2].into() - b[2].into();
    (d0 * d0 + d1 * d1 + d2 * d2).sqrt()
}

/// The reward rule of one task: threshold and type.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GoalReward {
    pub distance_threshold: f64,
    pub reward_type: RewardType,
}

impl GoalReward {
    /// Reward for one pair: sparse is `-(d > threshold)`, so at exactly d == threshold the reward is 0
    /// while `is_success` (d < threshold) is false, as in gymnasium-robotics.
    #[inline]
    pub fn reward<T: Copy + Into<f64>>(&self, achieved: &[T], desired: &[T]) -> f64 {
        let d = goal_distance(achieved, desired);
        match self.reward_type {
            RewardType::Sparse => -f64::from(u8::from(d > self.distance_threshold)),
            RewardType::Dense => -d,
        }
    }

    /// `d < threshold`.
    #[inline]
    pub fn is_success<T: Copy + Into<f64>>(&self, achieved: &[T], desired: &[T]) -> bool {
        goal_distance(achieved, desired) < self.distance_threshold
    }

    /// Batched rewards for flat `[g0x, g0y, g0z, g1x, ...]` goal arrays (HER relabelling).
    ///
    /// # Panics
    /// When the lengths disagree or are not multiples of 3: a caller bug, not an input error.
    pub fn compute_reward<T: Copy + Into<f64>, R: From<f32>>(
        &self,
        achieved: &[T],
        desired: &[T],
        out: &mut [R],
    ) {
        assert_eq!(
            achieved.len(),
            desired.len(),
            "achieved and desired goals differ in length"
        );
        assert_eq!(
            achieved.len(),
            3 * out.len(),
            "out must hold one reward per goal"
        );
        for ((a, d), r) in achieved
            .chunks_exact(3)
            .zip(desired.chunks_exact(3))
            .zip(out.iter_mut())
        {
            *r = R::from(self.reward(a, d) as f32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPARSE: GoalReward = GoalReward {
        distance_threshold: 0.05,
        reward_type: RewardType::Sparse,
    };

    #[test]
    fn boundary_at_threshold_gives_reward_zero_and_no_success() {
        // 0.05 is not exact in binary; build a pair whose distance is exactly the f64 0.05.
        let a = [0.0f64, 0.0, 0.0];
        let b = [0.05f64, 0.0, 0.0];
        assert_eq!(goal_distance(&a, &b), 0.05);
        assert_eq!(SPARSE.reward(&a, &b), 0.0);
        assert!(!SPARSE.is_success(&a, &b));
        let just_out = [0.05f64 + 1e-12, 0.0, 0.0];
        assert_eq!(SPARSE.reward(&a, &just_out), -1.0);
        let just_in = [0.05f64 - 1e-12, 0.0, 0.0];
        assert_eq!(SPARSE.reward(&a, &just_in), 0.0);
        assert!(SPARSE.is_success(&a, &just_in));
    }

    #[test]
    fn dense_is_negative_distance() {
        let r = GoalReward {
            reward_type: RewardType::Dense,
            ..SPARSE
        };
        assert!((r.reward(&[0.0f64, 0.0, 0.0], &[3.0f64, 4.0, 0.0]) + 5.0).abs() < 1e-15);
    }

    #[test]
    fn batched_matches_pairwise() {
        let achieved: Vec<f32> = (0..30).map(|i| (i as f32 * 0.7).sin() * 0.06).collect();
        let desired: Vec<f32> = (0..30).map(|i| (i as f32 * 1.3).cos() * 0.04).collect();
        let mut out = vec![0.0f32; 10];
        SPARSE.compute_reward(&achieved, &desired, &mut out);
        let mut negatives = 0;
        for i in 0..10 {
            let (a, d) = (&achieved[3 * i..3 * i + 3], &desired[3 * i..3 * i + 3]);
            let dist = ((a[0] as f64 - d[0] as f64).powi(2)
                + (a[1] as f64 - d[1] as f64).powi(2)
                + (a[2] as f64 - d[2] as f64).powi(2))
            .sqrt();
            let want = if dist > 0.05 { -1.0 } else { 0.0 };
            assert_eq!(out[i], want, "pair {i}: distance {dist}");
            negatives += (want < 0.0) as usize;
        }
        assert!(
            negatives > 0 && negatives < 10,
            "the batch must exercise both outcomes"
        );
    }
}
