//! A light async client of the SPADE gRPC service: the generated `spade.v1` types and clients
//! (from `spade-proto`, without its model conversions), one [`Client`] holding a channel to each
//! service, and typed errors: a failed plan's [`PlanFailure`] is decoded from the status details.
//!
//! It depends on proto and tonic only, so that an autonomy stack can use it without sled or the
//! planner. [`Client::connect_with`] takes [`ConnectOptions`]: TLS (rustls; a CA to trust, a
//! client certificate for mutual TLS) and the bearer token sent with every call.
//!
//! ```no_run
//! # async fn run() -> Result<(), spade_client::ClientError> {
//! use spade_client::{Client, v1};
//!
//! let mut client = Client::connect("http://127.0.0.1:50051").await?;
//! let start = v1::RobotPose {
//!     position: Some(v1::Vec3 { x: 0.0, y: -12.0, z: 1.5 }),
//!     yaw_rad: 0.0,
//! };
//! match client.plan(start, "GoTo building-2").await {
//!     Ok(route) => println!("{} targets", route.global_route.map_or(0, |g| g.target_ids.len())),
//!     Err(spade_client::ClientError::Plan { failure, .. }) => {
//!         println!("cannot plan: {:?}: {}", failure.reason(), failure.message)
//!     }
//!     Err(other) => return Err(other),
//! }
//! # Ok(())
//! # }
//! ```

use prost::Message;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;
use tonic::{Code, Status, Streaming};

mod connect;

pub use connect::{ConnectOptions, Credentials, Transport};

pub use spade_proto::v1;
pub use v1::PlanFailure;
use v1::{
    obstructions_client::ObstructionsClient, planner_client::PlannerClient,
    scene_graph_client::SceneGraphClient, store_client::StoreClient, tasks_client::TasksClient,
};

/// What a call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The address does not parse or the server cannot be reached.
    #[error("cannot connect to {addr}")]
    Connect {
        /// The address given.
        addr: String,
        /// The transport's error.
        #[source]
        source: tonic::transport::Error,
    },
    /// Planning failed for a reason the robot can act on (no path, not localisable, unknown or
    /// ambiguous goal, timeout): the typed failure from the status details.
    #[error("{}: {}", failure.reason().as_str_name(), failure.message)]
    Plan {
        /// The gRPC code.
        code: Code,
        /// The typed failure.
        failure: PlanFailure,
    },
    /// Any other error status, with its message (INVALID_ARGUMENT names the field;
    /// UNAUTHENTICATED: no token or one the server does not take; PERMISSION_DENIED: the
    /// token's role may not call the rpc).
    #[error("{}: {}", .0.code(), .0.message())]
    Rpc(Status),
    /// The connection options do not fit together (an https address without a CA, a token
    /// that cannot travel in a header).
    #[error("{reason}")]
    Config {
        /// What is wrong.
        reason: String,
    },
    /// The file to send could not be read.
    #[error("cannot read the file to import")]
    File(#[source] std::io::Error),
}

impl From<Status> for ClientError {
    fn from(status: Status) -> ClientError {
        match plan_failure(&status) {
            Some(failure) => ClientError::Plan {
                code: status.code(),
                failure,
            },
            None => ClientError::Rpc(status),
        }
    }
}

impl ClientError {
    /// The gRPC code of the failure (UNAVAILABLE for a connection failure).
    pub fn code(&self) -> Code {
        match self {
            ClientError::Connect { .. } => Code::Unavailable,
            ClientError::Config { .. } => Code::InvalidArgument,
            ClientError::File(_) => Code::Cancelled,
            ClientError::Plan { code, .. } => *code,
            ClientError::Rpc(status) => status.code(),
        }
    }
}

/// The size of the chunks [`Client::import`] sends a file in.
pub const IMPORT_CHUNK_BYTES: usize = 1024 * 1024;

/// Sends `file` in chunks, the first of which is `first` with the file's first bytes; stops
/// at the first read error (or when the call is gone).
fn send_file(
    mut file: impl std::io::Read,
    first: v1::ImportChunk,
    sender: &mpsc::Sender<v1::ImportChunk>,
) -> std::io::Result<()> {
    let mut chunk = first;
    loop {
        let mut data = vec![0; IMPORT_CHUNK_BYTES];
        let mut filled = 0;
        while filled < data.len() {
            match file.read(&mut data[filled..])? {
                0 => break,
                read => filled += read,
            }
        }
        data.truncate(filled);
        let last = filled < IMPORT_CHUNK_BYTES;
        chunk.data = data;
        if sender.blocking_send(chunk).is_err() || last {
            return Ok(());
        }
        chunk = v1::ImportChunk::default();
    }
}

