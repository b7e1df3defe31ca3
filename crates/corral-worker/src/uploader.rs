//! Delivers finished episodes to the archiver, acknowledged, then reports them to the
//! coordinator.
//!
//! Path of an episode: the session hands it over (a queue of [`HANDOFF_QUEUE`]); the spooler
//! waits for room in the spool ([`crate::SpoolConfig`] bounds it), writes it durably
//! ([`crate::spool`]) and only then queues it for delivery; the deliverer sends spooled episodes
//! one at a time, oldest first, retrying until the archiver answers. `Committed` or
//! `AlreadyCommitted` with a receipt the trusted archiver signed (the archiver key comes in the
//! coordinator's signed grants) deletes the file and frees its room — also when the receipt
//! says the episode is in quarantine (durable, never counted); such a reply without a valid
//! receipt is retried, so a queryable that impersonates the archiver cannot make an episode
//! vanish. The query goes to every archiver queryable, and a valid receipt wins over any other
//! reply. `Refused` (permanent) moves it to `rejected/` (kept); anything else (no archiver,
//! `Failed`, a timeout) is retried with backoff, forever — the file stays. Episodes found in the
//! spool at start are delivered first. The coordinator hears of an episode only after the
//! archiver answered, with the receipt.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use corral_bus::{Bus, keys};
use corral_wire::Message;
use corral_wire::auth::{Key32, SigningKey};
use corral_wire::provenance::{EpisodeStatement, KeyRotation, Signed, WorkerKeyList};
use corral_wire::record::EpisodeMeta;
use corral_wire::worker_to_archiver::{CommitReply, EpisodeRecord, SignedEpisode};
use corral_wire::worker_to_coordinator::EpisodeReport;
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};

use crate::WorkerError;
use crate::spool::{Spool, SpoolConfig};

/// Finished episodes handed from the sessions to the spooler. When full, the session waits
/// (nothing dropped); the spool's own bounds are what make it fill.
pub(crate) const HANDOFF_QUEUE: usize = 1;

/// Counts shared by the sessions (which queue episodes) and the uploader (which delivers them),
/// readable even if the uploader is stopped mid-retry.
#[derive(Debug, Default)]
pub(crate) struct UploadStats {
    pub queued: AtomicU32,
    /// Found in the spool at start.
    pub recovered: AtomicU32,
    pub committed: AtomicU32,
    pub refused: AtomicU32,
}

impl UploadStats {
    /// Queued or recovered, but neither committed nor refused.
    pub(crate) fn undelivered(&self) -> u32 {
        let q = self.queued.load(Ordering::Relaxed) + self.recovered.load(Ordering::Relaxed);
        q.saturating_sub(
            self.committed.load(Ordering::Relaxed) + self.refused.load(Ordering::Relaxed),
        )
    }
}

/// An open spool, with what it held at start.
#[derive(Debug)]
pub(crate) struct OpenSpool {
    pub(crate) spool: Arc<Spool>,
    /// The directory is a temporary one made for this run.
    pub(crate) temporary: bool,
    config: SpoolConfig,
    recovered: Vec<crate::spool::Spooled>,
}

/// Opens the worker's spool (a fresh temporary directory if none is configured), setting aside
/// what cannot be read.
pub(crate) async fn open_spool(
    config: &SpoolConfig,
    worker_id: &str,
) -> Result<OpenSpool, WorkerError> {
    let (dir, temporary) = match &config.dir {
        Some(dir) => (dir.clone(), false),
        None => (
            std::env::temp_dir().join(format!(
                "corral-spool-{worker_id}-{}-{}",
                std::process::id(),
                corral_wire::unix_now_ns()
            )),
            true,
        ),
    };
    let opened = tokio::task::spawn_blocking(move || Spool::open(&dir))
        .await
        .map_err(|e| WorkerError::Task(format!("spool: {e}")))??;
    let (spool, recovered) = opened;
    for aside in &recovered.set_aside {
        tracing::warn!(file = %aside.path.display(), reason = %aside.reason, "spool file is not a whole episode; moved aside");
    }
    if !recovered.episodes.is_empty() {
        tracing::info!(
            dir = %spool.dir().display(),
            episodes = recovered.episodes.len(),
            "re-queueing episodes found in the spool"
        );
    }
    Ok(OpenSpool {
        spool: Arc::new(spool),
        temporary,
        config: config.clone(),
        recovered: recovered.episodes,
    })
}

