//! The memory budget for requests in flight ([`Limits::max_inflight_bytes`](crate::Limits)):
//! bytes of request messages held while they are converted and applied, over all clients. A
//! request takes its encoded size before its work starts and gives it back when its answer is
//! made; one that does not fit waits for room until its deadline.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::error::RpcError;

/// Bytes are counted in units of this size: a semaphore's permits for one acquisition are a
/// `u32`, and the budget can be larger than 4 GiB.
const UNIT_BYTES: usize = 1024;

/// The budget, and the bytes held now and at most.
pub(crate) struct Budget {
    units: Arc<Semaphore>,
    budget_bytes: usize,
    held: Arc<Held>,
}

#[derive(Default)]
struct Held {
    now: AtomicUsize,
    peak: AtomicUsize,
}

/// Bytes of the budget held by one request until it drops.
pub(crate) struct BudgetHold {
    _permit: OwnedSemaphorePermit,
    bytes: usize,
    held: Arc<Held>,
}

impl Drop for BudgetHold {
    fn drop(&mut self) {
        self.held.now.fetch_sub(self.bytes, Ordering::SeqCst);
    }
}

impl Budget {
    /// A budget of `budget_bytes`, none held.
    pub fn new(budget_bytes: usize) -> Budget {
        let units = (budget_bytes / UNIT_BYTES).min(Semaphore::MAX_PERMITS);
        Budget {
            units: Arc::new(Semaphore::new(units)),
            budget_bytes,
            held: Arc::default(),
        }
    }

    /// Holds `bytes` of the budget for the request `message`, waiting for room until
    /// `deadline`.
    ///
    /// # Errors
    /// [`RpcError::OverBudget`] when `bytes` are more than the whole budget, or do not fit
    /// before `deadline`.
    pub async fn hold(
        &self,
        message: &'static str,
        bytes: usize,
        deadline: Instant,
    ) -> Result<BudgetHold, RpcError> {
        let over = |why| RpcError::OverBudget {
            message,
            bytes,
            budget: self.budget_bytes,
            why,
        };
        let units = bytes.div_ceil(UNIT_BYTES).max(1);
        let units = u32::try_from(units).map_err(|_| over("alone"))?;
        if units as usize > self.units_total() {
            return Err(over("alone"));
        }
        let acquire = self.units.clone().acquire_many_owned(units);
        let permit = match tokio::time::timeout_at(deadline.into(), acquire).await {
            Ok(Ok(permit)) => permit,
            // A closed semaphore (never closed) or the deadline: no room in time.
            Ok(Err(_)) | Err(_) => {
                return Err(over("before the deadline, with the requests in flight"));
            }
        };
        let now = self.held.now.fetch_add(bytes, Ordering::SeqCst) + bytes;
        self.held.peak.fetch_max(now, Ordering::SeqCst);
        Ok(BudgetHold {
            _permit: permit,
            bytes,
            held: self.held.clone(),
        })
    }

    fn units_total(&self) -> usize {
        self.budget_bytes / UNIT_BYTES
    }

    /// The bytes held now.
    pub fn held_bytes(&self) -> usize {
        self.held.now.load(Ordering::SeqCst)
    }

    /// The most bytes held at once so far.
    pub fn peak_bytes(&self) -> usize {
        self.held.peak.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[tokio::test]
    async fn a_request_larger_than_the_budget_is_refused_and_one_that_fits_waits_for_room() {
        let budget = Budget::new(8 * UNIT_BYTES);
        let soon = || Instant::now() + Duration::from_millis(50);
        let too_large = budget
            .hold("ApplyBatchRequest", 9 * UNIT_BYTES, soon())
            .await;
        assert!(matches!(
            too_large,
            Err(RpcError::OverBudget { why: "alone", .. })
        ));

        let first = budget
            .hold("ApplyBatchRequest", 6 * UNIT_BYTES, soon())
            .await
            .expect("fits");
        let waits = budget
            .hold("ApplyBatchRequest", 3 * UNIT_BYTES, soon())
            .await;
        assert!(
            matches!(waits, Err(RpcError::OverBudget { .. })),
            "no room before the deadline"
        );
        drop(first);
        let _second = budget
            .hold("ApplyBatchRequest", 3 * UNIT_BYTES, soon())
            .await
            .expect("room once the first is done");
        assert_eq!(budget.peak_bytes(), 6 * UNIT_BYTES);
    }
}
