//! `corral dataset recover`: keep every whole episode of damaged shards (a torn tail, garbage
//! at the end, a corrupted chunk in the middle) and say exactly what was lost.
//!
//! Each shard is read record by record ([`crate::shard`]'s salvage scan, the linear reader of
//! unfinished shards that steps over damaged chunks instead of stopping); an episode is kept
//! when its metadata record and every chunk before it are intact *and* it rebuilds to its
//! content hash. What is lost is reported with the episode id (from the metadata record, from a
//! surviving step record, or from the manifest, which names episodes whose records are gone),
//! the byte range and the reason. The input is never modified; with an output directory the
//! kept episodes are written there as a new dataset, tags included.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::DatasetError;
use crate::manifest::{Manifest, shard_files_in};
use crate::merge::prepare_output;
use crate::reader::rebuild;
use crate::shard::{self, LostRange};
use crate::stats::EpisodeStats;
use crate::writer::{CommitTags, DatasetWriter, Validation, WriterOptions};

/// Something recovery could not keep.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Lost {
    /// Shard file.
    pub shard: PathBuf,
    /// The episode, if its id survived anywhere.
    pub episode_id: Option<String>,
    /// First byte of the lost range in the shard (`None` when only the manifest knew of it).
    pub offset: Option<u64>,
    /// Bytes lost.
    pub bytes: u64,
    /// Why.
    pub reason: String,
}

/// One shard's outcome.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ShardRecovery {
    /// Shard file.
    pub path: PathBuf,
    /// File size, bytes.
    pub bytes: u64,
    /// Had a readable footer.
    pub finished: bool,
    /// Episodes kept, in file order.
    pub kept: Vec<String>,
    /// Bytes after the last kept or lost episode record that belong to no episode.
    pub tail_bytes: u64,
}

/// What [`recover`] found and did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RecoverReport {
    /// Input file or directory.
    pub input: PathBuf,
    /// Output dataset, if one was written.
    pub output: Option<PathBuf>,
    /// Per shard.
    pub shards: Vec<ShardRecovery>,
    /// Every lost piece, in file order.
    pub lost: Vec<Lost>,
}

impl RecoverReport {
    /// Ids of every kept episode.
    pub fn kept(&self) -> Vec<&str> {
        self.shards
            .iter()
            .flat_map(|s| s.kept.iter().map(String::as_str))
            .collect()
    }

    /// Ids of every lost episode whose id is known.
    pub fn lost_ids(&self) -> Vec<&str> {
        self.lost
            .iter()
            .filter_map(|l| l.episode_id.as_deref())
            .collect()
    }
}

/// Recovers a shard file, or every shard of a dataset directory (manifest or not), into
/// `output` (a new dataset; `None` only reports).
pub fn recover(
    input: &Path,
    output: Option<&Path>,
    options: WriterOptions,
) -> Result<RecoverReport, DatasetError> {
    let meta = std::fs::metadata(input).map_err(|e| DatasetError::io(input, e))?;
    let (files, manifest) = if meta.is_dir() {
        let files: Vec<PathBuf> = shard_files_in(input)?.into_iter().map(|(_, p)| p).collect();
        // A damaged manifest must not stop recovery; it only helps name lost episodes.
        let manifest = Manifest::load(input).ok().flatten();
        if files.is_empty() && manifest.is_none() {
            return Err(DatasetError::NotADataset {
                path: input.to_owned(),
                reason: "no manifest.json and no episodes-NNNNN.mcap shard files".into(),
            });
        }
        (files, manifest)
    } else {
        (vec![input.to_owned()], None)
    };
    let mut writer = match output {
        Some(out) => {
            prepare_output(out)?;
            Some(DatasetWriter::create_or_open(out, options)?)
        }
        None => None,
    };
    let mut report = RecoverReport {
        input: input.to_owned(),
        output: output.map(Path::to_owned),
        shards: Vec::new(),
        lost: Vec::new(),
    };
    let mut kept_ids: HashSet<String> = HashSet::new();
    for file in &files {
        let salvaged = shard::salvage(file)?;
        let mut shard_report = ShardRecovery {
            path: file.clone(),
            bytes: salvaged.shard.bytes,
            finished: salvaged.shard.finished,
            kept: Vec::new(),
            tail_bytes: salvaged.shard.torn_tail_bytes,
        };
        let mut lost: Vec<Lost> = salvaged
            .lost
            .iter()
            .map(|l: &LostRange| Lost {
                shard: file.clone(),
                episode_id: l.episode_id.clone(),
                offset: Some(l.offset),
                bytes: l.bytes,
                reason: l.reason.clone(),
            })
            .collect();
        for ep in &salvaged.shard.episodes {
            let id = ep.tags.meta.episode_id.clone();
            if kept_ids.contains(&id) {
                continue;
            }
            match rebuild(&salvaged.shard, ep) {
                Ok(record) => {
                    if let Some(w) = writer.as_mut() {
                        let tags = CommitTags {
                            validation: Validation::from_tags(&ep.raw_tags),
                            source: ep.raw_tags.get("source").cloned(),
                            stats: ep
                                .raw_tags
                                .get("stats")
                                .and_then(|s| EpisodeStats::from_tag(s).ok()),
                            provenance: ep.raw_tags.get(crate::provenance::PROVENANCE_TAG).cloned(),
                            derivation: ep.raw_tags.get(crate::provenance::DERIVATION_TAG).cloned(),
                            gate_version: ep
                                .raw_tags
                                .get(crate::verdicts::GATE_VERSION_TAG)
                                .and_then(|v| v.parse().ok()),
                            // Recomputed: the salvaged tag is not trusted.
                            fingerprint: None,
                        };
                        w.commit_with(&record, &tags)?;
                    }
                    kept_ids.insert(id.clone());
                    shard_report.kept.push(id);
                }
                Err(e) => lost.push(Lost {
                    shard: file.clone(),
                    episode_id: Some(id),
                    offset: Some(ep.data_start),
                    bytes: ep.data_end.saturating_sub(ep.data_start),
                    reason: e.to_string(),
                }),
            }
        }
        lost.sort_by_key(|l| l.offset);
        report.lost.extend(lost);
        report.shards.push(shard_report);
    }
    // Episodes the manifest lists that no shard gave back and no lost range names.
    if let Some(manifest) = manifest {
        let named: HashSet<String> = report
            .lost
            .iter()
            .filter_map(|l| l.episode_id.clone())
            .collect();
        for entry in &manifest.shards {
            for e in &entry.episodes {
                if kept_ids.contains(&e.episode_id) || named.contains(&e.episode_id) {
                    continue;
                }
                let shard = input.join(&entry.file);
                // Attribute it to an unnamed lost range of its shard if there is one.
                if let Some(l) = report
                    .lost
                    .iter_mut()
                    .find(|l| l.shard == shard && l.episode_id.is_none())
                {
                    l.episode_id = Some(e.episode_id.clone());
                    continue;
                }
                report.lost.push(Lost {
                    shard,
                    episode_id: Some(e.episode_id.clone()),
                    offset: None,
                    bytes: 0,
                    reason: "listed in the manifest but not found in its shard".into(),
                });
            }
        }
    }
    if let Some(w) = writer {
        w.finish()?;
    }
    Ok(report)
}
