//! The background scrub: every `operations.scrub_every_s`, every record of the store read back
//! and checked ([`spade_storage::Store::scrub`]) at `operations.scrub_bytes_per_s`, on the
//! blocking pool, stopping when the server shuts down. What it finds goes to the log (an error
//! naming each damaged record's tree and key) and to the metrics
//! ([`crate::telemetry::SCRUB_DAMAGED`], [`crate::telemetry::SCRUBS`]). Damage is reported, not
//! repaired: a damaged record is answered `DATA_LOSS` by the calls that read it, and the
//! operator restores the store from a backup (the README's "Power loss and damage").

use std::sync::Arc;
use std::time::{Duration, Instant};

use spade_storage::{ScrubPace, ScrubReport};

use crate::config::Operations;
use crate::state::State;
use crate::telemetry::{SCRUB_DAMAGED, SCRUBS};

/// Starts the scrub of `state`'s store as `operations` says; none when `scrub_every_s` is 0.
pub(crate) fn spawn(state: &Arc<State>, operations: &Operations) {
    if operations.scrub_every_s == 0 {
        return;
    }
    let every = Duration::from_secs(operations.scrub_every_s);
    let bytes_per_s = operations.scrub_bytes_per_s;
    let state = state.clone();
    tokio::spawn(async move {
        let mut stopping = state.shutdown.clone();
        loop {
            let stopped = stopping.wait_for(|stopping| *stopping);
            if tokio::time::timeout(every, stopped).await.is_ok() {
                return;
            }
            let scrubbing = state.clone();
            let scrubbed = tokio::task::spawn_blocking(move || {
                let started = Instant::now();
                let stop = || *scrubbing.shutdown.borrow();
                let pace = ScrubPace {
                    bytes_per_s: Some(bytes_per_s),
                    stop: &stop,
                };
                (scrubbing.store.scrub(&pace), started.elapsed())
            })
            .await;
            match scrubbed {
                Ok((Ok(report), took)) => report_scrub(&report, took),
                Ok((Err(error), _)) => {
                    tracing::error!(%error, "the scrub could not run");
                    metrics::counter!(SCRUBS, "outcome" => "failed").increment(1);
                }
                Err(error) => {
                    tracing::error!(%error, "the scrub's thread failed");
                    metrics::counter!(SCRUBS, "outcome" => "failed").increment(1);
                }
            }
        }
    });
}

/// Logs what a scrub found and sets its metrics.
fn report_scrub(report: &ScrubReport, took: Duration) {
    let records: u64 = report.records.iter().map(|(_, records)| records).sum();
    if report.stopped {
        tracing::info!(records, "scrub stopped: the server is shutting down");
        return;
    }
    metrics::gauge!(SCRUB_DAMAGED).set(report.damaged as f64);
    if report.is_clean() {
        metrics::counter!(SCRUBS, "outcome" => "clean").increment(1);
        tracing::info!(
            records,
            bytes = report.bytes,
            digests = report.digests_checked,
            took_ms = took.as_millis() as u64,
            "scrub: every record read back and checked, none damaged"
        );
        return;
    }
    metrics::counter!(SCRUBS, "outcome" => "damaged").increment(1);
    for damage in &report.damage {
        tracing::error!(
            tree = damage.tree,
            key = ?damage.key,
            problem = %damage.problem,
            "scrub: damaged record"
        );
    }
    tracing::error!(
        damaged = report.damaged,
        listed = report.damage.len(),
        records,
        "scrub: damaged records found; calls that read them answer DATA_LOSS; restore the \
         store from a backup"
    );
}
