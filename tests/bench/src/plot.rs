//! SVG plots of the benchmark results (plotters, SVG backend only: text is SVG text, no font
//! files needed).

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use crate::mission::{MISSION_PLANNERS, MissionReport, StepFigures, fit, model_units};
use crate::peers::PeersReport;

const COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

fn plot_error<E: std::fmt::Debug>(error: E) -> anyhow::Error {
    anyhow!("plotting failed: {error:?}")
}

/// Per time step, one value per planner (`None`: not answered), on a log y axis.
fn step_series(
    path: &Path,
    report: &MissionReport,
    title: &str,
    y_label: &str,
    value: impl Fn(&StepFigures) -> f64,
) -> Result<()> {
    let root = SVGBackend::new(path, (900, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let values: Vec<f64> = report
        .steps
        .iter()
        .flat_map(|step| step.planners.iter().flatten().map(&value))
        .filter(|v| *v > 0.0)
        .collect();
    let low = values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .max(1e-3);
    let high = values.iter().copied().fold(0.0, f64::max).max(low * 10.0);
    let steps = report.steps.len().max(2);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(0..steps, (low / 1.5..high * 1.5).log_scale())
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("time step (query)")
        .y_desc(y_label)
        .draw()
        .map_err(plot_error)?;
    for (slot, kind) in MISSION_PLANNERS.iter().enumerate() {
        let color = COLORS[slot % COLORS.len()];
        let points: Vec<(usize, f64)> = report
            .steps
            .iter()
            .filter_map(|step| {
                let figures = step.planners.get(slot).copied().flatten()?;
                Some((step.step, value(&figures).max(low)))
            })
            .collect();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(1)))
            .map_err(plot_error)?
            .label(kind.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

/// The mission's three plots: graph size, computation time, time against the model.
///
/// # Errors
/// If a file cannot be written.
pub fn mission_plots(dir: &Path, report: &MissionReport) -> Result<Vec<String>> {
    let size = "mission-graph-size.svg";
    step_series(
        &dir.join(size),
        report,
        &format!(
            "Graph size processed per time step ({} targets, K = {})",
            report.targets, report.extra_edges
        ),
        "edges exposed",
        |f| f.edges_exposed as f64,
    )?;
    let time = "mission-plan-time.svg";
    step_series(
        &dir.join(time),
        report,
        "Path computation time per time step",
        "milliseconds",
        |f| f.micros / 1e3,
    )?;
    let model = "mission-model.svg";
    model_plot(&dir.join(model), report)?;
    Ok(vec![size.into(), time.into(), model.into()])
}

fn model_plot(path: &Path, report: &MissionReport) -> Result<()> {
    let root = SVGBackend::new(path, (700, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let mut all = Vec::new();
    for step in &report.steps {
        for figures in step.planners.iter().flatten() {
            all.push((model_units(figures), figures.micros));
        }
    }
    let pooled = fit(&all);
    let x_high = all.iter().map(|p| p.0).fold(10.0, f64::max) * 1.5;
    let x_low = all
        .iter()
        .map(|p| p.0)
        .fold(f64::INFINITY, f64::min)
        .max(1.0)
        / 1.5;
    let y_high = all.iter().map(|p| p.1).fold(10.0, f64::max) * 1.5;
    let y_low = all
        .iter()
        .map(|p| p.1)
        .fold(f64::INFINITY, f64::min)
        .max(0.1)
        / 1.5;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Measured time vs (E+V) log2 V: pooled c = {:.2} ns, R² = {:.3}",
                pooled.c_ns, pooled.r2
            ),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((x_low..x_high).log_scale(), (y_low..y_high).log_scale())
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("(E relaxed + V settled) log2 V settled")
        .y_desc("measured µs")
        .draw()
        .map_err(plot_error)?;
    for (slot, kind) in MISSION_PLANNERS.iter().enumerate() {
        let color = COLORS[slot % COLORS.len()];
        let points: Vec<(f64, f64)> = report
            .steps
            .iter()
            .filter_map(|step| step.planners.get(slot).copied().flatten())
            .map(|f| (model_units(&f).max(x_low), f.micros.max(y_low)))
            .collect();
        chart
            .draw_series(
                points
                    .into_iter()
                    .map(|point| Circle::new(point, 2, color.mix(0.5).filled())),
            )
            .map_err(plot_error)?
            .label(kind.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
    }
    let c_us = pooled.c_ns / 1e3;
    chart
        .draw_series(LineSeries::new(
            [(x_low, x_low * c_us), (x_high, x_high * c_us)],
            BLACK.stroke_width(1),
        ))
        .map_err(plot_error)?
        .label("pooled fit t = c (E+V) log2 V")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

/// Median per-query time of every peer, log scale.
///
/// # Errors
/// If the file cannot be written.
pub fn peers_plot(dir: &Path, report: &PeersReport) -> Result<String> {
    let name = "peers.svg";
    let path = dir.join(name);
    let root =
        SVGBackend::new(&path, (900, 80 + 36 * report.rows.len() as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let high = report.rows.iter().map(|r| r.median_ms).fold(1.0, f64::max) * 2.0;
    let low = report
        .rows
        .iter()
        .map(|r| r.median_ms)
        .fold(f64::INFINITY, f64::min)
        .max(1e-3)
        / 2.0;
    let rows = report.rows.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Point-to-point Dijkstra, median ms per query ({} targets, K = {}, {} nodes, {} edges)",
                report.targets, report.extra_edges, report.graph_nodes, report.graph_edges
            ),
            ("sans-serif", 15),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(300)
        .build_cartesian_2d((low..high).log_scale(), 0..rows)
        .map_err(plot_error)?;
    let labels: Vec<String> = report.rows.iter().map(|row| row.peer.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(rows + 1)
        // A label sits on its bar's lower edge; half a bar (about 36 px a row) up centres it.
        .y_label_offset(-18)
        .y_label_formatter(&|slot| {
            rows.checked_sub(slot + 1)
                .and_then(|row| labels.get(row))
                .cloned()
                .unwrap_or_default()
        })
        .x_desc("milliseconds (log)")
        .draw()
        .map_err(plot_error)?;
    chart
        .draw_series(report.rows.iter().enumerate().map(|(i, row)| {
            let slot = rows - 1 - i;
            Rectangle::new(
                [(low, slot), (row.median_ms.max(low), slot + 1)],
                COLORS[0].mix(0.7).filled(),
            )
        }))
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(name.into())
}
