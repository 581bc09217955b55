//! The planner's integration tests: one binary, one module per concern.

mod grammar;
mod localize;
mod parts;
mod props;
mod regressions;
mod replanning;
mod support;
mod walk;
mod yen;
