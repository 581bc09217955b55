//! Reading a local store: `spade stats`, `spade nodes` and `spade check`.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use spade_model::{Layer, Node, NodeId, Scope, TaskMode};
use spade_storage::{Stats, Store};

/// `spade stats --json`.
#[derive(Debug, Serialize)]
pub struct StatsJson {
    /// Schema version.
    pub schema_version: u32,
    /// Last revision.
    pub revision: u64,
    /// Nodes per layer.
    pub nodes: LayerCounts,
    /// Edges per relation.
    pub edges: RelationCounts,
    /// Edges of the global Target graph per task mode.
    pub projected_global: ModeCounts,
}

/// Counts per layer.
#[derive(Debug, Serialize)]
pub struct LayerCounts {
    /// Targets.
    pub target: u64,
    /// Levels.
    pub level: u64,
    /// Poses.
    pub pose: u64,
    /// Features.
    pub feature: u64,
}

/// Counts per relation.
#[derive(Debug, Serialize)]
pub struct RelationCounts {
    /// Symbolic edges.
    pub symbolic: u64,
    /// Traversable edges.
    pub traversable: u64,
    /// Observational edges.
    pub observational: u64,
}

/// Counts per task mode.
#[derive(Debug, Serialize)]
pub struct ModeCounts {
    /// Path finding.
    pub path_finding: u64,
    /// Anomaly detection.
    pub anomaly_detection: u64,
    /// Scene understanding.
    pub scene_understanding: u64,
}

impl From<&Stats> for StatsJson {
    fn from(stats: &Stats) -> StatsJson {
        let counts = &stats.counts;
        let mode = |wanted: TaskMode| {
            stats
                .projected_global
                .iter()
                .find(|(mode, _)| *mode == wanted)
                .map_or(0, |(_, count)| *count)
        };
        StatsJson {
            schema_version: stats.schema_version,
            revision: stats.revision,
            nodes: LayerCounts {
                target: counts.nodes_in(Layer::Target),
                level: counts.nodes_in(Layer::Level),
                pose: counts.nodes_in(Layer::Pose),
                feature: counts.nodes_in(Layer::Feature),
            },
            edges: RelationCounts {
                symbolic: counts.edges_of(spade_model::RelationKind::Symbolic),
                traversable: counts.edges_of(spade_model::RelationKind::Traversable),
                observational: counts.edges_of(spade_model::RelationKind::Observational),
            },
            projected_global: ModeCounts {
                path_finding: mode(TaskMode::PathFinding),
                anomaly_detection: mode(TaskMode::AnomalyDetection),
                scene_understanding: mode(TaskMode::SceneUnderstanding),
            },
        }
    }
}

/// Prints `stats` as a table, or as [`StatsJson`] with `json`.
///
/// # Errors
/// If the JSON cannot be written.
pub fn print_stats(stats: &Stats, json: bool) -> Result<()> {
    let view = StatsJson::from(stats);
    if json {
        println!("{}", serde_json::to_string_pretty(&view)?);
        return Ok(());
    }
    println!("schema version  {}", view.schema_version);
    println!("revision        {}", view.revision);
    println!(
        "nodes           {} targets, {} levels, {} poses, {} features",
        view.nodes.target, view.nodes.level, view.nodes.pose, view.nodes.feature
    );
    println!(
        "edges           {} traversable, {} observational, {} symbolic",
        view.edges.traversable, view.edges.observational, view.edges.symbolic
    );
    println!(
        "global graph    {} path-finding, {} anomaly-detection, {} scene-understanding edges",
        view.projected_global.path_finding,
        view.projected_global.anomaly_detection,
        view.projected_global.scene_understanding
    );
    Ok(())
}

/// One node in `spade nodes --json`.
#[derive(Debug, Serialize)]
pub struct NodeJson {
    /// Id.
    pub id: u64,
    /// Layer.
    pub layer: Layer,
    /// Parent id; null for targets.
    pub parent: Option<u64>,
    /// Name.
    pub name: String,
    /// Semantic class.
    pub class: String,
    /// Position, metres, map frame.
    pub position: [f64; 3],
}

