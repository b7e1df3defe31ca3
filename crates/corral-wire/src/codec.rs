//! The single framing for every corral message.

use serde::{Deserialize, Serialize};

use crate::WireError;
use crate::coordinator_to_client::Status;
use crate::coordinator_to_worker::{CloseSession, OpenSession, OpenSessionReply};
use crate::teleop_to_coordinator::{Join, JoinReply};
use crate::teleop_to_worker::{Action, SessionControl};
use crate::worker_to_archiver::{CommitReply, EpisodeRecord, SignedEpisode};
use crate::worker_to_coordinator::{ArchiverHello, EpisodeReport, WorkerHello};
use crate::worker_to_teleop::{Observation, SessionEvent};

/// Version of the framing and of every message layout. Bumped on any incompatible change.
pub const PROTOCOL_VERSION: u16 = 3;

/// Largest message accepted or produced, in bytes (256 MiB). Whole episodes with camera frames
/// travel as one message; anything larger is refused before decoding allocates anything.
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024 * 1024;

/// Every message of the protocol. The variant index is the `u32` that follows the version
/// header; variants are only ever appended, never reordered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Operator → worker, `corral/v1/session/{operator}/{session}/action`. Variant 0.
    Action(Action),
    /// Worker → operator, `corral/v1/session/{operator}/{session}/obs`. Variant 1.
    Observation(Observation),
    /// Operator → worker, `corral/v1/session/{operator}/{session}/control`. Variant 2.
    SessionControl(SessionControl),
    /// Worker → operator and coordinator, `corral/v1/session/{operator}/{session}/event`. Variant 3.
    SessionEvent(SessionEvent),
    /// Operator → coordinator query, `corral/v1/coordinator/join`. Variant 4.
    Join(Join),
    /// Coordinator's reply to [`Message::Join`]. Variant 5.
    JoinReply(JoinReply),
    /// Worker → coordinator query, `corral/v1/coordinator/worker`. Variant 6.
    WorkerHello(WorkerHello),
    /// Coordinator → worker query, `corral/v1/worker/{worker}/control`. Variant 7.
    OpenSession(Box<OpenSession>),
    /// Worker's reply to [`Message::OpenSession`]. Variant 8.
    OpenSessionReply(OpenSessionReply),
    /// Coordinator → worker query, `corral/v1/worker/{worker}/control`. Variant 9.
    CloseSession(CloseSession),
    /// Worker → archiver query, `corral/v1/archiver/commit`. Variant 10.
    EpisodeRecord(Box<EpisodeRecord>),
    /// Archiver's reply to [`Message::EpisodeRecord`]. Variant 11.
    CommitReply(CommitReply),
    /// Worker → coordinator query, `corral/v1/coordinator/episode`. Variant 12.
    EpisodeReport(Box<EpisodeReport>),
    /// Generic positive reply to a query that carries no data. Variant 13.
    Ack,
    /// Generic negative reply: the query was understood but refused. Variant 14.
    Refused {
        /// Human-readable reason, shown to the user.
        reason: String,
    },
    /// Any client → coordinator query, `corral/v1/coordinator/status`. Variant 15.
    StatusRequest,
    /// Coordinator's reply to [`Message::StatusRequest`]. Variant 16.
    Status(Box<Status>),
    /// Archiver → coordinator query, `corral/v1/coordinator/archiver`. Variant 17.
    ArchiverHello(ArchiverHello),
    /// Worker → archiver query, `corral/v1/archiver/commit`: an episode with the worker's
    /// signed statement about it. Variant 18.
    SignedEpisode(Box<SignedEpisode>),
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
            Message::StatusRequest => "StatusRequest",
            Message::Status(_) => "Status",
            Message::ArchiverHello(_) => "ArchiverHello",
            Message::SignedEpisode(_) => "SignedEpisode",
        }
    }
}

type Config<const LIMIT: usize> = bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Fixint,
    bincode::config::Limit<LIMIT>,
>;

const fn config<const LIMIT: usize>() -> Config<LIMIT> {
    bincode::config::legacy().with_limit::<LIMIT>()
}

