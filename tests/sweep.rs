//! `fetchrl sweep` on a tiny grid (Reach, 2 epochs, 2 algorithms × 2 seeds) as real processes:
//! killed part-way and run again, it skips what is done and finishes the rest; a cell that cannot
//! run is reported and the grid goes on.

use std::path::Path;
use std::time::{Duration, Instant};

use fetchrl_tests::{run_dir, Proc};

const GRID: &[&str] = &[
    "sweep",
    "--tasks",
    "reach",
    "--algos",
    "ddpg,sac",
    "--seeds",
    "0,1",
    "--preset",
    "baselines",
    "--epochs",
    "2",
    "--set",
    "episodes_per_epoch=2",
    "--set",
    "updates_per_episode=2",
    "--set",
    "eval_episodes=2",
    "--eval-episodes",
    "5",
    "--actors",
    "1",
];

const CELLS: [&str; 4] = [
    "reach-ddpg-s0",
    "reach-ddpg-s1",
    "reach-sac-s0",
    "reach-sac-s1",
];

fn sweep(out: &Path, log: &str) -> Proc {
    let mut args: Vec<&str> = GRID.to_vec();
    let out = out.to_str().expect("utf-8 path");
    args.extend(["--out", out]);
    Proc::spawn(&args, Path::new(out).join(log))
}

fn eval_of(cell: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(cell.join("eval.json")).ok()?).ok()
}

/// No process runs with `dir` in its command line (the sweep's training children and their roles).
fn nothing_runs_in(dir: &Path) -> bool {
    let needle = dir.to_string_lossy().into_owned();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .all(|e| {
            std::fs::read(e.path().join("cmdline"))
                .map(|c| !String::from_utf8_lossy(&c).contains(&needle))
                .unwrap_or(true)
        })
}

