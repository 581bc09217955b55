//! Reads back what the store holds of each batch: every id of its universe through `GetNode`
//! and `GetEdge` (the primary records, not an index), a few readers at once.

use std::collections::BTreeMap;

use spade_client::{Client, v1};
use tokio::task::JoinSet;
use tonic::Code;

use crate::workload::{BatchKey, Snapshot, Universe};

/// Readers at once: enough to keep the server's blocking pool busy on two cores.
const READERS: usize = 8;

#[derive(Clone, Copy)]
enum Record {
    Node(u64),
    Edge(u64),
}

enum Found {
    Node(v1::Node),
    Edge(v1::Edge),
}

/// What the store holds of each batch of `universes`.
///
/// # Errors
/// The first read that fails other than with NOT_FOUND.
pub async fn read(
    client: &Client,
    universes: &[(BatchKey, Universe)],
) -> Result<BTreeMap<BatchKey, Snapshot>, tonic::Status> {
    let mut records: Vec<Record> = Vec::new();
    for (_, universe) in universes {
        records.extend(universe.node_ids.iter().map(|&id| Record::Node(id)));
        records.extend(universe.edge_ids.iter().map(|&id| Record::Edge(id)));
    }
    let share = records.len().div_ceil(READERS).max(1);
    let mut readers = JoinSet::new();
    for part in records.chunks(share) {
        let part = part.to_vec();
        let mut client = client.clone();
        readers.spawn(async move { read_part(&mut client, part).await });
    }
    let mut snapshots: BTreeMap<BatchKey, Snapshot> = universes
        .iter()
        .map(|(key, _)| (*key, Snapshot::default()))
        .collect();
    while let Some(part) = readers.join_next().await {
        let part = part.map_err(|error| tonic::Status::internal(error.to_string()))??;
        for found in part {
            match found {
                Found::Node(node) => {
                    let snapshot = snapshots.entry(BatchKey::of_id(node.id)).or_default();
                    snapshot.nodes.insert(node.id, node);
                }
                Found::Edge(edge) => {
                    let snapshot = snapshots.entry(BatchKey::of_id(edge.id)).or_default();
                    snapshot.edges.insert(edge.id, edge);
                }
            }
        }
    }
    Ok(snapshots)
}

async fn read_part(client: &mut Client, records: Vec<Record>) -> Result<Vec<Found>, tonic::Status> {
    let mut found = Vec::new();
    for record in records {
        let answer = match record {
            Record::Node(node_id) => client
                .scene_graph
                .get_node(v1::GetNodeRequest { node_id })
                .await
                .map(|node| Found::Node(node.into_inner())),
            Record::Edge(edge_id) => client
                .scene_graph
                .get_edge(v1::GetEdgeRequest { edge_id })
                .await
                .map(|edge| Found::Edge(edge.into_inner())),
        };
        match answer {
            Ok(record) => found.push(record),
            Err(status) if status.code() == Code::NotFound => {}
            Err(status) => return Err(status),
        }
    }
    Ok(found)
}
