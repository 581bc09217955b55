//! The soak's clients: each on a connection of its own, drawing its next call from a fixed mix
//! until the deadline, timing every call, and counting every answer by rpc and code.
//!
//! The mix, per draw: 45 % `Plan` to a random target from a random pose; 3 % `Plan` to a target
//! that does not exist (the deliberate errors: NOT_FOUND); 15 % queries (`GetNode`,
//! `FindByName`, `NodesWithinRadius`, in turn); 10 % a status write (`SetEdgeStatus` Blocked on
//! a pose edge, then Traversable again); 5 % a mapping batch (`ApplyBatch` of 10 pose edges
//! upserted with their cost 1 % up, or back); 7 % an obstacle report (`ReportObstacle` of a
//! 0.1 m box on a pose edge's midpoint, then `ClearRegion` of it); 15 % a navigation
//! (`Navigate`: a goal, up to five robot states along the route, a cancel, the stream closed).
//!
//! Every route must stay possible, so that any error but the deliberate ones is the server's:
//! a client writes only edges of its own levels (level `i` is client `i mod clients`'s), one
//! write at a time, each undone before its next call, and only edges off a level's bridges
//! (an edge whose level still joins its two ends without it). A status write blocks its one
//! edge; an obstacle report (a 0.1 m box for a 0.1 m robot on the edge's midpoint) blocks the
//! edges it meets, which is that edge unless another passes within about 0.2 m of its middle.
//! So a Blocked edge cuts a pose off only in that case, which the runs have not met (a plan
//! would then be answered `NO_VALID_PATH`, counted as an error).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_client::{Client, ClientError, v1};
use spade_model::{Edge, Layer, NodeId, Relation};
use spade_proto::convert::edge_to_wire;
use spade_sim::City;

use v1::navigate_request::Request as In;
use v1::navigate_response::Response as Out;

/// Edges per mapping batch.
const BATCH_EDGES: usize = 10;
/// Robot states sent per navigation.
const NAVIGATION_STEPS: usize = 5;

/// What the clients draw from: the map as generated.
pub(super) struct MapView {
    targets: Vec<String>,
    poses: Vec<(NodeId, [f64; 3])>,
    /// Per client, the pose edges it may write (its levels', off their bridges).
    owned: Vec<Vec<OwnedEdge>>,
    nodes: u64,
}

impl MapView {
    /// The map of `city`, its writable edges shared among `clients`.
    pub(super) fn of(city: &City, clients: usize) -> MapView {
        let node = |id: NodeId| &city.nodes[(id.0 - 1) as usize];
        let mut by_level: BTreeMap<NodeId, Vec<&Edge>> = BTreeMap::new();
        for edge in &city.edges {
            let (src, dst) = (node(edge.src), node(edge.dst));
            if matches!(edge.relation, Relation::Traversable { .. })
                && src.layer() == Layer::Pose
                && dst.layer() == Layer::Pose
                && src.parent == dst.parent
                && let Some(level) = src.parent
            {
                by_level.entry(level).or_default().push(edge);
            }
        }
        let shares = clients.max(1);
        let mut owned = vec![Vec::new(); shares];
        for (index, edges) in by_level.values().enumerate() {
            for &edge in edges {
                if joined_without(edges, edge) {
                    owned[index % shares].push(OwnedEdge {
                        edge: edge.clone(),
                        from: node(edge.src).position,
                        to: node(edge.dst).position,
                    });
                }
            }
        }
        MapView {
            targets: city
                .nodes
                .iter()
                .filter(|node| node.layer() == Layer::Target)
                .map(|node| node.name.clone())
                .collect(),
            poses: city
                .nodes
                .iter()
                .filter(|node| node.layer() == Layer::Pose)
                .map(|node| (node.id, node.position))
                .collect(),
            owned,
            nodes: city.nodes.len() as u64,
        }
    }

    /// The edges client `index` may write.
    fn owned(&self, index: u64) -> &[OwnedEdge] {
        &self.owned[(index as usize) % self.owned.len()]
    }
}

