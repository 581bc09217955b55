//! The limits on what one request may cost (issue 15, item 8): one test per limit, each refused
//! with RESOURCE_EXHAUSTED naming the limit and its value, and writes whose deadline passed
//! before their commit answered DEADLINE_EXCEEDED and not committed.

use std::sync::Arc;

use prost::Message;
use spade_model::{InspectionStatus, Layer, LayerFields, NodeId, RelationKind};
use spade_proto::convert::node_to_wire;
use spade_proto::v1::{
    self, attr_value::Value, batch_op::Op, obstructions_server::Obstructions,
    planner_server::Planner, report_obstacle_request::Obstacle, scene_graph_server::SceneGraph,
    store_server::Store,
};
use spade_server::Limits;
use tonic::metadata::MetadataValue;
use tonic::{Code, Request};

use crate::support::{Fixture, answer, refused};

/// A box of half size `half_m` around `centre`.
fn around([x, y, z]: [f64; 3], half_m: f64) -> Option<Obstacle> {
    Some(Obstacle::Box(v1::Aabb {
        min: Some(v1::Vec3 {
            x: x - half_m,
            y: y - half_m,
            z: z - half_m,
        }),
        max: Some(v1::Vec3 {
            x: x + half_m,
            y: y + half_m,
            z: z + half_m,
        }),
    }))
}

fn report(obstacle: Option<Obstacle>, robot_radius_m: f64) -> Request<v1::ReportObstacleRequest> {
    Request::new(v1::ReportObstacleRequest {
        obstacle,
        robot_radius_m,
        reason: String::new(),
    })
}

/// `request` with a client deadline of `grpc_timeout` (as the gRPC spec writes it: `1m`).
fn with_deadline<T>(mut request: Request<T>, grpc_timeout: &'static str) -> Request<T> {
    request
        .metadata_mut()
        .insert("grpc-timeout", MetadataValue::from_static(grpc_timeout));
    request
}

/// A batch of `count` new targets from id `first_id`, each with `floats` reals of attributes:
/// about `8 * floats` bytes a node on the wire.
fn targets_batch(
    fixture: &Fixture,
    first_id: u64,
    count: u64,
    floats: usize,
) -> v1::ApplyBatchRequest {
    let template = fixture.targets()[0];
    let ops = (first_id..first_id + count)
        .map(|id| {
            let mut node = template.clone();
            node.id = NodeId(id);
            node.name = format!("kiosk-{id}");
            node.fields = LayerFields::Target {
                inspection: InspectionStatus::Pending,
                transition_level: None,
            };
            let mut wire = node_to_wire(&node);
            wire.attributes.insert(
                "scan".to_owned(),
                v1::AttrValue {
                    value: Some(Value::VectorValue(v1::DoubleList {
                        values: vec![0.5; floats],
                    })),
                },
            );
            v1::BatchOp {
                op: Some(Op::UpsertNode(wire)),
            }
        })
        .collect();
    v1::ApplyBatchRequest {
        session: "limits".to_owned(),
        reason: String::new(),
        ops,
    }
}

#[tokio::test]
async fn an_obstacle_whose_checks_would_touch_more_voxels_than_the_limit_is_refused() {
    let fixture = Fixture::with_limits(Limits {
        max_obstacle_voxels: 100_000,
        ..Limits::default()
    });
    let service = &fixture.services.obstructions;
    let pose = fixture.nodes_in(Layer::Pose)[0].position;
    // 2 m box, 0.3 m robot: (2 + 2 * 0.8) / 0.2 + 1 = 19 voxels a side, within the limit.
    answer(
        service
            .report_obstacle(report(around(pose, 1.0), 0.3))
            .await,
        "a small obstacle",
    );
    // The same box for a 5 m robot reaches about (2 + 2 * 5.2) / 0.2 + 1 = 63 voxels a side.
    refused(
        service
            .report_obstacle(report(around(pose, 1.0), 5.0))
            .await,
        Code::ResourceExhausted,
        "voxels of 0.2 m within the robot's reach of 5.2 m, more than this server's \
         limits.max_obstacle_voxels of 100000",
    );
    refused(
        service
            .clear_region(Request::new(v1::ClearRegionRequest {
                region: around(pose, 1.0).and_then(|obstacle| match obstacle {
                    Obstacle::Box(aabb) => Some(aabb),
                    Obstacle::Points(_) => None,
                }),
                robot_radius_m: 5.0,
                reason: String::new(),
            }))
            .await,
        Code::ResourceExhausted,
        "limits.max_obstacle_voxels of 100000",
    );
}

