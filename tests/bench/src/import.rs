//! The spark-dsg import rate (issue 18): a generated Hydra-like file of about a million
//! elements (nodes and edges) from file to durable store, and the share each phase takes.
//!
//! The file is made here, deterministically: buildings of two floors, each floor a grid of
//! rooms, each room a grid of places joined to their 4 neighbours, doors between neighbouring
//! rooms and a staircase between floors, a corridor between buildings; one object per ten
//! places; a robot trajectory (agents, which the import skips). Node attributes have the fields
//! Hydra writes (without the mesh index lists). Then, timed apart, [`spark_dsg::read_json`]
//! (parse), [`spark_dsg::to_scene`] (map) and [`spade_interop::write`] (durable batches of
//! 10,000 records), three runs each into a new store; the median run (by total) is reported.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::{Value, json};
use spade_interop::spark_dsg;

use crate::meta::Meta;

/// The issue's goal: elements (file nodes and edges) per second, file to durable.
pub const GOAL_ELEMENTS_PER_S: f64 = 200_000.0;

/// The shape of the generated file.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Shape {
    /// Buildings, in a row.
    pub buildings: u64,
    /// Floors per building.
    pub floors: u64,
    /// Rooms per floor side (a floor has `rooms_side^2` rooms).
    pub rooms_side: u64,
    /// Places per room side (a room has `places_side^2` places).
    pub places_side: u64,
    /// Agent poses of the trajectory.
    pub agents: u64,
}

impl Shape {
    fn new(quick: bool) -> Shape {
        if quick {
            Shape {
                buildings: 2,
                floors: 2,
                rooms_side: 3,
                places_side: 6,
                agents: 50,
            }
        } else {
            Shape {
                buildings: 4,
                floors: 2,
                rooms_side: 5,
                places_side: 35,
                agents: 2_000,
            }
        }
    }
}

/// One run's phases, seconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Run {
    /// Parsing the file.
    pub parse_s: f64,
    /// Mapping onto the 3DLSG.
    pub map_s: f64,
    /// Writing to the store, durable.
    pub write_s: f64,
    /// All three.
    pub total_s: f64,
}

/// What `--suite import` reports.
#[derive(Debug, Serialize)]
pub struct ImportBench {
    /// Machine, commit, command.
    pub meta: Meta,
    /// The file's shape.
    pub shape: Shape,
    /// The file's size, bytes.
    pub file_bytes: u64,
    /// Nodes and edges in the file.
    pub elements: usize,
    /// Records (nodes and edges) the import wrote.
    pub records: usize,
    /// Batches per import.
    pub batches: usize,
    /// Every run.
    pub runs: Vec<Run>,
    /// Elements per second of the median run (by total), file to durable.
    pub elements_per_s: f64,
    /// That run's shares of its total: parse, map, write.
    pub shares: [f64; 3],
    /// That run's records per second in its write phase.
    pub store_records_per_s: f64,
    /// The goal, elements per second.
    pub goal_elements_per_s: f64,
    /// Whether the median meets it.
    pub met: bool,
    /// Peak resident memory of the benchmark process, MiB.
    pub vm_hwm_mib: f64,
}

/// Runs the suite in `work`.
///
/// # Errors
/// If the file or a store cannot be written, or the import fails.
pub fn run(quick: bool, work: &Path) -> Result<ImportBench> {
    let shape = Shape::new(quick);
    let file = work.join("generated.spark-dsg.json");
    let elements = write_file(&file, shape)?;
    let file_bytes = std::fs::metadata(&file)?.len();
    eprintln!(
        "import: {elements} elements, {:.0} MB file",
        file_bytes as f64 / 1e6
    );
    let mut runs = Vec::new();
    let (mut records, mut batches) = (0, 0);
    for index in 0..3 {
        let store_dir = work.join(format!("import-store-{index}"));
        let _ = std::fs::remove_dir_all(&store_dir);
        let store = spade_migrations::open(&store_dir).context("new store")?;
        let started = Instant::now();
        let reader = std::fs::File::open(&file)?;
        let graph = spark_dsg::read_json(reader)?;
        let parsed = Instant::now();
        let scene = spark_dsg::to_scene(&graph)?;
        drop(graph);
        let mapped = Instant::now();
        let written = spade_interop::write(&store, &scene, "bench", 10_000, &mut |_, _| {})?;
        let done = Instant::now();
        records = written.records;
        batches = written.batches;
        let run = Run {
            parse_s: (parsed - started).as_secs_f64(),
            map_s: (mapped - parsed).as_secs_f64(),
            write_s: (done - mapped).as_secs_f64(),
            total_s: (done - started).as_secs_f64(),
        };
        eprintln!("import: run {index}: {run:?}");
        runs.push(run);
        drop(store);
        let _ = std::fs::remove_dir_all(&store_dir);
    }
    // The median run by its total: its phases add up to it (medians taken phase by phase
    // would mix runs).
    let mut by_total = runs.clone();
    by_total.sort_by(|a, b| a.total_s.total_cmp(&b.total_s));
    let middle = by_total[by_total.len() / 2];
    let elements_per_s = elements as f64 / middle.total_s;
    let (_, hwm) = crate::cold::memory_mib();
    Ok(ImportBench {
        meta: Meta::now(quick),
        shape,
        file_bytes,
        elements,
        records,
        batches,
        shares: [
            middle.parse_s / middle.total_s,
            middle.map_s / middle.total_s,
            middle.write_s / middle.total_s,
        ],
        runs,
        elements_per_s,
        store_records_per_s: records as f64 / middle.write_s,
        goal_elements_per_s: GOAL_ELEMENTS_PER_S,
        met: elements_per_s >= GOAL_ELEMENTS_PER_S,
        vm_hwm_mib: hwm,
    })
}