/// Whether `edges` (one level's) join `edge`'s two ends without it.
fn joined_without(edges: &[&Edge], edge: &Edge) -> bool {
    let mut reached = vec![edge.src];
    let mut frontier = vec![edge.src];
    while let Some(at) = frontier.pop() {
        for other in edges.iter().filter(|other| other.id != edge.id) {
            let next = if other.src == at {
                other.dst
            } else if other.dst == at {
                other.src
            } else {
                continue;
            };
            if next == edge.dst {
                return true;
            }
            if !reached.contains(&next) {
                reached.push(next);
                frontier.push(next);
            }
        }
    }
    false
}

/// One client's figures.
#[derive(Debug, Default)]
pub(super) struct ClientLog {
    /// Call times by rpc (its method label, as the server's metrics name it), microseconds.
    pub(super) times_us: BTreeMap<&'static str, Vec<u64>>,
    /// Answers by (rpc, code).
    pub(super) codes: BTreeMap<(&'static str, &'static str), u64>,
    /// The first message of each (rpc, code) that was not OK.
    pub(super) examples: BTreeMap<(&'static str, &'static str), String>,
    /// The deliberate errors that came back as expected.
    pub(super) deliberate: u64,
    /// Navigations run to their cancel.
    pub(super) navigations: u64,
}

impl ClientLog {
    fn record<T>(&mut self, rpc: &'static str, started: Instant, answer: &Result<T, ClientError>) {
        let code = match answer {
            Ok(_) => "OK",
            Err(error) => {
                let code = spade_server::telemetry::code_name(error.code());
                self.examples
                    .entry((rpc, code))
                    .or_insert_with(|| error.to_string());
                code
            }
        };
        *self.codes.entry((rpc, code)).or_default() += 1;
        self.times_us
            .entry(rpc)
            .or_default()
            .push(started.elapsed().as_micros() as u64);
    }
}

/// Client `index` calls the server at `url` until `until`.
///
/// # Errors
/// If it cannot connect.
pub(super) async fn run_client(
    url: String,
    index: u64,
    map: std::sync::Arc<MapView>,
    until: Instant,
) -> Result<ClientLog> {
    let mut client = Client::connect(&url).await?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x50a6 + index);
    let mut log = ClientLog::default();
    let mut raised = false;
    while Instant::now() < until {
        let draw = rng.random_range(0..100);
        match draw {
            0..45 => plan(&mut client, &map, &mut rng, &mut log).await,
            45..48 => deliberate(&mut client, &map, &mut rng, &mut log).await,
            48..63 => query(&mut client, &map, &mut rng, &mut log, draw).await,
            63..73 => status(&mut client, map.owned(index), &mut rng, &mut log).await,
            73..78 => {
                raised = !raised;
                batch(&mut client, map.owned(index), &mut rng, &mut log, raised).await;
            }
            78..85 => obstacle(&mut client, map.owned(index), &mut rng, &mut log).await,
            _ => navigate(&mut client, &map, &mut rng, &mut log).await,
        }
    }
    Ok(log)
}

fn pick<'a, T>(items: &'a [T], rng: &mut ChaCha8Rng) -> &'a T {
    &items[rng.random_range(0..items.len())]
}

fn pose_at(position: [f64; 3]) -> v1::RobotPose {
    let [x, y, z] = position;
    v1::RobotPose {
        position: Some(v1::Vec3 { x, y, z }),
        yaw_rad: 0.0,
    }
}

fn plan_request(start: [f64; 3], goal: String) -> v1::PlanRequest {
    v1::PlanRequest {
        start: Some(pose_at(start)),
        goal,
        ..v1::PlanRequest::default()
    }
}

const PLAN: &str = "spade.v1.Planner/Plan";

async fn plan(client: &mut Client, map: &MapView, rng: &mut ChaCha8Rng, log: &mut ClientLog) {
    let (_, start) = *pick(&map.poses, rng);
    let goal = format!("GoTo {}", pick(&map.targets, rng));
    let started = Instant::now();
    let answer = client.plan_with(plan_request(start, goal)).await;
    log.record(PLAN, started, &answer);
}

