//! Irregular cities: maps shaped like real ones rather than like a grid.
//!
//! The street network is a random geometric graph of street poses: each joined to its nearest
//! neighbours within a radius, some of those links dropped (dead ends), one-street cul-de-sacs
//! hanging off it, and a few long links that leave the ground (bridges above, underground
//! passages below: z changes). The targets are random points; every street pose belongs to the
//! Level-0 of the target nearest it, so a target's Level-0 comes in pieces wherever a street
//! passes through it, as a real city's building frontage does. Targets have 1-4 levels (rings of
//! poses joined to Level-0 by one staircase); some upper levels have no poses, and a few targets
//! get no street pose at all. Target-Target edges summarise the crossings (cost: the centres'
//! distance), except for a share left out, as a map being imported would have them.
//!
//! Node ids follow generation order as in [`City::generate`]: targets first (each with its
//! levels, their ring poses and features), then the street poses. The same config gives the
//! same city, bit for bit.
//!
//! ```
//! use spade_model::Layer;
//! use spade_sim::{City, IrregularConfig};
//!
//! let config = IrregularConfig { targets: 30, seed: 7, extra_edges: 1 };
//! let city = City::irregular(&config);
//! assert_eq!(city.counts().nodes_in(Layer::Target), 30);
//! assert_eq!(City::irregular(&config), city);
//! ```

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::f64::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_model::{InspectionStatus, LayerFields, Node, NodeId, Relation};

use super::{
    BLOCK_SPACING_M, Builder, City, CityConfig, ExtraDomain, LEVEL_HEIGHT_M, POSE_HEIGHT_M,
};

/// What an irregular city looks like.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct IrregularConfig {
    /// Number of inspection targets.
    pub targets: usize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Extra non-traversable edges per traversable edge (`K`), in the same local graph.
    pub extra_edges: u32,
}

/// Street poses per target, on average.
const STREET_POSES_PER_TARGET: usize = 10;
/// Neighbours each street pose links to, at most.
const STREET_NEIGHBOURS: usize = 3;
/// The longest street link, as a share of the block spacing.
const STREET_RADIUS_SHARE: f64 = 0.55;
/// The share of street links dropped (dead ends and gaps).
const DROPPED_LINKS: f64 = 0.12;
/// Cul-de-sacs per target, on average.
const CUL_DE_SACS_PER_TARGET: f64 = 0.3;
/// Bridges and underground passages per target, on average.
const PASSAGES_PER_TARGET: f64 = 0.08;
/// The share of targets with no street pose (their poses go to the next nearest target).
const TARGETS_WITHOUT_STREET: f64 = 0.05;
/// The share of upper levels with no pose.
const EMPTY_LEVELS: f64 = 0.1;
/// The share of Target-Target edges left out.
const MISSING_TARGET_EDGES: f64 = 0.1;
/// Costs are the length times a factor in `1..=1 + this` (streets are not all as fast).
const COST_SPREAD: f64 = 0.3;
/// What a level change costs on top of its length.
const STAIRS_PENALTY_M: f64 = 0.5;

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let [dx, dy, dz] = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Points bucketed on a square grid, for neighbour queries.
struct Buckets {
    cell_m: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl Buckets {
    fn new(points: &[[f64; 3]], cell_m: f64) -> Buckets {
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (index, point) in points.iter().enumerate() {
            cells
                .entry(Buckets::key(point, cell_m))
                .or_default()
                .push(index);
        }
        Buckets { cell_m, cells }
    }

    fn key(point: &[f64; 3], cell_m: f64) -> (i64, i64) {
        (
            (point[0] / cell_m).floor() as i64,
            (point[1] / cell_m).floor() as i64,
        )
    }

    /// Indexes of the points within `rings` cells of `point`'s cell.
    fn around(&self, point: &[f64; 3], rings: i64) -> impl Iterator<Item = usize> + '_ {
        let (x, y) = Buckets::key(point, self.cell_m);
        (-rings..=rings).flat_map(move |dx| {
            (-rings..=rings).flat_map(move |dy| {
                self.cells
                    .get(&(x + dx, y + dy))
                    .map(Vec::as_slice)
                    .unwrap_or(&[])
                    .iter()
                    .copied()
            })
        })
    }
}

/// One target's place in the city, before its nodes are written.
struct Site {
    centre: [f64; 3],
    /// Whether its street poses go to another target.
    without_street: bool,
}