/// Called once the uploader has stopped: logs what stays in the spool, and removes a temporary
/// spool that holds nothing.
pub(crate) async fn close_spool(spool: Arc<Spool>, temporary: bool) {
    let result = tokio::task::spawn_blocking(move || {
        let pending = spool.pending()?;
        let dir = spool.dir().to_owned();
        let leftovers = std::fs::read_dir(&dir)
            .map(|entries| entries.count())
            .unwrap_or(0);
        if temporary && leftovers == 0 {
            std::fs::remove_dir(&dir).map_err(|source| WorkerError::Spool {
                path: dir.clone(),
                source,
            })?;
        }
        Ok::<_, WorkerError>((pending, dir, leftovers))
    })
    .await;
    match result {
        Ok(Ok((0, _, _))) => {}
        Ok(Ok((pending, dir, _))) if temporary => tracing::warn!(
            episodes = pending,
            dir = %dir.display(),
            "undelivered episodes stay in this temporary spool; configure a spool directory to have them delivered at the next start"
        ),
        Ok(Ok((pending, dir, _))) => tracing::info!(
            episodes = pending,
            dir = %dir.display(),
            "undelivered episodes stay in the spool; they are delivered at the next start"
        ),
        Ok(Err(e)) => tracing::warn!(error = %e, "cannot inspect the spool"),
        Err(e) => tracing::warn!(error = %e, "spool task failed"),
    }
}

/// One episode ready for delivery, holding its share of the spool's room until delivered.
struct Entry {
    meta: EpisodeMeta,
    /// Its spool file; `None` if it could not be spooled (then `bytes` holds it, in memory).
    path: Option<PathBuf>,
    bytes: Option<Vec<u8>>,
    _room: Option<(OwnedSemaphorePermit, OwnedSemaphorePermit)>,
}

/// Room in the spool: one semaphore counts episodes, one KiB.
#[derive(Clone)]
struct Room {
    episodes: Arc<Semaphore>,
    kib: Arc<Semaphore>,
    max_kib: u32,
}

impl Room {
    fn new(config: &SpoolConfig) -> Room {
        let max_episodes = (config.max_episodes.max(1) as usize).min(Semaphore::MAX_PERMITS);
        let max_kib = u32::try_from((config.max_bytes / 1024).max(1)).unwrap_or(u32::MAX);
        let max_kib = max_kib.min(u32::try_from(Semaphore::MAX_PERMITS).unwrap_or(u32::MAX));
        Room {
            episodes: Arc::new(Semaphore::new(max_episodes)),
            kib: Arc::new(Semaphore::new(max_kib as usize)),
            max_kib,
        }
    }

    fn kib_of(&self, bytes: u64) -> u32 {
        u32::try_from(bytes.div_ceil(1024))
            .unwrap_or(u32::MAX)
            .clamp(1, self.max_kib)
    }
}

/// A finished episode handed from its session to the spooler; `spooled` fires once the episode
/// is durable in the spool (or, if the spool cannot be written, queued from memory).
pub(crate) struct Handoff {
    pub(crate) record: EpisodeRecord,
    /// The episode's index in its session.
    pub(crate) index: u32,
    /// What the session's statements cite.
    pub(crate) provenance: Arc<SessionProvenance>,
    pub(crate) spooled: tokio::sync::oneshot::Sender<()>,
}

/// What a session's episode statements cite, from its `OpenSession`.
#[derive(Debug)]
pub(crate) struct SessionProvenance {
    pub(crate) grant: corral_wire::auth::SignedGrant,
    pub(crate) worker_keys: Signed<WorkerKeyList>,
    pub(crate) coordinator_rotations: Vec<Signed<KeyRotation>>,
}

