//! The markdown tables of a run (`summary.md`), each ratio computed from figures of this run.

use std::fmt::Write;

use crate::cold::ColdReport;
use crate::mission::MissionReport;
use crate::peers::PeersReport;
use crate::report::Report;

fn ratio(a: f64, b: f64) -> f64 {
    a / b.max(f64::MIN_POSITIVE)
}

/// The markdown of every suite the report holds.
pub fn markdown(report: &Report) -> String {
    let mut md = String::new();
    header(&mut md, report);
    storage(&mut md, report);
    planner(&mut md, report);
    if let Some(mission_report) = &report.mission {
        mission(&mut md, mission_report);
    }
    if let Some(peers_report) = &report.peers {
        peers(&mut md, peers_report);
    }
    if let Some(cold_report) = &report.cold_start {
        cold(&mut md, cold_report);
    }
    if !report.plots.is_empty() {
        let _ = writeln!(md, "## Plots\n");
        for plot in &report.plots {
            let _ = writeln!(md, "![{plot}]({plot})");
        }
    }
    md
}

/// The run header.
fn header(md: &mut String, report: &Report) {
    let meta = &report.meta;
    let machine = &meta.machine;
    let _ = writeln!(md, "# spade-bench results\n");
    let _ = writeln!(
        md,
        "- date: {}\n- machine: {}: {} ({} CPUs), {:.1} GiB\n- command: `{}`\n- code: {}{}{}\n- quick: {}\n",
        meta.date_utc,
        machine.hostname,
        machine.cpu_model,
        machine.cpus,
        machine.memory_gib,
        meta.command_line(),
        meta.git.commit,
        if meta.git.dirty == Some(true) {
            " (dirty)"
        } else {
            ""
        },
        if meta.debug_build {
            " (DEBUG build: figures meaningless)"
        } else {
            ""
        },
        meta.quick
    );
}

/// Ingest, open and project, projection vs. filter.
fn storage(md: &mut String, report: &Report) {
    if !report.ingest.is_empty() {
        let _ = writeln!(
            md,
            "## Ingest\n\n| targets | K | records / batch | records | seconds | records/s |\n|--:|--:|--:|--:|--:|--:|"
        );
        for row in &report.ingest {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.1} | {:.0} |",
                row.targets,
                row.extra_edges,
                row.batch_records,
                row.records,
                row.seconds,
                row.records_per_s
            );
        }
        md.push('\n');
    }
    for row in &report.open_and_project {
        let _ = writeln!(
            md,
            "## Open the {}-target store ({} records) and project the global graph ({} edges)\n\n| what | first | median of reopens |\n|---|--:|--:|\n| open | {:.0} ms | {:.0} ms |\n| project(global, PathFinding) | {:.1} ms | {:.1} ms |\n\nSpade over that store: planner build {:.2} s, first plan {:.1} ms, warm plan {:.2} ms, {} edges exposed.\n",
            row.targets,
            row.records,
            row.global_edges,
            row.first_open_ms,
            row.median_open_ms,
            row.first_project_global_ms,
            row.median_project_global_ms,
            row.planner_build_s,
            row.cold_plan_us / 1e3,
            row.warm_plan_median_us / 1e3,
            row.plan_edges_exposed
        );
    }
    if !report.projection_vs_filter.is_empty() {
        let _ = writeln!(
            md,
            "## Projection index vs filtering every edge of the scope\n\n| targets | K | scope | edges | entries read: index | entries read: filter | index µs | filter µs | filter / index |\n|--:|--:|---|--:|--:|--:|--:|--:|--:|"
        );
        for row in &report.projection_vs_filter {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1}x |",
                row.targets,
                row.extra_edges,
                row.scope,
                row.edges_projected,
                row.index_entries_read,
                row.filter_entries_read,
                row.index_median_us,
                row.filter_median_us,
                row.filter_over_index_time
            );
        }
        md.push('\n');
    }
}

fn planner(md: &mut String, report: &Report) {
    if !report.planner.is_empty() {
        let _ = writeln!(
            md,
            "## Planner (cross-city queries)\n\n| city | targets | K | planner | answered | median µs | p90 µs | x flat-subsampled | edges exposed | cost ratio (median / max) |\n|---|--:|--:|---|--:|--:|--:|--:|--:|--:|"
        );
        for row in &report.planner {
            let subsampled = report.planner.iter().find(|other| {
                other.planner == "flat-subsampled"
                    && (other.city, other.targets, other.extra_edges)
                        == (row.city, row.targets, row.extra_edges)
            });
            let speedup = subsampled.map_or(f64::NAN, |other| other.median_us / row.median_us);
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {}/{} | {:.0} | {:.0} | {:.1} | {} | {:.3} / {:.3} |",
                row.city,
                row.targets,
                row.extra_edges,
                row.planner,
                row.answered,
                row.queries,
                row.median_us,
                row.p90_us,
                speedup,
                row.median_edges_exposed,
                row.median_cost_ratio,
                row.max_cost_ratio
            );
        }
        md.push('\n');
    }
    if !report.customise.is_empty() {
        let _ = writeln!(
            md,
            "## Customising the exact planner's overlay\n\n| city | targets | K | overlay nodes | crossing arcs | every cell s | status writes | after one: p50 µs | p90 µs | cells |\n|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
        );
        for row in &report.customise {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {:.2} | {} | {:.0} | {:.0} | {} |",
                row.city,
                row.targets,
                row.extra_edges,
                row.overlay_nodes,
                row.overlay_arcs,
                row.build_s,
                row.status_writes,
                row.status_write_p50_us,
                row.status_write_p90_us,
                row.status_write_cells
            );
        }
        md.push('\n');
    }
}