impl City {
    /// Generates the irregular city `config` describes (see the module docs). Deterministic.
    pub fn irregular(config: &IrregularConfig) -> City {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let side_m = (config.targets.max(1) as f64).sqrt() * BLOCK_SPACING_M;
        let sites: Vec<Site> = (0..config.targets)
            .map(|_| Site {
                centre: [
                    rng.random_range(0.0..side_m),
                    rng.random_range(0.0..side_m),
                    0.0,
                ],
                without_street: rng.random_bool(TARGETS_WITHOUT_STREET),
            })
            .collect();
        let streets = street_graph(&mut rng, config.targets, side_m);
        let owners = assign(&sites, &streets.points);

        let regular = CityConfig {
            targets: config.targets,
            seed: config.seed,
            extra_edges: config.extra_edges,
        };
        let mut builder = Builder::new(&regular);
        let placed: Vec<Placed> = sites
            .iter()
            .enumerate()
            .map(|(index, site)| irregular_target(&mut builder, &mut rng, site, index))
            .collect();
        let street_ids = street_poses(&mut builder, &streets.points, &owners, &placed);
        join_streets(&mut builder, &mut rng, &streets, &street_ids);
        stairs(
            &mut builder,
            &sites,
            &placed,
            &streets.points,
            &owners,
            &street_ids,
        );
        target_edges(&mut builder, &mut rng, &sites, &placed, &streets, &owners);
        City {
            nodes: builder.nodes,
            edges: builder.edges,
            config: regular,
        }
    }
}

/// The street network: pose positions and the links between them (index pairs).
struct Streets {
    points: Vec<[f64; 3]>,
    links: Vec<(usize, usize)>,
}

/// Random street poses joined to their nearest neighbours, with gaps, cul-de-sacs, bridges
/// and underground passages.
fn street_graph(rng: &mut ChaCha8Rng, targets: usize, side_m: f64) -> Streets {
    let count = targets.max(1) * STREET_POSES_PER_TARGET;
    let mut points: Vec<[f64; 3]> = (0..count)
        .map(|_| {
            [
                rng.random_range(0.0..side_m),
                rng.random_range(0.0..side_m),
                POSE_HEIGHT_M,
            ]
        })
        .collect();
    let radius_m = BLOCK_SPACING_M * STREET_RADIUS_SHARE;
    let buckets = Buckets::new(&points, radius_m);
    let mut links: BTreeSet<(usize, usize)> = BTreeSet::new();
    for (index, point) in points.iter().enumerate() {
        let mut near: Vec<(f64, usize)> = buckets
            .around(point, 1)
            .filter(|other| *other != index)
            .map(|other| (distance(*point, points[other]), other))
            .filter(|(d, _)| *d <= radius_m)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (_, other) in near.into_iter().take(STREET_NEIGHBOURS) {
            links.insert((index.min(other), index.max(other)));
        }
    }
    let mut links: Vec<(usize, usize)> = links
        .into_iter()
        .filter(|_| !rng.random_bool(DROPPED_LINKS))
        .collect();
    // Cul-de-sacs: a chain of 2-4 poses off one street pose, ending nowhere.
    let cul_de_sacs = (targets as f64 * CUL_DE_SACS_PER_TARGET).round() as usize;
    for _ in 0..cul_de_sacs {
        let mut from = rng.random_range(0..points.len());
        let bearing = rng.random_range(0.0..TAU);
        for _ in 0..rng.random_range(2..=4) {
            let at = points[from];
            let next = [
                (at[0] + 8.0 * bearing.cos()).clamp(0.0, side_m),
                (at[1] + 8.0 * bearing.sin()).clamp(0.0, side_m),
                at[2],
            ];
            points.push(next);
            let to = points.len() - 1;
            links.push((from, to));
            from = to;
        }
    }
    // Bridges (above the ground) and underground passages: three poses between two street
    // poses a few blocks apart, at a height off the ground.
    let passages = (targets as f64 * PASSAGES_PER_TARGET).ceil() as usize;
    for _ in 0..passages {
        let a = rng.random_range(0..points.len());
        let b = rng.random_range(0..points.len());
        if a == b || distance(points[a], points[b]) > 4.0 * BLOCK_SPACING_M {
            continue;
        }
        let height = if rng.random_bool(0.5) { 7.0 } else { -5.0 };
        let mut previous = a;
        for step in 1..=3 {
            let t = f64::from(step) / 4.0;
            let (pa, pb) = (points[a], points[b]);
            points.push([
                pa[0] + t * (pb[0] - pa[0]),
                pa[1] + t * (pb[1] - pa[1]),
                POSE_HEIGHT_M + height,
            ]);
            let here = points.len() - 1;
            links.push((previous, here));
            previous = here;
        }
        links.push((previous, b));
    }
    Streets { points, links }
}

