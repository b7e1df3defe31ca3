//! Delivers finished episodes to the archiver, acknowledged, then reports them to the
//! coordinator. An episode leaves the queue only once the archiver confirms it is durable.

use std::time::Duration;

use corral_bus::{keys, Bus};
use corral_wire::worker_to_archiver::{CommitReply, EpisodeRecord};
use corral_wire::worker_to_coordinator::EpisodeReport;
use corral_wire::Message;
use tokio::sync::mpsc;

#[derive(Debug, Default)]
pub(crate) struct UploadStats {
    pub committed: u32,
    pub refused: u32,
    pub undelivered: u32,
}

pub(crate) async fn run(
    bus: Bus,
    mut queue: mpsc::Receiver<EpisodeRecord>,
    commit_timeout: Duration,
) -> UploadStats {
    let mut stats = UploadStats::default();
    'episodes: while let Some(record) = queue.recv().await {
        let meta = record.meta.clone();
        let message = Message::EpisodeRecord(Box::new(record));
        let mut backoff = Duration::from_millis(100);
        loop {
            match bus.query(keys::ARCHIVER_COMMIT, &message, commit_timeout).await {
                Ok(Message::CommitReply(
                    CommitReply::Committed { .. } | CommitReply::AlreadyCommitted { .. },
                )) => break,
                Ok(Message::CommitReply(CommitReply::Failed { reason, .. })) => {
                    tracing::warn!(episode = %meta.episode_id, reason = %reason, "archiver could not commit; will retry");
                }
                Ok(Message::Refused { reason }) => {
                    // Permanent: the archiver will never store this episode.
                    tracing::error!(episode = %meta.episode_id, reason = %reason, "archiver refused the episode; giving up on it");
                    stats.refused += 1;
                    report(&bus, EpisodeReport { meta, committed: false }).await;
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
        stats.committed += 1;
        tracing::info!(episode = %meta.episode_id, steps = meta.length, "episode committed");
        report(&bus, EpisodeReport { meta, committed: true }).await;
    }
    stats.undelivered = u32::try_from(queue.len()).unwrap_or(u32::MAX);
    stats
}

/// Tells the coordinator; retried a few times (its counts only ever include reported episodes).
async fn report(bus: &Bus, report: EpisodeReport) {
    let id = report.meta.episode_id.clone();
    let message = Message::EpisodeReport(report);
    for attempt in 0..10u32 {
        match bus
            .query(keys::COORDINATOR_EPISODE, &message, Duration::from_secs(2))
            .await
        {
            Ok(Message::Ack) => return,
            Ok(other) => tracing::warn!(episode = %id, reply = other.kind(), "unexpected reply to report"),
            Err(e) => tracing::debug!(episode = %id, attempt, error = %e, "coordinator not reachable"),
        }
        tokio::time::sleep(Duration::from_millis(200 * u64::from(attempt + 1))).await;
    }
    tracing::warn!(episode = %id, "episode committed but never reported to the coordinator");
}
