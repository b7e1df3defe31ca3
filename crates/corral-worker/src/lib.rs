//! The simulator worker: hosts many operator sessions at once, runs each at its control rate,
//! applies the latest action, publishes an observation every tick, records every step, and
//! hands finished episodes to the archiver with acknowledgement.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_worker::WorkerError> {
//! use corral_worker::{run, WorkerConfig};
//! let config = WorkerConfig::new("w1", corral_bus::BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]));
//! run(config, std::future::pending()).await?;
//! # Ok(()) }
//! ```
//!
//! Data path inside a worker:
//! - actions arrive on a latest-value slot (a ring of one): the control loop reads the newest at
//!   each tick; stale or reordered sequence numbers, wrong episodes, NaN, wrong kinds and
//!   sizes are rejected before they reach physics, and finite values outside the action
//!   space's bounds are clipped to them (the step records the action as received and what the
//!   actuators got);
//! - observations go out with the teleop QoS (drop, express);
//! - finished episodes are written to a durable spool directory ([`SpoolConfig`]: fsynced before
//!   they are queued for upload, deleted only once the archiver has committed them, re-delivered
//!   after a restart); when the spool is full (by default [`UPLOAD_QUEUE_EPISODES`] episodes) a
//!   session waits before starting its next episode, so nothing recorded is ever dropped.

mod error;
mod session;
mod spool;
#[cfg(test)]
mod testing;
mod uploader;

use std::collections::HashMap;
use std::future::Future;
use std::time::Duration;

use corral_bus::{Bus, BusConfig, keys};
use corral_wire::Message;
use corral_wire::coordinator_to_worker::{OpenSession, OpenSessionReply};
use corral_wire::worker_to_coordinator::WorkerHello;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

pub use error::WorkerError;
pub use spool::{CORRUPT_DIR, REJECTED_DIR, SPOOL_EXTENSION, SpoolConfig};

/// Finished episodes waiting for the archiver's acknowledgement, per worker: the default
/// [`SpoolConfig::max_episodes`].
pub const UPLOAD_QUEUE_EPISODES: usize = 64;

/// Worker settings.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Unique id in the fleet (used in key expressions: letters, digits, `-`, `_`, `.`).
    pub worker_id: String,
    /// Sessions hosted at once.
    pub capacity: u32,
    /// How to join the bus.
    pub bus: BusConfig,
    /// How long one commit attempt may wait for the archiver.
    pub commit_timeout: Duration,
    /// How long, after shutdown is requested, the worker keeps trying to deliver episodes
    /// (what is left stays in the spool).
    pub drain_timeout: Duration,
    /// Where finished episodes wait for the archiver, and how many may.
    pub spool: SpoolConfig,
    /// Whose session grants this worker obeys.
    pub coordinator_trust: CoordinatorTrust,
    /// How long an operator's presence token may be gone before its session is closed.
    pub abandon_grace: Duration,
    /// Where the worker's signing key is kept (it signs each episode's statement). `None`:
    /// `worker.key` in the spool directory, made on first start; with a temporary spool, a key
    /// of this run only.
    pub key_path: Option<std::path::PathBuf>,
    /// The signing key itself, when given (one process); overrides `key_path`.
    pub signing_key: Option<corral_wire::auth::SigningKey>,
}

/// How a worker comes to trust the coordinator key that signs session grants.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CoordinatorTrust {
    /// Exactly this key (`--coordinator-key`, `corral coordinator --print-key`).
    Pinned(corral_wire::auth::Key32),
    /// The key of the first grant that verifies is pinned (logged) and kept in the spool
    /// directory when the spool is durable; grants of any other key are refused afterwards.
    FirstUse,
}

/// The file beside the spool that keeps the coordinator key pinned on first use.
pub const PINNED_COORDINATOR_FILE: &str = "coordinator.pub";
/// The file beside the spool that keeps the last archiver key a grant named.
pub const PINNED_ARCHIVER_FILE: &str = "archiver.pub";
/// The worker's signing key in its spool directory.
pub const WORKER_KEY_FILE: &str = "worker.key";

