//! Helpers: generated and hand-built scenes, a route checker, and the petgraph oracle.

use std::collections::{BTreeSet, HashMap};

use petgraph::graph::{NodeIndex, UnGraph};
use spade_model::read::SceneRead;
use spade_model::{
    Edge, EdgeId, InspectionStatus, Layer, LayerFields, Node, NodeId, Relation, Scope,
    TraversalStatus,
};
use spade_planner::{MemoryScene, PoseIndex, Route, Terminal};
use spade_sim::{City, CityConfig, IrregularConfig};

/// A generated city and the in-memory scene over it.
pub fn city(targets: usize, seed: u64, extra_edges: u32) -> (City, MemoryScene) {
    let city = City::generate(&CityConfig {
        targets,
        seed,
        extra_edges,
    });
    let scene = MemoryScene::new(city.nodes.clone(), city.edges.clone()).expect("valid city");
    (city, scene)
}

/// A generated irregular city (`spade_sim::irregular`) and the in-memory scene over it.
pub fn irregular_city(targets: usize, seed: u64, extra_edges: u32) -> (City, MemoryScene) {
    let city = City::irregular(&IrregularConfig {
        targets,
        seed,
        extra_edges,
    });
    let scene = MemoryScene::new(city.nodes.clone(), city.edges.clone()).expect("valid city");
    (city, scene)
}

/// Checks what a user would: the route starts at the localised pose, ends at one of `ends`
/// (the goal's poses, worked out by the test, not read back from the route), every step is a
/// Traversable, non-Blocked edge joining the two poses, and the cost is what those edges add
/// up to.
pub fn check_route(route: &Route, scene: &MemoryScene, ends: &[NodeId]) -> Result<(), String> {
    let poses = route.poses();
    let first = poses.first().ok_or("a route without poses")?;
    if first.pose != route.start.pose {
        return Err(format!("starts at {} not {}", first.pose, route.start.pose));
    }
    let last = poses.last().ok_or("a route without poses")?;
    if !ends.contains(&last.pose) {
        return Err(format!("ends at {} not at one of {ends:?}", last.pose));
    }
    if route.terminal.pose != Some(last.pose) {
        return Err(format!(
            "ends at {} but reports {:?}",
            last.pose, route.terminal.pose
        ));
    }
    let mut sum = 0.0;
    for pair in poses.windows(2) {
        let [a, b] = pair else { unreachable!() };
        let edge_id = b
            .via_edge
            .ok_or_else(|| format!("no edge into {}", b.pose))?;
        let edge = scene
            .edge(edge_id)
            .ok_or_else(|| format!("edge {edge_id} is not in the scene"))?;
        if edge.other_end(a.pose) != Some(b.pose) {
            return Err(format!(
                "edge {edge_id} does not join {} and {}",
                a.pose, b.pose
            ));
        }
        let Relation::Traversable { cost, status } = &edge.relation else {
            return Err(format!("edge {edge_id} is not traversable"));
        };
        if *status == TraversalStatus::Blocked {
            return Err(format!("edge {edge_id} is Blocked"));
        }
        if *cost != b.edge_cost_m {
            return Err(format!(
                "edge {edge_id} costs {cost}, route says {}",
                b.edge_cost_m
            ));
        }
        sum += cost;
    }
    if (sum - route.cost_m).abs() > 1e-9 * sum.max(1.0) {
        return Err(format!(
            "edges add up to {sum}, route says {}",
            route.cost_m
        ));
    }
    let segment_sum: f64 = route.segments.iter().map(|segment| segment.cost_m()).sum();
    if (segment_sum - route.cost_m).abs() > 1e-9 * sum.max(1.0) {
        return Err(format!(
            "segments add up to {segment_sum}, route says {}",
            route.cost_m
        ));
    }
    Ok(())
}

/// The poses a terminal accepts: its pose, or for `GoTo <target>` any pose of its level.
pub fn goal_poses(index: &PoseIndex, terminal: &Terminal) -> Vec<NodeId> {
    match terminal.pose {
        Some(pose) => vec![pose],
        None => index
            .level(terminal.level)
            .map(|level| level.poses.clone())
            .unwrap_or_default(),
    }
}

/// The oracle: petgraph's dijkstra over the traversable, non-Blocked pose edges.
pub fn oracle_cost(scene: &MemoryScene, start: NodeId, goals: &[NodeId]) -> Option<f64> {
    let mut graph: UnGraph<NodeId, f64> = UnGraph::new_undirected();
    let mut at: HashMap<NodeId, NodeIndex> = HashMap::new();
    scene
        .for_each_node(&mut |node| {
            if node.layer() == Layer::Pose {
                at.insert(node.id, graph.add_node(node.id));
            }
        })
        .expect("infallible");
    scene
        .for_each_edge(&mut |edge| {
            let (Some(&a), Some(&b)) = (at.get(&edge.src), at.get(&edge.dst)) else {
                return;
            };
            if let Relation::Traversable { cost, status } = edge.relation
                && status != TraversalStatus::Blocked
            {
                graph.add_edge(a, b, cost);
            }
        })
        .expect("infallible");
    let source = *at.get(&start)?;
    let distances = petgraph::algo::dijkstra(&graph, source, None, |edge| *edge.weight());
    goals
        .iter()
        .filter_map(|goal| distances.get(at.get(goal)?).copied())
        .min_by(f64::total_cmp)
}

