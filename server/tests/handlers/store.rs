//! `spade.v1.Store`: stats, revision and change records; a damaged counter answers DATA_LOSS.

use spade_model::Layer;
use spade_proto::v1::{self, store_server::Store};
use tonic::{Code, Request};

use crate::support::{Fixture, answer, refused};

#[tokio::test]
async fn get_stats_and_get_revision_answer_the_store_as_it_is() {
    let fixture = Fixture::new();
    let store = &fixture.services.store;
    let stats = answer(
        store.get_stats(Request::new(v1::GetStatsRequest {})).await,
        "stats",
    );
    assert_eq!(stats.revision, 1);
    assert_eq!(stats.targets, fixture.targets().len() as u64);
    assert_eq!(stats.poses, fixture.nodes_in(Layer::Pose).len() as u64);
    assert_eq!(stats.active_navigations, 0);
    let revision = answer(
        store
            .get_revision(Request::new(v1::GetRevisionRequest {}))
            .await,
        "the revision",
    );
    assert_eq!(revision.revision, 1);
}

#[tokio::test]
async fn get_stats_and_get_revision_answer_data_loss_for_a_damaged_revision_counter() {
    // Neither takes a field that can be wrong: only the store can fail them.
    let fixture = Fixture::new();
    fixture.damage("meta", b"revision");
    let store = &fixture.services.store;
    refused(
        store.get_stats(Request::new(v1::GetStatsRequest {})).await,
        Code::DataLoss,
        "corrupt store",
    );
    refused(
        store
            .get_revision(Request::new(v1::GetRevisionRequest {}))
            .await,
        Code::DataLoss,
        "corrupt store",
    );
}

#[tokio::test]
async fn get_change_answers_a_revision_s_record_or_not_found() {
    let fixture = Fixture::new();
    let store = &fixture.services.store;
    let record = answer(
        store
            .get_change(Request::new(v1::GetChangeRequest { revision: 1 }))
            .await,
        "the first record",
    );
    assert_eq!(record.session, "handlers");
    assert_eq!(record.node_ids.len(), fixture.city.nodes.len());
    assert!(record.node_ids.is_sorted());
    for revision in [0, 2] {
        refused(
            store
                .get_change(Request::new(v1::GetChangeRequest { revision }))
                .await,
            Code::NotFound,
            &format!("no revision {revision} in the store"),
        );
    }
}
