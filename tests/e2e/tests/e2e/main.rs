//! End-to-end tests: a real server on `127.0.0.1:0`, real clients over loopback TCP.

mod bad_input;
mod grpcurl;
mod import;
mod limits;
mod navigate;
mod security;
mod service;
mod support;
