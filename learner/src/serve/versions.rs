//! Weight versions that only go up, across learner restarts. A restarted learner (`--continue`
//! after a crash) would count from 1 again, and its actors, which take only newer versions, would
//! keep their old policy until the count caught up. So versions are leased in blocks from a file
//! in the run directory (`weights.lease`: every version below it may have been sent): a learner
//! starts at the lease and writes a new one before it sends a version past it.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::Error;

/// Versions leased per write of the lease file: one write per million broadcasts.
const BLOCK: u64 = 1 << 20;

#[derive(Debug)]
pub(crate) struct VersionLease {
    path: PathBuf,
    current: u64,
    /// Versions below this are covered by the lease on disk.
    leased: u64,
    /// The last lease write failed (a full disk): said once, versions go on.
    failing: bool,
}

impl VersionLease {
    /// Reads the run's lease (none: versions start at 1) and leases the first block.
    pub fn open(run_dir: &Path) -> Result<Self, Error> {
        let path = run_dir.join("weights.lease");
        let start = match std::fs::read_to_string(&path) {
            Ok(text) => text.trim().parse::<u64>().map_err(|_| Error::Io {
                path: path.display().to_string(),
                error: std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!(
                        "holds {:?}, not a version number (delete it to count from 1)",
                        text.trim()
                    ),
                ),
            })?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => 1,
            Err(error) => {
                return Err(Error::Io {
                    path: path.display().to_string(),
                    error,
                })
            }
        };
        let mut lease = VersionLease {
            path,
            current: start.max(1),
            leased: 0,
            failing: false,
        };
        lease.extend().map_err(|error| Error::Io {
            path: lease.path.display().to_string(),
            error,
        })?;
        Ok(lease)
    }

    pub fn current(&self) -> u64 {
        self.current
    }

    /// The next version; renews the lease first when it runs out.
    pub fn advance(&mut self) -> u64 {
        self.current += 1;
        if self.current >= self.leased {
            match self.extend() {
                Ok(()) => self.failing = false,
                Err(e) if !self.failing => {
                    eprintln!(
                        "learner: cannot renew {} ({e}): weight versions go on, but a restart \
                         may count from below them",
                        self.path.display()
                    );
                    self.failing = true;
                }
                Err(_) => {}
            }
        }
        self.current
    }

    fn extend(&mut self) -> std::io::Result<()> {
        let until = self.current + BLOCK;
        let tmp = self.path.with_extension("lease.tmp");
        let mut f = std::fs::File::create(&tmp)?;
        writeln!(f, "{until}")?;
        f.sync_all()?;
        std::fs::rename(&tmp, &self.path)?;
        self.leased = until;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_learner_counts_on_from_above_every_version_sent_before() {
        let dir = std::env::temp_dir().join(format!("fetchrl-lease-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut first = VersionLease::open(&dir).unwrap();
        assert_eq!(first.current(), 1);
        let mut sent = 0;
        for _ in 0..(BLOCK + 10) {
            sent = first.advance();
        }
        // Killed here: no goodbye, only what the lease file holds.
        drop(first);
        let second = VersionLease::open(&dir).unwrap();
        assert!(second.current() > sent, "{} ≤ {sent}", second.current());
        std::fs::write(dir.join("weights.lease"), "garbage").unwrap();
        let err = VersionLease::open(&dir).unwrap_err().to_string();
        assert!(
            err.contains("weights.lease") && err.contains("garbage"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
