//! The policy that passed a run's solve check, saved in the run directory. A run with actors
//! goes on training while the check runs and until it is stopped, so its checkpoint holds later
//! weights than the ones found solved; this file holds those (the actor with the normaliser it
//! was tested with), in safetensors with the checkpoint's PyTorch `Sequential` names.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use agents::Policy;
use fetch_env::Task;
use mlp::io::{mlp_tensors, read_mlp, read_tensor, to_bytes, Tensor};
use replay::Normalizers;
use safetensors::SafeTensors;

use crate::{Error, SolveCheck};

/// The file's name in the run directory.
pub const FILE: &str = "solved-policy.safetensors";

pub fn path(run: &Path) -> PathBuf {
    run.join(FILE)
}

/// The check a saved policy passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolvedAt {
    pub epoch: usize,
    pub episodes: usize,
    pub success_rate: f64,
}

impl SolvedAt {
    pub fn of(epoch: usize, check: &SolveCheck) -> SolvedAt {
        SolvedAt {
            epoch,
            episodes: check.episodes,
            success_rate: check.success_rate,
        }
    }
}

/// The normaliser's mean and std as actors use them (`norm.{obs,goal}.{mean,std}`), for users
/// loading a policy elsewhere; the checkpoint writes the same.
pub fn norm_tensors(norm: &Normalizers) -> Vec<Tensor> {
    [
        ("norm.obs.mean", norm.obs.mean()),
        ("norm.obs.std", norm.obs.std()),
        ("norm.goal.mean", norm.goal.mean()),
        ("norm.goal.std", norm.goal.std()),
    ]
    .into_iter()
    .map(|(name, v)| Tensor::from_slice(name, vec![v.len()], v))
    .collect()
}

/// Writes `policy` and `norm` as the run's solved policy (atomically: a reader sees the old file
/// or the new one).
pub fn save(
    run: &Path,
    policy: &Policy,
    norm: &Normalizers,
    task: Task,
    at: &SolvedAt,
) -> Result<(), Error> {
    let file = path(run);
    let actor = policy.actor();
    let mut t = mlp_tensors(actor, actor.params(), "actor.");
    t.extend(norm_tensors(norm));
    let meta = HashMap::from([
        ("task".to_string(), task.to_string()),
        ("algo".to_string(), policy.algo().to_string()),
        ("epoch".to_string(), at.epoch.to_string()),
        ("episodes".to_string(), at.episodes.to_string()),
        ("success_rate".to_string(), at.success_rate.to_string()),
    ]);
    let bytes = to_bytes(&t, Some(meta)).map_err(|e| Error::bad(&file, e.to_string()))?;
    crate::write_atomic(&file, &bytes)
}

/// Loads the run's solved policy into `policy` and `norm` (built for the run's config, so the
/// shapes must agree) and says which check it passed.
pub fn load(run: &Path, policy: &mut Policy, norm: &mut Normalizers) -> Result<SolvedAt, Error> {
    let file = path(run);
    let bad = |what: String| Error::bad(&file, what);
    let bytes = std::fs::read(&file).map_err(Error::io(&file))?;
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| bad(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let field = |k: &str| {
        meta.get(k)
            .ok_or_else(|| bad(format!("metadata has no {k}")))
    };
    let algo = field("algo")?;
    if *algo != policy.algo().to_string() {
        return Err(bad(format!(
            "a policy of {algo}; the run's config trains {}",
            policy.algo()
        )));
    }
    let number = |k: &str| -> Result<f64, Error> {
        field(k)?
            .parse()
            .map_err(|e| bad(format!("metadata {k}: {e}")))
    };
    let at = SolvedAt {
        epoch: number("epoch")? as usize,
        episodes: number("episodes")? as usize,
        success_rate: number("success_rate")?,
    };
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let mut params = vec![0.0f32; policy.actor().num_params()];
    read_mlp(&st, policy.actor(), "actor.", &mut params).map_err(|e| bad(e.to_string()))?;
    let stats = |name: &str, len: usize| {
        read_tensor::<f32>(&st, name, &[len]).map_err(|e| bad(e.to_string()))
    };
    let (o, g) = (norm.obs.size(), norm.goal.size());
    let (om, os) = (stats("norm.obs.mean", o)?, stats("norm.obs.std", o)?);
    let (gm, gs) = (stats("norm.goal.mean", g)?, stats("norm.goal.std", g)?);
    policy.set_weights(&params);
    norm.obs.set_stats(&om, &os);
    norm.goal.set_stats(&gm, &gs);
    Ok(at)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::Algo;
    use mlp::{Activation, Mlp, MlpSpec};
    use rand::SeedableRng;
    use replay::{EpisodeShape, ReplayConfig};

    fn policy(algo: Algo, seed: u64) -> Policy {
        let spec = MlpSpec {
            sizes: vec![13, 8, 4],
            hidden: Activation::Relu,
            output: Activation::Tanh,
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        Policy::new(algo, Mlp::new(spec, &mut rng), 0.0, 0.0)
    }

    fn norm(offset: f32) -> Normalizers {
        let shape = EpisodeShape {
            steps: 2,
            obs_dim: 10,
            goal_dim: 3,
            action_dim: 4,
        };
        let mut n = Normalizers::new(&shape, &ReplayConfig::default());
        let (m, s): (Vec<f32>, Vec<f32>) =
            (0..10).map(|i| (offset + i as f32, 1.0 + i as f32)).unzip();
        n.obs.set_stats(&m, &s);
        n.goal.set_stats(&[offset; 3], &[2.0; 3]);
        n
    }

    #[test]
    fn a_saved_policy_loads_bit_for_bit_and_only_into_its_algorithm() {
        let run = crate::scratch("solved");
        let at = SolvedAt {
            epoch: 7,
            episodes: 100,
            success_rate: 0.93,
        };
        let (saved, saved_norm) = (policy(Algo::Ddpg, 1), norm(0.5));
        save(&run, &saved, &saved_norm, Task::Push, &at).unwrap();

        let (mut p, mut n) = (policy(Algo::Ddpg, 2), norm(-3.0));
        assert_ne!(p.actor().params(), saved.actor().params());
        assert_eq!(load(&run, &mut p, &mut n).unwrap(), at);
        assert_eq!(p.actor().params(), saved.actor().params());
        assert_eq!(n, saved_norm);

        let err = load(&run, &mut policy(Algo::Td3, 2), &mut norm(0.0)).unwrap_err();
        assert!(err.to_string().contains("a policy of ddpg"), "{err}");
        std::fs::remove_dir_all(&run).unwrap();
        let err = load(&run, &mut p, &mut n).unwrap_err();
        assert!(err.to_string().contains(FILE), "{err}");
    }
}