/// Frames a message: version header followed by the bincode body.
pub fn encode(message: &Message) -> Result<Vec<u8>, WireError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    bincode::serde::encode_into_std_write(message, &mut out, config::<MAX_MESSAGE_BYTES>())
        .map_err(|e| WireError::Encode {
            detail: e.to_string(),
        })?;
    if out.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len: out.len(),
            limit: MAX_MESSAGE_BYTES,
        });
    }
    Ok(out)
}

/// The encoding of one value in the layout of section 3 of `docs/protocol.md`, without the
/// version header or a message tag (what signatures cover after their domain string, and what
/// the dataset's provenance tags store).
pub fn encode_value<T: Serialize>(value: &T) -> Result<Vec<u8>, WireError> {
    let mut out = Vec::new();
    bincode::serde::encode_into_std_write(value, &mut out, config::<MAX_MESSAGE_BYTES>()).map_err(
        |e| WireError::Encode {
            detail: e.to_string(),
        },
    )?;
    Ok(out)
}

/// Parses what [`encode_value`] wrote; trailing bytes are an error.
pub fn decode_value<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len: bytes.len(),
            limit: MAX_MESSAGE_BYTES,
        });
    }
    let (value, used) = decode_body::<T>(bytes).map_err(map_decode)?;
    if used != bytes.len() {
        return Err(WireError::TrailingBytes {
            used,
            extra: bytes.len() - used,
        });
    }
    Ok(value)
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
    let (message, used) = decode_body::<Message>(body).map_err(map_decode)?;
    if used != body.len() {
        return Err(WireError::TrailingBytes {
            used: used + 2,
            extra: body.len() - used,
        });
    }
    Ok(message)
}

/// Decodes a body under a byte limit of at least `body.len()` but not far above it.
///
/// bincode allocates a `String` of the claimed length before reading its bytes, so under a fixed
/// 256 MiB limit a 14-byte message claiming a 200 MiB string would allocate 200 MiB. On the serde
/// path every claim matches bytes actually read (primitives claim their width as they are read,
/// a string claims its length just before it is read, and serde's sequence visitor never claims
/// ahead), so a valid body claims exactly `body.len()` bytes and any limit at or above that
/// accepts it. The limit is a const generic, hence buckets: a forged length allocates at most
/// `max(64 KiB, 16 × input length)`.
fn decode_body<T: serde::de::DeserializeOwned>(
    body: &[u8],
) -> Result<(T, usize), bincode::error::DecodeError> {
    const KIB_64: usize = 64 * 1024;
    const MIB_1: usize = 1024 * 1024;
    const MIB_16: usize = 16 * 1024 * 1024;
    let len = body.len();
    if len <= KIB_64 {
        decode_limited::<T, KIB_64>(body)
    } else if len <= MIB_1 {
        decode_limited::<T, MIB_1>(body)
    } else if len <= MIB_16 {
        decode_limited::<T, MIB_16>(body)
    } else {
        decode_limited::<T, MAX_MESSAGE_BYTES>(body)
    }
}

fn decode_limited<T: serde::de::DeserializeOwned, const LIMIT: usize>(
    body: &[u8],
) -> Result<(T, usize), bincode::error::DecodeError> {
    bincode::serde::decode_from_slice::<T, _>(body, config::<LIMIT>())
}