/// The client's result type.
pub type Result<T, E = ClientError> = std::result::Result<T, E>;

/// The [`PlanFailure`] in a status's details (`grpc-status-details-bin`, a `google.rpc.Status`),
/// if it carries one.
pub fn plan_failure(status: &Status) -> Option<PlanFailure> {
    let details = spade_proto::rpc::Status::decode(status.details()).ok()?;
    details
        .details
        .iter()
        .find(|any| any.type_url.ends_with("/spade.v1.PlanFailure"))
        .and_then(|any| PlanFailure::decode(any.value.as_slice()).ok())
}

/// One connection to a SPADE server, with a client of each service. Cloning is cheap and shares
/// the connection.
#[derive(Clone, Debug)]
pub struct Client {
    /// `spade.v1.SceneGraph`.
    pub scene_graph: SceneGraphClient<Transport>,
    /// `spade.v1.Planner`.
    pub planner: PlannerClient<Transport>,
    /// `spade.v1.Obstructions`.
    pub obstructions: ObstructionsClient<Transport>,
    /// `spade.v1.Tasks`.
    pub tasks: TasksClient<Transport>,
    /// `spade.v1.Store`.
    pub store: StoreClient<Transport>,
}

/// The largest message the client takes, bytes (the server's default limit).
pub const MAX_MESSAGE_BYTES: usize = 16 * 1024 * 1024;

impl Client {
    /// Connects to `addr` (`http://127.0.0.1:50051`; a bare `host:port` is taken as http) in
    /// plaintext, without a token.
    ///
    /// # Errors
    /// [`ClientError::Connect`] for an address that does not parse or a server that cannot be
    /// reached.
    pub async fn connect(addr: &str) -> Result<Client> {
        Client::connect_with(addr, &ConnectOptions::default()).await
    }

    /// Connects to `addr` with TLS and a token as `options` say (a bare `host:port` is taken
    /// as https when they give a CA).
    ///
    /// # Errors
    /// [`ClientError::Config`] for options that do not fit together; [`ClientError::Connect`]
    /// for an address that does not parse or a server that cannot be reached, or whose TLS
    /// handshake fails (a certificate the CA did not sign, a server that speaks plaintext).
    pub async fn connect_with(addr: &str, options: &ConnectOptions) -> Result<Client> {
        let credentials = options.credentials()?;
        let channel = options.channel(addr).await?;
        Ok(Client::from_channel_with(channel, credentials))
    }

    /// A client over an existing channel, without a token.
    pub fn from_channel(channel: Channel) -> Client {
        Client::from_channel_with(channel, Credentials::none())
    }

    /// A client over an existing channel whose every call carries `credentials`.
    pub fn from_channel_with(channel: Channel, credentials: Credentials) -> Client {
        let transport = Transport::new(channel, credentials);
        Client {
            scene_graph: SceneGraphClient::new(transport.clone())
                .max_decoding_message_size(MAX_MESSAGE_BYTES),
            planner: PlannerClient::new(transport.clone())
                .max_decoding_message_size(MAX_MESSAGE_BYTES),
            obstructions: ObstructionsClient::new(transport.clone()),
            tasks: TasksClient::new(transport.clone()).max_decoding_message_size(MAX_MESSAGE_BYTES),
            store: StoreClient::new(transport),
        }
    }

    /// Plans from `start` to `goal` (the goal grammar) with the spade planner and default
    /// options.
    ///
    /// # Errors
    /// [`ClientError::Plan`] with the typed reason; [`ClientError::Rpc`] otherwise.
    pub async fn plan(&mut self, start: v1::RobotPose, goal: &str) -> Result<v1::Route> {
        let request = v1::PlanRequest {
            start: Some(start),
            goal: goal.to_owned(),
            ..v1::PlanRequest::default()
        };
        self.plan_with(request)
            .await
            .map(|response| response.route.unwrap_or_default())
    }

    /// Plans with every option of the request.
    ///
    /// # Errors
    /// As [`Client::plan`].
    pub async fn plan_with(&mut self, request: v1::PlanRequest) -> Result<v1::PlanResponse> {
        Ok(self.planner.plan(request).await?.into_inner())
    }

    /// The store's stats.
    ///
    /// # Errors
    /// [`ClientError::Rpc`].
    pub async fn stats(&mut self) -> Result<v1::StoreStats> {
        Ok(self
            .store
            .get_stats(v1::GetStatsRequest {})
            .await?
            .into_inner())
    }

    /// Applies a batch.
    ///
    /// # Errors
    /// [`ClientError::Rpc`]: INVALID_ARGUMENT naming the operation's field, NOT_FOUND,
    /// FAILED_PRECONDITION, RESOURCE_EXHAUSTED for a batch over the server's limit.
    pub async fn apply(
        &mut self,
        request: v1::ApplyBatchRequest,
    ) -> Result<v1::ApplyBatchResponse> {
        Ok(self.scene_graph.apply_batch(request).await?.into_inner())
    }

