//! `spade.v1.SceneGraph`: batches, reads and queries, and their refusals.

use spade_model::{Layer, RelationKind, Scope};
use spade_proto::convert::node_to_wire;
use spade_proto::v1::{self, batch_op::Op, scene_graph_server::SceneGraph};
use tonic::{Code, Request};

use crate::support::{Fixture, answer, refused, scope};

fn batch(ops: Vec<Op>) -> Request<v1::ApplyBatchRequest> {
    Request::new(v1::ApplyBatchRequest {
        session: "handlers".to_owned(),
        reason: String::new(),
        ops: ops
            .into_iter()
            .map(|op| v1::BatchOp { op: Some(op) })
            .collect(),
    })
}

#[tokio::test]
async fn apply_batch_commits_a_new_revision_or_refuses_the_whole_batch() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let mut kiosk = fixture.targets()[0].clone();
    kiosk.id = spade_model::NodeId(fixture.free_id());
    kiosk.name = "new-kiosk".to_owned();
    kiosk.fields = spade_model::LayerFields::Target {
        inspection: spade_model::InspectionStatus::Pending,
        transition_level: None,
    };
    let committed = answer(
        service
            .apply_batch(batch(vec![Op::UpsertNode(node_to_wire(&kiosk))]))
            .await,
        "a new target",
    );
    assert_eq!((committed.revision, committed.nodes_changed), (2, 1));

    let parent = fixture.targets()[1].id.0;
    refused(
        service
            .apply_batch(batch(vec![Op::DeleteNodeId(parent)]))
            .await,
        Code::FailedPrecondition,
        "cascade",
    );
    let mut shapeless = node_to_wire(&kiosk);
    shapeless.fields = None;
    refused(
        service
            .apply_batch(batch(vec![Op::UpsertNode(shapeless)]))
            .await,
        Code::InvalidArgument,
        "spade.v1.ApplyBatchRequest.ops[0].upsert_node.fields",
    );
    let empty = Request::new(v1::ApplyBatchRequest {
        session: "handlers".to_owned(),
        reason: String::new(),
        ops: vec![v1::BatchOp { op: None }],
    });
    refused(
        service.apply_batch(empty).await,
        Code::InvalidArgument,
        "ops[0]: required: one of upsert_node",
    );
}

#[tokio::test]
async fn apply_batch_warns_of_a_new_target_without_poses_and_commits_it() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let mut kiosk = fixture.targets()[0].clone();
    kiosk.id = spade_model::NodeId(fixture.free_id());
    kiosk.name = "empty-kiosk".to_owned();
    kiosk.fields = spade_model::LayerFields::Target {
        inspection: spade_model::InspectionStatus::Pending,
        transition_level: None,
    };
    let level = spade_model::Node::level(
        spade_model::NodeId(kiosk.id.0 + 1),
        kiosk.id,
        "level-0",
        0,
        kiosk.position,
    );
    let committed = answer(
        service
            .apply_batch(batch(vec![
                Op::UpsertNode(node_to_wire(&kiosk)),
                Op::UpsertNode(node_to_wire(&level)),
            ]))
            .await,
        "a target with an empty level",
    );
    assert_eq!(committed.nodes_changed, 2);
    let kinds: Vec<(i32, u64, u64)> = committed
        .warnings
        .iter()
        .map(|warning| (warning.kind, warning.node_id, warning.other_id))
        .collect();
    assert_eq!(
        kinds,
        [
            (
                v1::MapWarningKind::LevelWithoutPoses as i32,
                level.id.0,
                kiosk.id.0
            ),
            (v1::MapWarningKind::TargetWithoutPoses as i32, kiosk.id.0, 0),
        ],
        "{:?}",
        committed.warnings
    );
    assert!(committed.warnings[0].message.contains("has no pose"));
}

#[tokio::test]
async fn get_node_and_get_edge_answer_what_is_stored_or_not_found() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let target = fixture.targets()[0];
    let node = answer(
        service
            .get_node(Request::new(v1::GetNodeRequest {
                node_id: target.id.0,
            }))
            .await,
        "a target",
    );
    assert_eq!(node, node_to_wire(target));
    let free = fixture.free_id();
    refused(
        service
            .get_node(Request::new(v1::GetNodeRequest { node_id: free }))
            .await,
        Code::NotFound,
        &format!("node {free} not found"),
    );

    let stored = fixture.edge_of(RelationKind::Traversable);
    let edge = answer(
        service
            .get_edge(Request::new(v1::GetEdgeRequest {
                edge_id: stored.id.0,
            }))
            .await,
        "an edge",
    );
    assert_eq!(edge.id, stored.id.0);
    refused(
        service
            .get_edge(Request::new(v1::GetEdgeRequest { edge_id: free }))
            .await,
        Code::NotFound,
        &format!("edge {free} not found"),
    );
}

#[tokio::test]
async fn a_damaged_node_record_answers_data_loss() {
    let fixture = Fixture::new();
    let target = fixture.targets()[0].id;
    fixture.damage("nodes", &target.0.to_be_bytes());
    refused(
        fixture
            .services
            .scene_graph
            .get_node(Request::new(v1::GetNodeRequest { node_id: target.0 }))
            .await,
        Code::DataLoss,
        &format!("node {target}"),
    );
}