/// The target each street pose belongs to: the nearest one that takes street poses.
fn assign(sites: &[Site], points: &[[f64; 3]]) -> Vec<Option<usize>> {
    let takers: Vec<usize> = (0..sites.len())
        .filter(|index| !sites[*index].without_street)
        .collect();
    let centres: Vec<[f64; 3]> = takers.iter().map(|index| sites[*index].centre).collect();
    let buckets = Buckets::new(&centres, BLOCK_SPACING_M);
    points
        .iter()
        .map(|point| {
            let ground = [point[0], point[1], 0.0];
            let mut rings = 1;
            loop {
                let nearest = buckets
                    .around(&ground, rings)
                    .map(|slot| (distance(ground, centres[slot]), slot))
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                // A hit within `rings` cells is the nearest once no closer ring can beat it.
                if let Some((d, slot)) = nearest
                    && d <= rings as f64 * BLOCK_SPACING_M
                {
                    return takers.get(slot).copied();
                }
                if rings > 64 || takers.is_empty() {
                    return nearest.and_then(|(_, slot)| takers.get(slot).copied());
                }
                rings *= 2;
            }
        })
        .collect()
}

/// A target once written: its node, its Level-0, and the first pose of its lowest upper level
/// with poses (where the stairs from Level-0 arrive), with that level.
struct Placed {
    target: NodeId,
    level0: NodeId,
    upper: Option<(NodeId, NodeId, [f64; 3])>,
}

/// One target: its node, its levels (1-4; an upper one sometimes without poses), their rings
/// of poses and some features.
fn irregular_target(
    builder: &mut Builder,
    rng: &mut ChaCha8Rng,
    site: &Site,
    index: usize,
) -> Placed {
    let classes = ["building", "kiosk", "bridge", "depot"];
    let class = classes[rng.random_range(0..classes.len())];
    let target = builder.next_node_id();
    let level0 = NodeId(target.0 + 1);
    let fields = LayerFields::Target {
        inspection: InspectionStatus::Pending,
        transition_level: Some(level0),
    };
    let name = format!("{class}-{index}");
    builder.push_node(Node::with_fields(
        target,
        None,
        &name,
        class,
        site.centre,
        fields,
    ));
    let levels = rng.random_range(1..=4);
    let mut below: Option<(NodeId, NodeId, [f64; 3])> = None;
    let mut upper = None;
    for level_index in 0..levels {
        let z = f64::from(level_index) * LEVEL_HEIGHT_M;
        let level = builder.next_node_id();
        let at = [site.centre[0], site.centre[1], z];
        builder.push_node(Node::level(
            level,
            target,
            &format!("level-{level_index}"),
            level_index,
            at,
        ));
        builder.parent_child(target, level);
        if level_index == 0 || rng.random_bool(EMPTY_LEVELS) {
            // Level-0's poses are the street's; an empty upper level has none.
            continue;
        }
        let count = rng.random_range(3..=6);
        let radius = rng.random_range(4.0..8.0);
        let mut ring = Vec::with_capacity(count);
        for pose_index in 0..count {
            let bearing = TAU * pose_index as f64 / count as f64;
            let position = [
                site.centre[0] + radius * bearing.cos(),
                site.centre[1] + radius * bearing.sin(),
                z + POSE_HEIGHT_M,
            ];
            let pose = builder.next_node_id();
            builder.push_node(Node::pose(
                pose,
                level,
                &format!("pose-{pose_index}"),
                position,
                0.0,
            ));
            builder.parent_child(level, pose);
            feature(builder, rng, pose, position);
            ring.push((pose, position));
        }
        for i in 0..count {
            let (a, pa) = ring[i];
            let (b, pb) = ring[(i + 1) % count];
            let cost = distance(pa, pb) * rng.random_range(1.0..=1.0 + COST_SPREAD);
            builder.traversable(a, b, cost, ExtraDomain::Symbolic);
        }
        // Stairs to the nearest upper level with poses below it (Level-0 is joined later).
        if let (Some((below_level, below_pose, below_at)), Some(&(first, first_at))) =
            (below, ring.first())
        {
            let cost = distance(below_at, first_at) + STAIRS_PENALTY_M;
            builder.traversable(below_pose, first, cost, ExtraDomain::Symbolic);
            builder.traversable(below_level, level, cost, ExtraDomain::Symbolic);
        }
        if let Some(&(first, first_at)) = ring.first() {
            below = Some((level, first, first_at));
            upper = upper.or(below);
        }
    }
    Placed {
        target,
        level0,
        upper,
    }
}

