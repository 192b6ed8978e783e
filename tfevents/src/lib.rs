//! TensorBoard event files, so `tensorboard --logdir runs/` shows fetchrl runs.
//!
//! A file `events.out.tfevents.<secs>.<host>.<pid>.<suffix>` is a sequence of TFRecords —
//! `u64 length (LE)`, `u32 masked crc32c(length)`, the bytes, `u32 masked crc32c(bytes)` — each
//! an `Event` protobuf. The messages below carry the field numbers of TensorFlow's
//! `tensorflow/core/util/event.proto` and `framework/summary.proto`, reduced to what scalars need:
//! the first event holds `file_version = "brain.Event:2"`, every later one a `Summary` of
//! `simple_value`s.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

/// `tensorflow.Event`, the fields scalars use.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "What", tags = "3, 5")]
    pub what: Option<What>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    /// Only in the first event of a file.
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<Value>,
}

/// `tensorflow.Summary.Value` with a scalar.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Value {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// The `file_version` TensorBoard expects in the first event.
pub const FILE_VERSION: &str = "brain.Event:2";

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: record {index}: {message}")]
    Corrupt {
        path: String,
        index: usize,
        message: String,
    },
}

/// TFRecord's CRC mask: rotate right by 15, add a constant (so CRCs of CRCs stay well spread).
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends scalars to one event file. Each `flush` makes what was added visible to a
/// TensorBoard that is watching.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
    buf: Vec<u8>,
}

impl EventWriter {
    /// Creates `dir` if needed and a new event file in it; `suffix` names the writer (two
    /// writers in one second get distinct files).
    pub fn create(dir: &Path, suffix: &str) -> Result<Self, Error> {
        let io = |source| Error::Io {
            path: dir.display().to_string(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_string())
            .ok()
            .filter(|h| !h.is_empty())
            .unwrap_or_else(|| "localhost".into());
        let name = format!(
            "events.out.tfevents.{:010}.{host}.{}.{suffix}",
            now.as_secs(),
            std::process::id()
        );
        let path = dir.join(name);
        let file = File::create(&path).map_err(|source| Error::Io {
            path: path.display().to_string(),
            source,
        })?;
        let mut w = EventWriter {
            out: BufWriter::new(file),
            path,
            buf: Vec::new(),
        };
        w.write(&Event {
            wall_time: now.as_secs_f64(),
            step: 0,
            what: Some(What::FileVersion(FILE_VERSION.into())),
        })?;
        w.flush()?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event holding every `(tag, value)` at `step`.
    pub fn scalars(
        &mut self,
        step: i64,
        wall_time: f64,
        values: &[(&str, f64)],
    ) -> Result<(), Error> {
        let value = values
            .iter()
            .map(|&(tag, v)| Value {
                tag: tag.to_string(),
                simple_value: Some(v as f32),
            })
            .collect();
        self.write(&Event {
            wall_time,
            step,
            what: Some(What::Summary(Summary { value })),
        })
    }

    fn write(&mut self, event: &Event) -> Result<(), Error> {
        self.buf.clear();
        event.encode(&mut self.buf).expect("a Vec grows as needed");
        let len = (self.buf.len() as u64).to_le_bytes();
        let r = self
            .out
            .write_all(&len)
            .and_then(|()| self.out.write_all(&masked_crc(&len).to_le_bytes()))
            .and_then(|()| self.out.write_all(&self.buf))
            .and_then(|()| self.out.write_all(&masked_crc(&self.buf).to_le_bytes()));
        r.map_err(|source| self.io(source))
    }

    pub fn flush(&mut self) -> Result<(), Error> {
        self.out.flush().map_err(|source| self.io(source))
    }

    fn io(&self, source: std::io::Error) -> Error {
        Error::Io {
            path: self.path.display().to_string(),
            source,
        }
    }
}

/// Reads every event of a file, checking both CRCs of each record.
pub fn read_events(path: &Path) -> Result<Vec<Event>, Error> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| Error::Io {
            path: path.display().to_string(),
            source,
        })?;
    let mut events = Vec::new();
    let mut rest = &bytes[..];
    while !rest.is_empty() {
        let corrupt = |message: &str| Error::Corrupt {
            path: path.display().to_string(),
            index: events.len(),
            message: message.into(),
        };
        if rest.len() < 12 {
            return Err(corrupt("truncated header"));
        }
        let (len_bytes, crc) = (&rest[..8], &rest[8..12]);
        if masked_crc(len_bytes).to_le_bytes() != crc {
            return Err(corrupt("length CRC mismatch"));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes")) as usize;
        let body = rest
            .get(12..12 + len)
            .ok_or_else(|| corrupt("truncated body"))?;
        let crc = rest
            .get(12 + len..16 + len)
            .ok_or_else(|| corrupt("truncated body CRC"))?;
        if masked_crc(body).to_le_bytes() != crc {
            return Err(corrupt("body CRC mismatch"));
        }
        events.push(Event::decode(body).map_err(|e| corrupt(&e.to_string()))?);
        rest = &rest[16 + len..];
    }
    Ok(events)
}
