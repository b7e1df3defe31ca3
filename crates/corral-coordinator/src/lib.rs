//! The coordinator: decides who collects what where, keeps operators within healthy session
//! limits, keeps the dataset diverse, and survives crashes without miscounting.
//!
//! - **Registry** ([`OperatorEntry`], [`hash_token`]): operators prove who they are with a token
//!   stored only as a salted BLAKE3 hash. The operator's identity in the dataset is the
//!   coordinator's, never what a client claims. Operators come from the config
//!   (`operators`) and from a registry file ([`RegistryFile`], `registry_path`, managed with
//!   `corral operators`), which is **reloaded without a restart**: on SIGHUP, and when its
//!   modification time, size or inode changes (checked once a second). A reload that fails is
//!   logged and the previous registry kept. A revoked or removed operator's next join is
//!   refused, and its open session is asked to close at the next episode boundary; a rotated
//!   token works from the reload on, the old one no longer.
//! - **Plan** ([`Plan`], `config/plan.toml`): per (task, embodiment) a target, a minimum of
//!   distinct operators and a maximum share per operator.
//! - **Assignment**: a join gets the plan line with the largest unreserved deficit that this
//!   operator may still contribute to (lines that still need this operator first; never past
//!   the operator's maximum share), on the live worker with the most free slots.
//! - **Session limits** ([`LimitsConfig`]): continuous stretch, mandatory break, daily cap,
//!   warning, grace; computed from the durable session history with an injected [`Clock`]. The
//!   worker enforces the limits it receives in `OpenSession.limits`; the coordinator refuses
//!   joins that break them and asks a worker to close a session that overruns.
//! - **Worker pool**: workers say hello and stay present through liveliness; when one leaves,
//!   each of its sessions loses its running episode (aborted, never counted) and is reopened on
//!   another worker, announced with `SessionEventKind::Reassigned` on the old session's events.
//! - **Durable state**: SQLite (`state_path`; in memory when `None`). After `kill -9` and a
//!   restart the counts are exactly those acknowledged; sessions open at the crash are cut.
//! - **Status**: `StatusRequest` on `corral/v1/coordinator/status` is answered with a
//!   [`Status`](corral_wire::coordinator_to_client::Status).
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_coordinator::CoordinatorError> {
//! use corral_coordinator::{run, CoordinatorConfig, OperatorEntry, Plan, PlanFile};
//! let plan = Plan::load(std::path::Path::new("config/plan.toml"))?;
//! let mut config = CoordinatorConfig::new(
//!     corral_bus::BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]),
//!     vec![OperatorEntry::with_token("alice", "s3cret", "better")?],
//!     plan,
//! );
//! config.state_path = Some("coordinator.db".into());
//! run(config, std::future::pending(), None).await?;
//! # Ok(()) }
//! ```

mod clock;
mod dashboard;
mod error;
mod guard;
mod limits;
mod plan;
mod registry;
mod registry_file;
mod state;
mod store;
pub mod worker_keys;

#[doc(hidden)]
pub mod bench;

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use corral_bus::{Bus, BusConfig, Presence, Qos, keys};
use corral_wire::Message;
use corral_wire::coordinator_to_client::Status;
use corral_wire::coordinator_to_worker::{CloseSession, OpenSessionReply};
use corral_wire::teleop_to_coordinator::{Join, JoinReply};
use corral_wire::worker_to_teleop::{SessionEvent, SessionEventKind};
use tokio::sync::watch;

pub use clock::{Clock, ManualClock, SystemClock};
pub use corral_plan::{DEFAULT_MAX_SHARE, Plan, PlanCount, PlanRow, PlanTask, SimplePlan};
pub use dashboard::serve as serve_dashboard;
pub use error::CoordinatorError;
pub use guard::{ArchiverTrust, Refusals};
pub use limits::LimitsConfig;
pub use plan::{PlanFile, env_options};
pub use registry::{
    OperatorEntry, SALT_LEN, TOKEN_CONTEXT, TokenHash, hash_token, hash_token_random,
};
pub use registry_file::{FileOperator, RegistryFile, TOKEN_BYTES, generate_token};
pub use state::Progress;
use state::{Decision, Lost, Proposal, State, StateConfig};

/// How long the coordinator waits for a worker to open a session.
const OPEN_TIMEOUT: Duration = Duration::from_secs(3);

/// Coordinator settings.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// How to join the bus.
    pub bus: BusConfig,
    /// Who may join (besides the registry file's operators).
    pub operators: Vec<OperatorEntry>,
    /// The registry file (`corral operators`), reloaded while running; `None`: only
    /// `operators`. An id in both is a configuration error.
    pub registry_path: Option<PathBuf>,
    /// What to collect.
    pub plan: Plan,
    /// Most episodes in one session (a session limit; the operator joins again for more).
    pub episodes_per_session: u32,
    /// Whether sessions run in lockstep (one step per action; scripted operators, benchmarks).
    pub lockstep: bool,
    /// Session time limits.
    pub limits: LimitsConfig,
    /// SQLite file of the durable state; `None`: in memory (tests, `corral up`).
    pub state_path: Option<PathBuf>,
    /// Serve the read-only status dashboard on this address.
    pub dashboard: Option<SocketAddr>,
    /// Wall clock of every time-dependent rule.
    pub clock: Arc<dyn Clock>,
    /// The key that signs session grants. `None`: the file `key_path`, made on first start.
    pub signing_key: Option<corral_wire::auth::SigningKey>,
    /// Where the signing key is kept (0600). `None`: `coordinator.key` beside the state
    /// database, or a key that lives only as long as the process when the state is in memory.
    pub key_path: Option<PathBuf>,
    /// Which archiver's commit receipts count.
    pub archiver_trust: ArchiverTrust,
    /// How long a grant stays valid for its worker to open the session.
    pub grant_ttl: Duration,
}

