//! TLS and bearer tokens end to end: every way a call can be refused, with the code a client
//! sees; a revoked token refused after the file's reload, without a restart; client
//! certificates; an address beyond loopback refused without TLS and tokens; no token in the
//! logs.
//!
//! Certificates are made here, at test time (rcgen): no key is committed.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use spade_client::{Client, ClientError, ConnectOptions, v1};
use spade_server::{Limits, Security};
use tonic::Code;
use tonic_health::pb::{HealthCheckRequest, health_check_response::ServingStatus, health_client};

use crate::support::{Captured, Server};

const READ: &str = "read-token-e2e-5a1f0c9d7b3e2a64";
const NAVIGATE: &str = "navigate-token-e2e-91c4e7a2d0b6f358";
const WRITE: &str = "write-token-e2e-2d8b5f1a9c6e0374";
const ADMIN: &str = "admin-token-e2e-7e3a0d9c2b5f1846";
const WRONG: &str = "read-token-e2e-5a1f0c9d7b3e2a65";
/// A write token added when [`WRITE`] is revoked.
const NEW_WRITE: &str = "write-token-e2e-new-4c7d1e8a2f9b0635";

/// A CA, and its issuer for the certificates it signs.
fn ca(name: &str) -> (String, Issuer<'static, KeyPair>) {
    let mut params = CertificateParams::new(Vec::<String>::new()).expect("CA params");
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name.push(DnType::CommonName, name);
    params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::DigitalSignature,
        KeyUsagePurpose::CrlSign,
    ];
    let key = KeyPair::generate().expect("a CA key");
    let cert = params.self_signed(&key).expect("a CA certificate");
    (cert.pem(), Issuer::new(params, key))
}

/// A certificate the issuer signed, for a server (of 127.0.0.1 and localhost) or a client;
/// answers the certificate's and the key's PEM.
fn leaf(issuer: &Issuer<'static, KeyPair>, server: bool) -> (String, String) {
    let names = if server {
        vec!["127.0.0.1".to_owned(), "localhost".to_owned()]
    } else {
        vec!["robot-1.spade.test".to_owned()]
    };
    let mut params = CertificateParams::new(names).expect("leaf params");
    params
        .distinguished_name
        .push(DnType::CommonName, if server { "spade" } else { "robot-1" });
    params.use_authority_key_identifier_extension = true;
    params.key_usages.push(KeyUsagePurpose::DigitalSignature);
    params.extended_key_usages.push(if server {
        ExtendedKeyUsagePurpose::ServerAuth
    } else {
        ExtendedKeyUsagePurpose::ClientAuth
    });
    let key = KeyPair::generate().expect("a leaf key");
    let cert = params.signed_by(&key, issuer).expect("a leaf certificate");
    (cert.pem(), key.serialize_pem())
}

/// A CA's certificate, and a server certificate (of 127.0.0.1 and localhost) and key it
/// signed, PEM.
pub fn server_pki() -> (String, String, String) {
    let (ca_pem, issuer) = ca("spade e2e CA");
    let (cert, key) = leaf(&issuer, true);
    (ca_pem, cert, key)
}

/// The certificates of one test, as files where the server reads them.
struct Pki {
    dir: tempfile::TempDir,
    ca_pem: String,
    client_cert_pem: String,
    client_key_pem: String,
    /// A CA that signed nothing the server presents or trusts.
    stranger_ca_pem: String,
    /// A client certificate and key the stranger signed.
    stranger_client: (String, String),
}