/// A plan to a target that does not exist: NOT_FOUND, counted apart.
async fn deliberate(client: &mut Client, map: &MapView, rng: &mut ChaCha8Rng, log: &mut ClientLog) {
    let (_, start) = *pick(&map.poses, rng);
    let started = Instant::now();
    let answer = client
        .plan_with(plan_request(start, "GoTo no-such-target".to_owned()))
        .await;
    if answer
        .as_ref()
        .is_err_and(|error| error.code() == tonic::Code::NotFound)
    {
        log.deliberate += 1;
        log.times_us
            .entry(PLAN)
            .or_default()
            .push(started.elapsed().as_micros() as u64);
        *log.codes
            .entry((PLAN, "NOT_FOUND (deliberate)"))
            .or_default() += 1;
    } else {
        log.record(PLAN, started, &answer);
    }
}

async fn query(
    client: &mut Client,
    map: &MapView,
    rng: &mut ChaCha8Rng,
    log: &mut ClientLog,
    draw: u32,
) {
    let started = Instant::now();
    match draw % 3 {
        0 => {
            let node_id = rng.random_range(1..=map.nodes);
            let answer = client
                .scene_graph
                .get_node(v1::GetNodeRequest { node_id })
                .await
                .map_err(ClientError::from);
            log.record("spade.v1.SceneGraph/GetNode", started, &answer);
        }
        1 => {
            let name = pick(&map.targets, rng).clone();
            let answer = client
                .scene_graph
                .find_by_name(v1::FindByNameRequest { parent_id: 0, name })
                .await
                .map_err(ClientError::from);
            log.record("spade.v1.SceneGraph/FindByName", started, &answer);
        }
        _ => {
            let (_, [x, y, z]) = *pick(&map.poses, rng);
            let answer = client
                .scene_graph
                .nodes_within_radius(v1::NodesWithinRadiusRequest {
                    center: Some(v1::Vec3 { x, y, z }),
                    radius_m: 15.0,
                    layer: 0,
                    limit: 0,
                })
                .await
                .map_err(ClientError::from);
            log.record("spade.v1.SceneGraph/NodesWithinRadius", started, &answer);
        }
    }
}

/// A pose edge one client may write, with its ends' positions.
#[derive(Clone, Debug)]
struct OwnedEdge {
    edge: Edge,
    from: [f64; 3],
    to: [f64; 3],
}

/// A client's writable edges.
type Owned = [OwnedEdge];

async fn status(client: &mut Client, owned: &Owned, rng: &mut ChaCha8Rng, log: &mut ClientLog) {
    if owned.is_empty() {
        return;
    }
    let edge_id = pick(owned, rng).edge.id.0;
    for status in [
        v1::TraversalStatus::Blocked,
        v1::TraversalStatus::Traversable,
    ] {
        let started = Instant::now();
        let answer = client
            .obstructions
            .set_edge_status(v1::SetEdgeStatusRequest {
                edge_id,
                status: status.into(),
                reason: "soak".to_owned(),
            })
            .await
            .map_err(ClientError::from);
        log.record("spade.v1.Obstructions/SetEdgeStatus", started, &answer);
    }
}

/// A mapping batch: edges re-measured 1 % dearer (`raised`), or back to their cost as loaded.
async fn batch(
    client: &mut Client,
    owned: &Owned,
    rng: &mut ChaCha8Rng,
    log: &mut ClientLog,
    raised: bool,
) {
    if owned.is_empty() {
        return;
    }
    let ops = (0..BATCH_EDGES)
        .map(|_| {
            let mut edge = pick(owned, rng).edge.clone();
            if raised && let Relation::Traversable { cost, .. } = &mut edge.relation {
                *cost *= 1.01;
            }
            v1::BatchOp {
                op: Some(v1::batch_op::Op::UpsertEdge(edge_to_wire(&edge))),
            }
        })
        .collect();
    let started = Instant::now();
    let answer = client
        .apply(v1::ApplyBatchRequest {
            session: "soak".to_owned(),
            reason: "re-measured".to_owned(),
            ops,
        })
        .await;
    log.record("spade.v1.SceneGraph/ApplyBatch", started, &answer);
}

