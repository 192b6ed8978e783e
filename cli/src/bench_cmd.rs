//! `fetchrl bench …`: the benchmarks' arguments and dispatch (the `bench` crate measures; time
//! to solve is the study's).

use anyhow::Result;
use clap::Subcommand;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// iceoryx2 transport: episode throughput (encode → shared memory → decode + validate) and
    /// weight-broadcast latency (publish → decoded and applied to a policy) for the 3×256 actor.
    Transport {
        #[arg(long, default_value_t = 20000)]
        episodes: usize,
        #[arg(long, default_value_t = 200)]
        broadcasts: usize,
        #[arg(long)]
        json: bool,
        /// The same over gRPC on loopback (the remote-actor path), plus status-call latency.
        #[arg(long)]
        grpc: bool,
    },
    /// Time learner updates (batch 256 by default) for one algorithm.
    Learner(bench::LearnerArgs),
    /// The learner's load ceiling: synthetic gRPC and shared-memory actors against a real
    /// learner on loopback (episodes/s stored, RSS, GetStatus latency, one stalled actor).
    Ingest(bench::ingest::IngestArgs),
    /// Wall time and core-seconds to solved (100 test episodes of one epoch ≥ 0.9, confirmed on
    /// 100 more) per seed, median and worst: each seed a fresh `fetchrl train`, stopped once solved.
    Solve(study::solve::SolveArgs),
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Transport {
            episodes,
            broadcasts,
            json,
            grpc,
        } => {
            if grpc {
                bench::grpc(episodes, broadcasts, json)
            } else {
                bench::transport(episodes, broadcasts, json)
            }
        }
        BenchCommand::Learner(args) => bench::learner(args),
        BenchCommand::Ingest(args) => bench::ingest::run(args, &crate::fetchrl_exe()?),
        BenchCommand::Solve(args) => study::solve::run(args, &crate::fetchrl_exe()?),
    }
}
