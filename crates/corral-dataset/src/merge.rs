//! `corral dataset merge`: several datasets (other sites, other archivers, other robots) into
//! one, with unique episode ids.
//!
//! Rules, applied to the inputs in the order given and to each input's episodes in commit
//! order:
//!
//! * an episode whose id and content hash were already seen is a **duplicate** and dropped;
//! * an episode whose content fingerprint ([`crate::content_fingerprint`], from its
//!   `fingerprint` tag, or computed from its steps where the tag is missing) was already seen
//!   under another id is a **content duplicate**, dropped and listed;
//! * an episode whose id was seen with other content is **renamed** deterministically to
//!   `<id>-m<first 8 hex digits of its content hash>` (more digits if that is taken too), and
//!   gets a `source` tag `{"dataset": <input path>, "episode_id": <old id>, "content_hash":
//!   <old hash>}`;
//! * every other episode keeps its id.
//!
//! Validation verdicts and statistics are carried over unchanged (the `stats` tag is copied, not
//! recomputed). A finished shard whose episodes are all kept under their own ids is copied
//! **byte for byte** (`std::fs::copy`, which uses `copy_file_range` on Linux), so merging runs
//! at file-copy speed; other shards' episodes are decoded and written again. In the output,
//! copied shards come first, then the rewritten episodes.

use std::collections::HashMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::hash::content_fingerprint;
use crate::manifest::{Manifest, shard_file_name, sync_dir};
use crate::provenance::{DERIVATION_TAG, PROVENANCE_TAG};
use crate::reader::DatasetReader;
use crate::stats::EpisodeStats;
use crate::verdicts::GATE_VERSION_TAG;
use crate::writer::{CommitOutcome, CommitTags, DatasetWriter, FINGERPRINT_TAG, WriterOptions};
use crate::{DatasetError, DatasetSummary};

/// Where a long operation stands, in bytes of input processed, for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Bytes done.
    pub done: u64,
    /// Bytes in all.
    pub total: u64,
}

/// One renamed episode.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Renamed {
    /// Input dataset it came from.
    pub dataset: PathBuf,
    /// Its id there.
    pub from: String,
    /// Its id in the output.
    pub to: String,
}

/// One episode dropped because an earlier one had its content fingerprint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ContentDuplicate {
    /// Input dataset it came from.
    pub dataset: PathBuf,
    /// Its id there.
    pub episode_id: String,
    /// The id, in the output, of the copy that was kept.
    pub same_as: String,
}

/// What a merge did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MergeSummary {
    /// Output dataset.
    pub output: PathBuf,
    /// Episodes in the output.
    pub episodes: u64,
    /// Episodes dropped as duplicates (same id, same content).
    pub duplicates: u64,
    /// Episodes dropped as content duplicates (the same demonstration under another id).
    pub content_duplicates: Vec<ContentDuplicate>,
    /// Episodes renamed because their id was taken by other content.
    pub renamed: Vec<Renamed>,
    /// Shards copied byte for byte.
    pub shards_copied: u64,
    /// Episodes in those shards.
    pub episodes_copied: u64,
    /// Episodes decoded and written again.
    pub episodes_rewritten: u64,
    /// Size of the output, bytes.
    pub bytes: u64,
}

/// An episode to decode and write again: input index, id, new id and source tag.
struct Rewrite {
    input: usize,
    id: String,
    rename: Option<(String, String)>,
}

/// What happens to one input episode.
enum Plan {
    Keep,
    Rename { to: String, source: String },
    Drop,
}

/// Fails unless `output` does not exist or is an empty directory; creates it.
pub(crate) fn prepare_output(output: &Path) -> Result<(), DatasetError> {
    match fs::read_dir(output) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(DatasetError::OutputNotEmpty {
                    path: output.to_owned(),
                });
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            fs::create_dir_all(output).map_err(|e| DatasetError::io(output, e))
        }
        Err(e) => Err(DatasetError::io(output, e)),
    }
}

