//! Where an episode came from, in statements anyone can check offline: the worker's signed
//! statement about each episode it recorded, the coordinator's signed list of worker keys, key
//! rotations, and the derivation records of episodes a tool made from others.
//!
//! Every statement here is a [`Signed`] value: an Ed25519 signature over the statement's domain
//! string followed by its encoding in the wire codec's layout ([`crate::auth::signed_bytes`]).
//! The chain a verifier follows for one collected episode:
//!
//! 1. the coordinator's [`SignedGrant`] (inside the statement) verifies under a coordinator key
//!    the verifier trusts, issued inside that key's validity window;
//! 2. the worker's [`EpisodeStatement`] verifies under the key the grant names
//!    ([`SessionGrant::worker_key`]), and that key is in a coordinator-signed [`WorkerKeyList`]
//!    whose window covers the grant;
//! 3. the episode's tags equal the grant's ([`check_tags`]), and its content hash equals the
//!    statement's;
//! 4. the archiver's receipt verifies under the archiver key the grant names and states the same
//!    content hash.
//!
//! ```
//! use corral_wire::auth::SigningKey;
//! use corral_wire::provenance::{KeyRotation, Signed};
//! let old = SigningKey::from_seed([1; 32]);
//! let new = SigningKey::from_seed([2; 32]);
//! let rotation = old
//!     .sign_statement(KeyRotation { old: old.public(), new: new.public(), at_ns: 5 })
//!     .unwrap();
//! assert!(rotation.verify().is_ok());
//! assert!(rotation.verify_by(&new.public()).is_err());
//! ```

use serde::{Deserialize, Serialize};

use crate::auth::{AuthError, Key32, SessionGrant, SignedGrant, hex, verify_signature};
use crate::record::EpisodeMeta;

/// A statement type: what its signatures are domain-separated by.
pub trait Statement: Serialize {
    /// Prefix of the bytes its signature covers.
    const DOMAIN: &'static [u8];
}

/// A statement with its signer's Ed25519 signature over `DOMAIN ‖ encoding(value)`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Signed<T> {
    /// What is stated.
    pub value: T,
    /// Ed25519 public key of the signer.
    pub signer: Key32,
    /// Ed25519 signature, 64 bytes.
    pub signature: Vec<u8>,
}

impl<T: Statement> Signed<T> {
    /// Checks the signature under the key the statement names.
    pub fn verify(&self) -> Result<(), AuthError> {
        verify_signature(&self.signer, T::DOMAIN, &self.value, &self.signature)
    }

    /// Checks the signature, and that `trusted` made it.
    pub fn verify_by(&self, trusted: &Key32) -> Result<(), AuthError> {
        if &self.signer != trusted {
            return Err(AuthError::UntrustedSigner {
                found: hex(&self.signer),
                trusted: hex(trusted),
            });
        }
        self.verify()
    }
}

/// The worker's statement about one episode it recorded, signed with the worker's key when the
/// episode ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStatement {
    /// Episode id, `{session_id}-e{index:03}`.
    pub episode_id: String,
    /// Index of the episode in its session (its seed is the grant's `seed_base + index`).
    pub episode_index: u32,
    /// The worker that recorded it (the grant's `worker_id`).
    pub worker_id: String,
    /// BLAKE3 content hash of the episode (dataset-format.md §5).
    pub content_hash: Key32,
    /// The coordinator's grant for the session, as the worker received it.
    pub grant: SignedGrant,
    /// Worker wall clock at signing, ns since the Unix epoch.
    pub signed_at_ns: u64,
}

impl Statement for EpisodeStatement {
    const DOMAIN: &'static [u8] = b"corral/v3 episode statement\n";
}

/// Whether the half-open window `[from, until)` (`None`: no end) holds `at_ns`.
fn window_covers(from: u64, until: Option<u64>, at_ns: u64) -> bool {
    at_ns >= from && until.is_none_or(|u| at_ns < u)
}

/// One worker key the coordinator trusts, with the window in which grants may name it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerKey {
    /// The worker.
    pub worker_id: String,
    /// Its Ed25519 public key.
    pub key: Key32,
    /// Trusted from (coordinator wall clock, ns since the Unix epoch).
    pub valid_from_ns: u64,
    /// Retired at (a rotation), or `None` while current.
    pub valid_until_ns: Option<u64>,
    /// How the coordinator came to trust it: `first-use` (the worker's first hello),
    /// `rotation` (signed by the worker's previous key), `tls:<identity>` (a hello over the
    /// worker's own certificate, with access control at the router).
    pub bound_by: String,
}

impl WorkerKey {
    /// Whether a grant issued at `at_ns` may name this key.
    pub fn covers(&self, at_ns: u64) -> bool {
        window_covers(self.valid_from_ns, self.valid_until_ns, at_ns)
    }
}

/// Every worker key the coordinator trusts or trusted, signed by the coordinator.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerKeyList {
    /// Coordinator wall clock when the list was signed, ns since the Unix epoch.
    pub issued_at_ns: u64,
    /// The keys, oldest first.
    pub keys: Vec<WorkerKey>,
}

