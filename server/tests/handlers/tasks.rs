//! `spade.v1.Tasks`: a scope's projection for one task mode, in chunks, and its refusals.

use spade_model::{RelationKind, Scope, TaskMode};
use spade_proto::convert::mode_to_wire;
use spade_proto::v1::{self, tasks_server::Tasks};
use tokio_stream::StreamExt;
use tonic::{Code, Request};

use crate::support::{Fixture, scope};

fn subsample(scope_of: Scope, mode: i32, chunk_edges: u32) -> Request<v1::SubsampleRequest> {
    Request::new(v1::SubsampleRequest {
        scope: scope(scope_of),
        mode,
        chunk_edges,
    })
}

#[tokio::test]
async fn subsample_streams_the_global_path_finding_graph_in_chunks_of_one_revision() {
    let fixture = Fixture::new();
    let mode = mode_to_wire(TaskMode::PathFinding).into();
    let Ok(response) = fixture
        .services
        .tasks
        .subsample(subsample(Scope::Global, mode, 2))
        .await
    else {
        panic!("the global graph is subsampled");
    };
    let chunks: Vec<v1::SubsampleChunk> = response
        .into_inner()
        .map(|chunk| chunk.expect("a chunk"))
        .collect()
        .await;
    let edges: Vec<&v1::Edge> = chunks.iter().flat_map(|chunk| &chunk.edges).collect();
    let total = chunks.first().map_or(0, |chunk| chunk.total_edges);
    assert!(total > 0);
    assert_eq!(edges.len() as u64, total);
    assert!(chunks.iter().all(|chunk| chunk.edges.len() <= 2));
    assert!(chunks.iter().all(|chunk| chunk.revision == 1));
    let targets: Vec<u64> = fixture.targets().iter().map(|node| node.id.0).collect();
    assert!(edges.iter().all(|edge| {
        matches!(edge.relation, Some(v1::edge::Relation::Traversable(_)))
            && targets.contains(&edge.src_id)
            && targets.contains(&edge.dst_id)
    }));
    let stored = fixture
        .city
        .edges
        .iter()
        .filter(|edge| {
            edge.relation.kind() == RelationKind::Traversable
                && targets.contains(&edge.src.0)
                && targets.contains(&edge.dst.0)
        })
        .count();
    assert_eq!(edges.len(), stored);
}

#[tokio::test]
async fn subsample_refuses_a_missing_scope_node_an_unspecified_mode_and_a_large_chunk() {
    let fixture = Fixture::new();
    let tasks = &fixture.services.tasks;
    let mode = mode_to_wire(TaskMode::PathFinding).into();
    let free = spade_model::NodeId(fixture.free_id());
    for (request, code, names) in [
        (
            subsample(Scope::Within(free), mode, 0),
            Code::NotFound,
            format!("node {free} not found"),
        ),
        (
            subsample(Scope::Global, 0, 0),
            Code::InvalidArgument,
            "spade.v1.SubsampleRequest.mode: required".to_owned(),
        ),
        (
            subsample(Scope::Global, mode, 100_000),
            Code::InvalidArgument,
            "spade.v1.SubsampleRequest.chunk_edges: at most 65536, got 100000".to_owned(),
        ),
    ] {
        let Err(status) = tasks.subsample(request).await else {
            panic!("not refused: {names}");
        };
        assert_eq!(status.code(), code, "{}", status.message());
        assert!(status.message().contains(&names), "{}", status.message());
    }
}
