//! Who may say what: the coordinator's signed session grants, per-session capabilities and the
//! keyed MACs they make, and the archiver's signed commit receipts.
//!
//! - A **grant** ([`SessionGrant`]) is the coordinator's statement that a session exists: who,
//!   where, what, with which seeds and limits, until when it may be opened. The coordinator signs
//!   it with Ed25519 ([`SigningKey::sign_grant`]); a worker opens a session only for a grant that
//!   verifies under the coordinator key it pinned ([`SignedGrant::verify`]).
//! - A **capability** is a 32-byte secret per session. It reaches only the worker (inside
//!   `OpenSession`) and the operator (inside its `JoinReply`); the grant carries only its BLAKE3
//!   hash, so a grant may be shown to anyone (and, later, stored in the dataset). Every `Action`
//!   and `SessionControl` ends in a 32-byte MAC: BLAKE3 in keyed mode, keyed with the capability,
//!   over the message's framed bytes up to the MAC ([`seal`] / [`verify`]).
//! - The **event key** is a second per-session secret that only the coordinator and the worker
//!   hold: session events are MAC'd with it, so an operator (who holds the capability, not the
//!   event key) cannot speak for its worker.
//! - A **receipt** ([`CommitReceipt`]) is the archiver's signed statement that an episode is
//!   durable in the dataset. The coordinator counts an episode only on a receipt that verifies
//!   under the archiver key it trusts; a worker deletes its spool copy only on one.
//!
//! ```
//! use corral_wire::auth::{self, SigningKey};
//! use corral_wire::teleop_to_worker::{Action, ActionPayload};
//! use corral_wire::Message;
//! let capability = [7u8; 32];
//! let mut message = Message::Action(Action {
//!     session_id: "s1".into(),
//!     episode_id: "s1-e000".into(),
//!     operator_id: "alice".into(),
//!     seq: 1,
//!     sent_at_ns: 0,
//!     payload: ActionPayload::Discrete(1),
//!     mac: [0; 32],
//! });
//! let bytes = auth::seal(&mut message, &capability).unwrap();
//! assert!(auth::verify(&message, &capability).is_ok());
//! assert!(auth::verify(&message, &[8u8; 32]).is_err());
//! # let _ = bytes;
//! let key = SigningKey::from_seed([1; 32]);
//! assert_eq!(key.public().len(), 32);
//! ```

use serde::{Deserialize, Serialize};

use crate::coordinator_to_worker::SessionLimits;
use crate::record::EpisodeOutcome;
use crate::{Message, WireError, encode};

/// A 32-byte secret or public key.
pub type Key32 = [u8; 32];

/// Length of every MAC, bytes.
pub const MAC_LEN: usize = 32;

/// Largest step allowed between a session's last accepted sequence number and the next one
/// (actions and session control alike; before the first, the last is taken as 0). A client
/// counts from 1 in each new session; anything further ahead is refused, so a single message
/// can never push the session's counter out of its owner's reach.
pub const MAX_SEQ_JUMP: u64 = 1 << 20;

/// Prefix of the bytes a grant signature covers.
pub const GRANT_DOMAIN: &[u8] = b"corral/v3 session grant\n";
/// Prefix of the bytes a receipt signature covers.
pub const RECEIPT_DOMAIN: &[u8] = b"corral/v3 commit receipt\n";
/// Prefix of the keyed hash that seals a replacement session's capability.
pub const REASSIGN_DOMAIN: &[u8] = b"corral/v3 reassigned capability\n";

/// Why an authenticated message or a signature was refused.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum AuthError {
    /// The message kind carries no MAC.
    #[error("{kind} carries no MAC")]
    NotAuthenticated {
        /// Kind of message.
        kind: &'static str,
    },
    /// The MAC does not match the session's key.
    #[error("bad MAC")]
    BadMac,
    /// A signature is not 64 bytes, or does not verify.
    #[error("bad signature: {detail}")]
    BadSignature {
        /// What failed.
        detail: String,
    },
    /// The signer is not the key trusted for this.
    #[error("signed by {found}, not the trusted key {trusted}")]
    UntrustedSigner {
        /// Hex of the signer's key.
        found: String,
        /// Hex of the trusted key.
        trusted: String,
    },
    /// The message could not be encoded (only for out-of-range data).
    #[error(transparent)]
    Wire(#[from] WireError),
}

