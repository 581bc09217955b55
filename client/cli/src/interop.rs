//! `spade import` and `spade export`: Hydra's spark-dsg files in and out of a store.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use spade_interop::{ImportReport, WriteReport, spark_dsg};
use spade_model::{Layer, RelationKind};
use spade_planner::MapWarning;
use spade_storage::Store;

use crate::inspect;
use crate::progress::Progress;

/// Reads `file`, maps it onto the 3DLSG and writes it into the store at `db` (made if missing)
/// as `session`, then prints what the import did, the pose graph's pieces and the map's
/// warnings. Nothing is written when the file is malformed or conflicts with the store.
///
/// # Errors
/// A zero batch size, an unreadable or malformed file (the error names the field and where it
/// is), a conflict with the store's nodes, or a store that cannot be written.
pub fn import(
    db: &Path,
    file: &Path,
    session: Option<&str>,
    batch_records: usize,
    json: bool,
) -> Result<()> {
    crate::check_store_folder(db, batch_records)?;
    let started = Instant::now();
    let reader =
        std::fs::File::open(file).with_context(|| format!("cannot open {}", file.display()))?;
    let reading = Progress::spinner("reading the file", json);
    let scene = spark_dsg::read_json(reader)
        .and_then(|graph| spark_dsg::to_scene(&graph))
        .with_context(|| format!("cannot import {}", file.display()))?;
    reading.finish();
    let read_s = started.elapsed().as_secs_f64();
    let store = spade_migrations::open(db)
        .with_context(|| format!("cannot open store {}", db.display()))?;
    let session = import_session(file, session);
    let total = scene.nodes.len() + scene.edges.len();
    let progress = Progress::bar("importing", "records", total as u64, json);
    let written = spade_interop::write(&store, &scene, &session, batch_records, &mut |done, _| {
        progress.set(done as u64);
    })
    .with_context(|| format!("cannot import {} into {}", file.display(), db.display()))?;
    progress.finish();
    let warnings = spade_planner::map_warnings(&store).context("working out the map's warnings")?;
    let seconds = started.elapsed().as_secs_f64();
    let report = &scene.report;
    let elements = report.file_nodes + report.file_edges;
    if json {
        let view = serde_json::json!({
            "import": report,
            "write": written,
            "warnings": warnings.iter().map(ToString::to_string).collect::<Vec<_>>(),
            "read_seconds": read_s,
            "seconds": seconds,
            "elements_per_second": elements as f64 / seconds.max(f64::MIN_POSITIVE),
        });
        println!("{}", serde_json::to_string_pretty(&view)?);
    } else {
        print_import(report, &written, &warnings, read_s, seconds);
    }
    store
        .close()
        .with_context(|| format!("cannot close store {}", db.display()))?;
    Ok(())
}

/// The session an import is written in: the one given, else `import <file name>`.
pub fn import_session(file: &Path, session: Option<&str>) -> String {
    let name = file.file_name().map_or_else(
        || file.display().to_string(),
        |name| name.to_string_lossy().into_owned(),
    );
    session.map_or_else(|| format!("import {name}"), str::to_owned)
}

fn print_import(
    report: &ImportReport,
    written: &WriteReport,
    warnings: &[MapWarning],
    read_s: f64,
    seconds: f64,
) {
    let elements = report.file_nodes + report.file_edges;
    println!(
        "read spark-dsg {}: {} nodes, {} edges ({read_s:.2} s)",
        report.version, report.file_nodes, report.file_edges
    );
    println!(
        "wrote {} targets ({} synthetic), {} levels ({} rooms as levels, {} synthetic floors \
         grouping {} rooms), {} poses, {} features",
        report.targets,
        report.synthetic.targets,
        report.levels,
        report.rooms.as_levels,
        report.synthetic.levels,
        report.rooms.grouped,
        report.poses,
        report.features
    );
    println!(
        "      {} traversable edges ({} Target-Target and {} Level-Level derived), {} \
         observational, {} symbolic",
        report.traversable_edges,
        report.derived.target_edges,
        report.derived.level_edges,
        report.observational_edges,
        report.symbolic_edges
    );
    println!(
        "      in {} batches, revisions {}..={}, session {:?}: {seconds:.2} s, {:.0} elements/s",
        written.batches,
        written.revisions[0],
        written.revisions[1],
        written.session,
        elements as f64 / seconds.max(f64::MIN_POSITIVE)
    );
    println!(
        "placed by rule: {} places without a room (nearest floor), {} objects without a place \
         (nearest place)",
        report.places_without_room, report.objects_without_place
    );
    println!(
        "names: {} generated from symbols, {} made unique",
        report.names.generated, report.names.made_unique
    );
    let skipped = &report.skipped;
    println!(
        "skipped: {} agents, {} nodes of other layers, {} edges of those, {} objects (no \
         places), {} links{}",
        skipped.agents,
        skipped.other_layer_nodes,
        skipped.edges_of_skipped_nodes,
        skipped.objects_without_places,
        skipped.links,
        if skipped.mesh { ", the mesh" } else { "" }
    );
    for (field, count) in &report.dropped_fields {
        println!("dropped field {field:?} on {count} nodes (too long for the store)");
    }
    let pieces = &report.pose_components;
    println!(
        "pose graph: {} pieces (largest {}; {} single poses)",
        pieces.len(),
        pieces.first().copied().unwrap_or(0),
        pieces.iter().filter(|&&size| size == 1).count()
    );
    for warning in warnings {
        if let MapWarning::TargetWithoutPoses { .. } = warning {
            println!("  warning: {warning}");
        }
    }
    inspect::print_warning_counts(warnings);
}

/// Writes the store as a spark-dsg 1.1.3 JSON file at `out`: written beside it, then renamed
/// over it, so a failed export never leaves half a file.
///
/// # Errors
/// If the store cannot be read or the file written.
pub fn export(store: &Store, out: &Path, json: bool) -> Result<()> {
    let started = Instant::now();
    let counts = store.counts()?;
    let records = Layer::ALL
        .iter()
        .map(|&layer| counts.nodes_in(layer))
        .chain(RelationKind::ALL.iter().map(|&kind| counts.edges_of(kind)))
        .sum();
    let exporting = Progress::bar("exporting", "records", records, json);
    let partial = out.with_extension("json.partial");
    let file = std::fs::File::create(&partial)
        .with_context(|| format!("cannot create {}", partial.display()))?;
    let report = spark_dsg::export_json(store, &file, &mut |read| exporting.set(read))
        .with_context(|| format!("cannot export to {}", out.display()))?;
    file.sync_all()
        .with_context(|| format!("cannot write {}", partial.display()))?;
    std::fs::rename(&partial, out).with_context(|| format!("cannot write {}", out.display()))?;
    exporting.finish();
    let seconds = started.elapsed().as_secs_f64();
    if json {
        let view = serde_json::json!({"export": report, "seconds": seconds});
        println!("{}", serde_json::to_string_pretty(&view)?);
    } else {
        println!(
            "wrote {}: {} nodes, {} edges ({seconds:.2} s); left out {} synthetic nodes, {} \
             summary edges, {} observations from other poses",
            out.display(),
            report.nodes,
            report.edges,
            report.synthetic_nodes,
            report.summary_edges,
            report.other_observations
        );
    }
    Ok(())
}
