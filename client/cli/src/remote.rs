//! The subcommands that talk to a server (`--addr`, with TLS and a token as [`Connect`] says).
//!
//! Remote answers are printed as one JSON document (`navigate`: one JSON line per message), the
//! wire messages as the protos define them.

use std::future::Future;
use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use spade_client::{Client, ConnectOptions, v1};

use crate::args::Connect;

/// A server to talk to: its address and how to reach it.
#[derive(Debug, Clone)]
pub struct Remote {
    /// `host:port`, `http://...` or `https://...`.
    pub addr: String,
    /// TLS and the token.
    pub options: ConnectOptions,
}

fn read_pem(what: &str, path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

impl Connect {
    /// The server at `addr`, reached as these flags say.
    ///
    /// # Errors
    /// A certificate or key file that cannot be read.
    pub fn remote(&self, addr: String) -> Result<Remote> {
        let mut options = ConnectOptions::default();
        if let Some(token) = &self.token {
            options = options.with_token(token.clone());
        }
        if let Some(ca) = &self.tls_ca {
            options = options.with_tls_ca(read_pem("--tls-ca", ca)?);
        }
        if let Some(domain) = &self.tls_domain {
            options = options.with_tls_domain(domain.clone());
        }
        if let (Some(cert), Some(key)) = (&self.tls_client_cert, &self.tls_client_key) {
            options = options.with_client_identity(
                read_pem("--tls-client-cert", cert)?,
                read_pem("--tls-client-key", key)?,
            );
        }
        Ok(Remote { addr, options })
    }
}

/// A runtime for one command.
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

pub(crate) fn block_on<T>(work: impl Future<Output = Result<T>>) -> Result<T> {
    runtime()?.block_on(work)
}

fn print_json<T: Serialize>(value: &T) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

async fn connect(remote: &Remote) -> Result<Client> {
    Ok(Client::connect_with(&remote.addr, &remote.options).await?)
}

/// A robot pose from `[x, y, z, yaw]`.
pub fn robot_pose(start: [f64; 4]) -> v1::RobotPose {
    let [x, y, z, yaw_rad] = start;
    v1::RobotPose {
        position: Some(v1::Vec3 { x, y, z }),
        yaw_rad,
    }
}

/// An axis-aligned box from `min_x,min_y,min_z,max_x,max_y,max_z`.
pub fn parse_box(text: &str) -> Result<v1::Aabb, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|part| part.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?} is not six numbers min_x,min_y,min_z,max_x,max_y,max_z"))?;
    let [min_x, min_y, min_z, max_x, max_y, max_z] = values[..] else {
        return Err(format!(
            "{text:?} is not six numbers min_x,min_y,min_z,max_x,max_y,max_z"
        ));
    };
    Ok(v1::Aabb {
        min: Some(v1::Vec3 {
            x: min_x,
            y: min_y,
            z: min_z,
        }),
        max: Some(v1::Vec3 {
            x: max_x,
            y: max_y,
            z: max_z,
        }),
    })
}

/// `spade plan --addr`.
///
/// # Errors
/// The server's refusal, with the typed failure's reason.
pub fn plan(remote: &Remote, request: v1::PlanRequest, json: bool) -> Result<()> {
    block_on(async move {
        let mut client = connect(remote).await?;
        let response = client.plan_with(request).await?;
        if json {
            return print_json(&response);
        }
        let route = response.route.unwrap_or_default();
        let targets = route
            .global_route
            .as_ref()
            .map_or(0, |global| global.target_ids.len());
        // Consecutive segments share the pose where one ends and the next starts.
        let poses: usize = route
            .segments
            .iter()
            .map(|segment| segment.poses.len().saturating_sub(1))
            .sum::<usize>()
            + 1;
        let stats = route.stats.unwrap_or_default();
        println!(
            "route over {targets} targets, {poses} poses, cost {:.1} m (revision {}); {} edges \
             exposed, {} µs in the server",
            route.cost_m, response.revision, stats.edges_exposed, stats.micros
        );
        Ok(())
    })
}

/// `spade stats --addr`.
///
/// # Errors
/// The server's refusal.
pub fn stats(remote: &Remote) -> Result<()> {
    block_on(async move { print_json(&connect(remote).await?.stats().await?) })
}

/// `spade import --addr`: the file sent to the server in chunks as it is read (`Store.Import`);
/// prints the server's answer.
///
/// # Errors
/// A file that cannot be opened or read; the server's refusal.
pub fn import(remote: &Remote, file: &std::path::Path, session: Option<&str>) -> Result<()> {
    let reader = std::fs::File::open(file)
        .map_err(|error| anyhow::anyhow!("cannot open {}: {error}", file.display()))?;
    let session = crate::interop::import_session(file, session);
    block_on(async move {
        let response = connect(remote)
            .await?
            .import("spark-dsg", &session, reader)
            .await?;
        print_json(&response)
    })
}

/// `spade obstruct --addr`: an obstacle box (the edges it meets become Blocked), or one edge
/// marked Blocked.
///
/// # Errors
/// The server's refusal.
pub fn obstruct(
    remote: &Remote,
    aabb: Option<v1::Aabb>,
    edge: Option<u64>,
    radius_m: f64,
    reason: &str,
) -> Result<()> {
    change_status(
        remote,
        aabb,
        edge,
        radius_m,
        reason,
        v1::TraversalStatus::Blocked,
    )
}

