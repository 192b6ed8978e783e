//! A run directory's files as types, each with one reader and one writer, and one error policy:
//! a file that cannot be read or does not hold what it should is an [`Error`] naming the file
//! (and, in a JSON-lines file, the line). Learner, evaluator, actors, the study tools and the
//! command line all go through here; nothing else parses these files.
//!
//! | file | module | written by |
//! |---|---|---|
//! | `config.toml` | [`config`] | `train`, `learner --init`, a gRPC actor (the learner's copy) |
//! | `metrics.jsonl` | [`metrics`] | the evaluator (or the single-process trainer), one line an epoch |
//! | `eval.json`, `eval-target.json` | [`eval`] | `fetchrl eval` as a sweep keeps it |
//! | `profile/<process>.jsonl` | [`profile`] | every process, one line a life, at exit |
//! | `checkpoint/` | [`checkpoint`] | the learner (or trainer): state, tensors, replay, config |
//! | `solved-policy.safetensors` | [`solved`] | whoever ran the passing solve check |
//! | `grpc.addr` | [`addr`] | the learner, once its status is filled |
//! | `starts.jsonl` | [`starts`] | `train`, each time it starts on the directory |
//! | `sweep.json` (a grid's directory) | [`sweep`] | `fetchrl sweep` |
//!
//! Beside these, `tb/` holds TensorBoard event files (the `tfevents` crate), `epochs/` the
//! epoch-end weights spooled for the evaluator and `weights.lease` the learner's weight versions
//! (each read and written in one module of `transport` and `learner`), and `logs/` the processes'
//! output.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

pub mod addr;
pub mod checkpoint;
pub mod config;
pub mod eval;
pub mod metrics;
pub mod profile;
pub mod solved;
pub mod starts;
pub mod sweep;

pub use checkpoint::{ActorMark, Counters};
pub use eval::EvalReport;
pub use metrics::{Confirmation, EpochMetrics, SolveCheck};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The I/O error is part of the message, not a source, so a chain prints it once.
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    /// A line of a JSON-lines file that does not hold its record.
    #[error("{path}:{line}: {message}")]
    Line {
        path: String,
        line: usize,
        message: String,
    },
    /// A file that does not hold what it should.
    #[error("{path}: {message}")]
    Bad { path: String, message: String },
}

impl Error {
    /// The file is not there (a run that has not written it yet).
    pub fn is_not_found(&self) -> bool {
        matches!(self, Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound)
    }

    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
        move |error| Error::Io {
            path: path.display().to_string(),
            error,
        }
    }

    pub(crate) fn bad(path: &Path, message: impl Into<String>) -> Error {
        Error::Bad {
            path: path.display().to_string(),
            message: message.into(),
        }
    }
}

/// Writes `bytes` to `path` whole or not at all: a temporary file beside it (named for this
/// process, so two writers never share one), renamed over it. A reader polling for the file
/// (the run's other processes wait for `config.toml`) never sees it half written.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(Error::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path)(e)
    })
}

/// The records of a JSON-lines file, one a line. Only whole lines count: a last line without its
/// newline is one a writer has not finished (it may be appending now), not a bad one. Any whole
/// line that does not parse is an error naming the file and the line.
pub(crate) fn read_lines<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, Error> {
    let text = std::fs::read_to_string(path).map_err(Error::io(path))?;
    let whole = match text.rfind('\n') {
        Some(end) => &text[..end],
        None => "",
    };
    whole
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| Error::Line {
                path: path.display().to_string(),
                line: i + 1,
                message: e.to_string(),
            })
        })
        .collect()
}

/// As [`read_lines`], with a missing file read as none.
pub(crate) fn read_lines_or_none<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, Error> {
    match read_lines(path) {
        Err(e) if e.is_not_found() => Ok(Vec::new()),
        other => other,
    }
}

/// Appends one record as a line (the directory is made when missing).
pub(crate) fn append_line<T: Serialize>(path: &Path, record: &T) -> Result<(), Error> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
    }
    let line = serde_json::to_string(record).map_err(|e| Error::bad(path, e.to_string()))?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(Error::io(path))?;
    writeln!(f, "{line}").map_err(Error::io(path))
}

/// A JSON file's record.
pub(crate) fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, Error> {
    let text = std::fs::read_to_string(path).map_err(Error::io(path))?;
    serde_json::from_str(&text).map_err(|e| Error::bad(path, e.to_string()))
}

/// Writes a record as pretty JSON, whole or not at all.
pub(crate) fn write_json<T: Serialize>(path: &Path, record: &T) -> Result<(), Error> {
    let mut text =
        serde_json::to_string_pretty(record).map_err(|e| Error::bad(path, e.to_string()))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
pub(crate) fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fetchrl-rundir-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Deserialize, serde::Serialize)]
    struct Rec {
        n: u32,
    }

    #[test]
    fn a_bad_line_is_named_by_file_and_line_and_an_unfinished_last_line_is_not_read() {
        let dir = scratch("lines");
        let path = dir.join("x.jsonl");
        std::fs::write(&path, "{\"n\":1}\n\n{\"n\":2}\n{\"n\":3").unwrap();
        let got: Vec<Rec> = read_lines(&path).unwrap();
        assert_eq!(got, [Rec { n: 1 }, Rec { n: 2 }]);
        std::fs::write(&path, "{\"n\":1}\n{\"n\":\n{\"n\":3}\n").unwrap();
        let err = read_lines::<Rec>(&path).unwrap_err().to_string();
        assert!(err.starts_with(&format!("{}:2: ", path.display())), "{err}");
        let missing = read_lines::<Rec>(&dir.join("none.jsonl")).unwrap_err();
        assert!(missing.is_not_found(), "{missing}");
        assert!(read_lines_or_none::<Rec>(&dir.join("none.jsonl"))
            .unwrap()
            .is_empty());
        append_line(&dir.join("sub/y.jsonl"), &Rec { n: 9 }).unwrap();
        assert_eq!(
            read_lines::<Rec>(&dir.join("sub/y.jsonl")).unwrap(),
            [Rec { n: 9 }]
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
