//! The iceoryx2 transport inside one process: no episode lost when the learner's queue is full,
//! last-value weights for late subscribers, and two runs kept apart.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use transport::{Ipc, IpcConfig};

fn cfg(run_id: u64) -> IpcConfig {
    IpcConfig {
        run_id,
        max_actors: 4,
        episode_queue: 4,
        episode_bytes: 64,
        weights_bytes: 1024,
    }
}

fn unique_run() -> u64 {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    t ^ (std::process::id() as u64) << 32
}

#[test]
fn a_full_queue_throttles_the_sender_and_loses_nothing() {
    let run = unique_run();
    let learner = Ipc::open("test-learner", cfg(run)).unwrap();
    let rx = learner.episode_receiver().unwrap();
    let shutdown = Arc::new(AtomicBool::new(false));
    let sender = std::thread::spawn({
        let shutdown = shutdown.clone();
        move || {
            let actor = Ipc::open("test-actor", cfg(run)).unwrap();
            let tx = actor.episode_sender(shutdown).unwrap();
            for i in 0u32..40 {
                tx.send(&i.to_le_bytes()).unwrap();
            }
            tx.throttled_ms()
        }
    });
    // Let the queue (4 slots) fill and the sender wait before draining.
    std::thread::sleep(Duration::from_millis(300));
    let mut got = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while got.len() < 40 && std::time::Instant::now() < deadline {
        if !rx
            .receive(|b| got.push(u32::from_le_bytes(b.try_into().unwrap())))
            .unwrap()
        {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let throttled = sender.join().unwrap();
    assert_eq!(got, (0..40).collect::<Vec<_>>(), "every record, in order");
    assert!(
        throttled > 0,
        "the sender must have waited on the full queue"
    );
}

#[test]
fn late_weight_subscribers_get_the_current_value_at_once() {
    let run = unique_run() ^ 1;
    let learner = Ipc::open("test-learner2", cfg(run)).unwrap();
    let publisher = learner.weights_publisher().unwrap();
    for v in 1u64..=3 {
        publisher.publish(&v.to_le_bytes()).unwrap();
    }
    let actor = Ipc::open("test-actor2", cfg(run)).unwrap();
    let sub = actor.weights_subscriber().unwrap();
    let mut latest = None;
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while latest.is_none() && std::time::Instant::now() < deadline {
        publisher.update_connections().unwrap();
        sub.receive_latest(|b| latest = Some(u64::from_le_bytes(b.try_into().unwrap())))
            .unwrap();
    }
    assert_eq!(latest, Some(3));
    publisher.publish(&4u64.to_le_bytes()).unwrap();
    publisher.publish(&5u64.to_le_bytes()).unwrap();
    let mut next = None;
    sub.receive_latest(|b| next = Some(u64::from_le_bytes(b.try_into().unwrap())))
        .unwrap();
    assert_eq!(next, Some(5), "only the newest matters");
}

#[test]
fn two_runs_on_one_host_stay_apart() {
    let (a, b) = (unique_run() ^ 2, unique_run() ^ 3);
    let la = Ipc::open("run-a", cfg(a)).unwrap();
    let lb = Ipc::open("run-b", cfg(b)).unwrap();
    let (ra, rb) = (
        la.episode_receiver().unwrap(),
        lb.episode_receiver().unwrap(),
    );
    let shutdown = Arc::new(AtomicBool::new(false));
    let ta = la.episode_sender(shutdown.clone()).unwrap();
    ta.send(b"for-a").unwrap();
    let mut seen_a = Vec::new();
    ra.receive(|x| seen_a.extend_from_slice(x)).unwrap();
    assert_eq!(seen_a, b"for-a");
    assert!(
        !rb.receive(|_| {}).unwrap(),
        "run b must see nothing of run a"
    );
}

/// Two actors that always have an episode ready must both be served: a plain subscriber would
/// hand out the first publisher's queue whenever it is non-empty.
#[test]
fn the_inbox_serves_every_actor_in_turn() {
    let run = unique_run();
    let learner = Ipc::open("test-learner-fair", cfg(run)).unwrap();
    let mut inbox = transport::ipc::Inbox::new(learner.episode_receiver().unwrap());
    let shutdown = Arc::new(AtomicBool::new(false));
    let senders: Vec<_> = (0u32..2)
        .map(|actor| {
            let shutdown = shutdown.clone();
            std::thread::spawn(move || {
                let node = Ipc::open(&format!("test-actor-fair-{actor}"), cfg(run)).unwrap();
                let tx = node.episode_sender(shutdown).unwrap();
                // Until the learner shuts the run down: always an episode waiting.
                while tx.send(&actor.to_le_bytes()).is_ok() {}
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut per_actor = [0usize; 2];
    let mut taken = 0;
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while taken < 200 && std::time::Instant::now() < deadline {
        let got = inbox
            .receive(|b| per_actor[u32::from_le_bytes(b.try_into().unwrap()) as usize] += 1)
            .unwrap();
        if got {
            taken += 1;
            // A learner's update between episodes: the queues refill meanwhile.
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    shutdown.store(true, std::sync::atomic::Ordering::Relaxed);
    for s in senders {
        s.join().unwrap();
    }
    assert_eq!(taken, 200);
    assert!(
        per_actor.iter().all(|&n| n >= 60),
        "both actors served, roughly equally: {per_actor:?}"
    );
}

/// Regression (issue 11): an actor died with `iceoryx2 receive: ExceedsMaxBorrows` when a record
/// arrived while `receive_latest` still held the one before (on a busy machine, a new weights
/// record landing between its two receives). A queue holding several records reaches that state
/// without depending on timing: the evaluator's epoch-weights queue keeps 8.
#[test]
fn receive_latest_survives_more_than_one_pending_record() {
    let run = unique_run() ^ 4;
    let learner = Ipc::open("test-learner-borrow", cfg(run)).unwrap();
    let evaluator = Ipc::open("test-evaluator-borrow", cfg(run)).unwrap();
    let epochs = learner.epoch_weights_publisher().unwrap();
    let sub = evaluator.epoch_weights_subscriber().unwrap();
    epochs.update_connections().unwrap();
    for v in 10u64..14 {
        epochs.publish(&v.to_le_bytes()).unwrap();
    }
    let mut newest = None;
    let got = sub
        .receive_latest(|b| newest = Some(u64::from_le_bytes(b.try_into().unwrap())))
        .expect("four pending records must not exceed the borrow limit");
    assert!(got);
    assert_eq!(newest, Some(13), "the newest of the queue");
    assert!(
        !sub.receive_latest(|_| {}).unwrap(),
        "the older ones were skipped, not left queued"
    );
}

/// Regression (issue 11): a process SIGKILLed while iceoryx2 was writing one of its node's files
/// (created owner read-write, made read-only once complete) left a node that no later process's
/// dead-node cleanup removed, since iceoryx2's listings skip files still being written. The
/// child reaches that state without timing: it opens a service, puts its service tag back to the
/// mode of a file being written, and waits to be killed.
#[test]
fn a_node_killed_while_writing_its_files_is_cleaned_up() {
    let run = unique_run() ^ 5;
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "node_killed_mid_write_child",
            "--exact",
            "--ignored",
            "--nocapture",
        ])
        .env(CHILD_RUN, run.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let dir = stdout
        .lines()
        .map_while(Result::ok)
        .find_map(|line| line.strip_prefix("node-dir ").map(PathBuf::from))
        .expect("the child reports its node's directory");
    child.kill().unwrap();
    child.wait().unwrap();

    // The other tests of this binary open and drop nodes at the same time, and each of those
    // cleans dead nodes too; iceoryx2 skips a dead node while another thread of the process is
    // cleaning one (its `IN_CLEANUP_SECTION`), so one open may return with the directory half
    // removed by a neighbour, or left by a neighbour that listed it before the half-written tag
    // was completed and gave up. The condition is that some cleanup removes it: each try opens a
    // cleaner of its own, and without the fix none ever does.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while dir.exists() && std::time::Instant::now() < deadline {
        let _cleaner = Ipc::open("test-cleaner-half-written", cfg(run)).unwrap();
        if dir.exists() {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let left: Vec<_> = std::fs::read_dir(&dir)
        .map(|d| d.flatten().map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(!dir.exists(), "the dead node's directory is left: {left:?}");
}

const CHILD_RUN: &str = "FETCHRL_TEST_HALF_WRITTEN_RUN";

#[test]
#[ignore = "the child process of a_node_killed_while_writing_its_files_is_cleaned_up"]
fn node_killed_mid_write_child() {
    use std::os::unix::fs::PermissionsExt;
    let run: u64 = std::env::var(CHILD_RUN).unwrap().parse().unwrap();
    let ipc = Ipc::open("test-half-written", cfg(run)).unwrap();
    let _episodes = ipc.episode_receiver().unwrap();
    let dir = ipc.node_dir();
    let mut tags = 0;
    for entry in std::fs::read_dir(&dir).unwrap().flatten() {
        if entry.file_name().to_string_lossy().ends_with("service_tag") {
            std::fs::set_permissions(entry.path(), std::fs::Permissions::from_mode(0o600)).unwrap();
            tags += 1;
        }
    }
    assert!(tags > 0, "a service tag in {dir:?}");
    println!("node-dir {}", dir.display());
    loop {
        std::thread::sleep(Duration::from_secs(3600));
    }
}
