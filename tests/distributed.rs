//! Learner, actors and evaluator as real processes over iceoryx2 on this host.

use std::time::Duration;

use fetchrl_tests::{metrics, run_dir, write_config, Proc, StatusWatch};
use learner::serve::ipc_config;
use transport::Ipc;

/// Small nets and short epochs: each epoch takes about a second.
const TINY: &[&str] = &[
    "episodes_per_epoch=6",
    "updates_per_episode=10",
    "eval_episodes=3",
    "agent.batch_size=64",
    "agent.hidden=[64, 64]",
    "agent.threads=1",
    "agent.target_update_every=10",
    "grpc.bind=127.0.0.1:0",
];

/// The learner's gRPC status (its address from `grpc.addr`): per-actor episode counts, which the
/// shared-memory status does not carry.
struct StatusClient(grpc::Client);

impl StatusClient {
    fn new(dir: &std::path::Path) -> StatusClient {
        let addr = std::fs::read_to_string(dir.join("grpc.addr")).expect("grpc.addr");
        StatusClient(grpc::Client::connect(addr.trim(), None).expect("gRPC status"))
    }

    /// Episodes the learner has stored from actor `id`, over all its lives.
    fn episodes_of(&mut self, id: u32) -> u64 {
        let s = self.0.status().expect("status");
        s.actors
            .iter()
            .find(|a| a.id == id)
            .map_or(0, |a| a.episodes)
    }