    /// Imports a scene graph file of `format` (`spark-dsg`) read from `file` and sent in
    /// chunks of [`IMPORT_CHUNK_BYTES`] as it is read, written in `session` (`Store.Import`).
    ///
    /// # Errors
    /// [`ClientError::File`] if `file` fails (the server then sees the file end short and writes
    /// nothing); [`ClientError::Rpc`]: INVALID_ARGUMENT naming the bad field and where it is,
    /// FAILED_PRECONDITION for a conflict with the store, RESOURCE_EXHAUSTED for a file over
    /// the server's limit, PERMISSION_DENIED without the write role.
    pub async fn import(
        &mut self,
        format: &str,
        session: &str,
        file: impl std::io::Read + Send + 'static,
    ) -> Result<v1::ImportResponse> {
        let (sender, receiver) = mpsc::channel(4);
        let first = v1::ImportChunk {
            format: format.to_owned(),
            session: session.to_owned(),
            data: Vec::new(),
        };
        let reading = tokio::task::spawn_blocking(move || send_file(file, first, &sender));
        let response = self.store.import(ReceiverStream::new(receiver)).await;
        if let Ok(Err(error)) = reading.await {
            return Err(ClientError::File(error));
        }
        Ok(response?.into_inner())
    }

    /// Opens a navigation stream: send requests on the returned [`Navigator`], read responses
    /// from its stream. Dropping both ends the session on the server.
    ///
    /// # Errors
    /// [`ClientError::Rpc`]: RESOURCE_EXHAUSTED when the server has its most navigations open.
    pub async fn navigate(&mut self) -> Result<Navigator> {
        let (sender, receiver) = mpsc::channel(64);
        let responses = self
            .planner
            .navigate(ReceiverStream::new(receiver))
            .await?
            .into_inner();
        Ok(Navigator { sender, responses })
    }
}

/// One navigation stream: requests go out through [`Navigator::send`], responses come in
/// through [`Navigator::next`].
#[derive(Debug)]
pub struct Navigator {
    sender: mpsc::Sender<v1::NavigateRequest>,
    responses: Streaming<v1::NavigateResponse>,
}

impl Navigator {
    /// Sends one request.
    ///
    /// # Errors
    /// [`ClientError::Rpc`] (CANCELLED) when the stream has ended.
    pub async fn send(&self, request: v1::navigate_request::Request) -> Result<()> {
        self.sender
            .send(v1::NavigateRequest {
                request: Some(request),
            })
            .await
            .map_err(|_| ClientError::Rpc(Status::cancelled("the navigation stream has ended")))
    }

    /// The next response; `None` when the server ended the stream.
    ///
    /// # Errors
    /// [`ClientError::Rpc`] for the status the stream ended with (UNAVAILABLE at server
    /// shutdown).
    pub async fn next(&mut self) -> Result<Option<v1::NavigateResponse>> {
        Ok(self.responses.message().await?)
    }

    /// Sends `request` and reads the messages it caused, through the one that ends them: a
    /// feedback (the goal goes on), a result (it ended) or a rejection. A pre-empted goal's result
    /// comes before the new goal's messages and ends nothing (the proto's lockstep rule). The
    /// `durable` messages that arrive meanwhile (of earlier routes' writes) are among those
    /// returned.
    ///
    /// # Errors
    /// As [`Navigator::send`] and [`Navigator::next`]; CANCELLED if the server ends the stream
    /// before the answer is complete.
    pub async fn exchange(
        &mut self,
        request: v1::navigate_request::Request,
    ) -> Result<Vec<v1::NavigateResponse>> {
        use v1::navigate_response::Response as Out;
        self.send(request).await?;
        let mut messages = Vec::new();
        loop {
            let Some(message) = self.next().await? else {
                return Err(ClientError::Rpc(Status::cancelled(
                    "the server ended the navigation stream mid-answer",
                )));
            };
            let last = match &message.response {
                Some(Out::Result(result)) => result.code() != v1::ResultCode::Preempted,
                Some(Out::Feedback(_) | Out::Rejected(_)) => true,
                // A `durable` belongs to an earlier answer's route: read past it.
                Some(Out::Event(_) | Out::Route(_) | Out::Durable(_)) | None => false,
            };
            messages.push(message);
            if last {
                return Ok(messages);
            }
        }
    }

    /// Closes the sending side: the server ends the session.
    pub fn close(self) -> Streaming<v1::NavigateResponse> {
        self.responses
    }
}