/// Copies episode `episode_id` of `reader` into `writer` (decoded and re-encoded), keeping its
/// validation verdict, statistics and source tags; under `rename.0` with source tag `rename.1`
/// when given.
pub(crate) fn copy_episode(
    reader: &DatasetReader,
    episode_id: &str,
    writer: &mut DatasetWriter,
    rename: Option<(&str, &str)>,
) -> Result<CommitOutcome, DatasetError> {
    let mut record = reader.read_episode(episode_id)?;
    let raw = reader.raw_tags(episode_id);
    let stats = raw
        .and_then(|t| t.get("stats"))
        .and_then(|s| EpisodeStats::from_tag(s).ok());
    let mut tags = CommitTags {
        validation: reader
            .entry(episode_id)
            .map(|e| e.validation)
            .unwrap_or_default(),
        source: raw.and_then(|t| t.get("source")).cloned(),
        stats,
        // Kept byte for byte: they are signed statements about the episode as recorded.
        provenance: raw.and_then(|t| t.get(PROVENANCE_TAG)).cloned(),
        derivation: raw.and_then(|t| t.get(DERIVATION_TAG)).cloned(),
        gate_version: raw
            .and_then(|t| t.get(GATE_VERSION_TAG))
            .and_then(|v| v.parse().ok()),
        // Ids are not part of it: a renamed copy keeps it.
        fingerprint: raw.and_then(|t| t.get(FINGERPRINT_TAG)).cloned(),
    };
    if let Some((to, source)) = rename {
        record.meta.episode_id = to.to_owned();
        for step in &mut record.steps {
            step.episode_id = to.to_owned();
        }
        tags.source = Some(source.to_owned());
    }
    writer.commit_with(&record, &tags)
}

/// The `source` tag of a renamed episode.
fn source_tag(dataset: &Path, episode_id: &str, hash: &str) -> String {
    serde_json::json!({
        "dataset": dataset.display().to_string(),
        "episode_id": episode_id,
        "content_hash": hash,
    })
    .to_string()
}

