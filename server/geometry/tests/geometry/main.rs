//! The geometric layer's integration tests: one binary, a module per concern.

mod collision;
mod map;
mod props;
mod search;
mod support;
mod timing;
