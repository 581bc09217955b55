//! The index after pose and feature changes (a mapping session adding, moving, reclassifying
//! and removing what it saw) answers exactly as the index built again from the changed scene,
//! and a change of a level or a target asks for that rebuild.

use proptest::prelude::*;
use proptest::test_runner::Config;
use spade_model::{Layer, Node, NodeId};
use spade_planner::{MemoryScene, PoseIndex};

use crate::parts::tables;
use crate::support::city;

const CLASSES: [&str; 3] = ["crack", "window", "valve"];

/// One change a mapping session makes to the features.
#[derive(Clone, Debug)]
enum Step {
    /// A new feature under the `pose`th pose, of a class, somewhere (or nowhere: NaN).
    Add {
        pose: usize,
        class: usize,
        at: [f64; 3],
        finite: bool,
    },
    /// The `feature`th feature moved under another pose and position.
    Move {
        feature: usize,
        pose: usize,
        at: [f64; 3],
    },
    /// The `feature`th feature of another class.
    Reclassify { feature: usize, class: usize },
    /// The `feature`th feature gone.
    Remove { feature: usize },
    /// A new pose in the `level`th level, somewhere, maybe named `pose-0`.
    AddPose {
        level: usize,
        at: [f64; 3],
        yaw_rad: f64,
        default_name: bool,
    },
    /// The `pose`th pose moved (and turned), maybe into another level.
    MovePose {
        pose: usize,
        level: Option<usize>,
        at: [f64; 3],
        yaw_rad: f64,
    },
    /// The `pose`th pose gone, with its features and its edges.
    RemovePose { pose: usize },
}

fn step() -> impl Strategy<Value = Step> {
    let at = || prop::array::uniform3(-50.0..250.0_f64);
    prop_oneof![
        (
            any::<usize>(),
            0..CLASSES.len(),
            at(),
            prop::bool::weighted(0.9)
        )
            .prop_map(|(pose, class, at, finite)| Step::Add {
                pose,
                class,
                at,
                finite
            }),
        (any::<usize>(), any::<usize>(), at()).prop_map(|(feature, pose, at)| Step::Move {
            feature,
            pose,
            at
        }),
        (any::<usize>(), 0..CLASSES.len())
            .prop_map(|(feature, class)| Step::Reclassify { feature, class }),
        any::<usize>().prop_map(|feature| Step::Remove { feature }),
        (
            any::<usize>(),
            at(),
            -3.0..3.0_f64,
            prop::bool::weighted(0.2)
        )
            .prop_map(|(level, at, yaw_rad, default_name)| Step::AddPose {
                level,
                at,
                yaw_rad,
                default_name
            }),
        (
            any::<usize>(),
            prop::option::weighted(0.3, any::<usize>()),
            at(),
            -3.0..3.0_f64
        )
            .prop_map(|(pose, level, at, yaw_rad)| Step::MovePose {
                pose,
                level,
                at,
                yaw_rad
            }),
        any::<usize>().prop_map(|pose| Step::RemovePose { pose }),
    ]
}

/// The scene's nodes and edges, and the next free id.
struct Model {
    nodes: Vec<Node>,
    edges: Vec<spade_model::Edge>,
    next_id: u64,
}

impl Model {
    fn ids(&self, layer: Layer) -> Vec<NodeId> {
        self.nodes
            .iter()
            .filter(|node| node.layer() == layer)
            .map(|node| node.id)
            .collect()
    }

    fn node_mut(&mut self, id: NodeId) -> Option<&mut Node> {
        self.nodes.iter_mut().find(|node| node.id == id)
    }

    /// Applies `step`; the changes it made (before, after).
    fn apply(&mut self, step: &Step) -> Vec<(Option<Node>, Option<Node>)> {
        match step {
            Step::AddPose { .. } | Step::MovePose { .. } | Step::RemovePose { .. } => {
                self.apply_to_poses(step)
            }
            Step::Add { .. }
            | Step::Move { .. }
            | Step::Reclassify { .. }
            | Step::Remove { .. } => self.apply_to_features(step).into_iter().collect(),
        }
    }

