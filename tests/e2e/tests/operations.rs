//! What operations see, over the network: the metrics endpoint's figures after known calls, the
//! request id of every call (sent back, and on the log lines the call causes), and the
//! background scrub. A binary of its own: the metrics recorder is the process's, so the counts
//! here are of this test's calls alone.

use std::time::Duration;

use spade_client::{Client, v1};
use spade_server::{Config, Operations};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

#[path = "e2e/support.rs"]
#[allow(dead_code)]
mod support;

use support::Captured;

/// The body of `GET /metrics` from `addr`.
async fn scrape(addr: std::net::SocketAddr) -> String {
    let mut stream = tokio::net::TcpStream::connect(addr)
        .await
        .expect("connect to the metrics port");
    stream
        .write_all(b"GET /metrics HTTP/1.1\r\nHost: spade\r\nConnection: close\r\n\r\n")
        .await
        .expect("send the request");
    let mut answer = String::new();
    stream
        .read_to_string(&mut answer)
        .await
        .expect("read the answer");
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    answer
}

/// The value of the sample `name{labels}` in Prometheus text, if present.
fn sample(text: &str, name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    text.lines()
        .filter(|line| !line.starts_with('#'))
        .find(|line| {
            let Some(rest) = line.strip_prefix(name) else {
                return false;
            };
            (rest.starts_with('{') || rest.starts_with(' '))
                && labels
                    .iter()
                    .all(|(key, value)| rest.contains(&format!("{key}=\"{value}\"")))
        })
        .and_then(|line| line.rsplit(' ').next()?.parse().ok())
}

/// A GetStats call carrying `id` as its `x-request-id`; the id the server sent back.
async fn stats_with_id(url: &str, id: &str) -> Option<String> {
    let channel = tonic::transport::Endpoint::from_shared(url.to_owned())
        .expect("url")
        .connect()
        .await
        .expect("connect");
    let mut store = v1::store_client::StoreClient::new(channel);
    let mut request = tonic::Request::new(v1::GetStatsRequest {});
    request
        .metadata_mut()
        .insert("x-request-id", id.parse().expect("a header"));
    let response = store.get_stats(request).await.expect("stats");
    response
        .metadata()
        .get("x-request-id")
        .and_then(|value| value.to_str().ok())
        .map(str::to_owned)
}

