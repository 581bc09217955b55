//! The replanning benchmark (`spade-bench --suite replanning`): spade's local-first cascade vs.
//! the global strategy (block the edge, replan the whole route over the flat pose graph) on
//! missions with hidden obstructions, on regular and irregular cities, per city size and mission
//! seed, in one run.
//!
//! Each city is generated once and loaded into a store (durable batches, as `spade
//! generate`). Every (seed, strategy) mission then runs on its own fresh copy of that store,
//! reopened, so both strategies face the same city, goals and obstructions, and every status
//! change is a versioned write to a store as `spade simulate` does it: committed, the route
//! handed to the robot, and the write made durable beside it (both strategies alike).
//!
//! A **replanning event** is a local or a global replan after a pose edge is found blocked (a
//! geometric detour replans nothing and exposes no graph; it is counted and timed separately).
//! Per event the mission records its edges exposed (every plan of the event, failed ones
//! included), the time until its new route was available to the robot (before its write is
//! durable) and until its write was durable, and where the first went: the failed detour search
//! before it (spade), the status write's commit, the plans. The figures are medians over the
//! replanning events of every seed of a size, and their ratios global / spade from the same run.
//!
//! Per mission, the total planning time of each strategy (every event until its route) and
//! their ratio per seed; with the plans that searched and those that reused the rest of the
//! previous route (spade, while nothing was written since).
//!
//! Goals (issue 16): a replanning event at least [`REPLAN_SPEEDUP_GOAL`] times faster than the
//! global strategy's, until the route is available; per mission, spade's planning time at most
//! 1 / [`MISSION_PLANNING_GOAL`] of the global strategy's, at 1,000 and 10,000 targets (the
//! full run's sizes).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_navigation::EventKind;
use spade_sim::{MissionConfig, MissionEvent, MissionReport, Strategy};
use spade_storage::Store;

use crate::files::copy_dir;
use crate::meta::Meta;
use crate::planner::CityKind;
use crate::stats::median;

/// The city seed (the README's `spade generate` default) and its extra edges per traversable
/// edge.
const CITY_SEED: u64 = 1;
const EXTRA_EDGES: u32 = 2;

/// Issue 16's goal: global / spade time per replanning event, until the route is available.
pub const REPLAN_SPEEDUP_GOAL: f64 = 10.0;
/// Issue 16's goal: global / spade total planning time per mission.
pub const MISSION_PLANNING_GOAL: f64 = 3.0;

/// Sizes and missions.
struct Plan {
    targets: Vec<usize>,
    seeds: Vec<u64>,
    goals: usize,
    /// Hidden obstructions per target (one per five: 200 at 1,000 targets).
    obstructions_per_target: f64,
}

impl Plan {
    fn new(quick: bool) -> Plan {
        if quick {
            Plan {
                targets: vec![100],
                seeds: vec![1, 2],
                goals: 3,
                obstructions_per_target: 0.2,
            }
        } else {
            Plan {
                targets: vec![1_000, 10_000],
                seeds: vec![1, 2, 3],
                goals: 5,
                obstructions_per_target: 0.2,
            }
        }
    }
}

/// One mission.
#[derive(Debug, Serialize)]
pub struct MissionRow {
    /// Regular or irregular.
    pub city: &'static str,
    /// Targets in the city.
    pub targets: usize,
    /// The mission's seed (start, goals, obstructions).
    pub seed: u64,
    /// spade or global.
    pub strategy: &'static str,
    /// Goals.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Goals unreachable.
    pub unreachable: usize,
    /// Hidden obstructions placed.
    pub obstructions: usize,
    /// Events per kind.
    pub counts: BTreeMap<&'static str, u64>,
    /// The mission's total planning time: every event until its route was available,
    /// milliseconds.
    pub planning_ms: f64,
    /// Plan events (the start of a goal, each next segment, a plan from off the route).
    pub plans: u64,
    /// Plan events that searched; the others reused the rest of the previous route.
    pub plans_searched: u64,
    /// Median edges exposed per replanning event.
    pub median_edges_exposed_per_replan: Option<u64>,
    /// Median microseconds per replanning event until its route was available.
    pub median_us_per_replan: Option<u64>,
    /// Median microseconds per replanning event until its write was durable.
    pub median_durable_us_per_replan: Option<u64>,
    /// Points of the robot's path inside a true obstruction (must be 0).
    pub collisions: u64,
    /// Blocked edges followed (must be 0).
    pub blocked_traversals: u64,
    /// Wall time of the whole mission (robot simulation included), seconds.
    pub mission_s: f64,
}

