//! The trainer end to end on the real Fetch envs: determinism, exact resume from a checkpoint,
//! and refusal of bad input. (The learning test goes through the CLI in cli/tests.)

use agents::Algo;
use fetch_env::{Assets, Task};
use learner::{checkpoint, Preset, TrainConfig, Trainer};

fn assets() -> Assets {
    Assets::locate().unwrap_or_else(|e| panic!("these tests need the Fetch assets: {e}"))
}

/// A tiny run: small nets and batches so each epoch takes well under a second.
fn tiny(algo: Algo, seed: u64) -> TrainConfig {
    let sets: Vec<String> = [
        "episodes_per_epoch=3",
        "updates_per_episode=4",
        "eval_episodes=2",
        "agent.batch_size=32",
        "agent.hidden=[32, 32]",
        "agent.target_update_every=2",
        "agent.threads=2",
        &format!("seed={seed}"),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    TrainConfig::resolve(Preset::Baselines, Task::Push, algo, None, &sets).unwrap()
}

fn strip_time(m: &learner::EpochMetrics) -> learner::EpochMetrics {
    learner::EpochMetrics {
        wall_s: 0.0,
        solve: m.solve.map(|c| run_dir::SolveCheck { wall_s: 0.0, ..c }),
        ..m.clone()
    }
}

#[test]
fn same_seed_same_metrics() {
    let assets = assets();
    for algo in [Algo::Ddpg, Algo::Td3, Algo::Sac] {
        let mut a = Trainer::new(tiny(algo, 5), &assets).unwrap();
        let mut b = Trainer::new(tiny(algo, 5), &assets).unwrap();
        for _ in 0..2 {
            let (ma, mb) = (
                a.run_epoch(|_, _| {}).unwrap(),
                b.run_epoch(|_, _| {}).unwrap(),
            );
            assert_eq!(strip_time(&ma), strip_time(&mb), "{algo}");
            assert!(
                ma.critic_loss.is_finite() && ma.critic_loss > 0.0,
                "{algo}: {ma:?}"
            );
        }
        let mut c = Trainer::new(tiny(algo, 6), &assets).unwrap();
        let mc = c.run_epoch(|_, _| {}).unwrap();
        let mut a2 = Trainer::new(tiny(algo, 5), &assets).unwrap();
        assert_ne!(
            strip_time(&mc),
            strip_time(&a2.run_epoch(|_, _| {}).unwrap()),
            "{algo}: seeds must matter"
        );
    }
}

#[test]
fn checkpoint_then_resume_continues_exactly() {
    let assets = assets();
    for algo in [Algo::Ddpg, Algo::Td3, Algo::Sac] {
        let dir =
            std::env::temp_dir().join(format!("fetchrl-resume-{algo}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut straight = Trainer::new(tiny(algo, 3), &assets).unwrap();
        straight.run_epoch(|_, _| {}).unwrap();
        checkpoint::save(straight.core(), &dir, &[]).unwrap();
        let want = straight.run_epoch(|_, _| {}).unwrap();

        let cfg = checkpoint::load_config(&dir).unwrap();
        assert_eq!(cfg, tiny(algo, 3));
        let mut resumed = Trainer::new(cfg, &assets).unwrap();
        checkpoint::restore(resumed.core_mut(), &dir).unwrap();
        resumed.sync_policy();
        assert_eq!(resumed.counters().epoch, 1);
        let got = resumed.run_epoch(|_, _| {}).unwrap();
        assert_eq!(strip_time(&got), strip_time(&want), "{algo}");
        let (a, b) = (resumed.agent().nets(), straight.agent().nets());
        assert!(
            a.actor == b.actor && a.actor_target() == b.actor_target(),
            "{algo}: actor nets differ"
        );
        assert!(
            a.critics == b.critics && a.critic_targets == b.critic_targets,
            "{algo}: critics differ"
        );
        assert!(
            a.actor_opt == b.actor_opt && a.critic_opts == b.critic_opts,
            "{algo}: optimiser state differs"
        );
        assert!(
            a.temperature() == b.temperature(),
            "{algo}: temperature differs"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn corrupt_checkpoints_are_refused_with_the_path() {
    let assets = assets();
    let dir = std::env::temp_dir().join(format!("fetchrl-corrupt-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut t = Trainer::new(tiny(Algo::Ddpg, 1), &assets).unwrap();
    t.run_epoch(|_, _| {}).unwrap();
    checkpoint::save(t.core(), &dir, &[]).unwrap();
    let state = checkpoint::dir_of(&dir).join("state.safetensors");
    std::fs::write(&state, b"garbage").unwrap();
    let mut fresh = Trainer::new(tiny(Algo::Ddpg, 1), &assets).unwrap();
    let err = checkpoint::restore(fresh.core_mut(), &dir)
        .unwrap_err()
        .to_string();
    assert!(err.contains("state.safetensors"), "{err}");
    // Restoring into another algorithm's trainer fails on the tensors it lacks.
    checkpoint::save(t.core(), &dir, &[]).unwrap();
    let mut other = Trainer::new(tiny(Algo::Td3, 1), &assets).unwrap();
    assert!(checkpoint::restore(other.core_mut(), &dir).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

/// Every file of a checkpoint, truncated, emptied or with one byte flipped: restoring is refused
/// with the file's name, and nothing of the checkpoint is rewritten by the attempt.
#[test]
fn every_damaged_checkpoint_file_is_refused_by_name_and_left_as_it_is() {
    let assets = assets();
    let base = std::env::temp_dir().join(format!("fetchrl-damaged-ckpt-{}", std::process::id()));
    let good = base.join("good");
    std::fs::create_dir_all(&good).unwrap();
    let mut t = Trainer::new(tiny(Algo::Sac, 3), &assets).unwrap();
    t.run_epoch(|_, _| {}).unwrap();
    checkpoint::save(t.core(), &good, &[]).unwrap();
    let files = [
        "state.json",
        "state.safetensors",
        "replay.safetensors",
        "config.toml",
    ];
    type Damage = fn(&mut Vec<u8>);
    let damages: [(&str, Damage); 3] = [
        ("truncated", |b| b.truncate(b.len() / 2)),
        ("emptied", |b| b.clear()),
        ("one byte flipped", |b| {
            let i = b.len() * 2 / 3;
            b[i] ^= 0x40;
        }),
    ];
    for file in files {
        for (what, damage) in &damages {
            let run = base.join(format!("{file}-{}", what.replace(' ', "-")));
            let dir = checkpoint::dir_of(&run);
            std::fs::create_dir_all(&dir).unwrap();
            for f in files {
                std::fs::copy(checkpoint::dir_of(&good).join(f), dir.join(f)).unwrap();
            }
            let mut bytes = std::fs::read(dir.join(file)).unwrap();
            damage(&mut bytes);
            std::fs::write(dir.join(file), &bytes).unwrap();
            let before: Vec<Vec<u8>> = files
                .iter()
                .map(|f| std::fs::read(dir.join(f)).unwrap())
                .collect();
            let err = match checkpoint::load_config(&run) {
                Err(e) => e.to_string(),
                Ok(cfg) => {
                    let mut fresh = Trainer::new(cfg, &assets).unwrap();
                    match checkpoint::restore(fresh.core_mut(), &run) {
                        Err(e) => e.to_string(),
                        Ok(()) => panic!("{file} {what}: restored"),
                    }
                }
            };
            assert!(err.contains(file), "{file} {what}: {err}");
            let after: Vec<Vec<u8>> = files
                .iter()
                .map(|f| std::fs::read(dir.join(f)).unwrap())
                .collect();
            assert!(
                before == after,
                "{file} {what}: the checkpoint was rewritten"
            );
        }
    }
    // The undamaged one restores (the check is not refusing everything).
    let mut fresh = Trainer::new(checkpoint::load_config(&good).unwrap(), &assets).unwrap();
    checkpoint::restore(fresh.core_mut(), &good).unwrap();
    std::fs::remove_dir_all(&base).ok();
}

/// Grasped starts change the training episodes only: the run's data differ from a run without
/// them, while every test episode still starts with the object on the table away from the hand.
#[test]
fn grasped_starts_shape_training_and_never_the_tests() {
    let assets = assets();
    let cfg = |share: f64| {
        let mut c = tiny(Algo::Ddpg, 4);
        c.task = Task::PickAndPlace;
        c.agent.input_dim = Task::PickAndPlace.obs_dim() + fetch_env::GOAL_DIM;
        c.grasped_starts = share;
        c.validate().unwrap();
        c
    };
    let mut plain = Trainer::new(cfg(0.0), &assets).unwrap();
    let mut grasped = Trainer::new(cfg(1.0), &assets).unwrap();
    let (a, b) = (
        plain.run_epoch(|_, _| {}).unwrap(),
        grasped.run_epoch(|_, _| {}).unwrap(),
    );
    assert_ne!(
        a.critic_loss, b.critic_loss,
        "the training episodes did not change"
    );
    let (_, starts) = grasped.evaluate_observed(
        1,
        4,
        |_| Vec::new(),
        &mut |starts: &mut Vec<f64>, env: &mut fetch_env::FetchEnv, _, _| {
            if env.elapsed() == 0 {
                let sim = env.simulation();
                let site = |n| sim.id(mujoco::ObjKind::Site, n).unwrap();
                let (o, g) = (
                    sim.site_xpos(site("object0")),
                    sim.site_xpos(site("robot0:grip")),
                );
                starts.push((0..3).map(|k| (o[k] - g[k]).powi(2)).sum::<f64>().sqrt());
            }
        },
    );
    assert_eq!(starts.len(), 4);
    for d in starts {
        assert!(d > 0.05, "a test episode started {d} m from the grip");
    }
}