    fn apply_to_poses(&mut self, step: &Step) -> Vec<(Option<Node>, Option<Node>)> {
        let poses = self.ids(Layer::Pose);
        let levels = self.ids(Layer::Level);
        let pick = |ids: &[NodeId], at: usize| ids.get(at % ids.len().max(1)).copied();
        let pose_fields = |yaw_rad: f64| spade_model::LayerFields::Pose { yaw_rad };
        match step {
            Step::AddPose {
                level,
                at,
                yaw_rad,
                default_name,
            } => {
                let Some(level) = pick(&levels, *level) else {
                    return Vec::new();
                };
                let id = NodeId(self.next_id);
                self.next_id += 1;
                let mut node = self
                    .nodes
                    .iter()
                    .find(|node| node.layer() == Layer::Pose)
                    .cloned()
                    .expect("a pose");
                node.id = id;
                node.parent = Some(level);
                node.name = if *default_name {
                    "pose-0".to_owned()
                } else {
                    format!("pose-new-{}", id.0)
                };
                node.position = *at;
                node.fields = pose_fields(*yaw_rad);
                if self
                    .nodes
                    .iter()
                    .any(|other| other.parent == Some(level) && other.name == node.name)
                {
                    node.name = format!("pose-new-{}", id.0);
                }
                self.nodes.push(node.clone());
                vec![(None, Some(node))]
            }
            Step::MovePose {
                pose,
                level,
                at,
                yaw_rad,
            } => {
                let Some(id) = pick(&poses, *pose) else {
                    return Vec::new();
                };
                let into = level.and_then(|level| pick(&levels, level));
                let Some(node) = self.node_mut(id) else {
                    return Vec::new();
                };
                let before = node.clone();
                if let Some(into) = into {
                    node.parent = Some(into);
                    node.name = format!("pose-moved-{}", id.0);
                }
                node.position = *at;
                node.fields = pose_fields(*yaw_rad);
                vec![(Some(before), Some(node.clone()))]
            }
            Step::RemovePose { pose } => {
                let Some(id) = pick(&poses, *pose) else {
                    return Vec::new();
                };
                let gone: Vec<NodeId> = self
                    .nodes
                    .iter()
                    .filter(|node| node.id == id || node.parent == Some(id))
                    .map(|node| node.id)
                    .collect();
                self.edges
                    .retain(|edge| !gone.contains(&edge.src) && !gone.contains(&edge.dst));
                let mut changes = Vec::new();
                // The features first, then the pose: a batch deletes children before parents.
                for node_id in gone.iter().rev() {
                    if let Some(at) = self.nodes.iter().position(|node| node.id == *node_id) {
                        changes.push((Some(self.nodes.remove(at)), None));
                    }
                }
                changes
            }
            Step::Add { .. }
            | Step::Move { .. }
            | Step::Reclassify { .. }
            | Step::Remove { .. } => Vec::new(),
        }
    }

    fn apply_to_features(&mut self, step: &Step) -> Option<(Option<Node>, Option<Node>)> {
        let poses = self.ids(Layer::Pose);
        let features = self.ids(Layer::Feature);
        let pick = |ids: &[NodeId], at: usize| ids.get(at % ids.len().max(1)).copied();
        match step {
            Step::Add {
                pose,
                class,
                at,
                finite,
            } => {
                let pose = pick(&poses, *pose)?;
                let id = NodeId(self.next_id);
                self.next_id += 1;
                let at = if *finite { *at } else { [f64::NAN, 0.0, 0.0] };
                let node = Node::feature(id, pose, &format!("f-{}", id.0), CLASSES[*class], at);
                self.nodes.push(node.clone());
                Some((None, Some(node)))
            }
            Step::Move { feature, pose, at } => {
                let (id, pose) = (pick(&features, *feature)?, pick(&poses, *pose)?);
                let node = self.node_mut(id)?;
                let before = node.clone();
                node.parent = Some(pose);
                node.position = *at;
                Some((Some(before), Some(node.clone())))
            }
            Step::Reclassify { feature, class } => {
                let node = self.node_mut(pick(&features, *feature)?)?;
                let before = node.clone();
                node.class = CLASSES[*class].to_owned();
                Some((Some(before), Some(node.clone())))
            }
            Step::Remove { feature } => {
                let id = pick(&features, *feature)?;
                let at = self.nodes.iter().position(|node| node.id == id)?;
                // Its edges go first, as a batch must delete them.
                self.edges.retain(|edge| edge.src != id && edge.dst != id);
                Some((Some(self.nodes.remove(at)), None))
            }
            Step::AddPose { .. } | Step::MovePose { .. } | Step::RemovePose { .. } => None,
        }
    }

