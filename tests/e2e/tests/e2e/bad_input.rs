//! Every kind of bad input gets its status, names what is wrong, and leaves the store as it was:
//! a table of cases, all run, every failure reported at the end.

use spade_client::{Client, ClientError, v1};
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

fn vec3(x: f64, y: f64, z: f64) -> Option<v1::Vec3> {
    Some(v1::Vec3 { x, y, z })
}

/// A request the server must refuse.
enum Call {
    Apply(v1::ApplyBatchRequest),
    Plan(v1::PlanRequest),
    GetNode(v1::GetNodeRequest),
    GetChange(v1::GetChangeRequest),
    SetEdgeStatus(v1::SetEdgeStatusRequest),
    ReportObstacle(v1::ReportObstacleRequest),
    ClearRegion(v1::ClearRegionRequest),
    Subsample(v1::SubsampleRequest),
}

impl Call {
    /// Makes the call; answers its error, or `None` if it was not refused.
    async fn refusal(self, client: &mut Client) -> Option<ClientError> {
        let status = match self {
            Call::Apply(request) => return client.apply(request).await.err(),
            Call::Plan(request) => return client.plan_with(request).await.err(),
            Call::GetNode(request) => client.scene_graph.get_node(request).await.err(),
            Call::GetChange(request) => client.store.get_change(request).await.err(),
            Call::SetEdgeStatus(request) => {
                client.obstructions.set_edge_status(request).await.err()
            }
            Call::ReportObstacle(request) => {
                client.obstructions.report_obstacle(request).await.err()
            }
            Call::ClearRegion(request) => client.obstructions.clear_region(request).await.err(),
            Call::Subsample(request) => client.tasks.subsample(request).await.err(),
        };
        status.map(ClientError::from)
    }
}

/// What the typed failure in a refusal's details must say.
struct Typed {
    reason: v1::FailureReason,
    /// A name `candidates` must list.
    candidate: Option<String>,
    /// The least `distance_m`.
    min_distance_m: f64,
}

fn typed(reason: v1::FailureReason) -> Typed {
    Typed {
        reason,
        candidate: None,
        min_distance_m: 0.0,
    }
}

/// One bad request: what it is, the code it gets, what its message must name, and the typed
/// failure it must carry, if any.
struct Case {
    what: &'static str,
    call: Call,
    code: Code,
    names: String,
    typed: Option<Typed>,
}

fn case(what: &'static str, call: Call, code: Code, names: impl Into<String>) -> Case {
    Case {
        what,
        call,
        code,
        names: names.into(),
        typed: None,
    }
}

/// What is wrong with the refusal of `case`, if anything.
async fn check(client: &mut Client, case: Case) -> Result<(), String> {
    let what = case.what;
    let Some(error) = case.call.refusal(client).await else {
        return Err(format!("{what}: not refused"));
    };
    let message = error.to_string();
    if error.code() != case.code {
        return Err(format!(
            "{what}: {:?}, not {:?}: {message}",
            error.code(),
            case.code
        ));
    }
    if !message.contains(&case.names) {
        return Err(format!(
            "{what}: {message:?} does not name {:?}",
            case.names
        ));
    }
    let Some(typed) = case.typed else {
        return Ok(());
    };
    let ClientError::Plan { failure, .. } = &error else {
        return Err(format!("{what}: no typed failure: {error:?}"));
    };
    if failure.reason() != typed.reason
        || typed
            .candidate
            .is_some_and(|name| !failure.candidates.contains(&name))
        || failure.distance_m < typed.min_distance_m
    {
        return Err(format!("{what}: the typed failure is {failure:?}"));
    }
    Ok(())
}

/// What the cases are built from: the map as ingested.
struct Map {
    names: Vec<String>,
    start: [f64; 3],
    free_id: u64,
    symbolic_edge_id: u64,
}

fn plan(start: [f64; 3], goal: impl Into<String>) -> Call {
    Call::Plan(v1::PlanRequest {
        start: Some(pose(start)),
        goal: goal.into(),
        ..v1::PlanRequest::default()
    })
}

fn op(op: v1::batch_op::Op) -> v1::BatchOp {
    v1::BatchOp { op: Some(op) }
}

fn aabb(min: [f64; 3], max: [f64; 3]) -> v1::Aabb {
    let [(x0, y0, z0), (x1, y1, z1)] = [min, max].map(|[x, y, z]| (x, y, z));
    v1::Aabb {
        min: vec3(x0, y0, z0),
        max: vec3(x1, y1, z1),
    }
}

