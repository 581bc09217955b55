//! The hidden obstructions of a mission: boxes across the pose crossings of the city, and the
//! pose edges they are placed on.

use std::collections::BTreeSet;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_model::read::SceneRead;
use spade_model::{EdgeId, NodeId, Relation, TraversalStatus};
use spade_planner::PoseIndex;

use super::{SimError, target_ids};
use crate::{LEVEL_HEIGHT_M, POSE_HEIGHT_M};

/// Where a hidden obstruction was placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Placement {
    /// Across a street: a pose crossing between two targets.
    Street,
    /// Around a target: a ring edge of its Level-0.
    Ring,
}

/// A hidden obstruction: a box the robot perceives only within sensor range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HiddenObstruction {
    /// Minimum corner, metres, map frame.
    pub min_m: [f64; 3],
    /// Maximum corner, metres, map frame.
    pub max_m: [f64; 3],
    /// The pose edge it was placed across.
    pub edge_id: EdgeId,
    /// Where.
    pub placement: Placement,
}

impl HiddenObstruction {
    /// Distance from `point_m` to the box, metres (0 inside).
    pub fn distance_m(&self, point_m: [f64; 3]) -> f64 {
        let mut sum = 0.0;
        for ((low, high), value) in self.min_m.iter().zip(&self.max_m).zip(point_m) {
            let gap = (low - value).max(0.0).max(value - high);
            sum += gap * gap;
        }
        f64::sqrt(sum)
    }
}

/// The traversable pose edges of a scene: `(edge, from, to)`, by id, and the Blocked ones.
pub(super) type PoseEdges = (Vec<(EdgeId, NodeId, NodeId)>, BTreeSet<EdgeId>);

pub(super) fn pose_edges<S: SceneRead>(
    scene: &S,
    index: &PoseIndex,
) -> Result<PoseEdges, SimError> {
    let mut edges = Vec::new();
    let mut blocked = BTreeSet::new();
    scene
        .for_each_edge(&mut |edge| {
            if let Relation::Traversable { status, .. } = edge.relation {
                if status == TraversalStatus::Blocked {
                    blocked.insert(edge.id);
                }
                if index.pose(edge.src).is_some() && index.pose(edge.dst).is_some() {
                    edges.push((edge.id, edge.src, edge.dst));
                }
            }
        })
        .map_err(SimError::scene("reading the edges"))?;
    edges.sort_unstable_by_key(|(edge_id, _, _)| *edge_id);
    Ok((edges, blocked))
}

/// Places `count` hidden boxes, seeded, across Level-0 pose edges: half (rounded up) across
/// streets (crossings between two targets), the rest across ring edges around targets. Each is
/// thin along its edge and 2 m to 16 m across it, so some can be gone around and some block
/// the edge; none comes within 1.5 m of a pose, so no pose is ever inside one. Fewer are placed
/// when the city has too few such edges.
///
/// # Errors
/// [`SimError::Scene`] when the edges cannot be read.
pub fn place_obstructions<S: SceneRead>(
    scene: &S,
    index: &PoseIndex,
    count: usize,
    seed: u64,
) -> Result<Vec<HiddenObstruction>, SimError> {
    let (mut streets, mut rings) = ground_crossings(scene, index)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(2);
    streets.shuffle(&mut rng);
    rings.shuffle(&mut rng);
    let poses: Vec<[f64; 3]> = index_positions(index);
    let wanted_streets = count.div_ceil(2);
    let mut placed = Vec::with_capacity(count);
    let mut streets_placed = 0;
    for ((edge_id, a, b), placement) in interleave(&streets, &rings, wanted_streets) {
        if placed.len() >= count {
            break;
        }
        if placement == Placement::Street && streets_placed >= wanted_streets {
            continue;
        }
        let Some((min_m, max_m)) = box_across(a, b, &mut rng) else {
            continue;
        };
        let obstruction = HiddenObstruction {
            min_m,
            max_m,
            edge_id,
            placement,
        };
        if poses.iter().any(|pose| obstruction.distance_m(*pose) < 1.5) {
            continue;
        }
        if placement == Placement::Street {
            streets_placed += 1;
        }
        placed.push(obstruction);
    }
    Ok(placed)
}

