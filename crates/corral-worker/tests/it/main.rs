//! Integration tests of the worker: a real worker on a loopback router, driven over the bus as
//! an operator would, with this test standing in for the coordinator and the archiver.

// Tests unwrap by design.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod actions;
mod hello;
