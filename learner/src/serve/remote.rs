//! The learner's gRPC face: the server started as configured, and its address published.

use crate::{Error, TrainConfig};

use super::report::ServeOptions;

/// Starts the gRPC server when configured (`write_grpc_addr` publishes its address).
pub(crate) fn start_grpc(
    cfg: &TrainConfig,
    opts: &ServeOptions,
    shape: &replay::EpisodeShape,
) -> Result<Option<(grpc::StatusServer, std::sync::mpsc::Receiver<grpc::Control>)>, Error> {
    let run_dir = &opts.run_dir;
    if !cfg.grpc.enabled {
        return Ok(None);
    }
    let bind: std::net::SocketAddr =
        cfg.grpc.bind.parse().map_err(|_| {
            Error::Config(format!("grpc.bind = {:?} is not HOST:PORT", cfg.grpc.bind))
        })?;
    let t = cfg.grpc.role_tokens()?;
    let tokens = grpc::Tokens {
        shared: t.shared,
        status: t.status,
        control: t.control,
    };
    let tls = match (&cfg.grpc.tls_cert, &cfg.grpc.tls_key) {
        (Some(cert), Some(key)) => Some(grpc::TlsFiles {
            cert: cert.into(),
            key: key.into(),
        }),
        _ => None,
    };
    let remote = grpc::RemoteOptions {
        queue: cfg.transport.episode_queue,
        max_record: transport::wire::episode_len(shape),
    };
    let started = match grpc::StatusServer::start(bind, tokens.clone(), remote, tls.clone()) {
        Err(grpc::ServerError::Bind { source, .. })
            if opts.grpc_fallback
                && bind.port() != 0
                && source.kind() == std::io::ErrorKind::AddrInUse =>
        {
            eprintln!(
                "learner: gRPC port {bind} is in use (another run?): serving on a free port; \
                 `fetchrl status --run-dir {}` finds it",
                run_dir.display()
            );
            let free = std::net::SocketAddr::new(bind.ip(), 0);
            grpc::StatusServer::start(free, tokens, remote, tls)
        }
        other => other,
    };
    let (server, control) = started.map_err(|e| Error::Grpc(e.to_string()))?;
    Ok(Some((server, control)))
}

/// Writes the bound address to `run_dir/grpc.addr`: only once the first status is filled, since
/// whoever reads the file may ask for the status (and the run id in it) at once.
pub(crate) fn write_grpc_addr(
    run_dir: &std::path::Path,
    addr: std::net::SocketAddr,
) -> Result<(), Error> {
    run_dir::addr::write(run_dir, addr)?;
    eprintln!("learner: gRPC status on {addr}");
    Ok(())
}
