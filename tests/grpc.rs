//! The learner's gRPC face from separate processes: `fetchrl status` during a run, checkpoint and
//! graceful stop, a checkpoint asked for over gRPC that a killed learner continues from, and the
//! token checks: the shared token, and the role tokens that each open only their own calls.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use fetchrl_tests::{fetchrl_bin, free_port, learner_books, run_dir, write_config, Proc};

const TINY: &[&str] = &[
    "episodes_per_epoch=6",
    "updates_per_episode=10",
    "eval_episodes=3",
    "agent.batch_size=64",
    "agent.hidden=[64, 64]",
    "agent.threads=1",
    "grpc.bind=127.0.0.1:0",
    "epochs=500",
];

fn status(dir: &Path, extra: &[&str], token: Option<&str>) -> std::process::Output {
    let mut cmd = Command::new(fetchrl_bin());
    cmd.args(["status", "--run-dir", dir.to_str().unwrap()])
        .args(extra)
        .env_remove("FETCHRL_TOKEN");
    if let Some(t) = token {
        cmd.env("FETCHRL_TOKEN", t);
    }
    cmd.output().expect("run fetchrl status")
}

fn wait_for_addr(dir: &Path) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !dir.join("grpc.addr").is_file() {
        assert!(
            Instant::now() < deadline,
            "the learner never wrote grpc.addr"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn json_status(dir: &Path, token: Option<&str>) -> serde_json::Value {
    let out = status(dir, &["--json"], token);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn status_checkpoint_and_stop_from_another_process() {
    let dir = run_dir("grpc-status");
    write_config(&dir, "reach", "ddpg", TINY);
    let d = dir.to_str().unwrap();
    let mut learner = Proc::spawn(&["learner", "--run-dir", d], dir.join("learner.log"));
    let mut evaluator = Proc::spawn(&["evaluator", "--run-dir", d], dir.join("evaluator.log"));
    let mut actor = Proc::spawn(
        &["actor", "--run-dir", d, "--actor-id", "7"],
        dir.join("actor.log"),
    );
    wait_for_addr(&dir);
    // The address is written only once the learner has filled its status: the first call
    // already names the run (a reader such as `bench ingest` takes the run id from it).
    let first = json_status(&dir, None);
    assert_eq!(first["state"], "training", "{first}");
    assert_eq!(first["run_id"].as_str().map(str::len), Some(16), "{first}");
    let deadline = Instant::now() + Duration::from_secs(90);
    let s = loop {
        let s = json_status(&dir, None);
        if s["epoch"].as_u64().unwrap_or(0) >= 2
            && !s["success_history"].as_array().unwrap().is_empty()
        {
            break s;
        }
        assert!(Instant::now() < deadline, "no progress: {s}");
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(s["state"], "training");
    assert_eq!(s["task"], "reach");
    assert_eq!(s["algorithm"], "ddpg");
    assert_eq!(s["protocol_version"], 1);
    assert!(s["updates"].as_u64().unwrap() >= 120, "{s}");
    let actors = s["actors"].as_array().unwrap();
    assert_eq!(actors.len(), 1, "{s}");
    assert_eq!(actors[0]["id"], 7);
    assert_eq!(actors[0]["transport"], "iceoryx2");
    assert!(actors[0]["episodes"].as_u64().unwrap() >= 12);
    // The table form names the same run.
    let table = status(&dir, &[], None);
    assert!(String::from_utf8_lossy(&table.stdout).contains(s["run_id"].as_str().unwrap()));

    let ck = status(&dir, &["--checkpoint"], None);
    assert!(
        ck.status.success(),
        "{}",
        String::from_utf8_lossy(&ck.stderr)
    );
    assert!(dir.join("checkpoint/state.safetensors").is_file());

    let stop = status(&dir, &["--stop"], None);
    assert!(
        stop.status.success(),
        "{}",
        String::from_utf8_lossy(&stop.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&stop.stdout).trim(), "stopping");
    for (p, name) in [
        (&mut learner, "learner"),
        (&mut evaluator, "evaluator"),
        (&mut actor, "actor"),
    ] {
        let st = p
            .wait_for(Duration::from_secs(30))
            .unwrap_or_else(|| panic!("{name} did not exit after Stop"));
        assert!(st.success(), "{name}: {}", p.output());
    }
    assert!(learner.output().contains("stop requested over gRPC"));
}

/// `checkpoint/state.json` of a run.
fn checkpoint_state(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("checkpoint/state.json")).expect("state.json");
    serde_json::from_str(&text).expect("state.json is JSON")
}

/// Waits (generously: a busy machine) until the run's status satisfies `pred`.
fn wait_status(
    dir: &Path,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(300);
    loop {
        let out = status(dir, &["--json"], None);
        if out.status.success() {
            let s: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
            if pred(&s) {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: not reached; last status {s}"
            );
        } else {
            assert!(
                Instant::now() < deadline,
                "{what}: no status: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Episodes the status says each actor stored, by id.
fn actor_episodes(s: &serde_json::Value) -> Vec<(u64, u64)> {
    let mut v: Vec<(u64, u64)> = s["actors"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|a| {
            (
                a["id"].as_u64().unwrap_or(0),
                a["episodes"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    v.sort_unstable();
    v
}

/// `fetchrl status --checkpoint` writes where each actor's sequence stood, as the periodic
/// checkpoint does: a learner killed after it and started with `--continue` tells the resends of
/// checkpointed episodes from new ones, counts what the kill lost, and its books per actor
/// balance with the replay's count (nothing stored twice).
#[test]
fn a_checkpoint_asked_for_over_grpc_keeps_the_actors_marks_for_a_killed_learner() {
    let dir = run_dir("grpc-checkpoint-marks");
    let port = free_port();
    let bind = format!("grpc.bind=127.0.0.1:{port}");
    let mut sets: Vec<&str> = TINY
        .iter()
        .copied()
        .filter(|s| !s.starts_with("grpc.bind"))
        .collect();
    // No periodic checkpoint before the end: the one this test reads is the one asked for.
    sets.extend([bind.as_str(), "checkpoint_every=100000"]);
    write_config(&dir, "reach", "ddpg", &sets);
    let d = dir.to_str().unwrap();
    let run_id = format!(
        "{:016x}",
        0x0c4e_c000_0000_0000u64 ^ u64::from(std::process::id())
    );
    let role = |name: &str, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [name, "--run-dir", d, "--run-id", &run_id]
            .iter()
            .map(|s| s.to_string())
            .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let spawn = |args: &[String], log: &str| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        Proc::spawn(&args, dir.join(log))
    };
    let learner_args = role("learner", &["--continue"]);
    let addr = format!("http://127.0.0.1:{port}");
    let mut learner = spawn(&learner_args, "learner-1.log");
    let mut evaluator = spawn(&role("evaluator", &[]), "evaluator.log");
    let mut shm_actor = spawn(&role("actor", &["--actor-id", "0"]), "actor-0.log");
    let mut grpc_actor = spawn(
        &role("actor", &["--actor-id", "1", "--learner", &addr]),
        "actor-1.log",
    );
    wait_for_addr(&dir);
    wait_status(&dir, "both actors delivering", |s| {
        s["epoch"].as_u64().unwrap_or(0) >= 2
            && actor_episodes(s).len() == 2
            && actor_episodes(s).iter().all(|&(_, n)| n >= 6)
    });

    let ck = status(&dir, &["--checkpoint"], None);
    assert!(
        ck.status.success(),
        "{}",
        String::from_utf8_lossy(&ck.stderr)
    );
    let state = checkpoint_state(&dir);
    let marks = state["actors"].as_array().expect("actors");
    assert_eq!(
        marks.len(),
        2,
        "the checkpoint holds each actor's mark: {state}"
    );
    let marked: u64 = marks
        .iter()
        .map(|m| m["episodes"].as_u64().expect("episodes"))
        .sum();
    let at_checkpoint = state["counters"]["episodes"].as_u64().expect("episodes");
    assert_eq!(
        marked, at_checkpoint,
        "the marks account for every stored episode: {state}"
    );
    assert!(
        marks.iter().all(|m| m["next_sequence"].as_u64() > Some(0)),
        "{state}"
    );

    // Episodes stored after the checkpoint die with the learner: the next life counts them lost.
    wait_status(&dir, "episodes stored after the checkpoint", |s| {
        s["episodes"].as_u64().unwrap_or(0) >= at_checkpoint + 12
    });
    learner.signal(libc::SIGKILL);
    learner.wait_for(Duration::from_secs(30)).expect("killed");
    let mut learner = spawn(&learner_args, "learner-2.log");
    wait_status(
        &dir,
        "both actors delivering to the restarted learner",
        |s| {
            let now = actor_episodes(s);
            s["state"] == "training"
                && now.len() == 2
                && now.iter().all(|&(id, n)| {
                    let mark = marks.iter().find(|m| m["id"].as_u64() == Some(id));
                    mark.and_then(|m| m["episodes"].as_u64())
                        .is_some_and(|m| n >= m + 6)
                })
        },
    );
    let stop = status(&dir, &["--stop"], None);
    assert!(
        stop.status.success(),
        "{}",
        String::from_utf8_lossy(&stop.stderr)
    );
    for (p, name) in [
        (&mut learner, "learner"),
        (&mut evaluator, "evaluator"),
        (&mut shm_actor, "actor 0"),
        (&mut grpc_actor, "actor 1"),
    ] {
        let st = p
            .wait_for(Duration::from_secs(60))
            .unwrap_or_else(|| panic!("{name} did not exit after Stop"));
        assert!(st.success(), "{name}: {}", p.output());
    }

    let log = learner.output();
    assert!(log.contains("resumed at epoch"), "{log}");
    let books = learner_books(&log);
    assert_eq!(books.len(), 2, "{log}");
    for b in &books {
        assert!(b.balances(), "{b:?}");
        assert_eq!(b.rejected, 0, "{b:?}");
    }
    let lost: u64 = books.iter().map(|b| b.lost_in_restart).sum();
    assert!(
        lost > 0,
        "the episodes stored after the checkpoint are counted lost: {books:?}"
    );
    // The stop's checkpoint: the replay holds each stored episode once, and the books say so.
    let end = checkpoint_state(&dir);
    let stored: u64 = books.iter().map(|b| b.stored).sum();
    assert_eq!(
        stored,
        end["counters"]["episodes"].as_u64().expect("episodes"),
        "books {books:?} against the final checkpoint {end}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn missing_and_wrong_tokens_are_refused_and_counted() {
    let dir = run_dir("grpc-token");
    write_config(&dir, "reach", "ddpg", TINY);
    let d = dir.to_str().unwrap();
    let token_file = dir.join("token");
    std::fs::write(&token_file, "s3cret-token\n").unwrap();
    // The learner takes its token from the environment.
    let learner = {
        let f = std::fs::File::create(dir.join("learner.log")).unwrap();
        Command::new(fetchrl_bin())
            .args(["learner", "--run-dir", d])
            .env("FETCHRL_TOKEN", "s3cret-token")
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap()
    };
    let mut learner = Proc {
        child: learner,
        log: dir.join("learner.log"),
    };
    wait_for_addr(&dir);
    for token in [None, Some("wrong")] {
        let out = status(&dir, &["--json"], token);
        assert!(!out.status.success(), "token {token:?} must be refused");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("missing or wrong token") || err.contains("Unauthenticated"),
            "{err}"
        );
    }
    let out = status(
        &dir,
        &["--json", "--token-file", token_file.to_str().unwrap()],
        None,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["unauthenticated"], 2, "{s}");
    assert_eq!(s["episodes"], 0, "no data accepted without an actor");
    learner.signal(libc::SIGTERM);
    assert!(
        learner
            .wait_for(Duration::from_secs(20))
            .expect("exit")
            .success(),
        "{}",
        learner.output()
    );
}

#[test]
fn a_remote_actor_is_served_beside_a_local_one_the_learner_cannot_keep_up_with() {
    let dir = run_dir("grpc-fair");
    // Updates heavy enough that the learner is the bound: the shared-memory actor always has an
    // episode queued.
    let mut sets: Vec<&str> = TINY
        .iter()
        .copied()
        .filter(|s| !s.starts_with("updates_per_episode"))
        .collect();
    sets.push("updates_per_episode=400");
    write_config(&dir, "reach", "ddpg", &sets);
    let d = dir.to_str().unwrap();
    let mut learner = Proc::spawn(&["learner", "--run-dir", d], dir.join("learner.log"));
    wait_for_addr(&dir);
    let url = format!(
        "http://{}",
        std::fs::read_to_string(dir.join("grpc.addr"))
            .unwrap()
            .trim()
    );
    let remote_dir = dir.join("remote");
    let _remote = Proc::spawn(
        &[
            "actor",
            "--run-dir",
            remote_dir.to_str().unwrap(),
            "--actor-id",
            "1",
            "--learner",
            &url,
        ],
        dir.join("actor-1.log"),
    );
    let of = |s: &serde_json::Value, id: u64| {
        actor_episodes(s)
            .iter()
            .find(|a| a.0 == id)
            .map_or(0, |a| a.1)
    };
    let s = wait_status(&dir, "the remote actor delivering", |s| of(s, 1) >= 2);
    let remote_before = of(&s, 1);
    let _local = Proc::spawn(
        &["actor", "--run-dir", d, "--actor-id", "0", "--envs", "4"],
        dir.join("actor-0.log"),
    );
    // Counted in episodes, not seconds: while the local actor has 60 stored, the remote one,
    // served in turn, has as many more; served only when shared memory is empty, next to none.
    let s = wait_status(&dir, "60 local episodes stored", |s| of(s, 0) >= 60);
    let remote_gained = of(&s, 1) - remote_before;
    assert!(
        remote_gained >= 20,
        "the remote actor stored {remote_gained} while the local one stored {}: {s}",
        of(&s, 0)
    );
    let _ = status(&dir, &["--stop"], None);
    learner
        .wait_for(Duration::from_secs(60))
        .expect("the learner stops");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `fetchrl status ARGS` with the token in `file`; its exit status and what it printed.
fn status_with(dir: &Path, file: &Path, args: &[&str]) -> (bool, String) {
    let mut all = vec!["--token-file", file.to_str().unwrap()];
    all.extend_from_slice(args);
    let out = status(dir, &all, None);
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn each_role_token_opens_its_own_calls_and_no_others() {
    let dir = run_dir("grpc-roles");
    let token = |name: &str, value: &str| {
        let f = dir.join(name);
        std::fs::write(&f, format!("{value}\n")).unwrap();
        f
    };
    let (actor_t, status_t, control_t) = (
        token("actor.token", "actor-secret"),
        token("status.token", "status-secret"),
        token("control.token", "control-secret"),
    );
    let wrong = token("wrong.token", "not-a-token");
    let sets = [
        format!("grpc.token_file={:?}", actor_t.to_str().unwrap()),
        format!("grpc.status_token_file={:?}", status_t.to_str().unwrap()),
        format!("grpc.control_token_file={:?}", control_t.to_str().unwrap()),
    ];
    let mut all: Vec<&str> = TINY.to_vec();
    all.extend(sets.iter().map(String::as_str));
    write_config(&dir, "reach", "ddpg", &all);
    let d = dir.to_str().unwrap();
    let mut learner = Proc::spawn(&["learner", "--run-dir", d], dir.join("learner.log"));
    wait_for_addr(&dir);
    let url = format!(
        "http://{}",
        std::fs::read_to_string(dir.join("grpc.addr"))
            .unwrap()
            .trim()
    );
    let actor_dir = dir.join("actor");
    let actor_dir_s = actor_dir.to_str().unwrap();
    let mut actor = Proc::spawn(
        &[
            "actor",
            "--run-dir",
            actor_dir_s,
            "--actor-id",
            "0",
            "--learner",
            &url,
            "--token-file",
            actor_t.to_str().unwrap(),
        ],
        dir.join("actor.log"),
    );
    // The status token reads the status: the actor with the actors' token delivers.
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (ok, out) = status_with(&dir, &status_t, &["--json"]);
        assert!(ok, "the status token reads the status: {out}");
        let s: serde_json::Value = serde_json::from_str(&out).expect("json");
        if s["episodes"].as_u64().unwrap_or(0) >= 6 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the actor never delivered: {}",
            actor.output()
        );
        std::thread::sleep(Duration::from_millis(300));
    }
    // Each refusal: the status token may not control, the actors' token may neither read the
    // status nor control, a wrong token nothing; an actor with the status token is refused.
    let refusals: [(&Path, &[&str], &str); 5] = [
        (&status_t, &["--checkpoint"], "PermissionDenied"),
        (&status_t, &["--stop"], "PermissionDenied"),
        (&actor_t, &["--json"], "PermissionDenied"),
        (&actor_t, &["--stop"], "PermissionDenied"),
        (&wrong, &["--json"], "missing or wrong token"),
    ];
    for (file, args, why) in refusals {
        let (ok, out) = status_with(&dir, file, args);
        assert!(!ok, "{} {args:?} must be refused: {out}", file.display());
        assert!(
            out.contains(why) || out.contains(&why.to_lowercase()),
            "{args:?}: {out}"
        );
    }
    let bad_actor_dir = dir.join("bad-actor");
    let mut bad_actor = Proc::spawn(
        &[
            "actor",
            "--run-dir",
            bad_actor_dir.to_str().unwrap(),
            "--actor-id",
            "1",
            "--learner",
            &url,
            "--token-file",
            status_t.to_str().unwrap(),
        ],
        dir.join("bad-actor.log"),
    );
    let st = bad_actor
        .wait_for(Duration::from_secs(60))
        .expect("a refused actor exits");
    assert!(!st.success(), "{}", bad_actor.output());
    assert!(
        bad_actor.output().contains("refused this actor's token"),
        "{}",
        bad_actor.output()
    );
    // The control token checkpoints and reads the status; the refusals are counted.
    let (ok, out) = status_with(&dir, &control_t, &["--checkpoint"]);
    assert!(ok, "the control token checkpoints: {out}");
    let (ok, out) = status_with(&dir, &control_t, &["--json"]);
    assert!(ok, "{out}");
    let s: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(
        s["permission_denied"], 5,
        "4 status calls and the actor's: {s}"
    );
    assert_eq!(s["unauthenticated"], 1, "{s}");
    assert_eq!(s["actors"].as_array().map(Vec::len), Some(1), "{s}");
    let (ok, out) = status_with(&dir, &control_t, &["--stop"]);
    assert!(ok, "the control token stops the run: {out}");
    for (p, name) in [(&mut learner, "learner"), (&mut actor, "actor")] {
        let st = p
            .wait_for(Duration::from_secs(60))
            .unwrap_or_else(|| panic!("{name} did not exit"));
        assert!(st.success(), "{name}: {}", p.output());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_public_bind_without_a_token_is_refused_at_start() {
    let dir = run_dir("grpc-public");
    let mut sets = TINY.to_vec();
    sets.retain(|s| !s.starts_with("grpc.bind"));
    sets.push("grpc.bind=0.0.0.0:0");
    write_config(&dir, "reach", "ddpg", &sets);
    let out = Command::new(fetchrl_bin())
        .args(["learner", "--run-dir", dir.to_str().unwrap()])
        .env_remove("FETCHRL_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("without a token"), "{err}");
}

/// A CA and a server certificate for 127.0.0.1 signed by it, made with the openssl CLI.
fn make_certs(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
    let run = |args: &[&str]| {
        let out = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl is needed");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=fetchrl-test-ca",
    ]);
    run(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=127.0.0.1",
    ]);
    std::fs::write(
        dir.join("ext.cnf"),
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n",
    )
    .unwrap();
    run(&[
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "ext.cnf",
    ]);
    (
        dir.join("ca.pem"),
        dir.join("server.pem"),
        dir.join("server.key"),
    )
}

#[test]
fn tls_status_and_a_tls_actor() {
    let dir = run_dir("grpc-tls");
    let (ca, cert, key) = make_certs(&dir);
    let cert_set = format!("grpc.tls_cert=\"{}\"", cert.display());
    let key_set = format!("grpc.tls_key=\"{}\"", key.display());
    let mut sets = TINY.to_vec();
    sets.retain(|s| !s.starts_with("epochs"));
    sets.push("epochs=3");
    sets.push(&cert_set);
    sets.push(&key_set);
    write_config(&dir, "reach", "ddpg", &sets);
    let d = dir.to_str().unwrap();
    let mut learner = Proc::spawn(&["learner", "--run-dir", d], dir.join("learner.log"));
    let _evaluator = Proc::spawn(&["evaluator", "--run-dir", d], dir.join("evaluator.log"));
    wait_for_addr(&dir);
    let addr = std::fs::read_to_string(dir.join("grpc.addr"))
        .unwrap()
        .trim()
        .to_string();
    // Plaintext is refused by a TLS server; with the CA it works.
    let plain = status(&dir, &["--json"], None);
    assert!(
        !plain.status.success(),
        "plaintext must not reach a TLS learner"
    );
    let ok = status(&dir, &["--json", "--tls-ca", ca.to_str().unwrap()], None);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let url = format!("https://{addr}");
    let mut actor = Proc::spawn(
        &[
            "actor",
            "--run-dir",
            d,
            "--actor-id",
            "1",
            "--learner",
            &url,
            "--tls-ca",
            ca.to_str().unwrap(),
        ],
        dir.join("actor.log"),
    );
    let st = learner
        .wait_for(Duration::from_secs(90))
        .expect("learner finishes");
    assert!(st.success(), "{}", learner.output());
    assert!(
        actor
            .wait_for(Duration::from_secs(30))
            .expect("actor exits")
            .success(),
        "{}",
        actor.output()
    );
    assert_eq!(fetchrl_tests::metrics(&dir).len(), 3);
}

#[test]
fn malformed_and_oversized_remote_episodes_are_refused_without_a_crash() {
    use grpc::pb;
    let dir = run_dir("grpc-malformed");
    write_config(&dir, "push", "td3", TINY);
    let d = dir.to_str().unwrap();
    let mut learner = Proc::spawn(&["learner", "--run-dir", d], dir.join("learner.log"));
    wait_for_addr(&dir);
    let addr = std::fs::read_to_string(dir.join("grpc.addr"))
        .unwrap()
        .trim()
        .to_string();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let acks: Vec<Result<pb::EpisodeAck, tonic::Status>> = rt.block_on(async {
        let mut client = pb::transport_client::TransportClient::connect(format!("http://{addr}"))
            .await
            .unwrap();
        let msg = |sequence: u64, record: Vec<u8>| pb::EpisodeMessage {
            actor_id: 9,
            incarnation: 1,
            sequence,
            host: "fuzz".into(),
            record,
        };
        let (tx, rx) = tokio::sync::mpsc::channel(8);
        tx.send(msg(0, b"not an episode".to_vec())).await.unwrap();
        tx.send(msg(1, vec![0u8; 8_000])).await.unwrap(); // larger than any episode of the run
        let mut acks_stream = client
            .stream_episodes(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        let mut acks = Vec::new();
        for _ in 0..2 {
            acks.push(acks_stream.message().await.map(|a| a.unwrap_or_default()));
        }
        // A message beyond the decoder's limit is refused by gRPC itself, before allocation.
        let (tx2, rx2) = tokio::sync::mpsc::channel(1);
        tx2.send(msg(2, vec![0u8; 4 << 20])).await.unwrap();
        let second = client
            .stream_episodes(tokio_stream::wrappers::ReceiverStream::new(rx2))
            .await;
        acks.push(match second {
            Ok(r) => r
                .into_inner()
                .message()
                .await
                .and_then(|a| a.ok_or_else(|| tonic::Status::cancelled("no ack"))),
            Err(e) => Err(e),
        });
        acks
    });
    // The two refusals arrive in either order (size is checked on arrival, format by the learner).
    let ack = |seq: u64| {
        acks[..2]
            .iter()
            .flatten()
            .find(|a| a.sequence == seq)
            .cloned()
            .unwrap_or_else(|| panic!("no ack for {seq}: {acks:?}"))
    };
    let (bad, big) = (ack(0), ack(1));
    assert!(
        !bad.accepted && bad.reason.contains("not a episode record"),
        "{bad:?}"
    );
    assert!(!big.accepted && big.reason.contains("exceeds"), "{big:?}");
    assert!(
        acks[2].is_err(),
        "a 4 MiB message must be refused: {:?}",
        acks[2]
    );
    // The status snapshot refreshes every 200 ms.
    let deadline = Instant::now() + Duration::from_secs(10);
    let s = loop {
        let s = json_status(&dir, None);
        if s["rejected"].as_u64().unwrap_or(0) >= 1 || Instant::now() > deadline {
            break s;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(s["episodes"], 0, "nothing refused may be stored: {s}");
    assert!(s["rejected"].as_u64().unwrap() >= 1, "{s}");
    learner.signal(libc::SIGTERM);
    assert!(
        learner
            .wait_for(Duration::from_secs(20))
            .expect("exits")
            .success(),
        "{}",
        learner.output()
    );
}

/// `fetchrl bench ingest` end to end on a tiny load: its figures are there and make sense.
#[test]
fn bench_ingest_reports_its_figures() {
    let out = std::process::Command::new(fetchrl_bin())
        .args([
            "bench",
            "ingest",
            "--grpc-actors",
            "2",
            "--ipc-actors",
            "1",
            "--updates",
            "off",
            "--seconds",
            "2",
            "--json",
        ])
        .output()
        .expect("bench ingest");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert!(v["episodes_per_s"].as_f64().is_some_and(|e| e > 0.0), "{v}");
    assert!(v["rss_max_mb"].as_f64().is_some_and(|m| m > 1.0), "{v}");
    assert!(
        v["status_p99_ms"]
            .as_f64()
            .is_some_and(|p| p >= v["status_p50_ms"].as_f64().unwrap_or(f64::NAN)),
        "{v}"
    );
    assert!(v["stall_ratio"].as_f64().is_some(), "{v}");
}

/// A server asked before its learner has filled the status (a caller on a known port can be
/// that early) answers in this protocol and says it is starting.
#[test]
fn a_server_answers_in_its_protocol_before_the_first_status() {
    let remote = grpc::RemoteOptions {
        queue: 1,
        max_record: 1024,
    };
    let bind = "127.0.0.1:0".parse().expect("address");
    let (server, _control) =
        grpc::StatusServer::start(bind, grpc::Tokens::default(), remote, None).expect("server");
    let addr = server.local_addr().to_string();
    let mut client = grpc::Client::connect(&addr, None).expect("connect");
    let s = client.status().expect("a status in protocol 1");
    assert_eq!(s.state, grpc::pb::RunState::Starting as i32, "{s:?}");
    assert!(s.run_id.is_empty(), "{s:?}");
}