impl WorkerConfig {
    /// Defaults: capacity 4, commit timeout 30 s, drain 10 s, a temporary spool (see
    /// [`SpoolConfig::dir`]).
    pub fn new(worker_id: &str, bus: BusConfig) -> WorkerConfig {
        WorkerConfig {
            worker_id: worker_id.to_string(),
            capacity: 4,
            bus,
            commit_timeout: Duration::from_secs(30),
            drain_timeout: Duration::from_secs(10),
            spool: SpoolConfig::default(),
            coordinator_trust: CoordinatorTrust::FirstUse,
            abandon_grace: Duration::from_secs(60),
            key_path: None,
            signing_key: None,
        }
    }

    /// Where the signing key lives: [`WorkerConfig::key_path`], or `worker.key` in a
    /// configured spool directory; `None` for a key of this run only.
    pub fn key_file(&self) -> Option<std::path::PathBuf> {
        self.key_path
            .clone()
            .or_else(|| self.spool.dir.as_ref().map(|d| d.join(WORKER_KEY_FILE)))
    }

    /// The signing key and the hand-over to it from its predecessor, if it was rotated.
    pub fn resolve_signing_key(
        &self,
    ) -> Result<
        (
            corral_wire::auth::SigningKey,
            Option<corral_wire::provenance::Signed<corral_wire::provenance::KeyRotation>>,
        ),
        WorkerError,
    > {
        let config = |e: corral_bus::BusError| WorkerError::Config(e.to_string());
        if let Some(key) = &self.signing_key {
            return Ok((key.clone(), None));
        }
        match self.key_file() {
            Some(path) => {
                let (key, created) =
                    corral_bus::keyfile::load_or_create_signing_key(&path).map_err(config)?;
                if created {
                    tracing::info!(path = %path.display(), key = %corral_wire::auth::hex(&key.public()), "made the worker's signing key");
                }
                let history = corral_bus::keyfile::load_history(&path, "worker", key.public())
                    .map_err(config)?;
                let rotation = corral_bus::keyfile::rotation_to(&history, &key.public());
                Ok((key, rotation))
            }
            None => corral_wire::auth::SigningKey::generate()
                .map(|k| (k, None))
                .map_err(|e| WorkerError::Config(format!("no randomness for a key: {e}"))),
        }
    }

    /// Obeys exactly `keys.coordinator` and signs with `keys.worker(id)` (one process).
    pub fn embedded(&mut self, keys: &corral_wire::auth::EmbeddedKeys) {
        self.coordinator_trust = CoordinatorTrust::Pinned(keys.coordinator.public());
        self.signing_key = Some(keys.worker(&self.worker_id));
    }
}

/// What a worker did, returned when it stops.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WorkerReport {
    /// Sessions hosted.
    pub sessions: u32,
    /// Episodes the archiver confirmed.
    pub episodes_committed: u32,
    /// Episodes the archiver refused for good (malformed; never expected).
    pub episodes_refused: u32,
    /// Episodes still undelivered at shutdown.
    pub episodes_undelivered: u32,
    /// Actions that never reached physics: stale or reordered sequence numbers, another
    /// episode or session, non-finite values, wrong kind or size.
    pub actions_rejected: u64,
    /// Actions with a value outside the action space's bounds, applied clipped to them (the
    /// step records the action as received and what the actuators got).
    pub actions_clipped: u64,
    /// `OpenSession` requests refused because their grant did not verify, was for another
    /// worker, had expired, did not match the request, or was replayed.
    pub grants_refused: u64,
    /// Actions beyond a session's rate cap (10,000 per second), dropped before decoding.
    pub actions_capped: u64,
    /// Action samples that reached the worker's sessions at all, capped or not (the share of a
    /// flood that got past the sender's and the router's drops).
    pub actions_arrived: u64,
}