/// `spade clear --addr`: a region seen free (the Blocked edges crossing it become Traversable),
/// or one edge set Traversable.
///
/// # Errors
/// The server's refusal.
pub fn clear(
    remote: &Remote,
    aabb: Option<v1::Aabb>,
    edge: Option<u64>,
    radius_m: f64,
    reason: &str,
) -> Result<()> {
    change_status(
        remote,
        aabb,
        edge,
        radius_m,
        reason,
        v1::TraversalStatus::Traversable,
    )
}

/// Sets `status` on one edge, or on the edges a box meets (ReportObstacle for Blocked,
/// ClearRegion for Traversable), and prints the change.
fn change_status(
    remote: &Remote,
    aabb: Option<v1::Aabb>,
    edge: Option<u64>,
    radius_m: f64,
    reason: &str,
    status: v1::TraversalStatus,
) -> Result<()> {
    block_on(async move {
        let mut client = connect(remote).await?;
        let reason = reason.to_owned();
        let change = match (aabb, edge, status) {
            (Some(aabb), None, v1::TraversalStatus::Blocked) => {
                let request = v1::ReportObstacleRequest {
                    obstacle: Some(v1::report_obstacle_request::Obstacle::Box(aabb)),
                    robot_radius_m: radius_m,
                    reason,
                };
                client.obstructions.report_obstacle(request).await
            }
            (Some(aabb), None, _) => {
                let request = v1::ClearRegionRequest {
                    region: Some(aabb),
                    robot_radius_m: radius_m,
                    reason,
                };
                client.obstructions.clear_region(request).await
            }
            (None, Some(edge_id), _) => {
                let request = v1::SetEdgeStatusRequest {
                    edge_id,
                    status: status.into(),
                    reason,
                };
                client.obstructions.set_edge_status(request).await
            }
            (Some(_), Some(_), _) | (None, None, _) => {
                bail!("give exactly one of --box or --edge")
            }
        };
        let change = change.map_err(spade_client::ClientError::from)?;
        print_json(&change.into_inner())
    })
}

/// `spade subsample --addr`: a scope's projection for one task mode.
///
/// # Errors
/// The server's refusal.
pub fn subsample(
    remote: &Remote,
    scope: spade_model::Scope,
    mode: spade_model::TaskMode,
) -> Result<()> {
    let scope = spade_proto::convert::scope_to_wire(scope);
    let mode = spade_proto::convert::mode_to_wire(mode);
    block_on(async move {
        let mut client = connect(remote).await?;
        let mut stream = client
            .tasks
            .subsample(v1::SubsampleRequest {
                scope: Some(scope),
                mode: mode.into(),
                chunk_edges: 0,
            })
            .await
            .map_err(spade_client::ClientError::from)?
            .into_inner();
        let mut edges = Vec::new();
        let mut revision = 0;
        let mut entries_read = 0;
        while let Some(chunk) = stream
            .message()
            .await
            .map_err(spade_client::ClientError::from)?
        {
            revision = chunk.revision;
            entries_read = chunk.entries_read;
            edges.extend(chunk.edges);
        }
        #[derive(Serialize)]
        struct Subgraph {
            revision: u64,
            entries_read: u64,
            edges: Vec<v1::Edge>,
        }
        print_json(&Subgraph {
            revision,
            entries_read,
            edges,
        })
    })
}

/// `spade navigate --addr`: navigates to a goal with a robot that walks the route pose by pose
/// (reporting each pose it reaches), printing every message of the stream as a JSON line.
///
/// # Errors
/// The server's refusal, or a stream that breaks.
pub fn navigate(remote: &Remote, start: [f64; 4], goal: &str, max_messages: usize) -> Result<()> {
    use v1::navigate_request::Request as In;
    use v1::navigate_response::Response as Out;
    block_on(async move {
        let mut client = connect(remote).await?;
        let mut navigator = client.navigate().await?;
        let mut answer = navigator
            .exchange(In::Goal(v1::NavigateGoal {
                goal: goal.to_owned(),
                start: Some(robot_pose(start)),
                ..v1::NavigateGoal::default()
            }))
            .await?;
        let mut local: Vec<v1::RoutePose> = Vec::new();
        let mut printed = 0;
        while printed < max_messages {
            let mut current_pose = None;
            for message in &answer {
                println!("{}", serde_json::to_string(message)?);
                printed += 1;
                match &message.response {
                    Some(Out::Route(update)) => local.clone_from(&update.local),
                    Some(Out::Result(_)) => return Ok(()),
                    Some(Out::Feedback(feedback)) => current_pose = Some(feedback.current_pose_id),
                    Some(Out::Rejected(rejected)) => {
                        let reason = rejected.failure.as_ref().map_or("", |f| f.message.as_str());
                        bail!("the server rejected a request: {reason}");
                    }
                    Some(Out::Event(_) | Out::Durable(_)) | None => {}
                }
            }
            // The robot walks on to the pose after the one it is at.
            let at = current_pose.and_then(|pose| local.iter().position(|p| p.pose_id == pose));
            let Some(pose) = at.and_then(|at| local.get(at + 1)) else {
                bail!("the route has no next pose and the goal has not ended");
            };
            answer = navigator
                .exchange(In::RobotState(v1::RobotPose {
                    position: pose.position,
                    yaw_rad: 0.0,
                }))
                .await?;
        }
        bail!("no result after {max_messages} messages")
    })
}