/// Medians of one kind of event over every seed of a size.
#[derive(Debug, Default, Serialize)]
pub struct EventStats {
    /// Events.
    pub events: usize,
    /// Median edges exposed.
    pub median_edges_exposed: Option<u64>,
    /// Median wall time until the new route was available to the robot (its status write
    /// committed, not yet durable), microseconds.
    pub median_us: Option<u64>,
    /// Median wall time until the event's status write was durable, from the decision's
    /// start, microseconds (events that wrote).
    pub median_durable_us: Option<u64>,
    /// Median of `median_us`'s times without the status write's commit, microseconds.
    pub median_us_without_write: Option<u64>,
    /// Median time of the failed geometric detour search before the replan, microseconds.
    pub median_detour_us: Option<u64>,
    /// Median time of the status write's commit, microseconds.
    pub median_write_us: Option<u64>,
    /// Median time of the plans (failed ones included), microseconds.
    pub median_plan_us: Option<u64>,
}

/// One strategy over every seed of a size.
#[derive(Debug, Serialize)]
pub struct StrategyRow {
    /// Regular or irregular.
    pub city: &'static str,
    /// Targets in the city.
    pub targets: usize,
    /// spade or global.
    pub strategy: &'static str,
    /// Missions (one per seed).
    pub missions: usize,
    /// Goals over the missions.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Events per kind over the missions: the replans per level (geometric, local, global).
    pub counts: BTreeMap<&'static str, u64>,
    /// Median planning time of all events of a mission, over the missions, milliseconds.
    pub median_planning_ms_per_mission: f64,
    /// Plan events over the missions.
    pub plans: u64,
    /// Of those, the plans that searched (the rest reused the previous route).
    pub plans_searched: u64,
    /// Every replanning event (local and global replans).
    pub replans: EventStats,
    /// Local replans only.
    pub local_replans: EventStats,
    /// Global replans only.
    pub global_replans: EventStats,
    /// Geometric detours (no graph exposed; their time is the detour search).
    pub geometric_detours: EventStats,
}

/// One seed's missions: total planning time of each strategy and their ratio.
#[derive(Debug, Serialize)]
pub struct MissionRatio {
    /// The mission's seed.
    pub seed: u64,
    /// Spade's total planning time, milliseconds.
    pub spade_planning_ms: f64,
    /// The global strategy's, milliseconds.
    pub global_planning_ms: f64,
    /// global / spade; the goal is at least [`MISSION_PLANNING_GOAL`].
    pub ratio: Option<f64>,
}

/// global / spade of one size, from the same run.
#[derive(Debug, Serialize)]
pub struct RatioRow {
    /// Regular or irregular.
    pub city: &'static str,
    /// Targets in the city.
    pub targets: usize,
    /// Median edges exposed per replanning event, global / spade.
    pub edges_exposed_per_replan: Option<f64>,
    /// Median time per replanning event until the new route is available to the robot,
    /// global / spade; the goal is at least [`REPLAN_SPEEDUP_GOAL`].
    pub us_per_replan: Option<f64>,
    /// Whether `us_per_replan` meets [`REPLAN_SPEEDUP_GOAL`].
    pub replan_goal_met: Option<bool>,
    /// Median time per replanning event until its write is durable, global / spade.
    pub durable_us_per_replan: Option<f64>,
    /// `us_per_replan` without the status write's commit.
    pub us_per_replan_without_write: Option<f64>,
    /// Median time of the plans alone per replanning event (no detour search, no write).
    pub plan_us_per_replan: Option<f64>,
    /// Median planning time per mission, global / spade.
    pub planning_ms_per_mission: Option<f64>,
    /// Per seed: each strategy's total planning time and the ratio.
    pub missions: Vec<MissionRatio>,
    /// Whether every seed's mission meets [`MISSION_PLANNING_GOAL`].
    pub mission_goal_met: Option<bool>,
}

