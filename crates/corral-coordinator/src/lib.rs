//! The coordinator: decides who collects what where.
//!
//! It accepts operator joins (a Zenoh query), checks the operator against its registry, picks
//! the task with the largest deficit in the collection plan, picks the live worker with the most
//! free slots that can simulate that task's robot, opens the session there and answers the
//! operator with its [`Assignment`]. Workers announce themselves with a hello and stay present
//! through a liveliness token; a worker whose token disappears is dropped from the pool and its
//! open sessions are released. Episodes count towards the plan only when a worker reports them
//! committed by the archiver.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_coordinator::CoordinatorError> {
//! use corral_coordinator::{run, CoordinatorConfig, OperatorEntry, Plan, PlanTask};
//! let config = CoordinatorConfig {
//!     bus: corral_bus::BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]),
//!     operators: vec![OperatorEntry { id: "alice".into(), token: "s3cret".into(), proficiency: "better".into() }],
//!     plan: Plan { tasks: vec![PlanTask { task_id: "pendulum-swingup".into(), embodiment: "pendulum".into(), target_episodes: 10, control_rate_hz: 20.0 }] },
//!     episodes_per_session: 5,
//!     lockstep: false,
//! };
//! run(config, std::future::pending(), None).await?;
//! # Ok(()) }
//! ```
//!
//! Not yet here (later work): durable state, session time limits, operator diversity rules,
//! reassignment when a worker dies mid-episode.

mod error;
mod state;

use std::future::Future;
use std::time::Duration;

use corral_bus::{Bus, BusConfig, Presence, keys};
use corral_wire::Message;
use corral_wire::coordinator_to_worker::{OpenSession, OpenSessionReply};
use corral_wire::teleop_to_coordinator::{Assignment, Join, JoinReply};
use corral_wire::worker_to_teleop::SessionEventKind;
use serde::{Deserialize, Serialize};
use tokio::sync::watch;

pub use error::CoordinatorError;
pub use state::Progress;
use state::State;

/// One operator of the registry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorEntry {
    /// Operator id (letters, digits, `-`, `_`, `.`).
    pub id: String,
    /// Secret the operator's client presents when joining.
    pub token: String,
    /// Proficiency label copied into every episode, e.g. `worse`, `okay`, `better`.
    #[serde(default)]
    pub proficiency: String,
}

/// One line of the collection plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanTask {
    /// Task id, e.g. `pendulum-swingup`.
    pub task_id: String,
    /// Robot that performs it, e.g. `pendulum`.
    pub embodiment: String,
    /// Committed episodes wanted.
    pub target_episodes: u32,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
}

/// The collection plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Tasks to collect.
    pub tasks: Vec<PlanTask>,
}

/// Coordinator settings.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// How to join the bus.
    pub bus: BusConfig,
    /// Who may join.
    pub operators: Vec<OperatorEntry>,
    /// What to collect.
    pub plan: Plan,
    /// Most episodes in one session.
    pub episodes_per_session: u32,
    /// Whether sessions run in lockstep (one step per action; scripted operators, benchmarks).
    pub lockstep: bool,
}

impl CoordinatorConfig {
    /// Checks the configuration before anything runs.
    pub fn validate(&self) -> Result<(), CoordinatorError> {
        let bad = |m: String| Err(CoordinatorError::Config(m));
        if self.episodes_per_session == 0 {
            return bad("episodes_per_session must be at least 1".into());
        }
        let mut seen = std::collections::HashSet::new();
        for op in &self.operators {
            if !keys::is_valid_id(&op.id) {
                return bad(format!(
                    "operator id `{}` must be letters, digits, `-`, `_`, `.`",
                    op.id
                ));
            }
            if op.token.is_empty() {
                return bad(format!("operator `{}` has an empty token", op.id));
            }
            if !seen.insert(op.id.as_str()) {
                return bad(format!("operator `{}` is listed twice", op.id));
            }
        }
        if self.plan.tasks.is_empty() {
            return bad("the plan has no tasks".into());
        }
        for t in &self.plan.tasks {
            if !(t.control_rate_hz.is_finite() && t.control_rate_hz > 0.0) {
                return bad(format!(
                    "task `{}`: control rate must be positive",
                    t.task_id
                ));
            }
        }
        Ok(())
    }
}