impl Pki {
    fn new() -> Pki {
        let dir = tempfile::tempdir().expect("a folder for certificates");
        let (ca_pem, issuer) = ca("spade e2e CA");
        let (server_cert, server_key) = leaf(&issuer, true);
        let (client_cert_pem, client_key_pem) = leaf(&issuer, false);
        let (stranger_ca_pem, stranger) = ca("a stranger's CA");
        let stranger_client = leaf(&stranger, false);
        for (name, text) in [
            ("ca.pem", &ca_pem),
            ("server.pem", &server_cert),
            ("server.key", &server_key),
        ] {
            std::fs::write(dir.path().join(name), text).expect("written");
        }
        Pki {
            dir,
            ca_pem,
            client_cert_pem,
            client_key_pem,
            stranger_ca_pem,
            stranger_client,
        }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// TLS with the server's certificate (no client certificates asked).
    fn tls(&self) -> Security {
        Security {
            tls_cert: Some(self.path("server.pem")),
            tls_key: Some(self.path("server.key")),
            ..Security::default()
        }
    }

    fn trusting(&self) -> ConnectOptions {
        ConnectOptions::default().with_tls_ca(self.ca_pem.as_bytes())
    }
}

fn write_tokens(path: &Path, entries: &[(&str, &str)]) {
    let text: String = entries
        .iter()
        .map(|(role, token)| format!("{role} {token}\n"))
        .collect();
    // Written beside and renamed, as an operator's tool would: the server never reads half a file.
    let staged = path.with_extension("new");
    std::fs::write(&staged, text).expect("tokens written");
    std::fs::rename(&staged, path).expect("tokens in place");
}

const ALL_TOKENS: [(&str, &str); 4] = [
    ("read", READ),
    ("navigate", NAVIGATE),
    ("write", WRITE),
    ("admin", ADMIN),
];

/// What a call may get: through the check (any answer of the service itself), or refused.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Outcome {
    Allowed,
    Refused(Code),
}

/// The calls of the table, one per kind of access.
#[derive(Clone, Copy, Debug)]
enum Call {
    Stats,
    Batch,
    Plan,
    Navigate,
    ReportObstacle,
    SetEdgeStatus,
}

fn outcome(result: Result<(), ClientError>) -> Outcome {
    let Err(error) = result else {
        return Outcome::Allowed;
    };
    let code = error.code();
    // Any other answer is the service's own: the check let the call through.
    let refusals = [
        Code::Unauthenticated,
        Code::PermissionDenied,
        Code::Unavailable,
    ];
    if refusals.contains(&code) {
        Outcome::Refused(code)
    } else {
        Outcome::Allowed
    }
}

async fn make(call: Call, client: &mut Client, seq: u64) -> Outcome {
    let result = match call {
        Call::Stats => client.stats().await.map(drop),
        Call::Batch => client
            .apply(v1::ApplyBatchRequest {
                session: "security".to_owned(),
                reason: String::new(),
                ops: vec![v1::BatchOp {
                    op: Some(v1::batch_op::Op::UpsertNode(v1::Node {
                        id: 1_000 + seq,
                        name: format!("kiosk-{seq}"),
                        semantic_class: "kiosk".to_owned(),
                        position: Some(v1::Vec3::default()),
                        fields: Some(v1::node::Fields::Target(v1::TargetFields::default())),
                        ..v1::Node::default()
                    })),
                }],
            })
            .await
            .map(drop),
        Call::Plan => client
            .plan(crate::support::pose([0.0; 3]), "GoTo kiosk-1")
            .await
            .map(drop),
        Call::Navigate => client.navigate().await.map(drop),
        Call::ReportObstacle => client
            .obstructions
            .report_obstacle(v1::ReportObstacleRequest {
                obstacle: Some(v1::report_obstacle_request::Obstacle::Box(v1::Aabb {
                    min: Some(v1::Vec3::default()),
                    max: Some(v1::Vec3 {
                        x: 1.0,
                        y: 1.0,
                        z: 1.0,
                    }),
                })),
                ..v1::ReportObstacleRequest::default()
            })
            .await
            .map(drop)
            .map_err(ClientError::from),
        Call::SetEdgeStatus => client
            .obstructions
            .set_edge_status(v1::SetEdgeStatusRequest {
                edge_id: 1,
                status: v1::TraversalStatus::Blocked.into(),
                reason: String::new(),
            })
            .await
            .map(drop)
            .map_err(ClientError::from),
    };
    outcome(result)
}

