//! One shard file: finding its episodes (through the summary when the shard is finished, by a
//! linear scan when it is not) and reading the messages of one episode.
//!
//! The invariant that makes both work: inside a shard, the data of an episode is exactly the
//! bytes between the previous metadata record (the `dataset` record or the previous
//! `episode/<id>`) and the episode's own `episode/<id>` record. The writer finishes the chunk
//! before each metadata record, so no chunk spans two episodes, and after a failed write it never
//! appends to the shard again.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record, op};
use mcap::sans_io::{
    LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader,
    SummaryReaderOptions,
};
use mcap::{MAGIC, McapError};

use crate::DatasetError;
use crate::layout::{
    DATASET_METADATA_NAME, EMBODIMENT_PREFIX, EPISODE_METADATA_PREFIX, EpisodeTags, FORMAT_NAME,
    FORMAT_VERSION, parse_episode_tags,
};
use crate::manifest::ShardEntry;

/// Largest chunk (uncompressed) or record the reader accepts, bytes. The writer finishes a chunk
/// at every commit and a whole episode travels in one wire message of at most 256 MiB, so real
/// chunks are far smaller; a larger claim is damage and must not turn into an allocation.
const MAX_RECORD_BYTES: u64 = 1 << 30;

/// Opcode + length prefix of every record.
const RECORD_PREFIX: u64 = 9;

/// What a scan learned about a shard.
#[derive(Debug, Clone)]
pub(crate) struct ScannedShard {
    pub(crate) path: PathBuf,
    /// Has a summary and footer.
    pub(crate) finished: bool,
    /// File size, bytes.
    pub(crate) bytes: u64,
    /// Channel id → topic, for every channel defined in the shard.
    pub(crate) channels: HashMap<u16, String>,
    /// Committed episodes, in file order.
    pub(crate) episodes: Vec<ScannedEpisode>,
    /// Embodiment name → the URDF text of its `embodiment/<name>.urdf` attachment.
    pub(crate) urdfs: HashMap<String, String>,
    /// Bytes after the last committed episode that were not part of a complete record
    /// (unfinished shards only): the torn tail of a commit that never returned.
    pub(crate) torn_tail_bytes: u64,
    /// The file is a prefix of a shard's opening (magic, header, `dataset` record): a writer
    /// died while creating it. It holds no episodes.
    pub(crate) torn_at_creation: bool,
}