/// The suite's JSON document.
#[derive(Debug, Serialize)]
pub struct ReplanningReport {
    /// The run header.
    pub meta: Meta,
    /// Seed of the generated cities.
    pub city_seed: u64,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// Seconds to generate and load each city (`<kind>-<targets>`) into its store.
    pub load_s: BTreeMap<String, f64>,
    /// Every mission.
    pub missions: Vec<MissionRow>,
    /// Per size and strategy, over the seeds.
    pub strategies: Vec<StrategyRow>,
    /// global / spade per size.
    pub ratios: Vec<RatioRow>,
}

/// Runs the suite in `work` and returns its report.
///
/// # Errors
/// If a store cannot be written, copied or opened, or a mission fails.
pub fn run(quick: bool, work: &Path) -> Result<ReplanningReport> {
    let plan = Plan::new(quick);
    let mut report = ReplanningReport {
        meta: Meta::now(quick),
        city_seed: CITY_SEED,
        extra_edges: EXTRA_EDGES,
        load_s: BTreeMap::new(),
        missions: Vec::new(),
        strategies: Vec::new(),
        ratios: Vec::new(),
    };
    for (kind, targets) in CityKind::ALL
        .into_iter()
        .flat_map(|kind| plan.targets.iter().map(move |&targets| (kind, targets)))
    {
        let city = kind.as_str();
        let base = work.join(format!("replanning-{city}-{targets}"));
        let started = Instant::now();
        load(&base, kind, targets)?;
        let load_s = started.elapsed().as_secs_f64();
        eprintln!("replanning: {city} {targets}-target store loaded in {load_s:.1} s");
        report.load_s.insert(format!("{city}-{targets}"), load_s);
        let obstructions = (targets as f64 * plan.obstructions_per_target).round() as usize;
        let mut events: BTreeMap<&'static str, Vec<MissionEvent>> = BTreeMap::new();
        let mut rows: Vec<MissionRow> = Vec::new();
        for &seed in &plan.seeds {
            for strategy in [Strategy::Spade, Strategy::Global] {
                let copy = work.join(format!("replanning-{city}-{targets}-{strategy}-{seed}"));
                let (mission, mission_s) =
                    mission_on_copy(&base, &copy, plan.goals, obstructions, seed, strategy)?;
                let row = mission_row(city, targets, seed, &mission, mission_s);
                eprintln!(
                    "replanning {city} {targets} targets seed {seed} {strategy}: {}/{} reached, {:?}, \
                     median {:?} edges / {:?} us per replan, mission {mission_s:.1} s",
                    row.reached,
                    row.goals,
                    row.counts,
                    row.median_edges_exposed_per_replan,
                    row.median_us_per_replan
                );
                events
                    .entry(strategy.as_str())
                    .or_default()
                    .extend(mission.events);
                rows.push(row);
            }
        }
        let mut by_strategy = Vec::new();
        for strategy in [Strategy::Spade, Strategy::Global] {
            let name = strategy.as_str();
            let own: Vec<&MissionRow> = rows.iter().filter(|row| row.strategy == name).collect();
            let all = events.get(name).map(Vec::as_slice).unwrap_or(&[]);
            by_strategy.push(strategy_row(city, targets, name, &own, all));
        }
        if let [spade, global] = by_strategy.as_slice() {
            let ratios = ratio_row(city, targets, spade, global, &rows);
            eprintln!(
                "replanning {city} {targets} targets, global / spade: {:?} per replan until the route \
                 (goal {REPLAN_SPEEDUP_GOAL}x: {:?}), {:?} until durable; planning per mission \
                 {:?} (goal {MISSION_PLANNING_GOAL}x: {:?})",
                ratios.us_per_replan,
                ratios.replan_goal_met,
                ratios.durable_us_per_replan,
                ratios
                    .missions
                    .iter()
                    .map(|mission| mission.ratio)
                    .collect::<Vec<_>>(),
                ratios.mission_goal_met
            );
            report.ratios.push(ratios);
        }
        report.strategies.extend(by_strategy);
        report.missions.extend(rows);
        std::fs::remove_dir_all(&base)
            .with_context(|| format!("cannot remove {}", base.display()))?;
    }
    Ok(report)
}

