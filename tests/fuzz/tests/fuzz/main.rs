//! The fuzz targets, one module each; `spade_fuzz::run` sets their case count and seed.
//!
//! The spark-dsg reader is not a target yet: it does not exist. When it does, it gets a module
//! here fed valid exports with the corruptions of `spade_fuzz::corrupted`.

mod batch;
mod goal;
mod migration;
mod snapshot;
mod stored;
mod wire;
