//! The learner process's state between steps: the core (networks, replay), its episode sources,
//! what it publishes, and the counts it reports. `serve` drives it; each method is one thing the
//! learner does (update, ingest, end an epoch, broadcast, tell its status, obey a control call).

use std::path::Path;
use std::time::{Duration, Instant};

use actor::weights::algo_code;

use replay::EpisodeShape;
use transport::wire::{EpisodeRecord, EpochStats, RunState, WeightsRecord};
use transport::{Ipc, TransportKind};

use super::actors::{count_stored, list_actor_episodes, track_actor, ActorSeen};
use super::lag::PolicyLag;
use super::remote::{start_grpc, write_grpc_addr};
use super::report::{ServeOptions, ServeReport};
use super::source::{Arrival, EpisodeSource, Ingested, IpcSource, RemoteSource};
use super::status::{drain_evals, fill_status, publish_status, GrpcView, Rates};
use super::versions::VersionLease;
use crate::core::{EpochLosses, LearnerCore};
use crate::{checkpoint, Error, TrainConfig};

type Grpc = (grpc::StatusServer, std::sync::mpsc::Receiver<grpc::Control>);

pub(crate) struct LearnerState<'o> {
    pub core: LearnerCore,
    pub cfg: TrainConfig,
    opts: &'o ServeOptions,
    shape: EpisodeShape,
    run_id: u64,
    /// Shared memory first, then remote actors.
    sources: Vec<Box<dyn EpisodeSource>>,
    /// The source asked first for the next episode.
    next_source: usize,
    weights_tx: transport::ipc::Latest,
    epoch_tx: transport::ipc::Latest,
    evals_rx: transport::ipc::Receiver,
    status_tx: transport::ipc::Latest,
    grpc: Option<Grpc>,
    pub report: ServeReport,
    /// The weights' version: only goes up, across restarts too.
    versions: VersionLease,
    /// The updates between the weights each stored episode was acted with and its storage.
    lag: PolicyLag,
    /// A stop was asked for over gRPC.
    pub stopping: bool,
    actors: Vec<ActorSeen>,
    rates: Rates,
    last_losses: EpochLosses,
    last_epoch_stats: EpochStats,
    last_status: Instant,
    started: Instant,
    /// Training wall time of earlier sessions (a resumed run).
    wall0: f64,
    record: WeightsRecord,
    bytes: Vec<u8>,
    incoming: EpisodeRecord,
    /// Epoch-end weights kept until the evaluator has them.
    spool: transport::EpochSpool,
    /// Last, so it outlives the ports made from it.
    _ipc: Ipc,
}

