//! Integration tests of the navigation session: one binary, a module per concern.

mod invariants;
mod scenarios;
mod scenes;