/// Runs the coordinator until `shutdown` resolves. `progress`, if given, receives the plan's
/// progress after every change (used by `corral up` to know when collection is done).
pub async fn run(
    config: CoordinatorConfig,
    shutdown: impl Future<Output = ()> + Send,
    progress: Option<watch::Sender<Progress>>,
) -> Result<Progress, CoordinatorError> {
    config.validate()?;
    let bus = Bus::open(&config.bus).await?;
    let joins = bus.queryable(keys::COORDINATOR_JOIN, 64).await?;
    let hellos = bus.queryable(keys::COORDINATOR_WORKER, 64).await?;
    let reports = bus.queryable(keys::COORDINATOR_EPISODE, 256).await?;
    let mut events = bus.subscribe_queue(keys::ALL_SESSION_EVENTS, 1024).await?;
    let workers_alive = bus.watch_alive(keys::ALIVE_WORKERS).await?;
    let _alive = bus.alive(keys::ALIVE_COORDINATOR).await?;
    let mut state = State::new(&config);
    let publish = |state: &State| {
        if let Some(tx) = &progress {
            tx.send_replace(state.progress());
        }
    };
    publish(&state);
    tracing::info!("coordinator ready");
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            Some(request) = joins.recv() => {
                let reply = match &request.message {
                    Message::Join(join) => handle_join(&bus, &config, &mut state, join).await,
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
                        state.worker_hello(hello);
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
                        state.episode_report(report);
                        Message::Ack
                    }
                    other => Message::Refused { reason: format!("episode report does not accept {}", other.kind()) },
                };
                if let Err(e) = request.reply(&reply).await {
                    tracing::warn!(error = %e, "report reply not sent");
                }
                publish(&state);
            }
            Some(received) = events.recv() => {
                if let Message::SessionEvent(ev) = received.message
                    && let SessionEventKind::SessionClosed { reason, episodes_recorded } = &ev.kind
                {
                    tracing::info!(session = %ev.session_id, reason = %reason, "session closed");
                    state.session_closed(&ev.session_id, *episodes_recorded);
                    publish(&state);
                }
            }
            Some(presence) = workers_alive.recv() => {
                if let Presence::Left(key) = presence {
                    let worker = keys::last_chunk(&key).to_string();
                    match state.worker_left(&worker) {
                        0 => tracing::info!(worker = %worker, "worker left"),
                        n => tracing::warn!(worker = %worker, sessions = n, "worker left with sessions open; they are lost"),
                    }
                    publish(&state);
                }
            }
        }
    }
    let final_progress = state.progress();
    bus.close().await;
    Ok(final_progress)
}

async fn handle_join(
    bus: &Bus,
    config: &CoordinatorConfig,
    state: &mut State,
    join: &Join,
) -> Message {
    let Some(operator) = config.operators.iter().find(|o| o.id == join.operator_id) else {
        tracing::warn!(operator = %join.operator_id, "join refused: unknown operator");
        return Message::JoinReply(JoinReply::Refused {
            reason: format!("unknown operator `{}`", join.operator_id),
        });
    };
    if !constant_time_eq(operator.token.as_bytes(), join.token.as_bytes()) {
        tracing::warn!(operator = %join.operator_id, "join refused: bad token");
        return Message::JoinReply(JoinReply::Refused {
            reason: "bad token".into(),
        });
    }
    if let Some(session) = state.open_session_of(&operator.id) {
        return Message::JoinReply(JoinReply::Refused {
            reason: format!(
                "operator `{}` already has session `{session}` open",
                operator.id
            ),
        });
    }
    let Some((task, episodes)) = state.next_task(config.episodes_per_session) else {
        let reason = if state.plan_complete() {
            "the collection plan is complete"
        } else {
            "every remaining episode is being collected"
        };
        return Message::JoinReply(JoinReply::NoWork {
            reason: reason.into(),
            retry: !state.plan_complete(),
        });
    };
    // Try workers by free capacity until one opens the session.
    let candidates = state.workers_for(&task.embodiment);
    if candidates.is_empty() {
        return Message::JoinReply(JoinReply::NoWork {
            reason: format!("no worker free for `{}`", task.embodiment),
            retry: true,
        });
    }
    let session_id = state.new_session_id();
    for worker_id in candidates {
        let assignment = Assignment {
            session_id: session_id.clone(),
            operator_id: operator.id.clone(),
            worker_id: worker_id.clone(),
            task_id: task.task_id.clone(),
            embodiment: task.embodiment.clone(),
            instruction: String::new(),
            control_rate_hz: task.control_rate_hz,
            max_episodes: episodes,
            action_space: corral_wire::record::ActionSpace {
                kind: corral_wire::record::ActionKind::JointEfforts,
                low: Vec::new(),
                high: Vec::new(),
                names: Vec::new(),
            },
            lockstep: config.lockstep,
        };
        let open = Message::OpenSession(OpenSession {
            assignment: assignment.clone(),
            proficiency: operator.proficiency.clone(),
            seed_base: state.seed_for(&session_id),
        });
        match bus
            .query(
                &keys::worker_control(&worker_id),
                &open,
                Duration::from_secs(3),
            )
            .await
        {
            Ok(Message::OpenSessionReply(OpenSessionReply::Opened {
                instruction,
                action_space,
            })) => {
                let assignment = Assignment {
                    instruction,
                    action_space,
                    ..assignment
                };
                state.session_opened(&assignment);
                tracing::info!(operator = %operator.id, session = %session_id, worker = %worker_id, task = %task.task_id, episodes, "session assigned");
                return Message::JoinReply(JoinReply::Assigned(assignment));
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
    Message::JoinReply(JoinReply::NoWork {
        reason: "no worker could open the session".into(),
        retry: true,
    })
}

/// Compares secrets without leaking where they differ through timing.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
