//! `manifest.json`: the dataset's table of contents, replaced atomically after every commit.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::DatasetError;
use crate::layout::{FORMAT_NAME, FORMAT_VERSION, MANIFEST_FILE};

/// The manifest as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Manifest {
    /// Always [`FORMAT_NAME`].
    pub(crate) format: String,
    /// [`FORMAT_VERSION`].
    pub(crate) format_version: u32,
    /// When the dataset was created, ns since the Unix epoch.
    pub(crate) created_at_ns: u64,
    /// When the manifest was last written, ns since the Unix epoch.
    pub(crate) updated_at_ns: u64,
    /// Shards in the order they were written.
    pub(crate) shards: Vec<ShardEntry>,
}

/// One shard file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct ShardEntry {
    /// File name inside the dataset directory, e.g. `episodes-00000.mcap`.
    pub(crate) file: String,
    /// Whether the shard has its summary and footer. `false` for the shard being written and for
    /// a shard whose writer died; such a shard is read linearly.
    pub(crate) finished: bool,
    /// Size of the file when the manifest was written, bytes.
    pub(crate) bytes: u64,
    /// Number of episodes.
    pub(crate) episode_count: u64,
    /// Number of steps over all episodes.
    pub(crate) step_count: u64,
    /// The episodes, in file order.
    pub(crate) episodes: Vec<ManifestEpisode>,
}

/// One committed episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct ManifestEpisode {
    /// Episode id.
    pub(crate) episode_id: String,
    /// [`crate::content_hash`] of the episode.
    pub(crate) content_hash: String,
    /// Number of steps.
    pub(crate) length: u64,
    /// [`crate::content_fingerprint`] of the episode; absent for episodes written before it
    /// existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) fingerprint: Option<String>,
}

impl Manifest {
    pub(crate) fn new(now_ns: u64) -> Self {
        Manifest {
            format: FORMAT_NAME.to_owned(),
            format_version: FORMAT_VERSION,
            created_at_ns: now_ns,
            updated_at_ns: now_ns,
            shards: Vec::new(),
        }
    }

    /// Reads and checks the manifest of `dir`. `Ok(None)` if there is none.
    pub(crate) fn load(dir: &Path) -> Result<Option<Self>, DatasetError> {
        let path = dir.join(MANIFEST_FILE);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(DatasetError::io(&path, e)),
        };
        // Look at the format first, so that a newer manifest is reported as a version mismatch
        // rather than as a parse error.
        let value: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| DatasetError::corrupt(&path, format!("not valid JSON: {e}")))?;
        if value.get("format").and_then(|f| f.as_str()) != Some(FORMAT_NAME) {
            return Err(DatasetError::NotADataset {
                path,
                reason: format!("manifest has no \"format\": \"{FORMAT_NAME}\""),
            });
        }
        match value.get("format_version").and_then(|v| v.as_u64()) {
            Some(v) if v == u64::from(FORMAT_VERSION) => {}
            other => {
                return Err(DatasetError::UnsupportedVersion {
                    path,
                    found: other.map_or_else(|| "none".to_owned(), |v| v.to_string()),
                    supported: FORMAT_VERSION,
                });
            }
        }
        let manifest: Manifest = serde_json::from_value(value)
            .map_err(|e| DatasetError::corrupt(&path, format!("bad manifest: {e}")))?;
        for shard in &manifest.shards {
            if !is_plain_file_name(&shard.file) {
                return Err(DatasetError::corrupt(
                    &path,
                    format!("shard file name {:?} is not a plain file name", shard.file),
                ));
            }
        }
        Ok(Some(manifest))
    }

    /// Replaces `dir/manifest.json` atomically: write a temporary file, fsync it, rename it over
    /// the old one, fsync the directory.
    pub(crate) fn store(&self, dir: &Path) -> Result<(), DatasetError> {
        let path = dir.join(MANIFEST_FILE);
        let tmp = dir.join(format!("{MANIFEST_FILE}.tmp"));
        let mut bytes = serde_json::to_vec_pretty(self)
            .map_err(|e| DatasetError::corrupt(&path, format!("cannot encode manifest: {e}")))?;
        bytes.push(b'\n');
        let mut file = File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
        file.write_all(&bytes)
            .and_then(|()| file.sync_all())
            .map_err(|e| DatasetError::io(&tmp, e))?;
        drop(file);
        fs::rename(&tmp, &path).map_err(|e| DatasetError::io(&path, e))?;
        sync_dir(dir)
    }
}

/// fsyncs a directory, making renames and new files in it durable.
pub(crate) fn sync_dir(dir: &Path) -> Result<(), DatasetError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| DatasetError::io(dir, e))
}

/// Name of shard number `index`.
pub(crate) fn shard_file_name(index: u32) -> String {
    format!("episodes-{index:05}.mcap")
}

/// Index of a shard file name written by [`shard_file_name`].
pub(crate) fn shard_index(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("episodes-")?.strip_suffix(".mcap")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// Shard files in `dir`, by index.
pub(crate) fn shard_files_in(dir: &Path) -> Result<Vec<(u32, PathBuf)>, DatasetError> {
    let mut found = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        if let Some(index) = entry.file_name().to_str().and_then(shard_index) {
            found.push((index, entry.path()));
        }
    }
    found.sort();
    Ok(found)
}

fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && !name.contains(['/', '\\'])
        && Path::new(name).file_name().is_some_and(|f| f == name)
}
