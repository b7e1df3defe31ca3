//! The corral wire protocol: every message that travels on the bus, and the one codec for all of
//! them.
//!
//! Messages are grouped by direction of travel (`teleop_to_worker`, `worker_to_archiver`, …);
//! records that end up in the dataset (steps, episode metadata, robot state) live in [`record`].
//! Every message is wrapped in a [`Message`] and framed by [`encode`] / [`decode`]:
//!
//! ```text
//! u16 LE protocol version | bincode(legacy: little-endian, fixed-width ints) of Message
//! ```
//!
//! Fixed-width little-endian integers keep the layout speakable from other languages with
//! nothing more than `struct.pack`; `docs/protocol.md` gives the byte layout with test vectors.
//!
//! ```
//! use corral_wire::{decode, encode, Message, teleop_to_worker::{Action, ActionPayload}};
//! let action = Action {
//!     session_id: "s1".into(),
//!     episode_id: "s1-e000".into(),
//!     operator_id: "alice".into(),
//!     seq: 7,
//!     sent_at_ns: 1_700_000_000_000_000_000,
//!     payload: ActionPayload::Discrete(1),
//!     mac: [0; 32],
//! };
//! let bytes = encode(&Message::Action(action.clone())).unwrap();
//! assert_eq!(decode(&bytes).unwrap(), Message::Action(action));
//! ```
//!
//! Architecture invariant: this crate depends on neither zenoh nor tokio. It is pure data and
//! can be used by any tool that reads or writes corral messages.

pub mod auth;
mod codec;
pub mod coordinator_to_client;
pub mod coordinator_to_worker;
mod error;
pub mod provenance;
pub mod quantile;
pub mod record;
pub mod rng;
pub mod tasks;
pub mod teleop_to_coordinator;
pub mod teleop_to_worker;
pub mod worker_to_archiver;
pub mod worker_to_coordinator;
pub mod worker_to_teleop;

pub use codec::{
    MAX_MESSAGE_BYTES, Message, PROTOCOL_VERSION, decode, decode_value, encode, encode_value,
};
pub use error::WireError;

/// The software version written into episode metadata and join messages.
pub const SOFTWARE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Wall-clock time as nanoseconds since the Unix epoch, the one time base of the protocol.
///
/// Returns 0 if the system clock is before 1970 (it never is on a sane host; 0 is then a visible
/// marker rather than a panic).
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
