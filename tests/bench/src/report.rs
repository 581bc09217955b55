//! `report.json` and `summary.md`: the suites storage, planner, mission, peers and cold, run in
//! that order into one report, which is written again after every suite so that a long run
//! stopped part-way keeps what it measured.

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use spade_sim::CityConfig;

use crate::meta::Meta;
use crate::storage::{IngestRow, OpenRow, ProjectionRow};
use crate::{SEED, Suite, cold, mission, peers, planner, plot, storage, summary};

/// The suites of this report, in the order they run.
pub const SUITES: [Suite; 5] = [
    Suite::Storage,
    Suite::Planner,
    Suite::Mission,
    Suite::Peers,
    Suite::Cold,
];

/// Benchmark sizes.
pub struct Sizes {
    /// Targets of the cities whose ingest is timed.
    pub ingest_targets: Vec<usize>,
    /// K of those cities.
    pub ingest_extra_edges: u32,
    /// Records per batch of the batch-size sweep.
    pub batch_sizes: Vec<usize>,
    /// Targets of the batch-size sweep's city.
    pub batch_sweep_targets: usize,
    /// Targets of the projection-vs-filter city.
    pub projection_targets: usize,
    /// K of the projection-vs-filter cities.
    pub projection_extra_edges: Vec<u32>,
    /// Timed repetitions of a projection.
    pub repetitions: usize,
    /// Reopens of the largest store.
    pub reopens: usize,
    /// Targets of the planner suite's cities.
    pub planner_targets: Vec<usize>,
    /// Cross-city queries per planner city.
    pub planner_queries: usize,
    /// Timed repetitions per planner query.
    pub planner_repetitions: usize,
    /// Targets of the mission's city (all inspected).
    pub mission_targets: usize,
    /// A pose edge is Blocked every this many mission steps.
    pub mission_block_every: usize,
    /// Targets of the peers' city.
    pub peers_targets: usize,
    /// Cross-city queries of the peers.
    pub peers_queries: usize,
    /// Timed repetitions per peers query.
    pub peers_repetitions: usize,
    /// Targets of the cold-start store.
    pub cold_targets: usize,
    /// K of the mission, peers and cold-start cities.
    pub extra_edges: u32,
}

impl Sizes {
    /// The sizes of a full run, or of a `quick` one.
    pub fn new(quick: bool) -> Sizes {
        if quick {
            Sizes {
                ingest_targets: vec![100, 1_000],
                ingest_extra_edges: 2,
                batch_sizes: vec![100, 1_000, 10_000],
                batch_sweep_targets: 100,
                projection_targets: 100,
                projection_extra_edges: vec![0, 2, 8],
                repetitions: 21,
                reopens: 3,
                planner_targets: vec![100, 1_000],
                planner_queries: 5,
                planner_repetitions: 3,
                mission_targets: 200,
                mission_block_every: 5,
                peers_targets: 1_000,
                peers_queries: 3,
                peers_repetitions: 3,
                cold_targets: 1_000,
                extra_edges: 8,
            }
        } else {
            Sizes {
                ingest_targets: vec![100, 1_000, 10_000],
                ingest_extra_edges: 2,
                batch_sizes: vec![100, 1_000, 10_000],
                batch_sweep_targets: 1_000,
                projection_targets: 1_000,
                projection_extra_edges: vec![0, 2, 8],
                repetitions: 101,
                reopens: 5,
                planner_targets: vec![100, 1_000, 10_000],
                planner_queries: 15,
                planner_repetitions: 5,
                mission_targets: 1_000,
                mission_block_every: 5,
                peers_targets: 10_000,
                peers_queries: 5,
                peers_repetitions: 5,
                cold_targets: 10_000,
                extra_edges: 8,
            }
        }
    }
}

/// `report.json`.
#[derive(Debug, Serialize)]
pub struct Report {
    /// The run header.
    pub meta: Meta,
    /// Seed of every city.
    pub seed: u64,
    /// Storage: ingest rates.
    pub ingest: Vec<IngestRow>,
    /// Storage: the largest store opened and projected.
    pub open_and_project: Vec<OpenRow>,
    /// Storage: projection index vs. filter.
    pub projection_vs_filter: Vec<ProjectionRow>,
    /// Planner: one row per city and planner.
    pub planner: Vec<planner::PlannerRow>,
    /// Planner: the exact planner's customisation, one row per city.
    pub customise: Vec<planner::CustomiseRow>,
    /// The mission.
    pub mission: Option<mission::MissionReport>,
    /// The peers.
    pub peers: Option<peers::PeersReport>,
    /// Cold start.
    pub cold_start: Option<cold::ColdReport>,
    /// Plot files written beside the report.
    pub plots: Vec<String>,
}

impl Report {
    /// A report with no figures yet.
    pub fn new(meta: Meta) -> Report {
        Report {
            meta,
            seed: SEED,
            ingest: Vec::new(),
            open_and_project: Vec::new(),
            projection_vs_filter: Vec::new(),
            planner: Vec::new(),
            customise: Vec::new(),
            mission: None,
            peers: None,
            cold_start: None,
            plots: Vec::new(),
        }
    }
}

