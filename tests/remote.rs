//! Actors reaching the learner over gRPC: across real network namespaces (separate hosts with their
//! own addresses), and through a learner crash and restart with nothing lost or stored twice.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use fetchrl_tests::{fetchrl_bin, free_port, metrics, run_dir, write_config, Proc};

const TINY: &[&str] = &[
    "episodes_per_epoch=6",
    "updates_per_episode=10",
    "eval_episodes=3",
    "agent.batch_size=64",
    "agent.hidden=[64, 64]",
    "agent.threads=1",
    "checkpoint_every=1",
];

fn status_json(addr: &str, token: Option<&str>) -> Option<serde_json::Value> {
    let mut cmd = Command::new(fetchrl_bin());
    cmd.args(["status", "--addr", addr, "--json"])
        .env_remove("FETCHRL_TOKEN");
    if let Some(t) = token {
        cmd.env("FETCHRL_TOKEN", t);
    }
    let out = cmd.output().ok()?;
    out.status
        .success()
        .then(|| serde_json::from_slice(&out.stdout).ok())
        .flatten()
}

fn wait_status(
    addr: &str,
    token: Option<&str>,
    limit: Duration,
    mut pred: impl FnMut(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + limit;
    let mut last = None;
    while Instant::now() < deadline {
        if let Some(s) = status_json(addr, token) {
            if pred(&s) {
                return s;
            }
            last = Some(s);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    panic!("status condition not met within {limit:?}; last {last:?}");
}

fn learner(dir: &Path, extra: &[&str], log: &str, token: Option<&str>) -> Proc {
    let f = std::fs::File::create(dir.join(log)).unwrap();
    let mut cmd = Command::new(fetchrl_bin());
    cmd.args(["learner", "--run-dir", dir.to_str().unwrap()])
        .args(extra)
        .env_remove("FETCHRL_TOKEN");
    if let Some(t) = token {
        cmd.env("FETCHRL_TOKEN", t);
    }
    let child = cmd
        .stdout(f.try_clone().unwrap())
        .stderr(f)
        .spawn()
        .unwrap();
    Proc {
        child,
        log: dir.join(log),
    }
}

#[test]
fn a_grpc_actor_survives_a_learner_crash_and_restart() {
    let dir = run_dir("remote-restart");
    let port = free_port();
    let bind = format!("grpc.bind=127.0.0.1:{port}");
    let mut sets = TINY.to_vec();
    sets.push(&bind);
    sets.push("epochs=400");
    write_config(&dir, "reach", "ddpg", &sets);
    let d = dir.to_str().unwrap();
    let addr = format!("127.0.0.1:{port}");
    let url = format!("http://{addr}");
    let l1 = learner(&dir, &[], "learner-1.log", None);
    let _evaluator = Proc::spawn(&["evaluator", "--run-dir", d], dir.join("evaluator.log"));
    let mut actor = Proc::spawn(
        &[
            "actor",
            "--run-dir",
            d,
            "--actor-id",
            "3",
            "--learner",
            &url,
        ],
        dir.join("actor.log"),
    );
    let s = wait_status(&addr, None, Duration::from_secs(60), |s| {
        s["epoch"].as_u64().unwrap_or(0) >= 2
    });
    assert_eq!(s["actors"][0]["transport"], "grpc", "{s}");
    let before_crash = s["weight_version"].as_u64().unwrap();
    // The learner crashes (no goodbye to the actor), then comes back from its checkpoint.
    l1.signal(libc::SIGKILL);
    drop(l1);
    std::thread::sleep(Duration::from_millis(500));
    let mut l2 = learner(&dir, &["--resume"], "learner-2.log", None);
    let resumed = wait_status(&addr, None, Duration::from_secs(60), |_| true);
    let start = resumed["episodes"].as_u64().unwrap();
    let s = wait_status(&addr, None, Duration::from_secs(90), |s| {
        s["episodes"].as_u64().unwrap() >= start + 12
    });
    assert_eq!(s["rejected"], 0, "{s}");
    assert_eq!(
        s["dropped"], 0,
        "no sequence gaps: nothing lost across the restart"
    );
    assert_eq!(s["actors"][0]["transport"], "grpc");
    // The learner's books survive the restart: its count of stored episodes (restored from the
    // checkpoint) is the sum over actors (restored with it), and every sequence number the actor
    // used is stored or counted as lost when the learner died.
    let a = &s["actors"][0];
    let n = |v: &serde_json::Value| v.as_u64().unwrap();
    assert_eq!(n(&s["episodes"]), n(&a["episodes"]), "{s}");
    assert_eq!(
        n(&a["sequences"]),
        n(&a["episodes"]) + n(&a["lost_in_restart"]) + n(&a["dropped"]),
        "{s}"
    );
    // Graceful stop: the actor hears it over the weights stream and exits.
    let out = Command::new(fetchrl_bin())
        .args(["status", "--addr", &addr, "--stop"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(
        l2.wait_for(Duration::from_secs(30))
            .expect("learner exits")
            .success(),
        "{}",
        l2.output()
    );
    assert!(
        actor
            .wait_for(Duration::from_secs(30))
            .expect("actor exits")
            .success(),
        "{}",
        actor.output()
    );
    let log = actor.output();
    assert!(log.contains("over grpc"), "{log}");
    let attempts: u64 = log
        .split("link: ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(attempts >= 2, "the actor must have reconnected: {log}");
    // The restarted learner's weights are newer than any the actor held, so it took them.
    let (version, older) = fetchrl_tests::weights_at_exit(&log).expect("actor exit line");
    assert_eq!(older, 0, "weight versions went backwards: {log}");
    assert!(version > before_crash, "{version} ≤ {before_crash}: {log}");
}

/// A network namespace with a veth pair to this host, removed on drop.
struct Host {
    name: String,
    host_if: String,
}

impl Host {
    fn new(name: &str, subnet: u8) -> Host {
        let run = |args: &[&str]| {
            let st = Command::new("ip")
                .args(args)
                .status()
                .expect("ip (iproute2) is needed");
            assert!(st.success(), "ip {args:?} failed (these tests need root)");
        };
        let host_if = format!("{name}-h");
        let ns_if = format!("{name}-n");
        let _ = Command::new("ip").args(["netns", "del", name]).status();
        let _ = Command::new("ip").args(["link", "del", &host_if]).status();
        run(&["netns", "add", name]);
        run(&[
            "link", "add", &host_if, "type", "veth", "peer", "name", &ns_if,
        ]);
        run(&["link", "set", &ns_if, "netns", name]);
        run(&[
            "addr",
            "add",
            &format!("10.213.{subnet}.1/24"),
            "dev",
            &host_if,
        ]);
        run(&["link", "set", &host_if, "up"]);
        run(&[
            "netns",
            "exec",
            name,
            "ip",
            "addr",
            "add",
            &format!("10.213.{subnet}.2/24"),
            "dev",
            &ns_if,
        ]);
        run(&["netns", "exec", name, "ip", "link", "set", &ns_if, "up"]);
        run(&["netns", "exec", name, "ip", "link", "set", "lo", "up"]);
        run(&[
            "netns",
            "exec",
            name,
            "ip",
            "route",
            "add",
            "default",
            "via",
            &format!("10.213.{subnet}.1"),
        ]);
        Host {
            name: name.to_string(),
            host_if,
        }
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["link", "del", &self.host_if])
            .status();
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .status();
    }
}

#[test]
fn actors_on_two_other_hosts_train_with_the_learner_over_grpc() {
    let id = std::process::id() % 1000;
    let a = Host::new(&format!("frl{id}a"), 61);
    let b = Host::new(&format!("frl{id}b"), 62);
    let dir = run_dir("netns");
    let port = free_port();
    // The learner listens on this host's side of host a's link; host b routes to it through us.
    let bind = format!("grpc.bind=10.213.61.1:{port}");
    let mut sets = TINY.to_vec();
    sets.push(&bind);
    sets.push("epochs=4");
    write_config(&dir, "reach", "ddpg", &sets);
    let d = dir.to_str().unwrap();
    let token = "netns-test-token";
    // Without a token the learner refuses a non-loopback bind.
    let mut refused = learner(&dir, &[], "learner-refused.log", None);
    assert!(!refused
        .wait_for(Duration::from_secs(20))
        .expect("exits")
        .success());
    assert!(refused.output().contains("without a token"));
    let mut l = learner(&dir, &[], "learner.log", Some(token));
    let addr = format!("10.213.61.1:{port}");
    let url = format!("http://{addr}");
    wait_status(&addr, Some(token), Duration::from_secs(30), |_| true);
    let _evaluator = Proc::spawn(&["evaluator", "--run-dir", d], dir.join("evaluator.log"));
    let exe = fetchrl_bin();
    let exe = exe.to_str().unwrap();
    let remote_actor = |host: &Host, id: &str| {
        let log = dir.join(format!("actor-{id}.log"));
        let f = std::fs::File::create(&log).unwrap();
        let child = Command::new("ip")
            .args([
                "netns",
                "exec",
                &host.name,
                exe,
                "actor",
                "--run-dir",
                d,
                "--actor-id",
                id,
                "--learner",
                &url,
            ])
            .env("FETCHRL_TOKEN", token)
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap();
        Proc { child, log }
    };
    let mut actors = [remote_actor(&a, "1"), remote_actor(&b, "2")];
    let done = l
        .wait_for(Duration::from_secs(180))
        .expect("the learner finishes");
    assert!(done.success(), "{}", l.output());
    for p in actors.iter_mut() {
        assert!(
            p.wait_for(Duration::from_secs(30))
                .expect("actor exits")
                .success(),
            "{}",
            p.output()
        );
        let out = p.output();
        let sent = fetchrl_tests::episodes_sent(&out);
        assert!(
            sent > 0,
            "an actor in another namespace delivered nothing: {out}"
        );
    }
    let m = metrics(&dir);
    assert_eq!(m.len(), 4, "{m:?}");
    assert_eq!(m[3]["episodes"], 24);
    assert!(l.output().contains("0 episodes refused"), "{}", l.output());
}

/// The orchestrated path (compose, Kubernetes): the learner resolves and writes its own config
/// (`--init`), and an actor with an empty run directory gets it over gRPC (`GetRunConfig`). Health
/// answers without the token; everything else still needs it.
#[test]
fn an_initialised_learner_serves_its_config_to_an_actor_with_nothing() {
    let dir = run_dir("init-learner");
    let actor_dir = run_dir("init-actor");
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let token = "init-test-token";
    let token_file = actor_dir.join("token");
    std::fs::write(&token_file, token).unwrap();
    let mut args: Vec<String> = [
        "--init",
        "--task",
        "reach",
        "--algo",
        "ddpg",
        "--preset",
        "baselines",
        "--epochs",
        "3",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for s in TINY {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    args.extend(["--set".into(), format!("grpc.bind={addr}")]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut l = learner(&dir, &args, "learner.log", Some(token));
    let d = dir.to_str().unwrap();
    let evaluator = Proc::spawn(
        &["evaluator", "--run-dir", d, "--wait-config-s", "30"],
        dir.join("evaluator.log"),
    );

    // Health without a token; status without one is refused.
    let deadline = Instant::now() + Duration::from_secs(30);
    let healthy = loop {
        let out = Command::new(fetchrl_bin())
            .args(["status", "--health", "--addr", &addr])
            .env_remove("FETCHRL_TOKEN")
            .output()
            .unwrap();
        if out.status.success() || Instant::now() > deadline {
            break out;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(healthy.status.success(), "{}", l.output());
    assert!(
        status_json(&addr, None).is_none(),
        "status without the token must be refused"
    );

    let mut actor = Proc::spawn(
        &[
            "actor",
            "--run-dir",
            actor_dir.to_str().unwrap(),
            "--learner",
            &format!("http://{addr}"),
            "--token-file",
            token_file.to_str().unwrap(),
            "--wait-config-s",
            "30",
        ],
        actor_dir.join("actor.log"),
    );
    let s = wait_status(&addr, Some(token), Duration::from_secs(60), |s| {
        s["episodes"].as_u64().unwrap_or(0) > 0
    });
    assert_eq!(s["actors"][0]["transport"], "grpc", "{s}");
    // The learner waits for the evaluator's verdict on its last epoch, so an evaluator that never
    // heard the run shows up here: both logs say which.
    let ended = l.wait_for(Duration::from_secs(120));
    assert!(
        ended.is_some_and(|e| e.success()),
        "the learner finishes its 3 epochs ({ended:?})\nlearner:\n{}\nevaluator:\n{}",
        l.output(),
        evaluator.output()
    );
    assert!(
        actor
            .wait_for(Duration::from_secs(30))
            .expect("the actor leaves a finished run")
            .success(),
        "{}",
        actor.output()
    );
    let served = std::fs::read_to_string(actor_dir.join("config.toml")).unwrap();
    let written = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert_eq!(served, written, "the actor runs the learner's config");
    let cfg = learner::TrainConfig::from_toml(&written).unwrap();
    assert_eq!((cfg.epochs, cfg.episodes_per_epoch), (3, 6));
    assert_eq!(metrics(&dir).len(), 3);
}
