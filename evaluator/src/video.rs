//! Videos of a policy: every reset and step of the test episodes rendered offscreen from the
//! Fetch default camera, a bar along the top marking success (green while `is_success`, red
//! otherwise), written as an animated GIF or, through `ffmpeg`, an MP4.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

/// Why a video could not be made; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("{path}: the name must end in .gif or .mp4")]
    Kind { path: String },
    #[error(
        "{path}: an .mp4 video needs ffmpeg on PATH (apt-get install ffmpeg; .gif needs \
         nothing): {source}"
    )]
    NoFfmpeg {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Write { path: String, message: String },
}

type Result<T> = std::result::Result<T, VideoError>;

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
    /// The frame buffer before last, reused for the next frame.
    spare: Vec<u8>,
    pending_episode: usize,
    pub frames: usize,
    pub render_time: Duration,
    pub encode_time: Duration,
    /// The first failure, kept so the episode loop need not stop mid-episode.
    error: Option<VideoError>,
}

impl Video {
    /// `.gif` or `.mp4` (needs `ffmpeg` on PATH), by the path's extension.
    pub fn create(path: &Path, width: usize, height: usize) -> Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let failed = |e: &dyn std::fmt::Display| VideoError::Write {
            path: path.display().to_string(),
            message: e.to_string(),
        };
        let sink = match ext {
            "gif" => {
                let file = File::create(path).map_err(|e| failed(&e))?;
                let mut enc =
                    gif::Encoder::new(BufWriter::new(file), width as u16, height as u16, &[])
                        .map_err(|e| failed(&e))?;
                enc.set_repeat(gif::Repeat::Infinite)
                    .map_err(|e| failed(&e))?;
                Sink::Gif(enc)
            }
            "mp4" => {
                let mut child = Command::new("ffmpeg")
                    .args([
                        "-loglevel",
                        "error",
                        "-y",
                        "-f",
                        "rawvideo",
                        "-pix_fmt",
                        "rgb24",
                    ])
                    .args([
                        "-s",
                        &format!("{width}x{height}"),
                        "-r",
                        &FPS.to_string(),
                        "-i",
                        "-",
                    ])
                    .args([
                        "-pix_fmt",
                        "yuv420p",
                        "-vf",
                        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                    ])
                    .arg(path)
                    .stdin(Stdio::piped())
                    .spawn()
                    .map_err(|source| VideoError::NoFfmpeg {
                        path: path.display().to_string(),
                        source,
                    })?;
                let stdin = child.stdin.take().expect("piped stdin");
                Sink::Mp4 { child, stdin }
            }
            _ => {
                return Err(VideoError::Kind {
                    path: path.display().to_string(),
                })
            }
        };
        Ok(Video {
            sink,
            path: path.to_path_buf(),
            width,
            height,
            pending: None,
            spare: Vec::new(),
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
        let mut next = std::mem::take(&mut self.spare);
        next.clear();
        next.extend_from_slice(frame);
        mark(&mut next, self.width, self.height, success);
        if let Some(prev) = self.pending.take() {
            // A new episode began: the previous frame ended the last one and is held.
            let hold = episode != self.pending_episode;
            self.write(&prev, hold);
            self.spare = prev;
        }
        self.pending = Some(next);
        self.pending_episode = episode;
    }

    fn write(&mut self, frame: &[u8], hold: bool) {
        if self.error.is_some() {
            return;
        }
        let t = Instant::now();
        let r: std::result::Result<(), String> = match &mut self.sink {
            Sink::Gif(enc) => {
                let mut f =
                    gif::Frame::from_rgb_speed(self.width as u16, self.height as u16, frame, 10);
                f.delay = if hold { HOLD_CS } else { 100 / FPS };
                enc.write_frame(&f).map_err(|e| e.to_string())
            }
            Sink::Mp4 { stdin, .. } => {
                let copies = if hold {
                    usize::from(HOLD_CS * FPS / 100)
                } else {
                    1
                };
                (0..copies)
                    .try_for_each(|_| stdin.write_all(frame))
                    .map_err(|e| e.to_string())
            }
        };
        self.encode_time += t.elapsed();
        if let Err(message) = r {
            self.error = Some(VideoError::Write {
                path: self.path.display().to_string(),
                message,
            });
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
        let failed = |message: String| VideoError::Write {
            path: self.path.display().to_string(),
            message,
        };
        match self.sink {
            Sink::Gif(enc) => {
                let mut file = enc.into_inner().map_err(|e| failed(e.to_string()))?;
                file.flush().map_err(|e| failed(e.to_string()))?;
            }
            Sink::Mp4 { mut child, stdin } => {
                drop(stdin);
                let status = child.wait().map_err(|e| failed(e.to_string()))?;
                if !status.success() {
                    return Err(failed(format!("ffmpeg exited with {status}")));
                }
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
