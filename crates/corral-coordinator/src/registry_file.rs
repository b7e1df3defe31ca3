//! The registry file: operators managed with `corral operators add|list|revoke|rotate` instead
//! of by hand in the config file (`[coordinator] registry = "operators.toml"`).
//!
//! ```toml
//! [[operator]]
//! id = "alice"
//! token_hash = "blake3$<salt-hex>$<hash-hex>"   # see crate::hash_token
//! proficiency = "better"
//!
//! [[operator]]
//! id = "bob"
//! token_hash = "blake3$…$…"
//! proficiency = "okay"
//! revoked = true      # kept, so that `bob` is never silently reused and `list` shows it
//! ```
//!
//! The file holds only salted hashes, never tokens; it is still written with permissions 0600,
//! atomically (a temporary file beside it, fsynced, renamed over it, the directory fsynced), so
//! a crash or a coordinator reading it mid-write sees the old file or the new one, never half.
//! Two `corral operators` commands run at the same moment on one file may lose one's change
//! (last rename wins); the file is meant to be edited by one administrator at a time.
//!
//! ```
//! use corral_coordinator::RegistryFile;
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("operators.toml");
//! let mut file = RegistryFile::load_or_empty(&path).unwrap();
//! let token = file.add("alice", "better").unwrap();
//! file.save().unwrap();
//! let again = RegistryFile::load(&path).unwrap();
//! assert!(again.get("alice").unwrap().verify(&token));
//! ```

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::CoordinatorError;
use crate::registry::{OperatorEntry, Registry, TokenHash, hash_token_random};

/// Random bytes in a generated token (256 bits; printed as 64 hex digits).
pub const TOKEN_BYTES: usize = 32;

/// One operator of the registry file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileOperator {
    /// Operator id (letters, digits, `-`, `_`, `.`).
    pub id: String,
    /// The token, hashed: `blake3$<salt-hex>$<hash-hex>` (see [`crate::hash_token`]).
    pub token_hash: String,
    /// Proficiency label copied into every episode, e.g. `worse`, `okay`, `better`.
    #[serde(default)]
    pub proficiency: String,
    /// A revoked operator may not join; its entry stays so that its id is never reused.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub revoked: bool,
}

impl FileOperator {
    /// Whether `token` is this operator's (false if the stored hash is unusable).
    pub fn verify(&self, token: &str) -> bool {
        TokenHash::parse(&self.token_hash).is_ok_and(|h| h.verify(token))
    }
}

/// The file as written: a list of `[[operator]]` tables, each with its position for errors.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    operator: Vec<toml::Spanned<FileOperator>>,
}

#[derive(Debug, Serialize)]
struct OutFile<'a> {
    operator: &'a [FileOperator],
}

/// A registry file, loaded and checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RegistryFile {
    path: PathBuf,
    operators: Vec<FileOperator>,
}

impl RegistryFile {
    /// Loads and checks the file: TOML syntax, unknown keys, ids, duplicate ids, token hashes.
    /// Errors name the file and the line of the offending entry.
    pub fn load(path: &Path) -> Result<RegistryFile, CoordinatorError> {
        let text = std::fs::read_to_string(path).map_err(|e| error(path, e.to_string()))?;
        RegistryFile::parse(path, &text)
    }

    /// Loads the file, or an empty registry if there is none yet (the first `operators add`).
    pub fn load_or_empty(path: &Path) -> Result<RegistryFile, CoordinatorError> {
        match std::fs::metadata(path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(RegistryFile {
                path: path.to_path_buf(),
                operators: Vec::new(),
            }),
            _ => RegistryFile::load(path),
        }
    }