/// Generates the city and loads it into a new store at `dir`.
fn load(dir: &Path, kind: CityKind, targets: usize) -> Result<()> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("cannot remove {}", dir.display()))?;
    }
    let city = kind.city_of_seed(targets, CITY_SEED, EXTRA_EDGES);
    let store: Store =
        spade_migrations::open(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
    // As `spade generate` leaves a store: closed, so that its missions' reads write nothing.
    store
        .close()
        .with_context(|| format!("cannot close {}", dir.display()))
}

/// Copies `base` to `copy`, runs one mission on the copy, removes it.
fn mission_on_copy(
    base: &Path,
    copy: &Path,
    goals: usize,
    obstructions: usize,
    seed: u64,
    strategy: Strategy,
) -> Result<(MissionReport, f64)> {
    if copy.exists() {
        std::fs::remove_dir_all(copy)
            .with_context(|| format!("cannot remove {}", copy.display()))?;
    }
    copy_dir(base, copy)?;
    let mut store = spade_migrations::open(copy)
        .with_context(|| format!("cannot open store {}", copy.display()))?;
    let config = MissionConfig::new(goals, obstructions, seed, strategy)?;
    let started = Instant::now();
    let mission = spade_sim::run_mission(&mut store, &config)
        .with_context(|| format!("the {strategy} mission of seed {seed} failed"))?;
    let mission_s = started.elapsed().as_secs_f64();
    drop(store);
    std::fs::remove_dir_all(copy).with_context(|| format!("cannot remove {}", copy.display()))?;
    Ok((mission, mission_s))
}

fn is_replan(kind: &EventKind) -> bool {
    matches!(
        kind,
        EventKind::LocalReplan { .. } | EventKind::GlobalReplan { .. }
    )
}

fn mission_row(
    city: &'static str,
    targets: usize,
    seed: u64,
    mission: &MissionReport,
    mission_s: f64,
) -> MissionRow {
    let summary = mission.summary();
    MissionRow {
        city,
        targets,
        seed,
        strategy: mission.strategy.as_str(),
        goals: summary.goals,
        reached: summary.reached,
        unreachable: summary.unreachable,
        obstructions: mission.obstructions.len(),
        counts: summary.counts,
        planning_ms: summary.planning_micros as f64 / 1e3,
        plans: summary.plans,
        plans_searched: summary.plans_searched,
        median_edges_exposed_per_replan: summary.median_edges_exposed_per_replan,
        median_us_per_replan: summary.median_micros_per_replan,
        median_durable_us_per_replan: median(
            &mission
                .events
                .iter()
                .filter(|event| is_replan(&event.kind))
                .filter_map(|event| event.durable_micros)
                .collect::<Vec<u64>>(),
        ),
        collisions: mission.collisions,
        blocked_traversals: mission.blocked_traversals,
        mission_s,
    }
}

