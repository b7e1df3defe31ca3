//! [`DatasetWriter`]: appends committed episodes to a dataset directory.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use corral_wire::record::EpisodeMeta;
use corral_wire::worker_to_archiver::EpisodeRecord;
use foxglove::Encode;
use foxglove::messages::{CompressedImage, PoseInFrame, Quaternion, Vector3};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};

use crate::hash::{content_fingerprint, content_hash};
use crate::layout::{
    DATASET_METADATA_NAME, EE_POSE_FRAME, EE_POSE_TOPIC, FORMAT_NAME, FORMAT_VERSION, IMAGE_FORMAT,
    STEP_JSON_SCHEMA, STEP_SCHEMA_NAME, STEP_TOPIC, StepMessage, VALIDATION_PASSED,
    VALIDATION_QUARANTINED, camera_topic, episode_metadata_name, episode_tags, raw_rgb8_to_png,
    timestamp, validate,
};
use crate::layout::{
    EmbodimentDefinition, EmbodimentResolver, JOINT_STATE_JSON_SCHEMA, JOINT_STATE_SCHEMA_NAME,
    JOINT_STATES_TOPIC, TF_TOPIC, URDF_MEDIA_TYPE, embodiment_attachment_name,
    embodiment_metadata_name, embodiment_tags, frame_transforms, joint_state, standard_action,
};
use crate::manifest::{
    Manifest, ManifestEpisode, ShardEntry, shard_file_name, shard_files_in, shard_index, sync_dir,
};
use crate::stats::EpisodeStats;
use crate::validate::JointLimits;
use crate::{DatasetError, shard};

/// Tuning of a [`DatasetWriter`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriterOptions {
    /// Roll over to a new shard once the current one is at least this large, bytes. Checked
    /// before each commit, so a shard exceeds it by at most one episode. Default 1 GiB.
    pub shard_max_bytes: u64,
    /// Target uncompressed size of an MCAP chunk, bytes. A chunk also ends at every commit.
    /// Default 4 MiB.
    pub chunk_size: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            shard_max_bytes: 1 << 30,
            chunk_size: 4 << 20,
        }
    }
}

/// What [`DatasetWriter::commit`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommitOutcome {
    /// The episode is now durable in the dataset.
    Written,
    /// The episode was already committed with identical content; nothing was written.
    AlreadyPresent,
}

/// The verdict of the validation gate, as stored in an episode's `validation` tags.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Validation {
    /// Passed the gate (also: written before the gate existed).
    #[default]
    Passed,
    /// Kept in quarantine for these reasons (`code: detail` each, see
    /// [`crate::validate::Finding::reason`]).
    Quarantined(Vec<String>),
}

impl Validation {
    /// Whether the episode is quarantined.
    pub fn is_quarantined(&self) -> bool {
        matches!(self, Validation::Quarantined(_))
    }

    /// `passed` or `quarantined`, the value of the `validation` tag.
    pub fn tag(&self) -> &'static str {
        match self {
            Validation::Passed => VALIDATION_PASSED,
            Validation::Quarantined(_) => VALIDATION_QUARANTINED,
        }
    }

    /// The reasons (empty for a passed episode).
    pub fn reasons(&self) -> &[String] {
        match self {
            Validation::Passed => &[],
            Validation::Quarantined(r) => r,
        }
    }

    /// Reads the `validation` and `validation_reasons` tags. A missing `validation` tag (older
    /// files) is `passed`; a value this version does not know, or reasons that do not parse,
    /// are reported as quarantine reasons rather than dropped.
    pub(crate) fn from_tags(tags: &BTreeMap<String, String>) -> Validation {
        match tags.get("validation").map(String::as_str) {
            None => Validation::Passed,
            Some(v) if v == VALIDATION_PASSED => Validation::Passed,
            Some(v) if v == VALIDATION_QUARANTINED => {
                let raw = tags.get("validation_reasons").map_or("[]", String::as_str);
                match serde_json::from_str::<Vec<String>>(raw) {
                    Ok(reasons) => Validation::Quarantined(reasons),
                    Err(_) => Validation::Quarantined(vec![format!(
                        "unreadable validation_reasons tag: {raw}"
                    )]),
                }
            }
            Some(other) => {
                Validation::Quarantined(vec![format!("unknown validation tag value {other:?}")])
            }
        }
    }
}

