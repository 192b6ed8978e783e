//! `fetchrl plot`: one line per run with its label, axes from the data, and a clear error for a
//! malformed metrics file.

use std::process::Command;

fn dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("fetchrl-plot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_run(path: &std::path::Path, success: &[f64]) {
    std::fs::create_dir_all(path).unwrap();
    let lines: Vec<String> = success
        .iter()
        .enumerate()
        .map(|(i, s)| {
            format!(
                r#"{{"epoch":{},"success_rate":{s},"mean_final_distance":0.1,"env_steps":{},"episodes":1,"updates":1,"wall_s":{},"critic_loss":0.1,"actor_loss":0.1,"q_mean":-1.0,"alpha":null}}"#,
                i + 1,
                2500 * (i + 1),
                7.5 * (i + 1) as f64
            )
        })
        .collect();
    std::fs::write(path.join("metrics.jsonl"), lines.join("\n") + "\n").unwrap();
}

#[test]
fn plots_one_line_per_run_and_refuses_bad_metrics() {
    let root = dir("ok");
    write_run(&root.join("push-ddpg"), &[0.0, 0.1, 0.5, 0.9]);
    write_run(&root.join("push-td3"), &[0.0, 0.0, 0.2, 0.4, 0.8, 1.0]);
    let svg = root.join("curves.svg");
    let out = Command::new(env!("CARGO_BIN_EXE_fetchrl"))
        .args(["plot", "--smooth", "2", "--out"])
        .arg(&svg)
        .arg(root.join("push-ddpg"))
        .arg(root.join("push-td3"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    // Both runs in the legend, the x axis running to the longest run's last epoch.
    assert!(
        text.contains("\npush-ddpg\n") && text.contains("\npush-td3\n"),
        "legend labels"
    );
    assert!(text.contains("\n6.0\n"), "x axis to epoch 6");
    assert!(text.matches("<polyline").count() >= 2, "one line per run");

    let bad = root.join("bad");
    write_run(&bad, &[0.5]);
    let good_line = std::fs::read_to_string(bad.join("metrics.jsonl")).unwrap();
    std::fs::write(bad.join("metrics.jsonl"), good_line + "not json\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_fetchrl"))
        .args(["plot", "--out"])
        .arg(root.join("bad.svg"))
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("bad/metrics.jsonl:2: "), "{err}");
    assert!(
        !root.join("bad.svg").exists(),
        "nothing drawn from bad input"
    );
    let _ = std::fs::remove_dir_all(&root);
}