/// Every figure the issue names, read from the endpoint after calls whose counts are known; a
/// request id on the log lines of the call that caused them; the scrub's figures.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_metrics_endpoint_counts_known_calls_and_logs_carry_the_request_id() {
    let captured = Captured::default();
    let writer = captured.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_env_filter("spade_server=debug,spade_storage=debug")
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .finish();
    tracing::subscriber::set_global_default(subscriber).expect("the only subscriber");

    let db = tempfile::tempdir().expect("a store folder");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let metrics = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let (addr, metrics_addr) = (
        listener.local_addr().expect("addr"),
        metrics.local_addr().expect("addr"),
    );
    let config = Config {
        addr,
        operations: Operations {
            scrub_every_s: 1,
            ..Operations::default()
        },
        ..Config::new(db.path())
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = spade_server::Server::open(config)
        .await
        .expect("open")
        .with_metrics(metrics);
    let task = tokio::spawn(server.serve(listener, async {
        let _ = stopped.await;
    }));
    let url = format!("http://{addr}");
    let mut client = Client::connect(&url).await.expect("connect");

    // Known calls: 1 + 2 batches, 3 plans answered, 1 plan refused, 1 unknown node.
    let city = support::city(4);
    support::ingest(&mut client, &city).await;
    let names = support::target_names(&city);
    let start = support::pose(support::target_start(&mut client, &names[0]).await);
    for name in &names[1..4] {
        client
            .plan(start, &format!("GoTo {name}"))
            .await
            .expect("a route");
    }
    let refused = client.plan(start, "GoTo no-such-target").await;
    assert!(refused.is_err());
    let missing = client
        .scene_graph
        .get_node(v1::GetNodeRequest { node_id: 999_999 })
        .await
        .expect_err("no such node");
    assert_eq!(missing.code(), tonic::Code::NotFound);

    // The client's id comes back, and is on the log lines of the call; a call without one gets
    // one of the server's.
    assert_eq!(
        stats_with_id(&url, "trace-7f3a.1").await.as_deref(),
        Some("trace-7f3a.1")
    );
    let made = stats_with_id(&url, "not a usable id").await.expect("an id");
    assert_ne!(made, "not a usable id");
    let batch = client
        .apply(v1::ApplyBatchRequest {
            session: "ops".to_owned(),
            reason: "rename".to_owned(),
            ops: vec![v1::BatchOp {
                op: Some(v1::batch_op::Op::DeleteNodeId(999_998)),
            }],
        })
        .await;
    assert!(batch.is_err(), "deleting a missing node is refused");

    // The scrub runs every second.
    tokio::time::sleep(Duration::from_millis(2_500)).await;
    let text = scrape(metrics_addr).await;
    let rpc = |method: &str, code: &str| {
        sample(
            &text,
            "spade_rpc_requests_total",
            &[("method", method), ("code", code)],
        )
    };
    assert_eq!(
        rpc("spade.v1.SceneGraph/ApplyBatch", "OK"),
        Some(2.0),
        "{text}"
    );
    assert_eq!(rpc("spade.v1.Planner/Plan", "OK"), Some(3.0), "{text}");
    assert_eq!(
        rpc("spade.v1.Planner/Plan", "NOT_FOUND"),
        Some(1.0),
        "{text}"
    );
    assert_eq!(
        rpc("spade.v1.SceneGraph/GetNode", "NOT_FOUND"),
        Some(1.0),
        "{text}"
    );
    assert_eq!(rpc("spade.v1.Store/GetStats", "OK"), Some(2.0), "{text}");
    assert!(
        rpc("spade.v1.SceneGraph/ApplyBatch", "NOT_FOUND").is_some(),
        "{text}"
    );
    assert!(
        sample(
            &text,
            "spade_rpc_duration_seconds_count",
            &[("method", "spade.v1.Planner/Plan"), ("code", "OK")]
        ) == Some(3.0),
        "{text}"
    );
    assert_eq!(
        sample(
            &text,
            "spade_plans_total",
            &[("planner", "spade"), ("outcome", "ok")]
        ),
        Some(3.0),
        "{text}"
    );
    assert!(sample(&text, "spade_store_commit_seconds_count", &[]).is_some_and(|n| n >= 2.0));
    assert!(sample(&text, "spade_store_flush_seconds_count", &[]).is_some_and(|n| n >= 2.0));
    assert!(sample(&text, "spade_store_size_bytes", &[]).is_some_and(|bytes| bytes > 0.0));
    assert!(sample(&text, "spade_store_revision", &[]).is_some_and(|revision| revision >= 2.0));
    assert_eq!(
        sample(&text, "spade_navigation_streams_open", &[]),
        Some(0.0)
    );
    assert!(
        sample(
            &text,
            "spade_cache_total",
            &[("cache", "pose_index"), ("outcome", "hit")]
        )
        .is_some(),
        "{text}"
    );
    assert_eq!(
        sample(
            &text,
            "spade_cache_total",
            &[("cache", "stored_overlay"), ("outcome", "built")]
        ),
        Some(1.0),
        "{text}"
    );
    assert!(
        sample(&text, "spade_scrubs_total", &[("outcome", "clean")]).is_some_and(|n| n >= 1.0),
        "{text}"
    );
    assert_eq!(
        sample(&text, "spade_scrub_damaged_records", &[]),
        Some(0.0),
        "{text}"
    );

    let logs = captured.text();
    assert!(
        logs.lines()
            .any(|line| line.contains("request_id=trace-7f3a.1")),
        "{logs}"
    );
    // The store's own event, on the blocking pool, carries the id of the call that caused it.
    assert!(
        logs.lines().any(|line| line.contains("committed batch")
            && line.contains("ApplyBatch")
            && line.contains("request_id=")),
        "{logs}"
    );
    assert!(
        logs.contains("scrub: every record read back and checked"),
        "{logs}"
    );

    let _ = stop.send(());
    task.await.expect("the server task").expect("a clean stop");
}