/// What the coordinator grants when it opens a session. Signed as a whole; see the module doc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionGrant {
    /// Operator the session belongs to (from the coordinator's registry).
    pub operator_id: String,
    /// The operator's proficiency label.
    pub proficiency: String,
    /// Session id.
    pub session_id: String,
    /// The one worker that may host it.
    pub worker_id: String,
    /// Task.
    pub task_id: String,
    /// Robot.
    pub embodiment: String,
    /// Episode `k` of the session uses seed `seed_base + k`.
    pub seed_base: u64,
    /// Most episodes in the session.
    pub max_episodes: u32,
    /// Lockstep (one step per action) or real time.
    pub lockstep: bool,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// The session's time limits.
    pub limits: SessionLimits,
    /// BLAKE3 of the plan line's simulator options (`OpenSession.env_options` bytes).
    pub env_options_hash: Key32,
    /// BLAKE3 of the session's capability.
    pub capability_hash: Key32,
    /// BLAKE3 of the session's event key.
    pub event_key_hash: Key32,
    /// The archiver key whose receipts count for this session (all zero: none known).
    pub archiver_key: Key32,
    /// The worker's Ed25519 key, as the coordinator trusts it: the worker signs each episode's
    /// statement with it ([`crate::provenance::EpisodeStatement`]).
    pub worker_key: Key32,
    /// Coordinator wall clock at signing, ns since the Unix epoch.
    pub issued_at_ns: u64,
    /// A worker opens the session only before this (ns since the Unix epoch).
    pub expires_at_ns: u64,
}

/// A grant with the coordinator's signature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedGrant {
    /// What is granted.
    pub grant: SessionGrant,
    /// The coordinator's Ed25519 public key.
    pub signer: Key32,
    /// Ed25519 signature (64 bytes) over [`GRANT_DOMAIN`] followed by the grant's encoding.
    pub signature: Vec<u8>,
}

impl SignedGrant {
    /// Checks the signature, and that `trusted` signed it.
    pub fn verify(&self, trusted: &Key32) -> Result<(), AuthError> {
        if &self.signer != trusted {
            return Err(AuthError::UntrustedSigner {
                found: hex(&self.signer),
                trusted: hex(trusted),
            });
        }
        verify_signature(&self.signer, GRANT_DOMAIN, &self.grant, &self.signature)
    }

    /// Checks the signature under the key the grant names (trust on first use).
    pub fn verify_self_signed(&self) -> Result<(), AuthError> {
        verify_signature(&self.signer, GRANT_DOMAIN, &self.grant, &self.signature)
    }
}

/// The archiver's statement that an episode is durable in the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommitReceipt {
    /// Episode.
    pub episode_id: String,
    /// Its session.
    pub session_id: String,
    /// Operator tag as committed.
    pub operator_id: String,
    /// Task.
    pub task_id: String,
    /// Robot.
    pub embodiment: String,
    /// How it ended.
    pub outcome: EpisodeOutcome,
    /// Success tag.
    pub success: bool,
    /// Number of steps.
    pub length: u32,
    /// BLAKE3 content hash of the episode as committed (dataset-format.md §5).
    pub content_hash: Key32,
    /// Committed in quarantine (failed the gate; not counted).
    pub quarantined: bool,
    /// Archiver wall clock, ns since the Unix epoch.
    pub at_ns: u64,
}