/// What a commit stores besides the episode itself: the tags of its metadata record that are
/// not part of [`corral_wire::record::EpisodeMeta`] (and not part of the content hash).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CommitTags {
    /// The gate's verdict (`validation`, `validation_reasons` tags).
    pub validation: Validation,
    /// Where the episode came from when it was copied from another dataset under another id
    /// (the `source` tag: JSON, see `docs/dataset-format.md` §4). `None` for no tag.
    pub source: Option<String>,
    /// Precomputed statistics of the episode's steps (the `stats` tag); `None` computes them.
    pub stats: Option<EpisodeStats>,
    /// Precomputed [`crate::content_fingerprint`] of the episode (the `fingerprint` tag);
    /// `None` computes it.
    pub fingerprint: Option<String>,
    /// Where a collected episode came from (the `provenance` tag, JSON of
    /// [`crate::provenance::Provenance`]); `None` for no tag.
    pub provenance: Option<String>,
    /// How a derived episode was made (the `derivation` tag, JSON of
    /// [`crate::provenance::DerivationRecord`]); `None` for no tag.
    pub derivation: Option<String>,
    /// Version of the gate that made `validation` (the `validation_gate` tag,
    /// [`crate::verdicts::GATE_VERSION`] for a verdict of this build's gate); `None` for no tag
    /// (a verdict not made by a gate, or by one older than the tag).
    pub gate_version: Option<u32>,
}

/// Returned by [`DatasetWriter::finish`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetSummary {
    /// Dataset directory.
    pub dir: PathBuf,
    /// Episodes in the dataset, including those written by earlier writers.
    pub episodes: u64,
    /// Episodes this writer wrote.
    pub episodes_written: u64,
    /// Shard files in the dataset.
    pub shards: usize,
    /// Size of the shard files and the manifest, bytes.
    pub bytes: u64,
}

/// Appends episodes to a dataset directory, one durable commit at a time.
///
/// One writer per directory at a time: two writers on the same directory overwrite each other's
/// manifest. Dropping the writer without [`DatasetWriter::finish`] finishes the open shard on a
/// best-effort basis and ignores errors; a crash leaves the open shard without its footer, and
/// readers still read every committed episode from it.
pub struct DatasetWriter {
    dir: PathBuf,
    options: WriterOptions,
    manifest: Manifest,
    /// Every committed episode: id → (content hash, index of its shard in the manifest).
    known: HashMap<String, (String, usize)>,
    /// Content fingerprint → id of the first committed episode with it.
    fingerprints: HashMap<String, String>,
    open: Option<OpenShard>,
    next_shard_index: u32,
    /// The last manifest write failed; the next commit (or re-commit) retries it.
    manifest_dirty: bool,
    episodes_written: u64,
    /// `finish` completed; nothing left for `Drop`.
    done: bool,
    /// Supplies embodiment definitions (URDF, declaration) for the per-shard embodiment records.
    embodiments: Option<EmbodimentResolver>,
    /// Joint limits from a resolved URDF, per (embodiment, joint names).
    limits: HashMap<(String, Vec<String>), KnownLimits>,
}

/// Joint limits from a resolved URDF: `None` when the resolver does not know the embodiment.
type KnownLimits = Option<Result<JointLimits, String>>;

impl fmt::Debug for DatasetWriter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DatasetWriter")
            .field("dir", &self.dir)
            .field("options", &self.options)
            .field("episodes", &self.known.len())
            .field("shards", &self.manifest.shards.len())
            .field("open_shard", &self.open.as_ref().map(|o| &o.path))
            .finish_non_exhaustive()
    }
}

/// The shard being appended to.
struct OpenShard {
    /// Index of its entry in the manifest.
    entry: usize,
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    /// A second handle on the same file, to fsync and measure it (the MCAP writer owns the
    /// first).
    sync: File,
    /// Topic → channel id.
    channels: HashMap<String, u16>,
    /// Embodiments whose `embodiment/<name>` record this shard already holds.
    embodiments: HashSet<String>,
}

#[derive(Clone, Copy)]
enum ChannelKind {
    Step,
    Image,
    Pose,
    JointState,
    Transforms,
}

