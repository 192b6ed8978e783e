//! `fetchrl status`: a run's status over gRPC, as a table or JSON; `--watch` follows it; `--stop`
//! and `--checkpoint` control it.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use grpc::pb;

#[derive(Args)]
pub struct StatusArgs {
    /// The learner's gRPC address (default: from --run-dir's grpc.addr, else 127.0.0.1:50051).
    #[arg(long)]
    pub addr: Option<String>,
    /// A run directory whose learner wrote grpc.addr.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Follow the run (one update per --interval-ms) until it ends.
    #[arg(long)]
    pub watch: bool,
    #[arg(long, default_value_t = 1000)]
    pub interval_ms: u32,
    /// One JSON object per status (for scripts).
    #[arg(long)]
    pub json: bool,
    /// File with a token: the shared one, or the status or control token where the learner has
    /// them (else FETCHRL_TOKEN). --stop and --checkpoint need the control token there.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Connect over TLS, trusting this PEM CA certificate.
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
    /// Ask the learner to stop gracefully (finish, save, stop actors and evaluator).
    #[arg(long, conflicts_with_all = ["watch", "checkpoint"])]
    pub stop: bool,
    /// Ask the learner to save a checkpoint now.
    #[arg(long, conflicts_with = "watch")]
    pub checkpoint: bool,
    /// Only the gRPC health check (no token needed): exit 0 when serving, 1 otherwise. For
    /// container health checks.
    #[arg(long, conflicts_with_all = ["watch", "checkpoint", "stop"])]
    pub health: bool,
}

fn address(args: &StatusArgs) -> Result<String> {
    if let Some(a) = &args.addr {
        return Ok(a.clone());
    }
    if let Some(d) = &args.run_dir {
        return Ok(run_dir::addr::read(d)?);
    }
    Ok("127.0.0.1:50051".into())
}

pub fn run(args: StatusArgs) -> Result<()> {
    let addr = address(&args)?;
    let token = crate::roles_cmd::read_token(args.token_file.as_deref())?;
    let mut client = grpc::Client::connect_tls(&addr, token.as_deref(), args.tls_ca.as_deref())?;
    if args.health {
        anyhow::ensure!(client.healthy()?, "the learner at {addr} is not serving");
        println!("serving");
        return Ok(());
    }
    if args.stop {
        let started = client.stop()?;
        println!(
            "{}",
            if started {
                "stopping"
            } else {
                "already stopping or done"
            }
        );
        return Ok(());
    }
    if args.checkpoint {
        let r = client.save_checkpoint()?;
        println!(
            "checkpoint of epoch {} ({} updates) saved in {}",
            r.epoch, r.updates, r.path
        );
        return Ok(());
    }
    if args.watch {
        let json = args.json;
        client.watch(args.interval_ms, |s| {
            if json {
                println!("{}", to_json(s));
            } else {
                print!("\x1b[2J\x1b[H{}", table(s));
            }
            true
        })?;
        return Ok(());
    }
    let s = client.status()?;
    if args.json {
        println!("{}", to_json(&s));
    } else {
        print!("{}", table(&s));
    }
    Ok(())
}

fn state_name(s: i32) -> &'static str {
    match pb::RunState::try_from(s) {
        Ok(pb::RunState::Starting) => "starting",
        Ok(pb::RunState::Training) => "training",
        Ok(pb::RunState::Stopping) => "stopping",
        Ok(pb::RunState::Done) => "done",
        _ => "unknown",
    }
}

pub fn to_json(s: &pb::Status) -> serde_json::Value {
    let l = s.recent_losses.unwrap_or_default();
    serde_json::json!({
        "protocol_version": s.protocol_version,
        "run_id": s.run_id,
        "task": s.task,
        "algorithm": s.algorithm,
        "state": state_name(s.state),
        "epoch": s.epoch,
        "epochs": s.epochs,
        "env_steps": s.env_steps,
        "episodes": s.episodes,
        "updates": s.updates,
        "updates_per_s": s.updates_per_s,
        "env_steps_per_s": s.env_steps_per_s,
        "replay_transitions": s.replay_transitions,
        "weight_version": s.weight_version,
        "latest_success": s.latest_success,
        "best_success": s.best_success,
        "success_history": s.success_history.iter().map(|h| serde_json::json!({"epoch": h.epoch, "success_rate": h.success_rate})).collect::<Vec<_>>(),
        "recent_losses": {"critic": l.critic, "actor": l.actor, "q_mean": l.q_mean, "alpha": l.alpha},
        "actors": s.actors.iter().map(|a| serde_json::json!({
            "id": a.id, "host": a.host, "transport": a.transport, "episodes": a.episodes,
            "last_seen_s": a.last_seen_s, "rejected": a.rejected, "dropped": a.dropped,
            "duplicates": a.duplicates,
            "lost_in_restart": a.lost_in_restart,
            "sequences": a.sequences,
        })).collect::<Vec<_>>(),
        "rejected": s.rejected,
        "dropped": s.dropped,
        "unauthenticated": s.unauthenticated,
        "permission_denied": s.permission_denied,
        "uptime_s": s.uptime_s,
    })
}

fn table(s: &pb::Status) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    let l = s.recent_losses.unwrap_or_default();
    let mut out = format!(
        "run {}  {} / {}  {}  epoch {}/{}  up {:.0} s\n\
         env steps {:>10}  episodes {:>7}  updates {:>9}  replay {:>8}  weights v{}\n\
         env steps/s {:>8.0}  updates/s {:>7.0}\n\
         success latest {}  best {}  critic {:.4}  actor {:.3}  q {:.2}{}\n\
         refused {}  dropped {}  unauthenticated {}  permission denied {}\n",
        s.run_id,
        s.task,
        s.algorithm,
        state_name(s.state),
        s.epoch,
        s.epochs,
        s.uptime_s,
        s.env_steps,
        s.episodes,
        s.updates,
        s.replay_transitions,
        s.weight_version,
        s.env_steps_per_s,
        s.updates_per_s,
        opt(s.latest_success),
        opt(s.best_success),
        l.critic,
        l.actor,
        l.q_mean,
        l.alpha.map_or(String::new(), |a| format!("  alpha {a:.3}")),
        s.rejected,
        s.dropped,
        s.unauthenticated,
        s.permission_denied,
    );
    if !s.success_history.is_empty() {
        let tail: Vec<String> = s
            .success_history
            .iter()
            .rev()
            .take(10)
            .rev()
            .map(|h| format!("{}:{:.2}", h.epoch, h.success_rate))
            .collect();
        out.push_str(&format!("history {}\n", tail.join(" ")));
    }
    let host_w = s
        .actors
        .iter()
        .map(|a| a.host.len())
        .max()
        .unwrap_or(0)
        .max(4);
    out.push_str(&format!(
        "{:<12} {:<host_w$} {:<10} {:>8} {:>10}  last seen\n",
        "actor", "host", "transport", "episodes", "duplicates"
    ));
    for a in &s.actors {
        out.push_str(&format!(
            "{:<12} {:<host_w$} {:<10} {:>8} {:>10}  {:.1} s ago\n",
            a.id, a.host, a.transport, a.episodes, a.duplicates, a.last_seen_s
        ));
    }
    out
}
