//! Human input → actions, for any action space. Pure: no I/O, no clock of its own (every call
//! takes `now`), no async.
//!
//! A [`Mapping`] (parsed from `config/teleop.toml`, embedded in the binary, optionally layered
//! with a file of the same shape) says which key and gamepad input drives which axis or gives
//! which command, per action-space kind with a section per embodiment on top, and how motion
//! feels. A [`Mapper`] applies it to one session's action space:
//!
//! - **Speeds in physical units.** A held key (or a fully deflected stick) asks for full speed:
//!   `translation_m_s`, `rotation_rad_s` (end-effector deltas: per control tick the delta is
//!   speed × `1 / control_rate_hz`), `joint_speed` (joint positions: the jogged joint's target
//!   moves by speed × tick), `effort_fraction` of the effort limit (joint efforts).
//! - **Smoothing and rate limit.** Each axis's command (a fraction of full speed, -1..1)
//!   follows its target through a first-order filter with time constant `smoothing_s`, and
//!   changes by at most `tick / ramp_s` per tick.
//! - **Dead-man.** An axis nothing drives stops at once (no smoothing tail): with nothing held,
//!   end-effector deltas are zero, joint-position targets hold where they are, efforts are
//!   zero, and a discrete space gets its neutral (below).
//! - **Clipping.** Every action leaves clipped to the space's bounds by the one rule,
//!   [`ActionSpace::clip`] with [`Unclippable::Neutral`] (a non-finite value becomes the bound
//!   nearest 0, a discrete choice past the end the last one, an end-effector gripper value the
//!   space has no dimension for is dropped); [`Mapper::clipped`] says whether the last one had
//!   to be.
//! - **Joint jog.** Joint-position targets start from the measured joints
//!   ([`Mapper::reset`]), move only while a joint is jogged, never run more than
//!   `joint_max_lead` ahead of the measured joint, and hold when released.
//! - **Gripper.** A toggle, open at every [`Mapper::reset`], kept across motion.
//! - **Discrete neutral.** With neither or both directions held, an odd `n` gets the middle
//!   choice (no push); an even `n` alternates between the two middle choices tick by tick
//!   (for the cart-pole, -10 N and +10 N: zero net push over any two ticks).
//!
//! **Key holds without release events.** Browsers and terminals speaking the kitty keyboard
//! protocol report key releases; plain terminals (SSH) report only presses and the keyboard's
//! auto-repeat. There ([`Mapper::set_release_events`]`(false)`) a key counts as held until
//! `hold_first_s` (0.55 s) after its first press, which covers the usual repeat delay; once it
//! has auto-repeated, until `hold_repeat_factor` (2.5) observed repeat intervals after its last
//! repeat, clamped to `[hold_min_s, hold_max_s]` (0.1..0.55 s). So a released key stops within
//! about 80–100 ms at a 30 Hz repeat rate, and within 0.55 s after a single tap. Terminals
//! repeat only the last key pressed: holding two keys at once moves both only until the first
//! one's window ends (use the browser, a kitty-protocol terminal or a gamepad for combined
//! motions).
//!
//! ```
//! use std::time::{Duration, Instant};
//! use corral_teleop::input::{Mapper, Mapping};
//! use corral_wire::record::{ActionKind, ActionSpace, RobotState, Unclippable};
//! use corral_wire::teleop_to_worker::ActionPayload;
//!
//! let space = ActionSpace {
//!     kind: ActionKind::JointEfforts,
//!     low: vec![-2.0],
//!     high: vec![2.0],
//!     names: vec!["hinge".into()],
//! };
//! let mut mapper = Mapper::new(&Mapping::builtin(), "pendulum", &space, 20.0).unwrap();
//! let t0 = Instant::now();
//! mapper.key("a", true, t0);
//! let mut torque = 0.0;
//! for k in 0..20 {
//!     if let ActionPayload::JointEfforts(u) = mapper.action(t0 + Duration::from_millis(50 * k)) {
//!         torque = u[0];
//!     }
//! }
//! assert!((torque - 2.0).abs() < 1e-6, "full counter-clockwise torque, got {torque}");
//! mapper.key("a", false, t0 + Duration::from_secs(1));
//! assert_eq!(mapper.action(t0 + Duration::from_secs(1)), ActionPayload::JointEfforts(vec![0.0]));
//! ```

mod keys;
mod mapper;
mod mapping;
#[cfg(test)]
mod tests;

pub use keys::*;
pub use mapper::*;
pub use mapping::*;

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use corral_wire::record::{ActionKind, ActionSpace, RobotState, Unclippable};
use corral_wire::teleop_to_worker::ActionPayload;
use serde::Deserialize;

use crate::TeleopError;