impl DatasetWriter {
    /// Opens the dataset in `dir` for appending, creating it if `dir` does not exist or is empty.
    ///
    /// An existing dataset is continued in a new shard; existing shards are never modified. The
    /// writer learns every committed episode id and content hash from the manifest, and scans
    /// unfinished shards (and shard files the manifest does not list yet) so that an episode
    /// made durable just before a crash is not written twice.
    pub fn create_or_open(dir: &Path, options: WriterOptions) -> Result<Self, DatasetError> {
        let now = corral_wire::unix_now_ns();
        let manifest = match fs::metadata(dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
                Manifest::new(now)
            }
            Err(e) => return Err(DatasetError::io(dir, e)),
            Ok(m) if !m.is_dir() => {
                return Err(DatasetError::NotADataset {
                    path: dir.to_owned(),
                    reason: "it is a file, not a directory".into(),
                });
            }
            Ok(_) => match Manifest::load(dir)? {
                Some(m) => m,
                None => {
                    let mut entries = fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
                    if entries.next().is_some() {
                        return Err(DatasetError::NotADataset {
                            path: dir.to_owned(),
                            reason: "the directory has no manifest.json and is not empty".into(),
                        });
                    }
                    Manifest::new(now)
                }
            },
        };
        let mut writer = DatasetWriter {
            dir: dir.to_owned(),
            options,
            manifest,
            known: HashMap::new(),
            fingerprints: HashMap::new(),
            open: None,
            next_shard_index: 0,
            manifest_dirty: false,
            episodes_written: 0,
            done: false,
            embodiments: None,
            limits: HashMap::new(),
        };
        writer.reconcile()?;
        writer.store_manifest()?;
        Ok(writer)
    }

    /// Brings the manifest up to date with the shard files and fills `known`.
    fn reconcile(&mut self) -> Result<(), DatasetError> {
        let dir = self.dir.clone();
        let manifest_path = dir.join(crate::layout::MANIFEST_FILE);
        let listed: HashSet<String> = self
            .manifest
            .shards
            .iter()
            .map(|s| s.file.clone())
            .collect();
        for entry in &mut self.manifest.shards {
            let path = dir.join(&entry.file);
            if !path.exists() {
                return Err(DatasetError::corrupt(
                    &manifest_path,
                    format!("it lists shard {} which does not exist", entry.file),
                ));
            }
            if entry.finished {
                continue;
            }
            let scanned = shard::scan(&path)?;
            scanned.check_holds(entry)?;
            *entry = entry_from_scan(entry.file.clone(), &scanned);
        }
        for (_, path) in shard_files_in(&dir)? {
            let Some(name) = path.file_name().and_then(|n| n.to_str()).map(str::to_owned) else {
                continue;
            };
            if listed.contains(&name) {
                continue;
            }
            let scanned = shard::scan(&path)?;
            self.manifest.shards.push(entry_from_scan(name, &scanned));
        }
        let mut max_index = None;
        for (i, entry) in self.manifest.shards.iter().enumerate() {
            if let Some(index) = shard_index(&entry.file) {
                max_index = max_index.max(Some(index));
            }
            for e in &entry.episodes {
                if let Some(fingerprint) = &e.fingerprint {
                    self.fingerprints
                        .entry(fingerprint.clone())
                        .or_insert_with(|| e.episode_id.clone());
                }
                match self.known.get(&e.episode_id) {
                    Some((hash, _)) if *hash != e.content_hash => {
                        return Err(DatasetError::corrupt(
                            &manifest_path,
                            format!(
                                "episode {} is in the dataset twice with different content",
                                e.episode_id
                            ),
                        ));
                    }
                    Some(_) => {}
                    None => {
                        self.known
                            .insert(e.episode_id.clone(), (e.content_hash.clone(), i));
                    }
                }
            }
        }
        self.next_shard_index = max_index.map_or(0, |i: u32| i.saturating_add(1));
        Ok(())
    }

    /// Sets where the writer looks up embodiment definitions: each shard stores, once per
    /// embodiment used in it, the URDF as an attachment `embodiment/<name>.urdf` and the
    /// declaration in the metadata record `embodiment/<name>`. Without a resolver (or when it
    /// returns `None`) the record holds only the episode's joint names and action space.
    pub fn set_embodiment_resolver(
        &mut self,
        resolver: impl Fn(&str) -> Option<EmbodimentDefinition> + Send + 'static,
    ) {
        self.embodiments = Some(Box::new(resolver));
    }

    /// The joint limits of `meta`'s embodiment (in its `joint_names` order) from the URDF the
    /// resolver gives, the same URDF the shard will store: what the gate checks executed joint
    /// targets against. `None` when the resolver does not know the embodiment.
    pub fn joint_limits(&mut self, meta: &EpisodeMeta) -> KnownLimits {
        let key = (meta.embodiment.clone(), meta.joint_names.clone());
        if let Some(known) = self.limits.get(&key) {
            return known.clone();
        }
        let limits = self
            .embodiments
            .as_ref()
            .and_then(|resolve| resolve(&meta.embodiment))
            .map(|d| JointLimits::from_urdf(&d.urdf, &meta.joint_names));
        self.limits.insert(key, limits.clone());
        limits
    }

    /// Whether `episode_id` is committed.
    pub fn contains(&self, episode_id: &str) -> bool {
        self.known.contains_key(episode_id)
    }

    /// The committed episode with the same [`crate::content_fingerprint`], if any: the same
    /// demonstration under another id. Episodes written before fingerprints existed are not
    /// known here.
    pub fn content_duplicate_of(&self, fingerprint: &str) -> Option<&str> {
        self.fingerprints.get(fingerprint).map(String::as_str)
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes one episode and makes it durable before returning: the episode's chunk is
    /// finished, the shard fsynced, and the manifest replaced atomically and fsynced.
    ///
    /// Idempotent: the same episode id with the same [`crate::content_hash`] returns
    /// [`CommitOutcome::AlreadyPresent`] and writes nothing; the same id with different content
    /// is a [`DatasetError::Conflict`]. An episode the layout cannot hold (see
    /// [`DatasetError::InvalidEpisode`]) is refused before anything is written. If writing fails
    /// half-way, the shard is left as it is (its partial tail is ignored by readers) and the next
    /// commit starts a new shard.
    pub fn commit(&mut self, episode: &EpisodeRecord) -> Result<CommitOutcome, DatasetError> {
        self.commit_with(episode, &CommitTags::default())
    }

    /// [`DatasetWriter::commit`] with the gate's verdict and other tags of the metadata record.
    /// The tags are not part of the content hash: re-committing the same episode with other tags
    /// is [`CommitOutcome::AlreadyPresent`] and keeps the tags of the first commit.
    pub fn commit_with(
        &mut self,
        episode: &EpisodeRecord,
        tags: &CommitTags,
    ) -> Result<CommitOutcome, DatasetError> {
        let id = episode.meta.episode_id.as_str();
        let hash = content_hash(episode);
        if let Some((existing, _)) = self.known.get(id) {
            if *existing != hash {
                return Err(DatasetError::Conflict {
                    episode_id: id.to_owned(),
                    existing: existing.clone(),
                    new: hash,
                });
            }
            if self.manifest_dirty {
                self.store_manifest()?;
            }
            return Ok(CommitOutcome::AlreadyPresent);
        }

        // Everything that can fail for reasons of content happens before the first byte.
        validate(episode)?;
        let mut prepared = prepare(episode)?;
        prepared.embodiment = self
            .embodiments
            .as_ref()
            .and_then(|resolve| resolve(&episode.meta.embodiment));
        let fingerprint = tags
            .fingerprint
            .clone()
            .unwrap_or_else(|| content_fingerprint(episode));
        let mut extra = extra_tags(episode, tags);
        extra.insert(FINGERPRINT_TAG.to_owned(), fingerprint.clone());

        if self
            .open
            .as_ref()
            .is_some_and(|o| self.current_bytes(o) >= self.options.shard_max_bytes)
        {
            self.finish_open_shard()?;
        }
        if self.open.is_none() {
            self.open_new_shard()?;
        }
        let Some(open) = self.open.as_mut() else {
            return Err(DatasetError::corrupt(&self.dir, "no open shard"));
        };
        let bytes = match write_episode(open, episode, &prepared, &hash, extra) {
            Ok(bytes) => bytes,
            Err(e) => {
                self.abandon_open_shard();
                return Err(e);
            }
        };
        let entry_index = open.entry;
        // `open_new_shard` pushed this entry; it is always there.
        if let Some(entry) = self.manifest.shards.get_mut(entry_index) {
            entry.bytes = bytes;
            entry.episode_count += 1;
            entry.step_count += episode.steps.len() as u64;
            entry.episodes.push(ManifestEpisode {
                episode_id: id.to_owned(),
                content_hash: hash.clone(),
                length: episode.steps.len() as u64,
                fingerprint: Some(fingerprint.clone()),
            });
        }
        self.known.insert(id.to_owned(), (hash, entry_index));
        self.fingerprints
            .entry(fingerprint)
            .or_insert_with(|| id.to_owned());
        self.episodes_written += 1;
        self.store_manifest()?;
        Ok(CommitOutcome::Written)
    }

    fn current_bytes(&self, open: &OpenShard) -> u64 {
        self.manifest
            .shards
            .get(open.entry)
            .map_or(0, |entry| entry.bytes)
    }

    /// Finishes the open shard (summary and footer), fsyncs it and writes the final manifest.
    pub fn finish(mut self) -> Result<DatasetSummary, DatasetError> {
        self.finish_open_shard()?;
        if self.manifest_dirty {
            self.store_manifest()?;
        }
        self.done = true;
        let mut bytes = 0;
        for entry in &self.manifest.shards {
            let path = self.dir.join(&entry.file);
            bytes += fs::metadata(&path)
                .map_err(|e| DatasetError::io(&path, e))?
                .len();
        }
        let manifest = self.dir.join(crate::layout::MANIFEST_FILE);
        bytes += fs::metadata(&manifest)
            .map_err(|e| DatasetError::io(&manifest, e))?
            .len();
        Ok(DatasetSummary {
            dir: self.dir.clone(),
            episodes: self.known.len() as u64,
            episodes_written: self.episodes_written,
            shards: self.manifest.shards.len(),
            bytes,
        })
    }

    fn store_manifest(&mut self) -> Result<(), DatasetError> {
        self.manifest.updated_at_ns = corral_wire::unix_now_ns();
        match self.manifest.store(&self.dir) {
            Ok(()) => {
                self.manifest_dirty = false;
                Ok(())
            }
            Err(e) => {
                self.manifest_dirty = true;
                Err(e)
            }
        }
    }

    fn open_new_shard(&mut self) -> Result<(), DatasetError> {
        let index = self.next_shard_index;
        self.next_shard_index = index.saturating_add(1);
        let name = shard_file_name(index);
        let path = self.dir.join(&name);
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| DatasetError::io(&path, e))?;
        let sync = file.try_clone().map_err(|e| DatasetError::io(&path, e))?;
        let mcap_err = |e| DatasetError::mcap(&path, e);
        let mut mcap = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(self.options.chunk_size))
            .library(format!("corral-dataset/{}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let created_at_ns = corral_wire::unix_now_ns();
        let metadata = BTreeMap::from([
            ("format".to_owned(), FORMAT_NAME.to_owned()),
            ("format_version".to_owned(), FORMAT_VERSION.to_string()),
            ("created_at_ns".to_owned(), created_at_ns.to_string()),
            ("shard_index".to_owned(), index.to_string()),
            (
                "writer".to_owned(),
                format!("corral-dataset {}", env!("CARGO_PKG_VERSION")),
            ),
        ]);
        mcap.write_metadata(&Metadata {
            name: DATASET_METADATA_NAME.to_owned(),
            metadata,
        })
        .map_err(mcap_err)?;
        mcap.flush().map_err(mcap_err)?;
        sync.sync_all().map_err(|e| DatasetError::io(&path, e))?;
        sync_dir(&self.dir)?;
        let bytes = sync
            .metadata()
            .map_err(|e| DatasetError::io(&path, e))?
            .len();
        self.manifest.shards.push(ShardEntry {
            file: name,
            finished: false,
            bytes,
            episode_count: 0,
            step_count: 0,
            episodes: Vec::new(),
        });
        self.open = Some(OpenShard {
            entry: self.manifest.shards.len() - 1,
            path,
            mcap,
            sync,
            channels: HashMap::new(),
            embodiments: HashSet::new(),
        });
        // The manifest is written by the commit that follows; a shard not yet listed is found
        // by the directory scan in `create_or_open` and by readers.
        Ok(())
    }

    fn finish_open_shard(&mut self) -> Result<(), DatasetError> {
        let Some(mut open) = self.open.take() else {
            return Ok(());
        };
        let path = open.path.clone();
        open.mcap
            .finish()
            .map_err(|e| DatasetError::mcap(&path, e))?;
        let file = open
            .mcap
            .into_inner()
            .into_inner()
            .map_err(|e| DatasetError::io(&path, e.into_error()))?;
        file.sync_all().map_err(|e| DatasetError::io(&path, e))?;
        let bytes = file
            .metadata()
            .map_err(|e| DatasetError::io(&path, e))?
            .len();
        if let Some(entry) = self.manifest.shards.get_mut(open.entry) {
            entry.finished = true;
            entry.bytes = bytes;
        }
        self.store_manifest()
    }

    /// Gives up on the open shard after a failed write: it keeps what is on disk (a torn tail
    /// after the last committed episode) and is never appended to again.
    fn abandon_open_shard(&mut self) {
        if let Some(open) = self.open.take() {
            // `into_inner` skips the summary the MCAP writer would otherwise write on drop: the
            // shard must stay unfinished so that readers treat its tail as torn.
            drop(open.mcap.into_inner());
        }
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        if self.done {
            return;
        }
        // Best effort, errors ignored: every committed episode is already durable, and an
        // unfinished shard is still readable. Call `finish` to see errors.
        let _ = self.finish_open_shard();
        if self.manifest_dirty {
            let _ = self.store_manifest();
        }
    }
}

