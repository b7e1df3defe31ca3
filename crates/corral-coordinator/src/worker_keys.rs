//! The worker keys the coordinator trusts: each worker's Ed25519 key, registered with its
//! hello, with the window in which grants may name it. Kept in `worker-keys.json` beside the
//! coordinator's key (written atomically after every change), so a restarted coordinator knows
//! its fleet and old episodes keep a listed key.
//!
//! A worker's first key is trusted on first use. A different key for a known worker is taken
//! only with a hand-over signed by the key trusted now (`corral keys rotate worker`): the old
//! key's window ends, the new one's starts. Anything else is refused, so a host that claims a
//! known worker's id cannot register a key of its own.

use std::path::PathBuf;

use corral_wire::auth::{Key32, hex, parse_key};
use corral_wire::provenance::{KeyRotation, Signed, WorkerKey, WorkerKeyList};
use serde::{Deserialize, Serialize};

use crate::CoordinatorError;

/// The file name, beside the coordinator's key.
pub const WORKER_KEYS_FILE: &str = "worker-keys.json";

#[derive(Serialize, Deserialize)]
struct Entry {
    worker_id: String,
    key: String,
    valid_from_ns: u64,
    valid_until_ns: Option<u64>,
    bound_by: String,
}

#[derive(Serialize, Deserialize, Default)]
struct File {
    keys: Vec<Entry>,
}

/// What a hello did to the list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Registered {
    /// The key was already the worker's current one.
    Known,
    /// A new worker, trusted on first use.
    New,
    /// A rotation: the old key retired.
    Rotated,
}

#[derive(Debug, Default)]
pub(crate) struct WorkerKeys {
    path: Option<PathBuf>,
    keys: Vec<WorkerKey>,
}

impl WorkerKeys {
    /// The list kept at `path` (empty if there is no file yet); in memory only for `None`.
    pub(crate) fn open(path: Option<PathBuf>) -> Result<WorkerKeys, CoordinatorError> {
        let mut keys = Vec::new();
        if let Some(path) = &path
            && path.exists()
        {
            let bad = |detail: String| {
                CoordinatorError::Config(format!("worker keys {}: {detail}", path.display()))
            };
            let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
            let file: File = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
            for e in file.keys {
                keys.push(WorkerKey {
                    key: parse_key(&e.key).ok_or_else(|| {
                        bad(format!("key of `{}` is not 64 hex digits", e.worker_id))
                    })?,
                    worker_id: e.worker_id,
                    valid_from_ns: e.valid_from_ns,
                    valid_until_ns: e.valid_until_ns,
                    bound_by: e.bound_by,
                });
            }
        }
        Ok(WorkerKeys { path, keys })
    }

    /// The key grants for `worker_id` name now.
    pub(crate) fn current(&self, worker_id: &str) -> Option<Key32> {
        self.keys
            .iter()
            .rev()
            .find(|k| k.worker_id == worker_id && k.valid_until_ns.is_none())
            .map(|k| k.key)
    }

    /// Takes `key` for `worker_id` if it is the current key, the first key of a new worker, or
    /// a hand-over from the current key; `Err` says why not.
    pub(crate) fn register(
        &mut self,
        worker_id: &str,
        key: Key32,
        rotation: Option<&Signed<KeyRotation>>,
        bound_by: &str,
        now: u64,
    ) -> Result<Registered, String> {
        let registered = match self.current(worker_id) {
            Some(current) if current == key => return Ok(Registered::Known),
            None if self
                .keys
                .iter()
                .any(|k| k.worker_id == worker_id && k.key == key) =>
            {
                return Err(format!("key {} of `{worker_id}` is retired", hex(&key)));
            }
            None => {
                self.keys.push(WorkerKey {
                    worker_id: worker_id.to_owned(),
                    key,
                    valid_from_ns: now,
                    valid_until_ns: None,
                    bound_by: bound_by.to_owned(),
                });
                Registered::New
            }
            Some(current) => {
                let Some(r) = rotation else {
                    return Err(format!(
                        "`{worker_id}` presents key {}, but {} is trusted; a new key needs a \
                         hand-over signed by the old one (corral keys rotate worker)",
                        hex(&key),
                        hex(&current)
                    ));
                };
                if r.value.old != current || r.value.new != key {
                    return Err(format!(
                        "the hand-over is from {} to {}, not from the trusted {} to {}",
                        hex(&r.value.old),
                        hex(&r.value.new),
                        hex(&current),
                        hex(&key)
                    ));
                }
                r.verify_by(&current)
                    .map_err(|e| format!("the hand-over does not verify: {e}"))?;
                for k in &mut self.keys {
                    if k.worker_id == worker_id && k.valid_until_ns.is_none() {
                        k.valid_until_ns = Some(now);
                    }
                }
                self.keys.push(WorkerKey {
                    worker_id: worker_id.to_owned(),
                    key,
                    valid_from_ns: now,
                    valid_until_ns: None,
                    bound_by: "rotation".to_owned(),
                });
                Registered::Rotated
            }
        };
        if let Err(e) = self.store() {
            // Trusted in memory; a restart would ask for the key again.
            tracing::warn!(error = %e, "worker keys not stored");
        }
        Ok(registered)
    }

