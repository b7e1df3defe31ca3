//! The archiver: the one writer of the dataset.
//!
//! Workers send finished episodes as `SignedEpisode` queries on `corral/v1/archiver/commit`;
//! the archiver checks their provenance ([`check_signed_episode`]) and structure, commits them through [`corral_dataset::DatasetWriter`]
//! (durable before the reply: chunk flushed, file and manifest fsynced) and answers
//! `Committed` or, for an episode it already holds with the same content, `AlreadyCommitted`.
//! A worker keeps every episode until it gets one of those answers, so a lost reply or an
//! archiver restart never loses or duplicates an episode.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_archiver::ArchiverError> {
//! use corral_archiver::{run, ArchiverConfig};
//! let bus = corral_bus::BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]);
//! let report = run(ArchiverConfig::new(bus, "data/".into()), std::future::pending()).await?;
//! # Ok(()) }
//! ```
//!
//! Every episode then goes through the validation gate ([`corral_dataset::validate`]). One that
//! fails it is **committed in quarantine** (its `validation` tag says `quarantined`, with its
//! reasons; kept, never dropped) and answered `Committed` once it is durable, with a receipt
//! that says `quarantined: true`: the worker stops retrying, and the coordinator never counts
//! it towards the plan. A re-sent quarantined episode is recognised by its content hash and
//! answered the same way.
//!
//! An episode that can never be stored (malformed, NaN, same id with other content) is answered
//! `Refused`: permanent, the worker stops retrying it.
//! If the dataset cannot be written (disk full, permissions), the archiver answers `Failed`
//! (the worker keeps the episode), stops, and returns the error: the process exits non-zero
//! and says why. Every episode committed before that stays in the dataset.

mod check;
mod provenance;

use std::future::Future;
use std::path::PathBuf;
use std::sync::mpsc as std_mpsc;

use corral_bus::{Bus, BusConfig, keys};
use corral_dataset::provenance::Provenance;
use corral_dataset::validate::{GateConfig, check_episode_with, content_duplicate};
use corral_dataset::{
    CommitOutcome, CommitTags, DatasetError, DatasetSummary, DatasetWriter, Validation,
    WriterOptions,
};
use corral_wire::Message;
use corral_wire::auth::{CommitReceipt, Key32, SignedReceipt, SigningKey, hex, parse_key};
use corral_wire::worker_to_archiver::{CommitReply, SignedEpisode};
use thiserror::Error;
use tokio::sync::oneshot;

pub use check::check_structure;
pub use provenance::{CoordinatorTrust, Refusal, check_signed_episode};

/// Errors that stop the archiver.
#[derive(Debug, Error)]
pub enum ArchiverError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] corral_bus::BusError),
    /// The dataset could not be opened or written.
    #[error("dataset at {dir}: {source}")]
    Dataset {
        /// Dataset directory.
        dir: PathBuf,
        /// What went wrong.
        #[source]
        source: DatasetError,
    },
    /// A threshold of the validation gate is out of range.
    #[error("invalid [archiver.validation] setting: {reason}")]
    InvalidGate {
        /// Which key and why.
        reason: String,
    },
    /// The writer thread is gone (it panicked or could not start).
    #[error("dataset writer thread stopped unexpectedly")]
    WriterGone,
}

/// Archiver settings.
#[derive(Debug, Clone)]
pub struct ArchiverConfig {
    /// How to join the bus.
    pub bus: BusConfig,
    /// Dataset directory (created if missing; an existing dataset is continued).
    pub out_dir: PathBuf,
    /// Shard and chunk sizes.
    pub writer: WriterOptions,
    /// Thresholds of the validation gate (`[archiver.validation]`).
    pub gate: GateConfig,
    /// The key that signs commit receipts. `None`: the file `key_path`, made on first start.
    pub signing_key: Option<corral_wire::auth::SigningKey>,
    /// Where the signing key is kept (0600). `None`: `<out_dir>.archiver.key`, beside the
    /// dataset directory (never inside it, so a copied dataset does not carry the secret).
    pub key_path: Option<PathBuf>,
    /// Whose grants make an episode acceptable. `None`: trust on first use, pinned beside the
    /// signing key ([`ArchiverConfig::coordinator_pin_file`]).
    pub coordinator_trust: Option<CoordinatorTrust>,
}