impl CoordinatorConfig {
    /// Defaults: 10 episodes per session, real time, default limits, in-memory state, no
    /// dashboard, the system clock.
    pub fn new(bus: BusConfig, operators: Vec<OperatorEntry>, plan: Plan) -> CoordinatorConfig {
        CoordinatorConfig {
            bus,
            operators,
            registry_path: None,
            plan,
            episodes_per_session: 10,
            lockstep: false,
            limits: LimitsConfig::default(),
            state_path: None,
            dashboard: None,
            clock: Arc::new(SystemClock),
            signing_key: None,
            key_path: None,
            archiver_trust: ArchiverTrust::FirstUse { pin_file: None },
            grant_ttl: Duration::from_secs(60),
        }
    }

    /// Signs with `keys.coordinator` and trusts exactly `keys.archiver` (one process).
    pub fn embedded(&mut self, keys: &corral_wire::auth::EmbeddedKeys) {
        self.signing_key = Some(keys.coordinator.clone());
        self.archiver_trust = ArchiverTrust::Pinned(keys.archiver.public());
    }

    /// Where the signing key lives: `key_path`, else beside the state database; `None` when
    /// neither is set (the key then lives only in memory).
    pub fn key_file(&self) -> Option<PathBuf> {
        self.key_path.clone().or_else(|| {
            self.state_path
                .as_ref()
                .map(|p| p.with_file_name("coordinator.key"))
        })
    }

    /// The file of the worker keys the coordinator trusts: `worker-keys.json` beside its key
    /// file; `None` (memory only) when it has no key file.
    pub fn worker_keys_file(&self) -> Option<PathBuf> {
        self.key_file()
            .map(|k| k.with_file_name(worker_keys::WORKER_KEYS_FILE))
    }

    /// The rotations of the coordinator key, oldest first, from the key file's history (none
    /// for a key given in the configuration or never rotated).
    pub fn key_rotations(
        &self,
        key: &corral_wire::auth::SigningKey,
    ) -> Result<
        Vec<corral_wire::provenance::Signed<corral_wire::provenance::KeyRotation>>,
        CoordinatorError,
    > {
        if self.signing_key.is_some() {
            return Ok(Vec::new());
        }
        let Some(path) = self.key_file() else {
            return Ok(Vec::new());
        };
        let history = corral_bus::keyfile::load_history(&path, "coordinator", key.public())?;
        history.decoded_rotations().map_err(|e| {
            CoordinatorError::Config(format!("key history of {}: {e}", path.display()))
        })
    }