impl CommitReceipt {
    /// The receipt for an episode with these tags and content hash, stamped `at_ns`.
    pub fn of(
        meta: &crate::record::EpisodeMeta,
        content_hash: Key32,
        quarantined: bool,
        at_ns: u64,
    ) -> CommitReceipt {
        CommitReceipt {
            episode_id: meta.episode_id.clone(),
            session_id: meta.session_id.clone(),
            operator_id: meta.operator_id.clone(),
            task_id: meta.task_id.clone(),
            embodiment: meta.embodiment.clone(),
            outcome: meta.outcome,
            success: meta.success,
            length: meta.length,
            content_hash,
            quarantined,
            at_ns,
        }
    }
}

/// A receipt with the archiver's signature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedReceipt {
    /// What is stated.
    pub receipt: CommitReceipt,
    /// The archiver's Ed25519 public key.
    pub signer: Key32,
    /// Ed25519 signature (64 bytes) over [`RECEIPT_DOMAIN`] followed by the receipt's encoding.
    pub signature: Vec<u8>,
}

impl SignedReceipt {
    /// Checks the signature, and that `trusted` signed it.
    pub fn verify(&self, trusted: &Key32) -> Result<(), AuthError> {
        if &self.signer != trusted {
            return Err(AuthError::UntrustedSigner {
                found: hex(&self.signer),
                trusted: hex(trusted),
            });
        }
        verify_signature(&self.signer, RECEIPT_DOMAIN, &self.receipt, &self.signature)
    }
}

/// An Ed25519 signing key (the coordinator's, the archiver's).
#[derive(Clone)]
pub struct SigningKey(ed25519_dalek::SigningKey);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the secret.
        write!(f, "SigningKey({})", hex(&self.public()))
    }
}

impl SigningKey {
    /// From a 32-byte secret seed.
    pub fn from_seed(seed: Key32) -> SigningKey {
        SigningKey(ed25519_dalek::SigningKey::from_bytes(&seed))
    }

    /// A fresh key from the operating system's randomness.
    pub fn generate() -> Result<SigningKey, getrandom::Error> {
        Ok(SigningKey::from_seed(random_key()?))
    }

    /// The secret seed (to store it).
    pub fn seed(&self) -> Key32 {
        self.0.to_bytes()
    }

    /// The public key.
    pub fn public(&self) -> Key32 {
        self.0.verifying_key().to_bytes()
    }

    /// Signs a grant.
    pub fn sign_grant(&self, grant: SessionGrant) -> Result<SignedGrant, AuthError> {
        let signature = self.sign(GRANT_DOMAIN, &grant)?;
        Ok(SignedGrant {
            grant,
            signer: self.public(),
            signature,
        })
    }

    /// Signs a receipt.
    pub fn sign_receipt(&self, receipt: CommitReceipt) -> Result<SignedReceipt, AuthError> {
        let signature = self.sign(RECEIPT_DOMAIN, &receipt)?;
        Ok(SignedReceipt {
            receipt,
            signer: self.public(),
            signature,
        })
    }

    /// Signs a provenance statement ([`crate::provenance`]).
    pub fn sign_statement<T: crate::provenance::Statement>(
        &self,
        value: T,
    ) -> Result<crate::provenance::Signed<T>, AuthError> {
        let signature = self.sign(T::DOMAIN, &value)?;
        Ok(crate::provenance::Signed {
            value,
            signer: self.public(),
            signature,
        })
    }

    fn sign<T: Serialize>(&self, domain: &[u8], value: &T) -> Result<Vec<u8>, AuthError> {
        use ed25519_dalek::Signer;
        let bytes = signed_bytes(domain, value)?;
        Ok(self.0.sign(&bytes).to_bytes().to_vec())
    }
}

/// The keys of a whole system run in one process (`corral up`, benchmarks, tests): fresh
/// coordinator and archiver keys, which each role then pins exactly
/// (`CoordinatorConfig::embedded`, `WorkerConfig::embedded`, `ArchiverConfig::embedded`), and
/// one key per worker id ([`EmbeddedKeys::worker`]).
#[derive(Debug, Clone)]
pub struct EmbeddedKeys {
    /// Signs session grants.
    pub coordinator: SigningKey,
    /// Signs commit receipts.
    pub archiver: SigningKey,
    /// Secret from which each worker's key is derived.
    worker_seed: Key32,
}

