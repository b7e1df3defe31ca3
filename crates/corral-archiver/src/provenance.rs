//! What the archiver checks of an episode's provenance before it stores anything: the worker's
//! signed statement, the coordinator's grant inside it, the coordinator-signed list of the
//! worker's keys, and that the episode's tags and content are what was granted and signed.

use std::path::PathBuf;

use corral_wire::auth::{Key32, hex};
use corral_wire::provenance::{check_tags, episode_index, follow_rotations};
use corral_wire::worker_to_archiver::SignedEpisode;

/// How the archiver comes to trust the coordinator key that signs grants.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CoordinatorTrust {
    /// Exactly this key (`--coordinator-key`, `[archiver] coordinator_key`), or a key it rotated
    /// to (the rotations travel with each episode).
    Pinned(Key32),
    /// The signer of the first grant that verifies is pinned (logged), and kept in `pin_file`
    /// when set.
    FirstUse {
        /// Where the pinned key is kept across restarts.
        pin_file: Option<PathBuf>,
    },
}

/// Why an episode's provenance does not hold: the check that failed, and the detail.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    /// The check, e.g. `tags` or `worker_key`.
    pub check: &'static str,
    /// What was found.
    pub detail: String,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "provenance check `{}` failed: {}",
            self.check, self.detail
        )
    }
}

fn refuse(check: &'static str, detail: impl Into<String>) -> Refusal {
    Refusal {
        check,
        detail: detail.into(),
    }
}

/// Checks `episode` against the coordinator key trusted now (`None`: none yet, the grant's
/// signer is taken) and the archiver's own key. `content_hash` is the record's. Returns the
/// coordinator key that signed the grant.
pub fn check_signed_episode(
    episode: &SignedEpisode,
    content_hash: &Key32,
    trusted: Option<Key32>,
    archiver: &Key32,
) -> Result<Key32, Refusal> {
    let statement = &episode.statement;
    let s = &statement.value;
    let signed_grant = &s.grant;
    if cfg!(feature = "negative-control-no-provenance") {
        return Ok(signed_grant.signer);
    }
    let grant = &signed_grant.grant;
    let meta = &episode.record.meta;
    statement
        .verify()
        .map_err(|e| refuse("statement_signature", e.to_string()))?;
    signed_grant
        .verify_self_signed()
        .map_err(|e| refuse("grant_signature", e.to_string()))?;
    if let Some(pinned) = trusted {
        let reached = follow_rotations(pinned, &episode.coordinator_rotations);
        if reached != signed_grant.signer {
            return Err(refuse(
                "coordinator_key",
                format!(
                    "the grant is signed by {}, the trusted coordinator key is {}",
                    hex(&signed_grant.signer),
                    hex(&reached)
                ),
            ));
        }
    }
    if statement.signer != grant.worker_key {
        return Err(refuse(
            "worker_key",
            format!(
                "the statement is signed by {}, the grant names worker key {}",
                hex(&statement.signer),
                hex(&grant.worker_key)
            ),
        ));
    }
    episode
        .worker_keys
        .verify_by(&signed_grant.signer)
        .map_err(|e| refuse("worker_keys", e.to_string()))?;
    if episode
        .worker_keys
        .value
        .find(&grant.worker_id, &statement.signer, grant.issued_at_ns)
        .is_none()
    {
        return Err(refuse(
            "worker_keys",
            format!(
                "key {} of `{}` is not in the coordinator's list at the grant's time",
                hex(&statement.signer),
                grant.worker_id
            ),
        ));
    }
    if s.worker_id != grant.worker_id {
        return Err(refuse(
            "worker_id",
            format!(
                "the statement is by `{}`, the grant for `{}`",
                s.worker_id, grant.worker_id
            ),
        ));
    }
    if &grant.archiver_key != archiver {
        return Err(refuse(
            "archiver_key",
            format!(
                "the grant names archiver {}, this archiver is {}",
                hex(&grant.archiver_key),
                hex(archiver)
            ),
        ));
    }
    if &s.content_hash != content_hash {
        return Err(refuse(
            "content_hash",
            format!(
                "the episode hashes to {}, the statement says {}",
                hex(content_hash),
                hex(&s.content_hash)
            ),
        ));
    }
    if s.episode_id != meta.episode_id
        || episode_index(&grant.session_id, &s.episode_id) != Some(s.episode_index)
    {
        return Err(refuse(
            "episode_index",
            format!(
                "`{}` is not episode {} of session `{}`",
                meta.episode_id, s.episode_index, grant.session_id
            ),
        ));
    }
    let mismatches = check_tags(meta, grant, s.episode_index);
    if !mismatches.is_empty() {
        let listed: Vec<String> = mismatches.iter().map(ToString::to_string).collect();
        return Err(refuse("tags", listed.join("; ")));
    }
    Ok(signed_grant.signer)
}
