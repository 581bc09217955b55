//! The handlers without the network: each `spade.v1` service called directly over a city in a
//! temporary store, every rpc at least once answered and once refused.

mod cache_lineage;
mod limits;
mod obstructions;
mod planner;
mod scene_graph;
mod store;
mod support;
mod tasks;
