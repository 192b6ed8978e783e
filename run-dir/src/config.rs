//! `config.toml`: the run's resolved configuration, which every process of the run reads (so
//! they agree on every size) and whose text hashes into the default run id.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use train_config::TrainConfig;

use crate::{write_atomic, Error};

pub const FILE: &str = "config.toml";

pub fn path(run: &Path) -> PathBuf {
    run.join(FILE)
}

/// Writes the run's config whole or not at all: the run's other processes poll for the file
/// and hash its text into the run id, so one that read it half written would fail, or listen on
/// another run's services and never hear the learner.
pub fn write(run: &Path, cfg: &TrainConfig) -> Result<(), Error> {
    std::fs::create_dir_all(run).map_err(Error::io(run))?;
    write_atomic(&path(run), cfg.to_toml().as_bytes())
}

/// Writes a config received as text (a gRPC learner's, for an actor on another host) as it is,
/// once it parses and validates; returns it.
pub fn write_text(run: &Path, text: &str) -> Result<TrainConfig, Error> {
    let cfg = TrainConfig::from_toml(text).map_err(|e| Error::bad(&path(run), e.to_string()))?;
    std::fs::create_dir_all(run).map_err(Error::io(run))?;
    write_atomic(&path(run), text.as_bytes())?;
    Ok(cfg)
}

/// The run's config and its text.
pub fn read_text(run: &Path) -> Result<(String, TrainConfig), Error> {
    let p = path(run);
    let text = std::fs::read_to_string(&p).map_err(Error::io(&p))?;
    let cfg = TrainConfig::from_toml(&text).map_err(|e| Error::bad(&p, e.to_string()))?;
    Ok((text, cfg))
}

pub fn read(run: &Path) -> Result<TrainConfig, Error> {
    read_text(run).map(|(_, cfg)| cfg)
}

/// As [`read_text`], waiting up to `limit` for the file to appear (a learner started beside
/// this process, by compose or Kubernetes, may still be writing it).
pub fn read_text_waiting(run: &Path, limit: Duration) -> Result<(String, TrainConfig), Error> {
    let deadline = Instant::now() + limit;
    while !path(run).exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    read_text(run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::Algo;
    use fetch_env::Task;
    use train_config::Preset;

    /// What the evaluator and actors of a run do: poll for config.toml while the learner writes
    /// it. Every text they read must be a whole config (a plain write, truncating then filling
    /// the file, shows them empty and partial texts within a few hundred rewrites).
    #[test]
    fn a_config_being_written_is_never_read_half_written() {
        let dir = crate::scratch("cfg-w");
        let cfgs: Vec<TrainConfig> = [Task::Reach, Task::PickAndPlace]
            .map(|t| TrainConfig::preset(Preset::Fast, t, Algo::Sac))
            .into();
        let texts: Vec<String> = cfgs.iter().map(TrainConfig::to_toml).collect();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let writer = {
            let (dir, stop) = (dir.clone(), stop.clone());
            std::thread::spawn(move || {
                for i in 0..2_000 {
                    write(&dir, &cfgs[i % 2]).unwrap();
                }
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            })
        };
        let mut reads = 0;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            if let Ok(text) = std::fs::read_to_string(path(&dir)) {
                assert!(
                    texts.contains(&text),
                    "read {} bytes of a config",
                    text.len()
                );
                reads += 1;
            }
        }
        writer.join().unwrap();
        assert!(reads > 0);
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "temporary files left behind: {left:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_config_that_does_not_validate_is_refused_by_name_and_not_written() {
        let dir = crate::scratch("cfg-bad");
        let err = write_text(&dir, "epochs = 0\n").unwrap_err().to_string();
        assert!(err.starts_with(&path(&dir).display().to_string()), "{err}");
        assert!(!path(&dir).exists());
        let good = TrainConfig::preset(Preset::Paper, Task::Push, Algo::Td3);
        write_text(&dir, &good.to_toml()).unwrap();
        assert_eq!(read(&dir).unwrap(), good);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
