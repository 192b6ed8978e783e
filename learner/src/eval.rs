//! `fetchrl eval`: deterministic test episodes of a run's checkpointed policy (or of its target
//! actor, or of the policy that passed its solve check), with seeds past the run's own, and on
//! Pick-and-Place the success split by where the goal is; optionally rendered into a video.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use evaluator::video::Video;
use fetch_env::{Assets, FetchEnv};
use run_dir::eval::{CheckPassed, EvalReport, GoalShare, TestedPolicy};

use crate::{checkpoint, Error, EvalResult, Trainer};

/// What to test, and how.
pub struct EvalOptions {
    pub episodes: usize,
    /// The checkpoint's actor when none.
    pub policy: Option<TestedPolicy>,
    /// Render the episodes into this video (`.gif`, or `.mp4` with ffmpeg), this many pixels
    /// square.
    pub video: Option<(PathBuf, usize)>,
}

/// What a video of the test cost.
#[derive(Debug, Clone)]
pub struct VideoMade {
    pub path: PathBuf,
    pub frames: usize,
    pub size: usize,
    pub render: Duration,
    pub encode: Duration,
}

/// Tests the checkpoint of `run`.
pub fn eval_checkpoint(
    run: &Path,
    opts: &EvalOptions,
    assets: &Assets,
) -> Result<(EvalReport, Option<VideoMade>), Error> {
    if opts.episodes == 0 {
        return Err(Error::Config("--episodes must be positive".into()));
    }
    let cfg = checkpoint::load_config(run)?;
    let mut trainer = Trainer::new(cfg, assets)?;
    checkpoint::restore(trainer.core_mut(), run)?;
    trainer.sync_policy();
    let mut solved = None;
    match opts.policy {
        Some(TestedPolicy::Solved) => solved = Some(trainer.use_solved_policy(run)?),
        Some(TestedPolicy::Target) if !trainer.use_target_policy() => {
            return Err(Error::Config(format!(
                "--target: {} keeps no target actor (SAC acts with its actor only)",
                trainer.config().agent.algo
            )))
        }
        _ => {}
    }
    // Test seeds of an epoch past the run's own, so these episodes are new to it.
    let epoch = usize::MAX >> 24;
    let mut split = GoalSplit::default();
    let (r, video) = match &opts.video {
        None => {
            let (r, ()) =
                trainer.evaluate_observed(epoch, opts.episodes, |_| (), &mut |_, env, i, s| {
                    split.observe(env, i, s)
                });
            (r, None)
        }
        Some((path, size)) => {
            let (r, made) = record(&mut trainer, epoch, opts.episodes, path, *size, &mut split)?;
            (r, Some(made))
        }
    };
    let spec = trainer.config().task.spec();
    let by_goal = spec.target_in_the_air && spec.has_object;
    let report = EvalReport {
        task: trainer.config().task,
        algo: trainer.config().agent.algo,
        epoch: solved.map_or(trainer.counters().epoch, |at| at.epoch),
        episodes: opts.episodes,
        success_rate: r.success_rate,
        mean_final_distance: r.mean_final_distance,
        policy: opts.policy,
        solve_check: solved.map(|at| CheckPassed {
            episodes: at.episodes,
            success_rate: at.success_rate,
        }),
        goal_in_the_air: by_goal.then(|| split.of(true)),
        goal_on_the_table: by_goal.then(|| split.of(false)),
    };
    Ok((report, video))
}

/// Each test episode's goal (in the air or on the table) and final success: Pick-and-Place's
/// success split so says whether a policy lifts at all, or only pushes.
#[derive(Debug, Default)]
struct GoalSplit {
    /// Per episode: (goal in the air, success at the last step seen).
    episodes: Vec<(bool, bool)>,
}

impl GoalSplit {
    /// Called after each reset and step of test episode `i`.
    fn observe(&mut self, env: &FetchEnv, i: usize, success: bool) {
        match self.episodes.get_mut(i) {
            Some(e) => e.1 = success,
            None => self.episodes.push((env.goal_in_the_air(), success)),
        }
    }

    /// The success of the episodes whose goal is (or is not) in the air.
    fn of(&self, air: bool) -> GoalShare {
        let (n, ok) = self
            .episodes
            .iter()
            .filter(|e| e.0 == air)
            .fold((0usize, 0usize), |(n, ok), e| {
                (n + 1, ok + usize::from(e.1))
            });
        GoalShare {
            episodes: n,
            success_rate: (n > 0).then(|| ok as f64 / n as f64),
        }
    }
}

/// The test episodes, rendered into a video as they run.
fn record(
    trainer: &mut Trainer,
    epoch: usize,
    episodes: usize,
    path: &Path,
    size: usize,
    split: &mut GoalSplit,
) -> Result<(EvalResult, VideoMade), Error> {
    if !(16..=2048).contains(&size) {
        return Err(Error::Config(format!(
            "--video-size {size}: between 16 and 2048 pixels"
        )));
    }
    let video = Video::create(path, size, size).map_err(|e| Error::Video(e.to_string()))?;
    let (r, state) = trainer.evaluate_observed(
        epoch,
        episodes,
        |env| env.renderer(size, size).map(|r| (r, video)),
        &mut |state: &mut Result<(mujoco::Renderer, Video), mujoco::RenderError>,
              env,
              episode,
              success| {
            split.observe(env, episode, success);
            if let Ok((renderer, video)) = state {
                let t = Instant::now();
                let frame = env.render(renderer);
                video.push(frame, episode, success, t.elapsed());
            }
        },
    );
    let (_, video) = state.map_err(|e| Error::Video(format!("offscreen rendering: {e}")))?;
    let (frames, render, encode) = (video.frames, video.render_time, video.encode_time);
    let path = video.finish().map_err(|e| Error::Video(e.to_string()))?;
    let made = VideoMade {
        path,
        frames,
        size,
        render,
        encode,
    };
    Ok((r, made))
}
