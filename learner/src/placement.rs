//! Where a local run's processes go: how many threads the learner's updates get beside its
//! actors on this host's cores.

use train_config::TrainConfig;

/// Update FLOPs per env step at and above which a learner's updates, not its actors' MuJoCo,
/// bound an epoch on the CPUs measured (an env step is 20 substeps, 0.75-1.1 ms of a core; one
/// core runs these updates at 60-100 GFLOP/s in f32). Push's fast preset (3 × 128) is 76 (DDPG),
/// 87 (TD3) and 121 (SAC) MFLOP a step; 3 × 256 at batch 1024 × 5 an episode is ~285, the
/// paper preset ~570.
const LEARNER_BOUND_FLOP_PER_STEP: f64 = 100e6;

/// The learner's threads beside `actors` actors on `cores` cores (the config or `--threads` can
/// say otherwise): the cores the actors leave, and one it shares with them where its updates
/// bound an epoch. There the actors wait for room in its queue, and on 2 cores with 1 actor a
/// second thread gave 1.3× (paper) and 1.4× (fast, 3 × 256) shorter Push epochs
/// (results/benchmarks/notes/profile.md). Where the actor's MuJoCo bounds it, a second thread only
/// takes core time from the actor, at 1.3× the core time an update (Push DDPG at 3 × 128, Ice
/// Lake-SP: epochs 0.88× as long with 1 thread, the median of 7 interleaved pairs,
/// results/benchmarks/2026-12-21-icx-f3cd7be-placement/placement-icx.txt).
pub fn learner_threads(cfg: &TrainConfig, cores: usize, actors: usize) -> usize {
    let own = cores.saturating_sub(actors).max(1);
    let per_step = cfg.agent.update_flops() as f64 * cfg.updates_per_episode as f64
        / fetch_env::MAX_EPISODE_STEPS as f64;
    if per_step >= LEARNER_BOUND_FLOP_PER_STEP {
        (own + 1).min(cores.max(1))
    } else {
        own
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::Algo;
    use fetch_env::Task;
    use train_config::Preset;

    fn threads(preset: Preset, task: Task, algo: Algo, cores: usize, actors: usize) -> usize {
        learner_threads(&TrainConfig::preset(preset, task, algo), cores, actors)
    }

    #[test]
    fn the_learner_shares_the_actors_core_only_where_its_updates_bound_an_epoch() {
        // Push's fast 3 × 128 updates: the actor's MuJoCo is the bound.
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Ddpg, 2, 1), 1);
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Td3, 2, 1), 1);
        // SAC's twice-critic actor phase, 3 × 256 and the paper's 2000 updates: the learner.
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Sac, 2, 1), 2);
        assert_eq!(
            threads(Preset::Fast, Task::PickAndPlace, Algo::Ddpg, 2, 1),
            2
        );
        assert_eq!(threads(Preset::Paper, Task::Push, Algo::Ddpg, 2, 1), 2);
        // More cores: the ones the actors leave, and the shared one where the learner bounds.
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Ddpg, 8, 2), 6);
        assert_eq!(threads(Preset::Paper, Task::Push, Algo::Ddpg, 8, 2), 7);
        // Never more threads than cores, never none.
        assert_eq!(threads(Preset::Paper, Task::Push, Algo::Ddpg, 1, 1), 1);
        assert_eq!(threads(Preset::Fast, Task::Push, Algo::Ddpg, 2, 3), 1);
    }
}
