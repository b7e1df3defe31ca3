//! Key files: the coordinator's, the archiver's and each worker's Ed25519 signing keys, their
//! histories across rotations, and the public keys a role pins on first use.
//!
//! A signing key file holds the 32-byte secret seed as 64 hex digits and a newline; it is
//! created with permissions 0600 (owner only) and refused if anyone else may read it. A public
//! key file holds 64 hex digits. Both are written to a temporary file, fsynced and renamed, so a
//! crash never leaves half a key.

use std::io::Write;
use std::path::{Path, PathBuf};

use corral_wire::auth::{Key32, SigningKey, hex, parse_key};
use corral_wire::provenance::{KeyRotation, KeysFile, Signed, TrustedKey};

use crate::BusError;

fn key_error(path: &Path, detail: impl std::fmt::Display) -> BusError {
    BusError::Config {
        what: format!("key file {}", path.display()),
        detail: detail.to_string(),
    }
}

/// Loads the signing key at `path`, or makes a new one there (0600) if there is no file.
/// Returns the key and whether it was created.
pub fn load_or_create_signing_key(path: &Path) -> Result<(SigningKey, bool), BusError> {
    if path.exists() {
        return load_signing_key(path).map(|k| (k, false));
    }
    let key = SigningKey::generate().map_err(|e| key_error(path, e))?;
    write_atomically(path, &format!("{}\n", hex(&key.seed())), true)?;
    Ok((key, true))
}

/// Loads a signing key file, refusing one that others may read.
pub fn load_signing_key(path: &Path) -> Result<SigningKey, BusError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map_err(|e| key_error(path, e))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(key_error(
                path,
                format!(
                    "permissions {:o} let others read the secret key; run chmod 600 {}",
                    mode & 0o777,
                    path.display()
                ),
            ));
        }
    }
    let text = std::fs::read_to_string(path).map_err(|e| key_error(path, e))?;
    let seed = parse_key(&text).ok_or_else(|| key_error(path, "not 64 hex digits"))?;
    Ok(SigningKey::from_seed(seed))
}

/// Loads a public key file (64 hex digits).
pub fn load_public_key(path: &Path) -> Result<Key32, BusError> {
    let text = std::fs::read_to_string(path).map_err(|e| key_error(path, e))?;
    parse_key(&text).ok_or_else(|| key_error(path, "not 64 hex digits"))
}

/// Loads the public key pinned at `path`, if the file exists.
pub fn load_pinned(path: &Path) -> Result<Option<Key32>, BusError> {
    if path.exists() {
        load_public_key(path).map(Some)
    } else {
        Ok(None)
    }
}

/// Stores a public key (trust on first use), atomically.
pub fn store_public_key(path: &Path, key: &Key32) -> Result<(), BusError> {
    write_atomically(path, &format!("{}\n", hex(key)), false)
}

/// A key given on the command line or in a config file: 64 hex digits, or the path of a file
/// holding them.
pub fn parse_key_or_file(text: &str) -> Result<Key32, BusError> {
    if let Some(key) = parse_key(text) {
        return Ok(key);
    }
    let path = Path::new(text);
    if path.is_file() {
        return load_public_key(path);
    }
    Err(BusError::Config {
        what: "public key".into(),
        detail: format!("`{text}` is neither 64 hex digits nor a key file"),
    })
}

/// The history file of the signing key at `key_path`: `<key file>.history.json`, a
/// [`KeysFile`] of every key that file held, with windows and rotations.
pub fn history_path(key_path: &Path) -> PathBuf {
    let mut name = key_path.file_name().unwrap_or_default().to_os_string();
    name.push(".history.json");
    key_path.with_file_name(name)
}

/// Where a rotation keeps the new secret until the history names it.
fn next_key_path(key_path: &Path) -> PathBuf {
    let mut name = key_path.file_name().unwrap_or_default().to_os_string();
    name.push(".next");
    key_path.with_file_name(name)
}