fn event_stats<'a>(events: impl Iterator<Item = &'a MissionEvent>) -> EventStats {
    let events: Vec<&MissionEvent> = events.collect();
    let of = |value: fn(&MissionEvent) -> u64| {
        let values: Vec<u64> = events.iter().map(|event| value(event)).collect();
        median(&values)
    };
    EventStats {
        events: events.len(),
        median_edges_exposed: of(|event| event.edges_exposed),
        median_us: of(|event| event.micros),
        median_durable_us: median(
            &events
                .iter()
                .filter_map(|event| event.durable_micros)
                .collect::<Vec<u64>>(),
        ),
        median_us_without_write: of(|event| event.micros.saturating_sub(event.timing.write_micros)),
        median_detour_us: of(|event| event.timing.detour_micros),
        median_write_us: of(|event| event.timing.write_micros),
        median_plan_us: of(|event| event.timing.plan_micros),
    }
}

fn strategy_row(
    city: &'static str,
    targets: usize,
    strategy: &'static str,
    missions: &[&MissionRow],
    events: &[MissionEvent],
) -> StrategyRow {
    let mut counts: BTreeMap<&'static str, u64> = BTreeMap::new();
    for mission in missions {
        for (kind, count) in &mission.counts {
            *counts.entry(kind).or_default() += count;
        }
    }
    let planning_ms: Vec<f64> = missions.iter().map(|mission| mission.planning_ms).collect();
    let kind_is = |name: &'static str| move |event: &&MissionEvent| event.kind.name() == name;
    StrategyRow {
        city,
        targets,
        strategy,
        missions: missions.len(),
        goals: missions.iter().map(|mission| mission.goals).sum(),
        reached: missions.iter().map(|mission| mission.reached).sum(),
        counts,
        median_planning_ms_per_mission: median(&planning_ms).unwrap_or(0.0),
        plans: missions.iter().map(|mission| mission.plans).sum(),
        plans_searched: missions.iter().map(|mission| mission.plans_searched).sum(),
        replans: event_stats(events.iter().filter(|event| is_replan(&event.kind))),
        local_replans: event_stats(events.iter().filter(kind_is("local-replan"))),
        global_replans: event_stats(events.iter().filter(kind_is("global-replan"))),
        geometric_detours: event_stats(events.iter().filter(kind_is("geometric-detour"))),
    }
}

fn ratio(global: Option<u64>, spade: Option<u64>) -> Option<f64> {
    match (global, spade) {
        (Some(global), Some(spade)) if spade > 0 => Some(global as f64 / spade as f64),
        (Some(_) | None, Some(_) | None) => None,
    }
}