fn mission(md: &mut String, mission: &MissionReport) {
    let _ = writeln!(
        md,
        "## Mission: {} targets inspected in sequence, K = {}, {} obstructions (one every {} steps)\n",
        mission.targets, mission.extra_edges, mission.blocked, mission.block_every
    );
    let _ = writeln!(
        md,
        "| planner | steps answered | median µs | p90 µs | total s | median edges exposed | median edges relaxed | cost ratio (median) | c ns / unit | R² | median abs. residual |\n|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
    );
    for summary in &mission.summaries {
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} | {:.0} | {:.2} | {} | {} | {:.3} | {:.2} | {:.3} | {:.0}% |",
            summary.planner,
            summary.answered,
            summary.median_us,
            summary.p90_us,
            summary.total_s,
            summary.median_edges_exposed,
            summary.median_edges_relaxed,
            summary.median_cost_ratio,
            summary.model.c_ns,
            summary.model.r2,
            summary.model.median_relative_residual * 100.0
        );
    }
    let pooled = &mission.pooled_model;
    let _ = writeln!(
        md,
        "\nPooled fit over every planner's steps: c = {:.2} ns, R² = {:.3}, median |residual| = {:.0}%. Flat graph rebuild after a write (not in the times): {:.1} ms median.",
        pooled.c_ns,
        pooled.r2,
        pooled.median_relative_residual * 100.0,
        mission.flat_rebuild_median_ms
    );
    if let (Some(spade), Some(sub), Some(flat)) = (
        mission.summaries.first(),
        mission.summaries.get(1),
        mission.summaries.get(2),
    ) {
        let _ = writeln!(
            md,
            "Ratios (medians, this run): flat / spade time {:.1}x, edges {:.1}x; flat-subsampled / spade time {:.1}x; flat / flat-subsampled time {:.2}x.\n",
            ratio(flat.median_us, spade.median_us),
            ratio(
                flat.median_edges_exposed as f64,
                spade.median_edges_exposed as f64
            ),
            ratio(sub.median_us, spade.median_us),
            ratio(flat.median_us, sub.median_us)
        );
    }
}

fn peers(md: &mut String, peers: &PeersReport) {
    let _ = writeln!(
        md,
        "## Peers: point-to-point Dijkstra, {} targets, K = {}: traversable pose graph of {} nodes, {} edges ({} queries x {} repetitions after a warm-up; the flat search settles {} nodes per query, median)\n",
        peers.targets,
        peers.extra_edges,
        peers.graph_nodes,
        peers.graph_edges,
        peers.queries,
        peers.repetitions,
        peers.median_nodes_settled
    );
    let _ = writeln!(
        md,
        "| peer | what is timed | graph build s (excluded) | median ms / query | x kernel | max cost error | cost ratio (median / max) |\n|---|---|--:|--:|--:|--:|--:|"
    );
    for row in &peers.rows {
        let _ = writeln!(
            md,
            "| {} | {} | {:.3} | {:.3} | {:.2} | {:.1e} | {:.3} / {:.3} |",
            row.peer,
            row.timed,
            row.build_s,
            row.median_ms,
            row.over_kernel,
            row.max_cost_error,
            row.median_cost_ratio,
            row.max_cost_ratio
        );
    }
    if let Some(skipped) = &peers.python_skipped {
        let _ = writeln!(md, "\nPython peers skipped: {skipped}");
    }
    md.push('\n');
}

fn cold(md: &mut String, cold: &ColdReport) {
    let _ = writeln!(
        md,
        "## Cold start: a fresh process opens the {}-target store (K = {}, {} records) and plans one cross-city query\n",
        cold.targets, cold.extra_edges, cold.records
    );
    let _ = writeln!(
        md,
        "`Store::close` after the ingest (sled's log replay and page table snapshot): {:.0} ms.\n",
        cold.close_ms
    );
    let _ = writeln!(
        md,
        "Medians of the runs of each row (each run a fresh process):\n"
    );
    let _ = writeln!(
        md,
        "| store | local graphs from | runs | open ms | planner build ms | first plan ms | open to first plan ms | spawn to first plan ms | warm plan ms | graphs loaded | VmRSS MiB | VmHWM MiB |\n|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
    );
    for row in &cold.medians {
        let run = &row.median;
        let _ = writeln!(
            md,
            "| {:?} | {:?} | {} | {:.0} | {:.0} | {:.1} | {:.0} | {:.0} | {:.2} | {} | {:.0} | {:.0} |",
            run.state,
            run.source,
            row.runs,
            run.open_ms,
            run.planner_build_ms,
            run.first_plan_ms,
            run.open_to_first_plan_ms,
            run.spawn_to_first_plan_ms,
            run.warm_plan_ms,
            run.graphs_loaded,
            run.vm_rss_mib,
            run.vm_hwm_mib
        );
    }
    let _ = writeln!(md, "\nEvery run, in order:\n");
    let _ = writeln!(
        md,
        "| store | local graphs from | open ms | open to first plan ms | spawn to first plan ms |\n|---|---|--:|--:|--:|"
    );
    for run in &cold.runs {
        let _ = writeln!(
            md,
            "| {:?} | {:?} | {:.0} | {:.0} | {:.0} |",
            run.state,
            run.source,
            run.open_ms,
            run.open_to_first_plan_ms,
            run.spawn_to_first_plan_ms
        );
    }
    md.push('\n');
}