/// The history of the signing key at `key_path`, whose current public key is `current`: the
/// history file, or just `current` (trusted from 0) when the key never rotated. Finishes a
/// rotation a crash interrupted (history written, key file not yet replaced).
pub fn load_history(key_path: &Path, role: &str, current: Key32) -> Result<KeysFile, BusError> {
    let path = history_path(key_path);
    if !path.exists() {
        return Ok(KeysFile::single(role, current));
    }
    let text = std::fs::read_to_string(&path).map_err(|e| key_error(&path, e))?;
    let history: KeysFile = serde_json::from_str(&text).map_err(|e| key_error(&path, e))?;
    history
        .decoded_rotations()
        .map_err(|e| key_error(&path, e))?;
    let last = history.keys.last().map(|k| k.key);
    if last == Some(current) {
        return Ok(history);
    }
    let next = next_key_path(key_path);
    if next.exists() && Some(load_signing_key(&next)?.public()) == last {
        std::fs::rename(&next, key_path).map_err(|e| key_error(key_path, e))?;
        tracing::warn!(key = %key_path.display(), "finished a key rotation that was interrupted");
        return Ok(history);
    }
    Err(key_error(
        &path,
        format!(
            "the history ends in key {}, but {} holds {}: restore the key file that belongs to \
             this history, or move the history aside",
            last.map_or("none".into(), |k| hex(&k)),
            key_path.display(),
            hex(&current)
        ),
    ))
}

/// Retires the signing key at `key_path` for a fresh one: the old key signs the hand-over
/// ([`KeyRotation`]), the history gets the new key (the old one's window ends now), and the key
/// file then holds the new secret. The old secret is gone. Returns the new history and the
/// rotation.
pub fn rotate_signing_key(
    key_path: &Path,
    role: &str,
) -> Result<(KeysFile, Signed<KeyRotation>), BusError> {
    let old = load_signing_key(key_path)?;
    let mut history = load_history(key_path, role, old.public())?;
    let new = SigningKey::generate().map_err(|e| key_error(key_path, e))?;
    let at_ns = corral_wire::unix_now_ns();
    let rotation = old
        .sign_statement(KeyRotation {
            old: old.public(),
            new: new.public(),
            at_ns,
        })
        .map_err(|e| key_error(key_path, e))?;
    if let Some(last) = history.keys.last_mut() {
        last.valid_until_ns = Some(at_ns);
    }
    history.keys.push(TrustedKey {
        key: new.public(),
        valid_from_ns: at_ns,
        valid_until_ns: None,
    });
    let encoded = corral_wire::encode_value(&rotation).map_err(|e| key_error(key_path, e))?;
    history.rotations.push(hex(&encoded));
    // The new secret first, then the history that names it, then the key file: a crash at any
    // point leaves either the old state or one `load_history` completes.
    let next = next_key_path(key_path);
    write_atomically(&next, &format!("{}\n", hex(&new.seed())), true)?;
    let json = serde_json::to_string_pretty(&history).map_err(|e| key_error(key_path, e))?;
    write_atomically(&history_path(key_path), &format!("{json}\n"), false)?;
    std::fs::rename(&next, key_path).map_err(|e| key_error(key_path, e))?;
    sync_parent(key_path);
    Ok((history, rotation))
}

/// The latest rotation in `history` that hands over to `current`, if any.
pub fn rotation_to(history: &KeysFile, current: &Key32) -> Option<Signed<KeyRotation>> {
    let rotations = history.decoded_rotations().ok()?;
    rotations
        .into_iter()
        .rev()
        .find(|r| &r.value.new == current)
}

fn sync_parent(path: &Path) {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = std::fs::File::open(dir)
    {
        let _ = d.sync_all();
    }
}

/// Writes a file that holds nothing secret (public keys, key lists) atomically: a temporary
/// file, fsynced, renamed over `path`, and the directory fsynced.
pub fn write_public_file(path: &Path, text: &str) -> Result<(), BusError> {
    write_atomically(path, text, false)
}

