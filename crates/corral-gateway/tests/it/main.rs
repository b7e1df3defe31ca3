//! The web gateway against a real system in-process: the page's assets over HTTP, the
//! WebSocket protocol driven by the Rust probe (login, refusal, bad messages, episodes, a tab
//! closing), and the page itself in headless Chromium.

// Tests unwrap by design: a failed precondition is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod browser;
mod common;
mod websocket;