fn entry_from_scan(file: String, scanned: &shard::ScannedShard) -> ShardEntry {
    ShardEntry {
        file,
        finished: scanned.finished,
        bytes: scanned.bytes,
        episode_count: scanned.episodes.len() as u64,
        step_count: scanned
            .episodes
            .iter()
            .map(|e| u64::from(e.tags.meta.length))
            .sum(),
        episodes: scanned
            .episodes
            .iter()
            .map(|e| ManifestEpisode {
                episode_id: e.tags.meta.episode_id.clone(),
                content_hash: e.tags.content_hash.clone(),
                length: u64::from(e.tags.meta.length),
                fingerprint: e.raw_tags.get(FINGERPRINT_TAG).cloned(),
            })
            .collect(),
    }
}

/// The metadata tag holding [`crate::content_fingerprint`] (not covered by the content hash).
pub const FINGERPRINT_TAG: &str = "fingerprint";

/// The tags [`CommitTags`] adds to (or replaces in) the metadata record.
fn extra_tags(episode: &EpisodeRecord, tags: &CommitTags) -> BTreeMap<String, String> {
    let mut extra = BTreeMap::new();
    extra.insert("validation".to_owned(), tags.validation.tag().to_owned());
    if let Validation::Quarantined(reasons) = &tags.validation {
        // A list of strings always serialises.
        extra.insert(
            "validation_reasons".to_owned(),
            serde_json::to_string(reasons).unwrap_or_default(),
        );
    }
    if let Some(source) = &tags.source {
        extra.insert("source".to_owned(), source.clone());
    }
    if let Some(provenance) = &tags.provenance {
        extra.insert(
            crate::provenance::PROVENANCE_TAG.to_owned(),
            provenance.clone(),
        );
    }
    if let Some(derivation) = &tags.derivation {
        extra.insert(
            crate::provenance::DERIVATION_TAG.to_owned(),
            derivation.clone(),
        );
    }
    if let Some(version) = tags.gate_version {
        extra.insert(
            crate::verdicts::GATE_VERSION_TAG.to_owned(),
            version.to_string(),
        );
    }
    let stats = match &tags.stats {
        Some(s) => s.to_tag(),
        None => EpisodeStats::of_steps(&episode.steps).to_tag(),
    };
    extra.insert("stats".to_owned(), stats);
    extra
}