impl From<&Node> for NodeJson {
    fn from(node: &Node) -> NodeJson {
        NodeJson {
            id: node.id.0,
            layer: node.layer(),
            parent: node.parent.map(|parent| parent.0),
            name: node.name.clone(),
            class: node.class.clone(),
            position: node.position,
        }
    }
}

/// The nodes matching every given filter, by id. Uses the children and name indexes when a
/// parent is given, else scans the nodes.
///
/// # Errors
/// If the store cannot be read, or `parent` does not exist.
pub fn find_nodes(
    store: &Store,
    layer: Option<Layer>,
    parent: Option<NodeId>,
    name: Option<&str>,
) -> Result<Vec<Node>> {
    let matches = |node: &Node| {
        layer.is_none_or(|layer| node.layer() == layer)
            && name.is_none_or(|name| spade_interop::answers_to(node, name))
            && parent.is_none_or(|parent| node.parent == Some(parent))
    };
    let Some(parent) = parent else {
        let mut found = Vec::new();
        for node in store.nodes() {
            let node = node?;
            if matches(&node) {
                found.push(node);
            }
        }
        return Ok(found);
    };
    if store.node(parent)?.is_none() {
        bail!("--parent {parent}: no such node");
    }
    let scope = Scope::Within(parent);
    // An imported node also answers to its original name, which the name index does not hold.
    let ids = store.children(scope)?;
    let mut found = Vec::new();
    for id in ids {
        let node = store.node(id)?.with_context(|| {
            format!("index names node {id}, which is missing: run `spade check`")
        })?;
        if matches(&node) {
            found.push(node);
        }
    }
    Ok(found)
}

/// `spade nodes`: prints the nodes [`find_nodes`] finds, as a table or a JSON array.
///
/// # Errors
/// As [`find_nodes`].
pub fn nodes(
    store: &Store,
    layer: Option<Layer>,
    parent: Option<NodeId>,
    name: Option<&str>,
    json: bool,
) -> Result<()> {
    let found = find_nodes(store, layer, parent, name)?;
    if json {
        let view: Vec<NodeJson> = found.iter().map(NodeJson::from).collect();
        println!("{}", serde_json::to_string_pretty(&view)?);
        return Ok(());
    }
    for node in &found {
        let [x, y, z] = node.position;
        println!(
            "{:>10}  {:<8} {:<24} {:<12} parent {:<10} ({x:.2}, {y:.2}, {z:.2})",
            node.id,
            node.layer().as_str(),
            node.name,
            node.class,
            node.parent
                .map_or("-".to_owned(), |parent| parent.to_string()),
        );
    }
    eprintln!("{} nodes", found.len());
    Ok(())
}

/// `spade check --scrub`'s first part: every record read back and checked. Prints what it
/// found as text, or returns it as JSON for the one object `--json` prints.
///
/// # Errors
/// If the scrub cannot run.
fn scrub(store: &Store, json: bool) -> Result<(spade_storage::ScrubReport, serde_json::Value)> {
    let started = Instant::now();
    let report = store.scrub(&spade_storage::ScrubPace::full())?;
    let seconds = started.elapsed().as_secs_f64();
    let records: u64 = report.records.iter().map(|(_, records)| records).sum();
    let listed = report.damage.iter().map(|damage| {
        serde_json::json!({
            "tree": damage.tree,
            "key": shown_key(&damage.key),
            "problem": damage.problem,
        })
    });
    let view = serde_json::json!({
        "clean": report.is_clean(),
        "records": report.records.iter().copied().collect::<std::collections::BTreeMap<_, _>>(),
        "bytes": report.bytes,
        "digests_checked": report.digests_checked,
        "damaged": report.damaged,
        "damage": listed.collect::<Vec<_>>(),
        "seconds": seconds,
    });
    if !json {
        println!(
            "scrubbed {records} records ({} bytes, {} digests chained) in {seconds:.2} s: {} damaged",
            report.bytes, report.digests_checked, report.damaged
        );
        for damage in &report.damage {
            println!(
                "  damaged: {} key {}: {}",
                damage.tree,
                shown_key(&damage.key),
                damage.problem
            );
        }
        let unlisted = report.damaged.saturating_sub(report.damage.len() as u64);
        if unlisted > 0 {
            println!("  ... and {unlisted} more");
        }
    }
    Ok((report, view))
}