    /// Parses `text` as the content of `path` (which only names the file in errors and saves).
    pub fn parse(path: &Path, text: &str) -> Result<RegistryFile, CoordinatorError> {
        // toml's message names the line and column.
        let raw: RawFile = toml::from_str(text).map_err(|e| error(path, e.to_string()))?;
        let mut seen: HashMap<String, usize> = HashMap::new();
        let mut operators = Vec::with_capacity(raw.operator.len());
        for spanned in raw.operator {
            let line = line_of(text, spanned.span().start);
            let op = spanned.into_inner();
            let at = |m: String| error(path, format!("line {line}: operator `{}`: {m}", op.id));
            if !corral_bus::keys::is_valid_id(&op.id) {
                return Err(at(
                    "the id must be 1-128 letters, digits, `-`, `_` or `.`".into()
                ));
            }
            if let Some(first) = seen.insert(op.id.clone(), line) {
                return Err(at(format!("listed twice (first on line {first})")));
            }
            TokenHash::parse(&op.token_hash).map_err(|m| at(format!("token_hash: {m}")))?;
            operators.push(op);
        }
        Ok(RegistryFile {
            path: path.to_path_buf(),
            operators,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every entry, revoked ones included, in file order.
    pub fn operators(&self) -> &[FileOperator] {
        &self.operators
    }

    /// The entry of `id`, revoked or not.
    pub fn get(&self, id: &str) -> Option<&FileOperator> {
        self.operators.iter().find(|o| o.id == id)
    }

    /// Adds `id` with a fresh token, returned (the file keeps only its salted hash). Refuses an
    /// id already in the file, revoked or not.
    pub fn add(&mut self, id: &str, proficiency: &str) -> Result<String, CoordinatorError> {
        if !corral_bus::keys::is_valid_id(id) {
            return Err(self.error(format!(
                "operator id `{id}` must be 1-128 letters, digits, `-`, `_` or `.`"
            )));
        }
        if let Some(old) = self.get(id) {
            return Err(self.error(if old.revoked {
                format!("operator `{id}` was revoked; ids are never reused: choose another")
            } else {
                format!("operator `{id}` exists already (rotate its token with `rotate {id}`)")
            }));
        }
        let token = generate_token()?;
        self.operators.push(FileOperator {
            id: id.to_string(),
            token_hash: hash_token_random(&token)?,
            proficiency: proficiency.to_string(),
            revoked: false,
        });
        Ok(token)
    }

    /// Revokes `id`: it may no longer join. Returns `false` if it was revoked already.
    pub fn revoke(&mut self, id: &str) -> Result<bool, CoordinatorError> {
        let op = self.entry_mut(id)?;
        let newly = !op.revoked;
        op.revoked = true;
        Ok(newly)
    }

    /// Gives `id` a fresh token, returned; the old one stops working when the coordinator
    /// reloads the file. Refuses a revoked operator.
    pub fn rotate(&mut self, id: &str) -> Result<String, CoordinatorError> {
        let token = generate_token()?;
        let hash = hash_token_random(&token)?;
        let op = self.entry_mut(id)?;
        if op.revoked {
            let message = format!("operator `{id}` is revoked; add a new operator instead");
            return Err(self.error(message));
        }
        op.token_hash = hash;
        Ok(token)
    }

    fn entry_mut(&mut self, id: &str) -> Result<&mut FileOperator, CoordinatorError> {
        match self.operators.iter().position(|o| o.id == id) {
            Some(i) => Ok(&mut self.operators[i]),
            None => Err(self.error(format!("no operator `{id}`"))),
        }
    }

    fn error(&self, message: String) -> CoordinatorError {
        error(&self.path, message)
    }

    /// The file's text, as [`RegistryFile::save`] writes it.
    pub fn to_toml(&self) -> Result<String, CoordinatorError> {
        let body = toml::to_string(&OutFile {
            operator: &self.operators,
        })
        .map_err(|e| self.error(format!("cannot encode: {e}")))?;
        Ok(format!(
            "# corral operator registry: managed by `corral operators add|list|revoke|rotate`.\n\
             # Only salted token hashes are stored here; revoked entries are kept so their ids\n\
             # are never reused. The coordinator reloads this file when it changes (or on SIGHUP).\n\n\
             {body}"
        ))
    }

    /// Writes the file atomically with permissions 0600: a temporary file in the same
    /// directory, fsynced, renamed over the file, then the directory fsynced.
    pub fn save(&self) -> Result<(), CoordinatorError> {
        let text = self.to_toml()?;
        write_atomically(&self.path, text.as_bytes()).map_err(|e| self.error(e.to_string()))
    }

    /// Operators who may join (revoked ones left out), as the coordinator builds its registry.
    pub(crate) fn active_entries(&self) -> Vec<OperatorEntry> {
        self.operators
            .iter()
            .filter(|o| !o.revoked)
            .map(|o| OperatorEntry {
                id: o.id.clone(),
                token_hash: Some(o.token_hash.clone()),
                token: None,
                proficiency: o.proficiency.clone(),
            })
            .collect()
    }
}

/// A fresh operator token: [`TOKEN_BYTES`] bytes from the OS as lowercase hex.
pub fn generate_token() -> Result<String, CoordinatorError> {
    let mut bytes = [0u8; TOKEN_BYTES];
    getrandom::fill(&mut bytes).map_err(|e| CoordinatorError::Random(e.to_string()))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// The coordinator's registry: the config file's inline operators and the registry file's
/// active ones. An id in both (revoked in the file or not) is a configuration error.
pub(crate) fn combined(
    inline: &[OperatorEntry],
    file: Option<&RegistryFile>,
) -> Result<Registry, CoordinatorError> {
    let Some(file) = file else {
        return Registry::new(inline);
    };
    if let Some(dup) = inline.iter().find(|e| file.get(&e.id).is_some()) {
        return Err(CoordinatorError::Config(format!(
            "operator `{}` is both in [[coordinator.operators]] and in the registry file {}: keep one",
            dup.id,
            file.path.display()
        )));
    }
    let mut entries = inline.to_vec();
    entries.extend(file.active_entries());
    let mut registry = Registry::new(&entries)?;
    registry.set_revoked(
        file.operators
            .iter()
            .filter(|o| o.revoked)
            .map(|o| o.id.clone()),
    );
    Ok(registry)
}

fn error(path: &Path, message: String) -> CoordinatorError {
    CoordinatorError::RegistryFile {
        path: path.to_path_buf(),
        message,
    }
}

/// 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text.get(..offset)
        .map_or(0, |before| before.bytes().filter(|&b| b == b'\n').count())
        + 1
}

fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "registry".into());
    // A name of our own, created new: never someone else's half-written file, and the mode
    // below applies (it would not to a file that exists already).
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let written = options.open(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    if let Err(e) = written.and_then(|()| std::fs::rename(&tmp, path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    // The rename itself is durable only once the directory is synced.
    #[cfg(unix)]
    std::fs::File::open(&dir)?.sync_all()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("operators.toml");
        (dir, path)
    }

    #[test]
    fn add_save_load_round_trips_and_tokens_verify() {
        let (_dir, path) = temp();
        let mut f = RegistryFile::load_or_empty(&path).unwrap();
        assert!(f.operators().is_empty());
        let a = f.add("alice", "better").unwrap();
        let b = f.add("bob", "").unwrap();
        assert_eq!(a.len(), 2 * TOKEN_BYTES);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
        f.save().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            !text.contains(&a) && !text.contains(&b),
            "no token is stored"
        );
        let g = RegistryFile::load(&path).unwrap();
        assert_eq!(g, f);
        assert!(g.get("alice").unwrap().verify(&a));
        assert!(!g.get("alice").unwrap().verify(&b));
        assert_eq!(g.get("alice").unwrap().proficiency, "better");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("operators.toml")]);
    }