impl SessionProvenance {
    pub(crate) fn of(open: &corral_wire::coordinator_to_worker::OpenSession) -> SessionProvenance {
        SessionProvenance {
            grant: open.grant.clone(),
            worker_keys: open.worker_keys.clone(),
            coordinator_rotations: open.coordinator_rotations.clone(),
        }
    }
}

pub(crate) async fn run(
    bus: Bus,
    handoff: mpsc::Receiver<Handoff>,
    commit_timeout: Duration,
    stats: Arc<UploadStats>,
    open: OpenSpool,
    archiver: tokio::sync::watch::Receiver<Option<Key32>>,
    key: SigningKey,
) {
    let OpenSpool {
        spool,
        config,
        recovered,
        ..
    } = open;
    let room = Room::new(&config);
    // Every live entry holds a permit, so this queue never holds more than the spool's room
    // (plus what was found at start); sends to it do not wait.
    let (ready_tx, ready_rx) = mpsc::channel::<Entry>(room_capacity(&config) + recovered.len());
    let mut over_room = 0usize;
    for s in recovered {
        let permits = room
            .episodes
            .clone()
            .try_acquire_owned()
            .ok()
            .and_then(|e| {
                room.kib
                    .clone()
                    .try_acquire_many_owned(room.kib_of(s.bytes))
                    .ok()
                    .map(|k| (e, k))
            });
        if permits.is_none() {
            over_room += 1;
        }
        stats.recovered.fetch_add(1, Ordering::Relaxed);
        // Capacity covers every recovered entry.
        let _ = ready_tx.try_send(Entry {
            meta: s.meta,
            path: Some(s.path),
            bytes: None,
            _room: permits,
        });
    }
    if over_room > 0 {
        tracing::warn!(
            episodes = over_room,
            "the spool holds more than its configured room; new episodes wait until it drains"
        );
    }
    let spooler = tokio::spawn(spool_episodes(handoff, spool.clone(), room, ready_tx, key));
    deliver(bus, ready_rx, commit_timeout, stats, spool, archiver).await;
    if let Err(e) = spooler.await {
        tracing::warn!(error = %e, "spooler task failed");
    }
}

fn room_capacity(config: &SpoolConfig) -> usize {
    (config.max_episodes.max(1) as usize).min(1 << 16)
}

/// Takes finished episodes from the sessions, waits for room, spools them, queues them.
async fn spool_episodes(
    mut handoff: mpsc::Receiver<Handoff>,
    spool: Arc<Spool>,
    room: Room,
    ready: mpsc::Sender<Entry>,
    key: SigningKey,
) {
    loop {
        // Room for one more episode first: while there is none, the handoff queue fills and
        // the sessions wait.
        let Ok(episode_permit) = room.episodes.clone().acquire_owned().await else {
            return;
        };
        let Some(Handoff {
            record,
            index,
            provenance,
            spooled,
        }) = handoff.recv().await
        else {
            return;
        };
        let meta = record.meta.clone();
        // The worker's signed statement travels (and is spooled) with the episode.
        let sign = |content_hash| {
            key.sign_statement(EpisodeStatement {
                episode_id: meta.episode_id.clone(),
                episode_index: index,
                worker_id: provenance.grant.grant.worker_id.clone(),
                content_hash,
                grant: provenance.grant.clone(),
                signed_at_ns: corral_wire::unix_now_ns(),
            })
        };
        let framed = corral_wire::encode(&Message::EpisodeRecord(Box::new(record)))
            .map_err(|e| e.to_string())
            .and_then(|frame| {
                SignedEpisode::frame(
                    frame,
                    sign,
                    &provenance.worker_keys,
                    &provenance.coordinator_rotations,
                )
                .map_err(|e| e.to_string())
            });
        let bytes = match framed {
            Ok(b) => b,
            Err(e) => {
                // Only an episode past the protocol's size limit; the archiver could not take
                // it either.
                tracing::error!(episode = %meta.episode_id, error = %e, "episode cannot be encoded; dropped");
                continue;
            }
        };
        let Ok(kib_permit) = room
            .kib
            .clone()
            .acquire_many_owned(room.kib_of(bytes.len() as u64))
            .await
        else {
            return;
        };
        let writer = spool.clone();
        let written = tokio::task::spawn_blocking(move || {
            let result = writer.write(&bytes);
            (result, bytes)
        })
        .await;
        let entry = match written {
            Ok((Ok(path), _)) => {
                tracing::info!(episode = %meta.episode_id, file = %path.display(), "episode spooled");
                Entry {
                    meta,
                    path: Some(path),
                    bytes: None,
                    _room: Some((episode_permit, kib_permit)),
                }
            }
            Ok((Err(e), bytes)) => {
                // Disk full or unwritable: deliver from memory rather than stop collecting.
                tracing::error!(episode = %meta.episode_id, error = %e, "cannot spool the episode; delivering it from memory (lost if the worker dies first)");
                Entry {
                    meta,
                    path: None,
                    bytes: Some(bytes),
                    _room: Some((episode_permit, kib_permit)),
                }
            }
            Err(e) => {
                tracing::error!(episode = %meta.episode_id, error = %e, "spool task failed; episode lost");
                continue;
            }
        };
        // The session may have gone (shutdown); the episode is spooled either way.
        let _ = spooled.send(());
        if ready.send(entry).await.is_err() {
            return;
        }
    }
}

