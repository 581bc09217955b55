//! The kernel against petgraph, and its reuse across graphs.

use proptest::prelude::*;
use spade_model::{Edge, EdgeId, NodeId, Relation, TaskMode, TraversalStatus};

use super::*;

fn graph(edges: &[(u64, u64, f64)]) -> CsrGraph {
    let edges: Vec<Edge> = edges
        .iter()
        .enumerate()
        .map(|(i, &(a, b, w))| {
            Edge::new(
                EdgeId(i as u64 + 1),
                NodeId(a),
                NodeId(b),
                Relation::traversable(w),
            )
        })
        .collect();
    CsrGraph::from_edges(1, TaskMode::PathFinding, &edges)
}

fn goal(node: u32) -> [Goal; 1] {
    [Goal {
        node,
        finish_cost: 0.0,
    }]
}

#[test]
fn finds_the_cheaper_of_two_ways() {
    // 1-2-3 costs 2, 1-3 costs 5
    let g = graph(&[(1, 2, 1.0), (2, 3, 1.0), (1, 3, 5.0)]);
    let mut search = Search::default();
    let mut counters = Counters::default();
    let path = search.shortest(&g, 0, &goal(2), None, &mut counters);
    let path = path.expect("reachable");
    assert_eq!(path.nodes, [0, 1, 2]);
    assert_eq!(path.cost, 2.0);
    assert!(counters.settled >= 3);
}

#[test]
fn finish_costs_pick_the_goal_cheapest_overall() {
    let g = graph(&[(1, 2, 1.0), (1, 3, 2.0)]);
    let mut search = Search::default();
    let goals = [
        Goal {
            node: 1,
            finish_cost: 5.0,
        },
        Goal {
            node: 2,
            finish_cost: 0.5,
        },
    ];
    let path = search
        .shortest(&g, 0, &goals, None, &mut Counters::default())
        .expect("reachable");
    assert_eq!(path.nodes, [0, 2]);
}

#[test]
fn blocked_arcs_are_never_used() {
    let edges = [
        Edge::new(
            EdgeId(1),
            NodeId(1),
            NodeId(2),
            Relation::Traversable {
                cost: 1.0,
                status: TraversalStatus::Blocked,
            },
        ),
        Edge::new(EdgeId(2), NodeId(1), NodeId(3), Relation::traversable(1.0)),
    ];
    let g = CsrGraph::from_edges(1, TaskMode::PathFinding, &edges);
    let mut search = Search::default();
    assert!(
        search
            .shortest(&g, 0, &goal(1), None, &mut Counters::default())
            .is_none()
    );
}

#[test]
fn yen_lists_loopless_paths_cheapest_first() {
    // a square 1-2-4, 1-3-4 and a diagonal 1-4
    let g = graph(&[
        (1, 2, 1.0),
        (2, 4, 1.0),
        (1, 3, 1.5),
        (3, 4, 1.5),
        (1, 4, 4.0),
    ]);
    let mut search = Search::default();
    let paths = search.k_shortest(&g, 0, 3, 5, &Bans::default(), &mut Counters::default());
    let costs: Vec<f64> = paths.iter().map(|path| path.cost).collect();
    assert_eq!(costs, [2.0, 3.0, 4.0]);
}

/// A random multigraph of `nodes` nodes: `(a, b, weight in tenths, blocked)` per edge.
/// Weights are small multiples of 0.1 including 0, so that equal-cost paths (ties) and
/// zero-weight arcs are common.
fn random_graph() -> impl Strategy<Value = (u64, Vec<(u64, u64, u8, bool)>)> {
    (2u64..40).prop_flat_map(|nodes| {
        let edge = (1..=nodes, 1..=nodes, 0u8..6, proptest::bool::weighted(0.1));
        (Just(nodes), proptest::collection::vec(edge, 1..120))
    })
}

