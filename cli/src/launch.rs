//! `fetchrl train` as the embedded local default: the run's config resolved and written, then
//! one learner, N actors and one evaluator as child processes on this host (`learner::local`),
//! shown as one progress bar, Ctrl-C forwarded to every child, and a non-zero exit when any child
//! fails.

use std::time::Instant;

use anyhow::{bail, Result};
use indicatif::{ProgressBar, ProgressStyle};
use learner::local::{Ending, LocalRun};
use learner::{checkpoint, TrainConfig};
use transport::wire::StatusRecord;

use crate::train_cmd::{cores, prepare_run, TrainArgs};

pub fn train_distributed(args: &TrainArgs) -> Result<()> {
    crate::train_cmd::check_resume(args)?;
    let started = Instant::now();
    let actors = args
        .actors
        .unwrap_or_else(|| cores().saturating_sub(1).max(1));
    let (cfg, run, resume) = match &args.resume {
        Some(run) => {
            let mut cfg = checkpoint::load_config(run)?;
            if let Some(e) = args.spec.epochs {
                cfg.epochs = e;
            }
            run_dir::config::write(run, &cfg)?;
            (cfg, run.clone(), true)
        }
        None => {
            let probe = crate::train_cmd::resolve_run(&args.spec, 1)?;
            let threads = learner::placement::learner_threads(&probe, cores(), actors);
            let cfg = prepare_run(&args.spec, &args.out, threads)?;
            (cfg, args.out.clone(), false)
        }
    };
    crate::train_cmd::record_start(&run, resume)?;
    if args.until_solved && resume && learner::local::solved(&run) {
        eprintln!(
            "{} is solved already: {}",
            run.display(),
            crate::train_cmd::STOPPED_SOLVED
        );
        return crate::train_cmd::summarise(&run, started.elapsed(), args.json);
    }
    let shutdown = learner::local::shutdown_flag()?;
    let fetchrl = crate::fetchrl_exe()?;
    let local = LocalRun {
        fetchrl: &fetchrl,
        run: &run,
        cfg: &cfg,
        resume,
        actors,
        envs_per_actor: args.envs_per_actor,
        until_solved: args.until_solved,
    };
    eprintln!(
        "training {} with {} ({} preset), seed {}, {} epochs: learner ({} thread(s), {}) + {actors} actor(s) + evaluator, MuJoCo {}, fetchrl {} → {} (logs in {})",
        cfg.task, cfg.agent.algo, cfg.preset, cfg.seed, cfg.epochs, cfg.agent.threads,
        crate::train_cmd::products(cfg.agent.matmul), mujoco::version_string(),
        run_dir::starts::COMMIT, run.display(), run.join("logs").display()
    );
    let mut bar = StatusBar::new(&cfg, args.quiet);
    let ending = local.run(&shutdown, &mut |s| bar.show(s))?;
    bar.bar.finish_and_clear();
    match ending {
        Ending::Failed(f) => bail!("training stopped: {f}"),
        Ending::Solved => eprintln!("{}", crate::train_cmd::STOPPED_SOLVED),
        Ending::Finished => {}
    }
    crate::train_cmd::summarise(&run, started.elapsed(), args.json)
}

/// A local run's progress line, from the learner's status records.
struct StatusBar {
    bar: ProgressBar,
    quiet: bool,
    /// The status record the progress line last showed, and when.
    last: Option<(Instant, StatusRecord)>,
    /// The last epoch printed with `--quiet`.
    shown_epoch: u32,
}

impl StatusBar {
    fn new(cfg: &TrainConfig, quiet: bool) -> StatusBar {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(cfg.epochs as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} epochs  {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        StatusBar {
            bar,
            quiet,
            last: None,
            shown_epoch: 0,
        }
    }

    /// Takes in the run's latest status: rates over at least a second, or a new epoch.
    fn show(&mut self, s: &StatusRecord) {
        let now = Instant::now();
        let Some((t0, s0)) = &self.last else {
            self.last = Some((now, *s));
            return;
        };
        let dt = now.duration_since(*t0).as_secs_f64().max(1e-3);
        if dt <= 1.0 && s.epoch == s0.epoch {
            return;
        }
        self.bar.set_position(u64::from(s.epoch));
        self.bar.set_message(format!(
            "success {:.2}  {:.0} env steps/s  {:.0} updates/s  refused {} dropped {}",
            s.last_success,
            (s.env_steps - s0.env_steps) as f64 / dt,
            (s.updates - s0.updates) as f64 / dt,
            s.rejected,
            s.dropped
        ));
        if self.quiet && s.epoch != self.shown_epoch {
            eprintln!(
                "epoch {} of {}: {} env steps, {} updates, last success {:.2}",
                s.epoch, s.epochs, s.env_steps, s.updates, s.last_success
            );
            self.shown_epoch = s.epoch;
        }
        self.last = Some((now, *s));
    }
}