/// A key as hex.
fn shown_key(key: &[u8]) -> String {
    key.iter().map(|byte| format!("{byte:02x}")).collect()
}

/// `spade check`: with `scrub`, every record read back and checked first; then every index
/// checked against the primary data. Prints the reports.
///
/// # Errors
/// If the store cannot be read, has damaged records or is inconsistent.
pub fn check(store: &Store, scrub_first: bool, json: bool) -> Result<()> {
    let mut scrub_view = None;
    if scrub_first {
        let (scrubbed, view) = scrub(store, json)?;
        if !scrubbed.is_clean() {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({ "scrub": view }))?
                );
            }
            bail!(
                "store {}: the scrub found damaged records ({}): restore it from a backup (the \
                 index check was not run: it reads the damaged records)",
                store.path().display(),
                scrubbed.damaged
            );
        }
        scrub_view = Some(view);
    }
    let started = Instant::now();
    let checking = crate::progress::Progress::spinner("checking every index", json);
    let report = store.check_consistency()?;
    checking.finish();
    // Warnings are read only from a consistent store: an inconsistent one may not read.
    let warnings = if report.is_consistent() {
        spade_planner::map_warnings(store).context("working out the map's warnings")?
    } else {
        Vec::new()
    };
    let seconds = started.elapsed().as_secs_f64();
    if json {
        let view = serde_json::json!({
            "consistent": report.is_consistent(),
            "nodes": report.nodes,
            "edges": report.edges,
            "mismatches_per_index": report.mismatches_per_index,
            "problems": report.problems,
            "warnings": warnings.iter().map(ToString::to_string).collect::<Vec<_>>(),
            "seconds": seconds,
            "scrub": scrub_view,
        });
        println!("{}", serde_json::to_string_pretty(&view)?);
    } else {
        println!(
            "checked {} nodes and {} edges in {seconds:.2} s",
            report.nodes, report.edges
        );
        for (index, count) in &report.mismatches_per_index {
            println!("  {index:<12} {count} mismatches");
        }
        for problem in &report.problems {
            println!("  problem: {problem}");
        }
        for warning in &warnings {
            println!("  warning: {warning}");
        }
    }
    if !report.is_consistent() {
        bail!("store {} is inconsistent", store.path().display());
    }
    Ok(())
}

/// One line per kind of map warning with how many there are (`spade check` lists them).
pub fn print_warning_counts(warnings: &[spade_planner::MapWarning]) {
    use spade_planner::MapWarning as W;
    let count = |kind: fn(&W) -> bool| warnings.iter().filter(|warning| kind(warning)).count();
    let counts = [
        (
            "levels whose pose graph is in pieces",
            count(|w| matches!(w, W::LevelInPieces { .. })),
        ),
        (
            "levels without poses",
            count(|w| matches!(w, W::LevelWithoutPoses { .. })),
        ),
        (
            "targets without poses",
            count(|w| matches!(w, W::TargetWithoutPoses { .. })),
        ),
        (
            "target pairs joined by crossings without a Target-Target edge",
            count(|w| matches!(w, W::CrossingWithoutTargetEdge { .. })),
        ),
    ];
    for (what, how_many) in counts.into_iter().filter(|(_, how_many)| *how_many > 0) {
        eprintln!("warning: {how_many} {what} (spade check lists them)");
    }
}
