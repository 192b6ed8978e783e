//! A small blocking client for `fetchrl status` and tests.

use std::time::Duration;

use tonic::metadata::MetadataValue;
use tonic::transport::{Channel, Endpoint};

use crate::pb;
use crate::pb::training_client::TrainingClient;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    #[error("cannot reach the learner at {addr}: {message}")]
    Connect { addr: String, message: String },
    /// The learner answered with an error: its message and gRPC code (`PermissionDenied`, …).
    #[error("{} ({:?})", .0.message(), .0.code())]
    Rpc(tonic::Status),
    #[error("the learner speaks protocol {0}, this client speaks 1")]
    Protocol(i32),
    #[error("{0}")]
    Runtime(String),
}

// Not `#[from]`: that would also make the status the error's source, and every chain printed
// (`{:#}`) would say it twice.
impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> Self {
        ClientError::Rpc(s)
    }
}

impl ClientError {
    /// Whether the learner refused the call's token (missing, wrong, or without the call's
    /// role): asking again with the same token cannot help.
    pub fn is_refused(&self) -> bool {
        matches!(self, ClientError::Rpc(s) if matches!(
            s.code(),
            tonic::Code::Unauthenticated | tonic::Code::PermissionDenied
        ))
    }
}

/// A connection to a learner's `Training` service.
pub struct Client {
    rt: tokio::runtime::Runtime,
    inner: TrainingClient<tonic::service::interceptor::InterceptedService<Channel, Bearer>>,
    channel: Channel,
}

#[derive(Clone)]
pub struct Bearer(pub(crate) Option<MetadataValue<tonic::metadata::Ascii>>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

impl Client {
    /// Connects to `addr` (`host:port` or a URL), sending `token` with every call if given.
    pub fn connect(addr: &str, token: Option<&str>) -> Result<Client, ClientError> {
        Self::connect_tls(addr, token, None)
    }

    /// As `connect`, over TLS when `ca` (a PEM CA certificate) is given; the URL then uses https.
    pub fn connect_tls(
        addr: &str,
        token: Option<&str>,
        ca: Option<&std::path::Path>,
    ) -> Result<Client, ClientError> {
        let scheme = if ca.is_some() { "https" } else { "http" };
        let url = if addr.contains("://") {
            addr.to_string()
        } else {
            format!("{scheme}://{addr}")
        };
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| ClientError::Runtime(e.to_string()))?;
        let cerr = |e: &dyn std::fmt::Display| ClientError::Connect {
            addr: url.clone(),
            message: e.to_string(),
        };
        let mut endpoint = Endpoint::from_shared(url.clone())
            .map_err(|e| cerr(&e))?
            .connect_timeout(Duration::from_secs(5));
        if let Some(ca) = ca {
            endpoint = endpoint
                .tls_config(tls_config(ca).map_err(|e| cerr(&e))?)
                .map_err(|e| cerr(&e))?;
        }
        let channel = rt.block_on(endpoint.connect()).map_err(|e| cerr(&e))?;
        let bearer = match token {
            Some(t) => Some(
                format!("Bearer {t}")
                    .parse()
                    .map_err(|_| ClientError::Runtime("the token is not valid ASCII".into()))?,
            ),
            None => None,
        };
        let inner = TrainingClient::with_interceptor(channel.clone(), Bearer(bearer));
        Ok(Client { rt, inner, channel })
    }

    /// The standard gRPC health check of the learner's `Training` service: true when serving.
    pub fn healthy(&mut self) -> Result<bool, ClientError> {
        use tonic_health::pb::health_check_response::ServingStatus;
        let mut health = tonic_health::pb::health_client::HealthClient::new(self.channel.clone());
        let reply = self
            .rt
            .block_on(health.check(tonic_health::pb::HealthCheckRequest {
                service: "fetchrl.v1.Training".into(),
            }))?
            .into_inner();
        Ok(reply.status == ServingStatus::Serving as i32)
    }

    pub fn status(&mut self) -> Result<pb::Status, ClientError> {
        let s = self
            .rt
            .block_on(self.inner.get_status(pb::GetStatusRequest {}))?
            .into_inner();
        check_protocol(&s)?;
        Ok(s)
    }

    /// Calls `f` with each status of a watch until it returns false or the run ends.
    pub fn watch(
        &mut self,
        interval_ms: u32,
        mut f: impl FnMut(&pb::Status) -> bool,
    ) -> Result<(), ClientError> {
        let Client { rt, inner, .. } = self;
        rt.block_on(async {
            let mut stream = inner
                .watch_status(pb::WatchStatusRequest { interval_ms })
                .await?
                .into_inner();
            while let Some(s) = stream.message().await? {
                check_protocol(&s)?;
                if !f(&s) || s.state == pb::RunState::Done as i32 {
                    break;
                }
            }
            Ok(())
        })
    }

    pub fn save_checkpoint(&mut self) -> Result<pb::SaveCheckpointReply, ClientError> {
        Ok(self
            .rt
            .block_on(self.inner.save_checkpoint(pb::SaveCheckpointRequest {}))?
            .into_inner())
    }

    /// The run's resolved config (TOML) and run id.
    pub fn run_config(&mut self) -> Result<pb::RunConfig, ClientError> {
        Ok(self
            .rt
            .block_on(self.inner.get_run_config(pb::GetRunConfigRequest {}))?
            .into_inner())
    }

    pub fn stop(&mut self) -> Result<bool, ClientError> {
        Ok(self
            .rt
            .block_on(self.inner.stop(pb::StopRequest {}))?
            .into_inner()
            .stopping)
    }
}

fn check_protocol(s: &pb::Status) -> Result<(), ClientError> {
    if s.protocol_version != pb::ProtocolVersion::ProtocolVersion1 as i32 {
        return Err(ClientError::Protocol(s.protocol_version));
    }
    Ok(())
}

/// Client TLS trusting the PEM CA certificate at `ca`.
pub fn tls_config(ca: &std::path::Path) -> Result<tonic::transport::ClientTlsConfig, String> {
    let pem = std::fs::read(ca).map_err(|e| format!("{}: {e}", ca.display()))?;
    Ok(tonic::transport::ClientTlsConfig::new()
        .ca_certificate(tonic::transport::Certificate::from_pem(pem)))
}
