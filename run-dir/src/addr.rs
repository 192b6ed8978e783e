//! `grpc.addr`: where the run's learner serves gRPC (it may have taken a free port), for
//! `fetchrl status --run-dir` and whoever else asks the learner.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use crate::Error;

pub const FILE: &str = "grpc.addr";

pub fn path(run: &Path) -> PathBuf {
    run.join(FILE)
}

/// Writes the address, whole: a reader never sees the file empty.
pub fn write(run: &Path, addr: SocketAddr) -> Result<(), Error> {
    crate::write_atomic(&path(run), format!("{addr}\n").as_bytes())
}

/// The address the learner wrote (as it wrote it: `HOST:PORT`).
pub fn read(run: &Path) -> Result<String, Error> {
    let p = path(run);
    let text = std::fs::read_to_string(&p).map_err(Error::io(&p))?;
    let addr = text.trim();
    addr.parse::<SocketAddr>()
        .map_err(|e| Error::bad(&p, format!("{addr:?} is not HOST:PORT: {e}")))?;
    Ok(addr.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_address_reads_back_and_garbage_is_named() {
        let run = crate::scratch("addr");
        write(&run, "127.0.0.1:5005".parse().unwrap()).unwrap();
        assert_eq!(read(&run).unwrap(), "127.0.0.1:5005");
        std::fs::write(path(&run), "nonsense\n").unwrap();
        let err = read(&run).unwrap_err().to_string();
        assert!(
            err.contains("grpc.addr") && err.contains("nonsense"),
            "{err}"
        );
        std::fs::remove_dir_all(run).unwrap();
    }
}