/// Runs the suites of this report that `suite` names, with `work` for their stores, and with
/// `out` writes `report.json`, `summary.md`, the plots and `raw/` there after each.
///
/// # Errors
/// If a suite fails, or `out` cannot be written.
pub fn run(quick: bool, suite: Suite, work: &Path, out: Option<&Path>) -> Result<Report> {
    let sizes = Sizes::new(quick);
    let mut report = Report::new(Meta::now(quick));
    for part in SUITES {
        if !suite.runs(part) {
            continue;
        }
        match part {
            Suite::Storage => {
                let storage = storage::run(&sizes, work)?;
                report.ingest = storage.ingest;
                report.open_and_project = storage.open_and_project;
                report.projection_vs_filter = storage.projection_vs_filter;
            }
            Suite::Planner => (report.planner, report.customise) = planner::run(&sizes)?,
            Suite::Mission => mission_suite(&sizes, out, &mut report)?,
            Suite::Peers => peers_suite(&sizes, work, out, &mut report)?,
            Suite::Cold => report.cold_start = Some(cold::run(&sizes, work)?),
            Suite::Replanning
            | Suite::Grpc
            | Suite::Soak
            | Suite::Mapping
            | Suite::Import
            | Suite::All => {}
        }
        if let Some(out) = out {
            write_results(out, &report)?;
        }
    }
    Ok(report)
}

fn mission_suite(sizes: &Sizes, out: Option<&Path>, report: &mut Report) -> Result<()> {
    let config = CityConfig {
        targets: sizes.mission_targets,
        seed: SEED,
        extra_edges: sizes.extra_edges,
    };
    eprintln!(
        "mission: {} targets K={}",
        config.targets, config.extra_edges
    );
    let mission = mission::bench_mission(&config, sizes.mission_block_every)?;
    for summary in &mission.summaries {
        eprintln!(
            "mission {}: median {:.0} us, {} edges exposed, c = {:.2} ns, R2 = {:.3}",
            summary.planner,
            summary.median_us,
            summary.median_edges_exposed,
            summary.model.c_ns,
            summary.model.r2
        );
    }
    if let Some(out) = out {
        let raw = out.join("raw");
        std::fs::create_dir_all(&raw)
            .with_context(|| format!("cannot create {}", raw.display()))?;
        let csv = raw.join("mission-steps.csv");
        std::fs::write(&csv, mission::steps_csv(&mission))
            .with_context(|| format!("cannot write {}", csv.display()))?;
        report.plots.extend(plot::mission_plots(out, &mission)?);
    }
    report.mission = Some(mission);
    Ok(())
}

fn peers_suite(sizes: &Sizes, work: &Path, out: Option<&Path>, report: &mut Report) -> Result<()> {
    let config = CityConfig {
        targets: sizes.peers_targets,
        seed: SEED,
        extra_edges: sizes.extra_edges,
    };
    eprintln!("peers: {} targets K={}", config.targets, config.extra_edges);
    let peers = peers::bench_peers(
        &config,
        sizes.peers_queries,
        sizes.peers_repetitions,
        work,
        true,
    )?;
    for row in &peers.rows {
        eprintln!(
            "peer {}: {:.3} ms ({:.2}x kernel)",
            row.peer, row.median_ms, row.over_kernel
        );
    }
    if let Some(out) = out {
        report.plots.push(plot::peers_plot(out, &peers)?);
    }
    report.peers = Some(peers);
    Ok(())
}

/// `report.json` and `summary.md` into `out`.
///
/// # Errors
/// If a file cannot be written.
pub fn write_results(out: &Path, report: &Report) -> Result<()> {
    crate::write_json(Some(out), "report.json", report)?;
    let path = out.join("summary.md");
    std::fs::write(&path, summary::markdown(report))
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_runs_write_plots_and_tables() {
        let out = tempfile::tempdir().expect("temp");
        let config = CityConfig {
            targets: 9,
            seed: 3,
            extra_edges: 2,
        };
        let mission = mission::bench_mission(&config, 4).expect("mission");
        let peers = peers::bench_peers(&config, 1, 1, out.path(), false).expect("peers");
        let mut plots = plot::mission_plots(out.path(), &mission).expect("mission plots");
        plots.push(plot::peers_plot(out.path(), &peers).expect("peers plot"));
        for plot in &plots {
            let svg = std::fs::read_to_string(out.path().join(plot)).expect("plot written");
            assert!(svg.starts_with("<svg"), "{plot}");
        }
        let mut report = Report::new(Meta::now(true));
        report.mission = Some(mission);
        report.peers = Some(peers);
        report.plots = plots;
        let md = summary::markdown(&report);
        assert!(md.contains("## Mission") && md.contains("## Peers"), "{md}");
        write_results(out.path(), &report).expect("written");
        let json: serde_json::Value = serde_json::from_slice(
            &std::fs::read(out.path().join("report.json")).expect("report.json"),
        )
        .expect("JSON");
        assert!(
            json["meta"]["machine"]["cpus"].as_u64() >= Some(1),
            "{json}"
        );
        assert!(json["meta"]["date_utc"].is_string(), "{json}");
    }
}
