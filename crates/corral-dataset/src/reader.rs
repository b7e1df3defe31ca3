//! [`DatasetReader`]: lists and rebuilds the episodes of a dataset directory or a single shard.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use corral_wire::record::{CameraImage, EpisodeMeta, Step};
use corral_wire::worker_to_archiver::EpisodeRecord;
use foxglove::Decode;
use foxglove::messages::CompressedImage;

use crate::DatasetError;
use crate::hash::content_hash;
use crate::info::{DatasetInfo, ShardInfo};
use crate::layout::{
    CAMERA_TOPIC_PREFIX, EncodingJson, IMAGE_FORMAT, MANIFEST_FILE, STEP_TOPIC, StepMessage,
    camera_topic, png_to_raw_rgb8,
};
use crate::manifest::{Manifest, shard_files_in};
use crate::shard::{self, ScannedShard};
use crate::stats::EpisodeStats;
use crate::validate::JointLimits;
use crate::writer::Validation;

/// One committed episode as its metadata record describes it (nothing decoded but the tags).
#[derive(Debug, Clone)]
pub struct EpisodeEntry<'a> {
    /// Its tags.
    pub meta: &'a EpisodeMeta,
    /// Its [`crate::content_hash`].
    pub content_hash: &'a str,
    /// The validation gate's verdict stored with it.
    pub validation: Validation,
    /// The `source` tag (JSON) of an episode copied under a new id, if any.
    pub source: Option<&'a str>,
    /// Shard file holding it.
    pub shard: &'a Path,
    /// Size of its data in the shard (chunks and message indexes), bytes.
    pub data_bytes: u64,
}

/// Reads a dataset: a directory with `manifest.json`, or one `.mcap` shard on its own.
///
/// Finished shards are read through their summary; an unfinished shard (its writer is still
/// running, or died) is read linearly, and whatever follows its last complete episode record
/// is ignored as a torn tail.
#[derive(Debug)]
pub struct DatasetReader {
    path: PathBuf,
    /// Dataset directory, when opened as one.
    dir: Option<PathBuf>,
    shards: Vec<ScannedShard>,
    episodes: Vec<EpisodeMeta>,
    /// Episode id → (index into `shards`, index into that shard's episodes).
    index: HashMap<String, (usize, usize)>,
    /// Joint limits parsed from a shard's URDF, per (shard, embodiment, joint names).
    limits: Mutex<LimitsCache>,
}

type LimitsCache = HashMap<(usize, String, Vec<String>), Result<JointLimits, String>>;

impl DatasetReader {
    /// Opens a dataset directory or a single shard file.
    ///
    /// A directory must hold `manifest.json`; every shard it lists must exist and contain the
    /// episodes it lists. Shard files the manifest does not list yet (a writer died between
    /// creating a shard and its first manifest update) are read too.
    pub fn open(path: &Path) -> Result<Self, DatasetError> {
        let meta = fs::metadata(path).map_err(|e| DatasetError::io(path, e))?;
        if meta.is_dir() {
            Self::open_dir(path)
        } else {
            let scanned = shard::scan(path)?;
            if scanned.torn_at_creation {
                return Err(DatasetError::NotADataset {
                    path: path.to_owned(),
                    reason: "it ends before its `dataset` metadata record (a shard whose writer \
                             died while creating it, or not a shard at all)"
                        .into(),
                });
            }
            Self::from_shards(path, None, vec![scanned])
        }
    }

