//! Behaviour of the Fetch envs that needs no Python reference: determinism, clipping, reset_to,
//! observation layout, episode length. (Step-for-step agreement with gymnasium-robotics is checked by
//! tests/conformance, run from scripts/test.sh.)

mod common;

use fetch_env::{FetchEnv, GoalEnv, Task, MAX_EPISODE_STEPS};

fn episode(env: &mut FetchEnv, seed: u64) -> Vec<fetch_env::Step> {
    env.reset(Some(seed));
    let mut out = Vec::new();
    for t in 0..MAX_EPISODE_STEPS {
        let x = (t as f64 * 0.37 + seed as f64).sin();
        out.push(env.step([x, -x, 0.5 * x, x.cos()]));
    }
    out
}

#[test]
fn same_seed_same_episode_bit_for_bit() {
    let assets = common::assets();
    for task in Task::ALL {
        let mut a = FetchEnv::new(task, &assets).unwrap();
        let mut b = FetchEnv::new(task, &assets).unwrap();
        let ea = episode(&mut a, 7);
        // b runs another episode first: reset must erase all history.
        episode(&mut b, 3);
        let eb = episode(&mut b, 7);
        assert_eq!(ea, eb, "{task}");
        let ra = a.reset(Some(11));
        let rc = a.reset(Some(12));
        assert_ne!(
            ra.desired_goal, rc.desired_goal,
            "{task}: different seeds must draw different goals"
        );
    }
}

#[test]
fn actions_are_clipped_to_unit_box() {
    let assets = common::assets();
    let mut env = FetchEnv::new(Task::PickAndPlace, &assets).unwrap();
    let run = |env: &mut FetchEnv, a: [f64; 4]| {
        env.reset(Some(5));
        (0..5).map(|_| env.step(a)).collect::<Vec<_>>()
    };
    assert_eq!(
        run(&mut env, [7.0, -3.0, 1.5, -9.0]),
        run(&mut env, [1.0, -1.0, 1.0, -1.0])
    );
    assert_ne!(
        run(&mut env, [0.5, -1.0, 1.0, -1.0]),
        run(&mut env, [1.0, -1.0, 1.0, -1.0])
    );
}

#[test]
fn reset_to_reproduces_reset() {
    let assets = common::assets();
    for task in Task::ALL {
        let mut env = FetchEnv::new(task, &assets).unwrap();
        let obs = env.reset(Some(21));
        let xy = task
            .spec()
            .has_object
            .then(|| [obs.achieved_goal[0], obs.achieved_goal[1]]);
        let again = env.reset_to(xy, obs.desired_goal).unwrap();
        assert_eq!(obs, again, "{task}");
        assert_eq!(again.observation().len(), task.obs_dim());
    }
}

#[test]
fn reset_to_rejects_bad_input() {
    let assets = common::assets();
    let mut reach = FetchEnv::new(Task::Reach, &assets).unwrap();
    assert!(reach.reset_to(Some([1.0, 0.7]), [1.3, 0.7, 0.5]).is_err());
    assert!(reach.reset_to(None, [f64::NAN, 0.7, 0.5]).is_err());
    let mut push = FetchEnv::new(Task::Push, &assets).unwrap();
    assert!(push
        .reset_to(Some([f64::INFINITY, 0.7]), [1.3, 0.7, 0.42])
        .is_err());
    let obs = push.reset_to(Some([1.3, 0.8]), [1.3, 0.7, 0.42]).unwrap();
    assert_eq!(&obs.achieved_goal[..2], &[1.3, 0.8]);
}

