//! `spade demo`: the whole product in one command.
//!
//! 1. Generates a city into an embedded store (a temporary folder unless `--db`).
//! 2. Starts the gRPC server in-process on a free loopback port.
//! 3. Drives a simulated robot's inspection mission over gRPC: one `Navigate` stream, a goal per
//!    target to inspect, the robot following the waypoints the server sends and reporting the
//!    hidden obstructions it perceives within sensor range; the server repairs the route (detour,
//!    local replan, global replan). Every event is printed as it happens.
//! 4. Prints a summary and writes an SVG of the city, the route travelled, the obstructions and
//!    where the server replanned.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_client::{Client, Navigator, v1};
use spade_model::NodeId;
use spade_planner::PoseIndex;
use spade_sim::{City, CityConfig, HiddenObstruction, SimRobot, place_obstructions};
use v1::navigate_request::Request as In;
use v1::navigate_response::Response as Out;

use crate::ingest::{DEFAULT_BATCH_RECORDS, load_city};

mod draw;

/// What the demo does.
#[derive(Clone, Debug)]
pub struct DemoConfig {
    /// The SVG to write.
    pub out: PathBuf,
    /// Targets of the city.
    pub targets: usize,
    /// Targets to inspect.
    pub goals: usize,
    /// Hidden obstructions.
    pub obstructions: usize,
    /// Seed of everything.
    pub seed: u64,
    /// The store's folder (a temporary one if `None`).
    pub db: Option<PathBuf>,
}

const SPEED_M_S: f64 = 1.5;
const STEP_S: f64 = 0.5;
const SENSOR_RANGE_M: f64 = 12.0;
/// Time steps per goal before the demo gives the goal up.
const MAX_STEPS_PER_GOAL: u64 = 50_000;

/// Where something happened on the way, for the drawing.
#[derive(Clone, Debug)]
struct Marker {
    position_m: [f64; 3],
    kind: v1::EventKind,
}

/// What the mission did.
#[derive(Debug, Default)]
struct Mission {
    trajectory_m: Vec<[f64; 3]>,
    markers: Vec<Marker>,
    perceived: BTreeSet<usize>,
    events: BTreeMap<&'static str, u64>,
    replan_edges: Vec<u64>,
    planning_micros: u64,
    reached: usize,
    unreachable: usize,
    distance_m: f64,
    goal_targets: Vec<NodeId>,
}

fn event_name(kind: v1::EventKind) -> &'static str {
    match kind {
        v1::EventKind::Unspecified => "unspecified",
        v1::EventKind::Plan => "plan",
        v1::EventKind::GeometricDetour => "geometric-detour",
        v1::EventKind::LocalReplan => "local-replan",
        v1::EventKind::GlobalReplan => "global-replan",
        v1::EventKind::Reached => "reached",
        v1::EventKind::Unreachable => "unreachable",
    }
}

/// Runs the demo.
///
/// # Errors
/// A store folder that already holds a map, a server that fails, a stream that breaks, an SVG
/// that cannot be written.
pub fn run(config: &DemoConfig) -> Result<()> {
    if config.targets < 2 {
        bail!("--targets must be at least 2");
    }
    let started = Instant::now();
    let temporary = tempfile::tempdir().context("cannot create a temporary folder")?;
    let db = config
        .db
        .clone()
        .unwrap_or_else(|| temporary.path().join("spade-demo-city"));

    eprintln!(
        "[1/4] generating a city of {} targets (seed {})",
        config.targets, config.seed
    );
    let city = City::generate(&CityConfig {
        targets: config.targets,
        seed: config.seed,
        extra_edges: 2,
    });
    let (obstructions, goals, start_m) = {
        let store = spade_migrations::open(&db)
            .with_context(|| format!("cannot open store {}", db.display()))?;
        if store.revision()? > 0 {
            bail!(
                "store {} already holds a map; give an empty folder",
                db.display()
            );
        }
        let report = load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
        eprintln!(
            "      {}: {} records ingested durably in {:.1} s into {}",
            city.counts(),
            report.records,
            report.seconds,
            db.display()
        );
        let index = PoseIndex::build(&store)?;
        let obstructions = place_obstructions(&store, &index, config.obstructions, config.seed)?;
        let (goals, start_m) = pick_goals(&index, config.goals, config.seed)?;
        (obstructions, goals, start_m)
        // The store closes here: the server opens it.
    };

    eprintln!("[2/4] starting the gRPC server in-process on a free loopback port");
    let runtime = crate::remote::runtime()?;
    let mission = runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server_config = spade_server::Config {
            addr,
            ..spade_server::Config::new(&db)
        };
        let server = tokio::spawn(spade_server::serve(server_config, listener, async {
            let _ = stopped.await;
        }));
        let mut client = Client::connect(&format!("http://{addr}")).await?;
        let stats = client.stats().await?;
        eprintln!(
            "      serving on {addr}: {} targets, {} poses, revision {}",
            stats.targets, stats.poses, stats.revision
        );
        eprintln!(
            "[3/4] inspecting {} targets with {} hidden obstructions (sensor range {SENSOR_RANGE_M} m)",
            goals.len(),
            obstructions.len()
        );
        let mission = drive(&mut client, &goals, &obstructions, start_m).await;
        let _ = stop.send(());
        server.await.context("the server task failed")??;
        mission
    })?;

    eprintln!("[4/4] drawing the city and the route travelled");
    let svg = draw::draw(&city, &mission, &obstructions);
    std::fs::write(&config.out, svg)
        .with_context(|| format!("cannot write {}", config.out.display()))?;
    print_summary(&mission, &obstructions, started);
    let shown = std::fs::canonicalize(&config.out).unwrap_or_else(|_| config.out.clone());
    println!("SVG of the mission: {}", shown.display());
    Ok(())
}