/// Each seed's pair of missions of `missions` (one size), by seed.
fn mission_ratios(missions: &[MissionRow]) -> Vec<MissionRatio> {
    let mut seeds: Vec<u64> = missions.iter().map(|mission| mission.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let planning = |seed: u64, strategy: Strategy| {
        missions
            .iter()
            .find(|mission| mission.seed == seed && mission.strategy == strategy.as_str())
            .map(|mission| mission.planning_ms)
    };
    seeds
        .into_iter()
        .filter_map(|seed| {
            let spade = planning(seed, Strategy::Spade)?;
            let global = planning(seed, Strategy::Global)?;
            Some(MissionRatio {
                seed,
                spade_planning_ms: spade,
                global_planning_ms: global,
                ratio: (spade > 0.0).then(|| global / spade),
            })
        })
        .collect()
}

fn ratio_row(
    city: &'static str,
    targets: usize,
    spade: &StrategyRow,
    global: &StrategyRow,
    missions: &[MissionRow],
) -> RatioRow {
    let us_per_replan = ratio(global.replans.median_us, spade.replans.median_us);
    let missions = mission_ratios(missions);
    let mission_goal_met = (!missions.is_empty()).then(|| {
        missions.iter().all(|mission| {
            mission
                .ratio
                .is_some_and(|ratio| ratio >= MISSION_PLANNING_GOAL)
        })
    });
    RatioRow {
        city,
        targets,
        edges_exposed_per_replan: ratio(
            global.replans.median_edges_exposed,
            spade.replans.median_edges_exposed,
        ),
        us_per_replan,
        replan_goal_met: us_per_replan.map(|ratio| ratio >= REPLAN_SPEEDUP_GOAL),
        durable_us_per_replan: ratio(
            global.replans.median_durable_us,
            spade.replans.median_durable_us,
        ),
        us_per_replan_without_write: ratio(
            global.replans.median_us_without_write,
            spade.replans.median_us_without_write,
        ),
        plan_us_per_replan: ratio(global.replans.median_plan_us, spade.replans.median_plan_us),
        planning_ms_per_mission: (spade.median_planning_ms_per_mission > 0.0)
            .then(|| global.median_planning_ms_per_mission / spade.median_planning_ms_per_mission),
        missions,
        mission_goal_met,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quick_run_compares_both_strategies_on_the_same_missions() {
        let work = tempfile::tempdir().expect("a temporary folder");
        let base = work.path().join("base");
        load(&base, CityKind::Regular, 30).expect("loaded");
        let mut rows = Vec::new();
        let mut events = Vec::new();
        for strategy in [Strategy::Spade, Strategy::Global] {
            let copy = work.path().join(strategy.as_str());
            let (mission, seconds) =
                mission_on_copy(&base, &copy, 3, 20, 2, strategy).expect("the mission runs");
            assert!(!copy.exists(), "the copy is removed");
            events.push(mission.events.clone());
            rows.push(mission_row("regular", 30, 2, &mission, seconds));
        }
        let [spade, global] = rows.as_slice() else {
            panic!("two rows");
        };
        assert_eq!(spade.obstructions, global.obstructions);
        assert_eq!(spade.collisions + global.collisions, 0);
        assert_eq!(spade.blocked_traversals + global.blocked_traversals, 0);
        assert_eq!(global.counts["local-replan"], 0);
        assert_eq!(global.counts["geometric-detour"], 0);
        let spade_row = strategy_row("regular", 30, "spade", &[spade], &events[0]);
        let global_row = strategy_row("regular", 30, "global", &[global], &events[1]);
        assert_eq!(
            spade_row.replans.events,
            spade_row.local_replans.events + spade_row.global_replans.events
        );
        assert!(spade_row.replans.events > 0, "{:?}", spade_row.counts);
        assert!(global_row.replans.events > 0, "{:?}", global_row.counts);
        assert!(spade_row.replans.median_durable_us.is_some());
        assert!(global_row.replans.median_durable_us.is_some());
        assert!(
            spade.plans_searched < spade.plans,
            "spade reuses its route between writes: {spade:?}"
        );
        assert_eq!(global.plans_searched, global.plans);
        let ratios = ratio_row("regular", 30, &spade_row, &global_row, &rows);
        let edges = ratios.edges_exposed_per_replan.expect("a ratio");
        assert!(
            edges > 1.0,
            "the flat graph is larger than a segment's: {edges}"
        );
        assert_eq!(ratios.missions.len(), 1);
        assert_eq!(ratios.missions[0].seed, 2);
        assert!(ratios.replan_goal_met.is_some());
        assert!(ratios.mission_goal_met.is_some());
    }

    #[test]
    fn missions_run_on_an_irregular_city_too() {
        let work = tempfile::tempdir().expect("a temporary folder");
        let base = work.path().join("base");
        load(&base, CityKind::Irregular, 60).expect("loaded");
        for strategy in [Strategy::Spade, Strategy::Global] {
            let copy = work.path().join(strategy.as_str());
            let (mission, seconds) =
                mission_on_copy(&base, &copy, 3, 12, 4, strategy).expect("the mission runs");
            let row = mission_row("irregular", 60, 4, &mission, seconds);
            assert_eq!(row.collisions + row.blocked_traversals, 0, "{row:?}");
            assert_eq!(row.reached + row.unreachable, row.goals, "{row:?}");
        }
    }
}
