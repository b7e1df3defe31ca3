//! The worker's durable spool: a directory holding every finished episode from the moment it is
//! recorded until the archiver confirms it, so that neither an archiver outage nor a worker
//! crash (`kill -9`, power loss) loses an episode.
//!
//! Each episode is one file, `NNNNNNNNNNNNNNNNNNNN.episode` (a 20-digit sequence number, so the
//! names sort in the order the episodes were spooled), holding exactly the wire encoding of
//! `Message::EpisodeRecord` (`corral_wire::encode`): the bytes the uploader sends. A file is
//! written under a temporary name (`….episode.tmp`), fsynced, renamed, and the directory fsynced
//! before the episode counts as spooled; only then is it queued for upload. It is deleted once
//! the archiver answers `Committed` or `AlreadyCommitted`, and moved to `rejected/` (next to a
//! `….reason.txt`) when the archiver refuses it for good. It is never deleted otherwise.
//!
//! On start, [`Spool::open`] lists the spooled episodes, oldest first, for re-delivery. A file
//! that cannot be an episode — a `.tmp` left by a crash mid-write, or a file that does not decode
//! — is moved to `corrupt/` with a warning; nothing in the spool can make the worker panic.
//!
//! Removal is not fsynced: if a deletion is lost in a crash, the episode is sent again after the
//! restart and the archiver answers `AlreadyCommitted` (commits are idempotent by episode id and
//! content hash), so at worst one extra round trip.
//!
//! One worker per spool directory: two workers sharing one would deliver each other's episodes
//! (harmlessly, by idempotency) but also delete each other's files. Nothing enforces this.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use corral_wire::Message;
use corral_wire::record::EpisodeMeta;

use crate::WorkerError;

/// Extension of a spooled episode.
pub const SPOOL_EXTENSION: &str = "episode";
/// Suffix of a spool file being written.
const TMP_SUFFIX: &str = ".episode.tmp";
/// Subdirectory of episodes the archiver refused for good.
pub const REJECTED_DIR: &str = "rejected";
/// Subdirectory of files found in the spool that are not whole episodes.
pub const CORRUPT_DIR: &str = "corrupt";

/// Where the worker spools finished episodes, and how much it may hold.
///
/// When the spool holds `max_episodes` episodes or `max_bytes` bytes, the next finished episode
/// waits (in memory, at most one per session plus one being written) until the archiver has
/// committed enough to make room, and the session that finished it waits before starting its
/// next episode: backpressure, never loss. An episode larger than `max_bytes` on its own waits
/// for an empty spool and is then spooled anyway.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpoolConfig {
    /// This worker's spool directory (created if missing). `None`: a fresh temporary directory,
    /// removed when the worker stops with nothing left in it — durable against an archiver
    /// outage, not against a worker restart. `corral worker` always sets one.
    pub dir: Option<PathBuf>,
    /// Most bytes of spooled episodes (their encoded size). Default 8 GiB.
    pub max_bytes: u64,
    /// Most spooled episodes. Default [`crate::UPLOAD_QUEUE_EPISODES`] (64).
    pub max_episodes: u32,
}

impl Default for SpoolConfig {
    fn default() -> Self {
        SpoolConfig {
            dir: None,
            max_bytes: 8 << 30,
            max_episodes: crate::UPLOAD_QUEUE_EPISODES as u32,
        }
    }
}

/// One spooled episode.
#[derive(Debug, Clone)]
pub(crate) struct Spooled {
    /// Its file.
    pub(crate) path: PathBuf,
    /// Its tags (for logs and the coordinator's report).
    pub(crate) meta: EpisodeMeta,
    /// Size of the file, bytes.
    pub(crate) bytes: u64,
}

/// A file moved aside to `corrupt/` when the spool was opened.
#[derive(Debug, Clone)]
pub(crate) struct SetAside {
    /// Where it is now.
    pub(crate) path: PathBuf,
    /// Why it is not an episode.
    pub(crate) reason: String,
}

/// What [`Spool::open`] found.
#[derive(Debug, Default)]
pub(crate) struct Recovered {
    /// Spooled episodes, oldest first.
    pub(crate) episodes: Vec<Spooled>,
    /// Files moved to `corrupt/`.
    pub(crate) set_aside: Vec<SetAside>,
}