impl ArchiverConfig {
    /// Default writer options.
    pub fn new(bus: BusConfig, out_dir: PathBuf) -> ArchiverConfig {
        ArchiverConfig {
            bus,
            out_dir,
            writer: WriterOptions::default(),
            gate: GateConfig::default(),
            signing_key: None,
            key_path: None,
            coordinator_trust: None,
        }
    }

    /// Signs with `keys.archiver` (one process).
    pub fn embedded(mut self, keys: &corral_wire::auth::EmbeddedKeys) -> ArchiverConfig {
        self.signing_key = Some(keys.archiver.clone());
        self.coordinator_trust = Some(CoordinatorTrust::Pinned(keys.coordinator.public()));
        self
    }

    /// Whose grants it takes (see [`ArchiverConfig::coordinator_trust`]).
    pub fn coordinator_trust(&self) -> CoordinatorTrust {
        self.coordinator_trust
            .clone()
            .unwrap_or_else(|| CoordinatorTrust::FirstUse {
                pin_file: Some(self.coordinator_pin_file()),
            })
    }

    /// Where a coordinator key trusted on first use is kept: beside the signing key, its
    /// extension `.key` replaced by `.coordinator.pub` (`data.archiver.key` →
    /// `data.archiver.coordinator.pub`).
    pub fn coordinator_pin_file(&self) -> PathBuf {
        self.key_file().with_extension("coordinator.pub")
    }

    fn beside_dataset(&self, suffix: &str) -> PathBuf {
        let mut name = self.out_dir.file_name().unwrap_or_default().to_os_string();
        name.push(suffix);
        self.out_dir.with_file_name(name)
    }

    /// Where the signing key lives (see [`ArchiverConfig::key_path`]).
    pub fn key_file(&self) -> PathBuf {
        self.key_path
            .clone()
            .unwrap_or_else(|| self.beside_dataset(".archiver.key"))
    }

    /// The signing key: given, or loaded from (made at) [`ArchiverConfig::key_file`].
    pub fn resolve_signing_key(&self) -> Result<corral_wire::auth::SigningKey, ArchiverError> {
        if let Some(key) = &self.signing_key {
            return Ok(key.clone());
        }
        let path = self.key_file();
        let (key, created) = corral_bus::keyfile::load_or_create_signing_key(&path)?;
        if created {
            tracing::info!(path = %path.display(), key = %corral_wire::auth::hex(&key.public()), "made the archiver's signing key");
        }
        Ok(key)
    }
}

/// What the archiver did.
#[derive(Debug, Clone, Default)]
pub struct ArchiverReport {
    /// Episodes written in this run.
    pub committed: u32,
    /// Re-sent episodes recognised as already committed.
    pub duplicates: u32,
    /// Episodes refused for their structure or content.
    pub refused: u32,
    /// Episodes refused because their provenance did not hold (a signature, the grant, the
    /// worker key, the tags); nothing of them is stored.
    pub unproven: u32,
    /// Episodes written in this run in quarantine (failed the validation gate).
    pub quarantined: u32,
    /// The dataset after `finish`.
    pub summary: Option<DatasetSummary>,
}

/// What became of one episode: the decision of [`archive_episode`].
#[derive(Debug, Clone, PartialEq)]
pub enum Archived {
    /// Passed the gate; durable now (`written`) or already committed with this content.
    Committed {
        /// Written by this call (`false`: already in the dataset).
        written: bool,
        /// The archiver's signed receipt (the one stored with the episode when `written`).
        receipt: SignedReceipt,
    },
    /// Failed the gate; durable in quarantine now (`written`) or already committed.
    Quarantined {
        /// Written by this call.
        written: bool,
        /// The gate's findings, `code: detail` each.
        reasons: Vec<String>,
        /// The archiver's signed receipt, `quarantined: true`.
        receipt: SignedReceipt,
    },
    /// Not stored: structurally malformed, content the dataset cannot hold (NaN), or the id is
    /// taken by other content. Permanent.
    Refused {
        /// Why.
        reason: String,
    },
    /// Not stored: its provenance does not hold. Permanent.
    Unproven(Refusal),
}