/// What the archiver said, reduced to what the deliverer does next.
enum Verdict {
    Stored,
    /// Durable in the dataset, in quarantine: not counted.
    Quarantined(String),
    Refused(String),
    Retry,
}

/// Whether a commit reply may release the episode `id`: a `Committed` or `AlreadyCommitted`
/// only with a receipt for it that the trusted archiver signed. Any other reply (`Failed`,
/// `Refused`, a bad receipt) is taken only when no reply proves itself, so an impostor's
/// refusal never wins over the archiver's receipt.
fn check_reply(message: &Message, id: &str, archiver: Option<Key32>) -> Result<(), String> {
    match message {
        Message::CommitReply(
            CommitReply::Committed { receipt, .. } | CommitReply::AlreadyCommitted { receipt, .. },
        ) => {
            let trusted = archiver.ok_or("no archiver key is trusted yet (no session granted)")?;
            receipt.verify(&trusted).map_err(|e| e.to_string())?;
            if receipt.receipt.episode_id != id {
                return Err(format!(
                    "receipt for `{}`, not `{id}`",
                    receipt.receipt.episode_id
                ));
            }
            Ok(())
        }
        other => Err(format!("{} carries no receipt", other.kind())),
    }
}

async fn deliver(
    bus: Bus,
    mut ready: mpsc::Receiver<Entry>,
    commit_timeout: Duration,
    stats: Arc<UploadStats>,
    spool: Arc<Spool>,
    archiver: tokio::sync::watch::Receiver<Option<Key32>>,
) {
    let (reports, reports_rx) = mpsc::channel(REPORT_QUEUE);
    // Reports are idempotent and the coordinator may be restarting: each is retried until
    // acknowledged.
    let reporter = tokio::spawn(corral_bus::deliver_until_acked(
        bus.clone(),
        keys::COORDINATOR_EPISODE.to_string(),
        reports_rx,
    ));
    while let Some(mut entry) = ready.recv().await {
        let id = entry.meta.episode_id.clone();
        let bytes = match (entry.bytes.take(), &entry.path) {
            (Some(b), _) => b,
            (None, Some(path)) => match blocking(&spool, {
                let path = path.clone();
                move |s| s.read(&path)
            })
            .await
            {
                Ok(b) => b,
                Err(e) => {
                    tracing::error!(episode = %id, error = %e, "spooled episode cannot be read; it stays in the spool");
                    continue;
                }
            },
            (None, None) => continue,
        };
        let mut backoff = Duration::from_millis(100);
        let mut receipt_of = None;
        let verdict = loop {
            let trusted = *archiver.borrow();
            let answer = bus
                .query_accepting(keys::ARCHIVER_COMMIT, bytes.clone(), commit_timeout, |m| {
                    check_reply(m, &id, trusted)
                })
                .await;
            let verdict = match answer {
                Ok(
                    ref m @ Message::CommitReply(
                        CommitReply::Committed { .. } | CommitReply::AlreadyCommitted { .. },
                    ),
                ) if check_reply(m, &id, trusted).is_err() => {
                    tracing::warn!(episode = %id, "no commit reply with a valid receipt; will retry");
                    Verdict::Retry
                }
                Ok(Message::CommitReply(
                    CommitReply::Committed { receipt, .. }
                    | CommitReply::AlreadyCommitted { receipt, .. },
                )) if receipt.receipt.quarantined => {
                    receipt_of = Some(receipt);
                    Verdict::Quarantined("committed in quarantine".into())
                }
                Ok(Message::CommitReply(
                    CommitReply::Committed { receipt, .. }
                    | CommitReply::AlreadyCommitted { receipt, .. },
                )) => {
                    receipt_of = Some(receipt);
                    Verdict::Stored
                }
                Ok(Message::CommitReply(CommitReply::Failed { reason, .. })) => {
                    tracing::warn!(episode = %id, reason = %reason, "archiver could not commit; will retry");
                    Verdict::Retry
                }
                Ok(Message::Refused { reason }) => Verdict::Refused(reason),
                Ok(other) => {
                    tracing::warn!(episode = %id, reply = other.kind(), "unexpected reply to commit; will retry");
                    Verdict::Retry
                }
                Err(e) => {
                    tracing::debug!(episode = %id, error = %e, "archiver not reachable; will retry");
                    Verdict::Retry
                }
            };
            if !matches!(verdict, Verdict::Retry) {
                break verdict;
            }
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(Duration::from_secs(5));
        };
        drop(bytes);
        if matches!(verdict, Verdict::Stored | Verdict::Quarantined(_))
            && let Some(path) = entry.path.clone()
            && let Err(e) = blocking(&spool, move |s| s.remove(&path)).await
        {
            // Re-sent after the next start and answered again: harmless.
            tracing::warn!(episode = %id, error = %e, "committed episode not removed from the spool");
        }
        let committed = match verdict {
            Verdict::Stored => {
                stats.committed.fetch_add(1, Ordering::Relaxed);
                tracing::info!(episode = %id, steps = entry.meta.length, "episode committed");
                true
            }
            Verdict::Quarantined(reason) => {
                tracing::warn!(episode = %id, reason = %reason, "episode committed in quarantine; it does not count");
                stats.refused.fetch_add(1, Ordering::Relaxed);
                false
            }
            Verdict::Refused(reason) => {
                // Permanent: the archiver will never store this episode. Kept for inspection.
                tracing::error!(episode = %id, reason = %reason, "archiver refused the episode; moved to the spool's rejected/");
                if let Some(path) = entry.path.clone() {
                    let why = reason.clone();
                    if let Err(e) = blocking(&spool, move |s| s.reject(&path, &why)).await {
                        tracing::error!(episode = %id, error = %e, "refused episode not moved to rejected/");
                    }
                }
                stats.refused.fetch_add(1, Ordering::Relaxed);
                false
            }
            Verdict::Retry => continue,
        };
        // The reporter stops only once this sender is dropped, so the send cannot fail early.
        let _ = reports
            .send(Message::EpisodeReport(Box::new(EpisodeReport {
                meta: entry.meta,
                committed,
                receipt: receipt_of,
            })))
            .await;
        // `entry` (and its room in the spool) is released here.
    }
    drop(reports);
    if let Err(e) = reporter.await {
        tracing::warn!(error = %e, "reporter task failed");
    }
}

