//! Epoch-end weights kept on disk (`RUN/epochs/NNNNNNNN.weights`) until the evaluator has scored
//! them. The shared-memory queue alone loses epochs: an evaluator slower than the learner falls
//! more than a queue behind, and a restarted one gets only the newest record. The learner writes
//! each epoch's record here before it publishes it; the evaluator takes the next epoch from here
//! when it can, and removes what it has scored.

use std::path::{Path, PathBuf};

/// Records kept at most: an evaluator gone for longer misses the oldest (the learner never
/// waits for it, and the disk stays bounded).
pub const KEEP: usize = 64;

#[derive(Debug, Clone)]
pub struct EpochSpool {
    dir: PathBuf,
}

impl EpochSpool {
    pub fn new(run_dir: &Path) -> EpochSpool {
        EpochSpool {
            dir: run_dir.join("epochs"),
        }
    }

    fn path(&self, epoch: u32) -> PathBuf {
        self.dir.join(format!("{epoch:08}.weights"))
    }

    /// Keeps `record` for `epoch` (whole or not at all: written aside, then renamed), and drops
    /// the oldest beyond [`KEEP`]; returns the epochs dropped unscored.
    pub fn put(&self, epoch: u32, record: &[u8]) -> std::io::Result<Vec<u32>> {
        std::fs::create_dir_all(&self.dir)?;
        let tmp = self.dir.join(format!(".{epoch:08}.tmp"));
        std::fs::write(&tmp, record)?;
        std::fs::rename(&tmp, self.path(epoch))?;
        let kept = self.epochs();
        let dropped = kept[..kept.len().saturating_sub(KEEP)].to_vec();
        for &old in &dropped {
            let _ = std::fs::remove_file(self.path(old));
        }
        Ok(dropped)
    }

    /// The record of `epoch`, if it is kept.
    pub fn take(&self, epoch: u32) -> Option<Vec<u8>> {
        std::fs::read(self.path(epoch)).ok()
    }

    fn stop_path(&self) -> PathBuf {
        self.dir.join("stop.record")
    }

    /// Keeps the learner's stop record (whole or not at all), for an evaluator that missed it on
    /// the weights service.
    pub fn put_stop(&self, record: &[u8]) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let tmp = self.dir.join(".stop.tmp");
        std::fs::write(&tmp, record)?;
        std::fs::rename(&tmp, self.stop_path())
    }

    /// The stop record a learner left, if any.
    pub fn stop(&self) -> Option<Vec<u8>> {
        std::fs::read(self.stop_path()).ok()
    }

    /// Removes an earlier life's stop record (a learner starting).
    pub fn clear_stop(&self) -> std::io::Result<()> {
        match std::fs::remove_file(self.stop_path()) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Whether an epoch later than `epoch` is waiting (the evaluator is behind).
    pub fn has_after(&self, epoch: u32) -> bool {
        self.epochs().last().is_some_and(|&e| e > epoch)
    }

    /// Removes every record up to `epoch` (scored, or superseded by a restarted learner's).
    pub fn done_through(&self, epoch: u32) {
        for e in self.epochs().into_iter().filter(|&e| e <= epoch) {
            let _ = std::fs::remove_file(self.path(e));
        }
    }

    /// Epochs kept, oldest first.
    fn epochs(&self) -> Vec<u32> {
        let mut out: Vec<u32> = std::fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                name.strip_suffix(".weights")?.parse().ok()
            })
            .collect();
        out.sort_unstable();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_until_scored_and_bounded() {
        let dir = std::env::temp_dir().join(format!("fetchrl-spool-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spool = EpochSpool::new(&dir);
        for e in 1..=(KEEP as u32 + 5) {
            let dropped = spool.put(e, &e.to_le_bytes()).unwrap();
            assert_eq!(
                dropped,
                if e as usize > KEEP {
                    vec![e - KEEP as u32]
                } else {
                    vec![]
                }
            );
        }
        assert_eq!(spool.take(5), None, "the oldest beyond KEEP were dropped");
        assert_eq!(spool.take(6), Some(6u32.to_le_bytes().to_vec()));
        assert_eq!(spool.stop(), None);
        spool.put_stop(b"stop").unwrap();
        assert_eq!(spool.stop(), Some(b"stop".to_vec()));
        assert!(
            !spool.has_after(KEEP as u32 + 5),
            "the stop record is no epoch"
        );
        spool.clear_stop().unwrap();
        assert_eq!(spool.stop(), None);
        spool.clear_stop().unwrap();
        spool.done_through(10);
        assert_eq!(spool.take(10), None);
        assert_eq!(spool.epochs().first(), Some(&11));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
