//! The coordinator: decides who collects what where, keeps operators within healthy session
//! limits, keeps the dataset diverse, and survives crashes without miscounting.
//!
//! - **Registry** ([`OperatorEntry`], [`hash_token`]): operators prove who they are with a token
//!   stored only as a salted BLAKE3 hash. The operator's identity in the dataset is the
//!   coordinator's, never what a client claims.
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
//! use corral_coordinator::{run, CoordinatorConfig, OperatorEntry, Plan};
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
mod limits;
mod plan;
mod registry;
mod state;
mod store;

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
use corral_wire::coordinator_to_worker::{CloseSession, OpenSession, OpenSessionReply};
use corral_wire::teleop_to_coordinator::{Join, JoinReply};
use corral_wire::worker_to_teleop::{SessionEvent, SessionEventKind};
use tokio::sync::watch;

pub use clock::{Clock, ManualClock, SystemClock};
pub use dashboard::serve as serve_dashboard;
pub use error::CoordinatorError;
pub use limits::LimitsConfig;
pub use plan::{DEFAULT_MAX_SHARE, Plan, PlanCount, PlanRow, PlanTask, SimplePlan};
pub use registry::{
    OperatorEntry, SALT_LEN, TOKEN_CONTEXT, TokenHash, hash_token, hash_token_random,
};
pub use state::Progress;
use state::{Decision, Lost, Proposal, State, StateConfig};

/// How long the coordinator waits for a worker to open a session.
const OPEN_TIMEOUT: Duration = Duration::from_secs(3);

/// Coordinator settings.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// How to join the bus.
    pub bus: BusConfig,
    /// Who may join.
    pub operators: Vec<OperatorEntry>,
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
}

