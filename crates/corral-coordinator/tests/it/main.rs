//! Integration tests of the coordinator, one binary with a module per area.
//!
//! - `dashboard`: the web dashboard over HTTP and in headless Chromium.
//! - `restart`: a killed coordinator resumes from its SQLite file with exact counts.
//! - `reassign`: a dead worker's session moves to another worker within 2 s.
//! - `registry`: the registry file is reloaded while running (add, rotate, revoke).

// A test binary: a failed unwrap is a failed test, also in the helpers outside `#[test]` fns
// (which `allow-unwrap-in-tests` does not cover).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod dashboard;
mod reassign;
mod registry;
mod restart;