#[test]
fn sampling_follows_the_v4_ranges() {
    let assets = common::assets();
    for task in Task::ALL {
        let spec = task.spec();
        let mut env = FetchEnv::new(task, &assets).unwrap();
        let g0 = env.initial_gripper_xpos();
        let mut lifted = 0;
        for seed in 0..200 {
            let obs = env.reset(Some(seed));
            let goal = obs.desired_goal;
            for k in 0..2 {
                let c = g0[k] + spec.target_offset[k];
                assert!(
                    (goal[k] - c).abs() <= spec.target_range,
                    "{task} seed {seed}: {goal:?}"
                );
            }
            if spec.has_object {
                let o = obs.achieved_goal;
                let d = ((o[0] - g0[0]).powi(2) + (o[1] - g0[1]).powi(2)).sqrt();
                assert!(d >= 0.1, "{task}: object {d} m from the gripper");
                assert!(
                    (o[0] - g0[0]).abs() <= spec.obj_range
                        && (o[1] - g0[1]).abs() <= spec.obj_range
                );
                // Goal height: height_offset (the object's settled height, within a millimetre of
                // its height at reset), or lifted by at most 0.45 when in the air.
                let table = obs.observation[5];
                assert!(
                    goal[2] >= table - 1e-3 && goal[2] <= table + 0.45 + 1e-3,
                    "{task}: {goal:?}"
                );
                lifted += (goal[2] > table + 2e-3) as usize;
            } else {
                assert!((goal[2] - g0[2]).abs() <= spec.target_range);
            }
        }
        if task == Task::PickAndPlace {
            assert!(
                (60..140).contains(&lifted),
                "about half the goals are in the air, got {lifted}/200"
            );
        } else if spec.has_object {
            assert_eq!(lifted, 0, "{task}: goals stay on the table");
        }
    }
}

#[test]
fn episodes_truncate_at_fifty_steps_and_blocked_fingers_stay_shut() {
    let assets = common::assets();
    let mut env = FetchEnv::new(Task::Push, &assets).unwrap();
    env.reset(Some(1));
    for t in 1..=MAX_EPISODE_STEPS {
        let s = env.step([0.3, 0.1, -0.2, 1.0]);
        assert_eq!(s.truncated, t == MAX_EPISODE_STEPS, "step {t}");
        // block_gripper: finger qpos forced to 0 after every step (observation entries 9, 10).
        assert_eq!(&s.obs.observation[9..11], &[0.0, 0.0]);
        assert_eq!(s.reward, if s.is_success { 0.0 } else { -1.0 });
    }
}

