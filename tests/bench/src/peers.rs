//! Peers on the same graph, in one run: point-to-point Dijkstra on the traversable pose graph
//! of one generated city (what `flat-subsampled` searches), by
//!
//! * `kernel`: the minimal CSR Dijkstra of [`crate::kernel`], in this process;
//! * `petgraph`: `petgraph::algo::dijkstra` on an `UnGraph`, target given, in this process;
//! * `spade flat search`: our planner's flat search ([`Planner::plan_from`] of
//!   `flat-subsampled` from the localised start to the resolved terminal pose: the search plus
//!   the route's poses built from the path), in this process;
//! * `spade flat plan`: the same planner's whole `Planner::plan` of the `GoTo` goal (goal
//!   parsing, localisation, resolution, search, route);
//! * `spade flat (original graph)`: `flat` (every relation between poses, other relations
//!   skipped on the fly), `plan_from` as above;
//! * networkx, rustworkx, python-igraph: from Python on an exported edge list
//!   (`scripts/peers.py`, one library call timed per query: Python's call overhead included,
//!   graph building excluded and reported apart);
//! * `spade` (hierarchical): its `Planner::plan` of the same `GoTo` goal, with its cost ratio
//!   to the optimum (its walk is not pose-optimal; the others are).
//!
//! Every exact peer's cost is checked against the kernel's, within 1e-6 relative; a mismatch
//! fails the run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use petgraph::graph::{NodeIndex, UnGraph};
use serde::{Deserialize, Serialize};
use spade_model::CsrGraph;
use spade_planner::{
    Localized, MemoryScene, PlanOptions, Planner, PlannerKind, PoseIndex, Terminal,
};
use spade_sim::{City, CityConfig};

use crate::kernel::{Kernel, KernelGraph};
use crate::planner::{Query, cross_city_queries};
use crate::stats::{Sorted, median, ms};

/// Relative tolerance between two peers' optimal costs.
const COST_TOLERANCE: f64 = 1e-6;

/// One peer's figures.
#[derive(Debug, Serialize)]
pub struct PeerRow {
    /// Who answered.
    pub peer: String,
    /// Where it ran and what is timed.
    pub timed: String,
    /// Seconds to build its graph from the edge list (not in the query time).
    pub build_s: f64,
    /// Median per query over every query and repetition, milliseconds.
    pub median_ms: f64,
    /// This peer's median over the kernel's, same run.
    pub over_kernel: f64,
    /// Largest relative difference of its costs from the kernel's (0 for the kernel).
    pub max_cost_error: f64,
    /// Median of its route cost / optimum (1 for the exact peers).
    pub median_cost_ratio: f64,
    /// Largest route cost / optimum.
    pub max_cost_ratio: f64,
}

/// The peers table of one city.
#[derive(Debug, Serialize)]
pub struct PeersReport {
    /// Targets of the city.
    pub targets: usize,
    /// Extra edges per traversable edge.
    pub extra_edges: u32,
    /// Nodes of the traversable pose graph.
    pub graph_nodes: usize,
    /// Edges of the traversable pose graph (parallel edges merged).
    pub graph_edges: usize,
    /// Edges of the original pose graph (every relation) that `flat` searches.
    pub original_graph_edges: usize,
    /// Queries (cross-city).
    pub queries: usize,
    /// Timed repetitions per query, after one warm-up.
    pub repetitions: usize,
    /// Median nodes the flat search settled per query.
    pub median_nodes_settled: u64,
    /// One row per peer.
    pub rows: Vec<PeerRow>,
    /// Why the Python peers did not run, when they did not.
    pub python_skipped: Option<String>,
    /// The Python version that ran them.
    pub python: Option<String>,
}

#[derive(Debug, Deserialize)]
struct PythonReport {
    python: String,
    peers: Vec<PythonPeer>,
    skipped: Vec<PythonSkipped>,
}