/// The coordinator key the archiver trusts, as it learns it.
#[derive(Debug)]
pub struct Trust {
    trusted: Option<Key32>,
    pin_file: Option<PathBuf>,
}

impl Trust {
    /// From the configuration (loading a key pinned earlier).
    pub fn new(trust: &CoordinatorTrust) -> Result<Trust, ArchiverError> {
        Ok(match trust {
            CoordinatorTrust::Pinned(k) => Trust {
                trusted: Some(*k),
                pin_file: None,
            },
            CoordinatorTrust::FirstUse { pin_file } => Trust {
                trusted: match pin_file {
                    Some(path) => corral_bus::keyfile::load_pinned(path)?,
                    None => None,
                },
                pin_file: pin_file.clone(),
            },
        })
    }

    /// The key trusted now.
    pub fn trusted(&self) -> Option<Key32> {
        self.trusted
    }

    /// Trusts `key` from now on: the first grant's signer, or the key a rotation led to.
    fn learn(&mut self, key: Key32) {
        if self.trusted == Some(key) {
            return;
        }
        match self.trusted {
            None => {
                tracing::warn!(key = %hex(&key), "trusting the coordinator key on first use (pin it with --coordinator-key)")
            }
            Some(old) => {
                tracing::info!(old = %hex(&old), new = %hex(&key), "following the coordinator's key rotation")
            }
        }
        self.trusted = Some(key);
        if let Some(path) = &self.pin_file
            && let Err(e) = corral_bus::keyfile::store_public_key(path, &key)
        {
            tracing::warn!(error = %e, "pinned coordinator key not stored; it holds until the archiver stops");
        }
    }
}

/// Checks, gates and commits one episode: its provenance first ([`check_signed_episode`]),
/// then its structure and the gate; the receipt is signed before the commit and stored with the
/// episode. `Err` only when the dataset cannot be written (the archiver stops then);
/// everything about the episode itself is in [`Archived`].
pub fn archive_episode(
    writer: &mut DatasetWriter,
    episode: &SignedEpisode,
    gate: &GateConfig,
    key: &SigningKey,
    trust: &mut Trust,
) -> Result<Archived, DatasetError> {
    let record = &episode.record;
    let episode_id = &record.meta.episode_id;
    if let Err(problems) = check_structure(record) {
        return Ok(Archived::Refused {
            reason: format!("malformed episode {episode_id}: {}", problems.join("; ")),
        });
    }
    let hash = corral_dataset::content_hash(record);
    let Some(hash_bytes) = parse_key(&hash) else {
        return Ok(Archived::Refused {
            reason: format!("content hash {hash} is not 32 bytes"),
        });
    };
    match check_signed_episode(episode, &hash_bytes, trust.trusted(), &key.public()) {
        Ok(signer) => trust.learn(signer),
        Err(refusal) => return Ok(Archived::Unproven(refusal)),
    }
    let limits = writer.joint_limits(&record.meta);
    let mut report =
        check_episode_with(record, gate, limits.as_ref().and_then(|l| l.as_ref().ok()));
    if let Some(Err(why)) = &limits {
        report.skipped.push(format!(
            "joint limits from the URDF of {}: {why}",
            record.meta.embodiment
        ));
    }
    let fingerprint = corral_dataset::content_fingerprint(record);
    if let Some(first) = writer.content_duplicate_of(&fingerprint)
        && first != episode_id.as_str()
    {
        report.add(content_duplicate(first));
    }
    let validation = corral_dataset::verdicts::validation_of(&report);
    let receipt = match key.sign_receipt(CommitReceipt::of(
        &record.meta,
        hash_bytes,
        validation.is_quarantined(),
        corral_wire::unix_now_ns(),
    )) {
        Ok(r) => r,
        Err(e) => {
            return Ok(Archived::Refused {
                reason: format!("cannot sign a receipt: {e}"),
            });
        }
    };
    let provenance = Provenance {
        statement: episode.statement.clone(),
        worker_keys: episode.worker_keys.clone(),
        rotations: episode.coordinator_rotations.clone(),
        receipt: receipt.clone(),
    };
    let tags = CommitTags {
        validation: validation.clone(),
        provenance: Some(provenance.to_tag()),
        gate_version: Some(corral_dataset::verdicts::GATE_VERSION),
        fingerprint: Some(fingerprint),
        ..CommitTags::default()
    };
    match writer.commit_with(record, &tags) {
        Ok(outcome) => {
            let written = outcome == CommitOutcome::Written;
            Ok(match validation {
                Validation::Passed => Archived::Committed { written, receipt },
                Validation::Quarantined(reasons) => Archived::Quarantined {
                    written,
                    reasons,
                    receipt,
                },
            })
        }
        // Same id with different content, or content the dataset cannot hold (NaN):
        // permanent, so refused; the archiver keeps running.
        Err(e @ (DatasetError::Conflict { .. } | DatasetError::InvalidEpisode { .. })) => {
            Ok(Archived::Refused {
                reason: e.to_string(),
            })
        }
        Err(e) => Err(e),
    }
}

