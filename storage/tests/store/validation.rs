//! Each validation error, named after what it refuses; every refusal leaves the store as it was.

use spade_model::{
    AttrValue, Edge, EdgeId, Layer, LayerFields, Node, NodeId, Relation, RelationKind, Scope,
};
use spade_storage::{Entity, Error, Store, WriteBatch};

use crate::fixtures::{dump, open_temp, small_city};

/// Applies `build`'s batch on top of the small city and returns the refusal, checking that the
/// store did not change.
fn refuse(build: impl FnOnce(&Store, &mut WriteBatch)) -> Error {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let before = dump(&store);
    let mut batch = WriteBatch::new("test");
    build(&store, &mut batch);
    let error = store.apply(&batch).expect_err("batch must be refused");
    assert_eq!(
        dump(&store),
        before,
        "refused batch changed the store: {error}"
    );
    assert!(error.is_invalid_input(), "{error}");
    error
}

fn node(store: &Store, id: u64) -> Node {
    store.node(NodeId(id)).expect("read").expect("exists")
}

#[test]
fn missing_parent() {
    let error = refuse(|_, batch| {
        batch.upsert_node(Node::pose(NodeId(50), NodeId(99), "pose-9", [0.0; 3], 0.0));
    });
    assert!(
        matches!(
            error,
            Error::MissingParent {
                node_id: NodeId(50),
                parent_id: Some(NodeId(99))
            }
        ),
        "{error}"
    );
    assert_eq!(
        error.to_string(),
        "node 50: field parent names node 99, which does not exist"
    );

    let error = refuse(|_, batch| {
        let mut orphan = Node::pose(NodeId(50), NodeId(2), "pose-9", [0.0; 3], 0.0);
        orphan.parent = None;
        batch.upsert_node(orphan);
    });
    assert!(
        matches!(
            error,
            Error::MissingParent {
                parent_id: None,
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn parent_of_the_wrong_layer() {
    let error = refuse(|_, batch| {
        // a pose directly under a target
        batch.upsert_node(Node::pose(NodeId(50), NodeId(1), "pose-9", [0.0; 3], 0.0));
    });
    assert!(
        matches!(
            error,
            Error::ParentWrongLayer {
                node_id: NodeId(50),
                parent_id: NodeId(1),
                expected: Layer::Level,
                found: Layer::Target,
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn a_target_with_a_parent() {
    let error = refuse(|_, batch| {
        let mut target = Node::target(NodeId(50), "tree-1", "tree", [0.0; 3]);
        target.parent = Some(NodeId(1));
        batch.upsert_node(target);
    });
    assert!(
        matches!(
            error,
            Error::UnexpectedParent {
                node_id: NodeId(50),
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn duplicate_sibling_name() {
    let error = refuse(|_, batch| {
        batch.upsert_node(Node::pose(NodeId(50), NodeId(2), "pose-1", [0.0; 3], 0.0));
    });
    assert!(
        matches!(
            &error,
            Error::DuplicateSiblingName { node_id: NodeId(50), other_id: NodeId(4), name, scope: Scope::Within(NodeId(2)) }
                if name == "pose-1"
        ),
        "{error}"
    );
    // two new siblings with one name in one batch
    let error = refuse(|_, batch| {
        batch
            .upsert_node(Node::target(NodeId(50), "tree-1", "tree", [0.0; 3]))
            .upsert_node(Node::target(NodeId(51), "tree-1", "tree", [0.0; 3]));
    });
    assert!(
        matches!(
            error,
            Error::DuplicateSiblingName {
                node_id: NodeId(51),
                other_id: NodeId(50),
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn names_may_repeat_in_other_local_graphs_and_swap_in_one_batch() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    // "pose-0" exists in both levels already; swap the two pose names of level 2.
    let mut a = node(&store, 3);
    let mut b = node(&store, 4);
    std::mem::swap(&mut a.name, &mut b.name);
    let mut batch = WriteBatch::new("swap");
    batch.upsert_node(a).upsert_node(b);
    store.apply(&batch).expect("swap is valid");
    assert_eq!(
        store
            .child_by_name(Scope::Within(NodeId(2)), "pose-0")
            .expect("lookup"),
        Some(NodeId(4))
    );
    assert!(store.check_consistency().expect("check").is_consistent());
}

#[test]
fn dangling_edge_endpoint() {
    let error = refuse(|_, batch| {
        batch.upsert_edge(Edge::new(
            EdgeId(50),
            NodeId(3),
            NodeId(77),
            Relation::traversable(1.0),
        ));
    });
    assert!(
        matches!(
            error,
            Error::DanglingEndpoint {
                edge_id: EdgeId(50),
                end: "dst",
                node_id: NodeId(77)
            }
        ),
        "{error}"
    );
}

#[test]
fn relation_not_allowed_between_those_layers() {
    let error = refuse(|_, batch| {
        // traversable from a pose to a feature
        batch.upsert_edge(Edge::new(
            EdgeId(50),
            NodeId(3),
            NodeId(5),
            Relation::traversable(1.0),
        ));
    });
    assert!(
        matches!(
            error,
            Error::RelationNotAllowed {
                edge_id: EdgeId(50),
                relation: RelationKind::Traversable,
                src_layer: Layer::Pose,
                dst_layer: Layer::Feature
            }
        ),
        "{error}"
    );
}

#[test]
fn non_finite_position_and_cost() {
    let error = refuse(|_, batch| {
        batch.upsert_node(Node::pose(
            NodeId(50),
            NodeId(2),
            "pose-9",
            [0.0, f64::NAN, 0.0],
            0.0,
        ));
    });
    assert!(
        matches!(&error, Error::NonFinite { entity: Entity::Node(NodeId(50)), field } if field == "position[1]"),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.upsert_edge(Edge::new(
            EdgeId(50),
            NodeId(3),
            NodeId(4),
            Relation::traversable(f64::INFINITY),
        ));
    });
    assert!(
        matches!(&error, Error::NonFinite { entity: Entity::Edge(EdgeId(50)), field } if field == "cost"),
        "{error}"
    );
    let error = refuse(|store, batch| {
        batch.upsert_node(
            node(store, 3).with_attribute("bbox", AttrValue::Vector(vec![1.0, f64::NAN])),
        );
    });
    assert!(
        matches!(&error, Error::NonFinite { field, .. } if field == "attributes.bbox[1]"),
        "{error}"
    );
}

#[test]
fn negative_cost_or_distance() {
    let error = refuse(|_, batch| {
        batch.upsert_edge(Edge::new(
            EdgeId(50),
            NodeId(3),
            NodeId(4),
            Relation::traversable(-0.5),
        ));
    });
    assert!(
        matches!(
            error,
            Error::Negative {
                edge_id: EdgeId(50),
                field: "cost",
                ..
            }
        ),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.upsert_edge(Edge::new(
            EdgeId(50),
            NodeId(3),
            NodeId(5),
            Relation::Observational {
                confidence: 0.5,
                distance: -2.0,
            },
        ));
    });
    assert!(
        matches!(
            error,
            Error::Negative {
                field: "distance",
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn confidence_outside_zero_one() {
    for confidence in [1.5, -0.1] {
        let error = refuse(|_, batch| {
            batch.upsert_edge(Edge::new(
                EdgeId(50),
                NodeId(3),
                NodeId(5),
                Relation::Observational {
                    confidence,
                    distance: 1.0,
                },
            ));
        });
        assert!(
            matches!(error, Error::ConfidenceOutOfRange { edge_id: EdgeId(50), value } if value == confidence),
            "{error}"
        );
    }
}

#[test]
fn deleting_a_node_with_children_or_edges_without_cascade() {
    let error = refuse(|_, batch| {
        batch.delete_node(NodeId(2));
    });
    assert!(
        matches!(
            error,
            Error::NodeHasChildren {
                node_id: NodeId(2),
                child_id: NodeId(3)
            }
        ),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.delete_node(NodeId(9));
    });
    assert!(
        matches!(
            error,
            Error::NodeHasEdges {
                node_id: NodeId(9),
                edge_id: EdgeId(7)
            }
        ),
        "{error}"
    );
}

#[test]
fn deleting_what_does_not_exist() {
    let error = refuse(|_, batch| {
        batch.delete_node(NodeId(1234));
    });
    assert!(
        matches!(
            error,
            Error::NodeNotFound {
                node_id: NodeId(1234)
            }
        ),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.delete_edge(EdgeId(1234));
    });
    assert!(
        matches!(
            error,
            Error::EdgeNotFound {
                edge_id: EdgeId(1234)
            }
        ),
        "{error}"
    );
}

#[test]
fn reserved_ids_self_loops_and_empty_names() {
    let error = refuse(|_, batch| {
        batch.upsert_node(Node::target(NodeId(0), "zero", "tree", [0.0; 3]));
    });
    assert!(
        matches!(
            error,
            Error::ReservedId {
                entity: Entity::Node(NodeId(0))
            }
        ),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.upsert_edge(Edge::new(
            EdgeId(50),
            NodeId(3),
            NodeId(3),
            Relation::traversable(1.0),
        ));
    });
    assert!(
        matches!(
            error,
            Error::SelfLoop {
                edge_id: EdgeId(50),
                node_id: NodeId(3)
            }
        ),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.upsert_node(Node::target(NodeId(50), "", "tree", [0.0; 3]));
    });
    assert!(
        matches!(
            error,
            Error::EmptyName {
                node_id: NodeId(50)
            }
        ),
        "{error}"
    );
}

#[test]
fn parents_and_layers_do_not_change() {
    let error = refuse(|store, batch| {
        let mut moved = node(store, 4);
        moved.parent = Some(NodeId(7));
        batch.upsert_node(moved);
    });
    assert!(
        matches!(
            error,
            Error::ParentChanged {
                node_id: NodeId(4),
                ..
            }
        ),
        "{error}"
    );
    let error = refuse(|store, batch| {
        let mut changed = node(store, 5);
        changed.fields = LayerFields::Pose { yaw_rad: 0.0 };
        changed.parent = Some(NodeId(2));
        batch.upsert_node(changed);
    });
    assert!(
        matches!(
            error,
            Error::LayerChanged {
                node_id: NodeId(5),
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn transition_levels_must_be_levels_of_their_target() {
    let error = refuse(|store, batch| {
        let mut target = node(store, 1);
        // level 7 belongs to the car
        target.fields = LayerFields::Target {
            inspection: spade_model::InspectionStatus::Pending,
            transition_level: Some(NodeId(7)),
        };
        batch.upsert_node(target);
    });
    assert!(
        matches!(
            error,
            Error::InvalidTransitionLevel {
                target_id: NodeId(1),
                level_id: NodeId(7)
            }
        ),
        "{error}"
    );
    let error = refuse(|_, batch| {
        batch.delete_node_cascade(NodeId(2));
    });
    assert!(
        matches!(
            error,
            Error::TransitionLevelDeleted {
                target_id: NodeId(1),
                level_id: NodeId(2)
            }
        ),
        "{error}"
    );
}