/// INVALID_ARGUMENT, naming the field: the store's validation, the wire's shape, the planner's.
fn invalid_argument(map: &Map) -> Vec<Case> {
    use Call::{Apply, ClearRegion, Subsample};
    let code = Code::InvalidArgument;
    let free_id = map.free_id;
    let mut nan = target(free_id, "nan-kiosk", 0.0);
    nan.position = vec3(0.0, f64::NAN, 0.0);
    let fine_and_nan = vec![upsert(target(free_id + 1, "fine", 5.0)), upsert(nan)];
    let mut shapeless = target(free_id, "shapeless", 0.0);
    shapeless.fields = None;
    let dangling = v1::batch_op::Op::UpsertEdge(v1::Edge {
        id: free_id,
        src_id: 1,
        dst_id: free_id + 50,
        relation: Some(v1::edge::Relation::Traversable(v1::Traversable {
            cost: 1.0,
            status: 0,
        })),
    });
    let alternatives = v1::PlanRequest {
        start: Some(pose(map.start)),
        goal: format!("GoTo {}", map.names[1]),
        alternatives: 99,
        ..v1::PlanRequest::default()
    };
    let inverted = v1::ClearRegionRequest {
        region: Some(aabb([1.0, 0.0, 0.0], [0.0, 1.0, 1.0])),
        ..v1::ClearRegionRequest::default()
    };
    let modeless = v1::SubsampleRequest {
        scope: Some(spade_proto::convert::scope_to_wire(
            spade_model::Scope::Global,
        )),
        ..v1::SubsampleRequest::default()
    };
    vec![
        case(
            "a NaN position",
            Apply(batch(fine_and_nan)),
            code,
            "position[1]",
        ),
        case(
            "a node without fields",
            Apply(batch(vec![upsert(shapeless)])),
            code,
            "ops[0].upsert_node.fields",
        ),
        case(
            "a dangling edge",
            Apply(batch(vec![op(dangling)])),
            code,
            (free_id + 50).to_string(),
        ),
        case(
            "an infinite start",
            plan([f64::INFINITY, 0.0, 0.0], "GoTo anything"),
            code,
            "start.position.x",
        ),
        Case {
            typed: Some(typed(v1::FailureReason::OptionInvalid)),
            ..case(
                "too many alternatives",
                Call::Plan(alternatives),
                code,
                "alternatives",
            )
        },
        case(
            "a goal that does not parse",
            plan(map.start, "Teleport nowhere"),
            code,
            "column",
        ),
        case(
            "an inverted region",
            ClearRegion(inverted),
            code,
            "spade.v1.ClearRegionRequest.region.min.x",
        ),
        case(
            "a subsample without a mode",
            Subsample(modeless),
            code,
            "spade.v1.SubsampleRequest.mode",
        ),
    ]
}

/// NOT_FOUND: a missing node, edge or revision, a goal naming nothing (typed, with the closest
/// names).
fn not_found(map: &Map) -> Vec<Case> {
    use Call::{Apply, GetChange, GetNode};
    let code = Code::NotFound;
    let free_id = map.free_id;
    let delete_edge = batch(vec![op(v1::batch_op::Op::DeleteEdgeId(free_id))]);
    let misspelt = format!("GoTo {}zz", map.names[2]);
    vec![
        case(
            "a missing node",
            GetNode(v1::GetNodeRequest { node_id: free_id }),
            code,
            free_id.to_string(),
        ),
        case(
            "deleting a missing edge",
            Apply(delete_edge),
            code,
            free_id.to_string(),
        ),
        case(
            "a missing revision",
            GetChange(v1::GetChangeRequest { revision: free_id }),
            code,
            format!("revision {free_id}"),
        ),
        Case {
            typed: Some(Typed {
                candidate: Some(map.names[2].clone()),
                ..typed(v1::FailureReason::GoalUnknown)
            }),
            ..case(
                "an unknown target",
                plan(map.start, misspelt),
                code,
                "unknown target",
            )
        },
    ]
}

/// FAILED_PRECONDITION: deleting a node with children, a status on a non-traversable edge, a
/// robot too far from the map (typed).
fn failed_precondition(map: &Map) -> Vec<Case> {
    let code = Code::FailedPrecondition;
    let delete_target = batch(vec![op(v1::batch_op::Op::DeleteNodeId(1))]);
    let status = v1::SetEdgeStatusRequest {
        edge_id: map.symbolic_edge_id,
        status: v1::TraversalStatus::Blocked.into(),
        reason: "no".to_owned(),
    };
    let far = plan([1e4, 1e4, 0.0], format!("GoTo {}", map.names[1]));
    vec![
        case(
            "deleting a target with levels",
            Call::Apply(delete_target),
            code,
            "cascade",
        ),
        case(
            "a status on a symbolic edge",
            Call::SetEdgeStatus(status),
            code,
            "traversable",
        ),
        Case {
            typed: Some(Typed {
                min_distance_m: 1e3,
                ..typed(v1::FailureReason::StartNotLocalizable)
            }),
            ..case("too far from the map", far, code, "nearest pose")
        },
    ]
}

/// RESOURCE_EXHAUSTED: a batch over the server's limit, an obstacle over the size limit.
fn resource_exhausted(map: &Map) -> Vec<Case> {
    let code = Code::ResourceExhausted;
    let many = (0..1_001)
        .map(|slot| {
            let name = format!("many-{slot}");
            upsert(target(map.free_id + slot, &name, slot as f64))
        })
        .collect();
    let obstacle = v1::ReportObstacleRequest {
        obstacle: Some(v1::report_obstacle_request::Obstacle::Box(aabb(
            [0.0, 0.0, 0.0],
            [500.0, 1.0, 1.0],
        ))),
        ..v1::ReportObstacleRequest::default()
    };
    vec![
        case(
            "a batch over the limit",
            Call::Apply(batch(many)),
            code,
            "limit of 1000",
        ),
        case(
            "an obstacle over the size limit",
            Call::ReportObstacle(obstacle),
            code,
            "box",
        ),
    ]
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
    let symbolic = city
        .edges
        .iter()
        .find(|edge| edge.relation.kind() == spade_model::RelationKind::Symbolic)
        .expect("a symbolic edge");
    let map = Map {
        names,
        start,
        free_id: (city.nodes.len() + city.edges.len()) as u64 + 100,
        symbolic_edge_id: symbolic.id.0,
    };
    let cases = [
        invalid_argument(&map),
        not_found(&map),
        failed_precondition(&map),
        resource_exhausted(&map),
    ];

    let mut failures = Vec::new();
    for case in cases.into_iter().flatten() {
        if let Err(failure) = check(&mut client, case).await {
            failures.push(failure);
        }
    }
    // None of it changed the store.
    let after = client.stats().await.expect("stats");
    if after != before {
        failures.push(format!("the store changed: {before:?} -> {after:?}"));
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
    server.stop().await;
}
