//! Videos of a policy: every reset and step of the test episodes rendered offscreen from the
//! Fetch default camera, a bar along the top marking success (green while `is_success`, red
//! otherwise), written as an animated GIF or, through `ffmpeg`, an MP4.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// Frames per second: one frame per env step (dt = 0.04 s).
const FPS: u16 = 25;
/// The last frame of each episode is held this long, so its outcome can be read.
const HOLD_CS: u16 = 60;
/// The success bar's height as a fraction of the frame.
const BAR: f64 = 0.04;

enum Sink {
    Gif(gif::Encoder<BufWriter<File>>),
    Mp4 { child: Child, stdin: ChildStdin },
}

/// A video being written, with what its frames cost.
pub struct Video {
    sink: Sink,
    path: PathBuf,
    width: usize,
    height: usize,
    /// The previous frame, written once the next one shows whether it ended an episode.
    pending: Option<Vec<u8>>,
    pending_episode: usize,
    pub frames: usize,
    pub render_time: Duration,
    pub encode_time: Duration,
    /// The first failure, kept so the episode loop need not stop mid-episode.
    error: Option<anyhow::Error>,
}

impl Video {
    /// `.gif` or `.mp4` (needs `ffmpeg` on PATH), by the path's extension.
    pub fn create(path: &Path, width: usize, height: usize) -> Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let sink = match ext {
            "gif" => {
                let file =
                    File::create(path).with_context(|| format!("creating {}", path.display()))?;
                let mut enc =
                    gif::Encoder::new(BufWriter::new(file), width as u16, height as u16, &[])
                        .context("starting the GIF")?;
                enc.set_repeat(gif::Repeat::Infinite)?;
                Sink::Gif(enc)
            }
            "mp4" => {
                let mut child = Command::new("ffmpeg")
                    .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
                    .args(["-s", &format!("{width}x{height}"), "-r", &FPS.to_string(), "-i", "-"])
                    .args(["-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
                    .arg(path)
                    .stdin(Stdio::piped())
                    .spawn()
                    .context("an .mp4 video needs ffmpeg on PATH (apt-get install ffmpeg); .gif needs nothing")?;
                let stdin = child.stdin.take().expect("piped stdin");
                Sink::Mp4 { child, stdin }
            }
            _ => bail!(
                "--video {}: the name must end in .gif or .mp4",
                path.display()
            ),
        };
        Ok(Video {
            sink,
            path: path.to_path_buf(),
            width,
            height,
            pending: None,
            pending_episode: 0,
            frames: 0,
            render_time: Duration::ZERO,
            encode_time: Duration::ZERO,
            error: None,
        })
    }

    /// Adds one rendered frame of `episode`, marking success on it.
    pub fn push(&mut self, frame: &[u8], episode: usize, success: bool, rendered_in: Duration) {
        self.render_time += rendered_in;
        self.frames += 1;
        let mut frame = frame.to_vec();
        mark(&mut frame, self.width, self.height, success);
        if let Some(prev) = self.pending.take() {
            // A new episode began: the previous frame ended the last one and is held.
            let hold = episode != self.pending_episode;
            self.write(&prev, hold);
        }
        self.pending = Some(frame);
        self.pending_episode = episode;
    }

    fn write(&mut self, frame: &[u8], hold: bool) {
        if self.error.is_some() {
            return;
        }
        let t = Instant::now();
        let r: Result<()> = match &mut self.sink {
            Sink::Gif(enc) => {
                let mut f =
                    gif::Frame::from_rgb_speed(self.width as u16, self.height as u16, frame, 10);
                f.delay = if hold { HOLD_CS } else { 100 / FPS };
                enc.write_frame(&f).map_err(Into::into)
            }
            Sink::Mp4 { stdin, .. } => {
                let copies = if hold {
                    usize::from(HOLD_CS * FPS / 100)
                } else {
                    1
                };
                (0..copies)
                    .try_for_each(|_| stdin.write_all(frame))
                    .map_err(Into::into)
            }
        };
        self.encode_time += t.elapsed();
        if let Err(e) = r {
            self.error = Some(e.context(format!("writing {}", self.path.display())));
        }
    }

    /// Writes the last frame (held) and closes the file.
    pub fn finish(mut self) -> Result<PathBuf> {
        if let Some(last) = self.pending.take() {
            self.write(&last, true);
        }
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        match self.sink {
            Sink::Gif(enc) => {
                enc.into_inner()?.flush()?;
            }
            Sink::Mp4 { mut child, stdin } => {
                drop(stdin);
                let status = child.wait()?;
                anyhow::ensure!(status.success(), "ffmpeg exited with {status}");
            }
        }
        Ok(self.path)
    }
}

/// Paints the success bar along the top: green while the goal is reached, red otherwise.
fn mark(frame: &mut [u8], width: usize, height: usize, success: bool) {
    let rows = ((height as f64 * BAR).ceil() as usize).max(2);
    let colour = if success {
        [40, 200, 60]
    } else {
        [210, 40, 40]
    };
    for px in frame[..rows * width * 3].chunks_exact_mut(3) {
        px.copy_from_slice(&colour);
    }
}
