//! The fuzz targets, one module each; `spade_fuzz::run` sets their case count and seed.

mod batch;
mod goal;
mod migration;
mod snapshot;
mod spark_dsg;
mod stored;
mod wire;
