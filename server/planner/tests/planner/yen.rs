//! Yen's alternatives against a brute-force enumeration of the simple target paths.

use std::collections::HashMap;

use petgraph::graph::{NodeIndex, UnGraph};
use proptest::prelude::*;
use proptest::test_runner::Config;
use spade_model::{Layer, NodeId, Relation};
use spade_planner::{PlanOptions, Planner, PlannerKind};

use crate::support::{city, same_cost};

proptest! {
    #![proptest_config(Config { cases: 24, ..Config::default() })]

    #[test]
    fn alternatives_are_the_cheapest_loopless_target_routes(
        targets in 2usize..10,
        seed in any::<u64>(),
        from_pick in any::<usize>(),
        to_pick in any::<usize>(),
        k in 1usize..6,
    ) {
        let (city, scene) = city(targets, seed, 1);
        let target_nodes: Vec<_> = city.nodes.iter().filter(|n| n.layer() == Layer::Target).collect();
        let from = target_nodes[from_pick % target_nodes.len()];
        let to = target_nodes[to_pick % target_nodes.len()];
        prop_assume!(from.id != to.id);

        // Brute force: every simple path, each hop at its cheapest parallel edge.
        let mut graph: UnGraph<NodeId, ()> = UnGraph::new_undirected();
        let at: HashMap<NodeId, NodeIndex> =
            target_nodes.iter().map(|n| (n.id, graph.add_node(n.id))).collect();
        let mut cost: HashMap<(NodeId, NodeId), f64> = HashMap::new();
        for edge in &city.edges {
            let (Some(&a), Some(&b)) = (at.get(&edge.src), at.get(&edge.dst)) else { continue };
            let Relation::Traversable { cost: c, .. } = edge.relation else { continue };
            graph.update_edge(a, b, ());
            for key in [(edge.src, edge.dst), (edge.dst, edge.src)] {
                let entry = cost.entry(key).or_insert(f64::INFINITY);
                *entry = entry.min(c);
            }
        }
        let mut all: Vec<f64> = petgraph::algo::all_simple_paths::<Vec<_>, _, std::hash::RandomState>(
            &graph, at[&from.id], at[&to.id], 0, None,
        )
        .map(|path| path.windows(2).map(|w| cost[&(graph[w[0]], graph[w[1]])]).sum())
        .collect();
        all.sort_by(f64::total_cmp);

        let mut planner = Planner::new(&scene, PlannerKind::Paper).expect("planner");
        let start_pose = city.nodes.iter()
            .find(|n| n.layer() == Layer::Pose && city.nodes[(n.parent.expect("level").0 - 1) as usize].parent == Some(from.id))
            .expect("a pose of the start target");
        let [x, y, z] = start_pose.position;
        let options = PlanOptions { alternatives: k, ..PlanOptions::default() };
        let route = planner.plan(&scene, [x, y, z, 0.0], &format!("GoTo #{}", to.id), &options)
            .expect("plans");
        let mut found = vec![route.global_cost_m];
        found.extend(route.alternatives.iter().map(|alt| alt.cost_m));
        let wanted: Vec<f64> = all.iter().copied().take(k + 1).collect();
        prop_assert_eq!(found.len(), wanted.len());
        for (f, w) in found.iter().zip(&wanted) {
            prop_assert!(same_cost(*f, *w), "yen {found:?} brute force {wanted:?}");
        }
        for alt in &route.alternatives {
            let mut seen = alt.targets.clone();
            seen.sort_unstable();
            seen.dedup();
            prop_assert_eq!(seen.len(), alt.targets.len(), "a loop in {:?}", alt.targets);
            prop_assert_eq!(alt.targets.first(), Some(&from.id));
            prop_assert_eq!(alt.targets.last(), Some(&to.id));
            prop_assert!(alt.targets != route.targets);
        }
        // Spade reports the same alternatives: the target graph's next-best routes.
        let mut spade = Planner::new(&scene, PlannerKind::Spade).expect("planner");
        let exact = spade.plan(&scene, [x, y, z, 0.0], &format!("GoTo #{}", to.id), &options)
            .expect("plans");
        prop_assert_eq!(exact.alternatives.len(), route.alternatives.len());
        for (a, b) in exact.alternatives.iter().zip(&route.alternatives) {
            prop_assert_eq!(&a.targets, &b.targets);
            prop_assert!(same_cost(a.cost_m, b.cost_m));
        }
    }
}