/// Maps bincode's decode errors onto the protocol's. The contract: a strict prefix of a valid
/// message is always `Truncated` (or `MissingHeader`), never `Malformed`.
fn map_decode(e: bincode::error::DecodeError) -> WireError {
    use bincode::error::DecodeError as D;
    match e {
        D::UnexpectedEnd { additional } => WireError::Truncated {
            detail: format!("{additional} more bytes needed"),
        },
        // The limit is at least the body length (see `decode_body`) and valid bodies claim
        // exactly their length, so exceeding it means a length prefix claims more bytes than
        // follow: the message is cut short (inside a long string) or the length is forged.
        // Either way the body ends before the message is complete.
        D::LimitExceeded => WireError::Truncated {
            detail: "a length prefix claims more bytes than the message holds".to_owned(),
        },
        other => WireError::Malformed {
            detail: other.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    //! Unit tests of the framing, and the hex test vectors of `docs/protocol.md`. Properties
    //! over generated messages live in the `it` integration test binary.

    use super::*;
    use crate::provenance::Statement as _;
    use crate::record::{ActionKind, ActionSpace, CameraImage, EpisodeOutcome, GripperState};
    use crate::record::{ImageEncoding, Pose, RobotState};
    use crate::teleop_to_coordinator::Assignment;
    use crate::teleop_to_worker::{ActionPayload, ControlCommand};
    use crate::worker_to_teleop::SessionEventKind;

    /// The protocol document, whose ```` ```hex NAME ```` blocks are checked here.
    const PROTOCOL_MD: &str = include_str!("../../../docs/protocol.md");

    /// Every ```` ```hex NAME ```` block: name and bytes. Whitespace and `#` comments inside a
    /// block are ignored (the Python client's test reads the blocks the same way).
    fn doc_vectors() -> Vec<(String, Vec<u8>)> {
        let mut vectors = Vec::new();
        let mut lines = PROTOCOL_MD.lines();
        while let Some(line) = lines.next() {
            let Some(name) = line.trim().strip_prefix("```hex ") else {
                continue;
            };
            let mut digits = String::new();
            for line in lines.by_ref() {
                if line.trim_start().starts_with("```") {
                    break;
                }
                let data = line.split('#').next().unwrap_or("");
                digits.extend(data.chars().filter(|c| !c.is_whitespace()));
            }
            assert!(
                digits.len().is_multiple_of(2),
                "{name}: odd number of hex digits"
            );
            let bytes = (0..digits.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&digits[i..i + 2], 16).unwrap())
                .collect();
            vectors.push((name.trim().to_owned(), bytes));
        }
        vectors
    }

    fn action(seq: u64, payload: ActionPayload) -> Message {
        let mut m = Message::Action(Action {
            session_id: "s1".into(),
            episode_id: "s1-e000".into(),
            operator_id: "alice".into(),
            seq,
            sent_at_ns: 1_700_000_000_000_000_000,
            payload,
            mac: [0; 32],
        });
        crate::auth::seal(&mut m, &CAPABILITY).unwrap();
        m
    }

    fn control(command: ControlCommand, seq: u64) -> Message {
        let mut m = Message::SessionControl(SessionControl {
            session_id: "s1".into(),
            operator_id: "alice".into(),
            command,
            seq,
            mac: [0; 32],
        });
        crate::auth::seal(&mut m, &CAPABILITY).unwrap();
        m
    }

    fn event(kind: SessionEventKind) -> Message {
        let mut m = Message::SessionEvent(SessionEvent {
            session_id: "s1".into(),
            at_ns: 1_700_000_000_000_000_000,
            kind,
            mac: [0; 32],
        });
        crate::auth::seal(&mut m, &EVENT_KEY).unwrap();
        m
    }

    /// The capability of the document's session `s1`: bytes 0x00, 0x01, …, 0x1f.
    const CAPABILITY: [u8; 32] = {
        let mut k = [0u8; 32];
        let mut i = 0;
        while i < 32 {
            k[i] = i as u8;
            i += 1;
        }
        k
    };

    /// The event key of the document's session `s1`: bytes 0x20, 0x21, …, 0x3f.
    const EVENT_KEY: [u8; 32] = {
        let mut k = [0u8; 32];
        let mut i = 0;
        while i < 32 {
            k[i] = 0x20 + i as u8;
            i += 1;
        }
        k
    };

    /// The document's coordinator key: the Ed25519 key of the seed 32 × 0x01.
    fn coordinator_key() -> crate::auth::SigningKey {
        crate::auth::SigningKey::from_seed([1; 32])
    }

    /// The document's grant for session `s1` (its signature is a vector of its own).
    fn grant() -> crate::auth::SignedGrant {
        use crate::auth::{SessionGrant, hash};
        coordinator_key()
            .sign_grant(SessionGrant {
                operator_id: "alice".into(),
                proficiency: "better".into(),
                session_id: "s1".into(),
                worker_id: "w1".into(),
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                seed_base: 1000,
                max_episodes: 10,
                lockstep: false,
                control_rate_hz: 50.0,
                limits: crate::coordinator_to_worker::SessionLimits {
                    ends_at_ns: 1_700_001_800_000_000_000,
                    grace_s: 30.0,
                    warn_at_ns: 1_700_001_740_000_000_000,
                },
                env_options_hash: hash(b""),
                capability_hash: hash(&CAPABILITY),
                event_key_hash: hash(&EVENT_KEY),
                archiver_key: crate::auth::SigningKey::from_seed([2; 32]).public(),
                worker_key: worker_key().public(),
                issued_at_ns: 1_700_000_000_000_000_000,
                expires_at_ns: 1_700_000_060_000_000_000,
            })
            .unwrap()
    }

    /// The document's worker key (of `w1`): the Ed25519 key of the seed 32 × 0x03.
    fn worker_key() -> crate::auth::SigningKey {
        crate::auth::SigningKey::from_seed([3; 32])
    }

    /// The document's list of `w1`'s keys, signed by the coordinator key.
    fn worker_keys() -> crate::provenance::Signed<crate::provenance::WorkerKeyList> {
        coordinator_key()
            .sign_statement(crate::provenance::WorkerKeyList {
                issued_at_ns: 1_700_000_000_000_000_000,
                keys: vec![crate::provenance::WorkerKey {
                    worker_id: "w1".into(),
                    key: worker_key().public(),
                    valid_from_ns: 1_690_000_000_000_000_000,
                    valid_until_ns: None,
                    bound_by: "first-use".into(),
                }],
            })
            .unwrap()
    }

    /// The document's statement about episode `s1-e000` (content hash 32 × 0x5a).
    fn statement() -> crate::provenance::Signed<crate::provenance::EpisodeStatement> {
        worker_key()
            .sign_statement(crate::provenance::EpisodeStatement {
                episode_id: "s1-e000".into(),
                episode_index: 0,
                worker_id: "w1".into(),
                content_hash: [0x5a; 32],
                grant: grant(),
                signed_at_ns: 1_700_000_100_000_000_000,
            })
            .unwrap()
    }

    /// The archiver's receipt for it (archiver key: seed 32 × 0x02).
    fn receipt() -> crate::auth::SignedReceipt {
        crate::auth::SigningKey::from_seed([2; 32])
            .sign_receipt(crate::auth::CommitReceipt {
                episode_id: "s1-e000".into(),
                session_id: "s1".into(),
                operator_id: "alice".into(),
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                outcome: EpisodeOutcome::Success,
                success: true,
                length: 120,
                content_hash: [0x5a; 32],
                quarantined: false,
                at_ns: 1_700_000_100_500_000_000,
            })
            .unwrap()
    }

    /// The coordinator key handing over to its successor (seed 32 × 0x04).
    fn rotation() -> crate::provenance::Signed<crate::provenance::KeyRotation> {
        coordinator_key()
            .sign_statement(crate::provenance::KeyRotation {
                old: coordinator_key().public(),
                new: crate::auth::SigningKey::from_seed([4; 32]).public(),
                at_ns: 1_710_000_000_000_000_000,
            })
            .unwrap()
    }

    /// The value behind each vector of the document. The Python client's test
    /// (`clients/python/test_corral_wire.py`) spells the same values.
    fn vector_values() -> Vec<(&'static str, Message)> {
        let ee_delta = |gripper| ActionPayload::EndEffectorDelta {
            translation: [0.25, 0.0, -0.125],
            rotation: [0.0, 0.0, 0.5],
            gripper,
        };
        let assignment = Assignment {
            session_id: "s1".into(),
            operator_id: "alice".into(),
            worker_id: "w1".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            instruction: "swing the pendulum up".into(),
            control_rate_hz: 50.0,
            max_episodes: 10,
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![-2.0],
                high: vec![2.0],
                names: vec!["hinge".into()],
            },
            lockstep: false,
            capability: CAPABILITY,
        };
        vec![
            (
                "action-joint-efforts",
                action(7, ActionPayload::JointEfforts(vec![0.5])),
            ),
            ("action-discrete", action(8, ActionPayload::Discrete(1))),
            ("action-end-effector-delta", action(9, ee_delta(Some(1.0)))),
            (
                "action-end-effector-delta-no-gripper",
                action(10, ee_delta(None)),
            ),
            (
                "action-joint-positions",
                action(11, ActionPayload::JointPositions(vec![0.0, -1.5])),
            ),
            ("action-gripper", action(12, ActionPayload::Gripper(0.75))),
            (
                "session-control-start-episode",
                control(ControlCommand::StartEpisode, 1),
            ),
            (
                "session-control-discard",
                control(ControlCommand::Discard, 2),
            ),
            (
                "session-control-end-session",
                control(ControlCommand::EndSession, 4),
            ),
            (
                "session-control-end-episode",
                control(ControlCommand::EndEpisode, 3),
            ),
            (
                "join",
                Message::Join(Join {
                    operator_id: "alice".into(),
                    token: "secret".into(),
                    client: "python".into(),
                    software_version: "0.1.0".into(),
                }),
            ),
            (
                "observation",
                Message::Observation(Observation {
                    session_id: "s1".into(),
                    episode_id: "s1-e000".into(),
                    step: 3,
                    last_action_seq: Some(7),
                    episode_time_s: 0.125,
                    worker_wall_ns: 1_700_000_000_050_000_000,
                    state: RobotState {
                        joint_positions: vec![0.5],
                        joint_velocities: vec![-0.25],
                        ee_pose: Some(Pose {
                            position: [0.5, 0.0, 1.0],
                            orientation: [0.0, 0.0, 0.0, 1.0],
                        }),
                    },
                    gripper: Some(GripperState {
                        width_m: 0.0625,
                        force_n: 2.5,
                    }),
                    image: Some(CameraImage {
                        camera: "front".into(),
                        width: 2,
                        height: 1,
                        encoding: ImageEncoding::RawRgb8,
                        data: vec![255, 0, 0, 0, 255, 0],
                    }),
                    reward: 1.0,
                    success: true,
                    done: false,
                    objects: vec![crate::record::ObjectState {
                        name: "cube".into(),
                        pose: Pose {
                            position: [0.5, 0.0, 0.02],
                            orientation: [0.0, 0.0, 0.0, 1.0],
                        },
                    }],
                }),
            ),
            (
                "observation-minimal",
                Message::Observation(Observation {
                    session_id: "s1".into(),
                    episode_id: "s1-e000".into(),
                    step: 0,
                    last_action_seq: None,
                    episode_time_s: 0.0,
                    worker_wall_ns: 1_700_000_000_000_000_000,
                    state: RobotState {
                        joint_positions: vec![0.0, 0.0],
                        joint_velocities: vec![0.0, 0.0],
                        ee_pose: None,
                    },
                    gripper: None,
                    image: None,
                    reward: 0.0,
                    success: false,
                    done: true,
                    objects: vec![],
                }),
            ),
            (
                "session-event-episode-started",
                event(SessionEventKind::EpisodeStarted {
                    episode_id: "s1-e000".into(),
                    instruction: "swing the pendulum up".into(),
                    seed: 42,
                    index: 0,
                }),
            ),
            (
                "session-event-episode-ended",
                event(SessionEventKind::EpisodeEnded {
                    episode_id: "s1-e000".into(),
                    outcome: EpisodeOutcome::Success,
                    steps: 200,
                }),
            ),
            (
                "session-event-warning",
                event(SessionEventKind::Warning {
                    message: "session ends in 60 s".into(),
                }),
            ),
            (
                "session-event-session-closed",
                event(SessionEventKind::SessionClosed {
                    reason: "operator ended the session".into(),
                    episodes_recorded: 2,
                }),
            ),
            (
                "session-event-reassigned",
                event(SessionEventKind::Reassigned {
                    assignment: Assignment {
                        session_id: "s3".into(),
                        worker_id: "w2".into(),
                        // The new session's capability 32 × 0xaa, sealed with `s1`'s.
                        capability: crate::auth::seal_capability(&CAPABILITY, "s3", &[0xaa; 32]),
                        ..assignment.clone()
                    },
                }),
            ),
            (
                "session-event-limits",
                event(SessionEventKind::Limits {
                    ends_at_ns: 1_700_003_600_000_000_000,
                    grace_s: 30.0,
                }),
            ),
            (
                "join-reply-assigned",
                Message::JoinReply(JoinReply::Assigned(assignment.clone())),
            ),
            (
                "join-reply-assigned-discrete",
                Message::JoinReply(JoinReply::Assigned(Assignment {
                    session_id: "s2".into(),
                    operator_id: "bob".into(),
                    worker_id: "w2".into(),
                    task_id: "cartpole-balance".into(),
                    embodiment: "cartpole".into(),
                    instruction: "keep the pole up".into(),
                    control_rate_hz: 20.0,
                    max_episodes: 3,
                    action_space: ActionSpace {
                        kind: ActionKind::Discrete { n: 2 },
                        low: vec![],
                        high: vec![],
                        names: vec!["push".into()],
                    },
                    lockstep: true,
                    capability: [0x55; 32],
                })),
            ),
            (
                "join-reply-refused",
                Message::JoinReply(JoinReply::Refused {
                    reason: "unknown operator".into(),
                }),
            ),
            (
                "join-reply-no-work",
                Message::JoinReply(JoinReply::NoWork {
                    reason: "no worker free".into(),
                    retry: true,
                }),
            ),
            (
                "open-session",
                Message::OpenSession(Box::new(crate::coordinator_to_worker::OpenSession {
                    assignment: assignment.clone(),
                    proficiency: "better".into(),
                    seed_base: 1000,
                    limits: grant().grant.limits,
                    env_options: String::new(),
                    grant: grant(),
                    event_key: EVENT_KEY,
                    worker_keys: worker_keys(),
                    coordinator_rotations: vec![],
                })),
            ),
            (
                "archiver-hello",
                Message::ArchiverHello(crate::worker_to_coordinator::ArchiverHello {
                    archiver_key: crate::auth::SigningKey::from_seed([2; 32]).public(),
                    software_version: "0.1.0".into(),
                }),
            ),
            ("ack", Message::Ack),
            (
                "refused",
                Message::Refused {
                    reason: "no episode running".into(),
                },
            ),
        ]
    }

    /// Vectors that are not messages: the bytes a grant's signature covers, and the signature.
    fn byte_vectors() -> Vec<(&'static str, Vec<u8>)> {
        let g = grant();
        vec![
            (
                "grant-signed-bytes",
                crate::auth::signed_bytes(crate::auth::GRANT_DOMAIN, &g.grant).unwrap(),
            ),
            ("grant-signature", g.signature.clone()),
            ("coordinator-public-key", g.signer.to_vec()),
            ("worker-public-key", worker_key().public().to_vec()),
            (
                "archiver-public-key",
                crate::auth::SigningKey::from_seed([2; 32])
                    .public()
                    .to_vec(),
            ),
            (
                "worker-keys-signed-bytes",
                crate::auth::signed_bytes(
                    crate::provenance::WorkerKeyList::DOMAIN,
                    &worker_keys().value,
                )
                .unwrap(),
            ),
            ("worker-keys-signature", worker_keys().signature),
            (
                "statement-signed-bytes",
                crate::auth::signed_bytes(
                    crate::provenance::EpisodeStatement::DOMAIN,
                    &statement().value,
                )
                .unwrap(),
            ),
            ("statement-signature", statement().signature),
            (
                "receipt-signed-bytes",
                crate::auth::signed_bytes(crate::auth::RECEIPT_DOMAIN, &receipt().receipt).unwrap(),
            ),
            ("receipt-signature", receipt().signature),
            (
                "rotation-signed-bytes",
                crate::auth::signed_bytes(
                    crate::provenance::KeyRotation::DOMAIN,
                    &rotation().value,
                )
                .unwrap(),
            ),
            ("rotation-signature", rotation().signature),
        ]
    }

    /// Formats bytes as a vector block body: 16 bytes per line.
    fn hex_lines(bytes: &[u8]) -> String {
        bytes
            .chunks(16)
            .map(|line| {
                line.iter()
                    .map(|b| format!("{b:02x}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn doc_test_vectors_match_the_codec() {
        let doc: Vec<(String, Vec<u8>)> = doc_vectors();
        let values = vector_values();
        let mut doc_names: Vec<&str> = doc.iter().map(|(name, _)| name.as_str()).collect();
        let bytes = byte_vectors();
        let mut value_names: Vec<&str> = values
            .iter()
            .map(|(name, _)| *name)
            .chain(bytes.iter().map(|(name, _)| *name))
            .collect();
        doc_names.sort_unstable();
        value_names.sort_unstable();
        assert_eq!(
            doc_names, value_names,
            "docs/protocol.md and this test list other vectors"
        );

        let mut wrong = String::new();
        for (name, message) in &values {
            let encoded = encode(message).unwrap();
            let (_, documented) = doc.iter().find(|(n, _)| n == name).unwrap();
            if &encoded != documented {
                wrong.push_str(&format!("```hex {name}\n{}\n```\n", hex_lines(&encoded)));
            }
            assert_eq!(&decode(&encoded).unwrap(), message, "{name}");
        }
        for (name, encoded) in &bytes {
            let (_, documented) = doc.iter().find(|(n, _)| n == name).unwrap();
            if encoded != documented {
                wrong.push_str(&format!("```hex {name}\n{}\n```\n", hex_lines(encoded)));
            }
        }
        assert!(
            wrong.is_empty(),
            "vectors differ from docs/protocol.md; the codec says:\n{wrong}"
        );
    }

    #[test]
    fn a_signed_episode_framed_from_its_record_frame_is_its_encoding() {
        use crate::worker_to_archiver::SignedEpisode;
        let record = Box::new(crate::worker_to_archiver::EpisodeRecord {
            meta: crate::record::EpisodeMeta {
                episode_id: "s1-e000".into(),
                task_id: "pendulum-swingup".into(),
                operator_id: "alice".into(),
                proficiency: "better".into(),
                embodiment: "pendulum".into(),
                instruction: "swing up".into(),
                control_rate_hz: 50.0,
                seed: 1000,
                success: true,
                outcome: EpisodeOutcome::Success,
                length: 0,
                started_at_ns: 1,
                ended_at_ns: 2,
                session_id: "s1".into(),
                worker_id: "w1".into(),
                software_version: "0.1.0".into(),
                joint_names: vec!["hinge".into()],
                action_space: ActionSpace {
                    kind: ActionKind::JointEfforts,
                    low: vec![-2.0],
                    high: vec![2.0],
                    names: vec!["hinge".into()],
                },
                env_config: String::new(),
                lockstep: false,
            },
            steps: vec![],
        });
        let signed = SignedEpisode::sign(
            (*record).clone(),
            0,
            grant(),
            &worker_key(),
            worker_keys(),
            vec![rotation()],
            7,
        )
        .unwrap();
        let frame = SignedEpisode::frame(
            encode(&Message::EpisodeRecord(record)).unwrap(),
            |hash| {
                assert_eq!(hash, signed.statement.value.content_hash);
                Ok(signed.statement.clone())
            },
            &signed.worker_keys,
            &signed.coordinator_rotations,
        )
        .unwrap();
        assert_eq!(
            frame,
            encode(&Message::SignedEpisode(Box::new(signed.clone()))).unwrap()
        );
        assert_eq!(
            decode(&frame).unwrap(),
            Message::SignedEpisode(Box::new(signed))
        );
    }

    #[test]
    fn short_input_is_missing_header() {
        assert_eq!(decode(&[]), Err(WireError::MissingHeader { len: 0 }));
        assert_eq!(decode(&[1]), Err(WireError::MissingHeader { len: 1 }));
    }

    #[test]
    fn empty_body_is_truncated() {
        assert!(matches!(decode(&[3, 0]), Err(WireError::Truncated { .. })));
    }

    #[test]
    fn ack_is_six_bytes() {
        let bytes = encode(&Message::Ack).unwrap();
        assert_eq!(bytes, [3, 0, 13, 0, 0, 0]);
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(
            decode(&longer),
            Err(WireError::TrailingBytes { used: 6, extra: 1 })
        );
        // A version 2 peer's frame (the same `Ack` under the old header) is refused.
        let v2 = [2, 0, 13, 0, 0, 0];
        assert_eq!(
            decode(&v2),
            Err(WireError::UnknownVersion {
                found: 2,
                supported: 3
            })
        );
    }

    #[test]
    fn map_decode_keeps_truncation_apart_from_malformed() {
        use bincode::error::DecodeError as D;
        assert!(matches!(
            map_decode(D::UnexpectedEnd { additional: 3 }),
            WireError::Truncated { .. }
        ));
        assert!(matches!(
            map_decode(D::LimitExceeded),
            WireError::Truncated { .. }
        ));
        assert!(matches!(
            map_decode(D::InvalidBooleanValue(2)),
            WireError::Malformed { .. }
        ));
        assert!(matches!(
            map_decode(D::OtherString("invalid length".into())),
            WireError::Malformed { .. }
        ));
    }

    /// `decode_body` picks a byte limit per size bucket; valid messages right at and around each
    /// bucket edge must decode, whether their bulk is a string (claimed at once) or bytes
    /// (claimed one by one).
    #[test]
    fn valid_messages_decode_at_every_limit_bucket_edge() {
        // Refused { reason }: tag (4) + length (8) + reason.
        let refused = |body_len: usize| Message::Refused {
            reason: "x".repeat(body_len - 12),
        };
        // Observation whose image holds the bulk.
        let with_image = |bulk: usize| {
            let Message::Observation(mut observation) = observation_sample() else {
                unreachable!()
            };
            observation.image = Some(CameraImage {
                camera: "front".into(),
                width: 0,
                height: 0,
                encoding: ImageEncoding::PngRgb8,
                data: vec![7; bulk],
            });
            Message::Observation(observation)
        };
        let base = encode(&with_image(0)).unwrap().len() - 2;
        for edge in [64 * 1024, 1024 * 1024, 16 * 1024 * 1024] {
            for body_len in [edge - 1, edge, edge + 1] {
                for message in [refused(body_len), with_image(body_len - base)] {
                    let bytes = encode(&message).unwrap();
                    assert_eq!(bytes.len() - 2, body_len);
                    assert_eq!(decode(&bytes).as_ref(), Ok(&message), "body of {body_len}");
                    // Cut inside the bulk: still truncation, in every bucket.
                    let cut = &bytes[..bytes.len() - 1];
                    assert!(matches!(decode(cut), Err(WireError::Truncated { .. })));
                }
            }
        }
    }

    fn observation_sample() -> Message {
        vector_values()
            .into_iter()
            .find(|(name, _)| *name == "observation")
            .map(|(_, message)| message)
            .unwrap()
    }

    /// A message whose encoding exceeds the limit is refused by `encode` as well. (Builds a
    /// 256 MiB string: a second or so and ~1 GiB of memory at peak.)
    #[test]
    fn oversize_messages_are_not_encoded() {
        let message = Message::Refused {
            reason: "x".repeat(MAX_MESSAGE_BYTES),
        };
        assert_eq!(
            encode(&message),
            Err(WireError::Oversize {
                len: MAX_MESSAGE_BYTES + 14,
                limit: MAX_MESSAGE_BYTES
            })
        );
    }
}