    fn open_dir(dir: &Path) -> Result<Self, DatasetError> {
        let manifest_path = dir.join(MANIFEST_FILE);
        let Some(manifest) = Manifest::load(dir)? else {
            return Err(DatasetError::NotADataset {
                path: dir.to_owned(),
                reason: "the directory has no manifest.json".into(),
            });
        };
        let mut shards = Vec::new();
        for entry in &manifest.shards {
            let path = dir.join(&entry.file);
            if !path.exists() {
                return Err(DatasetError::corrupt(
                    &manifest_path,
                    format!("it lists shard {} which does not exist", entry.file),
                ));
            }
            let scanned = shard::scan(&path)?;
            scanned.check_holds(entry)?;
            shards.push(scanned);
        }
        let listed: HashSet<&str> = manifest.shards.iter().map(|s| s.file.as_str()).collect();
        for (_, path) in shard_files_in(dir)? {
            if path
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| listed.contains(n))
            {
                continue;
            }
            let scanned = shard::scan(&path)?;
            if !scanned.torn_at_creation {
                shards.push(scanned);
            }
        }
        Self::from_shards(dir, Some(dir.to_owned()), shards)
    }

    fn from_shards(
        path: &Path,
        dir: Option<PathBuf>,
        shards: Vec<ScannedShard>,
    ) -> Result<Self, DatasetError> {
        let mut episodes = Vec::new();
        let mut index: HashMap<String, (usize, usize)> = HashMap::new();
        for (s, shard) in shards.iter().enumerate() {
            for (e, episode) in shard.episodes.iter().enumerate() {
                let id = &episode.tags.meta.episode_id;
                if let Some(&(s0, e0)) = index.get(id) {
                    let first = &shards[s0].episodes[e0];
                    if first.tags.content_hash != episode.tags.content_hash {
                        return Err(DatasetError::corrupt(
                            &shard.path,
                            format!(
                                "episode {id} is also in {} with different content",
                                shards[s0].path.display()
                            ),
                        ));
                    }
                    // The same episode twice (a commit retried after a crash that a writer
                    // could not see); the first copy wins.
                    continue;
                }
                index.insert(id.clone(), (s, e));
                episodes.push(episode.tags.meta.clone());
            }
        }
        Ok(DatasetReader {
            path: path.to_owned(),
            dir,
            shards,
            episodes,
            index,
            limits: Mutex::default(),
        })
    }

    /// The joint limits of `meta`'s embodiment, in its `joint_names` order, from the URDF the
    /// episode's shard stores: `None` when the shard has no URDF for it (an embodiment the
    /// archiver did not know), an error when that URDF does not give them.
    pub fn joint_limits(&self, meta: &EpisodeMeta) -> Option<Result<JointLimits, String>> {
        let &(s, _) = self.index.get(&meta.episode_id)?;
        let urdf = self.shards[s].urdfs.get(&meta.embodiment)?;
        let key = (s, meta.embodiment.clone(), meta.joint_names.clone());
        let mut cache = self.limits.lock().unwrap_or_else(|p| p.into_inner());
        Some(
            cache
                .entry(key)
                .or_insert_with(|| JointLimits::from_urdf(urdf, &meta.joint_names))
                .clone(),
        )
    }

    /// Every episode, in the order it was committed, as its metadata record describes it.
    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// Every episode with its validation verdict and location, in commit order.
    pub fn entries(&self) -> Vec<EpisodeEntry<'_>> {
        self.episodes
            .iter()
            .filter_map(|m| self.entry(&m.episode_id))
            .collect()
    }

    /// The episode `episode_id`, if the dataset holds it.
    pub fn entry(&self, episode_id: &str) -> Option<EpisodeEntry<'_>> {
        let &(s, e) = self.index.get(episode_id)?;
        let shard = self.shards.get(s)?;
        let scanned = shard.episodes.get(e)?;
        Some(EpisodeEntry {
            meta: &scanned.tags.meta,
            content_hash: &scanned.tags.content_hash,
            validation: Validation::from_tags(&scanned.raw_tags),
            source: scanned.raw_tags.get("source").map(String::as_str),
            shard: &shard.path,
            data_bytes: scanned.data_end.saturating_sub(scanned.data_start),
        })
    }

    /// Every tag of the episode's metadata record, those this version does not parse included;
    /// `None` for an id not in the dataset.
    pub fn raw_tags(&self, episode_id: &str) -> Option<&BTreeMap<String, String>> {
        let &(s, e) = self.index.get(episode_id)?;
        Some(&self.shards.get(s)?.episodes.get(e)?.raw_tags)
    }

    /// The shards as scanned, in order.
    pub(crate) fn scanned_shards(&self) -> &[ScannedShard] {
        &self.shards
    }

    /// Whether `episode_id` is the copy the reader uses (the first, if a shard holds it twice).
    pub(crate) fn is_primary(&self, episode_id: &str, shard: usize, index: usize) -> bool {
        self.index.get(episode_id) == Some(&(shard, index))
    }

    /// The episode's statistics: from its `stats` tag when it has a valid one, else computed
    /// from its steps (datasets written before statistics were stored).
    pub fn episode_stats(&self, episode_id: &str) -> Result<EpisodeStats, DatasetError> {
        if let Some(tag) = self.raw_tags(episode_id).and_then(|t| t.get("stats"))
            && let Ok(stats) = EpisodeStats::from_tag(tag)
        {
            return Ok(stats);
        }
        Ok(EpisodeStats::of_steps(
            &self.read_episode(episode_id)?.steps,
        ))
    }

    /// Rebuilds an episode exactly as it was committed, camera frames included, and checks it
    /// against its stored content hash.
    pub fn read_episode(&self, episode_id: &str) -> Result<EpisodeRecord, DatasetError> {
        let Some(&(s, e)) = self.index.get(episode_id) else {
            return Err(DatasetError::EpisodeNotFound {
                episode_id: episode_id.to_owned(),
                path: self.path.clone(),
            });
        };
        let shard = &self.shards[s];
        rebuild(shard, &shard.episodes[e])
    }

    /// Counts for `corral dataset info`. Sizes are read from the file system now.
    pub fn info(&self) -> Result<DatasetInfo, DatasetError> {
        let mut shards = Vec::with_capacity(self.shards.len());
        for shard in &self.shards {
            let bytes = fs::metadata(&shard.path)
                .map_err(|e| DatasetError::io(&shard.path, e))?
                .len();
            shards.push(ShardInfo {
                path: shard.path.clone(),
                finished: shard.finished,
                episodes: shard.episodes.len() as u64,
                steps: shard
                    .episodes
                    .iter()
                    .map(|e| u64::from(e.tags.meta.length))
                    .sum(),
                bytes,
                torn_tail_bytes: shard.torn_tail_bytes,
            });
        }
        let mut bytes_on_disk: u64 = shards.iter().map(|s| s.bytes).sum();
        if let Some(dir) = &self.dir {
            let manifest = dir.join(MANIFEST_FILE);
            bytes_on_disk += fs::metadata(&manifest)
                .map_err(|e| DatasetError::io(&manifest, e))?
                .len();
        }
        let validations: Vec<Validation> =
            self.entries().into_iter().map(|e| e.validation).collect();
        Ok(DatasetInfo::from_episodes(
            self.path.clone(),
            &self.episodes,
            &validations,
            bytes_on_disk,
            shards,
        ))
    }
}