#[tokio::test]
async fn list_children_answers_a_scope_s_children_sorted() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let target = fixture.targets()[2].id;
    let list = answer(
        service
            .list_children(Request::new(v1::ListChildrenRequest {
                scope: scope(Scope::Within(target)),
            }))
            .await,
        "the target's levels",
    );
    let ids: Vec<u64> = list.nodes.iter().map(|node| node.id).collect();
    let expected: Vec<u64> = fixture.children(target).iter().map(|id| id.0).collect();
    assert_eq!(ids, expected);
    let global = answer(
        service
            .list_children(Request::new(v1::ListChildrenRequest {
                scope: scope(Scope::Global),
            }))
            .await,
        "the targets",
    );
    assert_eq!(global.nodes.len(), fixture.targets().len());

    let between = Scope::between(target, fixture.targets()[0].id);
    refused(
        service
            .list_children(Request::new(v1::ListChildrenRequest {
                scope: scope(between),
            }))
            .await,
        Code::InvalidArgument,
        "spade.v1.ListChildrenRequest.scope: a between scope has no children",
    );
    let free = spade_model::NodeId(fixture.free_id());
    refused(
        service
            .list_children(Request::new(v1::ListChildrenRequest {
                scope: scope(Scope::Within(free)),
            }))
            .await,
        Code::NotFound,
        &format!("node {free}"),
    );
    refused(
        service
            .list_children(Request::new(v1::ListChildrenRequest { scope: None }))
            .await,
        Code::InvalidArgument,
        "spade.v1.ListChildrenRequest.scope: required",
    );
}

#[tokio::test]
async fn find_by_name_answers_the_named_child_or_not_found() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let target = fixture.targets()[1];
    let found = answer(
        service
            .find_by_name(Request::new(v1::FindByNameRequest {
                parent_id: 0,
                name: target.name.clone(),
            }))
            .await,
        "a target by name",
    );
    assert_eq!(found.id, target.id.0);
    refused(
        service
            .find_by_name(Request::new(v1::FindByNameRequest {
                parent_id: target.id.0,
                name: "nowhere".to_owned(),
            }))
            .await,
        Code::NotFound,
        &format!("no node named `nowhere` in within:{}", target.id),
    );
}

#[tokio::test]
async fn find_by_class_and_by_layer_page_in_id_order() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let targets: Vec<u64> = fixture.targets().iter().map(|node| node.id.0).collect();
    let first = answer(
        service
            .find_by_layer(Request::new(v1::FindByLayerRequest {
                layer: v1::Layer::Target.into(),
                after_id: 0,
                limit: 2,
            }))
            .await,
        "a page of targets",
    );
    let ids: Vec<u64> = first.nodes.iter().map(|node| node.id).collect();
    assert_eq!(ids, targets[..2]);
    assert_eq!(first.next_after_id, targets[1]);
    refused(
        service
            .find_by_layer(Request::new(v1::FindByLayerRequest::default()))
            .await,
        Code::InvalidArgument,
        "spade.v1.FindByLayerRequest.layer: required",
    );

    let class = fixture.targets()[0].class.clone();
    let same: Vec<u64> = fixture
        .nodes_in(Layer::Target)
        .iter()
        .filter(|node| node.class == class)
        .map(|node| node.id.0)
        .collect();
    let found = answer(
        service
            .find_by_class(Request::new(v1::FindByClassRequest {
                semantic_class: class,
                after_id: 0,
                limit: 0,
            }))
            .await,
        "the targets of a class",
    );
    let ids: Vec<u64> = found.nodes.iter().map(|node| node.id).collect();
    assert_eq!(ids, same);
    refused(
        service
            .find_by_class(Request::new(v1::FindByClassRequest {
                semantic_class: "kiosk".to_owned(),
                after_id: 0,
                limit: 20_000,
            }))
            .await,
        Code::InvalidArgument,
        "spade.v1.FindByClassRequest.limit: at most 10000, got 20000",
    );
}

#[tokio::test]
async fn nodes_within_radius_answers_the_nearest_first() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let pose = fixture.nodes_in(Layer::Pose)[0];
    let [x, y, z] = pose.position;
    let near = answer(
        service
            .nodes_within_radius(Request::new(v1::NodesWithinRadiusRequest {
                center: Some(v1::Vec3 { x, y, z }),
                radius_m: 5.0,
                layer: v1::Layer::Pose.into(),
                limit: 0,
            }))
            .await,
        "the poses near a pose",
    );
    assert_eq!(near.nodes.first().map(|node| node.id), Some(pose.id.0));
    refused(
        service
            .nodes_within_radius(Request::new(v1::NodesWithinRadiusRequest {
                center: Some(v1::Vec3 { x, y, z }),
                radius_m: -1.0,
                layer: 0,
                limit: 0,
            }))
            .await,
        Code::InvalidArgument,
        "spade.v1.NodesWithinRadiusRequest.radius_m: must be finite and > 0, got -1",
    );
}

#[tokio::test]
async fn edges_of_answers_a_node_s_edges_sorted() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let pose = fixture.nodes_in(Layer::Pose)[0].id;
    let list = answer(
        service
            .edges_of(Request::new(v1::EdgesOfRequest { node_id: pose.0 }))
            .await,
        "a pose's edges",
    );
    let ids: Vec<u64> = list.edges.iter().map(|edge| edge.id).collect();
    let expected: Vec<u64> = fixture
        .city
        .edges
        .iter()
        .filter(|edge| edge.src == pose || edge.dst == pose)
        .map(|edge| edge.id.0)
        .collect();
    assert!(!ids.is_empty());
    assert_eq!(ids, expected);
    let free = fixture.free_id();
    refused(
        service
            .edges_of(Request::new(v1::EdgesOfRequest { node_id: free }))
            .await,
        Code::NotFound,
        &format!("node {free} not found"),
    );
}