/// A pose edge an obstruction may be placed across: its id and its two ends, metres.
type Crossing = (EdgeId, [f64; 3], [f64; 3]);

/// The traversable pose edges at ground height, by id: the streets (between two targets) and
/// the rings (around one target).
fn ground_crossings<S: SceneRead>(
    scene: &S,
    index: &PoseIndex,
) -> Result<(Vec<Crossing>, Vec<Crossing>), SimError> {
    let (edges, _) = pose_edges(scene, index)?;
    let ground = |position: [f64; 3]| position[2] < LEVEL_HEIGHT_M;
    let mut streets = Vec::new();
    let mut rings = Vec::new();
    for (edge_id, src, dst) in edges {
        let (Some(a), Some(b)) = (index.pose(src), index.pose(dst)) else {
            continue;
        };
        if !(ground(a.position) && ground(b.position)) {
            continue;
        }
        let entry = (edge_id, a.position, b.position);
        if a.target == b.target {
            rings.push(entry);
        } else {
            streets.push(entry);
        }
    }
    Ok((streets, rings))
}

/// The crossings in the order they are tried: the streets, with the rings interleaved from
/// slot `wanted_streets` on.
fn interleave(
    streets: &[Crossing],
    rings: &[Crossing],
    wanted_streets: usize,
) -> Vec<(Crossing, Placement)> {
    let mut candidates = streets
        .iter()
        .map(|entry| (*entry, Placement::Street))
        .collect::<Vec<_>>();
    for (slot, entry) in rings.iter().enumerate() {
        // Interleave so that too few streets leave room for rings and the other way round.
        let at = (slot + wanted_streets).min(candidates.len());
        candidates.insert(at, (*entry, Placement::Ring));
    }
    candidates
}

/// A seeded box across the stretch from `a` to `b`, its corners: the axis-aligned bounds of a
/// rectangle 1 m along the stretch and 2 m to 4 m or 10 m to 16 m across it, centred 35% to 65%
/// of the way, from the ground to 1.5 m above the poses. `None` (and no draw from `rng`) for a
/// stretch under 4 m.
fn box_across(a: [f64; 3], b: [f64; 3], rng: &mut ChaCha8Rng) -> Option<([f64; 3], [f64; 3])> {
    let along = [b[0] - a[0], b[1] - a[1]];
    let length = (along[0] * along[0] + along[1] * along[1]).sqrt();
    if length < 4.0 {
        return None;
    }
    let unit = [along[0] / length, along[1] / length];
    let normal = [-unit[1], unit[0]];
    let t = rng.random_range(0.35..=0.65);
    let centre = [a[0] + t * along[0], a[1] + t * along[1]];
    let half_width = if rng.random_bool(0.5) {
        rng.random_range(1.0..=2.0)
    } else {
        rng.random_range(5.0..=8.0)
    };
    let half_depth = 0.5;
    let mut min_m = [f64::INFINITY, f64::INFINITY, 0.0];
    let mut max_m = [f64::NEG_INFINITY, f64::NEG_INFINITY, POSE_HEIGHT_M + 1.5];
    for (s_along, s_across) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        for axis in 0..2 {
            let value = centre[axis]
                + s_along * half_depth * unit[axis]
                + s_across * half_width * normal[axis];
            min_m[axis] = min_m[axis].min(value);
            max_m[axis] = max_m[axis].max(value);
        }
    }
    Some((min_m, max_m))
}

/// The positions of every pose of the index, target by target (by id), level by level.
fn index_positions(index: &PoseIndex) -> Vec<[f64; 3]> {
    let mut positions = Vec::new();
    for target_id in target_ids(index) {
        let Some(target) = index.target(target_id) else {
            continue;
        };
        for level_id in &target.levels {
            let Some(level) = index.level(*level_id) else {
                continue;
            };
            for pose_id in &level.poses {
                if let Some(pose) = index.pose(*pose_id) {
                    positions.push(pose.position);
                }
            }
        }
    }
    positions
}
