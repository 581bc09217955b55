//! Integration tests of the navigation session: one binary, a module per concern.

mod flushing;
mod invariants;
mod reuse;
mod scenarios;
mod scenes;
