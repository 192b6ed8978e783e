//! Stamps the code with the commit it was built from (`FETCHRL_COMMIT`: the full hash, with
//! `-dirty` when tracked files differ from it; `unknown` outside a git checkout, as in an image
//! built from a copy of the tree), so a run directory can say which code trained it
//! (`starts.jsonl`).

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Rebuilds when anything that can make the tree dirty changes: the workspace's manifests, and
/// every crate's folder and `proto/` (never `target/`, which changes with every build).
fn watch_sources() {
    let root = Path::new("..");
    for f in ["Cargo.toml", "Cargo.lock", "proto"] {
        println!("cargo:rerun-if-changed=../{f}");
    }
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        if e.path().join("Cargo.toml").is_file() {
            println!("cargo:rerun-if-changed={}", e.path().display());
        }
    }
}

fn main() {
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        // HEAD moves on a commit or checkout; the index on every add (a dirty tree turning clean).
        // (A path that does not exist would rerun this on every build.)
        for f in ["HEAD", "index", "refs/heads", "packed-refs"] {
            if Path::new(&dir).join(f).exists() {
                println!("cargo:rerun-if-changed={dir}/{f}");
            }
        }
    }
    watch_sources();
    let commit = match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{head}-dirty")
            } else {
                head
            }
        }
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=FETCHRL_COMMIT={commit}");
}
