//! Energy-based prioritisation of episodes (EBP: Zhao & Tresp, "Energy-Based Hindsight
//! Experience Prioritization", CoRL 2018; their baselines fork's `store_episode` and
//! `make_sample_her_transitions_energy`). An episode in which the object never moved teaches
//! nothing about moving it: every goal relabelled from it is where the object already was. EBP
//! draws episodes in proportion to the energy the achieved goal (the object) gained over the
//! episode, so the few early episodes that pushed or lifted it are replayed far more often.

use serde::{Deserialize, Serialize};

/// How a batch's episodes are drawn from the replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prioritization {
    /// Every held episode alike (HER's uniform replay).
    #[default]
    None,
    /// In proportion to the trajectory energy of the achieved goal (EBP).
    Energy,
}

/// EBP's constants for the Fetch tasks: g, the object's mass taken as 1, and the seconds between
/// steps (20 substeps of MuJoCo's 2 ms).
const G: f64 = 9.81;
const MASS: f64 = 1.0;
pub const STEP_SECONDS: f64 = fetch_env::task::N_SUBSTEPS as f64 * 0.002;

/// EBP's sampling settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyPriority {
    /// Each step's energy gain is clipped to [0, clip] before the sum (0.5: EBP's value for
    /// Pick-and-Place).
    pub clip: f64,
    /// An episode's weight is energy^(1 / (temperature + 0.01)) (1: EBP's default).
    pub temperature: f64,
}

impl EnergyPriority {
    /// The sampling weight of an episode whose trajectory energy is `energy`.
    pub fn weight(&self, energy: f64) -> f64 {
        energy.max(0.0).powf(1.0 / (self.temperature + 0.01))
    }
}

/// The trajectory energy of one episode's `steps + 1` achieved goals (`goal_dim` each, the third
/// the height): for t = 1..=T, E_t = g·m·(z_t − z_0) + ½·m·|(ag_t − ag_{t−1}) / dt|²; the gains
/// E_1 and E_t − E_{t−1} are clipped to [0, clip] and summed.
pub fn trajectory_energy(achieved: &[f32], goal_dim: usize, clip: f64) -> f64 {
    let at = |t: usize| &achieved[t * goal_dim..(t + 1) * goal_dim];
    let steps = achieved.len() / goal_dim - 1;
    let height = |t: usize| if goal_dim > 2 { at(t)[2] as f64 } else { 0.0 };
    let mut total = 0.0;
    let mut before = 0.0;
    for t in 1..=steps {
        let speed2: f64 = at(t)
            .iter()
            .zip(at(t - 1))
            .map(|(&x, &y)| ((x as f64 - y as f64) / STEP_SECONDS).powi(2))
            .sum();
        let energy = G * MASS * (height(t) - height(0)) + 0.5 * MASS * speed2;
        let gain = if t == 1 { energy } else { energy - before };
        total += gain.clamp(0.0, clip);
        before = energy;
    }
    total
}

/// Episode weights over the ring's slots, as a binary sum tree: set a slot's weight and draw a
/// slot with probability weight / total, each in O(log slots).
#[derive(Debug, Clone)]
pub(crate) struct SumTree {
    /// Leaves: the slot count rounded up to a power of two.
    leaves: usize,
    /// `nodes[1]` is the root, `nodes[leaves + i]` slot i's weight; `nodes[0]` unused.
    nodes: Vec<f64>,
}

impl SumTree {
    pub fn new(slots: usize) -> Self {
        let leaves = slots.max(1).next_power_of_two();
        SumTree {
            leaves,
            nodes: vec![0.0; 2 * leaves],
        }
    }

    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// Sets slot `i`'s weight; the sums above it are recomputed from their children, so no
    /// rounding accumulates over a long run's overwrites.
    pub fn set(&mut self, i: usize, weight: f64) {
        let mut node = self.leaves + i;
        self.nodes[node] = weight;
        while node > 1 {
            node /= 2;
            self.nodes[node] = self.nodes[2 * node] + self.nodes[2 * node + 1];
        }
    }

    /// The slot where `u` ∈ [0, total) falls in the cumulative weights. Never a slot of weight
    /// 0 while the total is positive: a branch whose sum is 0 is not taken, whatever rounding did
    /// to `u`.
    pub fn find(&self, mut u: f64) -> usize {
        let mut node = 1;
        while node < self.leaves {
            let (left, right) = (self.nodes[2 * node], self.nodes[2 * node + 1]);
            if (u < left && left > 0.0) || right <= 0.0 {
                node *= 2;
            } else {
                u -= left;
                node = 2 * node + 1;
            }
        }
        node - self.leaves
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Achieved goals (x, y, z) from a list of positions.
    fn goals(points: &[[f32; 3]]) -> Vec<f32> {
        points.iter().flatten().copied().collect()
    }

    #[test]
    fn an_object_at_rest_has_no_energy() {
        let ag = goals(&[[1.3, 0.7, 0.42]; 51]);
        assert_eq!(trajectory_energy(&ag, 3, 0.5), 0.0);
    }

    #[test]
    fn a_push_counts_the_kinetic_energy_gained_and_not_the_loss() {
        // At rest, then 2 cm in one step (0.5 m/s: ½ · 0.25 = 0.125 J), then at rest again.
        let mut p = vec![[1.3, 0.7, 0.42]; 2];
        p.extend(vec![[1.32, 0.7, 0.42]; 3]);
        let e = trajectory_energy(&goals(&p), 3, 0.5);
        assert!((e - 0.125).abs() < 1e-5, "{e}");
        // The same gain clipped at 0.1.
        assert!((trajectory_energy(&goals(&p), 3, 0.1) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_lift_counts_its_potential_energy_once() {
        // Up 1 cm over one step and held there: g · 0.01 potential plus ½ · 0.25² kinetic at the
        // lift, then the kinetic energy lost (clipped to 0) and nothing more.
        let mut p = vec![[1.3, 0.7, 0.42]; 2];
        p.extend(vec![[1.3, 0.7, 0.43]; 4]);
        let want = G * 0.01 + 0.5 * (0.01 / STEP_SECONDS).powi(2);
        let e = trajectory_energy(&goals(&p), 3, 0.5);
        assert!((e - want).abs() < 1e-5, "{e} against {want}");
    }

    #[test]
    fn the_tree_draws_each_slot_in_proportion_to_its_weight() {
        let mut tree = SumTree::new(5);
        for (i, w) in [0.0, 1.0, 0.0, 3.0, 0.5].into_iter().enumerate() {
            tree.set(i, w);
        }
        assert_eq!(tree.total(), 4.5);
        // u spread evenly over [0, total): each slot gets its share of them, slot 0 and 2 none.
        let mut hits = [0usize; 8];
        let n = 9000;
        for j in 0..n {
            hits[tree.find((j as f64 + 0.5) / n as f64 * tree.total())] += 1;
        }
        assert_eq!(hits, [0, 2000, 0, 6000, 1000, 0, 0, 0]);
        // At and past the total, rounding's worst: still a slot that has weight.
        assert_eq!(tree.find(4.5), 4);
        assert_eq!(tree.find(1e9), 4);
        tree.set(3, 0.0);
        assert_eq!(tree.total(), 1.5);
        assert_eq!(tree.find(1.2), 4);
    }
}