/// A spool directory. Blocking `std::fs` I/O: call it from a blocking thread in async code.
#[derive(Debug)]
pub(crate) struct Spool {
    dir: PathBuf,
    next_seq: AtomicU64,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> WorkerError + '_ {
    move |source| WorkerError::Spool {
        path: path.to_owned(),
        source,
    }
}

/// The sequence number of a spool file name (`…/00000000000000000042.episode` → 42), also for
/// the temporary, rejected and reason files.
fn seq_of(name: &str) -> Option<u64> {
    let digits = name.split('.').next()?;
    if digits.len() != 20 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

fn file_name(seq: u64) -> String {
    format!("{seq:020}.{SPOOL_EXTENSION}")
}

/// fsyncs a directory, so that a rename or a new file in it survives a crash.
fn sync_dir(dir: &Path) -> Result<(), WorkerError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_err(dir))
}

impl Spool {
    /// Opens (creating if needed) the spool in `dir`: lists the spooled episodes, oldest first,
    /// and moves files that are not whole episodes to `corrupt/`.
    pub(crate) fn open(dir: &Path) -> Result<(Spool, Recovered), WorkerError> {
        fs::create_dir_all(dir).map_err(io_err(dir))?;
        let mut max_seq: Option<u64> = None;
        for sub in [REJECTED_DIR, CORRUPT_DIR] {
            let path = dir.join(sub);
            if let Ok(entries) = fs::read_dir(&path) {
                for entry in entries.flatten() {
                    if let Some(seq) = entry.file_name().to_str().and_then(seq_of) {
                        max_seq = max_seq.max(Some(seq));
                    }
                }
            }
        }
        let mut found: Vec<(u64, PathBuf, bool)> = Vec::new();
        for entry in fs::read_dir(dir).map_err(io_err(dir))? {
            let entry = entry.map_err(io_err(dir))?;
            let path = entry.path();
            let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
                continue;
            };
            if !entry.file_type().map_err(io_err(&path))?.is_file() {
                continue;
            }
            let Some(seq) = seq_of(&name) else { continue };
            let tmp = name.ends_with(TMP_SUFFIX);
            if !tmp && name != file_name(seq) {
                continue;
            }
            max_seq = max_seq.max(Some(seq));
            found.push((seq, path, tmp));
        }
        found.sort_by_key(|(seq, _, tmp)| (*seq, *tmp));
        let spool = Spool {
            dir: dir.to_owned(),
            next_seq: AtomicU64::new(max_seq.map_or(0, |s| s.saturating_add(1))),
        };
        let mut recovered = Recovered::default();
        for (_, path, tmp) in found {
            let verdict = if tmp {
                Err("incomplete write: the worker stopped while spooling it".to_owned())
            } else {
                fs::read(&path)
                    .map_err(|e| format!("cannot be read: {e}"))
                    .and_then(|bytes| match corral_wire::decode(&bytes) {
                        Ok(Message::SignedEpisode(episode)) => Ok(Spooled {
                            path: path.clone(),
                            meta: episode.record.meta,
                            bytes: bytes.len() as u64,
                        }),
                        Ok(other) => Err(format!("holds a {}, not an episode", other.kind())),
                        Err(e) => Err(format!("does not decode: {e}")),
                    })
            };
            match verdict {
                Ok(spooled) => recovered.episodes.push(spooled),
                Err(reason) => {
                    let moved = spool.move_to(&path, CORRUPT_DIR)?;
                    recovered.set_aside.push(SetAside {
                        path: moved,
                        reason,
                    });
                }
            }
        }
        Ok((spool, recovered))
    }

    /// The spool directory.
    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes one encoded `Message::EpisodeRecord` durably: temporary file, fsync, rename,
    /// directory fsync. Returns the spooled file.
    pub(crate) fn write(&self, bytes: &[u8]) -> Result<PathBuf, WorkerError> {
        let seq = self.next_seq.fetch_add(1, Ordering::Relaxed);
        let path = self.dir.join(file_name(seq));
        let tmp = self.dir.join(format!("{seq:020}{TMP_SUFFIX}"));
        let result = (|| {
            let mut file = OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&tmp)
                .map_err(io_err(&tmp))?;
            file.write_all(bytes).map_err(io_err(&tmp))?;
            file.sync_all().map_err(io_err(&tmp))?;
            drop(file);
            fs::rename(&tmp, &path).map_err(io_err(&path))?;
            sync_dir(&self.dir)
        })();
        if result.is_err() {
            // Best effort: a leftover would be set aside at the next start anyway.
            let _ = fs::remove_file(&tmp);
        }
        result.map(|()| path)
    }

    /// Reads a spooled file back (the bytes to send).
    pub(crate) fn read(&self, path: &Path) -> Result<Vec<u8>, WorkerError> {
        fs::read(path).map_err(io_err(path))
    }

    /// Deletes a delivered episode.
    pub(crate) fn remove(&self, path: &Path) -> Result<(), WorkerError> {
        match fs::remove_file(path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_err(path)(e)),
            _ => Ok(()),
        }
    }

    /// Moves an episode the archiver refused for good to `rejected/`, with the reason next to
    /// it in `….reason.txt`. Returns its new path.
    pub(crate) fn reject(&self, path: &Path, reason: &str) -> Result<PathBuf, WorkerError> {
        let moved = self.move_to(path, REJECTED_DIR)?;
        let note = moved.with_extension("reason.txt");
        let mut file = File::create(&note).map_err(io_err(&note))?;
        file.write_all(reason.as_bytes())
            .and_then(|()| file.write_all(b"\n"))
            .and_then(|()| file.sync_all())
            .map_err(io_err(&note))?;
        if let Some(parent) = moved.parent() {
            sync_dir(parent)?;
        }
        Ok(moved)
    }

    /// Spooled episodes now in the directory (not counting `rejected/` and `corrupt/`).
    pub(crate) fn pending(&self) -> Result<usize, WorkerError> {
        let mut n = 0;
        for entry in fs::read_dir(&self.dir).map_err(io_err(&self.dir))? {
            let entry = entry.map_err(io_err(&self.dir))?;
            if entry
                .file_name()
                .to_str()
                .is_some_and(|name| seq_of(name).is_some_and(|seq| name == file_name(seq)))
            {
                n += 1;
            }
        }
        Ok(n)
    }

    /// Moves `path` into the subdirectory `sub`, keeping its name (suffixed if taken), and
    /// fsyncs both directories.
    fn move_to(&self, path: &Path, sub: &str) -> Result<PathBuf, WorkerError> {
        let target_dir = self.dir.join(sub);
        fs::create_dir_all(&target_dir).map_err(io_err(&target_dir))?;
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("unnamed")
            .to_owned();
        let mut target = target_dir.join(&name);
        let mut k = 1;
        while target.exists() {
            target = target_dir.join(format!("{name}.{k}"));
            k += 1;
        }
        fs::rename(path, &target).map_err(io_err(path))?;
        sync_dir(&target_dir)?;
        sync_dir(&self.dir)?;
        Ok(target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
    use corral_wire::worker_to_archiver::EpisodeRecord;

    fn record(id: &str) -> EpisodeRecord {
        EpisodeRecord {
            meta: EpisodeMeta {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                operator_id: "alice".into(),
                proficiency: String::new(),
                embodiment: "pendulum".into(),
                instruction: "Swing up".into(),
                control_rate_hz: 20.0,
                seed: 1,
                success: false,
                outcome: EpisodeOutcome::Truncated,
                length: 0,
                started_at_ns: 1,
                ended_at_ns: 2,
                session_id: "s1".into(),
                worker_id: "w1".into(),
                software_version: corral_wire::SOFTWARE_VERSION.into(),
                joint_names: vec!["hinge".into()],
                action_space: ActionSpace {
                    kind: ActionKind::JointEfforts,
                    low: vec![-1.0],
                    high: vec![1.0],
                    names: vec!["hinge".into()],
                },
                env_config: String::new(),
                lockstep: true,
            },
            steps: Vec::new(),
        }
    }

    fn encoded(id: &str) -> Vec<u8> {
        crate::testing::spooled_frame(record(id))
    }

    fn ids(recovered: &Recovered) -> Vec<String> {
        recovered
            .episodes
            .iter()
            .map(|s| s.meta.episode_id.clone())
            .collect()
    }

    #[test]
    fn write_list_remove() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("spool");
        let (spool, recovered) = Spool::open(&dir).unwrap();
        assert!(recovered.episodes.is_empty() && recovered.set_aside.is_empty());
        let a = spool.write(&encoded("s1-e000")).unwrap();
        let b = spool.write(&encoded("s1-e001")).unwrap();
        assert_eq!(spool.pending().unwrap(), 2);
        assert_eq!(spool.read(&a).unwrap(), encoded("s1-e000"));
        // No temporary file is left behind.
        let names: Vec<String> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert!(names.iter().all(|n| n.ends_with(".episode")), "{names:?}");
        spool.remove(&a).unwrap();
        spool.remove(&a).unwrap(); // removing twice is fine
        assert_eq!(spool.pending().unwrap(), 1);
        assert!(b.exists() && !a.exists());
    }

    #[test]
    fn restart_requeues_in_spool_order_and_continues_the_numbering() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("spool");
        let (spool, _) = Spool::open(&dir).unwrap();
        // Ids chosen so that their alphabetical order differs from the spool order.
        for id in ["s9-e000", "s1-e000", "s5-e002", "s5-e001"] {
            spool.write(&encoded(id)).unwrap();
        }
        drop(spool);
        let (spool, recovered) = Spool::open(&dir).unwrap();
        assert_eq!(
            ids(&recovered),
            ["s9-e000", "s1-e000", "s5-e002", "s5-e001"]
        );
        assert_eq!(recovered.episodes[0].bytes, encoded("s9-e000").len() as u64);
        // New episodes go after the recovered ones.
        spool.write(&encoded("s2-e000")).unwrap();
        spool.remove(&recovered.episodes[0].path).unwrap();
        drop(spool);
        let (_, recovered) = Spool::open(&dir).unwrap();
        assert_eq!(
            ids(&recovered),
            ["s1-e000", "s5-e002", "s5-e001", "s2-e000"]
        );
    }

    #[test]
    fn torn_and_corrupt_files_are_moved_aside_not_fatal() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("spool");
        let (spool, _) = Spool::open(&dir).unwrap();
        spool.write(&encoded("s1-e000")).unwrap();
        let good = encoded("s1-e001");
        // A crash mid-write leaves a temporary file with part of an episode.
        fs::write(
            dir.join("00000000000000000007.episode.tmp"),
            &good[..good.len() / 2],
        )
        .unwrap();
        // A renamed file that is cut short, one that is garbage, one that is another message.
        fs::write(dir.join("00000000000000000008.episode"), &good[..10]).unwrap();
        fs::write(
            dir.join("00000000000000000009.episode"),
            b"\xff\xff garbage",
        )
        .unwrap();
        fs::write(
            dir.join("00000000000000000010.episode"),
            corral_wire::encode(&Message::Ack).unwrap(),
        )
        .unwrap();
        // Files that are not the spool's are left alone.
        fs::write(dir.join("notes.txt"), b"hello").unwrap();
        drop(spool);
        let (spool, recovered) = Spool::open(&dir).unwrap();
        assert_eq!(ids(&recovered), ["s1-e000"]);
        assert_eq!(recovered.set_aside.len(), 4, "{:?}", recovered.set_aside);
        for s in &recovered.set_aside {
            assert!(s.path.starts_with(dir.join(CORRUPT_DIR)), "{:?}", s.path);
            assert!(s.path.exists());
        }
        assert!(
            recovered
                .set_aside
                .iter()
                .any(|s| s.reason.contains("incomplete write"))
        );
        assert!(dir.join("notes.txt").exists());
        assert_eq!(spool.pending().unwrap(), 1);
        // Numbering continues past the files set aside, so nothing is overwritten.
        let next = spool.write(&encoded("s1-e002")).unwrap();
        assert_eq!(next, dir.join("00000000000000000011.episode"));
    }

    #[test]
    fn rejected_episodes_are_kept_with_their_reason() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("spool");
        let (spool, _) = Spool::open(&dir).unwrap();
        let path = spool.write(&encoded("s1-e000")).unwrap();
        let moved = spool.reject(&path, "malformed episode s1-e000").unwrap();
        assert!(!path.exists());
        assert_eq!(fs::read(&moved).unwrap(), encoded("s1-e000"));
        let reason = fs::read_to_string(moved.with_extension("reason.txt")).unwrap();
        assert!(reason.contains("malformed episode"), "{reason}");
        assert_eq!(spool.pending().unwrap(), 0);
        // Not re-delivered after a restart.
        drop(spool);
        let (_, recovered) = Spool::open(&dir).unwrap();
        assert!(recovered.episodes.is_empty() && recovered.set_aside.is_empty());
    }
}