    #[test]
    fn revoked_entries_stay_block_their_id_and_leave_the_registry() {
        let (_dir, path) = temp();
        let mut f = RegistryFile::load_or_empty(&path).unwrap();
        let a = f.add("alice", "better").unwrap();
        let b = f.add("bob", "okay").unwrap();
        assert!(f.revoke("bob").unwrap());
        assert!(!f.revoke("bob").unwrap(), "revoking twice changes nothing");
        assert!(
            f.revoke("mallory")
                .unwrap_err()
                .to_string()
                .contains("no operator `mallory`")
        );
        let e = f.add("bob", "okay").unwrap_err().to_string();
        assert!(e.contains("revoked") && e.contains("never reused"), "{e}");
        let e = f.add("alice", "okay").unwrap_err().to_string();
        assert!(e.contains("exists already"), "{e}");
        assert!(f.rotate("bob").unwrap_err().to_string().contains("revoked"));
        f.save().unwrap();
        let g = RegistryFile::load(&path).unwrap();
        assert!(g.get("bob").unwrap().revoked);
        assert!(
            std::fs::read_to_string(&path)
                .unwrap()
                .contains("revoked = true")
        );
        let reg = combined(&[], Some(&g)).unwrap();
        assert!(reg.authenticate("alice", &a).is_ok());
        let e = reg.authenticate("bob", &b).unwrap_err();
        assert!(e.contains("revoked"), "{e}");
        assert_eq!(reg.len(), 1);
    }