/// Runs a worker until `shutdown` resolves.
pub async fn run(
    config: WorkerConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<WorkerReport, WorkerError> {
    if !keys::is_valid_id(&config.worker_id) {
        return Err(WorkerError::Config(format!(
            "worker id `{}` must be 1-128 letters, digits, `-`, `_` or `.`",
            config.worker_id
        )));
    }
    if config.capacity == 0 {
        return Err(WorkerError::Config("capacity must be at least 1".into()));
    }
    if cfg!(feature = "negative-control-no-verification")
        && std::env::var_os("CORRAL_NEGATIVE_CONTROL").is_none()
    {
        return Err(WorkerError::Config(
            "this worker was built without grant and MAC checks (feature \
             negative-control-no-verification), for CI's negative control only"
                .into(),
        ));
    }
    // Before joining the bus: a worker that cannot spool says so at once, and what an earlier
    // run left in the spool is queued before any new episode.
    let spool = uploader::open_spool(&config.spool, &config.worker_id).await?;
    let (spool_dir, spool_temporary) = (spool.spool.clone(), spool.temporary);
    let pins = (!spool_temporary)
        .then(|| config.spool.dir.clone())
        .flatten();
    let (signing_key, key_rotation) = config.resolve_signing_key()?;
    tracing::info!(key = %corral_wire::auth::hex(&signing_key.public()), "worker signing key");
    let mut trust = Trust::new(&config, pins, signing_key.public())?;
    let bus = Bus::open(&config.bus).await?;
    let control = bus
        .queryable(&keys::worker_control(&config.worker_id), 16)
        .await?;
    let _alive = bus.alive(&keys::alive_worker(&config.worker_id)).await?;

    let cancel = CancellationToken::new();
    let (upload_tx, upload_rx) = mpsc::channel(uploader::HANDOFF_QUEUE);
    let stats = std::sync::Arc::new(uploader::UploadStats::default());
    let action_stats = std::sync::Arc::new(session::ActionStats::default());
    // Episodes travel on a session (and so a connection) of their own: a large episode never
    // queues in front of an observation on the teleop connection.
    let archive_bus = Bus::open(&config.bus).await?;
    let uploader = tokio::spawn(uploader::run(
        archive_bus.clone(),
        upload_rx,
        config.commit_timeout,
        stats.clone(),
        spool,
        trust.archiver.subscribe(),
        signing_key.clone(),
    ));
    let (done_tx, mut done_rx) = mpsc::channel::<String>(64);
    // The sessions hosted now, for every hello: a coordinator that (re)appears, or sees this
    // worker again after a link dropped, learns which of its sessions are still open here
    // (and closes those it has given up on) instead of counting the slots as free.
    let (hosted_tx, hosted) = tokio::sync::watch::channel(Vec::<String>::new());
    let hello_task = tokio::spawn(announce(
        bus.clone(),
        config.clone(),
        (signing_key.public(), key_rotation),
        hosted,
        cancel.clone(),
    ));

    let mut sessions: HashMap<String, SessionHandle> = HashMap::new();
    let publish_hosted = |sessions: &HashMap<String, SessionHandle>| {
        let mut ids: Vec<String> = sessions.keys().cloned().collect();
        ids.sort();
        hosted_tx.send_replace(ids);
    };
    let mut tasks = tokio::task::JoinSet::new();
    let mut report = WorkerReport::default();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            Some(done) = done_rx.recv() => {
                sessions.remove(&done);
                publish_hosted(&sessions);
            }
            request = control.recv() => {
                let Some(request) = request else { break };
                let reply = match &request.message {
                    Message::OpenSession(open) => {
                        match trust.check(&config.worker_id, open).and_then(|()| open_session(&config, open, &sessions)) {
                            Ok(spec) => {
                                let session_cancel = cancel.child_token();
                                let stop_after = std::sync::Arc::new(session::StopAfter::default());
                                let id = open.assignment.session_id.clone();
                                let ctx = session::SessionContext {
                                    bus: bus.clone(),
                                    worker_id: config.worker_id.clone(),
                                    open: (**open).clone(),
                                    upload: upload_tx.clone(),
                                    stats: stats.clone(),
                                    actions: action_stats.clone(),
                                    cancel: session_cancel.clone(),
                                    stop_after: stop_after.clone(),
                                    abandon_grace: config.abandon_grace,
                                };
                                // Declare the session's keys before confirming, so the
                                // operator's first control query finds them.
                                match session::open(ctx).await {
                                    Ok(prepared) => {
                                        sessions.insert(id.clone(), SessionHandle { cancel: session_cancel, stop_after });
                                        publish_hosted(&sessions);
                                        report.sessions += 1;
                                        let done_tx = done_tx.clone();
                                        tasks.spawn(async move {
                                            if let Err(e) = session::run(prepared).await {
                                                tracing::warn!(session = %id, error = %e, "session ended with an error");
                                            }
                                            // The worker loop may be gone at shutdown; nothing to tell then.
                                            let _ = done_tx.send(id).await;
                                        });
                                        Message::OpenSessionReply(OpenSessionReply::Opened {
                                            instruction: spec.instruction,
                                            action_space: spec.action_space,
                                        })
                                    }
                                    Err(e) => Message::OpenSessionReply(OpenSessionReply::Refused { reason: e.to_string() }),
                                }
                            }
                            Err(reason) => Message::OpenSessionReply(OpenSessionReply::Refused { reason }),
                        }
                    }
                    Message::CloseSession(close) => {
                        if let Some(handle) = sessions.get(&close.session_id) {
                            tracing::info!(session = %close.session_id, reason = %close.reason, after_episode = close.after_episode, "closing session on request");
                            if close.after_episode {
                                handle.stop_after.request(&close.reason);
                            } else {
                                handle.cancel.cancel();
                            }
                        }
                        Message::Ack
                    }
                    other => Message::Refused { reason: format!("worker control does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "control reply not sent");
                }
            }
        }
    }

    // Stop sessions (running episodes are aborted), then give the uploader time to deliver.
    cancel.cancel();
    while tasks.join_next().await.is_some() {}
    drop(upload_tx);
    hello_task.abort();
    match tokio::time::timeout(config.drain_timeout, uploader).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::warn!(error = %e, "uploader task failed"),
        Err(_) => tracing::warn!(
            undelivered = stats.undelivered(),
            "episodes still undelivered after the drain timeout"
        ),
    }
    uploader::close_spool(spool_dir, spool_temporary).await;
    report.episodes_committed = stats.committed.load(std::sync::atomic::Ordering::Relaxed);
    report.episodes_refused = stats.refused.load(std::sync::atomic::Ordering::Relaxed);
    report.episodes_undelivered = stats.undelivered();
    report.actions_rejected = action_stats
        .rejected
        .load(std::sync::atomic::Ordering::Relaxed);
    report.actions_clipped = action_stats
        .clipped
        .load(std::sync::atomic::Ordering::Relaxed);
    report.grants_refused = trust.refused;
    report.actions_capped = action_stats
        .capped
        .load(std::sync::atomic::Ordering::Relaxed);
    report.actions_arrived = action_stats
        .arrived
        .load(std::sync::atomic::Ordering::Relaxed);
    archive_bus.close().await;
    bus.close().await;
    Ok(report)
}

