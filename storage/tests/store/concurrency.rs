//! Readers against a concurrent writer: a projection never shows part of a batch.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use spade_model::{Edge, EdgeId, Node, NodeId, Relation, Scope, TaskMode};
use spade_storage::WriteBatch;

use crate::fixtures::open_temp;

const TARGETS: u64 = 40;

#[test]
fn projections_and_snapshots_never_see_half_a_batch() {
    let (_dir, store) = open_temp();
    let store = Arc::new(store);
    let mut batch = WriteBatch::new("setup");
    for id in 1..=TARGETS {
        batch.upsert_node(Node::target(
            NodeId(id),
            &format!("t{id}"),
            "car",
            [id as f64, 0.0, 0.0],
        ));
    }
    // a ring of TARGETS traversable edges
    for id in 1..=TARGETS {
        let next = id % TARGETS + 1;
        batch.upsert_edge(Edge::new(
            EdgeId(id),
            NodeId(id),
            NodeId(next),
            Relation::traversable(1.0),
        ));
    }
    store.apply(&batch).expect("setup");

    let done = Arc::new(AtomicBool::new(false));
    let writer = {
        let (store, done) = (store.clone(), done.clone());
        std::thread::spawn(move || {
            // Each batch moves half the ring to other edge ids (delete + insert), so a reader
            // that saw part of it would count more or fewer than TARGETS edges.
            for round in 0..30u64 {
                let mut batch = WriteBatch::new("writer");
                let (from, to) = if round % 2 == 0 { (0, 1000) } else { (1000, 0) };
                for id in 1..=TARGETS / 2 {
                    let next = id % TARGETS + 1;
                    batch.delete_edge(EdgeId(from + id));
                    batch.upsert_edge(Edge::new(
                        EdgeId(to + id),
                        NodeId(id),
                        NodeId(next),
                        Relation::traversable(1.0),
                    ));
                }
                store.apply(&batch).expect("write");
            }
            done.store(true, Ordering::SeqCst);
        })
    };
    let mut reads = 0;
    while !done.load(Ordering::SeqCst) || reads < 10 {
        let projection = store
            .project(Scope::Global, TaskMode::PathFinding)
            .expect("project");
        assert_eq!(
            projection.edges.len() as u64,
            TARGETS,
            "projection saw part of a batch"
        );
        let graph = store
            .local_graph(Scope::Global, TaskMode::PathFinding)
            .expect("graph");
        assert_eq!(
            graph.arc_count() as u64,
            2 * TARGETS,
            "snapshot saw part of a batch"
        );
        reads += 1;
    }
    writer.join().expect("writer");
    assert!(store.check_consistency().expect("check").is_consistent());
}
