//! The gRPC face of a run: the learner's `Training` service (status, watch, checkpoint, stop) with
//! gRPC health and server reflection (so `grpcurl` works as is), a shared-token check on every call,
//! and a blocking client for `fetchrl status`.

pub mod client;
pub mod link;
pub mod load;
pub mod remote;
pub mod server;

/// Generated from proto/fetchrl.proto.
pub mod pb {
    tonic::include_proto!("fetchrl.v1");
    /// The encoded descriptor set, for server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        tonic::include_file_descriptor_set!("fetchrl_descriptor");
}

pub use client::{Client, ClientError};
pub use link::GrpcLink;
pub use remote::{RemoteEpisode, RemoteQueue};
pub use server::{Control, RemoteOptions, ServerError, StatusServer, TlsFiles, Tokens};
