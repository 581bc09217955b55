//! Hand-built scenes: a street of three targets, and a hub with four streets out.

use spade_geometry::{MapConfig, Robot};
use spade_model::{Edge, EdgeId, InspectionStatus, LayerFields, Node, NodeId, Relation};
use spade_navigation::{Navigation, NavigationConfig};
use spade_planner::{MemoryScene, Planner, PlannerKind};

#[derive(Default)]
pub struct Builder {
    nodes: Vec<Node>,
    edges: Vec<Edge>,
}

impl Builder {
    /// A target `id` with one level `id + 1` ("level-0"), its transition level.
    pub fn target(&mut self, id: u64, name: &str, at: [f64; 2]) -> &mut Builder {
        let fields = LayerFields::Target {
            inspection: InspectionStatus::Pending,
            transition_level: Some(NodeId(id + 1)),
        };
        let position = [at[0], at[1], 0.0];
        self.nodes.push(Node::with_fields(
            NodeId(id),
            None,
            name,
            "building",
            position,
            fields,
        ));
        self.nodes.push(Node::level(
            NodeId(id + 1),
            NodeId(id),
            "level-0",
            0,
            position,
        ));
        self
    }

    pub fn pose(&mut self, id: u64, level: u64, name: &str, at: [f64; 3]) -> &mut Builder {
        self.nodes
            .push(Node::pose(NodeId(id), NodeId(level), name, at, 0.0));
        self
    }

    pub fn edge(&mut self, id: u64, a: u64, b: u64, cost: f64) -> &mut Builder {
        self.edges.push(Edge::new(
            EdgeId(id),
            NodeId(a),
            NodeId(b),
            Relation::traversable(cost),
        ));
        self
    }

    pub fn build(&mut self) -> MemoryScene {
        MemoryScene::new(
            std::mem::take(&mut self.nodes),
            std::mem::take(&mut self.edges),
        )
        .expect("a consistent scene")
    }
}

/// A street along y = 0 of targets 10 (x = 0), 20 (x = 40) and 30 (x = 80). Each has a
/// level-0 with `pose-0` at x - 5 and `pose-1` at x + 5 (ids target + 2, + 3), 1 m up. Target
/// 20 also has a footbridge pose 24 at (40, 0, 5), joined to both its poses: the way over a
/// wall across its direct pose edge.
///
/// Edges: 1 (12-13), 2 (22-23, direct), 3 (22-24), 4 (24-23), 5 (32-33); crossings 6 (13-22)
/// and 7 (23-32); Target-Target 8 (10-20) and 9 (20-30).
pub fn street() -> MemoryScene {
    let mut builder = Builder::default();
    for (id, x) in [(10, 0.0), (20, 40.0), (30, 80.0)] {
        builder
            .target(id, &format!("building-{}", id / 10), [x, 0.0])
            .pose(id + 2, id + 1, "pose-0", [x - 5.0, 0.0, 1.0])
            .pose(id + 3, id + 1, "pose-1", [x + 5.0, 0.0, 1.0]);
    }
    builder
        .pose(24, 21, "bridge", [40.0, 0.0, 5.0])
        .edge(1, 12, 13, 10.0)
        .edge(2, 22, 23, 10.0)
        .edge(3, 22, 24, 7.0)
        .edge(4, 24, 23, 7.0)
        .edge(5, 32, 33, 10.0)
        .edge(6, 13, 22, 30.0)
        .edge(7, 23, 32, 30.0)
        .edge(8, 10, 20, 40.0)
        .edge(9, 20, 30, 40.0)
        .build()
}

/// The street's start: `pose-0` of building-1.
pub const STREET_START: [f64; 4] = [-5.0, 0.0, 1.0, 0.0];