enum Job {
    Commit(
        Box<SignedEpisode>,
        oneshot::Sender<Result<Archived, DatasetError>>,
    ),
    Finish(oneshot::Sender<Result<DatasetSummary, DatasetError>>),
}

/// Runs the archiver until `shutdown` resolves or the dataset cannot be written.
pub async fn run(
    config: ArchiverConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<ArchiverReport, ArchiverError> {
    let dir = config.out_dir.clone();
    let dataset_err = |source| ArchiverError::Dataset {
        dir: dir.clone(),
        source,
    };
    if cfg!(feature = "negative-control-no-provenance")
        && std::env::var_os("CORRAL_NEGATIVE_CONTROL").is_none()
    {
        return Err(ArchiverError::InvalidGate {
            reason: "this archiver was built without provenance checks (feature \
                     negative-control-no-provenance), for CI's negative control only"
                .into(),
        });
    }
    // Open the dataset before joining the bus: an archiver that cannot write says so at once.
    config
        .gate
        .check()
        .map_err(|reason| ArchiverError::InvalidGate { reason })?;
    let mut writer = DatasetWriter::create_or_open(&config.out_dir, config.writer.clone())
        .map_err(dataset_err)?;
    // Every shard carries the URDF and declaration of each robot in it, so the dataset says
    // exactly which robot made each episode.
    writer.set_embodiment_resolver(embodiment_definition);
    let gate = config.gate.clone();
    let key = config.resolve_signing_key()?;
    let trust = Trust::new(&config.coordinator_trust())?;
    // File I/O and fsync block: the writer lives on its own thread, fed by a bounded queue
    // (4 jobs; senders wait when it is full, so workers see backpressure, never loss).
    let (jobs_tx, jobs_rx) = std_mpsc::sync_channel::<Job>(4);
    let thread = std::thread::Builder::new()
        .name("dataset-writer".into())
        .spawn({
            let key = key.clone();
            move || writer_thread(writer, &gate, &key, trust, jobs_rx)
        })
        .map_err(|_| ArchiverError::WriterGone)?;
    let bus = Bus::open(&config.bus).await?;
    let commits = bus.queryable(keys::ARCHIVER_COMMIT, 16).await?;
    let announcer = tokio::spawn(announce_key(bus.clone(), key.public()));
    // The archiver also reports every commit to the coordinator (the worker does too; reports
    // are idempotent): an episode committed just before its worker died is still counted.
    let (reports, reports_rx) = tokio::sync::mpsc::channel(1024);
    let reporter = tokio::spawn(corral_bus::deliver_until_acked(
        bus.clone(),
        keys::COORDINATOR_EPISODE.to_string(),
        reports_rx,
    ));
    let _alive = bus.alive(keys::ALIVE_ARCHIVER).await?;
    tracing::info!(dir = %config.out_dir.display(), "archiver ready");
    let mut report = ArchiverReport::default();
    let mut failure: Option<ArchiverError> = None;
    tokio::pin!(shutdown);
    loop {
        let request = tokio::select! {
            () = &mut shutdown => break,
            r = commits.recv() => match r { Some(r) => r, None => break },
        };
        let episode = match &request.message {
            Message::SignedEpisode(episode) => episode.clone(),
            Message::EpisodeRecord(record) => {
                report.unproven += 1;
                let reason = format!(
                    "provenance check `statement` failed: episode {} comes without the worker's \
                     signed statement (workers send SignedEpisode)",
                    record.meta.episode_id
                );
                tracing::warn!(episode = %record.meta.episode_id, "refusing an unsigned episode");
                reply(request, Message::Refused { reason }).await;
                continue;
            }
            other => {
                let reason = format!("commit does not accept {}", other.kind());
                reply(request, Message::Refused { reason }).await;
                continue;
            }
        };
        let episode_id = episode.record.meta.episode_id.clone();
        let meta = episode.record.meta.clone();
        let (tx, rx) = oneshot::channel();
        if jobs_tx.send(Job::Commit(episode, tx)).is_err() {
            failure = Some(ArchiverError::WriterGone);
            break;
        }
        match rx.await {
            Ok(Ok(archived)) => {
                let (written, receipt) = match archived {
                    Archived::Committed { written, receipt } => (written, receipt),
                    Archived::Quarantined {
                        written,
                        reasons,
                        receipt,
                    } => {
                        tracing::warn!(episode = %episode_id, ?reasons, "committed in quarantine");
                        (written, receipt)
                    }
                    Archived::Refused { reason } => {
                        report.refused += 1;
                        tracing::warn!(episode = %episode_id, %reason, "refusing an episode");
                        // Permanent: re-sending the same bytes cannot help, so the answer is a
                        // refusal (`Refused`), not a retryable `Failed`.
                        reply(request, Message::Refused { reason }).await;
                        continue;
                    }
                    Archived::Unproven(refusal) => {
                        report.unproven += 1;
                        tracing::warn!(episode = %episode_id, check = refusal.check, detail = %refusal.detail, "refusing an episode whose provenance does not hold; nothing stored");
                        reply(
                            request,
                            Message::Refused {
                                reason: refusal.to_string(),
                            },
                        )
                        .await;
                        continue;
                    }
                };
                let quarantined = receipt.receipt.quarantined;
                match (written, quarantined) {
                    (true, false) => report.committed += 1,
                    (true, true) => report.quarantined += 1,
                    (false, _) => report.duplicates += 1,
                }
                if written && !quarantined {
                    tracing::info!(episode = %episode_id, "committed");
                }
                let answer = if written {
                    CommitReply::Committed {
                        episode_id,
                        receipt: receipt.clone(),
                    }
                } else {
                    CommitReply::AlreadyCommitted {
                        episode_id,
                        receipt: receipt.clone(),
                    }
                };
                let report = corral_wire::worker_to_coordinator::EpisodeReport {
                    committed: !quarantined,
                    meta,
                    receipt: Some(receipt),
                };
                if reports
                    .try_send(Message::EpisodeReport(Box::new(report)))
                    .is_err()
                {
                    // The worker's own report still arrives; this one is the safety net.
                    tracing::warn!("coordinator report queue full; relying on the worker's report");
                }
                reply(request, Message::CommitReply(answer)).await;
            }
            Ok(Err(e)) => {
                tracing::error!(episode = %episode_id, error = %e, "cannot write the dataset; stopping");
                let reason = format!("archiver cannot write: {e}");
                reply(
                    request,
                    Message::CommitReply(CommitReply::Failed { episode_id, reason }),
                )
                .await;
                failure = Some(dataset_err(e));
                break;
            }
            Err(_) => {
                failure = Some(ArchiverError::WriterGone);
                break;
            }
        }
    }
    drop(commits);
    drop(reports);
    announcer.abort();
    // Give the last reports a moment; the coordinator may already be gone at shutdown.
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), reporter).await;
    bus.close().await;
    let (tx, rx) = oneshot::channel();
    let finished = if jobs_tx.send(Job::Finish(tx)).is_ok() {
        rx.await.ok()
    } else {
        None
    };
    drop(jobs_tx);
    if thread.join().is_err() {
        tracing::error!("dataset writer thread panicked");
    }
    if let Some(e) = failure {
        return Err(e);
    }
    match finished {
        Some(Ok(summary)) => report.summary = Some(summary),
        Some(Err(e)) => return Err(dataset_err(e)),
        None => return Err(ArchiverError::WriterGone),
    }
    Ok(report)
}