#[derive(Debug, Deserialize)]
struct PythonPeer {
    name: String,
    version: String,
    call: String,
    build_s: f64,
    costs: Vec<f64>,
    samples_s: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct PythonSkipped {
    name: String,
    reason: String,
}

struct Measured {
    samples: Vec<Duration>,
    costs: Vec<f64>,
}

impl Measured {
    fn new() -> Measured {
        Measured {
            samples: Vec::new(),
            costs: Vec::new(),
        }
    }
}

fn relative_error(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
}

/// Where the peers' Python is: `SPADE_PEERS_PYTHON`, else `.venv-peers/bin/python` under the
/// current folder or the repository this binary was built from.
fn peers_python() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("SPADE_PEERS_PYTHON") {
        return Some(PathBuf::from(path));
    }
    let candidates = [
        PathBuf::from(".venv-peers/bin/python"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv-peers/bin/python"),
    ];
    candidates.into_iter().find(|path| path.exists())
}

fn peers_script() -> Option<PathBuf> {
    let candidates = [
        PathBuf::from("scripts/peers.py"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/peers.py"),
    ];
    candidates.into_iter().find(|path| path.exists())
}

/// A point-to-point query: the localised start and the terminal of the optimal route, and
/// both as node slots of the flat graph.
type Endpoint = (Localized, Terminal, u32, u32);

/// Runs every peer on one city.
///
/// # Errors
/// If a planner fails, a peer's cost differs from the kernel's, or the Python report does not
/// parse (Python itself missing is not an error: the report says it was skipped).
pub fn bench_peers(
    config: &CityConfig,
    queries: usize,
    repetitions: usize,
    work: &Path,
    python: bool,
) -> Result<PeersReport> {
    let city = City::generate(config);
    let queries = cross_city_queries(&city, queries)?;
    let scene = MemoryScene::new(city.nodes, city.edges).context("generated city is invalid")?;
    let index = Arc::new(PoseIndex::build(&scene)?);
    let options = PlanOptions::default();
    let mut planners = Planners {
        subsampled: Planner::with_index(&scene, index.clone(), PlannerKind::FlatSubsampled)?,
        original: Planner::with_index(&scene, index.clone(), PlannerKind::Flat)?,
        spade: Planner::with_index(&scene, index.clone(), PlannerKind::Spade)?,
    };
    let csr = planners
        .subsampled
        .flat_graph()
        .context("flat-subsampled has no flat graph")?
        .graph()
        .clone();
    let original_graph_edges = planners
        .original
        .flat_graph()
        .map_or(0, |graph| graph.edge_count());
    let started = Instant::now();
    let kernel_graph = KernelGraph::from_csr(&csr);
    let kernel_build_s = started.elapsed().as_secs_f64();
    let (endpoints, settled) = endpoints(&mut planners.subsampled, &scene, &index, &csr, &queries)?;
    let started = Instant::now();
    let edges = kernel_graph.edges();
    let petgraph_graph = petgraph_of(&kernel_graph, &edges);
    let petgraph_build_s = started.elapsed().as_secs_f64();

    let graphs = Graphs {
        scene: &scene,
        queries: &queries,
        endpoints: &endpoints,
        options: &options,
        kernel: &kernel_graph,
        petgraph: &petgraph_graph,
    };
    let runs = graphs.measure(planners, repetitions)?;
    let mut table = Table::new(&runs.kernel);
    table.push(
        "kernel (minimal CSR Dijkstra)".into(),
        "in process; cost only",
        kernel_build_s,
        &runs.kernel,
        true,
    );
    table.push(
        "spade flat search".into(),
        "in process; plan_from on flat-subsampled: search + route poses",
        0.0,
        &runs.flat_search,
        true,
    );
    table.push(
        "spade flat plan".into(),
        "in process; Planner::plan GoTo: parse, localise, resolve, search, route",
        0.0,
        &runs.flat_plan,
        true,
    );
    table.push(
        format!("spade flat, original graph ({original_graph_edges} edges)"),
        "in process; plan_from on flat: other relations skipped on the fly",
        0.0,
        &runs.original_search,
        true,
    );
    table.push(
        "petgraph 0.8 algo::dijkstra (UnGraph)".into(),
        "in process; cost map (HashMap) per call",
        petgraph_build_s,
        &runs.petgraph,
        true,
    );
    let (python_skipped, python_version) = if python {
        python_peers(&mut table, work, &edges, &endpoints, repetitions)?
    } else {
        (Some("not asked for (tests)".to_owned()), None)
    };
    table.push(
        "spade (hierarchical)".into(),
        "in process; Planner::plan GoTo",
        0.0,
        &runs.spade,
        false,
    );

    for row in &table.rows {
        ensure!(
            row.max_cost_error <= COST_TOLERANCE,
            "{} returned a cost {:.3e} (relative) away from the kernel's optimum",
            row.peer,
            row.max_cost_error
        );
    }
    Ok(PeersReport {
        targets: config.targets,
        extra_edges: config.extra_edges,
        graph_nodes: kernel_graph.node_count(),
        graph_edges: edges.len(),
        original_graph_edges,
        queries: endpoints.len(),
        repetitions,
        median_nodes_settled: median(&settled).unwrap_or(0),
        rows: table.rows,
        python_skipped,
        python: python_version,
    })
}

/// The planners of the in-process peers.
struct Planners {
    /// `flat-subsampled`: the flat search and the flat plan.
    subsampled: Planner,
    /// `flat`: the original graph.
    original: Planner,
    /// Spade's hierarchical plan.
    spade: Planner,
}

/// Point-to-point endpoints of `queries`: the localised start and the pose the optimal GoTo
/// route ends at; and the nodes the flat search settled per query.
fn endpoints(
    subsampled: &mut Planner,
    scene: &MemoryScene,
    index: &PoseIndex,
    csr: &CsrGraph,
    queries: &[Query],
) -> Result<(Vec<Endpoint>, Vec<u64>)> {
    let options = PlanOptions::default();
    let mut endpoints = Vec::new();
    let mut settled = Vec::new();
    for query in queries {
        let route = subsampled.plan(scene, query.start, &query.goal, &options)?;
        settled.push(route.touched().nodes_settled);
        let localized = index.localize(query.start, options.max_distance_m)?;
        let final_pose = route
            .terminal
            .pose
            .context("a flat route has a final pose")?;
        let pose = index.pose(final_pose).context("final pose not indexed")?;
        let terminal = Terminal {
            target: pose.target,
            level: pose.level,
            pose: Some(final_pose),
            feature: None,
        };
        let slot = |node| {
            csr.index_of(node)
                .and_then(|slot| u32::try_from(slot).ok())
                .context("pose not in the flat graph")
        };
        endpoints.push((
            localized,
            terminal,
            slot(localized.pose)?,
            slot(final_pose)?,
        ));
    }
    Ok((endpoints, settled))
}

/// petgraph's undirected graph of `edges` over the kernel's node slots.
fn petgraph_of(kernel_graph: &KernelGraph, edges: &[(u32, u32, f64)]) -> UnGraph<(), f64> {
    let mut graph: UnGraph<(), f64> =
        UnGraph::with_capacity(kernel_graph.node_count(), edges.len());
    for _ in 0..kernel_graph.node_count() {
        graph.add_node(());
    }
    for &(tail, head, weight) in edges {
        graph.add_edge(
            NodeIndex::new(tail as usize),
            NodeIndex::new(head as usize),
            weight,
        );
    }
    graph
}

/// The one graph in every in-process peer's form, and the queries on it.
struct Graphs<'a> {
    scene: &'a MemoryScene,
    queries: &'a [Query],
    endpoints: &'a [Endpoint],
    options: &'a PlanOptions,
    kernel: &'a KernelGraph,
    petgraph: &'a UnGraph<(), f64>,
}

/// Each in-process peer's measurements.
struct InProcess {
    kernel: Measured,
    flat_search: Measured,
    flat_plan: Measured,
    original_search: Measured,
    petgraph: Measured,
    spade: Measured,
}

impl Graphs<'_> {
    /// Every in-process peer on every query: one warm-up (its cost kept), then `repetitions`
    /// timed answers.
    fn measure(&self, planners: Planners, repetitions: usize) -> Result<InProcess> {
        let Planners {
            mut subsampled,
            mut original,
            mut spade,
        } = planners;
        let (scene, options, endpoints) = (self.scene, self.options, self.endpoints);
        let mut kernel = Kernel::default();
        let mut subsampled_plan = subsampled.clone();
        let mut peers: Vec<Box<dyn FnMut(usize) -> Result<f64> + '_>> = vec![
            Box::new(|i| {
                let (_, _, source, target) = endpoints[i];
                kernel
                    .cost(self.kernel, source, target)
                    .context("kernel: no path")
            }),
            Box::new(|i| {
                let (localized, terminal, _, _) = &endpoints[i];
                Ok(subsampled
                    .plan_from(scene, localized, terminal, options)?
                    .cost_m)
            }),
            Box::new(|i| {
                let query = &self.queries[i];
                Ok(subsampled_plan
                    .plan(scene, query.start, &query.goal, options)?
                    .cost_m)
            }),
            Box::new(|i| {
                let (localized, terminal, _, _) = &endpoints[i];
                Ok(original
                    .plan_from(scene, localized, terminal, options)?
                    .cost_m)
            }),
            Box::new(|i| {
                let (_, _, source, target) = endpoints[i];
                let target = NodeIndex::new(target as usize);
                let scores = petgraph::algo::dijkstra(
                    self.petgraph,
                    NodeIndex::new(source as usize),
                    Some(target),
                    |edge| *edge.weight(),
                );
                scores.get(&target).copied().context("petgraph: no path")
            }),
            Box::new(|i| {
                let query = &self.queries[i];
                Ok(spade.plan(scene, query.start, &query.goal, options)?.cost_m)
            }),
        ];
        let mut runs = take_turns(&mut peers, endpoints.len(), repetitions)?.into_iter();
        let (
            Some(kernel),
            Some(flat_search),
            Some(flat_plan),
            Some(original_search),
            Some(petgraph),
            Some(spade),
        ) = (
            runs.next(),
            runs.next(),
            runs.next(),
            runs.next(),
            runs.next(),
            runs.next(),
        )
        else {
            bail!("a peer has no measurements");
        };
        Ok(InProcess {
            kernel,
            flat_search,
            flat_plan,
            original_search,
            petgraph,
            spade,
        })
    }
}

