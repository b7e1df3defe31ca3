//! Integration tests of the corral wire codec: round trips and rejections over generated
//! messages of every type, and the machine-readable schema in `docs/protocol.md` checked against
//! the Rust types. (The hex test vectors of the same document are checked by unit tests in
//! `src/codec.rs`.)

// A test binary: a failed unwrap is a failed test, also in the helpers outside `#[test]` fns
// (which `allow-unwrap-in-tests` does not cover).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod clip;
mod rejection;
mod roundtrip;
mod schema;
mod strategies;
