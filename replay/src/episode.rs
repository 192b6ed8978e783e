//! One whole episode as actors record it and the replay stores it.

/// The dimensions every episode of a run shares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeShape {
    /// Steps per episode (T = 50).
    pub steps: usize,
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub action_dim: usize,
}

/// An episode: T+1 observations and achieved goals (including the state after the last action),
/// T desired goals, actions and success flags.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Episode {
    /// `(T+1) × obs_dim`.
    pub obs: Vec<f32>,
    /// `(T+1) × goal_dim`.
    pub achieved: Vec<f32>,
    /// `T × goal_dim`.
    pub desired: Vec<f32>,
    /// `T × action_dim`.
    pub actions: Vec<f32>,
    /// `T`: is_success after each step.
    pub success: Vec<f32>,
}

/// Why an episode cannot be stored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EpisodeError {
    #[error("episode field {field} has {found} values, expected {expected}")]
    Length {
        field: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("episode field {field} has a non-finite value at index {index}")]
    NotFinite { field: &'static str, index: usize },
}

impl Episode {
    /// An empty episode with room for `shape` (for actors that refill one buffer).
    pub fn with_shape(shape: EpisodeShape) -> Self {
        let t = shape.steps;
        Episode {
            obs: Vec::with_capacity((t + 1) * shape.obs_dim),
            achieved: Vec::with_capacity((t + 1) * shape.goal_dim),
            desired: Vec::with_capacity(t * shape.goal_dim),
            actions: Vec::with_capacity(t * shape.action_dim),
            success: Vec::with_capacity(t),
        }
    }

    pub fn clear(&mut self) {
        self.obs.clear();
        self.achieved.clear();
        self.desired.clear();
        self.actions.clear();
        self.success.clear();
    }

    /// Checks lengths against `shape` and that every value is finite.
    pub fn validate(&self, shape: &EpisodeShape) -> Result<(), EpisodeError> {
        let t = shape.steps;
        let fields: [(&'static str, &[f32], usize); 5] = [
            ("obs", &self.obs, (t + 1) * shape.obs_dim),
            ("achieved", &self.achieved, (t + 1) * shape.goal_dim),
            ("desired", &self.desired, t * shape.goal_dim),
            ("actions", &self.actions, t * shape.action_dim),
            ("success", &self.success, t),
        ];
        for (field, values, expected) in fields {
            if values.len() != expected {
                return Err(EpisodeError::Length {
                    field,
                    found: values.len(),
                    expected,
                });
            }
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(EpisodeError::NotFinite { field, index });
            }
        }
        Ok(())
    }

    /// Success at the last step (the HER papers' success measure).
    pub fn final_success(&self) -> bool {
        self.success.last().is_some_and(|&s| s > 0.5)
    }
}
