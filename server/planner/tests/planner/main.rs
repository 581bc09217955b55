//! The planner's integration tests: one binary, one module per concern.

mod features;
mod grammar;
mod localize;
mod overlay;
mod parts;
mod props;
mod reasons;
mod regressions;
mod replanning;
mod support;
mod walk;
mod warnings;
mod yen;
