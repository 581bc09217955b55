//! SPADE's gRPC contract and the conversions between wire and model types.
//!
//! The messages and services of `proto/spade/v1` are generated at build time by protox and
//! tonic-prost-build (no system `protoc`). [`convert`] turns wire messages into model types,
//! naming the field at fault (`ops[3].upsert_node.position.y: not finite`), and model types back
//! into wire messages; nothing outside this crate sees a wire type but the handlers.

pub mod codec;
pub mod convert;

/// The generated `spade.v1` package.
#[allow(
    clippy::all,
    clippy::unwrap_used,
    clippy::wildcard_enum_match_arm,
    missing_docs
)]
pub mod v1 {
    tonic::include_proto!("spade.v1");
}

/// The standard rich error model (`google.rpc.Status`), whose `details` carry a
/// [`v1::PlanFailure`].
#[allow(
    clippy::all,
    clippy::unwrap_used,
    clippy::wildcard_enum_match_arm,
    missing_docs
)]
pub mod rpc {
    tonic::include_proto!("google.rpc");
}

/// The encoded file descriptor set of every SPADE proto, for server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("spade_descriptor");

pub use convert::{WireError, WireErrorKind, WireResult};
