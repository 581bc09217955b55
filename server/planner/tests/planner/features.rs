//! The index after feature changes (a mapping session adding, moving, reclassifying and removing
//! what it saw) answers exactly as the index built again from the changed scene, and a change
//! of any other layer asks for that rebuild.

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
}

fn step() -> impl Strategy<Value = Step> {
    let at = prop::array::uniform3(-50.0..250.0_f64);
    prop_oneof![
        (
            any::<usize>(),
            0..CLASSES.len(),
            at.clone(),
            prop::bool::weighted(0.9)
        )
            .prop_map(|(pose, class, at, finite)| Step::Add {
                pose,
                class,
                at,
                finite
            }),
        (any::<usize>(), any::<usize>(), at).prop_map(|(feature, pose, at)| Step::Move {
            feature,
            pose,
            at
        }),
        (any::<usize>(), 0..CLASSES.len())
            .prop_map(|(feature, class)| Step::Reclassify { feature, class }),
        any::<usize>().prop_map(|feature| Step::Remove { feature }),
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

    /// Applies `step`; the change it made (before, after), if any.
    fn apply(&mut self, step: &Step) -> Option<(Option<Node>, Option<Node>)> {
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
        for batch in &batches {
            let changes: Vec<_> = batch.iter().filter_map(|step| model.apply(step)).collect();
            let pairs = || changes.iter().map(|(before, after)| (before.as_ref(), after.as_ref()));
            let patched = index.with_node_changes(pairs()).expect("feature changes only");
            let expected = model.built();
            let mut everything = city.clone();
            everything.nodes.clone_from(&model.nodes);
            prop_assert_eq!(tables(&patched, &everything), tables(&expected, &everything));
            let again = patched.with_node_changes(pairs()).expect("feature changes only");
            prop_assert_eq!(tables(&again, &everything), tables(&expected, &everything));
            index = patched;
        }
    }
}

#[test]
fn a_change_of_a_pose_level_or_target_asks_for_a_rebuild() {
    let (city, scene) = city(3, 1, 0);
    let index = PoseIndex::build(&scene).expect("the index");
    for layer in [Layer::Target, Layer::Level, Layer::Pose] {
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