impl EmbeddedKeys {
    /// Fresh keys.
    pub fn generate() -> Result<EmbeddedKeys, getrandom::Error> {
        Ok(EmbeddedKeys {
            coordinator: SigningKey::generate()?,
            archiver: SigningKey::generate()?,
            worker_seed: random_key()?,
        })
    }

    /// The signing key of worker `worker_id` in this process (the same for the same id).
    pub fn worker(&self, worker_id: &str) -> SigningKey {
        SigningKey::from_seed(blake3::keyed_hash(&self.worker_seed, worker_id.as_bytes()).into())
    }
}

/// 32 bytes from the operating system's randomness (capabilities, event keys, key seeds).
pub fn random_key() -> Result<Key32, getrandom::Error> {
    let mut key = [0u8; 32];
    getrandom::fill(&mut key)?;
    Ok(key)
}

/// BLAKE3 of `bytes` (what a grant stores of a secret or of the simulator options).
pub fn hash(bytes: &[u8]) -> Key32 {
    *blake3::hash(bytes).as_bytes()
}

/// The bytes a signature covers: `domain` followed by the value's encoding in the wire codec's
/// layout (little-endian, fixed-width integers).
pub fn signed_bytes<T: Serialize>(domain: &[u8], value: &T) -> Result<Vec<u8>, AuthError> {
    let mut out = domain.to_vec();
    bincode::serde::encode_into_std_write(value, &mut out, bincode::config::legacy()).map_err(
        |e| WireError::Encode {
            detail: e.to_string(),
        },
    )?;
    Ok(out)
}

pub(crate) fn verify_signature<T: Serialize>(
    signer: &Key32,
    domain: &[u8],
    value: &T,
    signature: &[u8],
) -> Result<(), AuthError> {
    let bad = |detail: String| AuthError::BadSignature { detail };
    let key = ed25519_dalek::VerifyingKey::from_bytes(signer)
        .map_err(|e| bad(format!("signer is not a public key: {e}")))?;
    let bytes: [u8; 64] = signature
        .try_into()
        .map_err(|_| bad(format!("{} bytes, not 64", signature.len())))?;
    let signature = ed25519_dalek::Signature::from_bytes(&bytes);
    key.verify_strict(&signed_bytes(domain, value)?, &signature)
        .map_err(|e| bad(e.to_string()))
}

/// The MAC field of a message that carries one.
fn mac_field(message: &mut Message) -> Option<&mut [u8; MAC_LEN]> {
    match message {
        Message::Action(a) => Some(&mut a.mac),
        Message::SessionControl(c) => Some(&mut c.mac),
        Message::SessionEvent(e) => Some(&mut e.mac),
        _ => None,
    }
}

/// The MAC of a message under `key`: BLAKE3 keyed with `key` over its framed bytes up to (not
/// including) the MAC, which is the last field of every authenticated message.
pub fn mac(message: &Message, key: &Key32) -> Result<[u8; MAC_LEN], AuthError> {
    let bytes = encode(message)?;
    mac_of_frame(&bytes, key)
}

/// The MAC of an already framed message (its last [`MAC_LEN`] bytes are the MAC field).
pub fn mac_of_frame(frame: &[u8], key: &Key32) -> Result<[u8; MAC_LEN], AuthError> {
    let Some(body) = frame.len().checked_sub(MAC_LEN).map(|n| &frame[..n]) else {
        return Err(AuthError::BadMac);
    };
    Ok(*blake3::keyed_hash(key, body).as_bytes())
}

/// Fills in the message's MAC under `key` and returns its framed bytes, ready to send.
pub fn seal(message: &mut Message, key: &Key32) -> Result<Vec<u8>, AuthError> {
    let kind = message.kind();
    let Some(field) = mac_field(message) else {
        return Err(AuthError::NotAuthenticated { kind });
    };
    *field = [0; MAC_LEN];
    let mut bytes = encode(message)?;
    let tag = mac_of_frame(&bytes, key)?;
    let n = bytes.len() - MAC_LEN;
    bytes[n..].copy_from_slice(&tag);
    if let Some(field) = mac_field(message) {
        *field = tag;
    }
    Ok(bytes)
}

