//! A full disk while training: the run directory on a small tmpfs, filled after the first
//! checkpoint. The trainer says the checkpoint failed, keeps the previous one intact and usable,
//! keeps training, writes the metrics it held back once there is room, and finishes cleanly.
//! Needs root (mount); skipped otherwise, saying so.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use fetchrl_tests::{fetchrl_bin, metrics, Proc};

struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(name: &str, size: &str) -> Option<Tmpfs> {
        // SAFETY: geteuid(2) has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            eprintln!("disk-full test SKIPPED: needs root to mount a tmpfs");
            return None;
        }
        let dir = std::env::temp_dir().join(format!("fetchrl-it-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("mount point");
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .status()
            .expect("mount")
            .success();
        assert!(ok, "mount -t tmpfs failed");
        Some(Tmpfs(dir))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes until the file system is full.
fn fill(path: &Path) {
    use std::io::Write;
    let mut f = std::fs::File::create(path).expect("filler");
    for chunk in [1 << 20, 4096, 1] {
        let buf = vec![0u8; chunk];
        while f.write_all(&buf).and_then(|()| f.sync_all()).is_ok() {}
    }
}

fn wait_until(limit: Duration, what: &str, p: &mut Proc, mut cond: impl FnMut(&str) -> bool) {
    let deadline = Instant::now() + limit;
    loop {
        let log = p.output();
        if cond(&log) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{what}: not within {limit:?}\n{log}"
        );
        assert!(
            p.child.try_wait().expect("wait").is_none(),
            "{what}: trainer exited\n{log}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_full_disk_fails_a_checkpoint_but_not_the_run() {
    let Some(fs) = Tmpfs::mount("diskfull", "24m") else {
        return;
    };
    let run = fs.0.join("run");
    let epochs = 12;
    let mut p = Proc::spawn(
        &[
            "train",
            "--single-process",
            "--quiet",
            "--task",
            "reach",
            "--algo",
            "ddpg",
            "--preset",
            "baselines",
            "--epochs",
            &epochs.to_string(),
            "--set",
            "episodes_per_epoch=3",
            "--set",
            "updates_per_episode=2",
            "--set",
            "eval_episodes=2",
            "--set",
            "checkpoint_every=1",
            "--set",
            "agent.hidden=[64, 64]",
            "--set",
            "agent.batch_size=64",
            "--out",
            run.to_str().expect("utf-8"),
        ],
        std::env::temp_dir().join(format!("fetchrl-it-diskfull-{}.log", std::process::id())),
    );
    let state = learner::checkpoint::dir_of(&run).join("state.json");
    wait_until(
        Duration::from_secs(300),
        "the first checkpoint",
        &mut p,
        |_| state.exists(),
    );
    // Stopped while the disk fills, so the next checkpoint is the one that meets it full.
    p.signal(libc::SIGSTOP);
    let filler = fs.0.join("filler");
    fill(&filler);
    p.signal(libc::SIGCONT);
    wait_until(
        Duration::from_secs(300),
        "a failed checkpoint, said",
        &mut p,
        |log| {
            log.contains("checkpoint at epoch")
                && log.contains("failed")
                && log.contains("training goes on")
        },
    );
    p.signal(libc::SIGSTOP);
    // The previous checkpoint is whole: a new process restores it and tests the policy.
    let eval = Command::new(fetchrl_bin())
        .args(["eval", "--episodes", "2", "--checkpoint"])
        .arg(&run)
        .output()
        .expect("eval");
    assert!(
        eval.status.success(),
        "eval: {}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&eval.stdout).expect("eval prints JSON");
    assert!(v["epoch"].as_u64().is_some_and(|e| e >= 1), "{v}");
    assert!(
        !run.join("checkpoint.tmp").exists(),
        "the failed attempt's files were not removed"
    );
    std::fs::remove_file(&filler).expect("free the disk");
    p.signal(libc::SIGCONT);
    let status = p
        .wait_for(Duration::from_secs(600))
        .expect("the run finishes");
    assert!(status.success(), "{}", p.output());
    let epochs_logged: Vec<u64> = metrics(&run)
        .iter()
        .map(|m| m["epoch"].as_u64().expect("epoch"))
        .collect();
    assert_eq!(
        epochs_logged,
        (1..=epochs).collect::<Vec<u64>>(),
        "every epoch once, in order"
    );
    let cfg = learner::checkpoint::load_config(&run).expect("final checkpoint");
    assert_eq!(cfg.epochs, epochs as usize);
}
