//! End-to-end tests of corral: real roles, real Zenoh on loopback, real datasets read back.
//!
//! - `multiprocess`: every role as its own `corral` process, as on several machines.
//! - `inprocess`: roles as tasks of this test (each with its own Zenoh session), for tests that
//!   need to reach inside: malformed bytes, invalid actions, an archiver that cannot write.
//! - `replay`: every recorded episode re-simulates bit for bit (`corral replay`).
//! - `kill9`: the archiver and a worker killed with SIGKILL while collecting; nothing lost or
//!   doubled.
//! - `terminal`: the terminal client in a tmux pane (keys in, screen captured) and the
//!   replay client, each recording a tagged episode.
//! - `forgery`: every forgery of sessions, actions, control, events and counts that a fellow
//!   operator or a compromised host could try, on plain TCP and over mutual TLS.
//! - `provenance`: datasets of two sites verify against their coordinators' keys, and so does
//!   their merge; the archiver refuses episodes whose provenance does not hold.
//! - `checks`: the dataset assertions both share.

// Tests unwrap by design.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod checks;
mod faults;
mod forgery;
mod inprocess;
mod kill9;
mod multiprocess;
mod provenance;
mod python_client;
mod replay;
mod security;
mod terminal;