/// An obstacle on the midpoint of one of the client's edges, reported then cleared.
async fn obstacle(client: &mut Client, owned: &Owned, rng: &mut ChaCha8Rng, log: &mut ClientLog) {
    if owned.is_empty() {
        return;
    }
    let OwnedEdge { from: a, to: b, .. } = pick(owned, rng);
    let corner = |d: f64| v1::Vec3 {
        x: (a[0] + b[0]) / 2.0 + d,
        y: (a[1] + b[1]) / 2.0 + d,
        z: (a[2] + b[2]) / 2.0 + 0.5 + d,
    };
    let region = v1::Aabb {
        min: Some(corner(-0.05)),
        max: Some(corner(0.05)),
    };
    let started = Instant::now();
    let answer = client
        .obstructions
        .report_obstacle(v1::ReportObstacleRequest {
            obstacle: Some(v1::report_obstacle_request::Obstacle::Box(region)),
            robot_radius_m: 0.1,
            reason: "soak".to_owned(),
        })
        .await
        .map_err(ClientError::from);
    log.record("spade.v1.Obstructions/ReportObstacle", started, &answer);
    let started = Instant::now();
    let answer = client
        .obstructions
        .clear_region(v1::ClearRegionRequest {
            region: Some(region),
            robot_radius_m: 0.1,
            reason: "soak".to_owned(),
        })
        .await
        .map_err(ClientError::from);
    log.record("spade.v1.Obstructions/ClearRegion", started, &answer);
}

const NAVIGATE: &str = "spade.v1.Planner/Navigate";
/// One exchange on a navigation stream: a request and the messages that answer it.
const NAVIGATE_EXCHANGE: &str = "Navigate (one exchange)";

/// A navigation: a goal, robot states at the next poses of the route, a cancel.
async fn navigate(client: &mut Client, map: &MapView, rng: &mut ChaCha8Rng, log: &mut ClientLog) {
    let (_, start) = *pick(&map.poses, rng);
    let goal = format!("GoTo {}", pick(&map.targets, rng));
    let started = Instant::now();
    let opened = client.navigate().await;
    let mut navigator = match opened {
        Ok(navigator) => navigator,
        Err(error) => {
            log.record::<()>(NAVIGATE, started, &Err(error));
            return;
        }
    };
    let mut request = In::Goal(v1::NavigateGoal {
        goal,
        start: Some(pose_at(start)),
        ..v1::NavigateGoal::default()
    });
    let mut local: Vec<v1::RoutePose> = Vec::new();
    for step in 0..=NAVIGATION_STEPS {
        let exchanged = Instant::now();
        let answer = navigator.exchange(request).await;
        let Ok(messages) = &answer else {
            log.record(NAVIGATE, started, &answer);
            return;
        };
        log.record(NAVIGATE_EXCHANGE, exchanged, &answer);
        let mut at = None;
        for message in messages {
            match &message.response {
                Some(Out::Route(update)) => local.clone_from(&update.local),
                Some(Out::Feedback(feedback)) => at = Some(feedback.current_pose_id),
                Some(Out::Result(_) | Out::Rejected(_)) => at = None,
                Some(Out::Event(_) | Out::Durable(_)) | None => {}
            }
        }
        let next = at
            .and_then(|pose| local.iter().position(|p| p.pose_id == pose))
            .and_then(|index| local.get(index + 1));
        request = match next {
            Some(pose) if step < NAVIGATION_STEPS => In::RobotState(v1::RobotPose {
                position: pose.position,
                yaw_rad: 0.0,
            }),
            _ => break,
        };
    }
    let exchanged = Instant::now();
    let cancelled = navigator.exchange(In::Cancel(v1::Cancel {})).await;
    log.record(NAVIGATE_EXCHANGE, exchanged, &cancelled);
    let mut responses = navigator.close();
    let drained = tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            match responses.message().await {
                Ok(Some(_)) => {}
                Ok(None) => return None,
                Err(status) => return Some(status),
            }
        }
    })
    .await;
    let ended = match drained {
        Ok(None) => Ok(()),
        Ok(Some(status)) => Err(ClientError::from(status)),
        Err(_) => Err(ClientError::from(tonic::Status::deadline_exceeded(
            "the navigation stream did not end within 30 s of closing",
        ))),
    };
    log.record(NAVIGATE, started, &ended);
    log.navigations += 1;
}