/// Who presents a token (or none), the token, and what each call gets with it.
type Row = (&'static str, Option<&'static str>, Vec<(Call, Outcome)>);

/// Who may call what: each row a token (or none) and what each call gets with it.
fn table() -> Vec<Row> {
    use Call::{Batch, Navigate, Plan, ReportObstacle, SetEdgeStatus, Stats};
    use Outcome::{Allowed, Refused};
    let unauthenticated = Refused(Code::Unauthenticated);
    let denied = Refused(Code::PermissionDenied);
    let every = |outcome| {
        [Stats, Batch, Plan, Navigate, ReportObstacle, SetEdgeStatus]
            .into_iter()
            .map(|call| (call, outcome))
            .collect()
    };
    vec![
        ("no token", None, every(unauthenticated)),
        ("a wrong token", Some(WRONG), every(unauthenticated)),
        (
            "read",
            Some(READ),
            vec![
                (Stats, Allowed),
                (Plan, Allowed),
                (Batch, denied),
                (SetEdgeStatus, denied),
                (Navigate, denied),
                (ReportObstacle, denied),
            ],
        ),
        (
            "navigate",
            Some(NAVIGATE),
            vec![
                (Plan, Allowed),
                (Navigate, Allowed),
                (ReportObstacle, Allowed),
                (Stats, denied),
                (Batch, denied),
                (SetEdgeStatus, denied),
            ],
        ),
        (
            "write",
            Some(WRITE),
            vec![
                (Batch, Allowed),
                (SetEdgeStatus, Allowed),
                (ReportObstacle, Allowed),
                (Stats, denied),
                (Plan, denied),
                (Navigate, denied),
            ],
        ),
        ("admin", Some(ADMIN), every(Allowed)),
    ]
}

async fn client(server: &Server, options: ConnectOptions) -> Client {
    Client::connect_with(&server.url(), &options)
        .await
        .expect("a TLS connection")
}

/// What a `grpc.reflection.v1alpha` listing (grpcurl's `list`) gets with `token`.
async fn reflection_with(server: &Server, pki: &Pki, token: Option<&str>) -> Outcome {
    use tonic_reflection::pb::v1alpha::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest,
    };
    let tls = tonic::transport::ClientTlsConfig::new()
        .ca_certificate(tonic::transport::Certificate::from_pem(&pki.ca_pem));
    let channel = tonic::transport::Endpoint::from_shared(server.url())
        .expect("url")
        .tls_config(tls)
        .expect("tls")
        .connect()
        .await
        .expect("connect");
    let header: Option<tonic::metadata::AsciiMetadataValue> =
        token.map(|token| format!("Bearer {token}").parse().expect("a header"));
    let with_token = move |mut request: tonic::Request<()>| {
        if let Some(header) = &header {
            request
                .metadata_mut()
                .insert("authorization", header.clone());
        }
        Ok(request)
    };
    let mut reflection = ServerReflectionClient::with_interceptor(channel, with_token);
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let answered = match reflection
        .server_reflection_info(tokio_stream::iter([request]))
        .await
    {
        Ok(answers) => answers.into_inner().message().await.map(drop),
        Err(status) => Err(status),
    };
    outcome(answered.map_err(ClientError::from))
}

