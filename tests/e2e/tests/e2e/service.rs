//! The service as a client sees it: health, reflection, ingest and plan, concurrency,
//! subsample, shutdown.

use std::time::Duration;

use spade_client::v1;
use spade_server::Limits;
use tonic_health::pb::{HealthCheckRequest, health_check_response::ServingStatus, health_client};

use crate::support::{Server, city, ingest, pose, target_names, target_start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_is_serving_for_the_server_and_every_service() {
    let server = Server::start(Limits::default()).await;
    let channel = tonic::transport::Endpoint::from_shared(server.url())
        .expect("url")
        .connect()
        .await
        .expect("connect");
    let mut health = health_client::HealthClient::new(channel);
    for service in [
        "",
        "spade.v1.SceneGraph",
        "spade.v1.Planner",
        "spade.v1.Obstructions",
        "spade.v1.Tasks",
        "spade.v1.Store",
    ] {
        let answer = health
            .check(HealthCheckRequest {
                service: service.to_owned(),
            })
            .await
            .expect("health answers")
            .into_inner();
        assert_eq!(
            answer.status(),
            ServingStatus::Serving,
            "service {service:?}"
        );
    }
    server.stop().await;
}

/// The services a reflection client of either version lists.
const REFLECTED: [&str; 8] = [
    "grpc.health.v1.Health",
    "grpc.reflection.v1.ServerReflection",
    "grpc.reflection.v1alpha.ServerReflection",
    "spade.v1.Obstructions",
    "spade.v1.Planner",
    "spade.v1.SceneGraph",
    "spade.v1.Store",
    "spade.v1.Tasks",
];

/// The services `grpc.reflection.v1` lists.
async fn listed_by_v1(channel: tonic::transport::Channel) -> Vec<String> {
    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let answer = ServerReflectionClient::new(channel)
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .expect("reflection v1 answers")
        .into_inner()
        .message()
        .await
        .expect("a reflection answer")
        .expect("not empty");
    let Some(MessageResponse::ListServicesResponse(list)) = answer.message_response else {
        panic!("not a service list: {answer:?}");
    };
    let mut names: Vec<String> = list
        .service
        .into_iter()
        .map(|service| service.name)
        .collect();
    names.sort();
    names
}

/// The services `grpc.reflection.v1alpha` (grpcurl 1.8, Python's grpcio-reflection) lists.
async fn listed_by_v1alpha(channel: tonic::transport::Channel) -> Vec<String> {
    use tonic_reflection::pb::v1alpha::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let answer = ServerReflectionClient::new(channel)
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .expect("reflection v1alpha answers")
        .into_inner()
        .message()
        .await
        .expect("a reflection answer")
        .expect("not empty");
    let Some(MessageResponse::ListServicesResponse(list)) = answer.message_response else {
        panic!("not a service list: {answer:?}");
    };
    let mut names: Vec<String> = list
        .service
        .into_iter()
        .map(|service| service.name)
        .collect();
    names.sort();
    names
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reflection_v1_and_v1alpha_list_every_service() {
    let server = Server::start(Limits::default()).await;
    let channel = tonic::transport::Endpoint::from_shared(server.url())
        .expect("url")
        .connect()
        .await
        .expect("connect");
    assert_eq!(listed_by_v1(channel.clone()).await, REFLECTED);
    assert_eq!(listed_by_v1alpha(channel).await, REFLECTED);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_city_ingested_over_grpc_is_planned_on_and_survives_a_restart() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(12);
    let revision = ingest(&mut client, &city).await;
    let stats = client.stats().await.expect("stats");
    assert_eq!(stats.revision, revision);
    assert_eq!(stats.targets, 12);
    assert_eq!(
        stats.poses,
        city.counts().nodes_in(spade_model::Layer::Pose) as u64
    );

    let names = target_names(&city);
    let (first, last) = (&names[0], &names[names.len() - 1]);
    let start = target_start(&mut client, first).await;
    let route = client
        .plan(pose(start), &format!("GoTo {last}"))
        .await
        .expect("a route");
    let global = route.global_route.clone().expect("a global route");
    assert!(global.target_ids.len() >= 2, "{global:?}");
    assert_eq!(
        route.terminal_target_id,
        *global.target_ids.last().expect("a target")
    );
    assert!(route.cost_m > 0.0);
    // The route is a chain of poses joined by the edges it names.
    let poses: Vec<&v1::RoutePose> = route.segments.iter().flat_map(|s| &s.poses).collect();
    for pair in poses.windows(2) {
        let [from, to] = pair else { continue };
        if from.pose_id == to.pose_id {
            continue;
        }
        let edge = client
            .scene_graph
            .get_edge(v1::GetEdgeRequest {
                edge_id: to.via_edge_id,
            })
            .await
            .expect("the edge of the route exists")
            .into_inner();
        let ends = [edge.src_id, edge.dst_id];
        assert!(
            ends.contains(&from.pose_id) && ends.contains(&to.pose_id),
            "{edge:?}"
        );
    }

    // Graceful shutdown flushes; a new server over the same folder has the same map.
    let db = server.stop().await;
    let server = Server::start_at(db, Limits::default()).await;
    let mut client = server.client().await;
    let after = client.stats().await.expect("stats after restart");
    assert_eq!(after.revision, revision);
    let again = client
        .plan(pose(start), &format!("GoTo {last}"))
        .await
        .expect("a route after restart");
    assert_eq!(again.segments, route.segments);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn thirty_two_clients_plan_correctly_while_another_writes() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(16);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let goal = format!("GoTo {}", names[names.len() - 1]);
    let expected = client.plan(pose(start), &goal).await.expect("a route");
    let pose_ids: Vec<u64> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == spade_model::Layer::Pose)
        .map(|node| node.id.0)
        .collect();
    let next_id = city.nodes.len() as u64 + city.edges.len() as u64 + 1_000;

    // The writer adds features under poses (new nodes: every plan after a batch runs on a
    // rebuilt index) without touching what routes are made of.
    let writer = {
        let mut client = server.client().await;
        let pose_ids = pose_ids.clone();
        tokio::spawn(async move {
            for batch in 0..20u64 {
                let ops = (0..50u64)
                    .map(|slot| {
                        let id = next_id + batch * 50 + slot;
                        let parent = pose_ids[(id as usize) % pose_ids.len()];
                        v1::BatchOp {
                            op: Some(v1::batch_op::Op::UpsertNode(v1::Node {
                                id,
                                parent_id: parent,
                                name: format!("added-{id}"),
                                semantic_class: "sticker".to_owned(),
                                position: Some(v1::Vec3 {
                                    x: 0.0,
                                    y: 0.0,
                                    z: 0.0,
                                }),
                                fields: Some(v1::node::Fields::Feature(v1::FeatureFields {})),
                                attributes: Default::default(),
                            })),
                        }
                    })
                    .collect();
                client
                    .apply(v1::ApplyBatchRequest {
                        session: "writer".to_owned(),
                        reason: String::new(),
                        ops,
                    })
                    .await
                    .expect("the writer's batch commits");
            }
        })
    };
    let mut planners = Vec::new();
    for _ in 0..32 {
        let mut client = server.client().await;
        let goal = goal.clone();
        planners.push(tokio::spawn(async move {
            let mut routes = Vec::new();
            for _ in 0..5 {
                routes.push(client.plan(pose(start), &goal).await.expect("a route"));
            }
            routes
        }));
    }
    writer.await.expect("the writer ends");
    for planner in planners {
        for route in planner.await.expect("a planner ends") {
            assert_eq!(route.segments, expected.segments);
            assert_eq!(route.global_route, expected.global_route);
        }
    }
    let stats = client.stats().await.expect("stats");
    assert_eq!(
        stats.features,
        city.counts().nodes_in(spade_model::Layer::Feature) as u64 + 1_000
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subsample_streams_one_modes_edges_of_a_scope_in_chunks() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(9);
    ingest(&mut client, &city).await;
    let expected = city
        .edges
        .iter()
        .filter(|edge| {
            edge.relation.kind() == spade_model::RelationKind::Traversable
                && city.nodes[(edge.src.0 - 1) as usize].layer() == spade_model::Layer::Target
        })
        .count();
    let mut chunks = client
        .tasks
        .subsample(v1::SubsampleRequest {
            scope: Some(v1::Scope {
                scope: Some(v1::scope::Scope::GlobalGraph(v1::Global {})),
            }),
            mode: v1::TaskMode::PathFinding.into(),
            chunk_edges: 3,
        })
        .await
        .expect("a projection")
        .into_inner();
    let mut edges = Vec::new();
    let mut revisions = Vec::new();
    while let Some(chunk) = chunks.message().await.expect("a chunk") {
        assert!(chunk.edges.len() <= 3);
        assert_eq!(chunk.chunk_index as usize, revisions.len());
        assert_eq!(chunk.total_edges as usize, expected);
        revisions.push(chunk.revision);
        edges.extend(chunk.edges);
    }
    assert_eq!(edges.len(), expected);
    assert!(revisions.windows(2).all(|pair| pair[0] == pair[1]));
    assert!(
        edges
            .iter()
            .all(|edge| matches!(edge.relation, Some(v1::edge::Relation::Traversable(_))))
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_obstacle_reported_outside_a_navigation_blocks_the_edges_it_meets_until_cleared() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(9);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let goal = format!("GoTo {}", names[names.len() - 1]);
    let route = client.plan(pose(start), &goal).await.expect("a route");
    // A box around the route's second pose: the edges into and out of it are met.
    let poses: Vec<v1::RoutePose> = route
        .segments
        .iter()
        .flat_map(|s| s.poses.clone())
        .collect();
    let second = poses[1].position.expect("a position");
    let aabb = v1::Aabb {
        min: Some(v1::Vec3 {
            x: second.x - 0.5,
            y: second.y - 0.5,
            z: second.z - 0.5,
        }),
        max: Some(v1::Vec3 {
            x: second.x + 0.5,
            y: second.y + 0.5,
            z: second.z + 0.5,
        }),
    };
    let blocked = client
        .obstructions
        .report_obstacle(v1::ReportObstacleRequest {
            obstacle: Some(v1::report_obstacle_request::Obstacle::Box(aabb)),
            robot_radius_m: 0.3,
            reason: "a pallet".to_owned(),
        })
        .await
        .expect("the obstacle is reported")
        .into_inner();
    assert!(
        blocked.edge_ids.contains(&poses[1].via_edge_id),
        "{blocked:?}"
    );
    let record = client
        .store
        .get_change(v1::GetChangeRequest {
            revision: blocked.revision,
        })
        .await
        .expect("the change record")
        .into_inner();
    assert_eq!(record.reason, "a pallet");
    assert_eq!(record.edge_ids, blocked.edge_ids);
    let detour = client
        .plan(pose(start), &goal)
        .await
        .expect("a route around");
    let used: Vec<u64> = detour
        .segments
        .iter()
        .flat_map(|s| s.poses.iter().map(|p| p.via_edge_id))
        .collect();
    assert!(blocked.edge_ids.iter().all(|edge| !used.contains(edge)));

    let cleared = client
        .obstructions
        .clear_region(v1::ClearRegionRequest {
            region: Some(aabb),
            robot_radius_m: 0.3,
            reason: "pallet moved".to_owned(),
        })
        .await
        .expect("the region is cleared")
        .into_inner();
    assert_eq!(cleared.edge_ids, blocked.edge_ids);
    let back = client
        .plan(pose(start), &goal)
        .await
        .expect("the route again");
    assert_eq!(back.segments, route.segments);
    tokio::time::sleep(Duration::from_millis(1)).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_past_its_deadline_fails_with_timeout_on_a_worker_and_on_the_blocking_pool() {
    // `None`: spade plans run on an async worker; `Some(0)`: every plan on the blocking pool.
    for plans_on_workers in [None, Some(0)] {
        let server = Server::start(Limits {
            plans_on_workers,
            ..Limits::default()
        })
        .await;
        let mut client = server.client().await;
        let city = city(12);
        ingest(&mut client, &city).await;
        let names = target_names(&city);
        let start = target_start(&mut client, &names[0]).await;
        let request = |timeout: Duration| {
            let mut request = tonic::Request::new(v1::PlanRequest {
                start: Some(pose(start)),
                goal: format!("GoTo {}", names[names.len() - 1]),
                ..v1::PlanRequest::default()
            });
            request.set_timeout(timeout);
            request
        };
        let answer = client
            .planner
            .plan(request(Duration::from_secs(30)))
            .await
            .expect("a plan within its deadline answers")
            .into_inner();
        assert!(answer.route.is_some(), "{plans_on_workers:?}");
        let refused: spade_client::ClientError = client
            .planner
            .plan(request(Duration::from_micros(1)))
            .await
            .expect_err("no plan takes under a microsecond")
            .into();
        // tonic's transport enforces `grpc-timeout` too, and when the deadline passes before the
        // request's body has arrived it answers CANCELLED "Timeout expired" without calling the
        // handler; otherwise the handler answers DEADLINE_EXCEEDED with the typed failure.
        match &refused {
            spade_client::ClientError::Plan { code, failure } => {
                assert_eq!(*code, tonic::Code::DeadlineExceeded, "{plans_on_workers:?}");
                assert_eq!(failure.reason(), v1::FailureReason::Timeout);
            }
            other @ (spade_client::ClientError::Rpc(_)
            | spade_client::ClientError::Connect { .. }
            | spade_client::ClientError::Config { .. }
            | spade_client::ClientError::File(_)) => {
                assert_eq!(other.code(), tonic::Code::Cancelled, "{other:?}");
                assert!(other.to_string().contains("Timeout expired"), "{other:?}");
            }
        }
        server.stop().await;
    }
}
