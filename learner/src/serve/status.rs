//! What the learner tells the world: the status record on shared memory, the gRPC status, the
//! rates they show, and the evaluator's verdicts it collects.

use std::time::Instant;

use transport::wire::{EvalRecord, RunState, StatusRecord};

use super::actors::ActorSeen;
use super::report::ServeReport;
use crate::core::LearnerCore;

/// Updates/s and env steps/s over the last few seconds.
pub(crate) struct Rates {
    at: Instant,
    updates: u64,
    steps: u64,
    ups: f64,
    sps: f64,
}

impl Rates {
    pub fn new(core: &LearnerCore) -> Self {
        Rates {
            at: Instant::now(),
            updates: core.agent().updates(),
            steps: core.counters().env_steps,
            ups: 0.0,
            sps: 0.0,
        }
    }
    pub fn sample(&mut self, core: &LearnerCore) -> (f64, f64) {
        let dt = self.at.elapsed().as_secs_f64();
        if dt >= 2.0 {
            self.ups = (core.agent().updates() - self.updates) as f64 / dt;
            self.sps = (core.counters().env_steps - self.steps) as f64 / dt;
            *self = Rates {
                at: Instant::now(),
                updates: core.agent().updates(),
                steps: core.counters().env_steps,
                ..*self
            };
        }
        (self.ups, self.sps)
    }
}

/// What the gRPC status is made from.
pub(crate) struct GrpcView<'a> {
    pub core: &'a LearnerCore,
    pub report: &'a ServeReport,
    pub actors: &'a [ActorSeen],
    pub losses: &'a crate::core::EpochLosses,
    pub version: u64,
    pub run_id: u64,
}

pub(crate) fn fill_status(
    s: &mut grpc::pb::Status,
    v: &GrpcView<'_>,
    state: grpc::pb::RunState,
    ups: f64,
    sps: f64,
    started: Instant,
) {
    use grpc::pb;
    let c = v.core.counters();
    let cfg = v.core.config();
    s.protocol_version = pb::ProtocolVersion::ProtocolVersion1 as i32;
    s.run_id = format!("{:016x}", v.run_id);
    s.task = cfg.task.to_string();
    s.algorithm = cfg.agent.algo.to_string();
    if s.state != pb::RunState::Stopping as i32 || state == pb::RunState::Done {
        s.state = state as i32;
    }
    s.epoch = c.epoch as u32;
    s.epochs = cfg.epochs as u32;
    s.env_steps = c.env_steps;
    s.episodes = c.episodes;
    s.updates = v.core.agent().updates();
    s.updates_per_s = ups;
    s.env_steps_per_s = sps;
    s.replay_transitions = v.core.buffer().transitions() as u64;
    s.weight_version = v.version;
    s.latest_success = v.report.last_success;
    s.best_success = v.report.history.iter().map(|h| h.1).reduce(f64::max);
    s.success_history = v
        .report
        .history
        .iter()
        .map(|&(epoch, success_rate)| pb::EpochSuccess {
            epoch,
            success_rate,
        })
        .collect();
    s.recent_losses = Some(pb::Losses {
        critic: v.losses.critic_loss,
        actor: v.losses.actor_loss,
        q_mean: v.losses.q_mean,
        alpha: v.losses.alpha,
    });
    s.actors = v
        .actors
        .iter()
        .map(|a| pb::ActorInfo {
            id: a.id,
            host: a.host.clone(),
            transport: a.transport.to_string(),
            episodes: a.episodes,
            last_seen_s: a.last_seen.elapsed().as_secs_f64(),
            rejected: a.rejected,
            dropped: a.dropped,
            duplicates: a.duplicates,
            lost_in_restart: a.lost_in_restart,
            sequences: a.sequences(),
        })
        .collect();
    s.rejected = v.report.refusals.rejected;
    s.dropped = v.report.refusals.dropped;
    s.uptime_s = started.elapsed().as_secs_f64();
}

pub(crate) fn drain_evals(rx: &transport::ipc::Receiver, run_id: u64, report: &mut ServeReport) {
    loop {
        let mut got = None;
        match rx.receive(|b| got = Some(EvalRecord::decode(b))) {
            Ok(true) => {}
            _ => return,
        }
        match got {
            Some(Ok(e)) if e.run_id == run_id => {
                report.epochs = report.epochs.max(e.epoch as usize);
                report.last_success = Some(e.success_rate);
                report.history.push((e.epoch, e.success_rate));
            }
            Some(Ok(_)) => report.refusals.rejected += 1,
            Some(Err(e)) => {
                report.refusals.rejected += 1;
                eprintln!("learner: refused an evaluation record: {e}");
            }
            None => return,
        }
    }
}

pub(crate) fn publish_status(
    tx: &transport::ipc::Latest,
    core: &LearnerCore,
    run_id: u64,
    state: RunState,
    report: &ServeReport,
    version: u64,
    wall_s: f64,
) {
    let c = core.counters();
    let s = StatusRecord {
        run_id,
        state,
        epoch: c.epoch as u32,
        epochs: core.config().epochs as u32,
        env_steps: c.env_steps,
        episodes: c.episodes,
        updates: core.agent().updates(),
        weight_version: version,
        replay_transitions: core.buffer().transitions() as u64,
        rejected: report.refusals.rejected,
        dropped: report.refusals.dropped,
        last_success: report.last_success.unwrap_or(f64::NAN),
        wall_s,
    };
    let mut b = Vec::with_capacity(128);
    s.encode(&mut b);
    let _ = tx.publish(&b);
}