impl CoordinatorConfig {
    /// Defaults: 10 episodes per session, real time, default limits, in-memory state, no
    /// dashboard, the system clock.
    pub fn new(bus: BusConfig, operators: Vec<OperatorEntry>, plan: Plan) -> CoordinatorConfig {
        CoordinatorConfig {
            bus,
            operators,
            plan,
            episodes_per_session: 10,
            lockstep: false,
            limits: LimitsConfig::default(),
            state_path: None,
            dashboard: None,
            clock: Arc::new(SystemClock),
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
        let registry = registry::Registry::new(&self.operators)?;
        self.plan.validate()?;
        self.plan.check_operators(registry.len())?;
        Ok(registry)
    }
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
    let bus = Bus::open(&config.bus).await?;
    let joins = bus.queryable(keys::COORDINATOR_JOIN, 64).await?;
    let hellos = bus.queryable(keys::COORDINATOR_WORKER, 64).await?;
    let reports = bus.queryable(keys::COORDINATOR_EPISODE, 256).await?;
    let statuses = bus.queryable(keys::COORDINATOR_STATUS, 16).await?;
    let mut events = bus.subscribe_queue(keys::ALL_SESSION_EVENTS, 1024).await?;
    let workers_alive = bus.watch_alive(keys::ALIVE_WORKERS).await?;
    let _alive = bus.alive(keys::ALIVE_COORDINATOR).await?;
    let (status_tx, _status_rx) = watch::channel(state.status(clock.now_ns()));
    let (dashboard_stop, dashboard) = start_dashboard(&config, &status_tx).await?;
    let publish = |state: &State| {
        if let Some(tx) = &progress {
            tx.send_replace(state.progress());
        }
        status_tx.send_replace(state.status(clock.now_ns()));
    };
    publish(&state);
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tracing::info!(state = %config.state_path.as_ref().map_or(":memory:".into(), |p| p.display().to_string()), "coordinator ready");
    tokio::pin!(shutdown);
    let result = loop {
        tokio::select! {
            () = &mut shutdown => break Ok(()),
            Some(request) = joins.recv() => {
                let reply = match &request.message {
                    Message::Join(join) => match handle_join(&bus, &mut state, clock.as_ref(), join).await {
                        Ok(reply) => reply,
                        Err(e) => break Err(e),
                    },
                    other => Message::Refused { reason: format!("join does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "join reply not sent");
                }
                publish(&state);
            }
            Some(request) = hellos.recv() => {
                let reply = match &request.message {
                    Message::WorkerHello(hello) if keys::is_valid_id(&hello.worker_id) => {
                        tracing::info!(worker = %hello.worker_id, capacity = hello.capacity, "worker joined");
                        for session_id in state.worker_hello(hello) {
                            close_on_worker(&bus, &hello.worker_id, session_id, "the coordinator restarted; join again");
                        }
                        Message::Ack
                    }
                    Message::WorkerHello(hello) => Message::Refused { reason: format!("invalid worker id `{}`", hello.worker_id) },
                    other => Message::Refused { reason: format!("worker hello does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "hello reply not sent");
                }
                publish(&state);
            }
            Some(request) = reports.recv() => {
                let reply = match &request.message {
                    Message::EpisodeReport(report) => {
                        match state.episode_report(report, clock.now_ns()) {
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
                    other => Message::Refused { reason: format!("episode report does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "report reply not sent");
                }
                publish(&state);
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
                match &ev.kind {
                    SessionEventKind::SessionClosed { reason, episodes_recorded } => {
                        tracing::info!(session = %ev.session_id, reason = %reason, "session closed");
                        if let Err(e) = state.session_closed(&ev.session_id, *episodes_recorded, reason, clock.now_ns()) {
                            break Err(e);
                        }
                        publish(&state);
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
                        if let Err(e) = reassign(&bus, &mut state, clock.as_ref(), &l).await {
                            failed = Some(e);
                            break;
                        }
                    }
                    if let Some(e) = failed {
                        break Err(e);
                    }
                    publish(&state);
                }
            }
            _ = tick.tick() => {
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

/// Asks a worker to close a session, without holding up the coordinator's loop.
fn close_on_worker(bus: &Bus, worker: &str, session_id: String, reason: &str) {
    let bus = bus.clone();
    let key = keys::worker_control(worker);
    let message = Message::CloseSession(CloseSession {
        session_id: session_id.clone(),
        reason: reason.to_string(),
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
    clock: &dyn Clock,
    p: &Proposal,
) -> Result<Option<corral_wire::teleop_to_coordinator::Assignment>, CoordinatorError> {
    for worker_id in &p.workers {
        let assignment = state.assignment(p, worker_id);
        let open = Message::OpenSession(OpenSession {
            assignment: assignment.clone(),
            proficiency: p.proficiency.clone(),
            seed_base: p.seed_base,
            limits: p.limits,
            // The plan line's simulator options (randomisation, cameras).
            env_options: state.env_options(p.row),
        });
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
    }
    Ok(None)
}

async fn handle_join(
    bus: &Bus,
    state: &mut State,
    clock: &dyn Clock,
    join: &Join,
) -> Result<Message, CoordinatorError> {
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
    };
    if p.workers.is_empty() {
        return Ok(Message::JoinReply(JoinReply::NoWork {
            reason: format!("no worker free for `{}`", state.plan_row(p.row).embodiment),
            retry: true,
        }));
    }
    Ok(match open_on_workers(bus, state, clock, &p).await? {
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
    clock: &dyn Clock,
    lost: &Lost,
) -> Result<(), CoordinatorError> {
    let opened = match state.replacement(lost, clock.now_ns()) {
        Some(p) => open_on_workers(bus, state, clock, &p).await?,
        None => None,
    };
    let kind = match opened {
        Some(assignment) => {
            tracing::info!(old = %lost.session_id, new = %assignment.session_id, worker = %assignment.worker_id, "session reassigned");
            SessionEventKind::Reassigned { assignment }
        }
        None => {
            tracing::warn!(session = %lost.session_id, operator = %lost.operator_id, "lost session not reopened (no work or no worker)");
            SessionEventKind::SessionClosed {
                reason: "worker lost; join again".into(),
                episodes_recorded: lost.recorded,
            }
        }
    };
    let event = Message::SessionEvent(SessionEvent {
        session_id: lost.session_id.clone(),
        at_ns: clock.now_ns(),
        kind,
    });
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