impl Statement for WorkerKeyList {
    const DOMAIN: &'static [u8] = b"corral/v3 worker keys\n";
}

impl WorkerKeyList {
    /// The entry for `worker_id`'s `key` whose window covers `at_ns`.
    pub fn find(&self, worker_id: &str, key: &Key32, at_ns: u64) -> Option<&WorkerKey> {
        self.keys
            .iter()
            .find(|k| k.worker_id == worker_id && &k.key == key && k.covers(at_ns))
    }
}

/// A key handing over to its successor, signed by the old key: how a worker's or the
/// coordinator's rotated key is believed by those who pinned the old one.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyRotation {
    /// The retired key.
    pub old: Key32,
    /// Its successor.
    pub new: Key32,
    /// When the old key was retired, ns since the Unix epoch.
    pub at_ns: u64,
}

impl Statement for KeyRotation {
    const DOMAIN: &'static [u8] = b"corral/v3 key rotation\n";
}

/// How a tool made an episode from another (augmentation, generation), signed by the tool's
/// site key.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Derivation {
    /// The derived episode's id.
    pub episode_id: String,
    /// Its content hash.
    pub content_hash: Key32,
    /// The parent episode's id.
    pub parent_episode_id: String,
    /// The parent's content hash, checked against the parent's own provenance.
    pub parent_content_hash: Key32,
    /// The transform, e.g. `obs-noise:0.01+subsample:2`.
    pub transform: String,
    /// Its seed.
    pub seed: u64,
    /// The tool and its version, e.g. `corral augment 0.1.0`.
    pub tool: String,
    /// Tool wall clock at signing, ns since the Unix epoch.
    pub at_ns: u64,
}

impl Statement for Derivation {
    const DOMAIN: &'static [u8] = b"corral/v3 derivation\n";
}

/// A public key trusted for a window of time.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrustedKey {
    /// Ed25519 public key, hex in JSON.
    #[serde(with = "hex_key")]
    pub key: Key32,
    /// Trusted from, ns since the Unix epoch (0: always).
    #[serde(default)]
    pub valid_from_ns: u64,
    /// Trusted until (exclusive), or `None`: still current.
    #[serde(default)]
    pub valid_until_ns: Option<u64>,
}

impl TrustedKey {
    /// Trusted at any time.
    pub fn always(key: Key32) -> TrustedKey {
        TrustedKey {
            key,
            valid_from_ns: 0,
            valid_until_ns: None,
        }
    }

    /// Whether the key may sign at `at_ns`.
    pub fn covers(&self, at_ns: u64) -> bool {
        window_covers(self.valid_from_ns, self.valid_until_ns, at_ns)
    }
}

mod hex_key {
    use super::{Key32, hex};
    use serde::{Deserialize, Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(key: &Key32, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&hex(key))
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Key32, D::Error> {
        let text = String::deserialize(d)?;
        crate::auth::parse_key(&text).ok_or_else(|| serde::de::Error::custom("not 64 hex digits"))
    }
}

/// A keys file: the public keys of one signer (a site's coordinator, a worker, a signing tool),
/// current and retired with their windows, and the rotations that link them. Written beside a
/// signing key as `<key file>.history.json` by `corral keys rotate`, printed by
/// `corral keys show --json`, and given to `corral dataset verify --coordinator-key`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeysFile {
    /// What the keys sign: `coordinator`, `worker`, `archiver` or `site`.
    pub role: String,
    /// The keys, oldest first.
    pub keys: Vec<TrustedKey>,
    /// The rotations, oldest first: hex of each [`Signed`]`<`[`KeyRotation`]`>`'s encoding.
    #[serde(default)]
    pub rotations: Vec<String>,
}

impl KeysFile {
    /// One key, trusted at any time.
    pub fn single(role: &str, key: Key32) -> KeysFile {
        KeysFile {
            role: role.to_owned(),
            keys: vec![TrustedKey::always(key)],
            rotations: Vec::new(),
        }
    }

    /// The rotations, decoded; the error names the first that does not decode.
    pub fn decoded_rotations(&self) -> Result<Vec<Signed<KeyRotation>>, String> {
        self.rotations
            .iter()
            .enumerate()
            .map(|(i, text)| {
                let bytes =
                    crate::auth::parse_hex(text).ok_or_else(|| format!("rotation {i}: not hex"))?;
                crate::decode_value(&bytes).map_err(|e| format!("rotation {i}: {e}"))
            })
            .collect()
    }
}

/// The key `pinned` hands over to along `rotations` (each must be signed by the key it
/// retires, and follow from the key reached so far); `pinned` itself if none applies.
pub fn follow_rotations(pinned: Key32, rotations: &[Signed<KeyRotation>]) -> Key32 {
    let mut current = pinned;
    for rotation in rotations {
        if rotation.value.old == current && rotation.verify_by(&current).is_ok() {
            current = rotation.value.new;
        }
    }
    current
}