fn write_atomically(path: &Path, text: &str, secret: bool) -> Result<(), BusError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| key_error(path, e))?;
    }
    let tmp = path.with_extension("tmp");
    // A leftover from a crash would keep its old permissions: start from nothing.
    let _ = std::fs::remove_file(&tmp);
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(if secret { 0o600 } else { 0o644 });
    }
    let mut file = options.open(&tmp).map_err(|e| key_error(path, e))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .map_err(|e| key_error(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| key_error(path, e))?;
    // The rename is durable only once the directory is.
    sync_parent(path);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signing_key_is_made_once_private_and_reloaded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/coordinator.key");
        let (a, created) = load_or_create_signing_key(&path).unwrap();
        assert!(created);
        let (b, created) = load_or_create_signing_key(&path).unwrap();
        assert!(!created);
        assert_eq!(a.public(), b.public());
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
            let err = load_signing_key(&path).unwrap_err().to_string();
            assert!(err.contains("chmod 600"), "{err}");
        }
    }

    #[test]
    fn a_rotation_retires_the_old_key_and_records_the_hand_over() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("coordinator.key");
        let (first, _) = load_or_create_signing_key(&path).unwrap();
        assert_eq!(
            load_history(&path, "coordinator", first.public()).unwrap(),
            KeysFile::single("coordinator", first.public())
        );
        let (history, rotation) = rotate_signing_key(&path, "coordinator").unwrap();
        let second = load_signing_key(&path).unwrap();
        assert_ne!(first.public(), second.public());
        assert!(rotation.verify_by(&first.public()).is_ok());
        assert_eq!(rotation.value.new, second.public());
        assert_eq!(history.keys.len(), 2);
        assert_eq!(history.keys[0].valid_until_ns, Some(rotation.value.at_ns));
        assert_eq!(history.keys[1].valid_from_ns, rotation.value.at_ns);
        assert_eq!(history.keys[1].valid_until_ns, None);
        assert_eq!(
            load_history(&path, "coordinator", second.public()).unwrap(),
            history
        );
        assert_eq!(rotation_to(&history, &second.public()), Some(rotation));
        // A key file that does not belong to the history is an error, not a silent reset.
        let (_, _) = rotate_signing_key(&path, "coordinator").unwrap();
        let err = load_history(&path, "coordinator", first.public())
            .unwrap_err()
            .to_string();
        assert!(err.contains("restore the key file"), "{err}");
    }

    #[test]
    fn an_interrupted_rotation_is_finished_on_load() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("worker.key");
        let (old, _) = load_or_create_signing_key(&path).unwrap();
        let (history, _) = rotate_signing_key(&path, "worker").unwrap();
        let new = load_signing_key(&path).unwrap();
        // Put the old key back and the new one aside, as a crash before the final rename would.
        std::fs::rename(&path, next_key_path(&path)).unwrap();
        write_atomically(&path, &format!("{}\n", hex(&old.seed())), true).unwrap();
        assert_eq!(
            load_history(&path, "worker", old.public()).unwrap(),
            history
        );
        assert_eq!(load_signing_key(&path).unwrap().public(), new.public());
    }

    #[test]
    fn public_keys_pin_and_parse() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("coordinator.pub");
        assert_eq!(load_pinned(&path).unwrap(), None);
        let key = SigningKey::from_seed([3; 32]).public();
        store_public_key(&path, &key).unwrap();
        assert_eq!(load_pinned(&path).unwrap(), Some(key));
        assert_eq!(parse_key_or_file(&hex(&key)).unwrap(), key);
        assert_eq!(parse_key_or_file(path.to_str().unwrap()).unwrap(), key);
        assert!(parse_key_or_file("nope").is_err());
        std::fs::write(&path, "short").unwrap();
        assert!(load_pinned(&path).is_err());
    }
}