/// A hub target 100 at the origin with streets east to 110, north to 120, west to 130 and south
/// to 140, each of those joined to the goal target 150 at (0, -100), down the south street. The hub's level 101 has a
/// centre pose 102 and one pose 5 m out towards each street (103 east, 104 north, 105 west,
/// 106 south); each street target has its near pose (+2) 35 m from the hub and a far pose (+3).
/// The goal's one pose is 152.
///
/// Global costs make the order of preference east (80), north (85), west (90), south (100).
///
/// Edges: hub 1-4 (centre to e, n, w, s), street targets' inner 5-8, hub crossings 11 (e),
/// 12 (n), 13 (w), 14 (s), crossings into the goal 15-18, Target-Target hub-street 21-24,
/// street-goal 25-28.
pub fn hub() -> MemoryScene {
    let mut builder = Builder::default();
    builder
        .target(100, "hub", [0.0, 0.0])
        .pose(102, 101, "pose-0", [0.0, 0.0, 1.0])
        .target(150, "goal", [0.0, -100.0])
        .pose(152, 151, "pose-0", [0.0, -100.0, 1.0]);
    let streets: [(u64, [f64; 2], f64); 4] = [
        (110, [1.0, 0.0], 40.0),
        (120, [0.0, 1.0], 45.0),
        (130, [-1.0, 0.0], 50.0),
        (140, [0.0, -1.0], 60.0),
    ];
    for (k, (id, [dx, dy], to_goal)) in streets.into_iter().enumerate() {
        let k = k as u64;
        builder
            .target(id, &format!("street-{}", k + 1), [40.0 * dx, 40.0 * dy])
            .pose(
                103 + k,
                101,
                &format!("exit-{}", k + 1),
                [5.0 * dx, 5.0 * dy, 1.0],
            )
            .pose(id + 2, id + 1, "pose-0", [35.0 * dx, 35.0 * dy, 1.0])
            .pose(id + 3, id + 1, "pose-1", [45.0 * dx, 45.0 * dy, 1.0])
            .edge(1 + k, 102, 103 + k, 5.0)
            .edge(5 + k, id + 2, id + 3, 10.0)
            .edge(11 + k, 103 + k, id + 2, 30.0)
            .edge(15 + k, id + 3, 152, 100.0)
            .edge(21 + k, 100, id, 40.0)
            .edge(25 + k, id, 150, to_goal);
    }
    builder.build()
}

/// The hub's start: its centre pose.
pub const HUB_START: [f64; 4] = [0.0, 0.0, 1.0, 0.0];

/// A capsule robot and a map 80 m x 80 m x 12 m at 0.25 m around it.
pub fn config() -> NavigationConfig {
    let robot = Robot::capsule(0.3, 1.2).expect("a valid robot");
    let mut config = NavigationConfig::for_robot(robot);
    config.map = MapConfig {
        resolution_m: 0.25,
        half_extents_m: [40.0, 40.0, 6.0],
        ..MapConfig::default()
    };
    config
}

pub fn start(scene: &mut MemoryScene, goal: &str, at: [f64; 4]) -> Navigation {
    start_with(PlannerKind::Spade, scene, goal, at)
}

/// [`start`] with a planner of `kind`.
pub fn start_with(
    kind: PlannerKind,
    scene: &mut MemoryScene,
    goal: &str,
    at: [f64; 4],
) -> Navigation {
    let planner = Planner::new(&*scene, kind).expect("a planner");
    let navigation = Navigation::start(scene, planner, config(), goal, at).expect("started");
    assert_follows_no_blocked_edge(scene, &navigation);
    navigation
}

/// The invariant of every scenario: the route handed to the robot never uses a Blocked edge.
pub fn assert_follows_no_blocked_edge(scene: &MemoryScene, navigation: &Navigation) {
    for pose in &navigation.segment().poses {
        if let Some(edge_id) = pose.via_edge {
            assert_ne!(
                scene.status_of(edge_id),
                Some(spade_model::TraversalStatus::Blocked),
                "the segment follows Blocked edge {edge_id} (revision {})",
                scene.revision()
            );
        }
    }
}