/// Runs blocking spool I/O off the async threads.
async fn blocking<T: Send + 'static>(
    spool: &Arc<Spool>,
    f: impl FnOnce(&Spool) -> Result<T, WorkerError> + Send + 'static,
) -> Result<T, WorkerError> {
    let spool = spool.clone();
    tokio::task::spawn_blocking(move || f(&spool))
        .await
        .map_err(|e| WorkerError::Task(format!("spool: {e}")))?
}

/// Reports waiting for the coordinator, per worker. When full, delivery waits (nothing dropped).
const REPORT_QUEUE: usize = 1024;

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};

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

    async fn next(ready: &mut mpsc::Receiver<Entry>, ms: u64) -> Option<Entry> {
        tokio::time::timeout(Duration::from_millis(ms), ready.recv())
            .await
            .ok()
            .flatten()
    }

    /// A full spool holds the next episode back (and so the session that finished it) until a
    /// delivered episode frees its room; every spooled episode is on disk before it is queued.
    #[tokio::test]
    async fn a_full_spool_makes_the_next_episode_wait_for_room() {
        let tmp = tempfile::tempdir().unwrap();
        let (spool, _) = Spool::open(&tmp.path().join("spool")).unwrap();
        let spool = Arc::new(spool);
        let config = SpoolConfig {
            dir: None,
            max_bytes: 1 << 30,
            max_episodes: 2,
        };
        let (handoff_tx, handoff_rx) = mpsc::channel(HANDOFF_QUEUE);
        let (ready_tx, mut ready) = mpsc::channel(8);
        let key = crate::testing::worker_key();
        let spooler = tokio::spawn(spool_episodes(
            handoff_rx,
            spool.clone(),
            Room::new(&config),
            ready_tx,
            key,
        ));
        let provenance = crate::testing::provenance();
        let handoff = |id: &str| {
            let (spooled, ack) = tokio::sync::oneshot::channel();
            (
                Handoff {
                    record: record(id),
                    index: id[4..].parse().unwrap(),
                    provenance: provenance.clone(),
                    spooled,
                },
                ack,
            )
        };
        let mut acks = Vec::new();
        for i in 0..3 {
            let (h, ack) = handoff(&format!("s1-e{i:03}"));
            handoff_tx.send(h).await.unwrap();
            acks.push(ack);
        }
        let first = next(&mut ready, 2000).await.unwrap();
        let second = next(&mut ready, 2000).await.unwrap();
        assert_eq!(first.meta.episode_id, "s1-e000");
        assert_eq!(second.meta.episode_id, "s1-e001");
        assert!(first.path.as_ref().unwrap().exists());
        // The session hears "spooled" for the first two (their files exist) …
        let mut acks = acks.into_iter();
        acks.next().unwrap().await.unwrap();
        acks.next().unwrap().await.unwrap();
        // … but not for the third, which waits: the spool is full.
        let mut third_ack = acks.next().unwrap();
        assert!(
            tokio::time::timeout(Duration::from_millis(300), &mut third_ack)
                .await
                .is_err()
        );
        assert!(next(&mut ready, 300).await.is_none());
        assert_eq!(spool.pending().unwrap(), 2);
        // A fourth cannot even be handed over: the session would wait here.
        let blocked = handoff_tx.try_send(handoff("s1-e003").0);
        assert!(blocked.is_err());
        // Delivering one frees its room.
        spool.remove(first.path.as_ref().unwrap()).unwrap();
        drop(first);
        let third = next(&mut ready, 2000).await.unwrap();
        assert_eq!(third.meta.episode_id, "s1-e002");
        third_ack.await.unwrap();
        assert!(third.path.as_ref().unwrap().exists());
        assert_eq!(spool.pending().unwrap(), 2);
        drop((second, third, handoff_tx));
        spooler.await.unwrap();
    }

    #[test]
    fn the_byte_bound_counts_whole_kib_and_an_oversized_episode_takes_it_all() {
        let room = Room::new(&SpoolConfig {
            dir: None,
            max_bytes: 10 * 1024,
            max_episodes: 64,
        });
        assert_eq!(room.kib_of(1), 1);
        assert_eq!(room.kib_of(1024), 1);
        assert_eq!(room.kib_of(1025), 2);
        // Larger than the whole spool: waits for an empty spool, then goes in alone.
        assert_eq!(room.kib_of(1 << 30), 10);
        let mut stats = UploadStats::default();
        *stats.queued.get_mut() = 3;
        *stats.recovered.get_mut() = 2;
        *stats.committed.get_mut() = 3;
        *stats.refused.get_mut() = 1;
        assert_eq!(stats.undelivered(), 1);
    }
}