/// Sometimes a feature observed from a pose.
fn feature(builder: &mut Builder, rng: &mut ChaCha8Rng, pose: NodeId, at: [f64; 3]) {
    if !rng.random_bool(0.5) {
        return;
    }
    let classes = ["window", "door", "crack", "sign"];
    let feature_class = classes[rng.random_range(0..classes.len())];
    let position = [at[0] + 1.0, at[1], at[2] + 0.5];
    let id = builder.next_node_id();
    let name = format!("{feature_class}-0");
    builder.push_node(Node::feature(id, pose, &name, feature_class, position));
    builder.parent_child(pose, id);
    let relation = Relation::Observational {
        confidence: rng.random_range(0.5..=1.0),
        distance: 1.0,
    };
    builder.push_edge(pose, id, relation);
}

/// The street poses as poses of their targets' Level-0s (names unique per level).
fn street_poses(
    builder: &mut Builder,
    points: &[[f64; 3]],
    owners: &[Option<usize>],
    placed: &[Placed],
) -> Vec<Option<NodeId>> {
    let mut counters: HashMap<NodeId, usize> = HashMap::new();
    points
        .iter()
        .zip(owners)
        .map(|(position, owner)| {
            let level = (*owner).and_then(|owner| placed.get(owner))?.level0;
            let ordinal = counters.entry(level).or_default();
            let name = format!("pose-{ordinal}");
            *ordinal += 1;
            let pose = builder.next_node_id();
            builder.push_node(Node::pose(pose, level, &name, *position, 0.0));
            builder.parent_child(level, pose);
            Some(pose)
        })
        .collect()
}

/// The street links as traversable edges (inside a Level-0 or crossing between targets).
fn join_streets(
    builder: &mut Builder,
    rng: &mut ChaCha8Rng,
    streets: &Streets,
    ids: &[Option<NodeId>],
) {
    for &(a, b) in &streets.links {
        let (Some(Some(pa)), Some(Some(pb))) = (ids.get(a), ids.get(b)) else {
            continue;
        };
        let length = distance(streets.points[a], streets.points[b]);
        let cost = length * rng.random_range(1.0..=1.0 + COST_SPREAD);
        builder.traversable(*pa, *pb, cost, ExtraDomain::Symbolic);
    }
}

/// Joins each target's upper levels to its Level-0: stairs from the target's street pose
/// nearest its centre to the first pose of its lowest upper level with poses.
fn stairs(
    builder: &mut Builder,
    sites: &[Site],
    placed: &[Placed],
    points: &[[f64; 3]],
    owners: &[Option<usize>],
    street_ids: &[Option<NodeId>],
) {
    let mut nearest: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
    for (point, owner) in owners.iter().enumerate() {
        let Some(owner) = owner else { continue };
        let d = distance(points[point], sites[*owner].centre);
        let entry = nearest.entry(*owner).or_insert((d, point));
        if d < entry.0 {
            *entry = (d, point);
        }
    }
    for (owner, (_, point)) in nearest {
        let (Some(Some(street)), Some(target)) = (street_ids.get(point), placed.get(owner)) else {
            continue;
        };
        let Some((level, pose, at)) = target.upper else {
            continue;
        };
        let cost = distance(points[point], at) + STAIRS_PENALTY_M;
        builder.traversable(*street, pose, cost, ExtraDomain::Symbolic);
        builder.traversable(target.level0, level, cost, ExtraDomain::Symbolic);
    }
}

/// Target-Target edges over the targets whose poses cross into each other, but a share.
fn target_edges(
    builder: &mut Builder,
    rng: &mut ChaCha8Rng,
    sites: &[Site],
    placed: &[Placed],
    streets: &Streets,
    owners: &[Option<usize>],
) {
    let mut pairs: BTreeSet<(usize, usize)> = BTreeSet::new();
    for &(a, b) in &streets.links {
        if let (Some(Some(ta)), Some(Some(tb))) = (owners.get(a), owners.get(b))
            && ta != tb
        {
            pairs.insert((*ta.min(tb), *ta.max(tb)));
        }
    }
    for (a, b) in pairs {
        if rng.random_bool(MISSING_TARGET_EDGES) {
            continue;
        }
        let distance_m = distance(sites[a].centre, sites[b].centre);
        let extra = ExtraDomain::Observational { distance_m };
        builder.traversable(placed[a].target, placed[b].target, distance_m, extra);
    }
}