/// A hosted session, as the worker's control loop holds it.
struct SessionHandle {
    /// Ends the session now (its running episode is aborted).
    cancel: CancellationToken,
    /// Ends it at its next episode boundary.
    stop_after: std::sync::Arc<session::StopAfter>,
}

/// The keys a worker trusts and the grants it has seen.
struct Trust {
    /// This worker's own key, which every grant must name.
    own_key: corral_wire::auth::Key32,
    coordinator: Option<corral_wire::auth::Key32>,
    first_use: bool,
    /// Where pinned keys are kept (the spool directory, when durable).
    pins: Option<std::path::PathBuf>,
    /// The archiver key of the latest grant, for the uploader's receipt checks.
    archiver: tokio::sync::watch::Sender<Option<corral_wire::auth::Key32>>,
    /// Session ids of grants already used, with their expiry: a captured `OpenSession`
    /// replayed before it expires is refused.
    used: HashMap<String, u64>,
    refused: u64,
    logged: bool,
}

impl Trust {
    fn new(
        config: &WorkerConfig,
        pins: Option<std::path::PathBuf>,
        own_key: corral_wire::auth::Key32,
    ) -> Result<Trust, WorkerError> {
        let pinned = |name: &str| -> Result<Option<corral_wire::auth::Key32>, WorkerError> {
            match &pins {
                Some(dir) => corral_bus::keyfile::load_pinned(&dir.join(name))
                    .map_err(|e| WorkerError::Config(e.to_string())),
                None => Ok(None),
            }
        };
        let (coordinator, first_use) = match &config.coordinator_trust {
            CoordinatorTrust::Pinned(k) => (Some(*k), false),
            CoordinatorTrust::FirstUse => (pinned(PINNED_COORDINATOR_FILE)?, true),
        };
        let (archiver, _) = tokio::sync::watch::channel(pinned(PINNED_ARCHIVER_FILE)?);
        Ok(Trust {
            own_key,
            coordinator,
            first_use,
            pins,
            archiver,
            used: HashMap::new(),
            refused: 0,
            logged: false,
        })
    }