async fn health_without_a_token(server: &Server, pki: &Pki) -> ServingStatus {
    let tls = tonic::transport::ClientTlsConfig::new()
        .ca_certificate(tonic::transport::Certificate::from_pem(&pki.ca_pem));
    let channel = tonic::transport::Endpoint::from_shared(server.url())
        .expect("url")
        .tls_config(tls)
        .expect("tls")
        .connect()
        .await
        .expect("connect");
    health_client::HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: String::new(),
        })
        .await
        .expect("health answers without a token")
        .into_inner()
        .status()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_token_gets_what_its_role_allows_and_a_revoked_one_is_refused_after_the_reload() {
    let pki = Pki::new();
    let tokens = pki.path("tokens");
    write_tokens(&tokens, &ALL_TOKENS);
    let security = Security {
        tokens_file: Some(tokens.clone()),
        tokens_reload_ms: 50,
        ..pki.tls()
    };
    let db = tempfile::tempdir().expect("a store folder");
    let server = Server::start_secured(db, Limits::default(), security).await;

    let mut failures = Vec::new();
    let mut seq = 0;
    for (who, token, calls) in table() {
        let options = match token {
            Some(token) => pki.trusting().with_token(token),
            None => pki.trusting(),
        };
        let mut client = client(&server, options).await;
        for (call, expected) in calls {
            seq += 1;
            let got = make(call, &mut client, seq).await;
            if got != expected {
                failures.push(format!("{who}: {call:?} got {got:?}, not {expected:?}"));
            }
        }
    }
    // Reflection follows `read`.
    let reflection = [
        (None, Outcome::Refused(Code::Unauthenticated)),
        (Some(WRONG), Outcome::Refused(Code::Unauthenticated)),
        (Some(NAVIGATE), Outcome::Refused(Code::PermissionDenied)),
        (Some(WRITE), Outcome::Refused(Code::PermissionDenied)),
        (Some(READ), Outcome::Allowed),
        (Some(ADMIN), Outcome::Allowed),
    ];
    for (token, expected) in reflection {
        let got = reflection_with(&server, &pki, token).await;
        if got != expected {
            failures.push(format!(
                "reflection with {token:?}: {got:?}, not {expected:?}"
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(
        health_without_a_token(&server, &pki).await,
        ServingStatus::Serving
    );

    // Revoke WRITE, add NEW_WRITE: refused and taken once the file is reloaded, no restart.
    let mut writer = client(&server, pki.trusting().with_token(WRITE)).await;
    let mut new_writer = client(&server, pki.trusting().with_token(NEW_WRITE)).await;
    assert_eq!(
        make(Call::Batch, &mut new_writer, 900).await,
        Outcome::Refused(Code::Unauthenticated)
    );
    write_tokens(
        &tokens,
        &[("read", READ), ("write", NEW_WRITE), ("admin", ADMIN)],
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let revoked = make(Call::Batch, &mut writer, 901).await;
        if revoked == Outcome::Refused(Code::Unauthenticated) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the revoked token still gets {revoked:?} 10 s after the file changed"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(
        make(Call::Batch, &mut new_writer, 902).await,
        Outcome::Allowed
    );
    let mut reader = client(&server, pki.trusting().with_token(READ)).await;
    assert_eq!(make(Call::Stats, &mut reader, 903).await, Outcome::Allowed);
    server.stop().await;
}

/// Whether the client failed in its transport (no answer of the server's): a connection that
/// could not be made, or a call whose status tonic made from a transport error.
fn transport_failure(error: &ClientError) -> bool {
    match error {
        ClientError::Connect { .. } => true,
        ClientError::Rpc(status) => std::error::Error::source(status)
            .is_some_and(|source| source.is::<tonic::transport::Error>()),
        ClientError::Plan { .. } | ClientError::Config { .. } | ClientError::File(_) => false,
    }
}

/// What a client sees when it cannot speak to the server: its error's code and text.
async fn first_call(addr: &str, options: &ConnectOptions) -> Result<(), ClientError> {
    let mut client = Client::connect_with(addr, options).await?;
    client.stats().await.map(drop)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plaintext_and_untrusted_clients_never_reach_a_tls_port() {
    let pki = Pki::new();
    let db = tempfile::tempdir().expect("a store folder");
    let server = Server::start_secured(db, Limits::default(), pki.tls()).await;

    // Plaintext HTTP/2 to the TLS port: the connection opens, and the first call fails in the
    // client's transport, with no status of the server's: the server answers the client's
    // first bytes (not a TLS ClientHello) with a TLS alert and closes. Which code tonic makes
    // of that depends on what the client's HTTP/2 met first: the alert, read as a frame too
    // large (INTERNAL "h2 protocol error"), the close (CANCELLED "connection closed",
    // UNAVAILABLE), or a write after it (UNKNOWN "transport error", a broken pipe).
    let plaintext = first_call(
        &format!("http://{}", server.addr),
        &ConnectOptions::default(),
    )
    .await
    .expect_err("plaintext is refused");
    assert!(transport_failure(&plaintext), "{plaintext:?}");
    assert!(
        matches!(
            plaintext.code(),
            Code::Internal | Code::Cancelled | Code::Unavailable | Code::Unknown
        ),
        "{plaintext:?}"
    );

    // TLS trusting another CA: the handshake fails on the client's side.
    let stranger = ConnectOptions::default().with_tls_ca(pki.stranger_ca_pem.as_bytes());
    let untrusted = first_call(&server.url(), &stranger)
        .await
        .expect_err("an unknown CA is refused");
    assert!(
        matches!(untrusted, ClientError::Connect { .. }),
        "{untrusted:?}"
    );

    // An https address without a CA to trust is the client's configuration error.
    let no_ca = first_call(&server.url(), &ConnectOptions::default())
        .await
        .expect_err("no CA");
    assert!(matches!(no_ca, ClientError::Config { .. }), "{no_ca:?}");

    // The same port, trusting the right CA: served (no tokens on this server).
    assert!(first_call(&server.url(), &pki.trusting()).await.is_ok());
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_certificates_are_required_when_the_server_names_a_client_ca() {
    let pki = Pki::new();
    let security = Security {
        tls_client_ca: Some(pki.path("ca.pem")),
        ..pki.tls()
    };
    let db = tempfile::tempdir().expect("a store folder");
    let server = Server::start_secured(db, Limits::default(), security).await;

    // With TLS 1.3 the client's handshake is done before the server checks its certificate:
    // the server then closes, and the first call fails in the client's transport (UNKNOWN
    // "transport error", a broken pipe).
    let anonymous = first_call(&server.url(), &pki.trusting())
        .await
        .expect_err("no client certificate");
    assert!(transport_failure(&anonymous), "{anonymous:?}");
    // A certificate another CA signed is refused the same way.
    let (cert, key) = &pki.stranger_client;
    let impostor = pki
        .trusting()
        .with_client_identity(cert.as_bytes(), key.as_bytes());
    let impostor = first_call(&server.url(), &impostor)
        .await
        .expect_err("a client certificate of another CA");
    assert!(transport_failure(&impostor), "{impostor:?}");
    let robot = pki.trusting().with_client_identity(
        pki.client_cert_pem.as_bytes(),
        pki.client_key_pem.as_bytes(),
    );
    assert!(first_call(&server.url(), &robot).await.is_ok());
    server.stop().await;
}

/// What `serve` says when it refuses a listener on every interface with `security`, or `None`
/// if it serves (it is stopped at once then).
async fn refusal_beyond_loopback(db: &Path, security: Security) -> Option<String> {
    let listener = tokio::net::TcpListener::bind("0.0.0.0:0")
        .await
        .expect("bind");
    let config = spade_server::Config {
        security,
        ..spade_server::Config::new(db)
    };
    let served = spade_server::serve(config, listener, std::future::pending());
    match tokio::time::timeout(Duration::from_secs(10), served).await {
        Ok(result) => Some(result.expect_err("refused").to_string()),
        Err(_) => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_address_but_loopback_needs_tls_and_tokens_or_insecure() {
    let pki = Pki::new();
    let tokens = pki.path("tokens");
    write_tokens(&tokens, &ALL_TOKENS);
    let db = tempfile::tempdir().expect("a store folder");
    // Each refusal says what is missing and why, and comes before the store is opened.
    let refusals = [
        (Security::default(), "without TLS and tokens"),
        (
            Security {
                tokens_file: Some(tokens.clone()),
                ..Security::default()
            },
            "tokens would cross the network in the clear",
        ),
        (
            pki.tls(),
            "without tokens (--tokens FILE, or --tls-client-ca",
        ),
    ];
    for (security, missing) in refusals {
        let refused = refusal_beyond_loopback(db.path(), security)
            .await
            .expect("refused");
        assert!(
            refused.contains(missing)
                && refused.contains("--insecure")
                && refused.contains("anyone who reaches this address could read and change"),
            "{refused}"
        );
    }
    assert!(
        std::fs::read_dir(db.path())
            .expect("the folder")
            .next()
            .is_none(),
        "the store was not opened"
    );

    // --insecure serves every interface in the clear (reached here over loopback) ...
    let insecure = Security {
        insecure: true,
        ..Security::default()
    };
    let server = Server::start_on("0.0.0.0:0", db, Limits::default(), insecure).await;
    let served = first_call(&server.url(), &ConnectOptions::default()).await;
    assert!(served.is_ok(), "{served:?}");
    let db = server.stop().await;
    // ... and so do TLS and tokens, without it.
    let secured = Security {
        tokens_file: Some(tokens),
        ..pki.tls()
    };
    let server = Server::start_on("0.0.0.0:0", db, Limits::default(), secured).await;
    let served = first_call(&server.url(), &pki.trusting().with_token(READ)).await;
    assert!(served.is_ok(), "{served:?}");
    server.stop().await;
}

/// Every event of every crate at TRACE, server's and client's, on this test's thread: the test
/// runs on a current-thread runtime, so the server's connection tasks and the check run here.
#[tokio::test(flavor = "current_thread")]
async fn no_token_appears_in_the_logs_even_at_trace() {
    // tracing-core decides a callsite's interest from the dispatcher of the thread that hits it
    // first while only one dispatcher is registered: a second one (that takes nothing) makes it
    // ask every dispatcher, so events first hit by the other tests' threads still reach ours.
    let _second = tracing::Dispatch::new(tracing::subscriber::NoSubscriber::default());
    let captured = Captured::default();
    let writer = captured.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::TRACE)
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .finish();
    let _scope = tracing::subscriber::set_default(subscriber);

    let dir = tempfile::tempdir().expect("a folder");
    let tokens = dir.path().join("tokens");
    write_tokens(&tokens, &ALL_TOKENS);
    let security = Security {
        tokens_file: Some(tokens.clone()),
        tokens_reload_ms: 20,
        ..Security::default()
    };
    let db = tempfile::tempdir().expect("a store folder");
    let server = Server::start_secured(db, Limits::default(), security).await;
    let connect = |token: &str| ConnectOptions::default().with_token(token);
    for token in [READ, WRITE, WRONG, ADMIN] {
        let mut client = Client::connect_with(&server.url(), &connect(token))
            .await
            .expect("connect");
        let _ = client.stats().await;
        let _ = make(Call::Batch, &mut client, 1).await;
    }
    // A token sent by a client that does not mark the header sensitive (as grpcurl does not).
    let channel = tonic::transport::Endpoint::from_shared(server.url())
        .expect("url")
        .connect()
        .await
        .expect("connect");
    let mut store = v1::store_client::StoreClient::new(channel);
    let mut request = tonic::Request::new(v1::GetStatsRequest {});
    request.metadata_mut().insert(
        "authorization",
        format!("Bearer {READ}").parse().expect("a header"),
    );
    assert!(store.get_stats(request).await.is_ok());
    // A file that does not parse, with a token on its bad line: not reloaded, and not logged.
    std::fs::write(&tokens, format!("reed {NAVIGATE}\n")).expect("written");
    tokio::time::sleep(Duration::from_millis(200)).await;
    server.stop().await;

    let logs = captured.text();
    assert!(
        logs.contains("call refused") && logs.contains("tokens file not reloaded"),
        "the capture saw the check's events: {} bytes, refused {}, reload {}",
        logs.len(),
        logs.contains("call refused"),
        logs.contains("tokens file not reloaded")
    );
    for token in [READ, NAVIGATE, WRITE, ADMIN, WRONG] {
        assert!(!logs.contains(token), "a token is in the logs");
    }
}
