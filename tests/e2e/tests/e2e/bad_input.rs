//! Every kind of bad input gets its status, names what is wrong, and leaves the store as it was:
//! a table of cases, all run, every failure reported at the end. Every bound the protos
//! document is among them (and, in a second table, accepted at its edge); no refusal repeats
//! more than a short prefix of what the client sent.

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
    FindByName(v1::FindByNameRequest),
    FindByClass(v1::FindByClassRequest),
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
            Call::FindByName(request) => client.scene_graph.find_by_name(request).await.err(),
            Call::FindByClass(request) => client.scene_graph.find_by_class(request).await.err(),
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

/// The longest refusal message: what the server says and at most a short prefix of the input.
const MAX_REFUSAL_BYTES: usize = 512;

/// The longest name, class, custom kind, session or reason the protos allow, bytes.
const MAX_TEXT: usize = 1024;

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
    if message.len() > MAX_REFUSAL_BYTES {
        return Err(format!(
            "{what}: a message of {} bytes echoes the input: {:?}...",
            message.len(),
            message.get(..200).unwrap_or_default()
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
        ..Default::default()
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

fn symbolic(id: u64, kind: v1::SymbolicKind, custom: String) -> v1::BatchOp {
    op(v1::batch_op::Op::UpsertEdge(v1::Edge {
        id,
        src_id: 1,
        dst_id: 2,
        relation: Some(v1::edge::Relation::Symbolic(v1::Symbolic {
            kind: kind.into(),
            custom,
        })),
        ..Default::default()
    }))
}

fn unit_box() -> Option<v1::Aabb> {
    Some(aabb([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]))
}

/// INVALID_ARGUMENT for every bound on text the protos document, naming the field; a huge
/// input is shown as a prefix (a 1 MB name looked up gets a short INVALID_ARGUMENT, not a
/// status too large for its header).
fn documented_bounds(map: &Map) -> Vec<Case> {
    use Call::{Apply, ClearRegion, ReportObstacle, SetEdgeStatus};
    let code = Code::InvalidArgument;
    let over = "x".repeat(MAX_TEXT + 1);
    let mut long_name = target(map.free_id, &over, 0.0);
    let mut long_class = target(map.free_id, "long-class", 0.0);
    long_class.semantic_class = over.clone();
    let mut huge_key = target(map.free_id, "huge-key", 0.0);
    huge_key
        .attributes
        .insert("k".repeat(100_000), v1::AttrValue { value: None });
    let session = |session: String| v1::ApplyBatchRequest {
        session,
        ..batch(vec![upsert(target(map.free_id, "sessionless", 0.0))])
    };
    let reason = v1::ApplyBatchRequest {
        reason: over.clone(),
        ..batch(vec![upsert(target(map.free_id, "reasoned", 0.0))])
    };
    let edge_id = map.free_id + 1;
    long_name.semantic_class = "kiosk".to_owned();
    vec![
        case(
            "an empty session",
            Apply(session(String::new())),
            code,
            "spade.v1.ApplyBatchRequest.session: required",
        ),
        case(
            "a session over 1 KiB",
            Apply(session(over.clone())),
            code,
            "spade.v1.ApplyBatchRequest.session: 1025 bytes, at most 1024",
        ),
        case(
            "a batch reason over 1 KiB",
            Apply(reason),
            code,
            "spade.v1.ApplyBatchRequest.reason: 1025 bytes",
        ),
        case(
            "a name over 1 KiB",
            Apply(batch(vec![upsert(long_name)])),
            code,
            "ops[0].upsert_node.name: 1025 bytes",
        ),
        case(
            "a class over 1 KiB",
            Apply(batch(vec![upsert(long_class)])),
            code,
            "ops[0].upsert_node.semantic_class: 1025 bytes",
        ),
        case(
            "an attribute without a value, under a 100 kB key",
            Apply(batch(vec![upsert(huge_key)])),
            code,
            "ops[0].upsert_node.attributes[",
        ),
        case(
            "a custom name on a part-of edge",
            Apply(batch(vec![symbolic(
                edge_id,
                v1::SymbolicKind::PartOf,
                "beside".to_owned(),
            )])),
            code,
            "ops[0].upsert_edge.symbolic.custom: must be empty unless kind is SYMBOLIC_KIND_CUSTOM",
        ),
        case(
            "a custom kind without its name",
            Apply(batch(vec![symbolic(
                edge_id,
                v1::SymbolicKind::Custom,
                String::new(),
            )])),
            code,
            "ops[0].upsert_edge.symbolic.custom: required when kind is SYMBOLIC_KIND_CUSTOM",
        ),
        case(
            "a custom kind over 1 KiB",
            Apply(batch(vec![symbolic(
                edge_id,
                v1::SymbolicKind::Custom,
                over.clone(),
            )])),
            code,
            "ops[0].upsert_edge.symbolic.custom: 1025 bytes",
        ),
        case(
            "a status reason over 1 KiB",
            SetEdgeStatus(v1::SetEdgeStatusRequest {
                edge_id: 1,
                status: v1::TraversalStatus::Blocked.into(),
                reason: over.clone(),
            }),
            code,
            "spade.v1.SetEdgeStatusRequest.reason: 1025 bytes",
        ),
        case(
            "an obstacle reason over 1 KiB",
            ReportObstacle(v1::ReportObstacleRequest {
                obstacle: unit_box().map(v1::report_obstacle_request::Obstacle::Box),
                reason: over.clone(),
                ..v1::ReportObstacleRequest::default()
            }),
            code,
            "spade.v1.ReportObstacleRequest.reason: 1025 bytes",
        ),
        case(
            "a clearing reason over 1 KiB",
            ClearRegion(v1::ClearRegionRequest {
                region: unit_box(),
                reason: over.clone(),
                ..v1::ClearRegionRequest::default()
            }),
            code,
            "spade.v1.ClearRegionRequest.reason: 1025 bytes",
        ),
        Case {
            typed: Some(typed(v1::FailureReason::GoalInvalid)),
            ..case(
                "a goal over 1 KiB",
                plan(map.start, format!("GoTo {over}")),
                code,
                "at most 1024 bytes",
            )
        },
        case(
            "a name over 1 KiB looked up",
            Call::FindByName(v1::FindByNameRequest {
                parent_id: 0,
                name: over.clone(),
            }),
            code,
            "spade.v1.FindByNameRequest.name: 1025 bytes, at most 1024",
        ),
        case(
            "a 1 MB name looked up",
            Call::FindByName(v1::FindByNameRequest {
                parent_id: 0,
                name: "n".repeat(1 << 20),
            }),
            code,
            "spade.v1.FindByNameRequest.name: 1048576 bytes, at most 1024",
        ),
        case(
            "a 1 MB class looked up",
            Call::FindByClass(v1::FindByClassRequest {
                semantic_class: "c".repeat(1 << 20),
                ..v1::FindByClassRequest::default()
            }),
            code,
            "spade.v1.FindByClassRequest.semantic_class: 1048576 bytes, at most 1024",
        ),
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
        documented_bounds(&map),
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

/// A symbolic edge of a custom kind between two nodes.
fn custom_edge(id: u64, src_id: u64, dst_id: u64, custom: String) -> v1::BatchOp {
    op(v1::batch_op::Op::UpsertEdge(v1::Edge {
        id,
        src_id,
        dst_id,
        relation: Some(v1::edge::Relation::Symbolic(v1::Symbolic {
            kind: v1::SymbolicKind::Custom.into(),
            custom,
        })),
        ..Default::default()
    }))
}

/// The other side of the documented bounds: text of exactly 1 KiB (and a session of one byte)
/// is taken and kept whole, and a goal of exactly 1 KiB is parsed (it names nothing here).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn text_at_each_documented_bound_is_accepted_and_kept_whole() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(2);
    ingest(&mut client, &city).await;
    let free_id = (city.nodes.len() + city.edges.len()) as u64 + 100;
    let most = |letter: &str| letter.repeat(MAX_TEXT);
    let mut named = target(free_id, &most("n"), 0.0);
    named.semantic_class = most("c");
    let batches = [
        v1::ApplyBatchRequest {
            session: "s".to_owned(),
            reason: most("r"),
            ops: vec![
                upsert(named),
                upsert(target(free_id + 1, "beside", 10.0)),
                custom_edge(free_id + 2, free_id, free_id + 1, most("k")),
            ],
        },
        v1::ApplyBatchRequest {
            session: most("s"),
            reason: String::new(),
            ops: vec![upsert(target(free_id + 3, "later", 20.0))],
        },
    ];
    for request in batches {
        let (session, reason) = (request.session.clone(), request.reason.clone());
        let applied = client
            .apply(request)
            .await
            .unwrap_or_else(|error| panic!("a batch at the bounds is refused: {error}"));
        let change = client
            .store
            .get_change(v1::GetChangeRequest {
                revision: applied.revision,
            })
            .await
            .expect("its change record")
            .into_inner();
        assert_eq!((change.session, change.reason), (session, reason));
    }
    let found = client
        .scene_graph
        .find_by_name(v1::FindByNameRequest {
            parent_id: 0,
            name: most("n"),
        })
        .await
        .expect("a 1 KiB name is found")
        .into_inner();
    assert_eq!((found.id, found.semantic_class), (free_id, most("c")));
    let classed = client
        .scene_graph
        .find_by_class(v1::FindByClassRequest {
            semantic_class: most("c"),
            ..v1::FindByClassRequest::default()
        })
        .await
        .expect("a 1 KiB class is looked up")
        .into_inner();
    assert_eq!(
        classed.nodes.iter().map(|node| node.id).collect::<Vec<_>>(),
        [free_id]
    );
    let edge = client
        .scene_graph
        .get_edge(v1::GetEdgeRequest {
            edge_id: free_id + 2,
        })
        .await
        .expect("the custom edge")
        .into_inner();
    let Some(v1::edge::Relation::Symbolic(symbolic)) = edge.relation else {
        panic!("not symbolic: {edge:?}");
    };
    assert_eq!(symbolic.custom, most("k"));

    let traversable = city
        .edges
        .iter()
        .find(|edge| edge.relation.kind() == spade_model::RelationKind::Traversable)
        .expect("a traversable edge");
    client
        .obstructions
        .set_edge_status(v1::SetEdgeStatusRequest {
            edge_id: traversable.id.0,
            status: v1::TraversalStatus::Blocked.into(),
            reason: most("r"),
        })
        .await
        .expect("a status reason of 1 KiB");
    let far_box = Some(aabb([500.0, 500.0, 0.0], [501.0, 501.0, 1.0]));
    client
        .obstructions
        .report_obstacle(v1::ReportObstacleRequest {
            obstacle: far_box.map(v1::report_obstacle_request::Obstacle::Box),
            reason: most("r"),
            ..v1::ReportObstacleRequest::default()
        })
        .await
        .expect("an obstacle reason of 1 KiB");
    client
        .obstructions
        .clear_region(v1::ClearRegionRequest {
            region: far_box,
            reason: most("r"),
            ..v1::ClearRegionRequest::default()
        })
        .await
        .expect("a clearing reason of 1 KiB");

    let goal = format!("GoTo {}", "u".repeat(MAX_TEXT - "GoTo ".len()));
    assert_eq!(goal.len(), MAX_TEXT);
    let unknown = client
        .plan(pose([0.0, 0.0, 0.0]), &goal)
        .await
        .expect_err("the goal names nothing");
    let ClientError::Plan { failure, .. } = &unknown else {
        panic!("no typed failure: {unknown:?}");
    };
    assert_eq!(
        failure.reason(),
        v1::FailureReason::GoalUnknown,
        "{unknown}"
    );
    server.stop().await;
}
