//! A process killed while it writes a checkpoint (SIGKILL, the worst case of a SIGTERM that
//! arrives mid-write, a node lost) leaves the previous or the new checkpoint, never a broken
//! one: after each kill a fresh `fetchrl eval` restores what is there.

use std::time::{Duration, Instant};

use fetchrl_tests::{fetchrl_bin, run_dir, Proc};

fn epoch_of(run: &std::path::Path) -> u64 {
    let text = std::fs::read_to_string(run.join("checkpoint/state.json")).expect("state.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("state.json is JSON");
    v["counters"]["epoch"].as_u64().expect("epoch")
}

#[test]
fn a_checkpoint_killed_mid_write_leaves_the_old_or_the_new_one() {
    let run = run_dir("ckpt-kill");
    let path = run.to_str().expect("utf-8").to_string();
    let mut mid_write = 0;
    for round in 0..10u64 {
        let log = run.join(format!("loop-{round}.log"));
        let mut p = Proc::spawn(
            &[
                "dev",
                "checkpoint-loop",
                "--run-dir",
                &path,
                "--saves",
                "1000000",
            ],
            log,
        );
        let deadline = Instant::now() + Duration::from_secs(300);
        while !p.output().contains("saved 2\n") {
            assert!(Instant::now() < deadline, "no checkpoints: {}", p.output());
            assert!(
                p.child.try_wait().expect("wait").is_none(),
                "{}",
                p.output()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        // Spread over a save's length: some kills land inside one.
        std::thread::sleep(Duration::from_millis(round * 7 % 40));
        p.signal(libc::SIGKILL);
        p.wait_for(Duration::from_secs(30)).expect("killed");
        if run.join("checkpoint.tmp").exists() {
            mid_write += 1;
        }
        let eval = std::process::Command::new(fetchrl_bin())
            .args(["eval", "--episodes", "1", "--checkpoint", &path])
            .output()
            .expect("eval");
        assert!(
            eval.status.success(),
            "round {round}: the checkpoint left does not restore: {}",
            String::from_utf8_lossy(&eval.stderr)
        );
        assert!(epoch_of(&run) >= 1);
    }
    eprintln!("{mid_write} of 10 kills left a half-written checkpoint.tmp beside the whole one");
    let _ = std::fs::remove_dir_all(&run);
}