const PLACE: u64 = (b'p' as u64) << 56;
const ROOM: u64 = (b'R' as u64) << 56;
const BUILDING: u64 = (b'B' as u64) << 56;
const OBJECT: u64 = (b'O' as u64) << 56;
const AGENT: u64 = (b'a' as u64) << 56;

/// Writes the file of `shape` to `path`, node by node; returns its nodes plus edges.
fn write_file(path: &Path, shape: Shape) -> Result<usize> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let header = json!({"project_name": "main", "version": {"major": 1, "minor": 1, "patch": 3}});
    write!(
        out,
        "{{\"SPARK_DSG_header\":{header},\"directed\":false,\"multigraph\":false,\"metadata\":{{}},\"nodes\":["
    )?;
    let mut first = true;
    let mut emit = |out: &mut dyn Write, value: Value| -> Result<()> {
        if !first {
            out.write_all(b",")?;
        }
        first = false;
        serde_json::to_writer(&mut *out, &value)?;
        Ok(())
    };
    let (rs, ps) = (shape.rooms_side, shape.places_side);
    let room_m = ps as f64 * 0.5 + 1.0;
    let building_m = rs as f64 * room_m + 10.0;
    let place_id = |b: u64, f: u64, r: u64, i: u64| {
        PLACE | (((b * shape.floors + f) * rs * rs + r) * ps * ps + i)
    };
    let place_xyz = |b: u64, f: u64, r: u64, i: u64| {
        let (rx, ry) = ((r % rs) as f64, (r / rs) as f64);
        let (px, py) = ((i % ps) as f64, (i / ps) as f64);
        [
            b as f64 * building_m + rx * room_m + px * 0.5,
            ry * room_m + py * 0.5,
            f as f64 * 3.5 + 1.0,
        ]
    };
    let mut edges: Vec<(u64, u64, f64)> = Vec::new();
    let mut nodes = 0;
    for b in 0..shape.buildings {
        let center = [
            b as f64 * building_m + building_m / 2.0,
            building_m / 2.0,
            3.0,
        ];
        emit(
            &mut out,
            semantic(
                BUILDING | b,
                5,
                "SemanticNodeAttributes",
                center,
                &format!("B({b})"),
            ),
        )?;
        nodes += 1;
        for f in 0..shape.floors {
            for r in 0..rs * rs {
                let room = ROOM | ((b * shape.floors + f) * rs * rs + r);
                let middle = place_xyz(b, f, r, ps * ps / 2);
                emit(
                    &mut out,
                    semantic(
                        room,
                        4,
                        "RoomNodeAttributes",
                        [middle[0], middle[1], middle[2] + 1.0],
                        &format!("R({})", room & 0xFFFF_FFFF),
                    ),
                )?;
                nodes += 1;
                edges.push((BUILDING | b, room, 1.0));
                for i in 0..ps * ps {
                    let id = place_id(b, f, r, i);
                    emit(&mut out, place(id, place_xyz(b, f, r, i)))?;
                    nodes += 1;
                    edges.push((room, id, 1.0));
                    if i % ps + 1 < ps {
                        edges.push((id, place_id(b, f, r, i + 1), 0.5));
                    }
                    if i + ps < ps * ps {
                        edges.push((id, place_id(b, f, r, i + ps), 0.5));
                    }
                    if i % 10 == 3 {
                        let object = OBJECT | (id & 0x00FF_FFFF_FFFF_FFFF);
                        let p = place_xyz(b, f, r, i);
                        emit(
                            &mut out,
                            semantic(
                                object,
                                2,
                                "ObjectNodeAttributes",
                                [p[0], p[1] + 0.2, p[2]],
                                "O",
                            ),
                        )?;
                        nodes += 1;
                        edges.push((id, object, 1.0));
                    }
                }
                // A door to the room east and the room north, through the middle of the wall.
                let mid = ps / 2;
                if r % rs + 1 < rs {
                    edges.push((
                        place_id(b, f, r, mid * ps + ps - 1),
                        place_id(b, f, r + 1, mid * ps),
                        0.4,
                    ));
                }
                if r + rs < rs * rs {
                    edges.push((
                        place_id(b, f, r, (ps - 1) * ps + mid),
                        place_id(b, f, r + rs, mid),
                        0.4,
                    ));
                }
            }
            if f + 1 < shape.floors {
                edges.push((place_id(b, f, 0, 0), place_id(b, f + 1, 0, 0), 0.3));
            }
        }
        if b + 1 < shape.buildings {
            let east = place_id(b, 0, rs - 1, ps / 2 * ps + ps - 1);
            edges.push((east, place_id(b + 1, 0, 0, ps / 2 * ps), 1.5));
        }
    }
    for a in 0..shape.agents {
        let position = [a as f64 * 0.3, 1.0, 1.0];
        emit(
            &mut out,
            json!({"id": AGENT | a, "layer": 2, "partition": 97, "attributes": {
            "type": "AgentNodeAttributes", "position": position, "timestamp": a * 100_000_000,
            "last_update_time_ns": 0, "is_active": false, "is_predicted": false, "metadata": {},
            "world_R_body": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}, "external_key": a,
            "dbow_ids": null, "dbow_values": null}}),
        )?;
        nodes += 1;
        if a > 0 {
            edges.push((AGENT | (a - 1), AGENT | a, 1.0));
        }
    }
    out.write_all(b"],\"edges\":[")?;
    for (index, (source, target, weight)) in edges.iter().enumerate() {
        if index > 0 {
            out.write_all(b",")?;
        }
        let edge = json!({"source": source, "target": target, "info": {"type": "EdgeAttributes",
            "weighted": true, "weight": weight, "metadata": {}}});
        serde_json::to_writer(&mut out, &edge)?;
    }
    out.write_all(b"]}")?;
    out.flush()?;
    Ok(nodes + edges.len())
}

