//! The true map of a mission: the city with every hidden obstruction known. A flat search on
//! it decides whether a goal can be reached at all, the oracle the mission invariants check a
//! strategy's Reached and Unreachable against.
//!
//! A pose edge is truly blocked when the robot's shape, swept along the edge's straight
//! stretch, meets an occupied voxel of the obstructions: the check the strategies run on what
//! they perceived ([`OccupancyMap::check_route`] with the mission's map and robot), here on
//! every obstruction at once. A goal is truly reachable when the pose graph of the edges that
//! were passable before the mission and are not truly blocked joins the start pose to a pose
//! of the goal's transition level. (A strategy may still reach a goal the oracle calls
//! unreachable, by a geometric detour around an edge that is truly blocked; the invariant runs
//! the other way: every truly reachable goal must be reached.)

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use spade_geometry::OccupancyMap;
use spade_model::read::SceneRead;
use spade_model::{EdgeId, NodeId, Relation, TraversalStatus};
use spade_planner::PoseIndex;

use crate::mission::{HiddenObstruction, MissionConfig, SimError};

/// How close to a stretch (metres) an obstruction must come to be checked against it: beyond
/// the robot's reach plus a few voxels, it cannot meet the robot's swept shape.
const NEAR_M: f64 = 2.0;

/// The true map: the passable pose graph with every hidden obstruction's edges removed.
#[derive(Clone, Debug)]
pub struct TrueMap {
    adjacency: BTreeMap<NodeId, Vec<NodeId>>,
    blocked: BTreeSet<EdgeId>,
}

impl TrueMap {
    /// Builds the true map of `scene` (as it was before the mission: its Blocked edges stay
    /// out) with `obstructions`, checked with `config`'s robot and map.
    ///
    /// # Errors
    /// [`SimError::Scene`] when the edges cannot be read; [`SimError::Geometry`] for a map the
    /// geometry refuses.
    pub fn build<S: SceneRead>(
        scene: &S,
        index: &PoseIndex,
        obstructions: &[HiddenObstruction],
        config: &MissionConfig,
    ) -> Result<TrueMap, SimError> {
        let mut edges = Vec::new();
        scene
            .for_each_edge(&mut |edge| {
                let Relation::Traversable { status, .. } = edge.relation else {
                    return;
                };
                if status == TraversalStatus::Blocked {
                    return;
                }
                if let (Some(a), Some(b)) = (index.pose(edge.src), index.pose(edge.dst)) {
                    edges.push((edge.id, edge.src, edge.dst, a.position, b.position));
                }
            })
            .map_err(|error| SimError::Scene {
                what: "reading the edges".to_owned(),
                source: Box::new(error),
            })?;
        edges.sort_unstable_by_key(|(edge_id, ..)| *edge_id);
        let mut adjacency: BTreeMap<NodeId, Vec<NodeId>> = BTreeMap::new();
        let mut blocked = BTreeSet::new();
        for (edge_id, src, dst, from_m, to_m) in edges {
            let near: Vec<&HiddenObstruction> = obstructions
                .iter()
                .filter(|obstruction| stretch_distance_m(obstruction, from_m, to_m) <= NEAR_M)
                .collect();
            let mut free = true;
            if !near.is_empty() {
                let middle = [
                    (from_m[0] + to_m[0]) / 2.0,
                    (from_m[1] + to_m[1]) / 2.0,
                    (from_m[2] + to_m[2]) / 2.0,
                ];
                let mut map = OccupancyMap::new(config.map, middle)?;
                for obstruction in near {
                    map.insert_box(obstruction.min_m, obstruction.max_m)?;
                }
                free = map.check_route(&config.robot, &[from_m, to_m])?.is_free();
            }
            if free {
                adjacency.entry(src).or_default().push(dst);
                adjacency.entry(dst).or_default().push(src);
            } else {
                blocked.insert(edge_id);
            }
        }
        Ok(TrueMap { adjacency, blocked })
    }

    /// The pose edges the obstructions truly block, by id.
    pub fn blocked_edges(&self) -> &BTreeSet<EdgeId> {
        &self.blocked
    }

    /// Whether a flat search (breadth first) over the true map joins `from` to one of `goals`.
    pub fn reachable(&self, from: NodeId, goals: &[NodeId]) -> bool {
        let mut seen = BTreeSet::from([from]);
        let mut queue = VecDeque::from([from]);
        while let Some(pose) = queue.pop_front() {
            if goals.contains(&pose) {
                return true;
            }
            for next in self.adjacency.get(&pose).into_iter().flatten() {
                if seen.insert(*next) {
                    queue.push_back(*next);
                }
            }
        }
        false
    }
}

/// The smallest distance from the stretch `from_m -> to_m` to the box, metres, sampled every
/// 0.25 m (close enough for [`NEAR_M`]'s purpose).
fn stretch_distance_m(obstruction: &HiddenObstruction, from_m: [f64; 3], to_m: [f64; 3]) -> f64 {
    let length_m = crate::robot::distance_m(from_m, to_m);
    let samples = (length_m / 0.25).ceil().max(1.0) as u64;
    (0..=samples)
        .map(|sample| {
            let t = sample as f64 / samples as f64;
            obstruction.distance_m([
                from_m[0] + t * (to_m[0] - from_m[0]),
                from_m[1] + t * (to_m[1] - from_m[1]),
                from_m[2] + t * (to_m[2] - from_m[2]),
            ])
        })
        .fold(f64::INFINITY, f64::min)
}
