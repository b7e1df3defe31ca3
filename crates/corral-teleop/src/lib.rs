//! Teleop clients: what a human operator's side of a session needs, without the simulator.
//!
//! - [`client`]: the protocol side of any client: joining through the coordinator, the session's
//!   capability and MACs ([`auth`]), control requests, and [`client::drive`], the loop that turns
//!   input into actions and observations into frames (shared by the terminal client and the web
//!   gateway).
//! - [`input`]: key and gamepad input mapped to actions for any action space (pure; every
//!   action leaves clipped by the one rule, `ActionSpace::clip` in `corral_wire`).
//! - [`terminal`]: the ratatui client (`corral teleop`); [`gamepad`]: gilrs input.
//!
//! The scripted operator (`corral teleop --bot`) is `corral-bot`, which adds the simulator's
//! experts; this crate does not depend on the simulator (nor link the physics engine), so
//! neither the terminal client nor the gateway does.
//!
//! ```
//! use corral_teleop::input::Mapping;
//! let mapping = Mapping::builtin();
//! # let _ = mapping;
//! ```

pub mod auth;
pub mod client;
mod error;
pub mod gamepad;
pub mod input;
pub mod terminal;

pub use error::TeleopError;
pub use input::{Mapper, Mapping, PadButton, PadState, UiCommand, key_from_browser_code};

/// Percentile of a sample of durations (nearest rank); `None` for an empty sample.
pub fn percentile(sorted: &[std::time::Duration], p: f64) -> Option<std::time::Duration> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::percentile;
    use std::time::Duration;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<Duration> = (1..=100).map(Duration::from_micros).collect();
        assert_eq!(percentile(&v, 50.0), Some(Duration::from_micros(50)));
        assert_eq!(percentile(&v, 99.0), Some(Duration::from_micros(99)));
        assert_eq!(percentile(&v, 100.0), Some(Duration::from_micros(100)));
        assert_eq!(percentile(&v[..1], 99.0), Some(Duration::from_micros(1)));
        assert_eq!(percentile(&[], 50.0), None);
    }
}
