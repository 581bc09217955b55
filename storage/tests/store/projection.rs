//! `project(scope, mode)` per task mode, and that it reads only its relation's entries.

use spade_model::{EdgeId, NodeId, Scope, TaskMode};

use crate::fixtures::{open_temp, small_city};

fn ids(edges: &[spade_model::Edge]) -> Vec<u64> {
    edges.iter().map(|edge| edge.id.0).collect()
}

#[test]
fn each_mode_projects_its_relations_per_scope() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let project = |scope, mode| store.project(scope, mode).expect("project");

    assert_eq!(
        ids(&project(Scope::Global, TaskMode::PathFinding).edges),
        [1]
    );
    assert_eq!(
        ids(&project(Scope::Global, TaskMode::AnomalyDetection).edges),
        [2]
    );
    assert_eq!(
        ids(&project(Scope::Global, TaskMode::SceneUnderstanding).edges),
        [2]
    );

    let level = Scope::Within(NodeId(2));
    assert_eq!(ids(&project(level, TaskMode::PathFinding).edges), [3]);
    assert_eq!(
        ids(&project(level, TaskMode::SceneUnderstanding).edges),
        [4]
    );

    // the pose crossing between the two targets realises T-T edge 1
    let crossing = Scope::between(NodeId(6), NodeId(1));
    assert_eq!(ids(&project(crossing, TaskMode::PathFinding).edges), [5]);
    // parent-child edge target -> level lives in the target's graph
    assert_eq!(
        ids(&project(Scope::Within(NodeId(1)), TaskMode::SceneUnderstanding).edges),
        [8]
    );
    // pose -> feature observation lives in the pose's graph
    assert_eq!(
        ids(&project(Scope::Within(NodeId(3)), TaskMode::AnomalyDetection).edges),
        [6]
    );
}

#[test]
fn projection_reads_only_its_own_relation_while_filtering_reads_all() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let level = Scope::Within(NodeId(2));
    let indexed = store
        .project(level, TaskMode::PathFinding)
        .expect("project");
    let filtered = store
        .project_by_filter(level, TaskMode::PathFinding)
        .expect("filter");
    assert_eq!(indexed.edges, filtered.edges);
    assert_eq!(indexed.entries_read, 1);
    assert_eq!(
        filtered.entries_read, 2,
        "the symbolic edge is read and dropped"
    );
}

#[test]
fn blocked_edges_stay_projected_with_their_status() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let mut edge = store.edge(EdgeId(3)).expect("read").expect("exists");
    edge.relation = spade_model::Relation::Traversable {
        cost: 10.0,
        status: spade_model::TraversalStatus::Blocked,
    };
    let mut batch = spade_storage::WriteBatch::new("obstruction");
    batch.upsert_edge(edge.clone());
    store.apply(&batch).expect("status change");
    let projected = store
        .project(Scope::Within(NodeId(2)), TaskMode::PathFinding)
        .expect("project");
    assert_eq!(projected.edges, vec![edge]);
}