/// Runs `peers` on queries `0..queries`. They take turns, query by query and repetition by
/// repetition, so that a busy spell of the shared machine lands on all of them alike.
fn take_turns(
    peers: &mut [Box<dyn FnMut(usize) -> Result<f64> + '_>],
    queries: usize,
    repetitions: usize,
) -> Result<Vec<Measured>> {
    let mut runs: Vec<Measured> = peers.iter().map(|_| Measured::new()).collect();
    for query in 0..queries {
        for (peer, run) in peers.iter_mut().zip(&mut runs) {
            run.costs.push(peer(query)?); // warm-up
        }
        for _ in 0..repetitions {
            for (peer, run) in peers.iter_mut().zip(&mut runs) {
                let started = Instant::now();
                let cost = peer(query)?;
                run.samples.push(started.elapsed());
                std::hint::black_box(cost);
            }
        }
    }
    Ok(runs)
}

/// The rows of the peers table, each against the kernel's costs and median of the same run.
struct Table {
    optimum: Vec<f64>,
    kernel_median: Duration,
    rows: Vec<PeerRow>,
}

impl Table {
    fn new(kernel: &Measured) -> Table {
        Table {
            optimum: kernel.costs.clone(),
            kernel_median: median(&kernel.samples).unwrap_or_default(),
            rows: Vec::new(),
        }
    }

    /// A row for `run`; `exact` peers' costs are checked against the optimum.
    fn push(&mut self, peer: String, timed: &str, build_s: f64, run: &Measured, exact: bool) {
        let ratios: Sorted<f64> = run
            .costs
            .iter()
            .zip(&self.optimum)
            .map(|(cost, best)| cost / best.max(f64::MIN_POSITIVE))
            .collect();
        let run_median = median(&run.samples).unwrap_or_default();
        let max_cost_error = run
            .costs
            .iter()
            .zip(&self.optimum)
            .map(|(cost, best)| relative_error(*cost, *best))
            .fold(0.0, f64::max);
        self.rows.push(PeerRow {
            peer,
            timed: timed.to_owned(),
            build_s,
            median_ms: ms(run_median),
            over_kernel: run_median.as_secs_f64()
                / self.kernel_median.as_secs_f64().max(f64::MIN_POSITIVE),
            max_cost_error: if exact { max_cost_error } else { 0.0 },
            median_cost_ratio: ratios.median().unwrap_or(f64::NAN),
            max_cost_ratio: ratios.max().unwrap_or(f64::NAN),
        });
    }
}

/// Runs the Python peers into `table`: (why some or all were skipped, the Python version).
fn python_peers(
    table: &mut Table,
    work: &Path,
    edges: &[(u32, u32, f64)],
    endpoints: &[Endpoint],
    repetitions: usize,
) -> Result<(Option<String>, Option<String>)> {
    let report = match run_python(work, edges, endpoints, repetitions)? {
        Ok(report) => report,
        Err(reason) => {
            eprintln!("peers: Python peers skipped: {reason}");
            return Ok((Some(reason), None));
        }
    };
    for skipped in &report.skipped {
        eprintln!("peers: {} skipped: {}", skipped.name, skipped.reason);
    }
    let skipped = (!report.skipped.is_empty()).then(|| {
        report
            .skipped
            .iter()
            .map(|skipped| format!("{}: {}", skipped.name, skipped.reason))
            .collect::<Vec<_>>()
            .join("; ")
    });
    for peer in report.peers {
        let run = Measured {
            samples: peer
                .samples_s
                .iter()
                .map(|s| Duration::from_secs_f64(s.max(0.0)))
                .collect(),
            costs: peer.costs,
        };
        table.push(
            format!("{} {}", peer.name, peer.version),
            &format!("Python {}; `{}`", report.python, peer.call),
            peer.build_s,
            &run,
            true,
        );
    }
    Ok((skipped, Some(report.python)))
}

/// Writes the edge list and queries and runs `scripts/peers.py`; `Ok(Err(reason))` when Python
/// or the script is not there.
fn run_python(
    work: &Path,
    edges: &[(u32, u32, f64)],
    endpoints: &[Endpoint],
    repetitions: usize,
) -> Result<std::result::Result<PythonReport, String>> {
    let Some(python) = peers_python() else {
        return Ok(Err(
            "no Python venv: run scripts/peers-venv.sh (or set SPADE_PEERS_PYTHON)".to_owned(),
        ));
    };
    let Some(script) = peers_script() else {
        return Ok(Err("scripts/peers.py not found".to_owned()));
    };
    let edges_path = work.join("peers-edges.txt");
    let queries_path = work.join("peers-queries.txt");
    let mut text = String::with_capacity(edges.len() * 24);
    for (tail, head, weight) in edges {
        text.push_str(&format!("{tail} {head} {weight}\n"));
    }
    std::fs::write(&edges_path, text)
        .with_context(|| format!("cannot write {}", edges_path.display()))?;
    let queries: String = endpoints
        .iter()
        .map(|(_, _, source, target)| format!("{source} {target}\n"))
        .collect();
    std::fs::write(&queries_path, queries)
        .with_context(|| format!("cannot write {}", queries_path.display()))?;
    let output = match Command::new(&python)
        .arg(&script)
        .arg(&edges_path)
        .arg(&queries_path)
        .arg(repetitions.to_string())
        .output()
    {
        Ok(output) => output,
        Err(error) => return Ok(Err(format!("cannot run {}: {error}", python.display()))),
    };
    std::fs::remove_file(&edges_path).ok();
    std::fs::remove_file(&queries_path).ok();
    if !output.status.success() {
        bail!(
            "{} {} failed: {}",
            python.display(),
            script.display(),
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let report: PythonReport =
        serde_json::from_slice(&output.stdout).context("peers.py printed no JSON report")?;
    Ok(Ok(report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_exact_peer_agrees_with_the_kernel() {
        let config = CityConfig {
            targets: 30,
            seed: 5,
            extra_edges: 2,
        };
        let work = tempfile::tempdir().expect("temp");
        let report = bench_peers(&config, 2, 1, work.path(), false).expect("peers");
        assert!(report.rows.len() >= 6, "{report:?}");
        for row in &report.rows {
            assert!(row.max_cost_error <= COST_TOLERANCE, "{row:?}");
            assert!(row.median_ms > 0.0, "{row:?}");
        }
        let spade = report.rows.last().expect("spade row");
        assert!(spade.median_cost_ratio >= 1.0 - 1e-9);
    }
}