    /// Checks an `OpenSession`'s grant; `Err(reason)` is the refusal sent back.
    fn check(&mut self, worker_id: &str, open: &OpenSession) -> Result<(), String> {
        let result = self.problem(worker_id, open);
        if let Err(why) = &result {
            self.refused += 1;
            if !self.logged {
                self.logged = true;
                tracing::warn!(
                    why,
                    "refusing OpenSession: its grant does not hold (logged once; counted in the report)"
                );
            }
        }
        result
    }

    fn problem(&mut self, worker_id: &str, open: &OpenSession) -> Result<(), String> {
        use corral_wire::auth::{hash, hex};
        if cfg!(feature = "negative-control-no-verification") {
            return Ok(());
        }
        let g = &open.grant;
        // A pinned key that rotated hands over along the rotations the coordinator sends.
        let reached = self
            .coordinator
            .map(|k| corral_wire::provenance::follow_rotations(k, &open.coordinator_rotations));
        match reached {
            Some(k) => g.verify(&k).map_err(|e| format!("grant: {e}"))?,
            None if self.first_use => g.verify_self_signed().map_err(|e| format!("grant: {e}"))?,
            None => return Err("no coordinator key is trusted".into()),
        }
        let grant = &g.grant;
        if grant.worker_key != self.own_key {
            return Err(format!(
                "grant names worker key {}, this worker's key is {}",
                hex(&grant.worker_key),
                hex(&self.own_key)
            ));
        }
        open.worker_keys
            .verify_by(&g.signer)
            .map_err(|e| format!("worker key list: {e}"))?;
        if open
            .worker_keys
            .value
            .find(worker_id, &self.own_key, grant.issued_at_ns)
            .is_none()
        {
            return Err("the coordinator's key list does not hold this worker's key".into());
        }
        let a = &open.assignment;
        if grant.worker_id != worker_id {
            return Err(format!(
                "grant is for worker `{}`, not `{worker_id}`",
                grant.worker_id
            ));
        }
        let now = corral_wire::unix_now_ns();
        if now > grant.expires_at_ns {
            return Err(format!(
                "grant expired {:.1} s ago",
                (now - grant.expires_at_ns) as f64 / 1e9
            ));
        }
        let same = grant.operator_id == a.operator_id
            && grant.session_id == a.session_id
            && grant.worker_id == a.worker_id
            && grant.task_id == a.task_id
            && grant.embodiment == a.embodiment
            && grant.max_episodes == a.max_episodes
            && grant.lockstep == a.lockstep
            && grant.control_rate_hz.to_bits() == a.control_rate_hz.to_bits()
            && grant.proficiency == open.proficiency
            && grant.seed_base == open.seed_base
            && grant.limits == open.limits
            && grant.env_options_hash == hash(open.env_options.as_bytes())
            && grant.capability_hash == hash(&a.capability)
            && grant.event_key_hash == hash(&open.event_key);
        if !same {
            return Err("the request does not match its grant".into());
        }
        self.used.retain(|_, expires| *expires >= now);
        if self.used.contains_key(&grant.session_id) {
            return Err(format!("grant for `{}` already used", grant.session_id));
        }
        self.used
            .insert(grant.session_id.clone(), grant.expires_at_ns);
        if self.coordinator.is_none() {
            tracing::warn!(key = %hex(&g.signer), "trusting the coordinator key on first use (pin it with --coordinator-key)");
            self.coordinator = Some(g.signer);
            self.store(PINNED_COORDINATOR_FILE, &g.signer);
        } else if self.coordinator != Some(g.signer) {
            tracing::info!(key = %hex(&g.signer), "following the coordinator's key rotation");
            self.coordinator = Some(g.signer);
            if self.first_use {
                self.store(PINNED_COORDINATOR_FILE, &g.signer);
            }
        }
        if grant.archiver_key != [0; 32] && *self.archiver.borrow() != Some(grant.archiver_key) {
            tracing::info!(key = %hex(&grant.archiver_key), "archiver key from the coordinator's grant");
            self.archiver.send_replace(Some(grant.archiver_key));
            self.store(PINNED_ARCHIVER_FILE, &grant.archiver_key);
        }
        Ok(())
    }

    fn store(&self, name: &str, key: &corral_wire::auth::Key32) {
        if let Some(dir) = &self.pins
            && let Err(e) = corral_bus::keyfile::store_public_key(&dir.join(name), key)
        {
            tracing::warn!(error = %e, "pinned key not stored; it holds until the worker stops");
        }
    }
}