/// Encoded step records and transcoded raw frames, made before anything is written.
struct Prepared {
    step_json: Vec<Vec<u8>>,
    /// Per step, per image: the PNG made from a raw frame (`None` for frames already PNG).
    transcoded: Vec<Vec<Option<Vec<u8>>>>,
    /// Per step: the `corral.JointState` JSON.
    joint_json: Vec<Vec<u8>>,
    /// The episode's embodiment, if the resolver knows it.
    embodiment: Option<EmbodimentDefinition>,
}

fn prepare(episode: &EpisodeRecord) -> Result<Prepared, DatasetError> {
    let id = episode.meta.episode_id.as_str();
    let mut step_json = Vec::with_capacity(episode.steps.len());
    let mut transcoded = Vec::with_capacity(episode.steps.len());
    let mut joint_json = Vec::with_capacity(episode.steps.len());
    for (i, step) in episode.steps.iter().enumerate() {
        let message = StepMessage::from_step(step, &episode.meta.instruction)
            .with_action_std(standard_action(&episode.steps, i));
        step_json.push(serde_json::to_vec(&message).map_err(|e| {
            DatasetError::invalid(id, format!("steps[{i}] cannot be encoded as JSON: {e}"))
        })?);
        joint_json.push(
            serde_json::to_vec(&joint_state(step, &episode.meta)).map_err(|e| {
                DatasetError::invalid(id, format!("steps[{i}] joint state as JSON: {e}"))
            })?,
        );
        let mut frames = Vec::with_capacity(step.images.len());
        for (j, image) in step.images.iter().enumerate() {
            frames.push(match image.encoding {
                corral_wire::record::ImageEncoding::RawRgb8 => Some(
                    raw_rgb8_to_png(image.width, image.height, &image.data).map_err(|r| {
                        DatasetError::invalid(id, format!("steps[{i}].images[{j}]: {r}"))
                    })?,
                ),
                _ => None,
            });
        }
        transcoded.push(frames);
    }
    Ok(Prepared {
        step_json,
        transcoded,
        joint_json,
        embodiment: None,
    })
}

