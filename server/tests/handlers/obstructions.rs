//! `spade.v1.Obstructions`: statuses and obstacles written outside a navigation, and their
//! refusals.

use spade_model::{Layer, Relation, RelationKind};
use spade_proto::v1::{self, obstructions_server::Obstructions, report_obstacle_request::Obstacle};
use tonic::{Code, Request};

use crate::support::{Fixture, answer, refused};

/// A box of half size `half_m` around `centre`.
fn around([x, y, z]: [f64; 3], half_m: f64) -> v1::Aabb {
    v1::Aabb {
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
    }
}

#[tokio::test]
async fn set_edge_status_writes_a_traversable_edge_s_status_once() {
    let fixture = Fixture::new();
    let service = &fixture.services.obstructions;
    let edge = fixture.edge_of(RelationKind::Traversable).id.0;
    let request = || {
        Request::new(v1::SetEdgeStatusRequest {
            edge_id: edge,
            status: v1::TraversalStatus::Blocked.into(),
            reason: "door shut".to_owned(),
        })
    };
    let changed = answer(service.set_edge_status(request()).await, "blocked");
    assert_eq!((changed.revision, changed.edge_ids), (2, vec![edge]));
    let again = answer(service.set_edge_status(request()).await, "already blocked");
    assert_eq!((again.revision, again.edge_ids), (2, vec![]));

    let symbolic = fixture.edge_of(RelationKind::Symbolic).id;
    refused(
        service
            .set_edge_status(Request::new(v1::SetEdgeStatusRequest {
                edge_id: symbolic.0,
                status: v1::TraversalStatus::Blocked.into(),
                reason: String::new(),
            }))
            .await,
        Code::FailedPrecondition,
        &format!("edge {symbolic}: is a symbolic edge"),
    );
    refused(
        service
            .set_edge_status(Request::new(v1::SetEdgeStatusRequest {
                edge_id: edge,
                status: 0,
                reason: String::new(),
            }))
            .await,
        Code::InvalidArgument,
        "spade.v1.SetEdgeStatusRequest.status: required",
    );
    let free = fixture.free_id();
    refused(
        service
            .set_edge_status(Request::new(v1::SetEdgeStatusRequest {
                edge_id: free,
                status: v1::TraversalStatus::Blocked.into(),
                reason: String::new(),
            }))
            .await,
        Code::NotFound,
        &format!("edge {free} not found"),
    );
}

#[tokio::test]
async fn an_obstacle_blocks_the_pose_edges_it_meets_until_its_region_is_cleared() {
    let fixture = Fixture::new();
    let service = &fixture.services.obstructions;
    // A pose edge inside one level, and a box around its far end.
    let pose_edge = fixture
        .city
        .edges
        .iter()
        .find(|edge| {
            let (src, dst) = (fixture.node(edge.src), fixture.node(edge.dst));
            matches!(edge.relation, Relation::Traversable { .. })
                && src.layer() == Layer::Pose
                && src.parent == dst.parent
        })
        .expect("a pose edge inside a level");
    let far_end = fixture.node(pose_edge.dst);
    let aabb = around(far_end.position, 0.5);
    let blocked = answer(
        service
            .report_obstacle(Request::new(v1::ReportObstacleRequest {
                obstacle: Some(Obstacle::Box(aabb)),
                robot_radius_m: 0.3,
                reason: "a pallet".to_owned(),
            }))
            .await,
        "the obstacle is reported",
    );
    assert!(blocked.edge_ids.contains(&pose_edge.id.0), "{blocked:?}");
    assert!(blocked.edge_ids.is_sorted());
    let cleared = answer(
        service
            .clear_region(Request::new(v1::ClearRegionRequest {
                region: Some(aabb),
                robot_radius_m: 0.3,
                reason: "pallet moved".to_owned(),
            }))
            .await,
        "the region is cleared",
    );
    assert_eq!(cleared.edge_ids, blocked.edge_ids);
    assert!(cleared.revision > blocked.revision);
}

#[tokio::test]
async fn report_obstacle_and_clear_region_refuse_shapes_out_of_bounds() {
    let fixture = Fixture::new();
    let service = &fixture.services.obstructions;
    let report = |obstacle: Option<Obstacle>, robot_radius_m: f64| {
        Request::new(v1::ReportObstacleRequest {
            obstacle,
            robot_radius_m,
            reason: String::new(),
        })
    };
    refused(
        service.report_obstacle(report(None, 0.0)).await,
        Code::InvalidArgument,
        "spade.v1.ReportObstacleRequest.obstacle: required",
    );
    let huge = Obstacle::Box(around([0.0, 0.0, 0.0], 100.0));
    refused(
        service.report_obstacle(report(Some(huge), 0.0)).await,
        Code::ResourceExhausted,
        "spade.v1.ReportObstacleRequest.box: 200 m along x",
    );
    let empty = Obstacle::Points(v1::PointCloud { points: vec![] });
    refused(
        service.report_obstacle(report(Some(empty), 0.0)).await,
        Code::InvalidArgument,
        "spade.v1.ReportObstacleRequest.points: no points",
    );
    let small = Obstacle::Box(around([0.0, 0.0, 0.0], 0.5));
    refused(
        service.report_obstacle(report(Some(small), -1.0)).await,
        Code::InvalidArgument,
        "spade.v1.ReportObstacleRequest.robot_radius_m",
    );

    let mut inverted = around([0.0, 0.0, 0.0], 0.5);
    inverted.min = Some(v1::Vec3 {
        x: 1.0,
        y: 0.0,
        z: 0.0,
    });
    refused(
        service
            .clear_region(Request::new(v1::ClearRegionRequest {
                region: Some(inverted),
                robot_radius_m: 0.0,
                reason: String::new(),
            }))
            .await,
        Code::InvalidArgument,
        "spade.v1.ClearRegionRequest.region.min.x: greater than max.x",
    );
}