/// Checks a decoded message's MAC under `key`, in constant time.
pub fn verify(message: &Message, key: &Key32) -> Result<(), AuthError> {
    let claimed = match message {
        Message::Action(a) => a.mac,
        Message::SessionControl(c) => c.mac,
        Message::SessionEvent(e) => e.mac,
        other => {
            return Err(AuthError::NotAuthenticated { kind: other.kind() });
        }
    };
    // The codec is canonical (fixed-width integers, no trailing bytes accepted), so encoding
    // the decoded message gives back the bytes that were received.
    let expected = blake3::Hash::from(mac(message, key)?);
    // `blake3::Hash` compares in constant time.
    if expected == blake3::Hash::from(claimed) {
        Ok(())
    } else {
        Err(AuthError::BadMac)
    }
}

/// Seals (or unseals: the operation is its own inverse) a replacement session's capability for
/// the `Reassigned` event, which travels on the old session's event key: XOR with BLAKE3 keyed
/// with the old capability over [`REASSIGN_DOMAIN`] followed by the new session id.
pub fn seal_capability(old: &Key32, new_session_id: &str, capability: &Key32) -> Key32 {
    let mut hasher = blake3::Hasher::new_keyed(old);
    hasher.update(REASSIGN_DOMAIN);
    hasher.update(new_session_id.as_bytes());
    let pad = hasher.finalize();
    let mut out = *capability;
    for (o, p) in out.iter_mut().zip(pad.as_bytes()) {
        *o ^= p;
    }
    out
}