/// Writes the episode's messages and metadata record, then flushes and fsyncs the shard.
/// Returns the shard's size afterwards.
fn write_episode(
    open: &mut OpenShard,
    episode: &EpisodeRecord,
    prepared: &Prepared,
    hash: &str,
    extra: BTreeMap<String, String>,
) -> Result<u64, DatasetError> {
    let path = open.path.clone();
    let mcap_err = |e| DatasetError::mcap(&path, e);
    let id = episode.meta.episode_id.as_str();
    write_embodiment(open, episode, prepared.embodiment.as_ref())?;
    let step_channel = open.channel(STEP_TOPIC, ChannelKind::Step)?;
    for (i, step) in episode.steps.iter().enumerate() {
        let wall = step.times.worker_wall_ns;
        let header = |channel_id| MessageHeader {
            channel_id,
            sequence: step.index,
            log_time: wall,
            publish_time: wall,
        };
        let json = prepared.step_json.get(i).map_or(&[][..], Vec::as_slice);
        open.mcap
            .write_to_known_channel(&header(step_channel), json)
            .map_err(mcap_err)?;
        // Checked by `validate`; the fallback is unreachable.
        let ts = timestamp(wall);
        for (j, image) in step.images.iter().enumerate() {
            let channel = open.channel(&camera_topic(&image.camera), ChannelKind::Image)?;
            let data = match prepared.transcoded.get(i).and_then(|t| t.get(j)) {
                Some(Some(png)) => png.as_slice(),
                _ => image.data.as_slice(),
            };
            let message = CompressedImage {
                timestamp: ts,
                frame_id: image.camera.clone(),
                data: foxglove::bytes::Bytes::copy_from_slice(data),
                format: IMAGE_FORMAT.to_owned(),
            };
            let bytes = encode(&message, id)?;
            open.mcap
                .write_to_known_channel(&header(channel), &bytes)
                .map_err(mcap_err)?;
        }
        if let Some(pose) = &step.state.ee_pose {
            let channel = open.channel(EE_POSE_TOPIC, ChannelKind::Pose)?;
            let [x, y, z] = pose.position;
            let [qx, qy, qz, qw] = pose.orientation;
            let message = PoseInFrame {
                timestamp: ts,
                frame_id: EE_POSE_FRAME.to_owned(),
                pose: Some(foxglove::messages::Pose {
                    position: Some(Vector3 { x, y, z }),
                    orientation: Some(Quaternion {
                        x: qx,
                        y: qy,
                        z: qz,
                        w: qw,
                    }),
                }),
            };
            let bytes = encode(&message, id)?;
            open.mcap
                .write_to_known_channel(&header(channel), &bytes)
                .map_err(mcap_err)?;
        }
        let channel = open.channel(JOINT_STATES_TOPIC, ChannelKind::JointState)?;
        let json = prepared.joint_json.get(i).map_or(&[][..], Vec::as_slice);
        open.mcap
            .write_to_known_channel(&header(channel), json)
            .map_err(mcap_err)?;
        if let Some(tf) = frame_transforms(step) {
            let channel = open.channel(TF_TOPIC, ChannelKind::Transforms)?;
            let bytes = encode(&tf, id)?;
            open.mcap
                .write_to_known_channel(&header(channel), &bytes)
                .map_err(mcap_err)?;
        }
    }
    let mut metadata = episode_tags(&episode.meta, hash);
    metadata.extend(extra);
    open.mcap
        .write_metadata(&Metadata {
            name: episode_metadata_name(id),
            metadata,
        })
        .map_err(mcap_err)?;
    open.mcap.flush().map_err(mcap_err)?;
    open.sync
        .sync_all()
        .map_err(|e| DatasetError::io(&path, e))?;
    Ok(open
        .sync
        .metadata()
        .map_err(|e| DatasetError::io(&path, e))?
        .len())
}