    fn wait_for_episodes_of(&mut self, id: u32, at_least: u64, limit: Duration) {
        let deadline = std::time::Instant::now() + limit;
        let mut seen = 0;
        while std::time::Instant::now() < deadline {
            seen = self.episodes_of(id);
            if seen >= at_least {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("actor {id}: {seen} episodes stored, not {at_least}, within {limit:?}");
    }
}

fn role(dir: &std::path::Path, run_hex: &str, role: &str, extra: &[&str], log: &str) -> Proc {
    let d = dir.to_str().unwrap();
    let mut args = vec![role, "--run-dir", d, "--run-id", run_hex];
    args.extend_from_slice(extra);
    Proc::spawn(&args, dir.join(log))
}

#[test]
fn two_actors_learner_and_evaluator_solve_reach() {
    let dir = run_dir("reach2");
    let d = dir.to_str().unwrap();
    let mut train = Proc::spawn(
        &[
            "train",
            "--task",
            "reach",
            "--algo",
            "ddpg",
            "--preset",
            "baselines",
            "--epochs",
            "3",
            "--seed",
            "3",
            "--set",
            "episodes_per_epoch=20",
            "--set",
            "eval_episodes=20",
            "--set",
            "grpc.bind=127.0.0.1:0",
            "--actors",
            "2",
            "--out",
            d,
            "--quiet",
        ],
        dir.join("train.log"),
    );
    // Generous: alone on 2 cores of a Skylake-SP the three epochs took 72 s; beside two other
    // training runs they took 77 and 89 s each, and a 240-s deadline ended the run in epoch 3.
    let status = train
        .wait_for(Duration::from_secs(900))
        .expect("train finishes");
    assert!(status.success(), "{}", train.output());
    let m = metrics(&dir);
    assert_eq!(m.len(), 3, "{m:?}");
    assert_eq!(
        m[1]["updates"], 1600,
        "the replay ratio holds whatever the actor count"
    );
    assert_eq!(m[1]["episodes"], 40);
    // Solved as the project defines it: one epoch's weights at >= 0.9 over 100 test episodes. A
    // 20-episode test of the last epoch is too noisy to assert on (0.80 seen after 0.99 over 100 an
    // epoch earlier): with two actors the episodes' order, and so the learning, is not repeatable.
    // Of 16 runs (15 by hand, one in CI), epoch 1's test reached 0.9 in 3 and epoch 2's in 15: three
    // epochs give the check three chances.
    let solved = m
        .iter()
        .find(|e| e["solve"]["solved"].as_bool() == Some(true));
    let check = solved.map(|e| &e["solve"]);
    assert!(
        check.is_some_and(|c| c["episodes"] == 100 && c["success_rate"].as_f64() >= Some(0.9)),
        "Reach with 2 actors not solved in 3 epochs: {m:?}\n{}",
        train.output()
    );
    // Both actors delivered episodes.
    for i in 0..2 {
        let log = std::fs::read_to_string(dir.join(format!("logs/actor-{i}.log"))).unwrap();
        let episodes = fetchrl_tests::episodes_sent(&log);
        assert!(episodes > 0, "actor {i} sent nothing: {log}");
    }
}

#[test]
fn a_killed_actor_leaves_training_going_and_a_restarted_one_rejoins() {
    let dir = run_dir("kill");
    let mut sets = TINY.to_vec();
    sets.push("epochs=60");
    let cfg = write_config(&dir, "reach", "ddpg", &sets);
    let run_id = 0x7e57_0000_0000_0001u64 ^ u64::from(std::process::id());
    let hex = format!("{run_id:016x}");
    let watch = StatusWatch::new(&cfg, run_id);
    let mut learner = role(&dir, &hex, "learner", &[], "learner.log");
    let _evaluator = role(&dir, &hex, "evaluator", &[], "evaluator.log");
    let a0 = role(&dir, &hex, "actor", &["--actor-id", "0"], "actor-0.log");
    let _a1 = role(&dir, &hex, "actor", &["--actor-id", "1"], "actor-1.log");
    let s = watch.wait_until(Duration::from_secs(60), |s| s.epoch >= 2);
    a0.signal(libc::SIGKILL);
    // Training goes on with actor 1 alone.
    let after_kill = watch.wait_until(Duration::from_secs(60), |t| t.epoch >= s.epoch + 3);
    assert_eq!(after_kill.rejected, 0);
    // A restarted actor 0 gets the current weights at once and delivers again. Waited on by its
    // own count at the learner (gRPC status, per actor id): the run's total grows with actor 1
    // alone, so a slow start on a busy machine once let the total pass with none from actor 0.
    let mut status = StatusClient::new(&dir);
    let killed_had = status.episodes_of(0);
    let mut a0b = role(&dir, &hex, "actor", &["--actor-id", "0"], "actor-0b.log");
    status.wait_for_episodes_of(0, killed_had + 3, Duration::from_secs(120));
    a0b.signal(libc::SIGTERM);
    assert!(
        a0b.wait_for(Duration::from_secs(20))
            .expect("actor exits on SIGTERM")
            .success(),
        "{}",
        a0b.output()
    );
    let out = a0b.output();
    let episodes = fetchrl_tests::episodes_sent(&out);
    assert!(episodes > 0, "the restarted actor delivered nothing: {out}");
    learner.signal(libc::SIGTERM);
    assert!(
        learner
            .wait_for(Duration::from_secs(30))
            .expect("learner exits")
            .success(),
        "{}",
        learner.output()
    );
}

#[test]
fn a_malformed_episode_is_refused_and_counted_without_stopping_the_learner() {
    let dir = run_dir("malformed");
    let mut sets = TINY.to_vec();
    sets.push("epochs=3");
    let cfg = write_config(&dir, "push", "td3", &sets);
    let run_id = 0x0bad_0000_0000_0002u64 ^ u64::from(std::process::id());
    let hex = format!("{run_id:016x}");
    let watch = StatusWatch::new(&cfg, run_id);
    let mut learner = role(&dir, &hex, "learner", &[], "learner.log");
    let _evaluator = role(&dir, &hex, "evaluator", &[], "evaluator.log");
    watch.wait_until(Duration::from_secs(30), |_| true);
    // A rogue publisher on the run's episode service: garbage, a wrong version, a NaN episode.
    let ipc = Ipc::open("rogue", ipc_config(&cfg, run_id)).unwrap();
    let tx = ipc
        .episode_sender(std::sync::Arc::new(std::sync::atomic::AtomicBool::new(
            false,
        )))
        .unwrap();
    tx.send(b"definitely not an episode").unwrap();
    let mut wrong_version = vec![0u8; 64];
    wrong_version[..4].copy_from_slice(b"FRLE");
    wrong_version[4] = 99;
    tx.send(&wrong_version).unwrap();
    let s = watch.wait_until(Duration::from_secs(30), |s| s.rejected >= 2);
    assert_eq!(s.episodes, 0, "nothing refused may be stored");
    // The learner is alive and trains normally once a real actor joins.
    let _actor = role(&dir, &hex, "actor", &["--actor-id", "0"], "actor.log");
    let status = learner
        .wait_for(Duration::from_secs(120))
        .expect("learner finishes");
    assert!(status.success(), "{}", learner.output());
    let log = learner.output();
    assert!(
        log.contains("refused an episode") && log.contains("2 episodes refused"),
        "{log}"
    );
    assert_eq!(metrics(&dir).len(), 3);
}

#[test]
fn two_runs_on_one_host_stay_apart() {
    let (da, db) = (run_dir("apart-a"), run_dir("apart-b"));
    let mut sets = TINY.to_vec();
    sets.push("epochs=2");
    let mut sets_b = sets.clone();
    sets_b.push("episodes_per_epoch=4");
    let _ = write_config(&da, "reach", "ddpg", &sets);
    let _ = write_config(&db, "reach", "sac", &sets_b);
    // Distinct run directories give distinct default run ids.
    let spawn_all = |d: &std::path::Path| {
        let s = d.to_str().unwrap().to_string();
        vec![
            Proc::spawn(&["learner", "--run-dir", &s], d.join("learner.log")),
            Proc::spawn(&["evaluator", "--run-dir", &s], d.join("evaluator.log")),
            Proc::spawn(
                &["actor", "--run-dir", &s, "--actor-id", "0"],
                d.join("actor.log"),
            ),
        ]
    };
    let mut a = spawn_all(&da);
    let mut b = spawn_all(&db);
    for (procs, name) in [(&mut a, "a"), (&mut b, "b")] {
        let st = procs[0]
            .wait_for(Duration::from_secs(120))
            .expect("learner finishes");
        assert!(st.success(), "run {name}: {}", procs[0].output());
    }
    let (ma, mb) = (metrics(&da), metrics(&db));
    assert_eq!(ma.len(), 2);
    assert_eq!(mb.len(), 2);
    // Each learner ingested exactly its own run's episodes.
    assert_eq!(ma[1]["episodes"], 12);
    assert_eq!(mb[1]["episodes"], 8);
    assert!(
        mb[1]["alpha"].is_number() && ma[1]["alpha"].is_null(),
        "each run's evaluator saw its own weights"
    );
}

/// Without the launcher (as in compose), actors must leave by themselves when the run ends, even
/// those waiting on a full learner queue, and the learner must not wait for them.
#[test]
fn actors_started_by_hand_leave_a_finished_run_on_their_own() {
    let dir = run_dir("by-hand");
    let mut sets = TINY.to_vec();
    sets.push("epochs=3");
    write_config(&dir, "reach", "ddpg", &sets);
    let hex = "00000000feedbeef";
    let mut learner = role(&dir, hex, "learner", &[], "learner.log");
    let mut evaluator = role(&dir, hex, "evaluator", &[], "evaluator.log");
    let mut actors: Vec<Proc> = (0..2)
        .map(|i| role(&dir, hex, "actor", &[], &format!("actor-{i}.log")))
        .collect();
    for (name, p) in [("learner", &mut learner), ("evaluator", &mut evaluator)] {
        let st = p.wait_for(Duration::from_secs(120));
        assert!(
            st.is_some_and(|s| s.success()),
            "{name} did not finish: {}",
            p.output()
        );
    }
    for (i, a) in actors.iter_mut().enumerate() {
        let st = a.wait_for(Duration::from_secs(20));
        let log = a.output();
        assert!(
            st.is_some_and(|s| s.success()),
            "actor {i} did not leave: {log}"
        );
        assert!(log.contains("run finished"), "actor {i}: {log}");
        assert!(fetchrl_tests::episodes_sent(&log) > 0, "actor {i}: {log}");
    }
    assert_eq!(metrics(&dir).len(), 3);

    // Resuming the finished run: over at once, for every process.
    let mut again = [
        role(&dir, hex, "learner", &["--resume"], "learner-2.log"),
        role(&dir, hex, "evaluator", &[], "evaluator-2.log"),
        role(&dir, hex, "actor", &[], "actor-2.log"),
    ];
    for p in again.iter_mut() {
        let st = p.wait_for(Duration::from_secs(30));
        assert!(
            st.is_some_and(|s| s.success()),
            "a process of the resumed, finished run did not leave: {}",
            p.output()
        );
    }
    assert_eq!(metrics(&dir).len(), 3, "nothing trained or evaluated twice");
}

#[test]
fn a_second_local_run_takes_a_free_grpc_port_when_the_default_is_taken() {
    // Another run (here: this listener) holds the default port; if something else already holds
    // it, it is taken all the same.
    let _holder = std::net::TcpListener::bind("127.0.0.1:50051");
    let dir = run_dir("port");
    let d = dir.to_str().unwrap();
    let mut args = vec![
        "train",
        "--task",
        "reach",
        "--algo",
        "ddpg",
        "--preset",
        "baselines",
        "--epochs",
        "1",
        "--actors",
        "1",
        "--out",
        d,
        "--quiet",
    ];
    for s in TINY.iter().filter(|s| !s.starts_with("grpc.bind")) {
        args.extend(["--set", s]);
    }
    let mut train = Proc::spawn(&args, dir.join("train.log"));
    let status = train
        .wait_for(Duration::from_secs(120))
        .expect("train finishes");
    assert!(status.success(), "{}", train.output());
    // The learner decides when it binds (a check in the launcher would race with another run).
    let log = std::fs::read_to_string(dir.join("logs/learner.log")).unwrap();
    assert!(log.contains("gRPC port 127.0.0.1:50051 is in use"), "{log}");
    let addr = std::fs::read_to_string(dir.join("grpc.addr")).unwrap();
    let port: u16 = addr.trim().rsplit(':').next().unwrap().parse().unwrap();
    assert_ne!(port, 50051, "{addr}");
    assert!(
        log.contains(&format!("gRPC status on {}", addr.trim())),
        "{log}"
    );
    assert_eq!(metrics(&dir).len(), 1);
}

/// An evaluator that comes late (restarted, or slower than the learner) still scores every epoch:
/// the learner keeps each epoch's weights in the run directory's spool until it has them; the
/// shared-memory queue alone hands a new subscriber only the newest.
#[test]
fn an_evaluator_started_after_the_last_epoch_scores_every_epoch() {
    let dir = run_dir("late-eval");
    let mut sets = TINY.to_vec();
    // Every epoch wants a solve check (success ≥ 0) until one is done.
    sets.extend(["epochs=5", "solve.success=0.0", "solve.episodes=6"]);
    write_config(&dir, "reach", "ddpg", &sets);
    let run_id = 0x1a7e_0000_0000_0005u64 ^ u64::from(std::process::id());
    let hex = format!("{run_id:016x}");
    let mut learner = role(&dir, &hex, "learner", &[], "learner.log");
    let _actor = role(&dir, &hex, "actor", &["--actor-id", "0"], "actor.log");
    // The learner has ended its last epoch (its record is in the spool) and waits for the verdict.
    let last = dir.join("epochs/00000005.weights");
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while !last.is_file() {
        assert!(std::time::Instant::now() < deadline, "{}", learner.output());
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(metrics(&dir).is_empty());
    let mut evaluator = role(&dir, &hex, "evaluator", &[], "evaluator.log");
    assert!(
        learner
            .wait_for(Duration::from_secs(120))
            .expect("learner exits")
            .success(),
        "{}",
        learner.output()
    );
    evaluator
        .wait_for(Duration::from_secs(30))
        .expect("evaluator exits");
    let epochs: Vec<u64> = metrics(&dir)
        .iter()
        .filter_map(|l| l["epoch"].as_u64())
        .collect();
    assert_eq!(epochs, vec![1, 2, 3, 4, 5], "{}", evaluator.output());
    // An evaluator behind the learner checks nothing until it has caught up (a check would
    // put it further behind): only the last epoch has one.
    let checked: Vec<u64> = metrics(&dir)
        .iter()
        .filter(|l| l.get("solve").is_some())
        .filter_map(|l| l["epoch"].as_u64())
        .collect();
    assert_eq!(checked, vec![5]);
    let left = std::fs::read_dir(dir.join("epochs")).map_or(0, |d| d.count());
    assert_eq!(left, 0, "scored epochs leave the spool");
}
