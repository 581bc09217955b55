//! The gRPC suite's yardstick: `bench.bare.v1.Bare/Echo` (proto/bare.proto), a unary call that
//! carries as many bytes as a Plan and does nothing else.
//!
//! It is served as the SPADE server serves (`spade_server::serve`): `TCP_NODELAY` on every
//! connection, the default limits' message sizes and concurrent streams, a span per call; its
//! handler answers at once, on the async worker, a reply prepared before the measurement. Its
//! client is set up as `spade_client::Client`'s (a default endpoint, the same decoding limit),
//! and both code their messages with `spade_proto::codec::SpadeCodec` (build.rs).

use std::net::SocketAddr;

use anyhow::{Context, Result};
use prost::bytes::Bytes;
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::transport::server::TcpIncoming;
use tonic::transport::{Channel, Endpoint};
use tonic::{Request, Response, Status};

/// The generated `bench.bare.v1` package.
#[allow(
    clippy::all,
    clippy::unwrap_used,
    clippy::wildcard_enum_match_arm,
    missing_docs
)]
mod pb {
    tonic::include_proto!("bench.bare.v1");
}

pub use pb::bare_client::BareClient;
pub use pb::{EchoReply, EchoRequest};

use pb::bare_server::{Bare, BareServer};

/// The handler: the prepared reply, shared by every answer.
struct Prepared {
    reply: EchoReply,
}

#[tonic::async_trait]
impl Bare for Prepared {
    async fn echo(&self, _request: Request<EchoRequest>) -> Result<Response<EchoReply>, Status> {
        Ok(Response::new(self.reply.clone()))
    }
}

/// The payload of a message of `bytes` encoded bytes: the longest whose field (its tag, its
/// length's varint, itself) encodes to at most `bytes`. That is `bytes` exactly, but one byte
/// less where the length's varint grows (at 128, 16 384, ... payload bytes) and for tiny sizes.
fn payload_of_encoded_len(bytes: usize) -> Bytes {
    let encoded = |len: usize| match len {
        0 => 0,
        len => 1 + prost::encoding::encoded_len_varint(len as u64) + len,
    };
    let mut len = bytes.saturating_sub(1 + prost::encoding::encoded_len_varint(bytes as u64));
    while encoded(len + 1) <= bytes {
        len += 1;
    }
    Bytes::from(vec![0x5a; len])
}

/// An `EchoRequest` of `bytes` encoded bytes (see [`payload_of_encoded_len`]).
pub fn request_of_len(bytes: usize) -> EchoRequest {
    EchoRequest {
        payload: payload_of_encoded_len(bytes),
    }
}

/// An `EchoReply` of `bytes` encoded bytes (see [`payload_of_encoded_len`]).
pub fn reply_of_len(bytes: usize) -> EchoReply {
    EchoReply {
        payload: payload_of_encoded_len(bytes),
    }
}

/// A bare server answering `reply`, running on the runtime it was started in.
pub struct BareServing {
    /// Where it listens.
    pub addr: SocketAddr,
    stop: oneshot::Sender<()>,
    task: JoinHandle<Result<(), tonic::transport::Error>>,
}

impl BareServing {
    /// Stops accepting calls and waits for the server to end.
    ///
    /// # Errors
    /// If serving failed or its task panicked.
    pub async fn stop(self) -> Result<()> {
        let _ = self.stop.send(());
        self.task
            .await
            .context("the bare server panicked")?
            .context("the bare server failed")
    }
}

/// Serves `reply` on `127.0.0.1:0` with the SPADE server's settings, on the current runtime.
///
/// # Errors
/// If the address cannot be bound.
pub async fn serve(reply: EchoReply) -> Result<BareServing> {
    let listener = TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)))
        .await
        .context("cannot listen on 127.0.0.1")?;
    let addr = listener.local_addr()?;
    let limits = spade_server::Limits::default();
    let bytes = limits.max_message_bytes;
    let service = BareServer::new(Prepared { reply })
        .max_decoding_message_size(bytes)
        .max_encoding_message_size(bytes);
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(
        tonic::transport::Server::builder()
            .trace_fn(|request| tracing::debug_span!("rpc", method = %request.uri().path()))
            .max_concurrent_streams(Some(limits.max_concurrent_streams))
            .add_service(service)
            .serve_with_incoming_shutdown(
                TcpIncoming::from(listener).with_nodelay(Some(true)),
                async {
                    let _ = stopped.await;
                },
            ),
    );
    Ok(BareServing { addr, stop, task })
}

/// A client of the bare server at `addr`, on a connection of its own.
///
/// # Errors
/// If the server cannot be reached.
pub async fn connect(addr: SocketAddr) -> Result<BareClient<Channel>> {
    let channel = Endpoint::from_shared(format!("http://{addr}"))?
        .connect()
        .await
        .context("cannot connect to the bare server")?;
    Ok(BareClient::new(channel).max_decoding_message_size(spade_client::MAX_MESSAGE_BYTES))
}