/// Before the first episode of an embodiment in a shard: its URDF attachment (when its
/// definition is known) and its `embodiment/<name>` metadata record. Both end the previous
/// chunk, so episode data still lies between two metadata records.
fn write_embodiment(
    open: &mut OpenShard,
    episode: &EpisodeRecord,
    definition: Option<&EmbodimentDefinition>,
) -> Result<(), DatasetError> {
    let name = &episode.meta.embodiment;
    if open.embodiments.contains(name) {
        return Ok(());
    }
    let path = open.path.clone();
    let now = corral_wire::unix_now_ns();
    if let Some(d) = definition {
        open.mcap
            .attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: embodiment_attachment_name(name),
                media_type: URDF_MEDIA_TYPE.to_owned(),
                data: std::borrow::Cow::Borrowed(d.urdf.as_bytes()),
            })
            .map_err(|e| DatasetError::mcap(&path, e))?;
    }
    open.mcap
        .write_metadata(&Metadata {
            name: embodiment_metadata_name(name),
            metadata: embodiment_tags(&episode.meta, definition),
        })
        .map_err(|e| DatasetError::mcap(&path, e))?;
    open.embodiments.insert(name.clone());
    Ok(())
}

fn encode<M: Encode>(message: &M, episode_id: &str) -> Result<Vec<u8>, DatasetError> {
    let mut buf = Vec::with_capacity(message.encoded_len().unwrap_or(0));
    message
        .encode(&mut buf)
        .map_err(|e| DatasetError::invalid(episode_id, format!("protobuf encoding failed: {e}")))?;
    Ok(buf)
}

