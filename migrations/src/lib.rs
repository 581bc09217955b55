//! Schema migrations of the SPADE store, run at open.
//!
//! A store records its schema version in its `meta` tree. [`open`] reads it, applies every
//! step newer than it in order (each step records its version when done, so a crash between
//! steps resumes at the next one), and hands back a [`Store`]. Each step is idempotent: run on a
//! store it already migrated, it changes nothing. Steps read old values through frozen copies of
//! the types they were written with (see [`frozen`]), never through today's model.
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let dir = tempfile::tempdir()?;
//! let store = spade_migrations::open(dir.path())?;
//! assert_eq!(store.stats()?.schema_version, spade_storage::SCHEMA_VERSION);
//! # Ok(()) }
//! ```

use std::path::Path;

use spade_storage::{RawStore, Store};

pub use spade_storage::{Error, Result};

pub mod frozen;
mod step_0001_initial;
mod step_0002_projection_index;
mod step_0003_change_reasons;
mod step_0004_nodes_revision;
mod step_0005_cache_database;
mod step_0006_store_lineage;
mod step_0007_edge_attributes;

/// One schema step.
pub struct Step {
    /// The version a store has once this step ran.
    pub version: u32,
    /// What the step does.
    pub name: &'static str,
    /// The step; idempotent.
    pub apply: fn(&RawStore) -> Result<()>,
}

/// Every step, in order. The last one's version is [`spade_storage::SCHEMA_VERSION`].
pub const STEPS: &[Step] = &[
    Step {
        version: 1,
        name: step_0001_initial::NAME,
        apply: step_0001_initial::apply,
    },
    Step {
        version: 2,
        name: step_0002_projection_index::NAME,
        apply: step_0002_projection_index::apply,
    },
    Step {
        version: 3,
        name: step_0003_change_reasons::NAME,
        apply: step_0003_change_reasons::apply,
    },
    Step {
        version: 4,
        name: step_0004_nodes_revision::NAME,
        apply: step_0004_nodes_revision::apply,
    },
    Step {
        version: 5,
        name: step_0005_cache_database::NAME,
        apply: step_0005_cache_database::apply,
    },
    Step {
        version: 6,
        name: step_0006_store_lineage::NAME,
        apply: step_0006_store_lineage::apply,
    },
    Step {
        version: 7,
        name: step_0007_edge_attributes::NAME,
        apply: step_0007_edge_attributes::apply,
    },
];

/// The newest version the steps reach.
pub fn latest_version() -> u32 {
    STEPS.last().map_or(0, |step| step.version)
}

/// Opens the store at `path` (creating an empty one if there is none), migrating it to the
/// current schema first.
///
/// # Errors
/// [`Error::SchemaTooNew`] for a store written by newer code (it is left untouched),
/// [`Error::FormatMismatch`] for another value format, [`Error::Engine`] if sled cannot open
/// it, or the error of a failing step (the store then keeps the version of the last step that
/// succeeded).
pub fn open(path: &Path) -> Result<Store> {
    let raw = RawStore::open(path)?;
    migrate_to(&raw, latest_version())?;
    Store::from_raw(raw)
}

/// Runs the steps after the store's version up to and including `target`; returns the
/// versions applied.
///
/// # Errors
/// As [`open`].
pub fn migrate_to(raw: &RawStore, target: u32) -> Result<Vec<u32>> {
    let found = raw.schema_version()?.unwrap_or(0);
    if found > latest_version() {
        return Err(Error::SchemaTooNew {
            found,
            supported: latest_version(),
        });
    }
    raw.check_format()?;
    let mut applied = Vec::new();
    for step in STEPS
        .iter()
        .filter(|step| step.version > found && step.version <= target)
    {
        tracing::info!(version = step.version, step = step.name, "migrating store");
        (step.apply)(raw)?;
        raw.set_schema_version(step.version)?;
        applied.push(step.version);
    }
    Ok(applied)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_ordered_and_reach_the_current_schema() {
        let versions: Vec<u32> = STEPS.iter().map(|step| step.version).collect();
        let expected: Vec<u32> = (1..=STEPS.len() as u32).collect();
        assert_eq!(versions, expected);
        assert_eq!(latest_version(), spade_storage::SCHEMA_VERSION);
    }
}