#[tokio::test]
async fn the_default_voxel_limit_takes_a_30_m_box_up_to_a_10_m_robot_and_no_larger() {
    let fixture = Fixture::new();
    let service = &fixture.services.obstructions;
    let far = [1e4, 1e4, 0.0];
    // Far from every pose: the checks are not run, only the bound is.
    answer(
        service
            .report_obstacle(report(around(far, 15.0), 10.0))
            .await,
        "a 30 m box for a 10 m robot",
    );
    refused(
        service
            .report_obstacle(report(around(far, 15.0), 49.9))
            .await,
        Code::ResourceExhausted,
        "limits.max_obstacle_voxels of 20000000",
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn alternatives_costing_more_than_yen_s_limit_are_refused() {
    let fixture = Fixture::with_limits(Limits {
        max_yen_work: 8,
        ..Limits::default()
    });
    let planner = &fixture.services.planner;
    let request = |alternatives| v1::PlanRequest {
        start: Some(fixture.start_at(fixture.targets()[0])),
        goal: format!("GoTo {}", fixture.targets()[3].name),
        alternatives,
        ..v1::PlanRequest::default()
    };
    // Four targets: k = 2 costs 8, k = 3 costs 12.
    answer(
        planner.plan(Request::new(request(1))).await,
        "one alternative",
    );
    refused(
        planner.plan(Request::new(request(2))).await,
        Code::ResourceExhausted,
        "spade.v1.PlanRequest.alternatives: 3 routes (Yen's k) x 4 targets = 12, more than this \
         server's limits.max_yen_work of 8",
    );
}

#[tokio::test]
async fn a_radius_query_finding_more_nodes_than_the_limit_is_refused() {
    let fixture = Fixture::with_limits(Limits {
        max_radius_results: 3,
        ..Limits::default()
    });
    let pose = fixture.nodes_in(Layer::Pose)[0].position;
    let query = |radius_m| {
        Request::new(v1::NodesWithinRadiusRequest {
            center: Some(v1::Vec3 {
                x: pose[0],
                y: pose[1],
                z: pose[2],
            }),
            radius_m,
            layer: 0,
            limit: 1,
        })
    };
    let service = &fixture.services.scene_graph;
    let near = answer(service.nodes_within_radius(query(0.01)).await, "one node");
    assert_eq!(near.nodes.len(), 1);
    refused(
        service.nodes_within_radius(query(1e6)).await,
        Code::ResourceExhausted,
        "spade.v1.NodesWithinRadiusRequest.radius_m: more than 3 nodes within the radius, more \
         than this server's limits.max_radius_results of 3",
    );
    // An obstacle report finds its poses by radius too.
    refused(
        fixture
            .services
            .obstructions
            .report_obstacle(report(around(pose, 1.0), 0.3))
            .await,
        Code::ResourceExhausted,
        "ReportObstacleRequest.box: more than 3 nodes within the radius",
    );
}

#[tokio::test]
async fn a_page_that_would_scan_more_nodes_than_the_limit_is_refused() {
    let fixture = Fixture::with_limits(Limits {
        max_nodes_scanned: 5,
        ..Limits::default()
    });
    let service = &fixture.services.scene_graph;
    let target = fixture.targets()[0].id.0;
    let targets = answer(
        service
            .find_by_layer(Request::new(v1::FindByLayerRequest {
                layer: v1::Layer::Target.into(),
                after_id: target - 1,
                limit: 1,
            }))
            .await,
        "a target, the first node scanned",
    );
    assert_eq!(targets.nodes.len(), 1);
    assert_eq!(targets.nodes[0].id, target);
    assert_eq!(
        targets.next_after_id, target,
        "the scan for a next target stopped at the limit: there may be more"
    );
    refused(
        service
            .find_by_layer(Request::new(v1::FindByLayerRequest {
                layer: v1::Layer::Target.into(),
                after_id: target,
                limit: 1,
            }))
            .await,
        Code::ResourceExhausted,
        "spade.v1.FindByLayerRequest.after_id: more than 5 nodes scanned for one page, more than \
         this server's limits.max_nodes_scanned of 5",
    );
    let poses = fixture.nodes_in(Layer::Pose);
    let class = poses[0].class.clone();
    assert!(poses.iter().filter(|pose| pose.class == class).count() > 5);
    refused(
        service
            .find_by_class(Request::new(v1::FindByClassRequest {
                semantic_class: class,
                after_id: 0,
                limit: 1,
            }))
            .await,
        Code::ResourceExhausted,
        "limits.max_nodes_scanned of 5",
    );
}

#[tokio::test]
async fn a_batch_whose_deadline_passes_before_its_commit_is_not_committed() {
    let fixture = Fixture::new();
    let service = &fixture.services.scene_graph;
    let first = fixture.free_id();
    // Thousands of nodes to convert and validate: far more than a millisecond of work.
    let late = with_deadline(Request::new(targets_batch(&fixture, first, 5_000, 1)), "1m");
    refused(
        service.apply_batch(late).await,
        Code::DeadlineExceeded,
        "spade.v1.ApplyBatchRequest: not committed, the deadline of 1ms passed first",
    );
    refused(
        service
            .get_node(Request::new(v1::GetNodeRequest { node_id: first }))
            .await,
        Code::NotFound,
        &format!("node {first}"),
    );
    let revision = answer(
        fixture
            .services
            .store
            .get_revision(Request::new(v1::GetRevisionRequest {}))
            .await,
        "the revision",
    );
    assert_eq!(revision.revision, 1, "nothing was committed");
    // The same batch with time to spare commits.
    let in_time = with_deadline(
        Request::new(targets_batch(&fixture, first, 5_000, 1)),
        "60S",
    );
    answer(service.apply_batch(in_time).await, "in time");
}

#[tokio::test]
async fn status_writes_whose_deadline_passed_are_not_committed() {
    let fixture = Fixture::new();
    let service = &fixture.services.obstructions;
    let edge = fixture.edge_of(RelationKind::Traversable).id.0;
    let late = with_deadline(
        Request::new(v1::SetEdgeStatusRequest {
            edge_id: edge,
            status: v1::TraversalStatus::Blocked.into(),
            reason: "door shut".to_owned(),
        }),
        "1n",
    );
    refused(
        service.set_edge_status(late).await,
        Code::DeadlineExceeded,
        "spade.v1.SetEdgeStatusRequest: not committed",
    );
    let stored = answer(
        fixture
            .services
            .scene_graph
            .get_edge(Request::new(v1::GetEdgeRequest { edge_id: edge }))
            .await,
        "the edge",
    );
    let Some(v1::edge::Relation::Traversable(traversable)) = stored.relation else {
        panic!("a traversable edge: {stored:?}");
    };
    assert_eq!(traversable.status(), v1::TraversalStatus::Traversable);

    let pose = fixture.nodes_in(Layer::Pose)[0].position;
    refused(
        service
            .report_obstacle(with_deadline(report(around(pose, 1.0), 0.3), "1n"))
            .await,
        Code::DeadlineExceeded,
        "spade.v1.ReportObstacleRequest: not committed",
    );
    let revision = answer(
        fixture
            .services
            .store
            .get_revision(Request::new(v1::GetRevisionRequest {}))
            .await,
        "the revision",
    );
    assert_eq!(revision.revision, 1, "nothing was committed");
}

/// 40 concurrent batches of `batch_bytes` each against a budget of `budget_batches` of them:
/// each is applied or refused naming the budget, and the bytes in flight never pass it.
async fn concurrent_batches_stay_within_the_budget(batch_floats: usize, budget_batches: usize) {
    const BATCHES: u64 = 40;
    const NODES: u64 = 50;
    let probe = Fixture::new();
    let batch_bytes = targets_batch(&probe, 1, NODES, batch_floats).encoded_len();
    let budget = budget_batches * batch_bytes;
    let fixture = Arc::new(Fixture::with_limits(Limits {
        max_message_bytes: batch_bytes + 1024,
        max_inflight_bytes: budget,
        ..Limits::default()
    }));
    let first = fixture.free_id();
    let mut calls = tokio::task::JoinSet::new();
    for batch in 0..BATCHES {
        let fixture = fixture.clone();
        let request = targets_batch(&fixture, first + batch * NODES, NODES, batch_floats);
        calls.spawn(async move {
            fixture
                .services
                .scene_graph
                .apply_batch(Request::new(request))
                .await
        });
    }
    let mut applied = 0;
    while let Some(answer) = calls.join_next().await {
        match answer.expect("the call ran") {
            Ok(_) => applied += 1,
            Err(status) => {
                assert_eq!(
                    status.code(),
                    Code::ResourceExhausted,
                    "{}",
                    status.message()
                );
                assert!(
                    status.message().contains("limits.max_inflight_bytes"),
                    "{}",
                    status.message()
                );
            }
        }
    }
    assert!(applied > 0, "some batches are applied");
    let peak = fixture.services.peak_inflight_bytes();
    assert!(
        peak <= budget,
        "{peak} bytes in flight, over the budget of {budget}"
    );
    assert!(peak >= batch_bytes, "the batches were counted: {peak}");

    // One batch larger than the whole budget, whatever the budget's size.
    let alone = targets_batch(
        &fixture,
        first + BATCHES * NODES,
        NODES,
        batch_floats * (budget_batches + 1),
    );
    refused(
        fixture
            .services
            .scene_graph
            .apply_batch(Request::new(alone))
            .await,
        Code::ResourceExhausted,
        &format!("do not fit in this server's limits.max_inflight_bytes of {budget} alone"),
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_batches_stay_within_the_memory_budget() {
    // 40 batches of about 40 KB against a budget of four: issue 15's 40 x 15 MB, scaled down.
    concurrent_batches_stay_within_the_budget(100, 4).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "issue 15's full size: 40 batches of 15 MB (cargo test -- --ignored)"]
async fn forty_concurrent_15_mb_batches_stay_within_the_memory_budget() {
    // 50 nodes of 37,500 reals: 15 MB a batch, a budget of 16 of them (240 MB).
    concurrent_batches_stay_within_the_budget(37_500, 16).await;
}

/// The CPU time this process has used, all its threads: `utime + stime` of `/proc/self/stat`,
/// in clock ticks of 10 ms (Linux's `USER_HZ`).
fn process_cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat");
    // After the command's name in parentheses: state is field 3, utime 14 and stime 15.
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks: u64 = [11, 12]
        .iter()
        .map(|at| fields[*at].parse::<u64>().expect("a tick count"))
        .sum();
    ticks as f64 * 10.0
}

/// Issue 15's obstacle reports, a 30 m box over a city's streets by robot radius, each under
/// 50 ms of server CPU: `cargo test --release -p spade-server --test handlers -- --ignored
/// obstacle_reports_cost` (the figures are printed; the bound is asserted in release builds).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a timing: run in release (cargo test --release ... -- --ignored)"]
async fn obstacle_reports_cost_under_50_ms_of_cpu_at_every_radius() {
    const RUNS: u32 = 10;
    let fixture = Fixture::of_city(100, Limits::default());
    let service = &fixture.services.obstructions;
    // Centred on a pose of the first target: the streets around it pass through the box.
    let start = fixture.start_at(fixture.targets()[0]).position;
    let centre = start.map_or([0.0; 3], |at| [at.x, at.y, at.z]);
    let box_30m = || around(centre, 15.0);
    // 11.5 m: the largest radius the default max_obstacle_voxels takes with a 30 m box.
    for radius_m in [0.3, 2.0, 5.0, 10.0, 11.5] {
        let mut total_ms = 0.0;
        let mut blocked = 0;
        for _ in 0..RUNS {
            let before = process_cpu_ms();
            let change = answer(
                service.report_obstacle(report(box_30m(), radius_m)).await,
                "a 30 m box",
            );
            total_ms += process_cpu_ms() - before;
            blocked = change.edge_ids.len();
            let region = match box_30m() {
                Some(Obstacle::Box(aabb)) => Some(aabb),
                Some(Obstacle::Points(_)) | None => None,
            };
            answer(
                service
                    .clear_region(Request::new(v1::ClearRegionRequest {
                        region,
                        robot_radius_m: radius_m,
                        reason: String::new(),
                    }))
                    .await,
                "cleared for the next run",
            );
        }
        let mean_ms = total_ms / f64::from(RUNS);
        println!("30 m box, robot radius {radius_m} m: {mean_ms:.1} ms of CPU, {blocked} edges");
        if !cfg!(debug_assertions) {
            assert!(mean_ms < 50.0, "radius {radius_m} m: {mean_ms} ms");
        }
    }
    refused(
        service.report_obstacle(report(box_30m(), 12.0)).await,
        Code::ResourceExhausted,
        "limits.max_obstacle_voxels",
    );
}