/// The windows in which keys may sign, from trusted `anchors` extended along `rotations`: a
/// rotation signed by a key that is trusted at the rotation's time ends that key's window there
/// and starts its successor's.
pub fn rotation_windows(
    anchors: &[TrustedKey],
    rotations: &[Signed<KeyRotation>],
) -> Vec<TrustedKey> {
    let mut windows: Vec<TrustedKey> = anchors.to_vec();
    for rotation in rotations {
        let r = &rotation.value;
        if rotation.verify_by(&r.old).is_err() {
            continue;
        }
        let Some(old) = windows
            .iter()
            .position(|w| w.key == r.old && w.covers(r.at_ns))
        else {
            continue;
        };
        let until = windows[old].valid_until_ns;
        windows[old].valid_until_ns = Some(until.map_or(r.at_ns, |u| u.min(r.at_ns)));
        if !windows
            .iter()
            .any(|w| w.key == r.new && w.valid_from_ns == r.at_ns)
        {
            windows.push(TrustedKey {
                key: r.new,
                valid_from_ns: r.at_ns,
                valid_until_ns: until,
            });
        }
    }
    windows
}

/// One tag of an episode that differs from its grant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagMismatch {
    /// The tag.
    pub tag: &'static str,
    /// In the episode.
    pub episode: String,
    /// In the grant.
    pub granted: String,
}

impl std::fmt::Display for TagMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: episode says {:?}, the grant {:?}",
            self.tag, self.episode, self.granted
        )
    }
}

/// The index of `episode_id` in `session_id` (`{session_id}-e{index:03}`).
pub fn episode_index(session_id: &str, episode_id: &str) -> Option<u32> {
    let digits = episode_id.strip_prefix(session_id)?.strip_prefix("-e")?;
    if digits.len() < 3 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let index: u32 = digits.parse().ok()?;
    (format!("{session_id}-e{index:03}") == episode_id).then_some(index)
}

/// Every tag of `meta` that the grant fixes and that differs from it, given the episode's index
/// in its session: operator, proficiency, session, worker, task, embodiment, seed
/// (`seed_base + index`), episode id, lockstep and control rate; and the index within the
/// grant's episode count.
pub fn check_tags(meta: &EpisodeMeta, grant: &SessionGrant, index: u32) -> Vec<TagMismatch> {
    let pairs: [(&'static str, String, String); 10] = [
        (
            "operator_id",
            meta.operator_id.clone(),
            grant.operator_id.clone(),
        ),
        (
            "proficiency",
            meta.proficiency.clone(),
            grant.proficiency.clone(),
        ),
        (
            "session_id",
            meta.session_id.clone(),
            grant.session_id.clone(),
        ),
        ("worker_id", meta.worker_id.clone(), grant.worker_id.clone()),
        ("task_id", meta.task_id.clone(), grant.task_id.clone()),
        (
            "embodiment",
            meta.embodiment.clone(),
            grant.embodiment.clone(),
        ),
        (
            "seed",
            meta.seed.to_string(),
            grant.seed_base.wrapping_add(u64::from(index)).to_string(),
        ),
        (
            "episode_id",
            meta.episode_id.clone(),
            format!("{}-e{index:03}", grant.session_id),
        ),
        (
            "lockstep",
            meta.lockstep.to_string(),
            grant.lockstep.to_string(),
        ),
        (
            "control_rate_hz",
            format!("{:?}", meta.control_rate_hz),
            format!("{:?}", grant.control_rate_hz),
        ),
    ];
    let mut out: Vec<TagMismatch> = pairs
        .into_iter()
        .filter(|(_, episode, granted)| episode != granted)
        .map(|(tag, episode, granted)| TagMismatch {
            tag,
            episode,
            granted,
        })
        .collect();
    if index >= grant.max_episodes {
        out.push(TagMismatch {
            tag: "episode_index",
            episode: index.to_string(),
            granted: format!("below {}", grant.max_episodes),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_indices_are_read_only_from_the_canonical_form() {
        assert_eq!(episode_index("s1", "s1-e000"), Some(0));
        assert_eq!(episode_index("s1", "s1-e1234"), Some(1234));
        assert_eq!(episode_index("s1", "s1-e01"), None);
        assert_eq!(episode_index("s1", "s1-e0001"), None);
        assert_eq!(episode_index("s1", "s2-e000"), None);
        assert_eq!(episode_index("s1", "s1-e000~x"), None);
        assert_eq!(episode_index("s1", "s1-e-01"), None);
    }

    #[test]
    fn a_key_window_is_half_open() {
        let key = WorkerKey {
            worker_id: "w1".into(),
            key: [1; 32],
            valid_from_ns: 10,
            valid_until_ns: Some(20),
            bound_by: "first-use".into(),
        };
        assert!(!key.covers(9));
        assert!(key.covers(10));
        assert!(key.covers(19));
        assert!(!key.covers(20));
        let current = WorkerKey {
            valid_until_ns: None,
            ..key
        };
        assert!(current.covers(u64::MAX));
    }
}
