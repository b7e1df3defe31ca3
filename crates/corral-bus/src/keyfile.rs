//! Key files: the coordinator's and the archiver's Ed25519 signing keys, and the public keys a
//! role pins on first use.
//!
//! A signing key file holds the 32-byte secret seed as 64 hex digits and a newline; it is
//! created with permissions 0600 (owner only) and refused if anyone else may read it. A public
//! key file holds 64 hex digits. Both are written to a temporary file, fsynced and renamed, so a
//! crash never leaves half a key.

use std::io::Write;
use std::path::Path;

use corral_wire::auth::{Key32, SigningKey, hex, parse_key};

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
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = std::fs::File::open(dir)
    {
        let _ = d.sync_all();
    }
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