#[test]
fn a_killed_sweep_resumes_and_skips_finished_cells() {
    let out = run_dir("sweep");
    let mut first = sweep(&out, "first.log");
    // Wait for the first cell to be done and the second to have started.
    let deadline = Instant::now() + Duration::from_secs(600);
    while !(eval_of(&out.join(CELLS[0])).is_some()
        && out.join(CELLS[1]).join("config.toml").exists())
    {
        assert!(
            Instant::now() < deadline,
            "first cell not done: {}",
            first.output()
        );
        assert!(
            first.child.try_wait().expect("wait").is_none(),
            "sweep ended early: {}",
            first.output()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let done_metrics = std::fs::read(out.join(CELLS[0]).join("metrics.jsonl")).expect("metrics");
    first.signal(libc::SIGKILL);
    first
        .wait_for(Duration::from_secs(10))
        .expect("killed sweep exits");
    // Its children follow it (they get SIGTERM when it dies).
    let deadline = Instant::now() + Duration::from_secs(120);
    while !nothing_runs_in(&out) {
        assert!(
            Instant::now() < deadline,
            "training left running after the sweep was killed"
        );
        std::thread::sleep(Duration::from_millis(200));
    }

    let mut second = sweep(&out, "second.log");
    let status = second
        .wait_for(Duration::from_secs(900))
        .expect("second sweep finishes");
    assert!(status.success(), "{}", second.output());
    assert!(
        second.output().contains("1 done already"),
        "{}",
        second.output()
    );
    for cell in CELLS {
        let e = eval_of(&out.join(cell)).unwrap_or_else(|| panic!("{cell}: no eval.json"));
        assert_eq!(e["episodes"], 5, "{cell}: {e}");
        let rate = e["success_rate"].as_f64().expect("success_rate");
        assert!((0.0..=1.0).contains(&rate));
        let epochs: Vec<u64> = std::fs::read_to_string(out.join(cell).join("metrics.jsonl"))
            .expect("metrics")
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).expect("json")["epoch"]
                    .as_u64()
                    .expect("epoch")
            })
            .collect();
        assert_eq!(epochs, vec![1, 2], "{cell}: every epoch once, in order");
        // DDPG's cells are also tested with the target actor; SAC keeps none.
        let target = std::fs::read_to_string(out.join(cell).join("eval-target.json"));
        if cell.contains("-ddpg-") {
            let t: serde_json::Value =
                serde_json::from_str(&target.expect("eval-target.json")).expect("json");
            assert_eq!(
                (&t["policy"], &t["episodes"]),
                (&"target".into(), &5.into()),
                "{t}"
            );
        } else {
            assert!(target.is_err(), "{cell}: SAC has no target actor to test");
        }
    }
    // The finished cell was not trained again.
    assert_eq!(
        std::fs::read(out.join(CELLS[0]).join("metrics.jsonl")).expect("metrics"),
        done_metrics
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).expect("sweep.json"))
            .expect("json");
    let states: Vec<&str> = manifest["cells"]
        .as_array()
        .expect("cells")
        .iter()
        .map(|c| c["state"].as_str().expect("state"))
        .collect();
    assert_eq!(states, ["done"; 4], "{manifest}");
    let with_target: Vec<bool> = manifest["cells"]
        .as_array()
        .expect("cells")
        .iter()
        .map(|c| c["target_success_rate"].is_f64())
        .collect();
    assert_eq!(with_target, [true, true, false, false], "{manifest}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_cell_that_fails_is_reported_and_the_grid_goes_on() {
    let out = run_dir("sweep-fail");
    // A corrupt checkpoint in one cell: resuming it fails.
    let bad = out.join("reach-ddpg-s1").join("checkpoint");
    std::fs::create_dir_all(&bad).expect("mkdir");
    std::fs::write(bad.join("state.json"), "{ not json").expect("write");
    // An earlier sweep of another grid into this directory: its cell this grid does not hold and
    // its command stay in the manifest; its record of a cell this grid holds is replaced.
    let earlier_cell = serde_json::json!({"name": "push-td3-s0", "task": "push", "algo": "td3",
        "seed": 0, "state": "done", "success_rate": 1.0, "episodes": 100, "wall_s": 1.0});
    let earlier_command = serde_json::json!(["fetchrl", "sweep", "--tasks", "push"]);
    let earlier = serde_json::json!({"command": earlier_command, "preset": "fast",
        "epochs": null, "overrides": [], "cells": [earlier_cell, {"name": "reach-ddpg-s0",
        "task": "reach", "algo": "ddpg", "seed": 0, "state": "pending", "wall_s": 0.0}]});
    std::fs::write(out.join("sweep.json"), earlier.to_string()).expect("write");
    let mut args: Vec<&str> = GRID.to_vec();
    args[4] = "ddpg"; // two cells: s0 and the broken s1
    let o = out.to_str().expect("utf-8");
    args.extend(["--out", o]);
    let mut p = Proc::spawn(&args, out.join("sweep.log"));
    let status = p
        .wait_for(Duration::from_secs(600))
        .expect("sweep finishes");
    assert!(
        !status.success(),
        "a failed cell makes the sweep fail: {}",
        p.output()
    );
    let log = p.output();
    assert!(log.contains("reach-ddpg-s1 failed"), "{log}");
    assert!(log.contains("1 cell(s) failed: reach-ddpg-s1"), "{log}");
    assert!(
        eval_of(&out.join("reach-ddpg-s0")).is_some(),
        "the good cell still ran: {log}"
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).expect("sweep.json"))
            .expect("json");
    assert_eq!(manifest["cells"][0]["state"], "done", "{manifest}");
    assert_eq!(manifest["cells"][1]["state"], "failed", "{manifest}");
    assert_eq!(manifest["cells"][2], earlier_cell, "{manifest}");
    assert_eq!(
        manifest["cells"].as_array().map(Vec::len),
        Some(3),
        "{manifest}"
    );
    assert_eq!(
        manifest["more_commands"],
        serde_json::json!([earlier_command]),
        "{manifest}"
    );
    assert!(
        manifest["cells"][1]["error"]
            .as_str()
            .is_some_and(|e| e.contains("sweep-train.log")),
        "{manifest}"
    );

    // The same cell asked for with other settings: the run there is not taken for it (neither
    // reported as done nor retrained), and the error names the field.
    let done = std::fs::read(out.join("reach-ddpg-s0").join("eval.json")).expect("eval.json");
    let mut args: Vec<&str> = GRID.to_vec();
    args[4] = "ddpg";
    args[6] = "0";
    args[12] = "episodes_per_epoch=3";
    args.extend(["--out", o]);
    let mut p = Proc::spawn(&args, out.join("sweep-other.log"));
    let status = p
        .wait_for(Duration::from_secs(120))
        .expect("sweep finishes");
    let log = p.output();
    assert!(!status.success(), "{log}");
    assert!(
        log.contains("reach-ddpg-s0 failed") && log.contains("episodes_per_epoch: 2, 3"),
        "{log}"
    );
    assert_eq!(
        std::fs::read(out.join("reach-ddpg-s0").join("eval.json")).expect("eval.json"),
        done
    );
    let _ = std::fs::remove_dir_all(&out);
}