impl<'o> LearnerState<'o> {
    pub fn open(core: LearnerCore, opts: &'o ServeOptions) -> Result<Self, Error> {
        let ipc = Ipc::open("learner", opts.ipc)?;
        let inbox = transport::ipc::Inbox::new(ipc.episode_receiver()?);
        // The shared-memory ports before the gRPC server, and its address written only after
        // the first status is filled (below): whoever reads it may ask for the run id at once.
        let weights_tx = ipc.weights_publisher()?;
        let epoch_tx = ipc.epoch_weights_publisher()?;
        let evals_rx = ipc.eval_receiver()?;
        let status_tx = ipc.status_publisher()?;
        let cfg = core.config().clone();
        let shape = *core.shape();
        let run_id = opts.ipc.run_id;
        let mut grpc = start_grpc(&cfg, opts, &shape)?;
        let mut sources: Vec<Box<dyn EpisodeSource>> = vec![Box::new(IpcSource(inbox))];
        if let Some((server, _)) = grpc.as_mut() {
            server.set_run_config(cfg.to_toml(), run_id);
            if let Some(q) = server.take_remote() {
                sources.push(Box::new(RemoteSource(q)));
            }
        }
        let mut state = LearnerState {
            weights_tx,
            epoch_tx,
            evals_rx,
            status_tx,
            _ipc: ipc,
            rates: Rates::new(&core),
            wall0: core.counters().wall_s,
            core,
            cfg,
            opts,
            shape,
            run_id,
            sources,
            next_source: 0,
            grpc,
            report: ServeReport::default(),
            versions: VersionLease::open(&opts.run_dir)?,
            lag: PolicyLag::default(),
            stopping: false,
            actors: if opts.resumed {
                checkpoint::actor_marks(&opts.run_dir)?
                    .iter()
                    .map(ActorSeen::restore)
                    .collect()
            } else {
                Vec::new()
            },
            last_losses: EpochLosses::default(),
            last_epoch_stats: EpochStats {
                alpha: f64::NAN,
                policy_lag: f64::NAN,
                ..Default::default()
            },
            last_status: Instant::now(),
            started: Instant::now(),
            record: WeightsRecord::default(),
            bytes: Vec::new(),
            incoming: EpisodeRecord::default(),
            spool: transport::EpochSpool::new(&opts.run_dir),
        };
        // An earlier life's stop no longer holds: this life goes on.
        if let Err(e) = state.spool.clear_stop() {
            eprintln!("learner: cannot remove the last life's stop record: {e}");
        }
        state.tell_status(RunState::Training);
        if let Some((server, _)) = &state.grpc {
            write_grpc_addr(&opts.run_dir, server.local_addr())?;
        }
        Ok(state)
    }

    fn wall_s(&self) -> f64 {
        self.wall0 + self.started.elapsed().as_secs_f64()
    }

    /// Sends the current weights (at the current version) to every actor, local and remote.
    pub fn publish(&mut self, epoch: u32, stop: bool) -> Result<(), Error> {
        let stats = self.last_epoch_stats;
        weights_record(
            &self.core,
            self.run_id,
            self.versions.current(),
            epoch,
            stop,
            stats,
            &mut self.record,
        );
        self.record.encode(&mut self.bytes);
        self.lag.sent(self.record.version, self.record.updates);
        if let Some((server, _)) = &self.grpc {
            server.publish_weights(self.versions.current(), &self.bytes);
        }
        if stop {
            // On disk too: an evaluator busy through this learner's whole life never connected
            // to its publisher, and would miss the stop there.
            if let Err(e) = self.spool.put_stop(&self.bytes) {
                eprintln!("learner: cannot leave the stop for the evaluator: {e}");
            }
        }
        self.weights_tx.publish(&self.bytes).map_err(Error::from)
    }

    /// Saves a checkpoint with where each actor's episode sequence stands (failures are said and
    /// counted; the error is returned for a caller that answers with it).
    fn checkpoint(&mut self) -> Result<(), Error> {
        let marks: Vec<_> = self.actors.iter().map(ActorSeen::mark).collect();
        save_checkpoint(&self.core, &self.opts.run_dir, &marks, &mut self.report)
    }

    /// A new version of the weights, published.
    pub fn broadcast(&mut self, stop: bool) -> Result<(), Error> {
        self.versions.advance();
        self.publish(self.core.counters().epoch as u32, stop)
    }

    /// One owed update, and a broadcast every `broadcast_every` updates.
    pub fn update(&mut self) -> Result<(), Error> {
        self.core.update();
        if self
            .core
            .agent()
            .updates()
            .is_multiple_of(self.opts.broadcast_every.max(1))
        {
            self.broadcast(false)?;
        }
        Ok(())
    }

    /// The next queued episode of any source, if there is one: the sources take turns, so
    /// actors on a source that always has an episode waiting (shared memory beside a busy
    /// learner) do not starve the others (remote actors over gRPC).
    pub fn take_episode(&mut self) -> Result<Option<Arrival>, Error> {
        let n = self.sources.len();
        for k in 0..n {
            let i = (self.next_source + k) % n;
            if let Some(a) = self.sources[i].take(&mut self.incoming, self.cfg.task, &self.shape)? {
                self.next_source = (i + 1) % n;
                return Ok(Some(a));
            }
        }
        Ok(None)
    }

