//! The index's features by class, and the index after a batch that changed only poses and
//! features: the levels, targets and k-d trees are shared with the index before, the poses go
//! to its delta ([`super::delta`]) and only the feature classes the batch touched are copied,
//! so that a mapping session does not make the next plan rebuild the whole index.

use std::collections::BTreeMap;
use std::sync::Arc;

use spade_model::{Layer, Node};

use super::{FeatureClassPart, FeatureEntry, PoseIndex, finite};

/// The features the index keeps (finite positions), by class, each class by id; a class is
/// listed once it has one.
pub(super) fn features_by_class(
    groups: Vec<FeatureClassPart>,
) -> BTreeMap<String, Arc<Vec<FeatureEntry>>> {
    let mut features_by_class: BTreeMap<String, Vec<FeatureEntry>> = BTreeMap::new();
    for group in groups {
        let mut entries = group
            .features
            .into_iter()
            .filter(|feature| finite(feature.position))
            .map(|feature| FeatureEntry {
                id: feature.id,
                pose: feature.pose,
                position: feature.position,
            })
            .peekable();
        if entries.peek().is_some() {
            features_by_class
                .entry(group.class)
                .or_default()
                .extend(entries);
        }
    }
    for features in features_by_class.values_mut() {
        features.sort_unstable_by_key(|feature| feature.id);
    }
    features_by_class
        .into_iter()
        .map(|(class, features)| (class, Arc::new(features)))
        .collect()
}

/// What the index keeps of a feature node: its class and entry, if it has a parent pose and a
/// finite position (as [`features_by_class`] keeps them from the parts).
fn kept(node: &Node) -> Option<(&str, FeatureEntry)> {
    let pose = node.parent?;
    finite(node.position).then_some((
        node.class.as_str(),
        FeatureEntry {
            id: node.id,
            pose,
            position: node.position,
        },
    ))
}

impl PoseIndex {
    /// The index after nodes changed from `before` to `after` (`None`: absent), in commit
    /// order, when every node changed is a Feature or a Pose: the same as [`PoseIndex::build`]
    /// over the changed scene, sharing what the changes leave alone (the k-d trees of the whole
    /// map, the classes no feature change touches). `None` when a change is of a Level or a
    /// Target, or the poses changed since the trees were built are too many: then the index
    /// must be built again.
    ///
    /// Each change sets its node to its state after, whatever the index held of it: applying
    /// changes the index already reflects leaves it as it is.
    pub fn with_node_changes<'a>(
        &self,
        changes: impl IntoIterator<Item = (Option<&'a Node>, Option<&'a Node>)>,
    ) -> Option<PoseIndex> {
        let mut features_by_class = self.features_by_class.clone();
        let mut poses = Vec::new();
        for (before, after) in changes {
            if before
                .zip(after)
                .is_some_and(|(before, after)| before.layer() != after.layer())
            {
                return None;
            }
            match before.or(after).map(Node::layer) {
                None => continue,
                Some(Layer::Pose) => {
                    poses.push((before, after));
                    continue;
                }
                Some(Layer::Feature) => {}
                Some(Layer::Target | Layer::Level) => return None,
            }
            let Some(id) = before.or(after).map(|node| node.id) else {
                continue;
            };
            // From whichever class the index holds it in (a change it already reflects may have
            // moved it): the classes are few, each searched by id.
            remove(&mut features_by_class, id);
            if let Some((class, entry)) = after.and_then(kept) {
                let features =
                    Arc::make_mut(features_by_class.entry(class.to_owned()).or_default());
                let at = features.partition_point(|feature| feature.id < entry.id);
                features.insert(at, entry);
            }
        }
        Some(PoseIndex {
            places: self.places.clone(),
            features_by_class,
            delta: self.delta_after(&poses)?,
        })
    }
}

/// Removes feature `id` from the class that holds it, and the class once it has none.
fn remove(
    features_by_class: &mut BTreeMap<String, Arc<Vec<FeatureEntry>>>,
    id: spade_model::NodeId,
) {
    let emptied = features_by_class.iter_mut().find_map(|(class, features)| {
        let at = features
            .binary_search_by_key(&id, |feature| feature.id)
            .ok()?;
        Arc::make_mut(features).remove(at);
        Some(features.is_empty().then(|| class.clone()))
    });
    if let Some(Some(class)) = emptied {
        features_by_class.remove(&class);
    }
}
