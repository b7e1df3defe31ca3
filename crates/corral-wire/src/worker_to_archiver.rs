//! Worker → archiver: whole episodes, acknowledged.

use serde::{Deserialize, Serialize};

use crate::WireError;
use crate::auth::{AuthError, Key32, SignedGrant, SigningKey};
use crate::provenance::{EpisodeStatement, KeyRotation, Signed, WorkerKeyList};
use crate::record::{EpisodeMeta, Step};

/// Query on `corral/v1/archiver/commit`: one finished episode. The worker keeps it until a
/// [`CommitReply`] says it is durable; re-sending is safe (commits are idempotent by episode id
/// and content hash).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Tags.
    pub meta: EpisodeMeta,
    /// Every step, in order.
    pub steps: Vec<Step>,
}

/// Query on `corral/v1/archiver/commit`: one finished episode with its provenance. The record
/// comes first, so the frame is the `EpisodeRecord` frame with the tag changed and the rest
/// appended ([`SignedEpisode::frame`]), and the episode's content hash is BLAKE3 of exactly the
/// record's bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedEpisode {
    /// The episode.
    pub record: EpisodeRecord,
    /// The worker's statement about it, with the coordinator's grant inside.
    pub statement: Signed<EpisodeStatement>,
    /// The coordinator-signed list of the worker's keys, from the session's `OpenSession`.
    pub worker_keys: Signed<WorkerKeyList>,
    /// The coordinator's key rotations, from the session's `OpenSession`.
    pub coordinator_rotations: Vec<Signed<KeyRotation>>,
}

/// Bytes of the framing before a message's fields: `u16` version and `u32` variant tag.
const FRAME_HEAD: usize = 6;

impl SignedEpisode {
    /// Signs `record` as episode `index` of the session `grant` opened, with the worker's key.
    /// (The worker itself frames its episodes with [`SignedEpisode::frame`], which does not copy
    /// the record; this is the same statement.)
    pub fn sign(
        record: EpisodeRecord,
        index: u32,
        grant: SignedGrant,
        worker: &SigningKey,
        worker_keys: Signed<WorkerKeyList>,
        coordinator_rotations: Vec<Signed<KeyRotation>>,
        now_ns: u64,
    ) -> Result<SignedEpisode, AuthError> {
        let content_hash = *blake3::hash(&crate::encode_value(&record)?).as_bytes();
        let statement = worker.sign_statement(EpisodeStatement {
            episode_id: record.meta.episode_id.clone(),
            episode_index: index,
            worker_id: grant.grant.worker_id.clone(),
            content_hash,
            grant,
            signed_at_ns: now_ns,
        })?;
        Ok(SignedEpisode {
            record,
            statement,
            worker_keys,
            coordinator_rotations,
        })
    }

    /// Frames a signed episode from the framed `EpisodeRecord` message of its record, without
    /// copying the record again: `sign` gets the record's content hash (BLAKE3 of the frame's
    /// fields) and returns the statement. Byte for byte what [`crate::encode`] makes of the
    /// whole [`SignedEpisode`].
    pub fn frame(
        mut record_frame: Vec<u8>,
        sign: impl FnOnce(Key32) -> Result<Signed<EpisodeStatement>, AuthError>,
        worker_keys: &Signed<WorkerKeyList>,
        coordinator_rotations: &[Signed<KeyRotation>],
    ) -> Result<Vec<u8>, AuthError> {
        let Some(fields) = record_frame.get(FRAME_HEAD..) else {
            return Err(WireError::MissingHeader {
                len: record_frame.len(),
            }
            .into());
        };
        let hash = *blake3::hash(fields).as_bytes();
        let statement = sign(hash)?;
        let tag = SIGNED_EPISODE_TAG.to_le_bytes();
        record_frame[2..FRAME_HEAD].copy_from_slice(&tag);
        record_frame.extend_from_slice(&crate::encode_value(&statement)?);
        record_frame.extend_from_slice(&crate::encode_value(worker_keys)?);
        record_frame.extend_from_slice(&crate::encode_value(&coordinator_rotations)?);
        if record_frame.len() > crate::MAX_MESSAGE_BYTES {
            return Err(WireError::Oversize {
                len: record_frame.len(),
                limit: crate::MAX_MESSAGE_BYTES,
            }
            .into());
        }
        Ok(record_frame)
    }
}

/// `Message::SignedEpisode`'s variant index.
const SIGNED_EPISODE_TAG: u32 = 18;

/// Reply to [`EpisodeRecord`] and [`SignedEpisode`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CommitReply {
    /// Durable in the dataset.
    Committed {
        /// Episode.
        episode_id: String,
        /// The archiver's signed receipt; the worker deletes its copy only if it verifies.
        receipt: crate::auth::SignedReceipt,
    },
    /// Already committed earlier with identical content; nothing written.
    AlreadyCommitted {
        /// Episode.
        episode_id: String,
        /// The archiver's signed receipt.
        receipt: crate::auth::SignedReceipt,
    },
    /// Not written; the worker should keep the episode and retry later.
    Failed {
        /// Episode.
        episode_id: String,
        /// Why.
        reason: String,
    },
}