/// Merges `inputs` into the new dataset `output` (which must not exist or be empty).
/// `progress` is called as work is done.
pub fn merge(
    inputs: &[PathBuf],
    output: &Path,
    options: WriterOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<MergeSummary, DatasetError> {
    let readers = inputs
        .iter()
        .map(|p| DatasetReader::open(p))
        .collect::<Result<Vec<_>, _>>()?;
    prepare_output(output)?;

    // Decide every episode's fate, in input order.
    let mut seen: HashMap<String, String> = HashMap::new();
    // Fingerprint → output id of the episode kept with it.
    let mut fingerprints: HashMap<String, String> = HashMap::new();
    let mut plans: Vec<Vec<Plan>> = Vec::new();
    let mut summary = MergeSummary {
        output: output.to_owned(),
        episodes: 0,
        duplicates: 0,
        content_duplicates: Vec::new(),
        renamed: Vec::new(),
        shards_copied: 0,
        episodes_copied: 0,
        episodes_rewritten: 0,
        bytes: 0,
    };
    for (input, reader) in inputs.iter().zip(&readers) {
        let mut plan = Vec::new();
        for entry in reader.entries() {
            let id = &entry.meta.episode_id;
            let hash = entry.content_hash;
            if seen.get(id).is_some_and(|h| h == hash) {
                summary.duplicates += 1;
                plan.push(Plan::Drop);
                continue;
            }
            let fingerprint = match reader.raw_tags(id).and_then(|t| t.get(FINGERPRINT_TAG)) {
                Some(f) => f.clone(),
                None => content_fingerprint(&reader.read_episode(id)?),
            };
            if let Some(kept) = fingerprints.get(&fingerprint) {
                summary.content_duplicates.push(ContentDuplicate {
                    dataset: input.clone(),
                    episode_id: id.clone(),
                    same_as: kept.clone(),
                });
                plan.push(Plan::Drop);
                continue;
            }
            let fate = match seen.get(id) {
                Some(_) => {
                    // The hash comes from a file: take characters, never slice bytes.
                    let hash_len = hash.chars().count();
                    let mut digits = 8;
                    let to = loop {
                        let prefix: String = hash.chars().take(digits).collect();
                        let candidate = format!("{id}-m{prefix}");
                        match seen.get(&candidate) {
                            Some(h) if h != hash && digits < hash_len => digits += 8,
                            _ => break candidate,
                        }
                    };
                    if seen.get(&to).is_some_and(|h| h == hash) {
                        summary.duplicates += 1;
                        Plan::Drop
                    } else {
                        seen.insert(to.clone(), hash.to_owned());
                        summary.renamed.push(Renamed {
                            dataset: input.clone(),
                            from: id.clone(),
                            to: to.clone(),
                        });
                        Plan::Rename {
                            to,
                            source: source_tag(input, id, hash),
                        }
                    }
                }
                None => {
                    seen.insert(id.clone(), hash.to_owned());
                    Plan::Keep
                }
            };
            match &fate {
                Plan::Keep => {
                    fingerprints.insert(fingerprint, id.clone());
                }
                Plan::Rename { to, .. } => {
                    fingerprints.insert(fingerprint, to.clone());
                }
                Plan::Drop => {}
            }
            plan.push(fate);
        }
        plans.push(plan);
    }

    // Work: byte-copy the shards that need no change, rewrite the rest.
    let total: u64 = readers
        .iter()
        .flat_map(|r| r.scanned_shards())
        .map(|s| s.bytes)
        .sum();
    let mut done = 0u64;
    progress(Progress { done, total });
    // An empty manifest first, so that the writer opened below adopts the copied shards.
    Manifest::new(corral_wire::unix_now_ns()).store(output)?;
    let mut next_index = 0u32;
    let mut rewrite: Vec<Rewrite> = Vec::new();
    for (r, reader) in readers.iter().enumerate() {
        let entries = reader.entries();
        let fate: HashMap<&str, &Plan> = entries
            .iter()
            .map(|e| e.meta.episode_id.as_str())
            .zip(plans[r].iter())
            .collect();
        for (s, shard) in reader.scanned_shards().iter().enumerate() {
            let all_kept = shard.episodes.iter().enumerate().all(|(e, ep)| {
                let id = ep.tags.meta.episode_id.as_str();
                reader.is_primary(id, s, e) && matches!(fate.get(id), Some(Plan::Keep))
            });
            if shard.finished && !shard.episodes.is_empty() && all_kept {
                let name = shard_file_name(next_index);
                next_index = next_index.saturating_add(1);
                copy_file(&shard.path, &output.join(&name), output)?;
                summary.shards_copied += 1;
                summary.episodes_copied += shard.episodes.len() as u64;
                done += shard.bytes;
                progress(Progress { done, total });
                continue;
            }
            for (e, ep) in shard.episodes.iter().enumerate() {
                let id = ep.tags.meta.episode_id.as_str();
                if !reader.is_primary(id, s, e) {
                    continue;
                }
                match fate.get(id) {
                    Some(Plan::Keep) => rewrite.push(Rewrite {
                        input: r,
                        id: id.to_owned(),
                        rename: None,
                    }),
                    Some(Plan::Rename { to, source }) => rewrite.push(Rewrite {
                        input: r,
                        id: id.to_owned(),
                        rename: Some((to.clone(), source.clone())),
                    }),
                    Some(Plan::Drop) | None => {}
                }
            }
            // Dropped episodes and torn tails are done once seen.
            done += shard.bytes
                - shard
                    .episodes
                    .iter()
                    .enumerate()
                    .filter(|(e, ep)| {
                        let id = ep.tags.meta.episode_id.as_str();
                        reader.is_primary(id, s, *e)
                            && matches!(fate.get(id), Some(Plan::Keep | Plan::Rename { .. }))
                    })
                    .map(|(_, ep)| ep.data_end.saturating_sub(ep.data_start))
                    .sum::<u64>()
                    .min(shard.bytes);
            progress(Progress { done, total });
        }
    }
    if next_index > 0 {
        sync_dir(output)?;
    }
    let mut writer = DatasetWriter::create_or_open(output, options)?;
    for Rewrite { input, id, rename } in &rewrite {
        let reader = &readers[*input];
        let bytes = reader.entry(id).map_or(0, |e| e.data_bytes);
        let rename = rename.as_ref().map(|(to, src)| (to.as_str(), src.as_str()));
        copy_episode(reader, id, &mut writer, rename)?;
        summary.episodes_rewritten += 1;
        done = (done + bytes).min(total);
        progress(Progress { done, total });
    }
    let DatasetSummary {
        episodes, bytes, ..
    } = writer.finish()?;
    summary.episodes = episodes;
    summary.bytes = bytes;
    progress(Progress { done: total, total });
    Ok(summary)
}

/// Copies a shard file under a temporary name, fsyncs it and renames it into place.
fn copy_file(from: &Path, to: &Path, dir: &Path) -> Result<(), DatasetError> {
    let tmp = dir.join(".copy.tmp");
    fs::copy(from, &tmp).map_err(|e| DatasetError::io(from, e))?;
    File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(|e| DatasetError::io(&tmp, e))?;
    fs::rename(&tmp, to).map_err(|e| DatasetError::io(to, e))
}
