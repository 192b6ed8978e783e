//! Stamps the binary with the commit it was built from (`FETCHRL_COMMIT`: the full hash, with
//! `-dirty` when tracked files differ from it; `unknown` outside a git checkout, as in an image
//! built from a copy of the tree), so a run directory can say which code trained it.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// The workspace's sources, relative to this crate: an edit to any of them can make the tree dirty.
const SOURCES: [&str; 17] = [
    "../Cargo.toml",
    "../Cargo.lock",
    "../proto",
    "../mujoco-sys",
    "../mujoco",
    "../fetch-env",
    "../mlp",
    "../agents",
    "../replay",
    "../learner",
    "../transport",
    "../actor",
    "../evaluator",
    "../grpc",
    "../tfevents",
    "../tests",
    ".",
];

fn main() {
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        // HEAD moves on a commit or checkout; the index on every add (a dirty tree turning clean).
        for f in ["HEAD", "index", "refs/heads", "packed-refs"] {
            println!("cargo:rerun-if-changed={dir}/{f}");
        }
    }
    for s in SOURCES {
        println!("cargo:rerun-if-changed={s}");
    }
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