impl ScannedShard {
    /// Checks that the shard holds every episode its manifest entry lists (it may hold more:
    /// a crash between the shard's fsync and the manifest's rename).
    pub(crate) fn check_holds(&self, entry: &ShardEntry) -> Result<(), DatasetError> {
        let found: HashSet<(&str, &str)> = self
            .episodes
            .iter()
            .map(|e| {
                (
                    e.tags.meta.episode_id.as_str(),
                    e.tags.content_hash.as_str(),
                )
            })
            .collect();
        for listed in &entry.episodes {
            if !found.contains(&(listed.episode_id.as_str(), listed.content_hash.as_str())) {
                return Err(DatasetError::corrupt(
                    &self.path,
                    format!(
                        "the manifest lists episode {} (content hash {}) in this shard but it \
                         is not there",
                        listed.episode_id, listed.content_hash
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Where an episode is and what its metadata record says.
#[derive(Debug, Clone)]
pub(crate) struct ScannedEpisode {
    pub(crate) tags: EpisodeTags,
    /// Every key/value of the metadata record, including those `tags` does not parse
    /// (`validation`, `validation_reasons`, `stats`, `source`).
    pub(crate) raw_tags: BTreeMap<String, String>,
    /// First byte of the episode's data.
    pub(crate) data_start: u64,
    /// Offset of the episode's metadata record, one past its data.
    pub(crate) data_end: u64,
}

/// Reads which episodes a shard holds.
pub(crate) fn scan(path: &Path) -> Result<ScannedShard, DatasetError> {
    let mut file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let bytes = file
        .metadata()
        .map_err(|e| DatasetError::io(path, e))?
        .len();
    let mut head = [0u8; 8];
    let head_len = read_up_to(&mut file, &mut head).map_err(|e| DatasetError::io(path, e))?;
    if head[..head_len] != MAGIC[..head_len] {
        return Err(not_a_shard(
            path,
            "the file does not start with the MCAP magic",
        ));
    }
    if head_len < MAGIC.len() {
        return Ok(torn_at_creation(path, bytes));
    }
    if ends_with_magic(&mut file, bytes).map_err(|e| DatasetError::io(path, e))?
        && let Some(summary) = read_summary(&mut file, bytes, path)?
    {
        return scan_finished(&mut file, path, bytes, &summary);
    }
    scan_linear(file, path, bytes)
}

fn not_a_shard(path: &Path, reason: &str) -> DatasetError {
    DatasetError::NotADataset {
        path: path.to_owned(),
        reason: reason.to_owned(),
    }
}

fn torn_at_creation(path: &Path, bytes: u64) -> ScannedShard {
    ScannedShard {
        path: path.to_owned(),
        finished: false,
        bytes,
        channels: HashMap::new(),
        episodes: Vec::new(),
        urdfs: HashMap::new(),
        torn_tail_bytes: bytes,
        torn_at_creation: true,
    }
}

fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

fn ends_with_magic(file: &mut File, bytes: u64) -> std::io::Result<bool> {
    // Magic, header, data end, footer and magic take more than this; a shorter file cannot be
    // finished.
    if bytes < 2 * MAGIC.len() as u64 + RECORD_PREFIX + 20 {
        return Ok(false);
    }
    file.seek(SeekFrom::End(-(MAGIC.len() as i64)))?;
    let mut tail = [0u8; 8];
    file.read_exact(&mut tail)?;
    Ok(tail == MAGIC)
}

fn read_summary(
    file: &mut File,
    bytes: u64,
    path: &Path,
) -> Result<Option<mcap::Summary>, DatasetError> {
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(bytes)
            .with_record_length_limit(usize::try_from(MAX_RECORD_BYTES).unwrap_or(usize::MAX)),
    );
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| DatasetError::mcap(path, e))? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file
                    .read(reader.insert(n))
                    .map_err(|e| DatasetError::io(path, e))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(|e| DatasetError::io(path, e))?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// The opening of every shard: the `dataset` record's tags, checked.
fn check_dataset_record(path: &Path, tags: &BTreeMap<String, String>) -> Result<(), DatasetError> {
    if tags.get("format").map(String::as_str) != Some(FORMAT_NAME) {
        return Err(not_a_shard(
            path,
            "its `dataset` metadata record has no `format: corral-dataset`",
        ));
    }
    let version = tags.get("format_version").map(String::as_str);
    if version != Some(FORMAT_VERSION.to_string().as_str()) {
        return Err(DatasetError::UnsupportedVersion {
            path: path.to_owned(),
            found: version.unwrap_or("none").to_owned(),
            supported: FORMAT_VERSION,
        });
    }
    Ok(())
}

/// Builds the episode list from a finished shard's summary: no need to read the data section.
fn scan_finished(
    file: &mut File,
    path: &Path,
    bytes: u64,
    summary: &mcap::Summary,
) -> Result<ScannedShard, DatasetError> {
    let mut indexes = summary.metadata_indexes.clone();
    indexes.sort_by_key(|i| i.offset);
    let mut indexes = indexes.into_iter();
    let Some(first) = indexes.next() else {
        return Err(not_a_shard(path, "it has no `dataset` metadata record"));
    };
    if first.name != DATASET_METADATA_NAME {
        return Err(not_a_shard(
            path,
            "its first metadata record is not `dataset`",
        ));
    }
    check_dataset_record(path, &read_metadata_at(file, path, bytes, &first)?)?;
    let mut boundary = first.offset.saturating_add(first.length);
    let mut episodes = Vec::new();
    for index in indexes {
        if !index.name.starts_with(EPISODE_METADATA_PREFIX) {
            // Not ours; it still ends the data before it.
            boundary = index.offset.saturating_add(index.length);
            continue;
        }
        let raw_tags = read_metadata_at(file, path, bytes, &index)?;
        let tags = parse_episode_tags(&index.name, &raw_tags)
            .map_err(|r| DatasetError::corrupt(path, r))?;
        episodes.push(ScannedEpisode {
            tags,
            raw_tags,
            data_start: boundary,
            data_end: index.offset,
        });
        boundary = index.offset.saturating_add(index.length);
    }
    let channels = summary
        .channels
        .iter()
        .map(|(id, c)| (*id, c.topic.clone()))
        .collect();
    let mut urdfs = HashMap::new();
    for index in &summary.attachment_indexes {
        if let Some(name) = urdf_embodiment(&index.name) {
            let text = read_attachment_at(file, path, bytes, index)?;
            urdfs.insert(name.to_owned(), text);
        }
    }
    Ok(ScannedShard {
        path: path.to_owned(),
        finished: true,
        bytes,
        channels,
        episodes,
        urdfs,
        torn_tail_bytes: 0,
        torn_at_creation: false,
    })
}

/// The embodiment whose URDF an attachment named `name` holds (`embodiment/<name>.urdf`).
fn urdf_embodiment(name: &str) -> Option<&str> {
    name.strip_prefix(EMBODIMENT_PREFIX)?.strip_suffix(".urdf")
}

/// The one record of `opcode` at `offset` (`length` bytes, as a summary index gives them);
/// `None` when the range is outside the file, torn, or holds another record.
fn record_at(
    file: &mut File,
    path: &Path,
    bytes: u64,
    (offset, length): (u64, u64),
    opcode: u8,
) -> Result<Option<RawRecord>, DatasetError> {
    if !(RECORD_PREFIX..=MAX_RECORD_BYTES).contains(&length)
        || offset.checked_add(length).is_none_or(|end| end > bytes)
    {
        return Ok(None);
    }
    file.seek(SeekFrom::Start(offset))
        .map_err(|e| DatasetError::io(path, e))?;
    let mut walker = Walker::new(BufReader::new(&mut *file), offset, offset + length);
    match walker.next() {
        Ok(Some(raw)) if raw.opcode == opcode => Ok(Some(raw)),
        Ok(_) | Err(WalkError::Torn(_)) => Ok(None),
        Err(WalkError::Io(e)) => Err(DatasetError::io(path, e)),
    }
}

/// The text of the attachment `index` points to.
fn read_attachment_at(
    file: &mut File,
    path: &Path,
    bytes: u64,
    index: &mcap::records::AttachmentIndex,
) -> Result<String, DatasetError> {
    let bad = |why: &str| {
        DatasetError::corrupt(path, format!("attachment index {:?}: {why}", index.name))
    };
    let raw = record_at(
        file,
        path,
        bytes,
        (index.offset, index.length),
        op::ATTACHMENT,
    )?
    .ok_or_else(|| bad("it does not point to an attachment record"))?;
    match mcap::parse_record(raw.opcode, raw.body()) {
        Ok(Record::Attachment { header, data, .. }) if header.name == index.name => {
            String::from_utf8(data.into_owned()).map_err(|_| bad("the URDF is not UTF-8"))
        }
        _ => Err(bad("it does not point to that attachment")),
    }
}

fn read_metadata_at(
    file: &mut File,
    path: &Path,
    bytes: u64,
    index: &mcap::records::MetadataIndex,
) -> Result<BTreeMap<String, String>, DatasetError> {
    let bad = || {
        DatasetError::corrupt(
            path,
            format!(
                "metadata index {:?} points outside a metadata record",
                index.name
            ),
        )
    };
    let raw = record_at(
        file,
        path,
        bytes,
        (index.offset, index.length),
        op::METADATA,
    )?
    .ok_or_else(bad)?;
    match mcap::parse_record(raw.opcode, raw.body()) {
        Ok(Record::Metadata(m)) if m.name == index.name => Ok(m.metadata),
        _ => Err(bad()),
    }
}

/// Scans an unfinished shard record by record. Everything after the last complete episode is a
/// torn tail and ignored; so is a tail that does not parse at all.
fn scan_linear(mut file: File, path: &Path, bytes: u64) -> Result<ScannedShard, DatasetError> {
    file.seek(SeekFrom::Start(MAGIC.len() as u64))
        .map_err(|e| DatasetError::io(path, e))?;
    let mut walker = Walker::new(BufReader::new(file), MAGIC.len() as u64, bytes);
    let mut shard = ScannedShard {
        path: path.to_owned(),
        finished: false,
        bytes,
        channels: HashMap::new(),
        episodes: Vec::new(),
        urdfs: HashMap::new(),
        torn_tail_bytes: 0,
        torn_at_creation: false,
    };
    let mut seen_header = false;
    let mut seen_dataset = false;
    // End of the last complete metadata record: the start of the next episode's data, and the
    // end of what is committed.
    let mut boundary = MAGIC.len() as u64;
    loop {
        let raw = match walker.next() {
            Ok(Some(raw)) => raw,
            Ok(None) | Err(WalkError::Torn(_)) => break,
            Err(WalkError::Io(e)) => return Err(DatasetError::io(path, e)),
        };
        let record = match mcap::parse_record(raw.opcode, raw.body()) {
            Ok(r) => r,
            Err(_) => break,
        };
        let end = raw.offset + raw.bytes.len() as u64;
        if opening_record(path, &record, &mut seen_header, &mut seen_dataset)? {
            boundary = end;
            continue;
        }
        match record {
            Record::Metadata(m) => {
                if m.name.starts_with(EPISODE_METADATA_PREFIX) {
                    let tags = parse_episode_tags(&m.name, &m.metadata)
                        .map_err(|r| DatasetError::corrupt(path, r))?;
                    shard.episodes.push(ScannedEpisode {
                        tags,
                        raw_tags: m.metadata,
                        data_start: boundary,
                        data_end: raw.offset,
                    });
                }
                boundary = end;
            }
            // A chunk that does not decompress is where the tail tore.
            Record::Chunk { .. } => match collect_channels(&raw.bytes, &mut shard.channels) {
                Ok(()) => {}
                Err(_) => break,
            },
            Record::Channel(c) => {
                shard.channels.insert(c.id, c.topic);
            }
            Record::Attachment { header, data, .. } => {
                if let (Some(name), Ok(text)) =
                    (urdf_embodiment(&header.name), std::str::from_utf8(&data))
                {
                    shard.urdfs.insert(name.to_owned(), text.to_owned());
                }
            }
            // The summary starts here: the writer died while finishing the shard.
            Record::DataEnd(_) | Record::Footer(_) => break,
            _ => {}
        }
    }
    if !seen_dataset {
        if shard.episodes.is_empty() {
            return Ok(torn_at_creation(path, bytes));
        }
        return Err(not_a_shard(path, "it has no `dataset` metadata record"));
    }
    shard.torn_tail_bytes = bytes.saturating_sub(boundary);
    Ok(shard)
}

/// The records every shard opens with, in order: the MCAP header, then the `dataset` metadata
/// record. `Ok(true)` if `record` is the next of them (checked); `Ok(false)` for a record after
/// the opening; an error if the opening is missing or wrong.
fn opening_record(
    path: &Path,
    record: &Record<'_>,
    seen_header: &mut bool,
    seen_dataset: &mut bool,
) -> Result<bool, DatasetError> {
    if !*seen_header {
        return match record {
            Record::Header(_) => {
                *seen_header = true;
                Ok(true)
            }
            _ => Err(not_a_shard(path, "it has no MCAP header record")),
        };
    }
    if !*seen_dataset {
        return match record {
            Record::Metadata(m) => {
                if m.name != DATASET_METADATA_NAME {
                    return Err(not_a_shard(
                        path,
                        "its first metadata record is not `dataset`",
                    ));
                }
                check_dataset_record(path, &m.metadata)?;
                *seen_dataset = true;
                Ok(true)
            }
            _ => Err(not_a_shard(path, "it has no `dataset` metadata record")),
        };
    }
    Ok(false)
}

fn collect_channels(chunk: &[u8], channels: &mut HashMap<u16, String>) -> Result<(), McapError> {
    for record in chunk_records(chunk)? {
        if let Record::Channel(c) = record {
            channels.insert(c.id, c.topic);
        }
    }
    Ok(())
}

/// The records inside a chunk record (`chunk` includes its opcode and length prefix).
///
/// The chunk is decompressed whole and its CRC checked before any record inside is parsed, and
/// every length is bounded: `mcap::read::ChunkReader` parses records while decompressing, so a
/// damaged chunk could make it allocate whatever a garbage length says.
fn chunk_records(chunk: &[u8]) -> Result<Vec<Record<'static>>, McapError> {
    let limit = usize::try_from(MAX_RECORD_BYTES).unwrap_or(usize::MAX);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
    let mut rest = chunk;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(n) => {
                let n = n.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { data, opcode } => {
                out.push(mcap::parse_record(opcode, data)?.into_owned());
            }
        }
    }
    Ok(out)
}

/// A message read back from a shard.
#[derive(Debug)]
pub(crate) struct RawMessage {
    pub(crate) topic: String,
    pub(crate) header: MessageHeader,
    pub(crate) data: Vec<u8>,
}

/// Every message in `[start, end)` of the shard, in file order.
pub(crate) fn read_messages(
    shard: &ScannedShard,
    start: u64,
    end: u64,
) -> Result<Vec<RawMessage>, DatasetError> {
    let path = shard.path.as_path();
    let corrupt = |reason: String| DatasetError::corrupt(path, reason);
    if start > end || end > shard.bytes {
        return Err(corrupt(format!(
            "episode data range {start}..{end} is outside the file"
        )));
    }
    let mut file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    file.seek(SeekFrom::Start(start))
        .map_err(|e| DatasetError::io(path, e))?;
    let mut walker = Walker::new(BufReader::new(file), start, end);
    let mut channels = shard.channels.clone();
    let mut out = Vec::new();
    loop {
        let raw = match walker.next() {
            Ok(Some(raw)) => raw,
            Ok(None) => break,
            Err(WalkError::Torn(reason)) => return Err(corrupt(reason)),
            Err(WalkError::Io(e)) => return Err(DatasetError::io(path, e)),
        };
        let record = mcap::parse_record(raw.opcode, raw.body())
            .map_err(|e| corrupt(format!("record at byte {}: {e}", raw.offset)))?;
        match record {
            Record::Chunk { .. } => {
                for inner in chunk_records(&raw.bytes).map_err(|e| DatasetError::mcap(path, e))? {
                    match inner {
                        Record::Channel(c) => {
                            channels.insert(c.id, c.topic);
                        }
                        Record::Message { header, data } => {
                            out.push(message(&channels, header, data.into_owned(), path)?);
                        }
                        _ => {}
                    }
                }
            }
            Record::Channel(c) => {
                channels.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                out.push(message(&channels, header, data.into_owned(), path)?);
            }
            _ => {}
        }
    }
    Ok(out)
}

fn message(
    channels: &HashMap<u16, String>,
    header: MessageHeader,
    data: Vec<u8>,
    path: &Path,
) -> Result<RawMessage, DatasetError> {
    let topic = channels.get(&header.channel_id).ok_or_else(|| {
        DatasetError::corrupt(
            path,
            format!("message on undefined channel {}", header.channel_id),
        )
    })?;
    Ok(RawMessage {
        topic: topic.clone(),
        header,
        data,
    })
}

/// Top-level records of a byte range, with their offsets. Lengths are checked against the range
/// before anything is allocated.
struct Walker<R: Read> {
    reader: R,
    pos: u64,
    end: u64,
}

struct RawRecord {
    offset: u64,
    opcode: u8,
    /// The whole record: opcode, length, body.
    bytes: Vec<u8>,
}

impl RawRecord {
    fn body(&self) -> &[u8] {
        self.bytes.get(RECORD_PREFIX as usize..).unwrap_or(&[])
    }
}

enum WalkError {
    /// The range ends inside a record, or a length points past it.
    Torn(String),
    Io(std::io::Error),
}

impl<R: Read> Walker<R> {
    fn new(reader: R, pos: u64, end: u64) -> Self {
        Walker { reader, pos, end }
    }

    fn next(&mut self) -> Result<Option<RawRecord>, WalkError> {
        let remaining = self.end.saturating_sub(self.pos);
        if remaining == 0 {
            return Ok(None);
        }
        if remaining < RECORD_PREFIX {
            return Err(WalkError::Torn(format!(
                "{remaining} stray bytes at byte {}",
                self.pos
            )));
        }
        let mut prefix = [0u8; 9];
        self.reader.read_exact(&mut prefix).map_err(WalkError::Io)?;
        let opcode = prefix[0];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&prefix[1..]);
        let len = u64::from_le_bytes(len_bytes);
        if len > remaining - RECORD_PREFIX || len > MAX_RECORD_BYTES {
            return Err(WalkError::Torn(format!(
                "record at byte {} claims {len} bytes, {} remain",
                self.pos,
                remaining - RECORD_PREFIX
            )));
        }
        let total = usize::try_from(RECORD_PREFIX + len)
            .map_err(|_| WalkError::Torn(format!("record at byte {} is too large", self.pos)))?;
        let mut bytes = vec![0u8; total];
        bytes[..prefix.len()].copy_from_slice(&prefix);
        self.reader
            .read_exact(&mut bytes[prefix.len()..])
            .map_err(WalkError::Io)?;
        let offset = self.pos;
        self.pos += RECORD_PREFIX + len;
        Ok(Some(RawRecord {
            offset,
            opcode,
            bytes,
        }))
    }
}

/// A piece of a damaged shard that recovery cannot keep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct LostRange {
    /// The episode it belonged to: from its metadata record, or from the first step record that
    /// could still be read; `None` if neither survived.
    pub(crate) episode_id: Option<String>,
    /// First byte.
    pub(crate) offset: u64,
    /// Length, bytes.
    pub(crate) bytes: u64,
    /// Why it is lost.
    pub(crate) reason: String,
}

/// What [`salvage`] found.
#[derive(Debug)]
pub(crate) struct Salvaged {
    /// The shard with every episode whose records are all intact (data not yet hash-checked).
    pub(crate) shard: ScannedShard,
    /// What cannot be kept, in file order.
    pub(crate) lost: Vec<LostRange>,
}

/// Reads a shard record by record like an unfinished one, whether or not it has a footer, and
/// does not stop at damage it can step over: a chunk whose CRC fails or that does not
/// decompress, or a record that does not parse, costs the episode it belongs to; the scan goes
/// on with the next record (record lengths are still checked against the file). It stops where
/// a length points past the end (a torn tail) or at the summary. Channel records are taken from
/// the summary too when the footer is readable, so that a damaged first chunk does not orphan
/// the channels of later episodes.
pub(crate) fn salvage(path: &Path) -> Result<Salvaged, DatasetError> {
    let mut file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let bytes = file
        .metadata()
        .map_err(|e| DatasetError::io(path, e))?
        .len();
    let mut head = [0u8; 8];
    let head_len = read_up_to(&mut file, &mut head).map_err(|e| DatasetError::io(path, e))?;
    if head[..head_len] != MAGIC[..head_len] {
        return Err(not_a_shard(
            path,
            "the file does not start with the MCAP magic",
        ));
    }
    let mut shard = torn_at_creation(path, bytes);
    shard.torn_at_creation = false;
    shard.torn_tail_bytes = 0;
    if head_len < MAGIC.len() {
        shard.torn_at_creation = true;
        return Ok(Salvaged {
            shard,
            lost: Vec::new(),
        });
    }
    // Channels from the summary, if there is a readable one (damage there is not fatal).
    if ends_with_magic(&mut file, bytes).unwrap_or(false)
        && let Ok(Some(summary)) = read_summary(&mut file, bytes, path)
    {
        shard.finished = true;
        for (id, c) in &summary.channels {
            shard.channels.insert(*id, c.topic.clone());
        }
    }
    file.seek(SeekFrom::Start(MAGIC.len() as u64))
        .map_err(|e| DatasetError::io(path, e))?;
    let mut walker = Walker::new(BufReader::new(file), MAGIC.len() as u64, bytes);
    let mut lost = Vec::new();
    let mut seen_header = false;
    let mut seen_dataset = false;
    let mut boundary = MAGIC.len() as u64;
    // Damage in the current episode's data, and the episode id its step records name.
    let mut damage: Option<String> = None;
    let mut named: Option<String> = None;
    let stop_at = loop {
        let raw = match walker.next() {
            Ok(Some(raw)) => raw,
            Ok(None) => break (walker.pos, None),
            Err(WalkError::Torn(reason)) => break (walker.pos, Some(reason)),
            Err(WalkError::Io(e)) => return Err(DatasetError::io(path, e)),
        };
        let end = raw.offset + raw.bytes.len() as u64;
        let record = match mcap::parse_record(raw.opcode, raw.body()) {
            Ok(r) => r,
            Err(e) => {
                let reason = format!("record at byte {} does not parse: {e}", raw.offset);
                if raw.opcode == op::METADATA && seen_dataset {
                    // A damaged metadata record: its episode ends here, unnamed unless its steps
                    // say who it was.
                    lost.push(LostRange {
                        episode_id: named.take(),
                        offset: boundary,
                        bytes: end - boundary,
                        reason,
                    });
                    boundary = end;
                    damage = None;
                } else if !seen_dataset {
                    return Err(not_a_shard(path, "its opening records are damaged"));
                } else {
                    damage.get_or_insert(reason);
                }
                continue;
            }
        };
        if opening_record(path, &record, &mut seen_header, &mut seen_dataset)? {
            boundary = end;
            continue;
        }
        match record {
            Record::Metadata(m) => {
                if m.name.starts_with(EPISODE_METADATA_PREFIX) {
                    let id = m
                        .name
                        .strip_prefix(EPISODE_METADATA_PREFIX)
                        .unwrap_or_default()
                        .to_owned();
                    match (parse_episode_tags(&m.name, &m.metadata), damage.take()) {
                        (Ok(tags), None) => shard.episodes.push(ScannedEpisode {
                            tags,
                            raw_tags: m.metadata,
                            data_start: boundary,
                            data_end: raw.offset,
                        }),
                        (_, Some(reason)) | (Err(reason), None) => lost.push(LostRange {
                            episode_id: Some(id),
                            offset: boundary,
                            bytes: end - boundary,
                            reason,
                        }),
                    }
                    named = None;
                }
                boundary = end;
            }
            Record::Chunk { .. } => match chunk_records(&raw.bytes) {
                Ok(records) => {
                    for inner in records {
                        match inner {
                            Record::Channel(c) => {
                                shard.channels.insert(c.id, c.topic);
                            }
                            Record::Message { header, data } if named.is_none() => {
                                named = step_episode_id(&shard.channels, &header, &data);
                            }
                            _ => {}
                        }
                    }
                }
                Err(e) => {
                    damage.get_or_insert(format!("chunk at byte {} is damaged: {e}", raw.offset));
                }
            },
            Record::Channel(c) => {
                shard.channels.insert(c.id, c.topic);
            }
            Record::DataEnd(_) | Record::Footer(_) => break (raw.offset, None),
            _ => {}
        }
    };
    if !seen_dataset {
        shard.torn_at_creation = true;
        return Ok(Salvaged { shard, lost });
    }
    let (stop, torn) = stop_at;
    // What follows the last episode record: data of a commit that never returned, and from
    // `stop` on, whatever the scan could not step over.
    let tail_end = if torn.is_some() { bytes } else { stop };
    if tail_end > boundary {
        lost.push(LostRange {
            episode_id: named,
            offset: boundary,
            bytes: tail_end - boundary,
            reason: match torn {
                Some(reason) => format!("torn tail: {reason}"),
                None => "data after the last episode record (a commit that never returned)".into(),
            },
        });
    }
    shard.torn_tail_bytes = tail_end.saturating_sub(boundary);
    Ok(Salvaged { shard, lost })
}

/// The `episode_id` of a step record, if `header` is one and its JSON still parses.
fn step_episode_id(
    channels: &HashMap<u16, String>,
    header: &MessageHeader,
    data: &[u8],
) -> Option<String> {
    if channels.get(&header.channel_id).map(String::as_str) != Some(crate::layout::STEP_TOPIC) {
        return None;
    }
    #[derive(serde::Deserialize)]
    struct Id {
        episode_id: String,
    }
    serde_json::from_slice::<Id>(data)
        .ok()
        .map(|i| i.episode_id)
}