/// Rebuilds one episode of a scanned shard and checks its content hash.
pub(crate) fn rebuild(
    shard: &ScannedShard,
    scanned: &shard::ScannedEpisode,
) -> Result<EpisodeRecord, DatasetError> {
    let episode_id = scanned.tags.meta.episode_id.as_str();
    let messages = shard::read_messages(shard, scanned.data_start, scanned.data_end)?;
    let steps = assemble_steps(&shard.path, episode_id, messages)?;
    let record = EpisodeRecord {
        meta: scanned.tags.meta.clone(),
        steps,
    };
    let rebuilt = content_hash(&record);
    if rebuilt != scanned.tags.content_hash {
        return Err(DatasetError::HashMismatch {
            episode_id: episode_id.to_owned(),
            path: shard.path.clone(),
            stored: scanned.tags.content_hash.clone(),
            rebuilt,
        });
    }
    Ok(record)
}

/// Groups the messages of one episode (in file order) into steps: a step record, then its camera
/// frames. Pose messages duplicate the step record's `state.ee_pose` and are skipped, as are
/// topics this version does not know.
fn assemble_steps(
    path: &Path,
    episode_id: &str,
    messages: Vec<shard::RawMessage>,
) -> Result<Vec<Step>, DatasetError> {
    let corrupt =
        |reason: String| DatasetError::corrupt(path, format!("episode {episode_id}: {reason}"));
    let mut steps = Vec::new();
    let mut current: Option<(StepMessage, Vec<CameraImage>)> = None;
    let close = |current: Option<(StepMessage, Vec<CameraImage>)>,
                 steps: &mut Vec<Step>|
     -> Result<(), DatasetError> {
        if let Some((message, images)) = current {
            if images.len() != message.images.len() {
                return Err(corrupt(format!(
                    "step {} lists {} camera frames but {} follow it",
                    message.index,
                    message.images.len(),
                    images.len()
                )));
            }
            steps.push(message.into_step(images));
        }
        Ok(())
    };
    for m in messages {
        if m.topic == STEP_TOPIC {
            close(current.take(), &mut steps)?;
            let message: StepMessage = serde_json::from_slice(&m.data).map_err(|e| {
                corrupt(format!(
                    "step record with sequence {} is not valid: {e}",
                    m.header.sequence
                ))
            })?;
            if message.episode_id != episode_id {
                return Err(corrupt(format!(
                    "a step record of episode {:?} is inside its data",
                    message.episode_id
                )));
            }
            if message.index != m.header.sequence || message.worker_wall_ns() != m.header.log_time {
                return Err(corrupt(format!(
                    "step record {} has sequence {} and log time {}",
                    message.index, m.header.sequence, m.header.log_time
                )));
            }
            current = Some((message, Vec::new()));
        } else if m.topic.starts_with(CAMERA_TOPIC_PREFIX) {
            let Some((message, images)) = current.as_mut() else {
                return Err(corrupt(format!(
                    "camera frame on {} before any step record",
                    m.topic
                )));
            };
            let Some(frame) = message.images.get(images.len()) else {
                return Err(corrupt(format!(
                    "step {} lists {} camera frames but more follow it",
                    message.index,
                    message.images.len()
                )));
            };
            let image = CompressedImage::decode(m.data.as_slice()).map_err(|e| {
                corrupt(format!("camera frame on {} does not decode: {e}", m.topic))
            })?;
            if image.frame_id != frame.camera
                || m.topic != camera_topic(&frame.camera)
                || image.format != IMAGE_FORMAT
            {
                return Err(corrupt(format!(
                    "step {} expects a {} frame from camera {:?}, found {:?} format {:?} on {}",
                    message.index,
                    IMAGE_FORMAT,
                    frame.camera,
                    image.frame_id,
                    image.format,
                    m.topic
                )));
            }
            let data = match frame.encoding {
                EncodingJson::RawRgb8 => png_to_raw_rgb8(frame.width, frame.height, &image.data)
                    .map_err(|r| {
                        corrupt(format!(
                            "step {} camera {:?}: {r}",
                            message.index, frame.camera
                        ))
                    })?,
                EncodingJson::PngRgb8 | EncodingJson::PngDepthMm16 => Vec::from(image.data),
            };
            images.push(CameraImage {
                camera: frame.camera.clone(),
                width: frame.width,
                height: frame.height,
                encoding: frame.encoding.into(),
                data,
            });
        }
    }
    close(current.take(), &mut steps)?;
    Ok(steps)
}