    /// The signing key: given, loaded from [`CoordinatorConfig::key_file`] (made there, 0600,
    /// on first start), or fresh for this process.
    pub fn resolve_signing_key(&self) -> Result<corral_wire::auth::SigningKey, CoordinatorError> {
        if let Some(key) = &self.signing_key {
            return Ok(key.clone());
        }
        match self.key_file() {
            Some(path) => {
                let (key, created) = corral_bus::keyfile::load_or_create_signing_key(&path)?;
                if created {
                    tracing::info!(path = %path.display(), key = %corral_wire::auth::hex(&key.public()), "made the coordinator's signing key");
                }
                Ok(key)
            }
            None => corral_wire::auth::SigningKey::generate()
                .map_err(|e| CoordinatorError::Random(e.to_string())),
        }
    }

    /// Checks the configuration before anything runs (registry, plan against it, limits).
    pub fn validate(&self) -> Result<(), CoordinatorError> {
        self.checked_registry().map(|_| ())
    }

    fn checked_registry(&self) -> Result<registry::Registry, CoordinatorError> {
        if self.episodes_per_session == 0 {
            return Err(CoordinatorError::Config(
                "episodes_per_session must be at least 1".into(),
            ));
        }
        self.limits.validate().map_err(CoordinatorError::Config)?;
        let registry = self.load_registry()?;
        self.plan.validate()?;
        self.plan.check_operators(plan_operators(&registry))?;
        Ok(registry)
    }

    /// The inline operators and the registry file's (read now).
    fn load_registry(&self) -> Result<registry::Registry, CoordinatorError> {
        let file = self
            .registry_path
            .as_deref()
            .map(RegistryFile::load)
            .transpose()?;
        registry_file::combined(&self.operators, file.as_ref())
    }
}

/// The operators the plan's rules (`min_operators`, `max_share`) are checked against: the
/// registered ones and the revoked ones. Revoked operators count because their entries stay
/// in the registry file (they may have contributed episodes that still count), so revoking
/// someone never turns a valid configuration into one that refuses to start. The check fails
/// only at start; after a reload a plan that can no longer be met is a warning, because
/// refusing the reload would keep a revoked token working.
fn plan_operators(registry: &registry::Registry) -> usize {
    registry.len() + registry.revoked_len()
}

/// What identifies one version of the registry file: a save renames a new file over it (a
/// new inode), an edit in place changes its time or size. One `metadata` call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FileStamp {
    modified: Option<std::time::SystemTime>,
    len: u64,
    inode: u64,
}

fn file_stamp(path: &std::path::Path) -> Option<FileStamp> {
    let m = std::fs::metadata(path).ok()?;
    #[cfg(unix)]
    let inode = std::os::unix::fs::MetadataExt::ino(&m);
    #[cfg(not(unix))]
    let inode = 0;
    Some(FileStamp {
        modified: m.modified().ok(),
        len: m.len(),
        inode,
    })
}

/// SIGHUP, where there is such a thing and a registry file to reload.
#[cfg(unix)]
type Hangup = Option<tokio::signal::unix::Signal>;
#[cfg(not(unix))]
type Hangup = Option<std::convert::Infallible>;

fn hangup_signal(config: &CoordinatorConfig) -> Hangup {
    config.registry_path.as_ref()?;
    #[cfg(unix)]
    {
        // Registered only with a registry file: elsewhere (e.g. `corral up`) SIGHUP keeps its
        // default meaning.
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup()) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!(error = %e, "no SIGHUP handler; the registry file is still watched");
                None
            }
        }
    }
    #[cfg(not(unix))]
    None
}

async fn hangup(signal: &mut Hangup) -> Option<()> {
    match signal {
        #[cfg(unix)]
        Some(s) => s.recv().await,
        #[cfg(not(unix))]
        Some(never) => match *never {},
        None => std::future::pending().await,
    }
}