    /// Every key of `worker_id` (or of every worker for `None`), oldest first, as a list to sign.
    pub(crate) fn list(&self, worker_id: Option<&str>, now: u64) -> WorkerKeyList {
        WorkerKeyList {
            issued_at_ns: now,
            keys: self
                .keys
                .iter()
                .filter(|k| worker_id.is_none_or(|w| k.worker_id == w))
                .cloned()
                .collect(),
        }
    }

    fn store(&self) -> Result<(), String> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let file = File {
            keys: self
                .keys
                .iter()
                .map(|k| Entry {
                    worker_id: k.worker_id.clone(),
                    key: hex(&k.key),
                    valid_from_ns: k.valid_from_ns,
                    valid_until_ns: k.valid_until_ns,
                    bound_by: k.bound_by.clone(),
                })
                .collect(),
        };
        let json = serde_json::to_string_pretty(&file).map_err(|e| e.to_string())?;
        corral_bus::keyfile::write_public_file(path, &format!("{json}\n"))
            .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::auth::SigningKey;

    #[test]
    fn first_use_then_only_a_signed_hand_over_changes_a_workers_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(WORKER_KEYS_FILE);
        let mut keys = WorkerKeys::open(Some(path.clone())).unwrap();
        let old = SigningKey::from_seed([1; 32]);
        let new = SigningKey::from_seed([2; 32]);
        let thief = SigningKey::from_seed([3; 32]);
        assert_eq!(
            keys.register("w1", old.public(), None, "first-use", 10),
            Ok(Registered::New)
        );
        assert_eq!(
            keys.register("w1", old.public(), None, "first-use", 11),
            Ok(Registered::Known)
        );
        // Another key without a hand-over, or with one signed by the wrong key: refused.
        let err = keys
            .register("w1", thief.public(), None, "first-use", 12)
            .unwrap_err();
        assert!(err.contains("hand-over"), "{err}");
        let forged = thief
            .sign_statement(KeyRotation {
                old: old.public(),
                new: thief.public(),
                at_ns: 12,
            })
            .unwrap();
        assert!(
            keys.register("w1", thief.public(), Some(&forged), "first-use", 12)
                .is_err()
        );
        let handover = old
            .sign_statement(KeyRotation {
                old: old.public(),
                new: new.public(),
                at_ns: 20,
            })
            .unwrap();
        assert_eq!(
            keys.register("w1", new.public(), Some(&handover), "first-use", 20),
            Ok(Registered::Rotated)
        );
        assert_eq!(keys.current("w1"), Some(new.public()));
        // Kept across a restart, windows included; the retired key is not taken back.
        let reopened = WorkerKeys::open(Some(path)).unwrap();
        let list = reopened.list(Some("w1"), 30);
        assert_eq!(list.keys.len(), 2);
        assert_eq!(list.keys[0].valid_until_ns, Some(20));
        assert!(list.find("w1", &old.public(), 15).is_some());
        assert!(list.find("w1", &old.public(), 25).is_none());
        assert!(list.find("w1", &new.public(), 25).is_some());
        let mut reopened = reopened;
        assert!(
            reopened
                .register("w1", old.public(), Some(&handover), "first-use", 31)
                .is_err()
        );
    }
}