    /// Stores (or refuses, or recognises as a duplicate) one arrival and answers its sender;
    /// returns true when it was its epoch's last episode (then [`LearnerState::end_epoch`]).
    pub fn ingest(&mut self, arrival: Arrival) -> Result<bool, Error> {
        let outcome = match &arrival.decoded {
            Err(reason) => Ingested::Refused(reason.clone()),
            Ok(()) => {
                let fresh = track_actor(
                    &mut self.actors,
                    self.incoming.actor_id,
                    arrival.incarnation,
                    arrival.transport,
                    &arrival.host,
                    self.incoming.sequence,
                    &mut self.report.refusals,
                );
                if !fresh {
                    Ingested::Duplicate
                } else {
                    match self.core.ingest(&self.incoming.episode) {
                        Ok(()) => {
                            let updates = self.core.agent().updates();
                            self.lag.stored(self.incoming.weight_version, updates);
                            let id = self.incoming.actor_id;
                            count_stored(&mut self.actors, id, arrival.transport);
                            Ingested::Stored
                        }
                        Err(e) => Ingested::Refused(e.to_string()),
                    }
                }
            }
        };
        arrival.settle(&outcome);
        match outcome {
            Ingested::Duplicate => Ok(false),
            Ingested::Refused(reason) => {
                self.refused(&arrival, &reason);
                Ok(false)
            }
            Ingested::Stored => {
                let episodes = self.core.counters().episodes;
                Ok(episodes.is_multiple_of(self.cfg.episodes_per_epoch as u64))
            }
        }
    }

    fn refused(&mut self, arrival: &Arrival, reason: &str) {
        self.report.refusals.rejected += 1;
        if let Some(id) = arrival.remote_actor {
            if let Some(a) = self
                .actors
                .iter_mut()
                .find(|a| a.id == id && a.transport == TransportKind::Grpc)
            {
                a.rejected += 1;
            }
        }
        eprintln!(
            "learner: refused an episode from actor {} ({}): {reason}",
            self.incoming.actor_id, arrival.transport
        );
    }

    /// The epoch's last episode is in: its owed updates, so that each epoch's weights have
    /// exactly its updates (before [`LearnerState::end_epoch`]).
    pub fn catch_up(&mut self) {
        while self.core.updates_owed() > 0 {
            self.core.update();
        }
    }

    /// The epoch-end weights to actors and the evaluator and, when due, a checkpoint (after
    /// [`LearnerState::catch_up`]). True when this was the run's last epoch.
    pub fn end_epoch(&mut self) -> Result<bool, Error> {
        let losses = self.core.take_epoch_losses();
        self.last_losses = losses;
        let epoch = self.core.counters().epoch + 1;
        let wall_s = self.wall_s();
        let c = self.core.counters_mut();
        c.epoch = epoch;
        c.wall_s = wall_s;
        let c = self.core.counters();
        self.last_epoch_stats = EpochStats {
            env_steps: c.env_steps,
            episodes: c.episodes,
            wall_s: c.wall_s,
            critic_loss: losses.critic_loss,
            actor_loss: losses.actor_loss,
            q_mean: losses.q_mean,
            alpha: losses.alpha.unwrap_or(f64::NAN),
            policy_lag: self.lag.take_epoch_mean(),
        };
        let done = epoch >= self.cfg.epochs;
        list_actor_episodes(&self.actors, &mut self.record.actor_episodes);
        self.versions.advance();
        self.publish(epoch as u32, done)?;
        // On disk first, so an evaluator that finds the queue's record finds this one too.
        match self.spool.put(epoch as u32, &self.bytes) {
            Ok(dropped) if !dropped.is_empty() => eprintln!(
                "learner: the evaluator is more than {} epochs behind: epoch(s) {dropped:?} \
                 dropped unscored",
                transport::spool::KEEP
            ),
            Ok(_) => {}
            Err(e) => {
                eprintln!("learner: cannot keep epoch {epoch}'s weights for the evaluator: {e}")
            }
        }
        self.epoch_tx.publish(&self.bytes)?;
        if epoch.is_multiple_of(self.cfg.checkpoint_every) || done {
            let _ = self.checkpoint(); // A failure is said and counted; training goes on.
        }
        Ok(done)
    }