impl OpenShard {
    /// The channel of `topic`, adding its schema and channel records on first use.
    fn channel(&mut self, topic: &str, kind: ChannelKind) -> Result<u16, DatasetError> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let (name, encoding, data, message_encoding) = match kind {
            ChannelKind::Step => (
                STEP_SCHEMA_NAME.to_owned(),
                "jsonschema".to_owned(),
                STEP_JSON_SCHEMA.as_bytes().to_vec(),
                "json".to_owned(),
            ),
            ChannelKind::Image => foxglove_schema::<CompressedImage>(&self.path)?,
            ChannelKind::Pose => foxglove_schema::<PoseInFrame>(&self.path)?,
            ChannelKind::JointState => (
                JOINT_STATE_SCHEMA_NAME.to_owned(),
                "jsonschema".to_owned(),
                JOINT_STATE_JSON_SCHEMA.as_bytes().to_vec(),
                "json".to_owned(),
            ),
            ChannelKind::Transforms => {
                foxglove_schema::<foxglove::messages::FrameTransforms>(&self.path)?
            }
        };
        let path = &self.path;
        let schema = self
            .mcap
            .add_schema(&name, &encoding, &data)
            .map_err(|e| DatasetError::mcap(path, e))?;
        let id = self
            .mcap
            .add_channel(schema, topic, &message_encoding, &BTreeMap::new())
            .map_err(|e| DatasetError::mcap(path, e))?;
        self.channels.insert(topic.to_owned(), id);
        Ok(id)
    }
}

fn foxglove_schema<M: Encode>(
    path: &Path,
) -> Result<(String, String, Vec<u8>, String), DatasetError> {
    let schema = M::get_schema()
        .ok_or_else(|| DatasetError::corrupt(path, "foxglove message without a schema"))?;
    Ok((
        schema.name,
        schema.encoding,
        schema.data.into_owned(),
        M::get_message_encoding(),
    ))
}
