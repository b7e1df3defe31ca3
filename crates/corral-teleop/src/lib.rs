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