    fn built(&self) -> PoseIndex {
        let scene = MemoryScene::new(self.nodes.clone(), self.edges.clone()).expect("a scene");
        PoseIndex::build(&scene).expect("the index")
    }
}

proptest! {
    #![proptest_config(Config { cases: 48, ..Config::default() })]

    /// Batches of feature changes applied one after another, each to the index the one before
    /// left, equal the index built from the scene they leave; applied a second time (as a
    /// rebuild that read past them sees them), they change nothing.
    #[test]
    fn feature_changes_give_the_index_built_again(
        seed in 0..1_000_u64,
        batches in prop::collection::vec(prop::collection::vec(step(), 1..6), 1..6),
    ) {
        let (city, scene) = city(6, seed, 0);
        let mut model = Model {
            nodes: city.nodes.clone(),
            edges: city.edges.clone(),
            next_id: city.nodes.len() as u64 + 1,
        };
        let mut index = PoseIndex::build(&scene).expect("the index");
        let mut earlier: Vec<(Option<Node>, Option<Node>)> = Vec::new();
        for batch in &batches {
            let changes: Vec<_> = batch.iter().flat_map(|step| model.apply(step)).collect();
            let pairs = || changes.iter().map(|(before, after)| (before.as_ref(), after.as_ref()));
            let patched = index.with_node_changes(pairs()).expect("feature changes only");
            let expected = model.built();
            let mut everything = city.clone();
            everything.nodes.clone_from(&model.nodes);
            prop_assert_eq!(tables(&patched, &everything), tables(&expected, &everything));
            prop_assert_eq!(answers(&patched, &everything), answers(&expected, &everything));
            let again = patched.with_node_changes(pairs()).expect("feature changes only");
            prop_assert_eq!(tables(&again, &everything), tables(&expected, &everything));
            // An index rebuilt from the store after this batch, given the batch before and this
            // one again (the queue a plan takes after a rebuild that read past it).
            let replayed = expected
                .with_node_changes(earlier.iter().map(|(before, after)| (before.as_ref(), after.as_ref())))
                .and_then(|index| index.with_node_changes(pairs()))
                .expect("feature changes only");
            prop_assert_eq!(tables(&replayed, &everything), tables(&expected, &everything));
            prop_assert_eq!(answers(&replayed, &everything), answers(&expected, &everything));
            earlier = changes;
            index = patched;
        }
    }
}

/// Localisation, the nodes near a point and each level's poses by distance, from points
/// around the city.
fn answers(index: &PoseIndex, city: &spade_sim::City) -> String {
    let mut out = String::new();
    for (step, node) in city.nodes.iter().enumerate().step_by(7) {
        let [x, y, z] = node.position;
        let point = [x + 0.37, y - 0.61, z];
        out += &format!(
            "{:?} {:?}\n",
            index.localize([point[0], point[1], point[2], step as f64 * 0.1], 1e6),
            index.nodes_within(point, 6.0, None, 50),
        );
    }
    for level in city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Level)
    {
        out += &format!(
            "{}: {:?}\n",
            level.id,
            index.level_poses_by_distance(level.id, level.position)
        );
    }
    out
}

#[test]
fn a_change_of_a_level_or_target_or_a_pose_of_an_unknown_level_asks_for_a_rebuild() {
    let (city, scene) = city(3, 1, 0);
    let index = PoseIndex::build(&scene).expect("the index");
    let mut lost = city
        .nodes
        .iter()
        .find(|node| node.layer() == Layer::Pose)
        .expect("a pose")
        .clone();
    lost.parent = Some(NodeId(999_999));
    assert!(index.with_node_changes([(None, Some(&lost))]).is_none());
    for layer in [Layer::Target, Layer::Level] {
        let node = city
            .nodes
            .iter()
            .find(|node| node.layer() == layer)
            .expect("a node of the layer");
        let mut moved = node.clone();
        moved.position[0] += 1.0;
        assert!(
            index
                .with_node_changes([(Some(node), Some(&moved))])
                .is_none(),
            "{layer:?}"
        );
        assert!(index.with_node_changes([(Some(node), None)]).is_none());
    }
}