/// Whether `seq` may follow `last` (the last accepted sequence number, `None` before the
/// first): strictly greater, and at most [`MAX_SEQ_JUMP`] ahead.
pub fn seq_acceptable(last: Option<u64>, seq: u64) -> bool {
    let base = last.unwrap_or(0);
    (last.is_none() || seq > base) && seq.saturating_sub(base) <= MAX_SEQ_JUMP
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Parses 64 hex digits into a key.
pub fn parse_key(text: &str) -> Option<Key32> {
    parse_hex(text)?.try_into().ok()
}

/// Parses an even number of hex digits (either case; surrounding whitespace ignored).
pub fn parse_hex(text: &str) -> Option<Vec<u8>> {
    let text = text.trim();
    if !text.len().is_multiple_of(2) || !text.is_ascii() {
        return None;
    }
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode;
    use crate::teleop_to_worker::{Action, ActionPayload, ControlCommand, SessionControl};

    fn action(seq: u64) -> Message {
        Message::Action(Action {
            session_id: "s1".into(),
            episode_id: "s1-e000".into(),
            operator_id: "alice".into(),
            seq,
            sent_at_ns: 1,
            payload: ActionPayload::JointEfforts(vec![0.5]),
            mac: [0; 32],
        })
    }

    #[test]
    fn a_sealed_message_verifies_only_under_its_key_and_unchanged() {
        let key = [3u8; 32];
        let mut m = action(5);
        let bytes = seal(&mut m, &key).unwrap();
        let received = decode(&bytes).unwrap();
        assert_eq!(received, m);
        verify(&received, &key).unwrap();
        assert_eq!(verify(&received, &[4u8; 32]), Err(AuthError::BadMac));
        // Any change of a field breaks it.
        let Message::Action(mut a) = received else {
            panic!()
        };
        a.seq += 1;
        assert_eq!(verify(&Message::Action(a), &key), Err(AuthError::BadMac));
        // Unsealed (all-zero MAC) is refused.
        assert_eq!(verify(&action(5), &key), Err(AuthError::BadMac));
    }

    #[test]
    fn control_and_actions_under_one_key_do_not_verify_as_each_other() {
        let key = [9u8; 32];
        let mut c = Message::SessionControl(SessionControl {
            session_id: "s1".into(),
            operator_id: "alice".into(),
            command: ControlCommand::StartEpisode,
            seq: 1,
            mac: [0; 32],
        });
        seal(&mut c, &key).unwrap();
        let Message::SessionControl(sc) = &c else {
            panic!()
        };
        let mut a = action(1);
        if let Message::Action(a) = &mut a {
            a.mac = sc.mac;
        }
        assert!(verify(&a, &key).is_err());
        assert!(matches!(
            seal(&mut Message::Ack, &key),
            Err(AuthError::NotAuthenticated { .. })
        ));
    }

    fn grant() -> SessionGrant {
        SessionGrant {
            operator_id: "alice".into(),
            proficiency: "expert".into(),
            session_id: "s1".into(),
            worker_id: "w1".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            seed_base: 42,
            max_episodes: 2,
            lockstep: true,
            control_rate_hz: 20.0,
            limits: SessionLimits::NONE,
            env_options_hash: hash(b""),
            capability_hash: hash(&[1; 32]),
            event_key_hash: hash(&[2; 32]),
            archiver_key: [0; 32],
            worker_key: [3; 32],
            issued_at_ns: 1,
            expires_at_ns: 2,
        }
    }

    #[test]
    fn grants_verify_under_the_signer_only_and_any_change_breaks_them() {
        let key = SigningKey::from_seed([1; 32]);
        let other = SigningKey::from_seed([2; 32]);
        let signed = key.sign_grant(grant()).unwrap();
        signed.verify(&key.public()).unwrap();
        signed.verify_self_signed().unwrap();
        assert!(matches!(
            signed.verify(&other.public()),
            Err(AuthError::UntrustedSigner { .. })
        ));
        let mut forged = signed.clone();
        forged.grant.operator_id = "bob".into();
        assert!(matches!(
            forged.verify(&key.public()),
            Err(AuthError::BadSignature { .. })
        ));
        // Re-signed by another key and claiming it: untrusted.
        let mut resigned = other.sign_grant(grant()).unwrap();
        assert!(resigned.verify(&key.public()).is_err());
        resigned.signer = key.public();
        assert!(resigned.verify(&key.public()).is_err());
        let mut short = signed;
        short.signature.pop();
        assert!(short.verify(&key.public()).is_err());
    }

    #[test]
    fn sealed_capabilities_open_with_the_old_one_only() {
        let old = [5u8; 32];
        let new = [6u8; 32];
        let sealed = seal_capability(&old, "s2", &new);
        assert_ne!(sealed, new);
        assert_eq!(seal_capability(&old, "s2", &sealed), new);
        assert_ne!(seal_capability(&[7u8; 32], "s2", &sealed), new);
        assert_ne!(seal_capability(&old, "s3", &sealed), new);
    }

    #[test]
    fn sequence_numbers_may_not_jump_far_ahead() {
        assert!(seq_acceptable(None, 0));
        assert!(seq_acceptable(None, 1));
        assert!(seq_acceptable(None, MAX_SEQ_JUMP));
        assert!(!seq_acceptable(None, MAX_SEQ_JUMP + 1));
        assert!(!seq_acceptable(None, u64::MAX));
        assert!(seq_acceptable(Some(10), 11));
        assert!(!seq_acceptable(Some(10), 10));
        assert!(!seq_acceptable(Some(10), 9));
        assert!(seq_acceptable(Some(10), 10 + MAX_SEQ_JUMP));
        assert!(!seq_acceptable(Some(10), 11 + MAX_SEQ_JUMP));
    }

    #[test]
    fn keys_print_and_parse_as_hex() {
        let k = SigningKey::from_seed([0xab; 32]).public();
        assert_eq!(parse_key(&hex(&k)), Some(k));
        assert_eq!(parse_key("zz"), None);
        assert_eq!(parse_key(&"é".repeat(32)), None);
    }
}