/// The scopes a spade route may load: the target graph, and the local graphs of its targets,
/// their levels and the crossings between them.
pub fn allowed_scopes(scene: &MemoryScene, targets: &[NodeId]) -> BTreeSet<Scope> {
    let mut allowed = BTreeSet::from([Scope::Global]);
    for (i, target) in targets.iter().enumerate() {
        allowed.insert(Scope::Within(*target));
        if let Some(next) = targets.get(i + 1) {
            allowed.insert(Scope::between(*target, *next));
        }
        let levels = scene.children(Scope::Within(*target)).expect("infallible");
        for level in &levels {
            allowed.insert(Scope::Within(*level));
            for other in &levels {
                if other != level {
                    allowed.insert(Scope::between(*level, *other));
                }
            }
        }
    }
    allowed
}

/// Close enough for sums of the same edges added in another order.
pub fn same_cost(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// Builds small scenes by hand: positions are given, ids are assigned in call order.
#[derive(Default)]
pub struct SceneBuilder {
    pub nodes: Vec<Node>,
    pub edges: Vec<Edge>,
}

impl SceneBuilder {
    fn next_node(&self) -> NodeId {
        NodeId(self.nodes.len() as u64 + 1)
    }

    pub fn target(&mut self, name: &str, class: &str, at: [f64; 3]) -> NodeId {
        let id = self.next_node();
        let fields = LayerFields::Target {
            inspection: InspectionStatus::Pending,
            transition_level: None,
        };
        self.nodes
            .push(Node::with_fields(id, None, name, class, at, fields));
        id
    }

    /// A level; the first level of a target becomes its designated transition level.
    pub fn level(&mut self, target: NodeId, name: &str, index: i32) -> NodeId {
        let id = self.next_node();
        let target_node = self
            .nodes
            .iter_mut()
            .find(|node| node.id == target)
            .expect("target exists");
        if let LayerFields::Target {
            transition_level: transition_level @ None,
            ..
        } = &mut target_node.fields
        {
            *transition_level = Some(id);
        }
        let at = target_node.position;
        self.nodes.push(Node::level(id, target, name, index, at));
        id
    }

    pub fn pose(&mut self, level: NodeId, name: &str, at: [f64; 3]) -> NodeId {
        let id = self.next_node();
        self.nodes.push(Node::pose(id, level, name, at, 0.0));
        id
    }

    pub fn feature(&mut self, pose: NodeId, name: &str, class: &str, at: [f64; 3]) -> NodeId {
        let id = self.next_node();
        self.nodes.push(Node::feature(id, pose, name, class, at));
        self.relation(
            pose,
            id,
            Relation::Observational {
                confidence: 0.9,
                distance: 2.0,
            },
        );
        id
    }

    pub fn relation(&mut self, a: NodeId, b: NodeId, relation: Relation) -> EdgeId {
        let id = EdgeId(self.edges.len() as u64 + 1);
        self.edges.push(Edge::new(id, a, b, relation));
        id
    }

    /// A traversable edge costing the straight-line distance plus `extra_m`.
    pub fn walk(&mut self, a: NodeId, b: NodeId, extra_m: f64) -> EdgeId {
        let at = |id: NodeId| {
            self.nodes
                .iter()
                .find(|node| node.id == id)
                .expect("node exists")
                .position
        };
        let (pa, pb) = (at(a), at(b));
        let distance =
            ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
        self.relation(a, b, Relation::traversable(distance + extra_m))
    }

    pub fn cost(&mut self, a: NodeId, b: NodeId, cost: f64) -> EdgeId {
        self.relation(a, b, Relation::traversable(cost))
    }

    pub fn node_mut(&mut self, id: NodeId) -> &mut Node {
        self.nodes
            .iter_mut()
            .find(|node| node.id == id)
            .expect("node exists")
    }

    pub fn build(&self) -> MemoryScene {
        MemoryScene::new(self.nodes.clone(), self.edges.clone()).expect("valid scene")
    }
}

/// Ring levels of four poses `pose-0..pose-3` at the given offsets from `centre`, z per level.
pub fn ring(
    builder: &mut SceneBuilder,
    level: NodeId,
    centre: [f64; 3],
    z: f64,
    offsets: [[f64; 2]; 4],
) -> [NodeId; 4] {
    let poses = [0, 1, 2, 3].map(|i| {
        let [dx, dy] = offsets[i];
        builder.pose(
            level,
            &format!("pose-{i}"),
            [centre[0] + dx, centre[1] + dy, z],
        )
    });
    for i in 0..4 {
        builder.walk(poses[i], poses[(i + 1) % 4], 0.0);
    }
    poses
}