/// Checks whether a session can be opened here; `Err(reason)` is sent back to the coordinator.
fn open_session(
    config: &WorkerConfig,
    open: &OpenSession,
    sessions: &HashMap<String, SessionHandle>,
) -> Result<corral_sim::EnvSpec, String> {
    let a = &open.assignment;
    if !keys::is_valid_id(&a.session_id) {
        return Err(format!("invalid session id `{}`", a.session_id));
    }
    if sessions.contains_key(&a.session_id) {
        return Err(format!("session `{}` is already open here", a.session_id));
    }
    if sessions.len() >= config.capacity as usize {
        return Err(format!("worker full ({} sessions)", config.capacity));
    }
    let env = session::env_config(open)
        .and_then(|c| corral_sim::build_env(&c))
        .map_err(|e| e.to_string())?;
    let spec = env.spec().clone();
    if spec.embodiment != a.embodiment {
        return Err(format!(
            "task `{}` runs on `{}`, not `{}`",
            a.task_id, spec.embodiment, a.embodiment
        ));
    }
    // The simulator's time step is fixed per task: a different rate would make simulated time
    // and wall time disagree.
    if (a.control_rate_hz - spec.control_rate_hz).abs() > 1e-6 {
        return Err(format!(
            "task `{}` runs at {} Hz, not {} Hz",
            a.task_id, spec.control_rate_hz, a.control_rate_hz
        ));
    }
    Ok(spec)
}

/// Announces the worker to the coordinator, and again whenever a coordinator (re)appears;
/// each hello lists the sessions hosted at that moment (`hosted`).
async fn announce(
    bus: Bus,
    config: WorkerConfig,
    (worker_key, key_rotation): (
        corral_wire::auth::Key32,
        Option<corral_wire::provenance::Signed<corral_wire::provenance::KeyRotation>>,
    ),
    hosted: tokio::sync::watch::Receiver<Vec<String>>,
    cancel: CancellationToken,
) {
    let hello = || {
        Message::WorkerHello(WorkerHello {
            worker_id: config.worker_id.clone(),
            capacity: config.capacity,
            embodiments: embodiments(),
            active_sessions: hosted.borrow().clone(),
            software_version: corral_wire::SOFTWARE_VERSION.to_string(),
            worker_key,
            key_rotation: key_rotation.clone(),
        })
    };
    let hello_key = keys::coordinator_worker(&config.worker_id);
    let watch = match bus.watch_alive(keys::ALIVE_COORDINATOR).await {
        Ok(w) => w,
        Err(e) => {
            tracing::error!(error = %e, "cannot watch the coordinator's presence");
            return;
        }
    };
    loop {
        // Wait for a coordinator to be present, then say hello until it answers.
        loop {
            tokio::select! {
                () = cancel.cancelled() => return,
                presence = watch.recv() => match presence {
                    Some(corral_bus::Presence::Joined(_)) => break,
                    Some(corral_bus::Presence::Left(_)) => continue,
                    None => return,
                }
            }
        }
        let mut backoff = Duration::from_millis(100);
        loop {
            match bus
                .query(&hello_key, &hello(), Duration::from_secs(2))
                .await
            {
                Ok(Message::Ack) => {
                    tracing::info!(worker = %config.worker_id, "registered with the coordinator");
                    break;
                }
                Ok(Message::Refused { reason }) => {
                    // Another key for a known worker id without a hand-over: an operator has to
                    // act (corral keys rotate worker); asking again every 2 s costs nothing.
                    tracing::error!(reason = %reason, "the coordinator refuses this worker's key");
                }
                Ok(other) => tracing::warn!(reply = other.kind(), "unexpected reply to hello"),
                Err(e) => tracing::debug!(error = %e, "coordinator not answering yet"),
            }
            tokio::select! {
                () = cancel.cancelled() => return,
                () = tokio::time::sleep(backoff) => {}
            }
            backoff = (backoff * 2).min(Duration::from_secs(2));
        }
    }
}

/// Every embodiment some task runs on (not only the tasks' defaults), so plan lines such as
/// `reach` on `ur5` find a worker.
fn embodiments() -> Vec<String> {
    let mut out: Vec<String> = corral_sim::tasks()
        .iter()
        .flat_map(|t| corral_sim::embodiments_for(t).unwrap_or_default())
        .collect();
    out.sort();
    out.dedup();
    out
}