    /// Every 200 ms: new subscribers connected, the evaluator's verdicts taken, the status
    /// published, control calls obeyed.
    pub fn tick(&mut self) -> Result<(), Error> {
        if self.last_status.elapsed() <= Duration::from_millis(200) {
            return Ok(());
        }
        self.last_status = Instant::now();
        self.weights_tx.update_connections()?;
        self.epoch_tx.update_connections()?;
        self.status_tx.update_connections()?;
        drain_evals(&self.evals_rx, self.run_id, &mut self.report);
        self.tell_status(RunState::Training);
        self.obey_control();
        Ok(())
    }

    /// The status on shared memory and over gRPC.
    pub fn tell_status(&mut self, state: RunState) {
        publish_status(
            &self.status_tx,
            &self.core,
            self.run_id,
            state,
            &self.report,
            self.versions.current(),
            self.wall_s(),
        );
        let Some((server, _)) = &self.grpc else {
            return;
        };
        let (ups, sps, pb_state) = match state {
            RunState::Done => (0.0, 0.0, grpc::pb::RunState::Done),
            _ => {
                let (u, s) = self.rates.sample(&self.core);
                (u, s, grpc::pb::RunState::Training)
            }
        };
        let view = GrpcView {
            core: &self.core,
            report: &self.report,
            actors: &self.actors,
            losses: &self.last_losses,
            version: self.versions.current(),
            run_id: self.run_id,
        };
        let started = self.started;
        server.update(|s| fill_status(s, &view, pb_state, ups, sps, started));
    }

    fn obey_control(&mut self) {
        let Some((_, control)) = &self.grpc else {
            return;
        };
        let asked: Vec<grpc::Control> = control.try_iter().collect();
        for c in asked {
            match c {
                grpc::Control::Save(reply) => {
                    let r = self
                        .checkpoint()
                        .map(|()| grpc::pb::SaveCheckpointReply {
                            path: checkpoint::dir_of(&self.opts.run_dir).display().to_string(),
                            epoch: self.core.counters().epoch as u32,
                            updates: self.core.agent().updates(),
                        })
                        .map_err(|e| e.to_string());
                    let _ = reply.send(r);
                }
                grpc::Control::Stop => {
                    eprintln!("learner: stop requested over gRPC");
                    self.stopping = true;
                    if let Some((server, _)) = &self.grpc {
                        server.update(|s| s.state = grpc::pb::RunState::Stopping as i32);
                    }
                }
            }
        }
    }

    /// Waits (up to `limit`, or until shutdown) for the evaluator's verdict on the last epoch,
    /// dropping episodes that still arrive; returns how many were dropped.
    pub fn await_final_eval(
        &mut self,
        limit: Duration,
        shutdown: &std::sync::atomic::AtomicBool,
    ) -> u64 {
        let final_epoch = self.core.counters().epoch;
        let deadline = Instant::now() + limit;
        let mut dropped = 0;
        while Instant::now() < deadline && !shutdown.load(std::sync::atomic::Ordering::Relaxed) {
            drain_evals(&self.evals_rx, self.run_id, &mut self.report);
            if self.report.epochs >= final_epoch {
                break;
            }
            let _ = self.epoch_tx.update_connections();
            dropped += self.discard_episodes();
            std::thread::sleep(Duration::from_millis(20));
        }
        dropped
    }

    /// Interrupted before the last epoch: tell actors and the evaluator to stop, keep what was
    /// learned.
    pub fn stop_early(&mut self) -> Result<(), Error> {
        self.broadcast(true)?;
        self.core.counters_mut().wall_s = self.wall_s();
        if self.core.counters().episodes > 0 {
            let _ = self.checkpoint(); // Said and counted; the stop goes on.
        }
        Ok(())
    }