/// Reloads the registry (`why`: what prompted it). On failure the previous registry stays and
/// the error is logged. Operators no longer registered who have a session open get that
/// session closed at its next episode boundary.
fn reload_registry(config: &CoordinatorConfig, state: &mut State, bus: &Bus, why: &str) {
    let registry = match config.load_registry() {
        Ok(r) => r,
        Err(e) => {
            tracing::error!(error = %e, why, "operator registry not reloaded; keeping the previous one");
            return;
        }
    };
    if let Err(e) = config.plan.check_operators(plan_operators(&registry)) {
        tracing::warn!(error = %e, "after this reload the plan's operator rules cannot all be met; collecting anyway");
    }
    let operators = registry.len();
    for operator in state.replace_registry(registry) {
        if let Some((session_id, worker)) = state.open_session(&operator) {
            tracing::warn!(operator = %operator, session = %session_id, worker = %worker, "operator revoked with a session open; it closes at the next episode boundary");
            request_close(bus, &worker, session_id, "operator revoked", true);
        }
    }
    tracing::info!(operators, why, "operator registry reloaded");
}

/// Runs the coordinator until `shutdown` resolves. `progress`, if given, receives the plan's
/// progress after every change (used by `corral up` to know when collection is done).
pub async fn run(
    config: CoordinatorConfig,
    shutdown: impl Future<Output = ()> + Send,
    progress: Option<watch::Sender<Progress>>,
) -> Result<Progress, CoordinatorError> {
    let registry = config.checked_registry()?;
    let clock = config.clock.clone();
    let mut state = State::open(
        StateConfig {
            plan: config.plan.clone(),
            limits: config.limits,
            per_session: config.episodes_per_session,
            lockstep: config.lockstep,
            registry,
        },
        config.state_path.as_deref(),
        clock.now_ns(),
    )?;
    let signing_key = config.resolve_signing_key()?;
    let rotations = config.key_rotations(&signing_key)?;
    let mut guard = guard::Guard::new(
        signing_key,
        rotations,
        worker_keys::WorkerKeys::open(config.worker_keys_file())?,
        config.bus.tls.is_some(),
        config.archiver_trust.clone(),
        u64::try_from(config.grant_ttl.as_nanos()).unwrap_or(u64::MAX),
    )?;
    tracing::info!(key = %corral_wire::auth::hex(&guard.public_key()), "coordinator signing key");
    let bus = Bus::open(&config.bus).await?;
    let archivers = bus.queryable(keys::COORDINATOR_ARCHIVER, 8).await?;
    let joins = bus.queryable(keys::COORDINATOR_JOINS, 64).await?;
    let own_statuses = bus.queryable(keys::COORDINATOR_STATUSES, 16).await?;
    let hellos = bus.queryable(keys::COORDINATOR_WORKERS, 64).await?;
    let reports = bus.queryable(keys::COORDINATOR_EPISODE, 256).await?;
    let statuses = bus.queryable(keys::COORDINATOR_STATUS, 16).await?;
    let mut events = bus.subscribe_queue(keys::ALL_SESSION_EVENTS, 1024).await?;
    let workers_alive = bus.watch_alive(keys::ALIVE_WORKERS).await?;
    let _alive = bus.alive(keys::ALIVE_COORDINATOR).await?;
    let (status_tx, _status_rx) = watch::channel(state.status(clock.now_ns()));
    let (dashboard_stop, dashboard) = start_dashboard(&config, &status_tx).await?;
    let publish = |state: &State, guard: &guard::Guard| {
        if let Some(tx) = &progress {
            let mut p = state.progress();
            p.refused = guard.refusals().clone();
            tx.send_replace(p);
        }
        status_tx.send_replace(state.status(clock.now_ns()));
    };
    publish(&state, &guard);
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut registry_stamp = config.registry_path.as_deref().and_then(file_stamp);
    let mut hangups = hangup_signal(&config);
    tracing::info!(state = %config.state_path.as_ref().map_or(":memory:".into(), |p| p.display().to_string()), "coordinator ready");
    tokio::pin!(shutdown);
    let result = loop {
        tokio::select! {
            () = &mut shutdown => break Ok(()),
            Some(request) = joins.recv() => {
                let reply = match &request.message {
                    Message::Join(join) if keys::last_chunk(request.key()) != join.operator_id => {
                        tracing::warn!(operator = %join.operator_id, key = %request.key(), "join on another operator's key refused");
                        Message::JoinReply(JoinReply::Refused {
                            reason: format!("a join for `{}` must be sent on {}", join.operator_id, keys::coordinator_join(&join.operator_id)),
                        })
                    }
                    Message::Join(join) => match handle_join(&bus, &mut state, &mut guard, clock.as_ref(), join).await {
                        Ok(reply) => reply,
                        Err(e) => break Err(e),
                    },
                    other => Message::Refused { reason: format!("join does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "join reply not sent");
                }
                publish(&state, &guard);
            }
            Some(request) = hellos.recv() => {
                let reply = match &request.message {
                    Message::WorkerHello(hello) if keys::last_chunk(request.key()) != hello.worker_id => Message::Refused {
                        reason: format!("the hello of `{}` must be sent on {}", hello.worker_id, keys::coordinator_worker(&hello.worker_id)),
                    },
                    Message::WorkerHello(hello) if keys::is_valid_id(&hello.worker_id) => match guard.worker_hello(hello, clock.now_ns()) {
                        Err(reason) => Message::Refused { reason },
                        Ok(()) => {
                            tracing::info!(worker = %hello.worker_id, capacity = hello.capacity, "worker joined");
                            for session_id in state.worker_hello(hello) {
                                close_on_worker(&bus, &hello.worker_id, session_id, "the coordinator restarted; join again");
                            }
                            Message::Ack
                        }
                    },
                    Message::WorkerHello(hello) => Message::Refused { reason: format!("invalid worker id `{}`", hello.worker_id) },
                    other => Message::Refused { reason: format!("worker hello does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "hello reply not sent");
                }
                publish(&state, &guard);
            }
            Some(request) = archivers.recv() => {
                let reply = match &request.message {
                    Message::ArchiverHello(hello) => match guard.archiver_hello(hello) {
                        Ok(()) => Message::Ack,
                        Err(reason) => Message::Refused { reason },
                    },
                    other => Message::Refused { reason: format!("archiver hello does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "archiver hello reply not sent");
                }
            }
            Some(request) = reports.recv() => {
                let reply = match &request.message {
                    Message::EpisodeReport(report) => match guard.receipt(keys::COORDINATOR_EPISODE, report) {
                        // Without the archiver's signed receipt a report proves nothing: it is
                        // acknowledged (so honest senders stop retrying) and changes nothing.
                        None => {
                            publish(&state, &guard);
                            Message::Ack
                        }
                        Some(receipt) => {
                        let report = counted_report(report, receipt);
                        match state.episode_report(&report, clock.now_ns()) {
                            Ok(effect) => {
                                tracing::debug!(episode = %report.meta.episode_id, ?effect, "episode report");
                                Message::Ack
                            }
                            Err(e) => {
                                // Not acknowledged: the worker retries against the next coordinator.
                                let _ = request.reply(&Message::Refused { reason: "coordinator state unavailable".into() }).await;
                                break Err(e);
                            }
                        }
                        }
                    },
                    other => Message::Refused { reason: format!("episode report does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "report reply not sent");
                }
                publish(&state, &guard);
            }
            Some(request) = own_statuses.recv() => {
                let operator = keys::last_chunk(request.key()).to_string();
                let reply = match &request.message {
                    Message::StatusRequest => {
                        let mut status = state.status(clock.now_ns());
                        status.operators.retain(|o| o.operator_id == operator);
                        Message::Status(Box::new(status))
                    }
                    other => Message::Refused { reason: format!("status does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "status reply not sent");
                }
            }
            Some(request) = statuses.recv() => {
                let reply = match &request.message {
                    Message::StatusRequest => Message::Status(Box::new(state.status(clock.now_ns()))),
                    other => Message::Refused { reason: format!("status does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "status reply not sent");
                }
            }
            Some(received) = events.recv() => {
                let Message::SessionEvent(ev) = received.message else { continue };
                if matches!(ev.kind, SessionEventKind::Reassigned { .. }) {
                    // Our own announcement, echoed back.
                    continue;
                }
                if !guard.check_event(&received.key, &ev) {
                    publish(&state, &guard);
                    continue;
                }
                match &ev.kind {
                    SessionEventKind::SessionClosed { reason, episodes_recorded } => {
                        tracing::info!(session = %ev.session_id, reason = %reason, "session closed");
                        if let Err(e) = state.session_closed(&ev.session_id, *episodes_recorded, reason, clock.now_ns()) {
                            break Err(e);
                        }
                        guard.forget(&ev.session_id);
                        publish(&state, &guard);
                    }
                    SessionEventKind::EpisodeStarted { episode_id, .. } => state.episode_started(&ev.session_id, episode_id),
                    SessionEventKind::EpisodeEnded { episode_id, .. } => state.episode_ended(&ev.session_id, episode_id),
                    _ => {}
                }
            }
            Some(presence) = workers_alive.recv() => {
                if let Presence::Left(key) = presence {
                    let worker = keys::last_chunk(&key).to_string();
                    let lost = match state.worker_left(&worker, clock.now_ns()) {
                        Ok(lost) => lost,
                        Err(e) => break Err(e),
                    };
                    if lost.is_empty() {
                        tracing::info!(worker = %worker, "worker left");
                    } else {
                        tracing::warn!(worker = %worker, sessions = lost.len(), "worker left with sessions open; reassigning them");
                    }
                    let mut failed = None;
                    for l in lost {
                        if let Err(e) = reassign(&bus, &mut state, &mut guard, clock.as_ref(), &l).await {
                            failed = Some(e);
                            break;
                        }
                    }
                    if let Some(e) = failed {
                        break Err(e);
                    }
                    publish(&state, &guard);
                }
            }
            Some(()) = hangup(&mut hangups) => {
                // Stamped first: a change made during the reload is seen at the next tick.
                registry_stamp = config.registry_path.as_deref().and_then(file_stamp);
                reload_registry(&config, &mut state, &bus, "SIGHUP");
                publish(&state, &guard);
            }
            _ = tick.tick() => {
                if let Some(path) = config.registry_path.as_deref() {
                    let stamp = file_stamp(path);
                    if stamp != registry_stamp {
                        registry_stamp = stamp;
                        reload_registry(&config, &mut state, &bus, "the file changed");
                        publish(&state, &guard);
                    }
                }
                for (session_id, worker) in state.overdue(clock.now_ns()) {
                    tracing::warn!(session = %session_id, worker = %worker, "session past its time limit and grace; closing it");
                    close_on_worker(&bus, &worker, session_id, "session time limit reached");
                }
                // Time left changes with time.
                status_tx.send_replace(state.status(clock.now_ns()));
            }
        }
    };
    let final_progress = state.progress();
    if let Some(stop) = dashboard_stop {
        let _ = stop.send(());
    }
    if let Some(task) = dashboard {
        match task.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(error = %e, "dashboard failed"),
            Err(e) => tracing::warn!(error = %e, "dashboard task failed"),
        }
    }
    bus.close().await;
    result.map(|()| final_progress)
}

/// A report as the state machine counts it: the receipt's tags, not the report's.
fn counted_report(
    report: &corral_wire::worker_to_coordinator::EpisodeReport,
    receipt: &corral_wire::auth::CommitReceipt,
) -> corral_wire::worker_to_coordinator::EpisodeReport {
    let mut meta = report.meta.clone();
    meta.episode_id = receipt.episode_id.clone();
    meta.session_id = receipt.session_id.clone();
    meta.operator_id = receipt.operator_id.clone();
    meta.task_id = receipt.task_id.clone();
    meta.embodiment = receipt.embodiment.clone();
    meta.outcome = receipt.outcome;
    meta.success = receipt.success;
    meta.length = receipt.length;
    corral_wire::worker_to_coordinator::EpisodeReport {
        meta,
        committed: !receipt.quarantined,
        receipt: None,
    }
}

type DashboardTask = tokio::task::JoinHandle<std::io::Result<()>>;

/// Starts the dashboard if configured (binding first, so a taken address fails `run`); returns
/// its stop signal and task.
async fn start_dashboard(
    config: &CoordinatorConfig,
    status: &watch::Sender<Status>,
) -> Result<
    (
        Option<tokio::sync::oneshot::Sender<()>>,
        Option<DashboardTask>,
    ),
    CoordinatorError,
> {
    let Some(addr) = config.dashboard else {
        return Ok((None, None));
    };
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|source| CoordinatorError::Dashboard { addr, source })?;
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(dashboard::serve(listener, status.subscribe(), async move {
        let _ = rx.await;
    }));
    Ok((Some(tx), Some(task)))
}

/// Asks a worker to close a session now, without holding up the coordinator's loop.
fn close_on_worker(bus: &Bus, worker: &str, session_id: String, reason: &str) {
    request_close(bus, worker, session_id, reason, false);
}

/// Asks a worker to close a session, now or (`after_episode`) at its next episode boundary,
/// without holding up the coordinator's loop.
pub(crate) fn request_close(
    bus: &Bus,
    worker: &str,
    session_id: String,
    reason: &str,
    after_episode: bool,
) {
    let bus = bus.clone();
    let key = keys::worker_control(worker);
    let message = Message::CloseSession(CloseSession {
        session_id: session_id.clone(),
        reason: reason.to_string(),
        after_episode,
    });
    tokio::spawn(async move {
        if let Err(e) = bus.query(&key, &message, OPEN_TIMEOUT).await {
            tracing::warn!(session = %session_id, error = %e, "close request not delivered");
        }
    });
}

/// Opens `p` on the first candidate worker that accepts it.
async fn open_on_workers(
    bus: &Bus,
    state: &mut State,
    guard: &mut guard::Guard,
    clock: &dyn Clock,
    p: &Proposal,
) -> Result<Option<corral_wire::teleop_to_coordinator::Assignment>, CoordinatorError> {
    for worker_id in &p.workers {
        // The plan line's simulator options (randomisation, cameras).
        let Some(granted) = guard.grant(
            &state.assignment(p, worker_id),
            &p.proficiency,
            p.seed_base,
            p.limits,
            state.env_options(p.row),
            clock.now_ns(),
        )?
        else {
            tracing::warn!(worker = %worker_id, "no trusted key for the worker; not granting it a session");
            continue;
        };
        let assignment = granted.open.assignment.clone();
        let open = Message::OpenSession(Box::new(granted.open));
        match bus
            .query(&keys::worker_control(worker_id), &open, OPEN_TIMEOUT)
            .await
        {
            Ok(Message::OpenSessionReply(OpenSessionReply::Opened {
                instruction,
                action_space,
            })) => {
                let assignment = corral_wire::teleop_to_coordinator::Assignment {
                    instruction,
                    action_space,
                    ..assignment
                };
                state.session_opened(p, &assignment, clock.now_ns())?;
                tracing::info!(operator = %p.operator_id, session = %p.session_id, worker = %worker_id, task = %assignment.task_id, episodes = p.episodes, "session assigned");
                return Ok(Some(assignment));
            }
            Ok(Message::OpenSessionReply(OpenSessionReply::Refused { reason })) => {
                tracing::warn!(worker = %worker_id, reason = %reason, "worker refused a session");
            }
            Ok(other) => {
                tracing::warn!(worker = %worker_id, reply = other.kind(), "unexpected reply to open session")
            }
            Err(e) => {
                tracing::warn!(worker = %worker_id, error = %e, "worker did not open the session")
            }
        }
        // Not opened: its secrets are of no use to anyone. (A worker that opened it but whose
        // reply was lost closes it once its operator never shows up.)
        guard.forget(&p.session_id);
    }
    Ok(None)
}

async fn handle_join(
    bus: &Bus,
    state: &mut State,
    guard: &mut guard::Guard,
    clock: &dyn Clock,
    join: &Join,
) -> Result<Message, CoordinatorError> {
    if guard.archiver_key().is_none() {
        // A session whose episodes no worker could see committed would only fill its spool.
        return Ok(Message::JoinReply(JoinReply::NoWork {
            reason: "waiting for the archiver to announce its key".into(),
            retry: true,
        }));
    }
    let p = match state.decide(&join.operator_id, &join.token, clock.now_ns()) {
        Decision::Assign(p) => p,
        Decision::Refuse(reason) => {
            tracing::warn!(operator = %join.operator_id, reason = %reason, "join refused");
            return Ok(Message::JoinReply(JoinReply::Refused { reason }));
        }
        Decision::NoWork { reason, retry } => {
            tracing::debug!(operator = %join.operator_id, reason = %reason, "no work");
            return Ok(Message::JoinReply(JoinReply::NoWork { reason, retry }));
        }
        Decision::StillOpen {
            session_id,
            worker_id,
        } => {
            // The operator proved who it is: a client that restarted (and lost the session's
            // capability) gets a new session once the old one is closed.
            tracing::info!(operator = %join.operator_id, session = %session_id, "join while a session is open; closing it");
            if !worker_id.is_empty() {
                close_on_worker(
                    bus,
                    &worker_id,
                    session_id.clone(),
                    "the operator joined again; a new session replaces this one",
                );
            }
            return Ok(Message::JoinReply(JoinReply::NoWork {
                reason: format!("closing your previous session `{session_id}`; retry"),
                retry: true,
            }));
        }
    };
    if p.workers.is_empty() {
        return Ok(Message::JoinReply(JoinReply::NoWork {
            reason: format!("no worker free for `{}`", state.plan_row(p.row).embodiment),
            retry: true,
        }));
    }
    Ok(match open_on_workers(bus, state, guard, clock, &p).await? {
        Some(a) => Message::JoinReply(JoinReply::Assigned(a)),
        None => Message::JoinReply(JoinReply::NoWork {
            reason: "no worker could open the session".into(),
            retry: true,
        }),
    })
}

/// Reopens a session lost with its worker and tells the operator on the old session's events;
/// if it cannot be reopened, tells the operator the old session is closed (so it joins again).
async fn reassign(
    bus: &Bus,
    state: &mut State,
    guard: &mut guard::Guard,
    clock: &dyn Clock,
    lost: &Lost,
) -> Result<(), CoordinatorError> {
    let opened = match state.replacement(lost, clock.now_ns()) {
        Some(p) => open_on_workers(bus, state, guard, clock, &p).await?,
        None => None,
    };
    let kind = match opened {
        Some(assignment) => {
            tracing::info!(old = %lost.session_id, new = %assignment.session_id, worker = %assignment.worker_id, "session reassigned");
            // The old session's event key is readable by whoever may subscribe to it: the new
            // capability travels sealed with the old one, which only the operator holds.
            SessionEventKind::Reassigned {
                assignment: guard.sealed_for(&lost.session_id, &assignment),
            }
        }
        None => {
            tracing::warn!(session = %lost.session_id, operator = %lost.operator_id, "lost session not reopened (no work or no worker)");
            SessionEventKind::SessionClosed {
                reason: "worker lost; join again".into(),
                episodes_recorded: lost.recorded,
            }
        }
    };
    let mut event = Message::SessionEvent(SessionEvent {
        session_id: lost.session_id.clone(),
        at_ns: clock.now_ns(),
        kind,
        mac: [0; 32],
    });
    guard.seal_event(&mut event, &lost.session_id);
    guard.forget(&lost.session_id);
    match bus
        .publisher(
            &keys::session_event(&lost.operator_id, &lost.session_id),
            Qos::Reliable,
        )
        .await
    {
        Ok(p) => {
            if let Err(e) = p.put(&event).await {
                tracing::warn!(session = %lost.session_id, error = %e, "reassignment not announced");
            }
        }
        Err(e) => {
            tracing::warn!(session = %lost.session_id, error = %e, "reassignment not announced")
        }
    }
    Ok(())
}