#[test]
fn compute_reward_matches_step_rewards() {
    let assets = common::assets();
    let mut env = FetchEnv::new(Task::Reach, &assets).unwrap();
    let goal = env.reset(Some(4)).desired_goal;
    let (mut achieved, mut desired, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
    // Drive toward the goal so both rewards occur.
    let mut obs = env.reset_to(None, goal).unwrap();
    for _ in 0..20 {
        let mut a = [0.0; 4];
        for k in 0..3 {
            a[k] = 10.0 * (goal[k] - obs.achieved_goal[k]);
        }
        let s = env.step(a);
        obs = s.obs;
        achieved.extend(s.obs.achieved_goal);
        desired.extend(s.obs.desired_goal);
        rewards.push(s.reward as f32);
    }
    let mut batch = vec![0.0f32; rewards.len()];
    env.compute_reward(&achieved, &desired, &mut batch);
    assert_eq!(batch, rewards);
    assert!(
        rewards.contains(&0.0) && rewards.contains(&-1.0),
        "{rewards:?}"
    );
}

/// A grasped start, checked by physics rather than by our own numbers: the object starts at the
/// grip site between fingers resting on its faces (not shut, not open), and what the policy then
/// does with the gripper decides its fate — held shut it stays in the hand while the arm lifts,
/// opened it drops to the table.
#[test]
fn grasped_starts_put_the_object_in_the_closed_hand() {
    let assets = common::assets();
    let mut env = FetchEnv::new(Task::PickAndPlace, &assets).unwrap();
    env.set_grasped_starts(1.0).unwrap();
    let table = {
        let mut plain = FetchEnv::new(Task::PickAndPlace, &assets).unwrap();
        plain.reset(Some(1)).achieved_goal[2]
    };
    let grip_to_object = |o: &fetch_env::GoalObs| {
        let r = &o.observation[6..9];
        (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt()
    };
    for seed in 0..5 {
        let start = env.reset(Some(seed));
        assert!(
            grip_to_object(&start) < 0.01,
            "seed {seed}: {:?}",
            &start.observation[6..9]
        );
        assert!(
            start.achieved_goal[2] > table + 0.1,
            "seed {seed}: object not lifted"
        );
        // Each finger's opening: the 5 cm box's half-width less the fingers' pads, ~0.024.
        for f in &start.observation[9..11] {
            assert!((0.02..0.03).contains(f), "seed {seed}: finger at {f}");
        }
        // Shut and lifting: the object rises with the hand.
        let mut last = start;
        for _ in 0..10 {
            last = env.step([0.0, 0.0, 1.0, -1.0]).obs;
        }
        assert!(
            grip_to_object(&last) < 0.02,
            "seed {seed}: dropped while lifting"
        );
        assert!(last.achieved_goal[2] > start.achieved_goal[2] + 0.05);
        // Opened: it falls to the table.
        env.reset(Some(seed));
        for _ in 0..20 {
            last = env.step([0.0, 0.0, 0.0, 1.0]).obs;
        }
        assert!(
            (last.achieved_goal[2] - table).abs() < 0.01,
            "seed {seed}: did not fall"
        );
    }
}

#[test]
fn grasped_starts_keep_gymnasium_goals_and_are_refused_where_nothing_can_be_held() {
    let assets = common::assets();
    let mut plain = FetchEnv::new(Task::PickAndPlace, &assets).unwrap();
    let mut half = FetchEnv::new(Task::PickAndPlace, &assets).unwrap();
    half.set_grasped_starts(0.5).unwrap();
    let mut grasped = 0;
    for seed in 0..40 {
        let (a, b) = (plain.reset(Some(seed)), half.reset(Some(seed)));
        assert_eq!(
            a.desired_goal, b.desired_goal,
            "seed {seed}: the goal must not change"
        );
        if a.achieved_goal != b.achieved_goal {
            grasped += 1;
        }
    }
    assert!(
        (8..=32).contains(&grasped),
        "{grasped} of 40 grasped at p = 0.5"
    );
    half.set_grasped_starts(0.0).unwrap();
    assert_eq!(
        plain.reset(Some(3)),
        half.reset(Some(3)),
        "p = 0 is gymnasium's reset"
    );
    for p in [-0.1, 1.5, f64::NAN] {
        assert!(half.set_grasped_starts(p).is_err(), "p = {p}");
    }
    for task in [Task::Reach, Task::Push, Task::Slide] {
        let mut env = FetchEnv::new(task, &assets).unwrap();
        let err = env.set_grasped_starts(0.5).unwrap_err().to_string();
        assert!(err.contains(task.name()), "{err}");
        env.set_grasped_starts(0.0).unwrap();
    }
}

#[test]
fn half_of_pick_and_place_goals_are_in_the_air_and_no_other_task_has_any() {
    let assets = common::assets();
    let mut env = FetchEnv::new(Task::PickAndPlace, &assets).unwrap();
    let table = env.reset(Some(0)).achieved_goal[2];
    let mut air = 0;
    for seed in 0..200 {
        let goal = env.reset(Some(seed)).desired_goal;
        assert_eq!(
            env.goal_in_the_air(),
            goal[2] > table + 1e-9,
            "seed {seed}: {goal:?}"
        );
        air += usize::from(env.goal_in_the_air());
    }
    assert!((70..=130).contains(&air), "{air} of 200 in the air");
    for task in [Task::Reach, Task::Push, Task::Slide] {
        let mut env = FetchEnv::new(task, &assets).unwrap();
        assert!((0..20).all(|s| {
            env.reset(Some(s));
            !env.goal_in_the_air()
        }));
    }
}
