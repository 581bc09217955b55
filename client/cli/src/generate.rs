//! `spade generate`: a procedural city into a new embedded store, in durable batches.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use spade_sim::{City, CityConfig, IrregularConfig};

use crate::progress::Progress;
use crate::{ingest, inspect};

/// Generates the city of `config` (a street grid, or `irregular` streets) into the empty store
/// at `db` in batches of `batch_records`, prints the store's statistics and the map's warnings,
/// and closes the store.
///
/// # Errors
/// A zero batch size, a path that is not a folder, a store that already holds a map, or a
/// store that cannot be written or closed.
pub fn run(
    db: &Path,
    config: CityConfig,
    irregular: bool,
    batch_records: usize,
    json: bool,
) -> Result<()> {
    crate::check_store_folder(db, batch_records)?;
    let store = spade_migrations::open(db)
        .with_context(|| format!("cannot open store {}", db.display()))?;
    let revision = store.revision()?;
    if revision > 0 {
        bail!(
            "store {} already holds a map (revision {revision}); generate into an empty folder",
            db.display()
        );
    }
    let started = Instant::now();
    let city = if irregular {
        City::irregular(&IrregularConfig {
            targets: config.targets,
            seed: config.seed,
            extra_edges: config.extra_edges,
        })
    } else {
        City::generate(&config)
    };
    let generated_s = started.elapsed().as_secs_f64();
    if !json {
        eprintln!(
            "generated {} targets: {} ({generated_s:.2} s)",
            config.targets,
            city.counts()
        );
    }
    let progress = Progress::bar(
        "ingesting",
        "records",
        (city.nodes.len() + city.edges.len()) as u64,
        json,
    );
    let report = ingest::load_city(&store, &city, batch_records, &mut |done, _| {
        progress.set(done as u64);
    })
    .with_context(|| format!("ingest into {} failed", db.display()))?;
    progress.finish();
    if !json {
        eprintln!(
            "ingested {} records in {} batches: {:.2} s, {:.0} records/s (durable)",
            report.records,
            report.batches,
            report.seconds,
            report.records_per_second()
        );
    }
    inspect::print_stats(&store.stats()?, json)?;
    if !json {
        let warnings =
            spade_planner::map_warnings(&store).context("working out the map's warnings")?;
        inspect::print_warning_counts(&warnings);
    }
    // The first open after a bulk load replays sled's log; closing does it now, once, so the
    // next start of whoever opens the map is fast.
    let closing = Instant::now();
    store
        .close()
        .with_context(|| format!("cannot close store {}", db.display()))?;
    if !json {
        eprintln!(
            "closed the store ({:.2} s; its next open does not replay the ingest)",
            closing.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