    /// Actors waiting on a full queue get through, see the stop record between episodes and
    /// exit; without this they would wait for a learner that is gone. Returns episodes dropped.
    pub fn farewell(&mut self) -> u64 {
        let until = Instant::now() + Duration::from_millis(1500);
        let mut dropped = 0;
        while Instant::now() < until {
            let _ = self.weights_tx.update_connections();
            dropped += self.discard_episodes();
            std::thread::sleep(Duration::from_millis(20));
        }
        dropped
    }

    fn discard_episodes(&mut self) -> u64 {
        self.sources.iter_mut().map(|s| s.discard()).sum()
    }

    /// The final report and status.
    pub fn finish(mut self) -> ServeReport {
        self.report.episodes = self.core.counters().episodes;
        self.report.updates = self.core.agent().updates();
        self.report.weight_version = self.versions.current();
        // Where every actor's episodes went, for whoever checks the run's books.
        for a in &self.actors {
            eprintln!(
                "learner: actor {} over {}: {} sequence numbers: {} stored, {} rejected, {} lost \
                 in gaps, {} lost in a learner restart; {} resent duplicates",
                a.id,
                a.transport,
                a.sequences(),
                a.episodes,
                a.rejected,
                a.dropped,
                a.lost_in_restart,
                a.duplicates
            );
        }
        self.tell_status(RunState::Done);
        if self.grpc.is_some() {
            // Let watchers see the final state before the server goes away.
            std::thread::sleep(Duration::from_millis(300));
        }
        self.report
    }
}

/// Saves a checkpoint: the one way a serving learner writes one (periodic, on stop, asked for
/// over gRPC), always with where each actor's sequence stands. A failure (a full disk) leaves the
/// previous one intact: it is said and counted, and training goes on; the next checkpoint tries
/// again. The error is returned for a caller that must answer with it.
fn save_checkpoint(
    core: &LearnerCore,
    run_dir: &Path,
    actors: &[run_dir::ActorMark],
    report: &mut ServeReport,
) -> Result<(), Error> {
    let epoch = core.counters().epoch;
    let saved = checkpoint::save(core, run_dir, actors);
    match &saved {
        Ok(()) => {
            report.last_checkpoint_epoch = Some(epoch);
            report.last_checkpoint_failed = false;
        }
        Err(e) => {
            report.checkpoint_failures += 1;
            report.last_checkpoint_failed = true;
            let kept = report.last_checkpoint_epoch.map_or(
                "there is no earlier checkpoint of this session".to_string(),
                |ep| format!("the checkpoint of epoch {ep} is intact"),
            );
            eprintln!("learner: checkpoint at epoch {epoch} failed: {e}; {kept}; training goes on");
        }
    }
    saved
}

fn weights_record(
    core: &LearnerCore,
    run_id: u64,
    version: u64,
    epoch: u32,
    stop: bool,
    stats: EpochStats,
    out: &mut WeightsRecord,
) {
    let nets = core.agent().nets();
    let norm = core.normalizers();
    out.run_id = run_id;
    out.version = version;
    out.algo = algo_code(core.config().agent.algo);
    out.updates = core.agent().updates();
    out.epoch = epoch;
    out.stop = stop;
    out.sizes.clear();
    out.sizes
        .extend(nets.actor.spec().sizes.iter().map(|&s| s as u32));
    out.params.clear();
    out.params.extend_from_slice(nets.actor.params());
    for (dst, src) in [
        (&mut out.obs_mean, norm.obs.mean()),
        (&mut out.obs_std, norm.obs.std()),
        (&mut out.goal_mean, norm.goal.mean()),
        (&mut out.goal_std, norm.goal.std()),
    ] {
        dst.clear();
        dst.extend_from_slice(src);
    }
    out.stats = stats;
}
