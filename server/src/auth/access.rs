//! Who may call each rpc: the one table the token check reads.
//!
//! Every rpc the server answers is listed by its path (`/package.Service/Method`), with the
//! roles whose tokens may call it; `admin` may call every rpc. A path that is not listed (a
//! service added without a row here) is `admin`'s alone, so that forgetting a row never opens
//! an rpc; a test fails on every rpc of the served descriptors that has no row.

use super::Role;
use Role::{Navigate, Read, Write};

/// What a call of one rpc needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Anyone, with or without a token: health checks (load balancers and orchestrators probe
    /// them without credentials).
    Open,
    /// A token with one of these roles (or `admin`).
    Roles(&'static [Role]),
}

/// Every rpc served, and who may call it.
pub const RPCS: &[(&str, Access)] = &[
    // Health stays open.
    ("/grpc.health.v1.Health/Check", Access::Open),
    ("/grpc.health.v1.Health/Watch", Access::Open),
    // Reflection tells what the API is: as much as a reader may know.
    (
        "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
        Access::Roles(&[Read]),
    ),
    (
        "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
        Access::Roles(&[Read]),
    ),
    // Queries of the scene graph: read.
    ("/spade.v1.SceneGraph/GetNode", Access::Roles(&[Read])),
    ("/spade.v1.SceneGraph/GetEdge", Access::Roles(&[Read])),
    ("/spade.v1.SceneGraph/ListChildren", Access::Roles(&[Read])),
    ("/spade.v1.SceneGraph/FindByName", Access::Roles(&[Read])),
    ("/spade.v1.SceneGraph/FindAllByName", Access::Roles(&[Read])),
    ("/spade.v1.SceneGraph/FindByClass", Access::Roles(&[Read])),
    ("/spade.v1.SceneGraph/FindByLayer", Access::Roles(&[Read])),
    (
        "/spade.v1.SceneGraph/NodesWithinRadius",
        Access::Roles(&[Read]),
    ),
    ("/spade.v1.SceneGraph/EdgesOf", Access::Roles(&[Read])),
    ("/spade.v1.Tasks/Subsample", Access::Roles(&[Read])),
    // History: read.
    ("/spade.v1.Store/GetStats", Access::Roles(&[Read])),
    ("/spade.v1.Store/GetRevision", Access::Roles(&[Read])),
    ("/spade.v1.Store/GetChange", Access::Roles(&[Read])),
    ("/spade.v1.Store/Import", Access::Roles(&[Write])),
    // Plans: a reader's and a robot's.
    ("/spade.v1.Planner/Plan", Access::Roles(&[Read, Navigate])),
    // A navigation writes the statuses its robot finds: navigate.
    ("/spade.v1.Planner/Navigate", Access::Roles(&[Navigate])),
    // Obstruction reports: a robot's (navigate) and a perception pipeline's (write).
    (
        "/spade.v1.Obstructions/ReportObstacle",
        Access::Roles(&[Navigate, Write]),
    ),
    (
        "/spade.v1.Obstructions/ClearRegion",
        Access::Roles(&[Navigate, Write]),
    ),
    // Batches and status writes: write.
    (
        "/spade.v1.Obstructions/SetEdgeStatus",
        Access::Roles(&[Write]),
    ),
    ("/spade.v1.SceneGraph/ApplyBatch", Access::Roles(&[Write])),
];

/// What a call of `path` needs: its row, or `admin` for a path without one.
pub fn access(path: &str) -> Access {
    RPCS.iter()
        .find(|(rpc, _)| *rpc == path)
        .map_or(Access::Roles(&[]), |(_, access)| *access)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use prost::Message;

    use super::*;

    /// Every rpc of the descriptor sets the server serves, as paths.
    fn served_rpcs() -> BTreeSet<String> {
        let sets = [
            spade_proto::FILE_DESCRIPTOR_SET,
            tonic_health::pb::FILE_DESCRIPTOR_SET,
            tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET,
            tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET,
        ];
        let mut rpcs = BTreeSet::new();
        for encoded in sets {
            let set = prost_types::FileDescriptorSet::decode(encoded).expect("a descriptor set");
            for file in set.file {
                let package = file.package().to_owned();
                for service in &file.service {
                    for method in &service.method {
                        rpcs.insert(format!("/{package}.{}/{}", service.name(), method.name()));
                    }
                }
            }
        }
        rpcs
    }

    #[test]
    fn every_served_rpc_has_a_row_and_every_row_is_served() {
        let served = served_rpcs();
        let listed: BTreeSet<String> = RPCS.iter().map(|(rpc, _)| (*rpc).to_owned()).collect();
        let missing: Vec<&String> = served.difference(&listed).collect();
        let stale: Vec<&String> = listed.difference(&served).collect();
        assert!(
            missing.is_empty(),
            "rpcs without a row in auth::access::RPCS: {missing:?}"
        );
        assert!(stale.is_empty(), "rows of rpcs not served: {stale:?}");
        assert_eq!(listed.len(), RPCS.len(), "a row is listed twice");
    }

    #[test]
    fn only_health_is_open_and_an_unlisted_path_is_admins() {
        for (rpc, access) in RPCS {
            let open = *access == Access::Open;
            assert_eq!(open, rpc.starts_with("/grpc.health.v1."), "{rpc}");
        }
        assert_eq!(access("/spade.v1.Store/Compact"), Access::Roles(&[]));
    }
}
