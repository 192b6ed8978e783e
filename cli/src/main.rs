//! `fetchrl`: one command line for the whole system. Subcommands live in their own modules; this
//! file only parses and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench_cmd;
mod bench_ingest;
mod bench_solve;
mod dev_cmd;
mod env_cmd;
mod launch;
mod plot_cmd;
mod profile_cmd;
mod provenance;
mod report_cmd;
mod roles_cmd;
mod status_cmd;
mod sweep_cmd;
mod train_cmd;
mod video;

#[derive(Parser)]
#[command(
    name = "fetchrl",
    version = provenance::VERSION,
    about = "Distributed off-policy RL for the MuJoCo Fetch tasks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect, replay and benchmark the Fetch environments.
    Env {
        #[command(subcommand)]
        command: env_cmd::EnvCommand,
    },
    /// Train a policy: learner, actors and evaluator as processes on this host (--single-process:
    /// all in this one).
    Train(train_cmd::TrainArgs),
    /// The learner process of a distributed run (started by `train`, or by hand / compose).
    Learner(roles_cmd::LearnerArgs),
    /// An actor process of a distributed run.
    Actor(roles_cmd::ActorArgs),
    /// The evaluator process of a distributed run.
    Evaluator(roles_cmd::EvaluatorArgs),
    /// A run's status over gRPC (table or JSON; --watch to follow; --stop, --checkpoint).
    Status(status_cmd::StatusArgs),
    /// Deterministic success rate of a checkpointed policy.
    Eval(train_cmd::EvalArgs),
    /// Learning curves of runs (their metrics.jsonl) as an SVG.
    Plot(plot_cmd::PlotArgs),
    /// A grid of runs (tasks × algorithms × seeds), resumable, each cell tested at the end.
    Sweep(sweep_cmd::SweepArgs),
    /// The study's figures and tables from runs (a sweep's directory), beside the study's numbers.
    Report(report_cmd::ReportArgs),
    /// Where a finished run's time went: seconds per epoch of each process's phases.
    Profile(profile_cmd::ProfileArgs),
    /// Benchmarks of the learning engine.
    Bench {
        #[command(subcommand)]
        command: bench_cmd::BenchCommand,
    },
    /// Developer tools (cross-check dumps).
    #[command(hide = true)]
    Dev {
        #[command(subcommand)]
        command: dev_cmd::DevCommand,
    },
}

/// Exit code for input the user can fix (bad scenario file, bad arguments).
pub const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Env { command } => env_cmd::run(command),
        Command::Bench { command } => bench_cmd::run(command),
        Command::Train(args) => train_cmd::train(args),
        Command::Eval(args) => train_cmd::eval(args),
        Command::Plot(args) => plot_cmd::run(args),
        Command::Sweep(args) => sweep_cmd::run(args),
        Command::Report(args) => report_cmd::run(args),
        Command::Profile(args) => profile_cmd::run(args),
        Command::Learner(args) => roles_cmd::learner(args),
        Command::Status(args) => status_cmd::run(args),
        Command::Actor(args) => roles_cmd::actor(args),
        Command::Evaluator(args) => roles_cmd::evaluator(args),
        Command::Dev { command } => dev_cmd::run(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("fetchrl: error: {err:#}");
            let bad_input = err
                .chain()
                .any(|c| c.downcast_ref::<env_cmd::BadScenario>().is_some());
            ExitCode::from(if bad_input { EXIT_BAD_INPUT } else { 1 })
        }
    }
}
