//! The single framing for every corral message.

use serde::{Deserialize, Serialize};

use crate::coordinator_to_worker::{CloseSession, OpenSession, OpenSessionReply};
use crate::teleop_to_coordinator::{Join, JoinReply};
use crate::teleop_to_worker::{Action, SessionControl};
use crate::worker_to_archiver::{CommitReply, EpisodeRecord};
use crate::worker_to_coordinator::{EpisodeReport, WorkerHello};
use crate::worker_to_teleop::{Observation, SessionEvent};
use crate::WireError;

/// Version of the framing and of every message layout. Bumped on any incompatible change.
pub const PROTOCOL_VERSION: u16 = 1;

/// Largest message accepted or produced, in bytes (256 MiB). Whole episodes with camera frames
/// travel as one message; anything larger is refused before decoding allocates anything.
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024 * 1024;

/// Every message of the protocol. The variant index is the `u32` that follows the version
/// header; variants are only ever appended, never reordered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Operator → worker, `corral/v1/session/{session}/action`. Variant 0.
    Action(Action),
    /// Worker → operator, `corral/v1/session/{session}/obs`. Variant 1.
    Observation(Observation),
    /// Operator → worker, `corral/v1/session/{session}/control`. Variant 2.
    SessionControl(SessionControl),
    /// Worker → operator and coordinator, `corral/v1/session/{session}/event`. Variant 3.
    SessionEvent(SessionEvent),
    /// Operator → coordinator query, `corral/v1/coordinator/join`. Variant 4.
    Join(Join),
    /// Coordinator's reply to [`Message::Join`]. Variant 5.
    JoinReply(JoinReply),
    /// Worker → coordinator query, `corral/v1/coordinator/worker`. Variant 6.
    WorkerHello(WorkerHello),
    /// Coordinator → worker query, `corral/v1/worker/{worker}/control`. Variant 7.
    OpenSession(OpenSession),
    /// Worker's reply to [`Message::OpenSession`]. Variant 8.
    OpenSessionReply(OpenSessionReply),
    /// Coordinator → worker query, `corral/v1/worker/{worker}/control`. Variant 9.
    CloseSession(CloseSession),
    /// Worker → archiver query, `corral/v1/archiver/commit`. Variant 10.
    EpisodeRecord(Box<EpisodeRecord>),
    /// Archiver's reply to [`Message::EpisodeRecord`]. Variant 11.
    CommitReply(CommitReply),
    /// Worker → coordinator query, `corral/v1/coordinator/episode`. Variant 12.
    EpisodeReport(EpisodeReport),
    /// Generic positive reply to a query that carries no data. Variant 13.
    Ack,
    /// Generic negative reply: the query was understood but refused. Variant 14.
    Refused {
        /// Human-readable reason, shown to the user.
        reason: String,
    },
}

impl Message {
    /// Short name of the variant, for logs and error messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Action(_) => "Action",
            Message::Observation(_) => "Observation",
            Message::SessionControl(_) => "SessionControl",
            Message::SessionEvent(_) => "SessionEvent",
            Message::Join(_) => "Join",
            Message::JoinReply(_) => "JoinReply",
            Message::WorkerHello(_) => "WorkerHello",
            Message::OpenSession(_) => "OpenSession",
            Message::OpenSessionReply(_) => "OpenSessionReply",
            Message::CloseSession(_) => "CloseSession",
            Message::EpisodeRecord(_) => "EpisodeRecord",
            Message::CommitReply(_) => "CommitReply",
            Message::EpisodeReport(_) => "EpisodeReport",
            Message::Ack => "Ack",
            Message::Refused { .. } => "Refused",
        }
    }
}

type Config = bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Fixint,
    bincode::config::Limit<MAX_MESSAGE_BYTES>,
>;

const fn config() -> Config {
    bincode::config::legacy().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Frames a message: version header followed by the bincode body.
pub fn encode(message: &Message) -> Result<Vec<u8>, WireError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    bincode::serde::encode_into_std_write(message, &mut out, config()).map_err(|e| {
        WireError::Encode {
            detail: e.to_string(),
        }
    })?;
    if out.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len: out.len(),
            limit: MAX_MESSAGE_BYTES,
        });
    }
    Ok(out)
}

/// Parses one framed message. Rejects oversize input, unknown versions, truncated bodies and
/// trailing bytes; never panics, whatever the bytes.
pub fn decode(bytes: &[u8]) -> Result<Message, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len: bytes.len(),
            limit: MAX_MESSAGE_BYTES,
        });
    }
    let Some((header, body)) = bytes.split_first_chunk::<2>() else {
        return Err(WireError::MissingHeader { len: bytes.len() });
    };
    let version = u16::from_le_bytes(*header);
    if version != PROTOCOL_VERSION {
        return Err(WireError::UnknownVersion {
            found: version,
            supported: PROTOCOL_VERSION,
        });
    }
    let (message, used) =
        bincode::serde::decode_from_slice::<Message, _>(body, config()).map_err(map_decode)?;
    if used != body.len() {
        return Err(WireError::TrailingBytes {
            used: used + 2,
            extra: body.len() - used,
        });
    }
    Ok(message)
}

fn map_decode(e: bincode::error::DecodeError) -> WireError {
    use bincode::error::DecodeError as D;
    match e {
        D::UnexpectedEnd { additional } => WireError::Truncated {
            detail: format!("{additional} more bytes needed"),
        },
        D::LimitExceeded => WireError::Malformed {
            detail: format!("a length prefix claims more than the {MAX_MESSAGE_BYTES}-byte limit"),
        },
        // serde's data-model errors arrive as strings; an "unexpected end" from inside serde
        // still means truncation.
        other => {
            let detail = other.to_string();
            if detail.contains("UnexpectedEnd") {
                WireError::Truncated { detail }
            } else {
                WireError::Malformed { detail }
            }
        }
    }
}