fn writer_thread(
    mut writer: DatasetWriter,
    gate: &GateConfig,
    key: &SigningKey,
    mut trust: Trust,
    jobs: std_mpsc::Receiver<Job>,
) {
    while let Ok(job) = jobs.recv() {
        match job {
            Job::Commit(episode, reply) => {
                let started = std::time::Instant::now();
                let result = archive_episode(&mut writer, &episode, gate, key, &mut trust);
                tracing::debug!(
                    episode = %episode.record.meta.episode_id,
                    steps = episode.record.steps.len(),
                    micros = started.elapsed().as_micros() as u64,
                    "commit"
                );
                // The receiver only goes away if the archiver is stopping; the commit stands.
                let _ = reply.send(result);
            }
            Job::Finish(reply) => {
                let _ = reply.send(writer.finish());
                return;
            }
        }
    }
    // Channel closed without Finish: finish anyway so the shard gets its footer.
    if let Err(e) = writer.finish() {
        tracing::error!(error = %e, "finishing the dataset");
    }
}

/// Announces the receipt key to the coordinator until it answers, and again whenever a
/// coordinator (re)appears.
async fn announce_key(bus: Bus, key: corral_wire::auth::Key32) {
    let hello = Message::ArchiverHello(corral_wire::worker_to_coordinator::ArchiverHello {
        archiver_key: key,
        software_version: corral_wire::SOFTWARE_VERSION.to_string(),
    });
    let watch = match bus.watch_alive(keys::ALIVE_COORDINATOR).await {
        Ok(w) => w,
        Err(e) => {
            tracing::error!(error = %e, "cannot watch the coordinator's presence; its key is not announced");
            return;
        }
    };
    loop {
        match watch.recv().await {
            Some(corral_bus::Presence::Joined(_)) => {}
            Some(corral_bus::Presence::Left(_)) => continue,
            None => return,
        }
        let mut backoff = std::time::Duration::from_millis(100);
        loop {
            match bus
                .query(
                    keys::COORDINATOR_ARCHIVER,
                    &hello,
                    std::time::Duration::from_secs(2),
                )
                .await
            {
                Ok(Message::Ack) => {
                    tracing::info!("receipt key announced to the coordinator");
                    break;
                }
                Ok(Message::Refused { reason }) => {
                    tracing::error!(%reason, "the coordinator does not trust this archiver's key; its commits will not count");
                    break;
                }
                Ok(other) => tracing::warn!(
                    reply = other.kind(),
                    "unexpected reply to the archiver hello"
                ),
                Err(e) => tracing::debug!(error = %e, "coordinator not answering yet"),
            }
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(std::time::Duration::from_secs(2));
        }
    }
}