/// `goals` seeded targets in order (each another than the last), and the start: the first pose
/// of a seeded target's transition level.
fn pick_goals(index: &PoseIndex, goals: usize, seed: u64) -> Result<(Vec<NodeId>, [f64; 3])> {
    let targets: Vec<NodeId> = index.target_ids();
    if targets.len() < 2 {
        bail!("the city has fewer than two targets");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pick = || targets.get(rng.random_range(0..targets.len())).copied();
    let start = pick().unwrap_or(NodeId(1));
    let start_m = index
        .target(start)
        .and_then(|target| target.transition_level)
        .and_then(|level| index.level(level))
        .and_then(|level| level.poses.first())
        .and_then(|pose| index.pose(*pose))
        .map(|pose| pose.position)
        .context("the start target has no pose")?;
    let mut chosen = Vec::with_capacity(goals);
    let mut last = start;
    while chosen.len() < goals {
        let Some(goal) = pick() else { break };
        if goal != last {
            chosen.push(goal);
            last = goal;
        }
    }
    Ok((chosen, start_m))
}

/// Sends one request and takes in the messages it caused ([`Navigator::exchange`]). Answers
/// whether the goal ended.
async fn exchange(
    navigator: &mut Navigator,
    request: In,
    mission: &mut Mission,
    robot_m: [f64; 3],
    local: &mut Vec<v1::RoutePose>,
    waypoints: &mut Vec<[f64; 3]>,
    current_pose: &mut u64,
) -> Result<bool> {
    let mut ended = false;
    for message in navigator.exchange(request).await? {
        match message.response {
            Some(Out::Event(event)) => {
                let kind = event.kind();
                let name = event_name(kind);
                *mission.events.entry(name).or_default() += 1;
                mission.planning_micros += event.micros;
                if matches!(
                    kind,
                    v1::EventKind::LocalReplan | v1::EventKind::GlobalReplan
                ) {
                    mission.replan_edges.push(event.edges_exposed);
                }
                if kind != v1::EventKind::Plan {
                    mission.markers.push(Marker {
                        position_m: robot_m,
                        kind,
                    });
                }
                eprintln!(
                    "      goal {} event {:>3} {:<16} edges exposed {:>7}  {:>7} µs  at ({:.0}, {:.0})",
                    message.goal_seq,
                    event.step,
                    name,
                    event.edges_exposed,
                    event.micros,
                    robot_m[0],
                    robot_m[1]
                );
            }
            Some(Out::Route(update)) => {
                *local = update.local;
                *waypoints = update
                    .waypoints
                    .iter()
                    .map(|point| [point.x, point.y, point.z])
                    .collect();
                if let Some(first) = local.first() {
                    *current_pose = first.pose_id;
                }
            }
            Some(Out::Feedback(feedback)) => *current_pose = feedback.current_pose_id,
            Some(Out::Result(result)) => {
                match result.code() {
                    v1::ResultCode::Reached => mission.reached += 1,
                    v1::ResultCode::Unspecified
                    | v1::ResultCode::Unreachable
                    | v1::ResultCode::Canceled
                    | v1::ResultCode::Preempted
                    | v1::ResultCode::Failed => mission.unreachable += 1,
                }
                let code = result.code().as_str_name();
                let why = result
                    .failure
                    .map(|failure| failure.message)
                    .unwrap_or_default();
                eprintln!("      goal {} ended: {code} {why}", message.goal_seq);
                ended = true;
            }
            Some(Out::Rejected(rejected)) => {
                let why = rejected
                    .failure
                    .map(|failure| failure.message)
                    .unwrap_or_default();
                bail!("the server rejected a request: {why}");
            }
            Some(Out::Durable(_)) | None => {}
        }
    }
    Ok(ended)
}

fn wire(point: [f64; 3]) -> v1::Vec3 {
    let [x, y, z] = point;
    v1::Vec3 { x, y, z }
}

async fn drive(
    client: &mut Client,
    goals: &[NodeId],
    obstructions: &[HiddenObstruction],
    start_m: [f64; 3],
) -> Result<Mission> {
    let mut mission = Mission {
        goal_targets: goals.to_vec(),
        ..Mission::default()
    };
    let mut navigator = client.navigate().await?;
    let mut robot = SimRobot::new(start_m, SPEED_M_S, STEP_S)?;
    mission.trajectory_m.push(start_m);
    for goal in goals {
        let mut local = Vec::new();
        let mut waypoints = Vec::new();
        let mut current_pose = 0;
        let mut following: Vec<[f64; 3]> = Vec::new();
        let mut seen: BTreeSet<usize> = BTreeSet::new();
        let request = In::Goal(v1::NavigateGoal {
            goal: format!("GoTo #{goal}"),
            start: Some(v1::RobotPose {
                position: Some(wire(robot.position_m())),
                yaw_rad: 0.0,
            }),
            speed_m_per_s: SPEED_M_S,
            ..v1::NavigateGoal::default()
        });
        let robot_m = robot.position_m();
        let mut ended = exchange(
            &mut navigator,
            request,
            &mut mission,
            robot_m,
            &mut local,
            &mut waypoints,
            &mut current_pose,
        )
        .await?;
        robot.anchor();
        let mut steps = 0;
        while !ended {
            if steps >= MAX_STEPS_PER_GOAL {
                bail!("goal #{goal}: no result after {MAX_STEPS_PER_GOAL} steps");
            }
            steps += 1;
            if waypoints != following {
                robot.follow(&waypoints);
                following.clone_from(&waypoints);
            }
            let at = local.iter().position(|pose| pose.pose_id == current_pose);
            let next = at.and_then(|at| local.get(at + 1)).cloned();
            let stop = next
                .as_ref()
                .and_then(|pose| pose.position)
                .map(|point| [point.x, point.y, point.z]);
            let before = robot.position_m();
            robot.step(stop);
            let now = robot.position_m();
            mission.distance_m += spade_sim::robot::distance_m(before, now);
            mission.trajectory_m.push(now);
            let arrived = stop.is_some_and(|stop| spade_sim::robot::distance_m(stop, now) < 1e-6);
            let localise = if let (Some(stop), true) = (stop, arrived) {
                Some(stop)
            } else if stop.is_none() || robot.is_idle() {
                Some(now)
            } else {
                None
            };
            if let Some(point) = localise {
                let request = In::RobotState(v1::RobotPose {
                    position: Some(wire(point)),
                    yaw_rad: 0.0,
                });
                ended = exchange(
                    &mut navigator,
                    request,
                    &mut mission,
                    now,
                    &mut local,
                    &mut waypoints,
                    &mut current_pose,
                )
                .await?;
                robot.anchor();
                seen.clear();
            }
            for (slot, obstruction) in obstructions.iter().enumerate() {
                if ended {
                    break;
                }
                if seen.contains(&slot) || obstruction.distance_m(now) > SENSOR_RANGE_M {
                    continue;
                }
                seen.insert(slot);
                mission.perceived.insert(slot);
                let request = In::Obstruction(v1::ObstructionReport {
                    obstruction: Some(v1::obstruction_report::Obstruction::Box(v1::Aabb {
                        min: Some(wire(obstruction.min_m)),
                        max: Some(wire(obstruction.max_m)),
                    })),
                });
                ended = exchange(
                    &mut navigator,
                    request,
                    &mut mission,
                    now,
                    &mut local,
                    &mut waypoints,
                    &mut current_pose,
                )
                .await?;
            }
        }
    }
    Ok(mission)
}

fn print_summary(mission: &Mission, obstructions: &[HiddenObstruction], started: Instant) {
    let mut replans = mission.replan_edges.clone();
    replans.sort_unstable();
    let median = replans.get(replans.len() / 2).copied().unwrap_or(0);
    println!();
    println!("SPADE demo summary");
    println!(
        "  goals            {} reached, {} unreachable, of {}",
        mission.reached,
        mission.unreachable,
        mission.goal_targets.len()
    );
    println!(
        "  obstructions     {} hidden, {} perceived",
        obstructions.len(),
        mission.perceived.len()
    );
    let count = |name: &str| mission.events.get(name).copied().unwrap_or(0);
    println!(
        "  events           {} plans, {} geometric detours, {} local replans, {} global replans",
        count("plan"),
        count("geometric-detour"),
        count("local-replan"),
        count("global-replan")
    );
    println!(
        "  planning         {:.1} ms in all; median replan exposed {median} edges",
        mission.planning_micros as f64 / 1000.0
    );
    println!(
        "  driven           {:.0} m in {} steps of {STEP_S} s",
        mission.distance_m,
        mission.trajectory_m.len().saturating_sub(1)
    );
    println!(
        "  wall time        {:.1} s",
        started.elapsed().as_secs_f64()
    );
}
