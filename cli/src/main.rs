//! `fetchrl`: one command line for the whole system. Subcommands live in their own modules; this
//! file only parses and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench_cmd;
mod config_cmd;
mod dev_cmd;
#[cfg(test)]
mod docs_check;
mod env_cmd;
mod launch;
mod roles_cmd;
mod status_cmd;
mod train_cmd;

#[derive(Parser)]
#[command(
    name = "fetchrl",
    version = run_dir::starts::VERSION,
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
    /// The config.toml a run would get (--list: every field, its defaults and range).
    Config(config_cmd::ConfigArgs),
    /// Learning curves of runs (their metrics.jsonl) as an SVG.
    Plot(study::plot::PlotArgs),
    /// A grid of runs (tasks × algorithms × seeds), resumable, each cell tested at the end.
    Sweep(study::sweep::SweepArgs),
    /// The study's figures and tables from runs (a sweep's directory), beside the study's numbers.
    Report(study::report::ReportArgs),
    /// Where a finished run's time went: seconds per epoch of each process's phases.
    Profile(study::profile::ProfileArgs),
    /// Benchmarks: time to solve, learner updates, the transports, the learner's ingest ceiling.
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

/// This binary: the runs it starts (roles, a sweep's cells, a bench's seeds) are its own.
pub fn fetchrl_exe() -> anyhow::Result<std::path::PathBuf> {
    use anyhow::Context;
    std::env::current_exe().context("locating the fetchrl binary")
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Env { command } => env_cmd::run(command),
        Command::Bench { command } => bench_cmd::run(command),
        Command::Train(args) if args.single_process => train_cmd::train_single(args),
        Command::Train(args) => launch::train_distributed(&args),
        Command::Eval(args) => train_cmd::eval(args),
        Command::Config(args) => config_cmd::run(args),
        Command::Plot(args) => study::plot::run(args),
        Command::Sweep(args) => fetchrl_exe().and_then(|exe| study::sweep::run(args, &exe)),
        Command::Report(args) => study::report::run(args),
        Command::Profile(args) => study::profile::run(args),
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
