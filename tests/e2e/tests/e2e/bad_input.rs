//! Every kind of bad input gets its status, names what is wrong, and leaves the store as it was.

use spade_client::{ClientError, v1};
use spade_server::Limits;
use tonic::Code;

use crate::support::{Server, city, ingest, pose, target_names, target_start};

fn upsert(node: v1::Node) -> v1::BatchOp {
    v1::BatchOp {
        op: Some(v1::batch_op::Op::UpsertNode(node)),
    }
}

fn batch(ops: Vec<v1::BatchOp>) -> v1::ApplyBatchRequest {
    v1::ApplyBatchRequest {
        session: "bad-input".to_owned(),
        reason: String::new(),
        ops,
    }
}

fn target(id: u64, name: &str, x: f64) -> v1::Node {
    v1::Node {
        id,
        parent_id: 0,
        name: name.to_owned(),
        semantic_class: "kiosk".to_owned(),
        position: Some(v1::Vec3 { x, y: 0.0, z: 0.0 }),
        fields: Some(v1::node::Fields::Target(v1::TargetFields::default())),
        attributes: Default::default(),
    }
}

/// Asserts the error's code and that its message contains `names`.
fn assert_refused(error: &ClientError, code: Code, names: &str) {
    assert_eq!(error.code(), code, "{error}");
    let message = error.to_string();
    assert!(
        message.contains(names),
        "{message:?} does not name {names:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_its_status_naming_the_field_and_changes_nothing() {
    let limits = Limits {
        max_batch_ops: 1_000,
        ..Limits::default()
    };
    let server = Server::start(limits).await;
    let mut client = server.client().await;
    let city = city(4);
    ingest(&mut client, &city).await;
    let before = client.stats().await.expect("stats");
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let free_id = (city.nodes.len() + city.edges.len()) as u64 + 100;

    // INVALID_ARGUMENT, naming the field: a position that is not finite (the store's
    // validation), a node without its layer's fields (the wire's shape), a dangling endpoint.
    let mut nan = target(free_id, "nan-kiosk", 0.0);
    nan.position = Some(v1::Vec3 {
        x: 0.0,
        y: f64::NAN,
        z: 0.0,
    });
    let refused = client
        .apply(batch(vec![
            upsert(target(free_id + 1, "fine", 5.0)),
            upsert(nan),
        ]))
        .await
        .expect_err("a NaN position is refused");
    assert_refused(&refused, Code::InvalidArgument, "position[1]");

    let mut shapeless = target(free_id, "shapeless", 0.0);
    shapeless.fields = None;
    let refused = client
        .apply(batch(vec![upsert(shapeless)]))
        .await
        .expect_err("a node without fields is refused");
    assert_refused(&refused, Code::InvalidArgument, "ops[0].upsert_node.fields");

    let dangling = v1::BatchOp {
        op: Some(v1::batch_op::Op::UpsertEdge(v1::Edge {
            id: free_id,
            src_id: 1,
            dst_id: free_id + 50,
            relation: Some(v1::edge::Relation::Traversable(v1::Traversable {
                cost: 1.0,
                status: 0,
            })),
        })),
    };
    let refused = client
        .apply(batch(vec![dangling]))
        .await
        .expect_err("a dangling edge is refused");
    assert_refused(
        &refused,
        Code::InvalidArgument,
        &format!("{}", free_id + 50),
    );

    let refused = client
        .plan(
            v1::RobotPose {
                position: Some(v1::Vec3 {
                    x: f64::INFINITY,
                    y: 0.0,
                    z: 0.0,
                }),
                yaw_rad: 0.0,
            },
            "GoTo anything",
        )
        .await
        .expect_err("an infinite start is refused");
    assert_refused(&refused, Code::InvalidArgument, "start.position.x");

    let refused = client
        .plan_with(v1::PlanRequest {
            start: Some(pose(start)),
            goal: format!("GoTo {}", names[1]),
            alternatives: 99,
            ..v1::PlanRequest::default()
        })
        .await
        .expect_err("too many alternatives are refused");
    assert_refused(&refused, Code::InvalidArgument, "alternatives");
    let ClientError::Plan { failure, .. } = &refused else {
        panic!("no typed failure: {refused:?}");
    };
    assert_eq!(failure.reason(), v1::FailureReason::OptionInvalid);

    let refused = client
        .plan(pose(start), "Teleport nowhere")
        .await
        .expect_err("a goal that does not parse is refused");
    assert_refused(&refused, Code::InvalidArgument, "column");

    // NOT_FOUND: a missing node, a delete of a missing edge, a goal naming nothing (typed,
    // with the closest names).
    let refused: ClientError = client
        .scene_graph
        .get_node(v1::GetNodeRequest { node_id: free_id })
        .await
        .expect_err("no such node")
        .into();
    assert_refused(&refused, Code::NotFound, &free_id.to_string());
    let refused = client
        .apply(batch(vec![v1::BatchOp {
            op: Some(v1::batch_op::Op::DeleteEdgeId(free_id)),
        }]))
        .await
        .expect_err("deleting a missing edge is refused");
    assert_refused(&refused, Code::NotFound, &free_id.to_string());
    let refused = client
        .plan(pose(start), &format!("GoTo {}zz", names[2]))
        .await
        .expect_err("an unknown target");
    assert_refused(&refused, Code::NotFound, "unknown target");
    let ClientError::Plan { failure, .. } = &refused else {
        panic!("no typed failure: {refused:?}");
    };
    assert_eq!(failure.reason(), v1::FailureReason::GoalUnknown);
    assert!(failure.candidates.contains(&names[2]), "{failure:?}");

    // FAILED_PRECONDITION: deleting a node with children, a status on a non-traversable
    // edge, a robot too far from the map (typed).
    let refused = client
        .apply(batch(vec![v1::BatchOp {
            op: Some(v1::batch_op::Op::DeleteNodeId(1)),
        }]))
        .await
        .expect_err("a target with levels is not deleted");
    assert_refused(&refused, Code::FailedPrecondition, "cascade");
    let symbolic = city
        .edges
        .iter()
        .find(|edge| edge.relation.kind() == spade_model::RelationKind::Symbolic)
        .expect("a symbolic edge");
    let refused: ClientError = client
        .obstructions
        .set_edge_status(v1::SetEdgeStatusRequest {
            edge_id: symbolic.id.0,
            status: v1::TraversalStatus::Blocked.into(),
            reason: "no".to_owned(),
        })
        .await
        .expect_err("only traversable edges have a status")
        .into();
    assert_refused(&refused, Code::FailedPrecondition, "traversable");
    let refused = client
        .plan(pose([1e4, 1e4, 0.0]), &format!("GoTo {}", names[1]))
        .await
        .expect_err("too far from the map");
    assert_eq!(refused.code(), Code::FailedPrecondition);
    let ClientError::Plan { failure, .. } = &refused else {
        panic!("no typed failure: {refused:?}");
    };
    assert_eq!(failure.reason(), v1::FailureReason::StartNotLocalizable);
    assert!(failure.distance_m > 1e3);

    // RESOURCE_EXHAUSTED: a batch over the server's limit, an obstacle over the size limit.
    let many = (0..1_001)
        .map(|slot| upsert(target(free_id + slot, &format!("many-{slot}"), slot as f64)))
        .collect();
    let refused = client
        .apply(batch(many))
        .await
        .expect_err("a batch over the limit");
    assert_refused(&refused, Code::ResourceExhausted, "limit of 1000");
    let refused: ClientError = client
        .obstructions
        .report_obstacle(v1::ReportObstacleRequest {
            obstacle: Some(v1::report_obstacle_request::Obstacle::Box(v1::Aabb {
                min: Some(v1::Vec3 {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                }),
                max: Some(v1::Vec3 {
                    x: 500.0,
                    y: 1.0,
                    z: 1.0,
                }),
            })),
            robot_radius_m: 0.0,
            reason: String::new(),
        })
        .await
        .expect_err("an obstacle over the size limit")
        .into();
    assert_refused(&refused, Code::ResourceExhausted, "box");

    // None of it changed the store.
    let after = client.stats().await.expect("stats");
    assert_eq!(after, before);
    server.stop().await;
}