async fn reply(request: corral_bus::Request, message: Message) {
    if let Err(e) = request.reply(&message).await {
        tracing::warn!(error = %e, "commit reply not sent (the worker will retry)");
    }
}

/// The definition of embodiment `name` as the simulator knows it (built in or registered):
/// its URDF and its declaration as JSON. `None` for a robot the simulator does not know; the
/// dataset then records what the episodes themselves say.
pub fn embodiment_definition(name: &str) -> Option<corral_dataset::EmbodimentDefinition> {
    let robot = corral_sim::embodiment::find(name).ok()?;
    let declaration: toml::Value = toml::from_str(&robot.declaration_text).ok()?;
    Some(corral_dataset::EmbodimentDefinition {
        name: robot.name,
        urdf: robot.urdf_text,
        declaration_json: serde_json::to_string(&declaration).ok()?,
    })
}

#[cfg(test)]
mod embodiment_tests {
    use super::embodiment_definition;

    #[test]
    fn known_robots_have_their_urdf_and_declaration() {
        for name in ["franka", "ur5", "planar2", "pendulum", "cartpole"] {
            let d = embodiment_definition(name).unwrap_or_else(|| panic!("{name}"));
            assert_eq!(d.name, name);
            assert!(d.urdf.contains("<robot"), "{name}");
            let decl: serde_json::Value = serde_json::from_str(&d.declaration_json).unwrap();
            assert!(
                decl["joints"].as_array().is_some_and(|j| !j.is_empty()),
                "{name}"
            );
        }
        assert!(embodiment_definition("r2d2").is_none());
    }
}
