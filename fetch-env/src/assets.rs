//! Locating and verifying the Fetch MJCF assets taken from the pinned gymnasium-robotics wheel.
//!
//! The files are never committed: `scripts/fetch-assets.sh` downloads the wheel, checks its hash and
//! unpacks the files listed in `assets.sha256` into the cache directory resolved here.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use sha2::{Digest, Sha256};

/// The gymnasium-robotics release the assets come from.
pub const ASSETS_VERSION: &str = "1.4.2";
/// The command that installs (or repairs) the asset cache.
pub const FIX_COMMAND: &str = "scripts/fetch-assets.sh";
/// `sha256  relative/path` for every file the environments need.
const MANIFEST: &str = include_str!("../assets.sha256");

/// Why the asset directory cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AssetError {
    #[error(
        "Fetch asset {file} is missing from {dir}; run `{FIX_COMMAND}` (it downloads \
         gymnasium-robotics=={ASSETS_VERSION} from PyPI, or set FETCHRL_ASSETS to a verified copy)"
    )]
    Missing { dir: PathBuf, file: String },
    #[error(
        "Fetch asset {file} in {dir} is corrupt (sha256 {found}, expected {expected}); run \
         `{FIX_COMMAND}` to restore it"
    )]
    Corrupt {
        dir: PathBuf,
        file: String,
        found: String,
        expected: String,
    },
    #[error("cannot read Fetch asset {file} in {dir}: {source}")]
    Io {
        dir: PathBuf,
        file: String,
        source: std::io::Error,
    },
    #[error("no asset directory: neither FETCHRL_ASSETS, XDG_CACHE_HOME nor HOME is set; run `{FIX_COMMAND}`")]
    NoHome,
}

/// A verified asset directory (holds `fetch/`, `stls/fetch/`, `textures/`).
#[derive(Debug, Clone)]
pub struct Assets {
    root: PathBuf,
}

/// Directories already verified in this process, so building many envs hashes the files once.
static VERIFIED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

impl Assets {
    /// The directory chosen by `FETCHRL_ASSETS`, else `$XDG_CACHE_HOME` or `~/.cache`, verified.
    pub fn locate() -> Result<Self, AssetError> {
        Self::at(default_dir()?)
    }

    /// Verifies `root` against the pinned manifest: every file present with the pinned sha256.
    pub fn at(root: impl Into<PathBuf>) -> Result<Self, AssetError> {
        let root = root.into();
        let mut verified = VERIFIED.lock().unwrap_or_else(|p| p.into_inner());
        if !verified.contains(&root) {
            verify(&root)?;
            verified.push(root.clone());
        }
        Ok(Assets { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Path of a task's model file, e.g. `fetch/push.xml`.
    pub fn model(&self, file: &str) -> PathBuf {
        self.root.join("fetch").join(file)
    }
}

/// Where the assets live when nothing else is said.
pub fn default_dir() -> Result<PathBuf, AssetError> {
    if let Some(dir) = std::env::var_os("FETCHRL_ASSETS") {
        return Ok(PathBuf::from(dir));
    }
    let cache = match std::env::var_os("XDG_CACHE_HOME") {
        Some(c) if !c.is_empty() => PathBuf::from(c),
        _ => PathBuf::from(std::env::var_os("HOME").ok_or(AssetError::NoHome)?).join(".cache"),
    };
    Ok(cache
        .join("fetchrl")
        .join(format!("gymnasium-robotics-{ASSETS_VERSION}")))
}

fn verify(root: &Path) -> Result<(), AssetError> {
    for line in MANIFEST.lines().filter(|l| !l.trim().is_empty()) {
        let (expected, file) = line
            .split_once("  ")
            .expect("manifest lines are `hash  path`");
        let path = root.join(file);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(AssetError::Missing {
                    dir: root.to_path_buf(),
                    file: file.to_owned(),
                })
            }
            Err(source) => {
                return Err(AssetError::Io {
                    dir: root.to_path_buf(),
                    file: file.to_owned(),
                    source,
                })
            }
        };
        let found = hex(&Sha256::digest(&bytes));
        if found != expected {
            return Err(AssetError::Corrupt {
                dir: root.to_path_buf(),
                file: file.to_owned(),
                found,
                expected: expected.to_owned(),
            });
        }
    }
    Ok(())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_directory_names_the_file_and_the_fix() {
        let err = Assets::at("/nonexistent/fetchrl-assets").unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, AssetError::Missing { .. }), "{text}");
        assert!(text.contains("fetch/"), "{text}");
        assert!(text.contains(FIX_COMMAND), "{text}");
    }

    #[test]
    fn corrupt_file_is_reported() {
        let dir = std::env::temp_dir().join(format!("fetchrl-corrupt-{}", std::process::id()));
        // Copy the real assets if present, then damage one file; otherwise create the first file
        // with wrong contents, which must be reported as corrupt, not missing.
        let (_, first) = MANIFEST.lines().next().unwrap().split_once("  ").unwrap();
        std::fs::create_dir_all(dir.join(first).parent().unwrap()).unwrap();
        std::fs::write(dir.join(first), b"not the model").unwrap();
        let err = Assets::at(&dir).unwrap_err();
        assert!(
            matches!(err, AssetError::Corrupt { ref file, .. } if file == first),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn manifest_covers_all_four_tasks() {
        for f in [
            "reach",
            "push",
            "slide",
            "pick_and_place",
            "shared",
            "robot",
        ] {
            assert!(MANIFEST.contains(&format!("fetch/{f}.xml")), "{f}");
        }
    }
}
