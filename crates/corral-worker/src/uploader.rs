//! Delivers finished episodes to the archiver, acknowledged, then reports them to the
//! coordinator. An episode leaves the queue only once the archiver confirms it is durable.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use corral_bus::{Bus, keys};
use corral_wire::Message;
use corral_wire::worker_to_archiver::{CommitReply, EpisodeRecord};
use corral_wire::worker_to_coordinator::EpisodeReport;
use tokio::sync::mpsc;

/// Counts shared by the sessions (which queue episodes) and the uploader (which delivers them),
/// readable even if the uploader is stopped mid-retry.
#[derive(Debug, Default)]
pub(crate) struct UploadStats {
    pub queued: AtomicU32,
    pub committed: AtomicU32,
    pub refused: AtomicU32,
}

impl UploadStats {
    /// Queued but neither committed nor refused.
    pub(crate) fn undelivered(&self) -> u32 {
        let q = self.queued.load(Ordering::Relaxed);
        q.saturating_sub(
            self.committed.load(Ordering::Relaxed) + self.refused.load(Ordering::Relaxed),
        )
    }
}

pub(crate) async fn run(
    bus: Bus,
    mut queue: mpsc::Receiver<EpisodeRecord>,
    commit_timeout: Duration,
    stats: Arc<UploadStats>,
) {
    let (reports, reports_rx) = mpsc::channel(REPORT_QUEUE);
    // Reports are idempotent and the coordinator may be restarting: each is retried until
    // acknowledged.
    let reporter = tokio::spawn(corral_bus::deliver_until_acked(
        bus.clone(),
        keys::COORDINATOR_EPISODE.to_string(),
        reports_rx,
    ));
    'episodes: while let Some(record) = queue.recv().await {
        let meta = record.meta.clone();
        let message = Message::EpisodeRecord(Box::new(record));
        let mut backoff = Duration::from_millis(100);
        loop {
            match bus
                .query(keys::ARCHIVER_COMMIT, &message, commit_timeout)
                .await
            {
                Ok(Message::CommitReply(
                    CommitReply::Committed { .. } | CommitReply::AlreadyCommitted { .. },
                )) => break,
                Ok(Message::CommitReply(CommitReply::Failed { reason, .. })) => {
                    tracing::warn!(episode = %meta.episode_id, reason = %reason, "archiver could not commit; will retry");
                }
                Ok(Message::Refused { reason }) => {
                    // Permanent: the archiver will never store this episode.
                    tracing::error!(episode = %meta.episode_id, reason = %reason, "archiver refused the episode; giving up on it");
                    stats.refused.fetch_add(1, Ordering::Relaxed);
                    let _ = reports
                        .send(Message::EpisodeReport(EpisodeReport {
                            meta,
                            committed: false,
                        }))
                        .await;
                    continue 'episodes;
                }
                Ok(other) => {
                    tracing::warn!(episode = %meta.episode_id, reply = other.kind(), "unexpected reply to commit; will retry");
                }
                Err(e) => {
                    tracing::debug!(episode = %meta.episode_id, error = %e, "archiver not reachable; will retry");
                }
            }
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(Duration::from_secs(5));
        }
        stats.committed.fetch_add(1, Ordering::Relaxed);
        tracing::info!(episode = %meta.episode_id, steps = meta.length, "episode committed");
        // The reporter stops only once this sender is dropped, so the send cannot fail early.
        let _ = reports
            .send(Message::EpisodeReport(EpisodeReport {
                meta,
                committed: true,
            }))
            .await;
    }
    drop(reports);
    if let Err(e) = reporter.await {
        tracing::warn!(error = %e, "reporter task failed");
    }
}

/// Reports waiting for the coordinator, per worker. When full, delivery waits (nothing dropped).
const REPORT_QUEUE: usize = 1024;
