//! `Store.Import` over the network: Hydra's apartment streamed in chunks, planned on; a
//! malformed file, a file over the limit, a reader's token: refused, nothing written.

use std::path::PathBuf;

use spade_client::{ClientError, v1};
use spade_server::Limits;

use crate::support::{Server, pose};

fn apartment() -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/spark_dsg/apartment_dsg_v1_1_3.json");
    std::fs::read(path).expect("the shared Hydra example")
}

fn status(error: ClientError) -> tonic::Status {
    if let ClientError::Rpc(status) = error {
        return status;
    }
    panic!("not a status: {error:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hydra_file_streamed_in_chunks_is_imported_and_planned_on() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    // Blank space after the graph (JSON allows it) makes the file more than one chunk.
    let mut file = apartment();
    file.extend(std::iter::repeat_n(b' ', spade_client::IMPORT_CHUNK_BYTES));
    assert!(
        file.len() > spade_client::IMPORT_CHUNK_BYTES,
        "sent in two chunks"
    );
    let response = client
        .import(
            "spark-dsg",
            "hydra run 1",
            std::io::Cursor::new(file.clone()),
        )
        .await
        .expect("imported");
    assert_eq!(
        (
            response.targets,
            response.levels,
            response.poses,
            response.features
        ),
        (1, 1, 185, 7)
    );
    assert_eq!(response.traversable_edges, 396);
    assert_eq!(response.first_revision, 1);
    let report: serde_json::Value = serde_json::from_str(&response.report_json).expect("JSON");
    assert_eq!(report["skipped"]["agents"], 102);
    let change = client
        .store
        .get_change(v1::GetChangeRequest {
            revision: response.last_revision,
        })
        .await
        .expect("the import's change")
        .into_inner();
    assert_eq!(change.session, "hydra run 1");

    // The server's planner sees the imported map at once.
    let route = client
        .plan(pose([-13.15, -2.45, 1.75]), "Inspect label-5")
        .await
        .expect("a route on the imported map");
    assert_eq!(route.start_pose_id, 8070450532247928838);
    assert!(route.cost_m > 0.0);

    // A malformed file: INVALID_ARGUMENT naming the field; nothing written.
    let before = client.stats().await.expect("stats");
    let text = String::from_utf8(file).expect("UTF-8");
    let at = text.find("\"nodes\":[").expect("nodes");
    let broken = format!(
        "{}{}",
        &text[..at],
        text[at..].replacen("\"id\":", "\"id\":1.5e3,\"x\":", 1)
    );
    let refused = client
        .import(
            "spark-dsg",
            "broken",
            std::io::Cursor::new(broken.into_bytes()),
        )
        .await
        .expect_err("a float id");
    let refused = status(refused);
    assert_eq!(refused.code(), tonic::Code::InvalidArgument, "{refused:?}");
    assert!(
        refused.message().contains("nodes[0].id"),
        "{}",
        refused.message()
    );
    let unknown = status(
        client
            .import("hydra-binary", "x", std::io::Cursor::new(b"{}".to_vec()))
            .await
            .expect_err("an unknown format"),
    );
    assert_eq!(unknown.code(), tonic::Code::InvalidArgument);
    assert!(
        unknown.message().contains("ImportChunk.format"),
        "{}",
        unknown.message()
    );
    assert_eq!(
        client.stats().await.expect("stats"),
        before,
        "nothing written"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_file_over_the_import_limit_is_refused_and_nothing_is_written() {
    let limits = Limits {
        max_import_bytes: 100_000,
        ..Limits::default()
    };
    let server = Server::start(limits).await;
    let mut client = server.client().await;
    let refused = status(
        client
            .import("spark-dsg", "big", std::io::Cursor::new(apartment()))
            .await
            .expect_err("over the limit"),
    );
    assert_eq!(
        refused.code(),
        tonic::Code::ResourceExhausted,
        "{refused:?}"
    );
    assert!(
        refused.message().contains("limits.max_import_bytes"),
        "{}",
        refused.message()
    );
    assert_eq!(client.stats().await.expect("stats").revision, 0);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_node_of_a_repeated_name_is_found_by_it() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let place = 8070450532247928832_u64;
    let object_id = |index: u64| (u64::from(b'O') << 56) | index;
    let object = |index: u64, x: f64| {
        format!(
            r#"{{"id": {}, "layer": 2, "attributes": {{"type": "ObjectNodeAttributes",
               "position": [{x}, 0.5, 1.0], "name": "chair"}}}}"#,
            object_id(index)
        )
    };
    let file = format!(
        r#"{{"nodes": [{{"id": {place}, "layer": 3, "attributes": {{"type": "PlaceNodeAttributes",
            "position": [0.0, 0.0, 1.0], "name": ""}}}}, {}, {}],
           "edges": [{{"source": {place}, "target": {}}}, {{"source": {}, "target": {place}}}]}}"#,
        object(0, 0.1),
        object(1, 0.2),
        object_id(0),
        object_id(1),
    );
    client
        .import(
            "spark-dsg",
            "chairs",
            std::io::Cursor::new(file.into_bytes()),
        )
        .await
        .expect("imported");
    let unique = client
        .scene_graph
        .find_by_name(v1::FindByNameRequest {
            parent_id: place,
            name: String::from("chair (O1)"),
        })
        .await
        .expect("the second chair by its unique name")
        .into_inner();
    assert_eq!(unique.id, object_id(1));
    let all = client
        .scene_graph
        .find_all_by_name(v1::FindAllByNameRequest {
            parent_id: place,
            name: String::from("chair"),
            ..v1::FindAllByNameRequest::default()
        })
        .await
        .expect("listed")
        .into_inner();
    let names: Vec<&str> = all.nodes.iter().map(|node| node.name.as_str()).collect();
    assert_eq!(names, ["chair", "chair (O1)"]);
    let page = client
        .scene_graph
        .find_all_by_name(v1::FindAllByNameRequest {
            parent_id: place,
            name: String::from("chair"),
            limit: 1,
            ..v1::FindAllByNameRequest::default()
        })
        .await
        .expect("a page")
        .into_inner();
    assert_eq!((page.nodes.len(), page.next_after_id), (1, object_id(0)));
    let missing = client
        .scene_graph
        .find_all_by_name(v1::FindAllByNameRequest {
            parent_id: 42,
            name: String::from("chair"),
            ..v1::FindAllByNameRequest::default()
        })
        .await
        .expect_err("no node 42");
    assert_eq!(missing.code(), tonic::Code::NotFound);
    server.stop().await;
}