fn csr_of(edges: &[(u64, u64, u8, bool)]) -> CsrGraph {
    let edges: Vec<Edge> = edges
        .iter()
        .filter(|(a, b, _, _)| a != b)
        .enumerate()
        .map(|(i, &(a, b, tenths, blocked))| {
            let status = if blocked {
                TraversalStatus::Blocked
            } else {
                TraversalStatus::Traversable
            };
            let cost = f64::from(tenths) * 0.1;
            Edge::new(
                EdgeId(i as u64 + 1),
                NodeId(a),
                NodeId(b),
                Relation::Traversable { cost, status },
            )
        })
        .collect();
    CsrGraph::from_edges(1, TaskMode::PathFinding, &edges)
}

proptest! {
    /// The search against petgraph's dijkstra on the same passable arcs: the same cost to
    /// every node (or none), a path that is a chain of passable arcs summing to that cost,
    /// and the same path when the query is asked again or with passable weights.
    #[test]
    fn search_agrees_with_petgraph_dijkstra((_, edges) in random_graph(), source_pick in 0usize..64) {
        let csr = csr_of(&edges);
        prop_assume!(csr.node_count() > 0);
        let mut oracle: petgraph::graph::DiGraph<(), f64> = petgraph::graph::DiGraph::new();
        let nodes: Vec<_> = (0..csr.node_count()).map(|_| oracle.add_node(())).collect();
        for tail in 0..csr.node_count() {
            for arc in csr.arcs(tail) {
                if arc_usable(&csr, arc) {
                    oracle.add_edge(nodes[tail], nodes[csr.targets[arc] as usize], csr.weights[arc]);
                }
            }
        }
        let source = source_pick % csr.node_count();
        let expected = petgraph::algo::dijkstra(&oracle, nodes[source], None, |edge| *edge.weight());
        let mut search = Search::default();
        for (target, target_node) in nodes.iter().enumerate() {
            let found = search.shortest(&csr, source as u32, &goal(target as u32), None, &mut Counters::default());
            let want = expected.get(target_node).copied();
            match (&found, want) {
                (None, None) => {}
                (Some(path), Some(want)) => {
                    prop_assert!((path.cost - want).abs() <= 1e-9 * want.max(1.0), "to {target}: {} vs {want}", path.cost);
                    prop_assert_eq!(path.nodes.first().copied(), Some(source as u32));
                    prop_assert_eq!(path.nodes.last().copied(), Some(target as u32));
                    prop_assert_eq!(path.arcs.len() + 1, path.nodes.len());
                    let mut sum = 0.0;
                    for (step, &arc) in path.arcs.iter().enumerate() {
                        let arc = arc as usize;
                        prop_assert!(arc_usable(&csr, arc));
                        prop_assert!(csr.arcs(path.nodes[step] as usize).contains(&arc));
                        prop_assert_eq!(csr.targets[arc], path.nodes[step + 1]);
                        sum += csr.weights[arc];
                    }
                    prop_assert!((sum - path.cost).abs() <= 1e-9 * want.max(1.0));
                }
                (found, want) => prop_assert!(false, "to {target}: {found:?} vs {want:?}"),
            }
            let again = search.shortest(&csr, source as u32, &goal(target as u32), None, &mut Counters::default());
            prop_assert_eq!(&again, &found, "the same query gave another answer");
            let passable = search.shortest_passable(&csr, &passable_weights(&csr), source as u32, &goal(target as u32), None, &mut Counters::default());
            prop_assert_eq!(&passable, &found, "the passable-weights search differs");
        }
    }
}

#[test]
fn state_is_reused_across_graphs_of_different_sizes() {
    let big = graph(&[(1, 2, 1.0), (2, 3, 1.0), (3, 4, 1.0)]);
    let small = graph(&[(1, 2, 7.0)]);
    let mut search = Search::default();
    let mut counters = Counters::default();
    assert!(
        search
            .shortest(&big, 0, &goal(3), None, &mut counters)
            .is_some()
    );
    let path = search.shortest(&small, 0, &goal(1), None, &mut counters);
    assert_eq!(path.map(|path| path.cost), Some(7.0));
}