    #[test]
    fn rotation_replaces_the_token() {
        let (_dir, path) = temp();
        let mut f = RegistryFile::load_or_empty(&path).unwrap();
        let old = f.add("alice", "better").unwrap();
        let new = f.rotate("alice").unwrap();
        assert_ne!(old, new);
        let op = f.get("alice").unwrap();
        assert!(op.verify(&new) && !op.verify(&old));
        assert_eq!(op.proficiency, "better");
    }

    #[test]
    fn bad_files_are_refused_with_the_file_and_line_named() {
        let p = Path::new("/lab/operators.toml");
        let hash = crate::hash_token(&[1; 16], "t");
        let good = format!("[[operator]]\nid = \"alice\"\ntoken_hash = \"{hash}\"\n\n");
        let cases = [
            ("[[operator]\nid = 1", "line 1"),
            (
                "[[operator]]\nid = \"alice\"\ntoken_hash = \"x\"\n",
                "token_hash",
            ),
            (
                &format!("{good}[[operator]]\nid = \"a/b\"\ntoken_hash = \"{hash}\"\n"),
                "line 5",
            ),
            (
                &format!("{good}[[operator]]\nid = \"alice\"\ntoken_hash = \"{hash}\"\n"),
                "first on line 1",
            ),
            (
                &format!(
                    "{good}[[operator]]\nid = \"bob\"\ntoken_hash = \"{hash}\"\nrevokd = true\n"
                ),
                "revokd",
            ),
            ("[[operator]]\nid = \"alice\"\n", "token_hash"),
            ("[operators]\n", "operators"),
        ];
        for (text, want) in cases {
            let e = RegistryFile::parse(p, text).unwrap_err().to_string();
            assert!(e.contains("/lab/operators.toml"), "{e}");
            assert!(e.contains(want), "want {want:?} in: {e}");
        }
        assert_eq!(RegistryFile::parse(p, &good).unwrap().operators().len(), 1);
        assert!(RegistryFile::parse(p, "").unwrap().operators().is_empty());
        let missing = RegistryFile::load(Path::new("/nonexistent/operators.toml"));
        assert!(
            missing
                .unwrap_err()
                .to_string()
                .contains("/nonexistent/operators.toml")
        );
        let (_dir, path) = temp();
        let mut f = RegistryFile::load_or_empty(&path).unwrap();
        assert!(f.add("a b", "").is_err());
        assert!(f.add("", "").is_err());
    }

    #[test]
    fn an_id_both_inline_and_in_the_file_is_a_config_error() {
        let (_dir, path) = temp();
        let mut f = RegistryFile::load_or_empty(&path).unwrap();
        f.add("alice", "").unwrap();
        f.add("bob", "").unwrap();
        f.revoke("bob").unwrap();
        for id in ["alice", "bob"] {
            let inline = [OperatorEntry::with_token(id, "t", "").unwrap()];
            let e = combined(&inline, Some(&f)).unwrap_err().to_string();
            assert!(e.contains(id) && e.contains("both"), "{e}");
        }
        let inline = [OperatorEntry::with_token("carol", "t", "").unwrap()];
        let reg = combined(&inline, Some(&f)).unwrap();
        assert!(reg.authenticate("carol", "t").is_ok());
        assert_eq!(reg.len(), 2);
    }
}
