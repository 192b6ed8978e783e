//! `fetchrl train` and `fetchrl eval` through the real binary: the learning test (Reach with DDPG
//! must be solved within a small fixed budget), resume, and bad configurations.

use std::path::Path;
use std::process::Command;

fn fetchrl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fetchrl"))
        .args(args)
        .output()
        .expect("run fetchrl")
}

fn metrics(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `fetchrl eval --checkpoint run more...`'s JSON line.
fn eval_json(run: &Path, more: &[&str]) -> serde_json::Value {
    let mut args = vec!["eval", "--checkpoint", run.to_str().unwrap()];
    args.extend_from_slice(more);
    let out = fetchrl(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// A run that only has to exist: 2 episodes and 2 updates of 32 an epoch, 2 test episodes.
const TINY: [&str; 10] = [
    "--set",
    "episodes_per_epoch=2",
    "--set",
    "updates_per_episode=2",
    "--set",
    "agent.batch_size=32",
    "--set",
    "agent.hidden=[16]",
    "--set",
    "eval_episodes=2",
];

/// One epoch of a [`TINY`] single-process run of `task` into `out`, then `more`; must succeed.
fn train_tiny(task: &str, out: &str, more: &[&str]) {
    let mut args = vec![
        "train",
        "--single-process",
        "--task",
        task,
        "--epochs",
        "1",
        "--out",
        out,
        "--quiet",
    ];
    args.extend_from_slice(&TINY);
    args.extend_from_slice(more);
    let run = fetchrl(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}

/// `train` of DDPG on Reach into `out`, small: 20 episodes an epoch, 20 test episodes, seed 1,
/// then `more`.
fn small_reach<'a>(out: &'a str, more: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "train",
        "--task",
        "reach",
        "--algo",
        "ddpg",
        "--preset",
        "baselines",
        "--seed",
        "1",
        "--set",
        "episodes_per_epoch=20",
        "--set",
        "eval_episodes=20",
        "--out",
        out,
        "--quiet",
    ];
    args.extend_from_slice(more);
    args
}

#[test]
fn ddpg_her_solves_reach_within_a_small_budget_and_resumes() {
    let dir = std::env::temp_dir().join(format!("fetchrl-learn-reach-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    // 2 epochs × 20 episodes (2,000 steps, 1,600 updates), 20 test episodes each.
    let out = fetchrl(&small_reach(
        d,
        &[
            "--epochs",
            "2",
            "--set",
            "checkpoint_every=1",
            "--set",
            "grpc.bind=127.0.0.1:0",
        ],
    ));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = metrics(&dir);
    assert_eq!(m.len(), 2);
    assert_profile(&dir, 1, 2);
    // The summary's next steps offer the solved policy exactly when a check passed and saved it.
    let solved = m
        .iter()
        .any(|l| l["solve"]["solved"].as_bool() == Some(true));
    assert_eq!(dir.join("solved-policy.safetensors").is_file(), solved);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.contains("--solved"), solved, "{stderr}");
    let last = &m[1];
    for key in [
        "epoch",
        "success_rate",
        "mean_final_distance",
        "env_steps",
        "episodes",
        "updates",
        "wall_s",
        "critic_loss",
        "actor_loss",
        "q_mean",
        "alpha",
    ] {
        assert!(last.get(key).is_some(), "metrics line lacks {key}: {last}");
    }
    assert_eq!(last["env_steps"], 2000);
    assert_eq!(last["updates"], 1600);
    assert_policy_lag(&dir, &m);
    assert!(
        dir.join("config.toml").is_file() && dir.join("checkpoint/state.safetensors").is_file()
    );

    // The checkpoint holds the trained policy: an untrained one reaches about 0.1. Not 0.9: with
    // the actor and learner in step only loosely, a run is not repeatable, and the last epoch's
    // weights can be a dip (two actors in CI: 0.80 over 20 episodes after 0.99 over 100 an epoch
    // earlier).
    let eval = fetchrl(&["eval", "--checkpoint", d, "--episodes", "100"]);
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let e: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert!(e["success_rate"].as_f64().unwrap() >= 0.7, "{e}");
    assert!(
        e.get("goal_in_the_air").is_none(),
        "Reach has no object to lift: {e}"
    );
    // The target actor is another network (the actor's Polyak average), tested on the same
    // episodes: its final distances differ, and it has learned too.
    let t = eval_json(&dir, &["--target", "--episodes", "100"]);
    assert_eq!(t["policy"], "target", "{t}");
    assert_ne!(
        t["mean_final_distance"], e["mean_final_distance"],
        "{t} {e}"
    );
    assert!(t["success_rate"].as_f64().unwrap() >= 0.5, "{t}");

    let resumed = fetchrl(&["train", "--resume", d, "--epochs", "3", "--quiet"]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let m = metrics(&dir);
    assert_eq!(m.len(), 3);
    assert_eq!(m[2]["epoch"], 3);
    assert_eq!(m[2]["updates"], 2400);
    assert_solve_checks(&m);
    // Solved as the project defines it (100 test episodes of one epoch's weights at >= 0.9)
    // within 3 epochs: of 3 runs by hand epoch 1 was solved in 2, epoch 2 in the third.
    assert!(
        m.iter()
            .any(|l| l["solve"]["solved"].as_bool() == Some(true)),
        "Reach not solved in 3 epochs: {m:?}"
    );
    assert_profile(&dir, 2, 3);
    std::fs::remove_dir_all(&dir).ok();
}

/// Every epoch of a multi-process run says how stale its episodes' policy was, and no episode can
/// be staler than the episodes ahead of it allow, each a cycle of updates: per actor, a queue
/// (`transport.episode_queue`), the learner's last sweep of it and the one in progress; and the
/// cycle under way.
fn assert_policy_lag(dir: &Path, m: &[serde_json::Value]) {
    let cfg = learner::TrainConfig::from_toml(
        &std::fs::read_to_string(dir.join("config.toml")).expect("config.toml"),
    )
    .expect("the run's config");
    let actors = std::fs::read_dir(dir.join("profile"))
        .expect("profile")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("actor-"))
        .count();
    assert!(actors >= 1, "no actor profile in {}", dir.display());
    let cycles = actors * (2 * cfg.transport.episode_queue + 1) + 1;
    let most = (cycles * cfg.updates_per_episode) as f64;
    for line in m {
        let lag = line["policy_lag"]
            .as_f64()
            .unwrap_or_else(|| panic!("no policy_lag: {line}"));
        assert!(
            (0.0..=most).contains(&lag),
            "lag {lag} outside 0..={most}: {line}"
        );
    }
}

/// `fetchrl profile` of a run whose processes each lived `lives` times over `epochs` epochs: the
/// learner, the evaluator and an actor, each life's phases adding up to its wall time, the time
/// going where the work was (updates, env steps, test episodes).
fn assert_profile(dir: &Path, lives: u64, epochs: u64) {
    let out = fetchrl(&["profile", dir.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let profile: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = profile
        .iter()
        .map(|p| p["process"].as_str().unwrap())
        .collect();
    assert_eq!(names.first(), Some(&"learner"), "{names:?}");
    assert_eq!(names.last(), Some(&"evaluator"), "{names:?}");
    assert!(names.iter().any(|n| n.starts_with("actor-")), "{names:?}");
    let phase = |p: &serde_json::Value, name: &str| {
        p["per_epoch"]
            .as_array()
            .unwrap()
            .iter()
            .find(|q| q["name"].as_str().unwrap().starts_with(name))
            .map(|q| q["seconds"].as_f64().unwrap())
            .unwrap_or_else(|| panic!("{} has no phase {name}: {p}", p["process"]))
    };
    for p in &profile {
        assert_eq!(p["lives"], lives, "{p}");
        if p["process"] != "learner" && p["process"] != "evaluator" {
            continue; // an actor's epochs are those of the weights it took up
        }
        assert_eq!(p["epochs"], epochs, "{p}");
        let sum: f64 = p["per_epoch"]
            .as_array()
            .unwrap()
            .iter()
            .map(|q| q["seconds"].as_f64().unwrap())
            .sum();
        let wall = p["wall_s"].as_f64().unwrap() / epochs as f64;
        assert!(
            (sum - wall).abs() <= 0.01 * wall + 1e-3,
            "phases add up to the wall time: {sum} vs {wall}: {p}"
        );
    }
    assert!(phase(&profile[0], "updates") > 0.0);
    assert!(phase(&profile[1], "env stepping") > 0.0);
    assert!(phase(profile.last().unwrap(), "test episodes") > 0.0);
}

/// A test of 100 episodes, or one stopped at the failure that decided it (the 11th); whether it
/// reached 0.9.
fn assert_decided_test(t: &serde_json::Value) -> bool {
    let n = t["episodes"].as_u64().unwrap();
    let rate = t["success_rate"].as_f64().unwrap();
    assert!(n <= 100, "{t}");
    if n < 100 {
        assert_eq!(n as f64 - (rate * n as f64).round(), 11.0, "{t}");
    }
    n == 100 && rate >= 0.9
}

/// The solve checks of a run: on every epoch whose own test reached 0.9 until one passes, none
/// after it (a resumed run included), each over 100 episodes (or stopped at its 11th failure) and
/// ending after its epoch; a passing check is confirmed on 100 more, and only a confirmed one
/// solves.
fn assert_solve_checks(m: &[serde_json::Value]) {
    let mut solved = false;
    for line in m {
        let check = line.get("solve");
        let wanted = !solved && line["success_rate"].as_f64().unwrap() >= 0.9;
        assert_eq!(check.is_some(), wanted, "solve check on {line}");
        if let Some(c) = check {
            let checked = assert_decided_test(c);
            let confirm = c.get("confirm");
            assert_eq!(
                confirm.is_some(),
                checked,
                "confirmed only once checked: {c}"
            );
            let confirmed = confirm.is_some_and(assert_decided_test);
            let passed = c["solved"].as_bool().unwrap();
            assert_eq!(passed, checked && confirmed, "{c}");
            assert!(c["wall_s"].as_f64().unwrap() >= line["wall_s"].as_f64().unwrap());
            solved = passed;
        }
    }
    assert!(
        m.iter().any(|l| l.get("solve").is_some()),
        "Reach at ≥ 0.9 but never checked: {m:?}"
    );
}

#[test]
fn bad_configurations_fail_clearly() {
    let dir = std::env::temp_dir().join(format!("fetchrl-badcfg-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (&["--set", "agent.gamma=2"], "gamma"),
        (&["--set", "agent.nope=1"], "nope"),
        (
            &["--config", "/nonexistent/cfg.toml"],
            "/nonexistent/cfg.toml",
        ),
    ];
    for (extra, needle) in cases {
        let mut args = vec![
            "train", "--task", "reach", "--epochs", "1", "--out", d, "--quiet",
        ];
        args.extend_from_slice(extra);
        let out = fetchrl(&args);
        assert!(!out.status.success(), "{extra:?} must fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{extra:?}: {err}");
    }
    let out = fetchrl(&["eval", "--checkpoint", "/nonexistent/run"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/run"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_solve_times_reach_to_its_solve_check_and_a_rerun_measures_nothing_again() {
    let dir = std::env::temp_dir().join(format!("fetchrl-bench-solve-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let args = [
        "bench",
        "solve",
        "--task",
        "reach",
        "--algo",
        "ddpg",
        "--preset",
        "baselines",
        "--seeds",
        "1",
        "--budget-min",
        "15",
        "--set",
        "episodes_per_epoch=20",
        "--set",
        "grpc.bind=127.0.0.1:0",
        "--out",
        d,
        "--json",
    ];
    let out = fetchrl(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["solved"], 1, "{s}");
    let seed = &s["seeds"][0];
    // The epoch it names is the first whose check passed in the run's own metrics.
    let m = metrics(&dir.join("reach-ddpg-s1"));
    let first = m
        .iter()
        .find(|l| l["solve"]["solved"].as_bool() == Some(true))
        .expect("a passing check in metrics.jsonl");
    assert_eq!(seed["epochs"], first["epoch"], "{seed}");
    assert_eq!(seed["env_steps"], first["env_steps"], "{seed}");
    assert_eq!(seed["check_episodes"], 100);
    assert!(seed["check_success"].as_f64().unwrap() >= 0.9);
    // The user's wait includes start-up: at least the run's own clock.
    assert!(seed["wall_s"].as_f64().unwrap() >= seed["run_wall_s"].as_f64().unwrap());
    assert_eq!(s["median_wall_s"], seed["wall_s"]);
    assert_solve_checks(&m);
    // Its processes were stopped, not killed: each wrote where its time went.
    let profiled: Vec<&str> = seed["profile"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["process"].as_str().unwrap())
        .collect();
    assert_eq!(profiled.first(), Some(&"learner"), "{seed}");
    assert_eq!(profiled.last(), Some(&"evaluator"), "{seed}");

    // The run stopped itself once solved (bench solve trains with --until-solved).
    let log = std::fs::read_to_string(dir.join("reach-ddpg-s1").join("train.log")).unwrap();
    assert!(log.contains("stopped once solved"), "{log}");
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("did not stop by itself"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // The evaluator saved the policy its check passed, and eval --solved tests that one.
    let run = dir.join("reach-ddpg-s1");
    let solved = eval_json(&run, &["--solved", "--episodes", "10"]);
    assert_eq!(solved["epoch"], first["epoch"], "{solved}");
    assert_eq!(solved["policy"], "solved", "{solved}");
    assert_eq!(solved["solve_check"]["episodes"], 100, "{solved}");
    assert_eq!(
        solved["solve_check"]["success_rate"], first["solve"]["success_rate"],
        "{solved}"
    );

    let again = fetchrl(&args);
    assert!(again.status.success());
    let s2: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(s2["seeds"][0]["wall_s"], seed["wall_s"], "measured again");
    assert!(String::from_utf8_lossy(&again.stderr).contains("already measured"));
    std::fs::remove_dir_all(&dir).ok();
}

/// Pick-and-Place's eval splits its test episodes by where the goal is: the two parts add up to
/// the episodes and the success rate, and about half the goals are in the air (gymnasium's
/// draw). Reach has no such split (the learning test above checks).
#[test]
fn pick_and_place_eval_splits_success_by_goal_height() {
    let dir = std::env::temp_dir().join(format!("fetchrl-pnp-eval-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    train_tiny("pick_and_place", d, &[]);
    // The fast preset (the default) starts half of Pick-and-Place's training episodes grasped.
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("grasped_starts = 0.5"), "{cfg}");
    let out = fetchrl(&["eval", "--checkpoint", d, "--episodes", "60"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("eval JSON");
    let part = |k: &str| {
        let n = v[k]["episodes"].as_u64().expect(k);
        (n, v[k]["success_rate"].as_f64().unwrap_or(0.0) * n as f64)
    };
    let ((air, air_ok), (table, table_ok)) = (part("goal_in_the_air"), part("goal_on_the_table"));
    assert_eq!(air + table, 60, "{v}");
    assert!((15..=45).contains(&air), "{air} of 60 goals in the air");
    let all = v["success_rate"].as_f64().unwrap() * 60.0;
    assert!((air_ok + table_ok - all).abs() < 1e-6, "{v}");
    let out = fetchrl(&["eval", "--checkpoint", d, "--episodes", "0"]);
    assert!(!out.status.success());
    std::fs::remove_dir_all(&dir).ok();
}

/// `eval --target` names what it cannot do: SAC keeps no target actor, and a policy is either the
/// solved one or the target.
#[test]
fn eval_target_refuses_sac_and_the_solved_policy() {
    let dir = std::env::temp_dir().join(format!("fetchrl-sac-target-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    train_tiny("reach", d, &["--algo", "sac"]);
    let out = fetchrl(&["eval", "--checkpoint", d, "--target", "--episodes", "2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("sac keeps no target actor"),
        "{stderr}"
    );
    let out = fetchrl(&["eval", "--checkpoint", d, "--target", "--solved"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("--solved"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `--until-solved` ends a run at the epoch whose solve check passed, checkpointed there, well
/// before its epochs (the single-process trainer is deterministic for a seed: Reach is solved in
/// its first epochs).
#[test]
fn until_solved_stops_at_the_epoch_that_was_solved() {
    let dir = std::env::temp_dir().join(format!("fetchrl-until-solved-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let out = fetchrl(&small_reach(
        d,
        &[
            "--single-process",
            "--epochs",
            "20",
            "--set",
            "checkpoint_every=50",
            "--until-solved",
            "--json",
        ],
    ));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stopped once solved"), "{stderr}");
    let m = metrics(&dir);
    let solved = m
        .iter()
        .position(|l| l["solve"]["solved"].as_bool() == Some(true))
        .expect("Reach solved within 20 epochs");
    assert_eq!(
        solved + 1,
        m.len(),
        "epochs went on after the solved one: {m:?}"
    );
    assert!(m.len() < 20);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["solved_epoch"], m[solved]["epoch"], "{summary}");
    // Resumed with --until-solved, a solved run has nothing left to do, in either mode.
    for mode in [&["--single-process"][..], &[]] {
        let mut again = vec!["train", "--resume", d, "--until-solved", "--quiet"];
        again.extend_from_slice(mode);
        let again = fetchrl(&again);
        let stderr = String::from_utf8_lossy(&again.stderr);
        assert!(
            again.status.success() && stderr.contains("stopped once solved"),
            "{stderr}"
        );
        assert_eq!(metrics(&dir).len(), m.len(), "{mode:?}: trained on");
    }
    // Single-process, the checkpoint is the solved policy: eval of either gives the same bits.
    let solved_policy = eval_json(&dir, &["--solved", "--episodes", "10"]);
    let checkpoint = eval_json(&dir, &["--episodes", "10"]);
    assert_eq!(
        solved_policy["epoch"], m[solved]["epoch"],
        "{solved_policy}"
    );
    for k in ["success_rate", "mean_final_distance"] {
        assert_eq!(
            solved_policy[k], checkpoint[k],
            "{k}: {solved_policy} {checkpoint}"
        );
    }
    // A damaged file is an error that names it, not a policy.
    let file = dir.join("solved-policy.safetensors");
    let good = std::fs::read(&file).unwrap();
    std::fs::write(&file, &good[..good.len() / 2]).unwrap();
    let out = fetchrl(&["eval", "--checkpoint", d, "--solved", "--episodes", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("solved-policy.safetensors"),
        "{err}"
    );
    std::fs::write(&file, good).unwrap();
    // Checkpointed at the solved epoch although checkpoint_every is past it: resuming goes on
    // from there.
    let resumed = fetchrl(&[
        "train",
        "--resume",
        d,
        "--epochs",
        &(m.len() + 1).to_string(),
        "--single-process",
        "--quiet",
    ]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let after = metrics(&dir);
    assert_eq!(after.len(), m.len() + 1);
    assert_eq!(after[m.len()]["epoch"].as_u64(), Some(m.len() as u64 + 1));
    std::fs::remove_dir_all(&dir).ok();
}
