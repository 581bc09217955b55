//! I/O errors inside sled's log write, through its `failpoints` feature: `buffer write` fails
//! the write of a log buffer before any byte of it reaches the file (a write error: EIO,
//! ENOSPC), `buffer write post` fails it after the write and its `sync_file_range` returned
//! (a sync that reports failure although the bytes may be on disk). Either sets sled's global
//! error: the open store refuses every write after it, until it is reopened.

use spade_crash::workload::Batch;
use tonic::Code;

use crate::support::{Found, apply, consistent, found, one_at_a_time, start};

/// What one failpoint did, for the outcome table.
struct Outcome {
    failed_write: Code,
    /// A read of the failed batch's target before the restart: found, or the read's code.
    read_before_restart: Result<bool, Code>,
    next_write: Result<(), Code>,
    shutdown_ok: bool,
    after_reopen: Vec<Found>,
}

/// Writes A, arms `failpoint`, writes B and C, shuts down, reopens; what each step saw.
async fn inject(failpoint: &'static str) -> Outcome {
    let folder = tempfile::tempdir().expect("tempdir");
    let db = folder.path().join("store");
    let served = start(&db).await.expect("a fresh store opens");
    let batches = [
        Batch::numbered(1, 80),
        Batch::numbered(2, 80),
        Batch::numbered(3, 80),
    ];
    let [acknowledged, failed, next] = &batches;
    apply(&served.client, acknowledged)
        .await
        .expect("acknowledged before the fault");
    sled::fail::set(failpoint, 1);
    let failed_write = apply(&served.client, failed).await;
    let read_before_restart = read_target(&served.client, failed).await;
    let next_write = apply(&served.client, next).await;
    sled::fail::reset();
    let shutdown_ok = served.stop().await.is_ok();
    let reopened = start(&db).await.expect("the store reopens after the fault");
    let after_reopen = found(&reopened.client, &[acknowledged, failed, next]).await;
    reopened
        .stop()
        .await
        .expect("a clean shutdown after reopening");
    assert!(consistent(&db), "spade check after {failpoint}");
    let Err(failed_write) = failed_write else {
        panic!("a write whose log write failed ({failpoint}) was acknowledged");
    };
    Outcome {
        failed_write,
        read_before_restart,
        next_write,
        shutdown_ok,
        after_reopen,
    }
}

async fn read_target(client: &spade_client::Client, batch: &Batch) -> Result<bool, Code> {
    let mut client = client.clone();
    let request = spade_client::v1::GetNodeRequest {
        node_id: batch.key.target_id(),
    };
    match client.scene_graph.get_node(request).await {
        Ok(_) => Ok(true),
        Err(status) if status.code() == Code::NotFound => Ok(false),
        Err(status) => Err(status.code()),
    }
}

/// The promise: A survives; B is refused UNAVAILABLE or DATA_LOSS and is whole or absent; C
/// likewise, unless acknowledged (then it survives).
fn assert_promise(failpoint: &str, outcome: &Outcome) {
    eprintln!(
        "fault {failpoint:?}: the write saw {:?}, a read of it then found it {:?}, the next write {:?}, shutdown ok {}; after reopen: acknowledged {:?}, failed {:?}, next {:?}",
        outcome.failed_write,
        outcome.read_before_restart,
        outcome.next_write,
        outcome.shutdown_ok,
        outcome.after_reopen[0],
        outcome.after_reopen[1],
        outcome.after_reopen[2],
    );
    assert!(
        matches!(outcome.failed_write, Code::Unavailable | Code::DataLoss),
        "{failpoint}: {:?}",
        outcome.failed_write
    );
    assert_eq!(
        outcome.after_reopen[0],
        Found::Whole,
        "{failpoint}: acknowledged batch"
    );
    assert_ne!(
        outcome.after_reopen[1],
        Found::Partial,
        "{failpoint}: failed batch"
    );
    match outcome.next_write {
        Ok(()) => assert_eq!(
            outcome.after_reopen[2],
            Found::Whole,
            "{failpoint}: next batch"
        ),
        Err(code) => {
            assert!(
                matches!(code, Code::Unavailable | Code::DataLoss),
                "{failpoint}: {code:?}"
            );
            assert_ne!(
                outcome.after_reopen[2],
                Found::Partial,
                "{failpoint}: next batch"
            );
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_write_that_fails_is_answered_unavailable_and_the_store_reopens() {
    let _one = one_at_a_time().await;
    let outcome = inject("buffer write").await;
    assert_promise("buffer write", &outcome);
    assert_eq!(
        outcome.after_reopen[1],
        Found::Absent,
        "never written, so absent"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sync_that_fails_after_the_write_is_answered_unavailable_and_the_store_reopens() {
    let _one = one_at_a_time().await;
    let outcome = inject("buffer write post").await;
    assert_promise("buffer write post", &outcome);
}