fn semantic(id: u64, layer: u64, kind: &str, position: [f64; 3], name: &str) -> Value {
    json!({"id": id, "layer": layer, "partition": 0, "attributes": {
        "type": kind, "position": position, "name": name, "semantic_label": 3,
        "last_update_time_ns": 1_000, "is_active": false, "is_predicted": false, "metadata": {},
        "color": {"r": 10, "g": 20, "b": 30, "a": 255},
        "bounding_box": {"type": "AABB", "dimensions": [1.0, 1.0, 1.0], "world_P_center": position,
                         "world_R_center": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}},
        "semantic_feature": {"rows": 0, "cols": 0, "data": null}}})
}

fn place(id: u64, position: [f64; 3]) -> Value {
    json!({"id": id, "layer": 3, "partition": 0, "attributes": {
        "type": "PlaceNodeAttributes", "position": position, "name": "", "semantic_label": 0,
        "distance": 0.6, "num_basis_points": 4, "last_update_time_ns": 1_000, "is_active": true,
        "is_predicted": false, "metadata": {}, "real_place": true, "need_cleanup": false,
        "active_frontier": false, "anti_frontier": false, "num_frontier_voxels": 0,
        "frontier_scale": [0.0, 0.0, 0.0], "color": {"r": 0, "g": 0, "b": 0, "a": 255},
        "orientation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0},
        "deformation_connections": [3, 1, 1, 1], "mesh_vertex_labels": [], "pcl_mesh_connections": [],
        "bounding_box": {"type": "INVALID", "dimensions": [0.0, 0.0, 0.0], "world_P_center": [0.0, 0.0, 0.0],
                         "world_R_center": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}},
        "semantic_feature": {"rows": 0, "cols": 0, "data": null}}})
}
