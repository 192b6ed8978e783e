//! What the learner process is told (its options) and what it says when it exits (its report,
//! its refusals, where its time went).

use std::path::PathBuf;
use std::time::Duration;

use transport::IpcConfig;

/// How the learner process runs.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub run_dir: PathBuf,
    pub ipc: IpcConfig,
    /// Updates between weight broadcasts (default: one cycle = `updates_per_episode`).
    pub broadcast_every: u64,
    /// How long to wait for the evaluator's verdict on the last epoch before exiting.
    pub final_eval_timeout: Duration,
    /// When the configured gRPC address is taken, serve on a free port of the same host instead
    /// (written to `grpc.addr`): for local runs side by side, which would otherwise race for the
    /// default port. Off for a learner that remote actors find at a fixed address.
    pub grpc_fallback: bool,
    /// The core was restored from the run's checkpoint: so is the learner's view of its actors.
    pub resumed: bool,
}

/// Counts of refused input, by reason class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refusals {
    pub rejected: u64,
    pub dropped: u64,
}

/// What the learner did.
#[derive(Debug, Clone, Default)]
pub struct ServeReport {
    /// (epoch, success rate) from the evaluator, in arrival order.
    pub history: Vec<(u32, f64)>,
    pub epochs: usize,
    pub episodes: u64,
    pub updates: u64,
    pub refusals: Refusals,
    pub last_success: Option<f64>,
    pub weight_version: u64,
    /// Checkpoints that could not be written (a full disk): said, counted, training went on.
    pub checkpoint_failures: u64,
    /// The epoch of the last checkpoint written, and whether the last attempt failed.
    pub last_checkpoint_epoch: Option<usize>,
    pub last_checkpoint_failed: bool,
    /// The epochs this learner started from (a restarted or resumed learner starts past 0) and
    /// ended at.
    pub first_epoch: usize,
    pub last_epoch: usize,
    pub times: LearnerTimes,
}

/// Where the learner's time went over its life (`fetchrl profile`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LearnerTimes {
    /// Gradient updates (sampling the replay batch included).
    pub updates: Duration,
    /// Taking episodes from the actors and storing them with HER.
    pub ingest: Duration,
    /// Broadcasting weights, publishing status, taking evaluations, checkpoints.
    pub housekeeping: Duration,
    /// No update owed and no episode waiting: waiting for the actors.
    pub idle: Duration,
    /// After the last epoch: waiting for the evaluator's verdict, saying goodbye.
    pub closing: Duration,
    pub total: Duration,
}

impl ServeReport {
    /// This life's line of the run's profile, phase by phase.
    pub fn life(&self) -> run_dir::profile::Life {
        let t = &self.times;
        run_dir::profile::Life::new("learner", (self.first_epoch, self.last_epoch), t.total)
            .phase("updates", t.updates)
            .phase("ingest (episodes into the HER replay)", t.ingest)
            .phase(
                "broadcasts, status, evaluations, checkpoints",
                t.housekeeping,
            )
            .phase("idle: no update owed, no episode waiting", t.idle)
            .phase("after the last epoch", t.closing)
    }
}
