//! The services over a generated city in a temporary store, and what a refusal is checked for.

use prost::Message;
use spade_model::{Edge, Layer, LayerFields, Node, NodeId, RelationKind, Scope};
use spade_proto::{rpc, v1};
use spade_server::{Limits, Services};
use spade_sim::{City, CityConfig};
use spade_storage::{RawStore, WriteBatch};
use tonic::{Code, Response, Status};

/// The five services over a city of four targets, and the city.
pub struct Fixture {
    pub services: Services,
    pub city: City,
    /// The store's trees, shared with the services' store: a test damages records through it.
    raw: RawStore,
    _db: tempfile::TempDir,
}

impl Fixture {
    /// The services with the default limits.
    pub fn new() -> Fixture {
        Fixture::with_limits(Limits::default())
    }

    /// The services with `limits`.
    pub fn with_limits(limits: Limits) -> Fixture {
        Fixture::of_city(4, limits)
    }

    /// The services with `limits` over a city of `targets` targets.
    pub fn of_city(targets: usize, limits: Limits) -> Fixture {
        let db = tempfile::tempdir().expect("a temporary folder");
        let store = spade_migrations::open(db.path()).expect("a new store");
        let city = City::generate(&CityConfig {
            targets,
            seed: 3,
            extra_edges: 1,
        });
        let mut batch = WriteBatch::new("handlers");
        for node in &city.nodes {
            batch.upsert_node(node.clone());
        }
        for edge in &city.edges {
            batch.upsert_edge(edge.clone());
        }
        store.apply(&batch).expect("the city is stored");
        let raw = store.raw().clone();
        let services = Services::open(store, limits).expect("the services");
        Fixture {
            services,
            city,
            raw,
            _db: db,
        }
    }

    /// Overwrites the record under `key` in `tree` with bytes that do not decode.
    pub fn damage(&self, tree: &str, key: &[u8]) {
        self.raw
            .tree(tree)
            .and_then(|tree| tree.insert(key, &[0xa5, 0x5a, 0xa5]))
            .expect("the record is overwritten");
    }

    /// The city's targets, by id.
    pub fn targets(&self) -> Vec<&Node> {
        self.nodes_in(Layer::Target)
    }

    /// The city's nodes of `layer`, by id.
    pub fn nodes_in(&self, layer: Layer) -> Vec<&Node> {
        self.city
            .nodes
            .iter()
            .filter(|node| node.layer() == layer)
            .collect()
    }

    /// The node of `node_id` (the city's node `i` is at index `i - 1`).
    pub fn node(&self, node_id: NodeId) -> &Node {
        let at = usize::try_from(node_id.0 - 1).expect("an index");
        self.city.nodes.get(at).expect("a node of the city")
    }

    /// The first edge of `kind`.
    pub fn edge_of(&self, kind: RelationKind) -> &Edge {
        self.city
            .edges
            .iter()
            .find(|edge| edge.relation.kind() == kind)
            .expect("an edge of every relation")
    }

    /// The children of `scope`, by id.
    pub fn children(&self, parent: NodeId) -> Vec<NodeId> {
        self.city
            .nodes
            .iter()
            .filter(|node| node.parent == Some(parent))
            .map(|node| node.id)
            .collect()
    }

    /// The position of pose-0 of the transition level of `target`: where a robot starts.
    pub fn start_at(&self, target: &Node) -> v1::RobotPose {
        start_of(&self.city, target)
    }

    /// A node id that names nothing.
    pub fn free_id(&self) -> u64 {
        (self.city.nodes.len() + self.city.edges.len()) as u64 + 100
    }
}

/// The position of pose-0 of the transition level of `target` in `city`: where a robot starts.
pub fn start_of(city: &City, target: &Node) -> v1::RobotPose {
    let LayerFields::Target {
        transition_level: Some(level),
        ..
    } = target.fields
    else {
        panic!("{} has no transition level", target.name);
    };
    let pose = city
        .nodes
        .iter()
        .find(|node| node.parent == Some(level) && node.name == "pose-0")
        .expect("pose-0 of the transition level");
    pose_at(pose.position)
}

/// A robot pose at `position`, yaw 0.
pub fn pose_at([x, y, z]: [f64; 3]) -> v1::RobotPose {
    v1::RobotPose {
        position: Some(v1::Vec3 { x, y, z }),
        yaw_rad: 0.0,
    }
}

/// A wire scope.
pub fn scope(scope: Scope) -> Option<v1::Scope> {
    Some(spade_proto::convert::scope_to_wire(scope))
}

/// The answer of a call that must succeed.
pub fn answer<T>(result: Result<Response<T>, Status>, what: &str) -> T {
    match result {
        Ok(response) => response.into_inner(),
        Err(status) => panic!("{what}: {:?}: {}", status.code(), status.message()),
    }
}

/// The status of a call that must be refused with `code`, whose message names `names`.
pub fn refused<T: std::fmt::Debug>(
    result: Result<Response<T>, Status>,
    code: Code,
    names: &str,
) -> Status {
    let status = match result {
        Ok(response) => panic!("not refused: {:?}", response.get_ref()),
        Err(status) => status,
    };
    assert_eq!(status.code(), code, "{}", status.message());
    assert!(
        status.message().contains(names),
        "{:?} does not name {names:?}",
        status.message()
    );
    status
}

/// The typed failure in a status's details.
pub fn failure(status: &Status) -> v1::PlanFailure {
    let details = rpc::Status::decode(status.details()).expect("a google.rpc.Status");
    let any = details.details.first().expect("one detail");
    v1::PlanFailure::decode(any.value.as_slice()).expect("a PlanFailure")
}
