//! The coordinator's state machine: registry, plan progress, operators' session history,
//! workers and sessions. No network and no clock: time is an argument, and the only I/O is the
//! SQLite [`Store`] (in memory for tests), written through before any change is acknowledged.
//! Every rule is unit-tested here.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use corral_wire::coordinator_to_client::{OperatorStatus, PlanRowStatus, Status, WorkerStatus};
use corral_wire::coordinator_to_worker::SessionLimits;
use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::worker_to_coordinator::{EpisodeReport, WorkerHello};

use crate::CoordinatorError;
use crate::limits::{self, Admission, Interval, LimitsConfig};
use crate::registry::Registry;
use crate::store::{EpisodeRow, EpisodeVerdict, SessionEnd, SessionRow, Store};
use corral_plan::{Plan, PlanCount, PlanRow};

/// How far back operators' session history is loaded and kept (enough for the daily cap).
const HISTORY_NS: u64 = 2 * 86_400 * 1_000_000_000;

/// Progress of the plan, as `corral up` and tests see it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Progress {
    /// Committed, non-aborted episodes per task.
    pub committed: BTreeMap<String, u32>,
    /// Of those, successful ones per task.
    pub successes: BTreeMap<String, u32>,
    /// Committed episodes per operator.
    pub per_operator: BTreeMap<String, u32>,
    /// Target per task (successes, or committed episodes if the plan counts those).
    pub targets: BTreeMap<String, u32>,
    /// Sessions open now.
    pub open_sessions: u32,
    /// Sessions opened since this coordinator started.
    pub sessions_opened: u32,
    /// Workers present now.
    pub workers: u32,
    /// Whether every plan line is met (target and distinct operators).
    pub plan_complete: bool,
    /// Episodes reported but not counted: quarantined or refused by the archiver, reported as
    /// aborted, or for no plan line.
    pub not_counted: u32,
    /// What the coordinator refused as forged or unproven (events, reports, archiver keys).
    pub refused: crate::Refusals,
}

impl Progress {
    /// Committed episodes over all tasks.
    pub fn total_committed(&self) -> u32 {
        self.committed.values().sum()
    }
}

#[derive(Debug, Default, Clone, Copy)]
struct OpRow {
    successes: u32,
    committed: u32,
    /// Episodes reserved in this operator's open or draining sessions.
    reserved: u32,
}

impl OpRow {
    fn counted(&self, count: PlanCount) -> u32 {
        match count {
            PlanCount::Successes => self.successes,
            PlanCount::Committed => self.committed,
        }
    }

    /// Counted plus reserved: what the max-share rule caps.
    fn held(&self, count: PlanCount) -> u32 {
        self.counted(count) + self.reserved
    }
}

#[derive(Debug, Default)]
struct RowState {
    successes: u32,
    committed: u32,
    reserved: u32,
    /// Operators holding something (counted or reserved) on this line.
    contributors: u32,
    ops: HashMap<String, OpRow>,
}

#[derive(Debug)]
struct Worker {
    capacity: u32,
    embodiments: HashSet<String>,
    sessions: HashSet<String>,
}

impl Worker {
    fn free(&self) -> u32 {
        self.capacity.saturating_sub(self.sessions.len() as u32)
    }
}

#[derive(Debug)]
struct Session {
    operator_id: String,
    worker_id: String,
    row: usize,
    max_episodes: u32,
    limits: SessionLimits,
    open: bool,
    /// Reports received for it.
    reported: u32,
    /// Episodes still held against the plan for it.
    reserved: u32,
    /// Episodes that ended (from its events).
    ended: u32,
    /// Episode running now (from its events).
    running: Option<String>,
    /// Whether the coordinator already asked its worker to close it (limit overrun).
    close_requested: bool,
}

#[derive(Debug, Default)]
struct OperatorState {
    /// Closed sessions, in start order.
    history: Vec<Interval>,
    /// Open session: id and start.
    open: Option<(String, u64)>,
}

/// What to do with a join.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Decision {
    /// Open this session on the first of `workers` that accepts it.
    Assign(Proposal),
    /// Refused (unknown operator, bad token).
    Refuse(String),
    /// Nothing now; `retry` says whether later may help.
    NoWork { reason: String, retry: bool },
    /// The operator (token checked) still has this session open: close it, then retry.
    StillOpen {
        session_id: String,
        worker_id: String,
    },
}

/// A session the coordinator wants opened.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Proposal {
    pub(crate) session_id: String,
    pub(crate) operator_id: String,
    pub(crate) proficiency: String,
    pub(crate) row: usize,
    pub(crate) episodes: u32,
    /// Candidate workers, most free slots first.
    pub(crate) workers: Vec<String>,
    pub(crate) limits: SessionLimits,
    pub(crate) seed_base: u64,
}

/// A session lost with its worker, to be reopened elsewhere.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lost {
    pub(crate) session_id: String,
    pub(crate) operator_id: String,
    pub(crate) row: usize,
    /// Episodes it still had to collect.
    pub(crate) remaining: u32,
    /// Episodes it recorded (for the `SessionClosed` sent if it cannot be reopened).
    pub(crate) recorded: u32,
}

/// What a report did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ReportEffect {
    Counted,
    NotCounted,
    Duplicate,
    /// The coordinator aborted this episode when its worker died; it never counts.
    Aborted,
}

#[derive(Debug)]
pub(crate) struct State {
    plan: Plan,
    limits: LimitsConfig,
    per_session: u32,
    lockstep: bool,
    registry: Registry,
    rows: Vec<RowState>,
    row_of: HashMap<(String, String), usize>,
    workers: BTreeMap<String, Worker>,
    sessions: HashMap<String, Session>,
    operators: HashMap<String, OperatorState>,
    episodes: HashMap<String, EpisodeVerdict>,
    store: Store,
    next_session: u64,
    epoch_ms: u64,
    sessions_opened: u32,
}

/// Settings the state machine needs.
#[derive(Debug, Clone)]
pub(crate) struct StateConfig {
    pub(crate) plan: Plan,
    pub(crate) limits: LimitsConfig,
    pub(crate) per_session: u32,
    pub(crate) lockstep: bool,
    pub(crate) registry: Registry,
}

impl State {
    /// Opens the store (`None`: in memory) and resumes from it at `now`: sessions that were
    /// open are cut (their operators may join again; their episodes still count when reported).
    pub(crate) fn open(
        config: StateConfig,
        path: Option<&Path>,
        now: u64,
    ) -> Result<State, CoordinatorError> {
        let store = Store::open(path)?;
        let row_of = config
            .plan
            .rows
            .iter()
            .enumerate()
            .map(|(i, r)| ((r.task_id.clone(), r.embodiment.clone()), i))
            .collect();
        let mut state = State {
            rows: config
                .plan
                .rows
                .iter()
                .map(|_| RowState::default())
                .collect(),
            plan: config.plan,
            limits: config.limits,
            per_session: config.per_session,
            lockstep: config.lockstep,
            registry: config.registry,
            row_of,
            workers: BTreeMap::new(),
            sessions: HashMap::new(),
            operators: HashMap::new(),
            episodes: HashMap::new(),
            store,
            next_session: 0,
            epoch_ms: now / 1_000_000,
            sessions_opened: 0,
        };
        let grace = crate::clock::s_to_ns(state.limits.grace_s);
        for s in state.store.sessions_since(now.saturating_sub(HISTORY_NS))? {
            let end = match s.closed_at_ns {
                Some(end) => end,
                None => {
                    // Open when the coordinator stopped: cut. It lasted at most to its limit.
                    let end = now
                        .min(s.ends_at_ns.saturating_add(grace))
                        .max(s.opened_at_ns);
                    state.store.end_session(
                        &s.session_id,
                        SessionEnd::Cut,
                        end,
                        "coordinator restarted",
                    )?;
                    tracing::info!(session = %s.session_id, operator = %s.operator_id, "session cut by the restart");
                    end
                }
            };
            state
                .operators
                .entry(s.operator_id)
                .or_default()
                .history
                .push(Interval {
                    start_ns: s.opened_at_ns,
                    end_ns: Some(end),
                });
        }
        for e in state.store.episodes()? {
            if e.verdict == EpisodeVerdict::Counted
                && let Some(&row) = state.row_of.get(&(e.task_id.clone(), e.embodiment.clone()))
            {
                state.add_counted(row, &e.operator_id, e.success);
            }
            state.episodes.insert(e.episode_id, e.verdict);
        }
        Ok(state)
    }

    fn count(&self) -> PlanCount {
        self.plan.count
    }

    /// Applies a change to one operator's holdings on one line, keeping the line's totals.
    fn adjust(&mut self, row: usize, op: &str, successes: i64, committed: i64, reserved: i64) {
        let count = self.count();
        let r = &mut self.rows[row];
        let o = r.ops.entry(op.to_string()).or_default();
        let before = o.held(count) > 0;
        let add = |v: u32, d: i64| u32::try_from((i64::from(v) + d).max(0)).unwrap_or(u32::MAX);
        let old = *o;
        o.successes = add(o.successes, successes);
        o.committed = add(o.committed, committed);
        o.reserved = add(o.reserved, reserved);
        let after = o.held(count) > 0;
        let new = *o;
        r.successes = r.successes - old.successes + new.successes;
        r.committed = r.committed - old.committed + new.committed;
        r.reserved = r.reserved - old.reserved + new.reserved;
        match (before, after) {
            (false, true) => r.contributors += 1,
            (true, false) => r.contributors -= 1,
            _ => {}
        }
    }

    fn add_counted(&mut self, row: usize, op: &str, success: bool) {
        self.adjust(row, op, i64::from(success), 1, 0);
    }

    fn row_counted(&self, row: usize) -> u32 {
        let r = &self.rows[row];
        match self.count() {
            PlanCount::Successes => r.successes,
            PlanCount::Committed => r.committed,
        }
    }

    /// Distinct operators with a counted episode on the line.
    fn row_operators(&self, row: usize) -> u32 {
        let count = self.count();
        self.rows[row]
            .ops
            .values()
            .filter(|o| o.counted(count) > 0)
            .count() as u32
    }

    fn row_complete(&self, row: usize) -> bool {
        let p = &self.plan.rows[row];
        self.row_counted(row) >= p.target && self.row_operators(row) >= p.min_operators
    }

    pub(crate) fn plan_complete(&self) -> bool {
        (0..self.rows.len()).all(|i| self.row_complete(i))
    }

    pub(crate) fn plan_row(&self, row: usize) -> &PlanRow {
        &self.plan.rows[row]
    }

    /// How many episodes `op` may be given on `row` now, and how much the line needs this
    /// operator in particular: the distinct operators it still lacks if `op` has not
    /// contributed yet, else 0.
    fn allowance(&self, row: usize, op: &str) -> (u32, u32) {
        let count = self.count();
        let p = &self.plan.rows[row];
        let r = &self.rows[row];
        let mine = r.ops.get(op).copied().unwrap_or_default();
        let held = mine.held(count);
        let deficit = p.target.saturating_sub(self.row_counted(row) + r.reserved);
        let missing = p.min_operators.saturating_sub(r.contributors);
        let is_new = held == 0;
        let needs_me = is_new && missing > 0;
        let k = if needs_me {
            // Leave one episode for each other operator still missing; if the target is already
            // covered, one episode anyway so the line reaches its distinct operators.
            deficit.saturating_sub(missing - 1).max(1)
        } else {
            deficit.saturating_sub(missing)
        };
        let cap_left = p.cap_per_operator().saturating_sub(held);
        (
            k.min(cap_left).min(self.per_session),
            if needs_me { missing } else { 0 },
        )
    }

    /// Embodiments some live worker with a free slot can simulate.
    fn free_embodiments(&self) -> HashSet<&str> {
        self.workers
            .values()
            .filter(|w| w.free() > 0)
            .flat_map(|w| w.embodiments.iter().map(String::as_str))
            .collect()
    }

    /// Live workers that can simulate `embodiment` and have a free slot, most free first.
    pub(crate) fn workers_for(&self, embodiment: &str, except: Option<&str>) -> Vec<String> {
        let mut ws: Vec<(&String, u32)> = self
            .workers
            .iter()
            .filter(|(id, w)| w.embodiments.contains(embodiment) && Some(id.as_str()) != except)
            .map(|(id, w)| (id, w.free()))
            .filter(|(_, free)| *free > 0)
            .collect();
        ws.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
        ws.into_iter().map(|(id, _)| id.clone()).collect()
    }

    /// Whether `operator` may start a session now, and under which limits.
    fn admission(&self, operator: &str, now: u64) -> Admission {
        let history = self
            .operators
            .get(operator)
            .map_or(&[][..], |o| o.history.as_slice());
        limits::admit(&self.limits, history, now)
    }

    /// Replaces the registry (a reload). From now on joins are checked against `registry`
    /// only: a revoked or removed operator is refused, a rotated token works only in its new
    /// form, an added operator may join. Sessions, history and counts are untouched (an
    /// operator's committed episodes still count). Returns the operators that are not in
    /// `registry` and have a session open, sorted: the caller asks their workers to close
    /// those sessions at the next episode boundary (again at every reload until they close).
    pub(crate) fn replace_registry(&mut self, registry: Registry) -> Vec<String> {
        self.registry = registry;
        let mut gone: Vec<String> = self
            .operators
            .iter()
            .filter(|(id, o)| o.open.is_some() && self.registry.get(id).is_none())
            .map(|(id, _)| id.clone())
            .collect();
        gone.sort();
        gone
    }

    /// The open session of `operator`: its id and its worker's.
    pub(crate) fn open_session(&self, operator: &str) -> Option<(String, String)> {
        let (session_id, _) = self.operators.get(operator)?.open.as_ref()?;
        let worker = self.sessions.get(session_id)?.worker_id.clone();
        Some((session_id.clone(), worker))
    }

    /// Decides what to do with a join at `now`.
    pub(crate) fn decide(&mut self, operator_id: &str, token: &str, now: u64) -> Decision {
        let op = match self.registry.authenticate(operator_id, token) {
            Ok(op) => op.clone(),
            Err(reason) => return Decision::Refuse(reason),
        };
        if let Some((sid, _)) = self.operators.get(&op.id).and_then(|o| o.open.as_ref()) {
            // Usually the worker's `SessionClosed` is still on its way; or the operator's
            // client restarted and lost the session's capability. Either way the caller asks
            // the worker to close it, and a retry gets a new session.
            return Decision::StillOpen {
                session_id: sid.clone(),
                worker_id: self
                    .sessions
                    .get(sid)
                    .map(|s| s.worker_id.clone())
                    .unwrap_or_default(),
            };
        }
        let limits = match self.admission(&op.id, now) {
            Admission::Allowed(l) => l,
            Admission::OnBreak { until_ns } => {
                return Decision::NoWork {
                    reason: format!(
                        "mandatory break: {} left",
                        limits::human(until_ns.saturating_sub(now))
                    ),
                    retry: true,
                };
            }
            Admission::DailyCap { until_ns } => {
                return Decision::NoWork {
                    reason: format!(
                        "daily cap reached: {} until it resets (00:00 UTC)",
                        limits::human(until_ns.saturating_sub(now))
                    ),
                    retry: false,
                };
            }
        };
        if self.plan_complete() {
            return Decision::NoWork {
                reason: "the collection plan is complete".into(),
                retry: false,
            };
        }
        let free = self.free_embodiments();
        let count = self.count();
        type Key = (u32, u32, std::cmp::Reverse<u32>, std::cmp::Reverse<usize>);
        let mut best: Option<(Key, usize, u32)> = None;
        let mut capped_everywhere = true;
        for (i, p) in self.plan.rows.iter().enumerate() {
            let held = self.rows[i].ops.get(&op.id).map_or(0, |o| o.held(count));
            if held < p.cap_per_operator() {
                capped_everywhere = false;
            }
            if !free.contains(p.embodiment.as_str()) {
                continue;
            }
            let (k, needs_me) = self.allowance(i, &op.id);
            if k == 0 {
                continue;
            }
            let deficit = p
                .target
                .saturating_sub(self.row_counted(i) + self.rows[i].reserved);
            // Lines that most need this operator (missing distinct operators) first, then the
            // largest deficit, then lines this operator has collected least of, then plan order.
            let key = (
                needs_me,
                deficit,
                std::cmp::Reverse(held),
                std::cmp::Reverse(i),
            );
            if best.as_ref().is_none_or(|(b, _, _)| key > *b) {
                best = Some((key, i, k));
            }
        }
        let Some((_, row, episodes)) = best else {
            return if capped_everywhere {
                Decision::NoWork {
                    reason: format!(
                        "operator `{}` holds the largest share allowed of every plan line",
                        op.id
                    ),
                    retry: false,
                }
            } else {
                Decision::NoWork {
                    reason: "every remaining episode is being collected, or no worker is free"
                        .into(),
                    retry: true,
                }
            };
        };
        let workers = self.workers_for(&self.plan.rows[row].embodiment, None);
        let session_id = self.new_session_id();
        Decision::Assign(Proposal {
            seed_base: seed_for(&session_id),
            session_id,
            operator_id: op.id.clone(),
            proficiency: op.proficiency.clone(),
            row,
            episodes,
            workers,
            limits,
        })
    }

    /// A replacement for a session lost with its worker: same operator, same line, another
    /// worker. `None` if the line has nothing left for the operator or no worker is free.
    pub(crate) fn replacement(&mut self, lost: &Lost, now: u64) -> Option<Proposal> {
        let op = self.registry.get(&lost.operator_id)?.clone();
        let Admission::Allowed(limits) = self.admission(&op.id, now) else {
            return None;
        };
        let (k, _) = self.allowance(lost.row, &op.id);
        let episodes = k.min(lost.remaining.max(1));
        if episodes == 0 {
            return None;
        }
        let workers = self.workers_for(&self.plan.rows[lost.row].embodiment, None);
        if workers.is_empty() {
            return None;
        }
        let session_id = self.new_session_id();
        Some(Proposal {
            seed_base: seed_for(&session_id),
            session_id,
            operator_id: op.id,
            proficiency: op.proficiency,
            row: lost.row,
            episodes,
            workers,
            limits,
        })
    }

    /// The assignment of `p` on `worker_id` (the worker fills in instruction and action space).
    /// The simulator options of plan line `row` as the JSON workers take; empty = defaults.
    pub(crate) fn env_options(&self, row: usize) -> String {
        self.plan
            .rows
            .get(row)
            .map(|r| r.env_options_json())
            .unwrap_or_default()
    }

    pub(crate) fn assignment(&self, p: &Proposal, worker_id: &str) -> Assignment {
        let row = &self.plan.rows[p.row];
        Assignment {
            session_id: p.session_id.clone(),
            operator_id: p.operator_id.clone(),
            worker_id: worker_id.to_string(),
            task_id: row.task_id.clone(),
            embodiment: row.embodiment.clone(),
            instruction: String::new(),
            control_rate_hz: row.control_rate_hz,
            max_episodes: p.episodes,
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: Vec::new(),
                high: Vec::new(),
                names: Vec::new(),
            },
            lockstep: self.lockstep,
            // Made with the grant (`guard.rs`): the state machine never holds secrets.
            capability: [0; 32],
        }
    }

    fn new_session_id(&mut self) -> String {
        self.next_session += 1;
        format!("s{}-{}", self.epoch_ms, self.next_session)
    }

    /// The worker opened `p` as `a`: record it (durably) and reserve its episodes.
    pub(crate) fn session_opened(
        &mut self,
        p: &Proposal,
        a: &Assignment,
        now: u64,
    ) -> Result<(), CoordinatorError> {
        self.store.insert_session(&SessionRow {
            session_id: a.session_id.clone(),
            operator_id: a.operator_id.clone(),
            worker_id: a.worker_id.clone(),
            task_id: a.task_id.clone(),
            embodiment: a.embodiment.clone(),
            max_episodes: a.max_episodes,
            opened_at_ns: now,
            ends_at_ns: p.limits.ends_at_ns,
            closed_at_ns: None,
            open: true,
        })?;
        if let Some(w) = self.workers.get_mut(&a.worker_id) {
            w.sessions.insert(a.session_id.clone());
        }
        self.adjust(p.row, &a.operator_id, 0, 0, i64::from(a.max_episodes));
        self.sessions.insert(
            a.session_id.clone(),
            Session {
                operator_id: a.operator_id.clone(),
                worker_id: a.worker_id.clone(),
                row: p.row,
                max_episodes: a.max_episodes,
                limits: p.limits,
                open: true,
                reported: 0,
                reserved: a.max_episodes,
                ended: 0,
                running: None,
                close_requested: false,
            },
        );
        self.operators
            .entry(a.operator_id.clone())
            .or_default()
            .open = Some((a.session_id.clone(), now));
        self.sessions_opened += 1;
        Ok(())
    }

    /// Sets a session's reservation to `to`, dropping the session once closed and settled.
    fn set_reserved(&mut self, session_id: &str, to: u32) {
        let Some(s) = self.sessions.get_mut(session_id) else {
            return;
        };
        let delta = i64::from(to) - i64::from(s.reserved);
        s.reserved = to;
        let (row, op, done) = (s.row, s.operator_id.clone(), !s.open && to == 0);
        self.adjust(row, &op, 0, 0, delta);
        if done {
            self.sessions.remove(session_id);
        }
    }

    /// Ends an open session in memory and in the store; the operator's history gets it.
    fn end_session(
        &mut self,
        session_id: &str,
        end: SessionEnd,
        now: u64,
        reason: &str,
    ) -> Result<(), CoordinatorError> {
        let Some(s) = self.sessions.get_mut(session_id).filter(|s| s.open) else {
            return Ok(());
        };
        s.open = false;
        let (op, worker) = (s.operator_id.clone(), s.worker_id.clone());
        self.store.end_session(session_id, end, now, reason)?;
        if let Some(w) = self.workers.get_mut(&worker) {
            w.sessions.remove(session_id);
        }
        let o = self.operators.entry(op).or_default();
        if let Some((sid, start)) = o.open.take() {
            if sid == session_id {
                o.history.push(Interval {
                    start_ns: start,
                    end_ns: Some(now),
                });
                o.history
                    .retain(|i| i.end_ns.is_none_or(|e| e + HISTORY_NS >= now));
            } else {
                o.open = Some((sid, start));
            }
        }
        Ok(())
    }

    /// The worker closed a session after recording `recorded` episodes; those not yet reported
    /// stay reserved until they are.
    pub(crate) fn session_closed(
        &mut self,
        session_id: &str,
        recorded: u32,
        reason: &str,
        now: u64,
    ) -> Result<(), CoordinatorError> {
        // Sessions the coordinator does not track (cut by a restart) only free a slot.
        for w in self.workers.values_mut() {
            w.sessions.remove(session_id);
        }
        let Some(s) = self.sessions.get(session_id) else {
            return Ok(());
        };
        if !s.open {
            return Ok(());
        }
        // Never more than the session may hold, whatever the event says.
        let pending = recorded.min(s.max_episodes).saturating_sub(s.reported);
        self.end_session(session_id, SessionEnd::Closed, now, reason)?;
        self.set_reserved(session_id, pending);
        Ok(())
    }

    pub(crate) fn episode_started(&mut self, session_id: &str, episode_id: &str) {
        if let Some(s) = self.sessions.get_mut(session_id) {
            s.running = Some(episode_id.to_string());
        }
    }

    pub(crate) fn episode_ended(&mut self, session_id: &str, episode_id: &str) {
        if let Some(s) = self.sessions.get_mut(session_id)
            && s.running.as_deref() == Some(episode_id)
        {
            s.running = None;
            s.ended += 1;
        }
    }

    /// A worker announced itself. Returns sessions it hosts that the coordinator does not
    /// consider open (cut by a restart): the caller asks the worker to close them.
    pub(crate) fn worker_hello(&mut self, hello: &WorkerHello) -> Vec<String> {
        let stale: Vec<String> = hello
            .active_sessions
            .iter()
            .filter(|s| !self.sessions.get(*s).is_some_and(|s| s.open))
            .cloned()
            .collect();
        let w = self
            .workers
            .entry(hello.worker_id.clone())
            .or_insert(Worker {
                capacity: hello.capacity,
                embodiments: HashSet::new(),
                sessions: HashSet::new(),
            });
        w.capacity = hello.capacity;
        w.embodiments = hello.embodiments.iter().cloned().collect();
        // Its slots are taken until it closes them, even those the coordinator cut.
        w.sessions.extend(hello.active_sessions.iter().cloned());
        stale
    }

    /// A worker disappeared: each of its open sessions is lost (the running episode aborted,
    /// never counted; reservations released). Returns them for reassignment.
    pub(crate) fn worker_left(
        &mut self,
        worker_id: &str,
        now: u64,
    ) -> Result<Vec<Lost>, CoordinatorError> {
        self.workers.remove(worker_id);
        let mut ids: Vec<String> = self
            .sessions
            .iter()
            .filter(|(_, s)| s.worker_id == worker_id)
            .map(|(id, _)| id.clone())
            .collect();
        ids.sort();
        let mut lost = Vec::new();
        for id in ids {
            let Some(s) = self.sessions.get(&id) else {
                continue;
            };
            let was_open = s.open;
            let info = Lost {
                session_id: id.clone(),
                operator_id: s.operator_id.clone(),
                row: s.row,
                remaining: s.max_episodes.saturating_sub(s.ended),
                recorded: s.ended,
            };
            if let Some(episode) = s.running.clone() {
                let row = &self.plan.rows[s.row];
                self.store.put_episode(&EpisodeRow {
                    episode_id: episode.clone(),
                    session_id: id.clone(),
                    task_id: row.task_id.clone(),
                    embodiment: row.embodiment.clone(),
                    operator_id: s.operator_id.clone(),
                    success: false,
                    verdict: EpisodeVerdict::Aborted,
                    at_ns: now,
                })?;
                self.episodes.insert(episode, EpisodeVerdict::Aborted);
            }
            self.end_session(&id, SessionEnd::Lost, now, "worker lost")?;
            self.set_reserved(&id, 0);
            if was_open {
                lost.push(info);
            }
        }
        Ok(lost)
    }

    /// Counts a committed, non-aborted episode once, whatever the number of reports; late
    /// reports for sessions cut or lost still count (the episode is in the dataset), except an
    /// episode the coordinator aborted when its worker died.
    pub(crate) fn episode_report(
        &mut self,
        report: &EpisodeReport,
        now: u64,
    ) -> Result<ReportEffect, CoordinatorError> {
        let m = &report.meta;
        let previous = self.episodes.get(&m.episode_id).copied();
        match previous {
            Some(EpisodeVerdict::Counted) => return Ok(ReportEffect::Duplicate),
            Some(EpisodeVerdict::Aborted) => return Ok(ReportEffect::Aborted),
            Some(EpisodeVerdict::Rejected) | None => {}
        }
        let counts = report.committed && m.outcome != EpisodeOutcome::Aborted;
        if previous.is_some() && !counts {
            return Ok(ReportEffect::Duplicate);
        }
        // Identity from the coordinator's own session where it knows it.
        let (operator, row) = match self.sessions.get(&m.session_id) {
            Some(s) => (s.operator_id.clone(), Some(s.row)),
            None => (
                m.operator_id.clone(),
                self.row_of
                    .get(&(m.task_id.clone(), m.embodiment.clone()))
                    .copied(),
            ),
        };
        let verdict = if counts && row.is_some() {
            EpisodeVerdict::Counted
        } else {
            EpisodeVerdict::Rejected
        };
        self.store.put_episode(&EpisodeRow {
            episode_id: m.episode_id.clone(),
            session_id: m.session_id.clone(),
            task_id: m.task_id.clone(),
            embodiment: m.embodiment.clone(),
            operator_id: operator.clone(),
            success: m.success,
            verdict,
            at_ns: now,
        })?;
        self.episodes.insert(m.episode_id.clone(), verdict);
        if previous.is_none()
            && let Some(s) = self.sessions.get_mut(&m.session_id)
        {
            s.reported += 1;
            let to = s.reserved.saturating_sub(1);
            self.set_reserved(&m.session_id, to);
        }
        if verdict == EpisodeVerdict::Counted
            && let Some(row) = row
        {
            self.add_counted(row, &operator, m.success);
            return Ok(ReportEffect::Counted);
        }
        if counts {
            tracing::warn!(episode = %m.episode_id, task = %m.task_id, embodiment = %m.embodiment, "episode for no plan line; not counted");
        }
        Ok(ReportEffect::NotCounted)
    }

    /// Open sessions past their end plus grace (and a margin for the worker to act): the
    /// coordinator asks their workers to close them. Each is returned once.
    pub(crate) fn overdue(&mut self, now: u64) -> Vec<(String, String)> {
        let margin = crate::clock::s_to_ns(self.limits.grace_s + 5.0);
        let mut out = Vec::new();
        for (id, s) in &mut self.sessions {
            if s.open && !s.close_requested && now > s.limits.ends_at_ns.saturating_add(margin) {
                s.close_requested = true;
                out.push((id.clone(), s.worker_id.clone()));
            }
        }
        out.sort();
        out
    }

    pub(crate) fn progress(&self) -> Progress {
        let mut p = Progress::default();
        for (i, row) in self.plan.rows.iter().enumerate() {
            let r = &self.rows[i];
            *p.committed.entry(row.task_id.clone()).or_insert(0) += r.committed;
            *p.successes.entry(row.task_id.clone()).or_insert(0) += r.successes;
            *p.targets.entry(row.task_id.clone()).or_insert(0) += row.target;
            for (op, o) in &r.ops {
                if o.committed > 0 {
                    *p.per_operator.entry(op.clone()).or_insert(0) += o.committed;
                }
            }
        }
        p.open_sessions = self.sessions.values().filter(|s| s.open).count() as u32;
        p.sessions_opened = self.sessions_opened;
        p.workers = self.workers.len() as u32;
        p.plan_complete = self.plan_complete();
        p.not_counted = self
            .episodes
            .values()
            .filter(|v| **v == EpisodeVerdict::Rejected)
            .count() as u32;
        p
    }

    pub(crate) fn status(&self, now: u64) -> Status {
        let s_of = |ns: u64| ns as f64 / 1e9;
        let operators = self
            .registry
            .operators()
            .iter()
            .map(|op| {
                let o = self.operators.get(&op.id);
                let open = o.and_then(|o| o.open.clone());
                let mut history: Vec<Interval> = o.map(|o| o.history.clone()).unwrap_or_default();
                if let Some((_, start)) = &open {
                    history.push(Interval {
                        start_ns: *start,
                        end_ns: None,
                    });
                }
                let committed = self
                    .rows
                    .iter()
                    .filter_map(|r| r.ops.get(&op.id))
                    .map(|o| o.committed)
                    .sum();
                let mut st = OperatorStatus {
                    operator_id: op.id.clone(),
                    proficiency: op.proficiency.clone(),
                    state: "idle".into(),
                    session_id: None,
                    session_left_s: None,
                    break_left_s: None,
                    today_s: s_of(limits::today_ns(&history, now)),
                    committed,
                };
                if let Some((sid, _)) = open {
                    st.state = "in_session".into();
                    st.session_left_s = self
                        .sessions
                        .get(&sid)
                        .map(|s| s_of(s.limits.ends_at_ns.saturating_sub(now)));
                    st.session_id = Some(sid);
                } else {
                    match self.admission(&op.id, now) {
                        Admission::Allowed(_) => {}
                        Admission::OnBreak { until_ns } => {
                            st.state = "on_break".into();
                            st.break_left_s = Some(s_of(until_ns.saturating_sub(now)));
                        }
                        Admission::DailyCap { until_ns } => {
                            st.state = "daily_cap".into();
                            st.break_left_s = Some(s_of(until_ns.saturating_sub(now)));
                        }
                    }
                }
                st
            })
            .collect();
        let plan = self
            .plan
            .rows
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let r = &self.rows[i];
                let top = r.ops.values().map(|o| o.successes).max().unwrap_or(0);
                PlanRowStatus {
                    task_id: p.task_id.clone(),
                    embodiment: p.embodiment.clone(),
                    target: p.target,
                    successes: r.successes,
                    committed: r.committed,
                    operators: r.ops.values().filter(|o| o.successes > 0).count() as u32,
                    min_operators: p.min_operators,
                    top_share: if r.successes == 0 {
                        0.0
                    } else {
                        f64::from(top) / f64::from(r.successes)
                    },
                }
            })
            .collect();
        let workers = self
            .workers
            .iter()
            .map(|(id, w)| WorkerStatus {
                worker_id: id.clone(),
                capacity: w.capacity,
                sessions: w.sessions.len() as u32,
            })
            .collect();
        Status {
            at_ns: now,
            operators,
            plan,
            workers,
            plan_complete: self.plan_complete(),
        }
    }
}

/// A seed base unique to the session, so no two sessions replay the same episodes.
fn seed_for(session_id: &str) -> u64 {
    // FNV-1a: stable across builds and platforms, unlike std's hasher.
    session_id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    }) & 0x0000_ffff_ffff_ff00
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::OperatorEntry;
    use corral_wire::record::EpisodeMeta;

    const S: u64 = 1_000_000_000;
    const MIN: u64 = 60 * S;
    /// Some day at 08:00 UTC.
    const T0: u64 = 20_000 * 86_400 * S + 8 * 3600 * S;

    fn entries(n: usize) -> Vec<OperatorEntry> {
        (0..n)
            .map(|i| OperatorEntry {
                id: format!("o{i}"),
                token_hash: Some(crate::hash_token(&[i as u8; 16], "t")),
                token: None,
                proficiency: "okay".into(),
            })
            .collect()
    }

    fn plan(count: PlanCount, rows: Vec<PlanRow>) -> Plan {
        Plan {
            count,
            rows,
            origin: "test".into(),
        }
    }

    fn two_rows() -> Plan {
        plan(
            PlanCount::Committed,
            vec![
                PlanRow::simple("p", "pendulum", 6, 20.0),
                PlanRow::simple("c", "cartpole", 6, 50.0),
            ],
        )
    }

    fn config(plan: Plan, operators: usize, per_session: u32) -> StateConfig {
        StateConfig {
            plan,
            limits: LimitsConfig::default(),
            per_session,
            lockstep: true,
            registry: Registry::new(&entries(operators)).unwrap(),
        }
    }

    fn state(plan: Plan, operators: usize, per_session: u32) -> State {
        State::open(config(plan, operators, per_session), None, T0).unwrap()
    }

    fn hello(id: &str, capacity: u32) -> WorkerHello {
        WorkerHello {
            worker_id: id.into(),
            capacity,
            embodiments: vec!["pendulum".into(), "cartpole".into()],
            active_sessions: vec![],
            software_version: "test".into(),
            worker_key: [0; 32],
            key_rotation: None,
        }
    }

    /// Joins and opens the session on the first candidate worker.
    fn join(
        state: &mut State,
        op: &str,
        now: u64,
    ) -> Result<(Proposal, Assignment), Box<Decision>> {
        match state.decide(op, "t", now) {
            Decision::Assign(p) => {
                let a = state.assignment(&p, &p.workers[0]);
                state.session_opened(&p, &a, now).unwrap();
                Ok((p, a))
            }
            other => Err(Box::new(other)),
        }
    }

    fn report(a: &Assignment, k: u32, committed: bool, outcome: EpisodeOutcome) -> EpisodeReport {
        EpisodeReport {
            committed,
            receipt: None,
            meta: EpisodeMeta {
                episode_id: format!("{}-e{k:03}", a.session_id),
                task_id: a.task_id.clone(),
                // What a worker claims is not what counts: the session's operator does.
                operator_id: "claimed-by-worker".into(),
                proficiency: String::new(),
                embodiment: a.embodiment.clone(),
                instruction: String::new(),
                control_rate_hz: a.control_rate_hz,
                seed: 0,
                success: outcome == EpisodeOutcome::Success,
                outcome,
                length: 10,
                started_at_ns: 0,
                ended_at_ns: 0,
                session_id: a.session_id.clone(),
                worker_id: a.worker_id.clone(),
                software_version: String::new(),
                joint_names: vec![],
                action_space: a.action_space.clone(),
                env_config: String::new(),
                lockstep: false,
            },
        }
    }

    fn ok(a: &Assignment, k: u32) -> EpisodeReport {
        report(a, k, true, EpisodeOutcome::Success)
    }

    /// Reports every episode of a session as `outcome` and closes it.
    fn finish(state: &mut State, a: &Assignment, outcome: EpisodeOutcome, now: u64) {
        for k in 0..a.max_episodes {
            state
                .episode_report(&report(a, k, true, outcome), now)
                .unwrap();
        }
        state
            .session_closed(&a.session_id, a.max_episodes, "done", now)
            .unwrap();
    }

    #[test]
    fn nothing_is_assigned_without_a_worker_and_unknown_operators_are_refused() {
        let mut s = state(two_rows(), 2, 4);
        assert!(matches!(
            s.decide("o0", "t", T0),
            Decision::NoWork { retry: true, .. }
        ));
        assert_eq!(
            s.decide("mallory", "t", T0),
            Decision::Refuse("unknown operator `mallory`".into())
        );
        assert_eq!(
            s.decide("o0", "x", T0),
            Decision::Refuse("bad token".into())
        );
    }

    #[test]
    fn deficits_spread_sessions_over_lines_and_cap_the_last_session() {
        let mut s = state(two_rows(), 3, 4);
        s.worker_hello(&hello("w1", 8));
        let (_, a1) = join(&mut s, "o0", T0).unwrap();
        assert_eq!((a1.task_id.as_str(), a1.max_episodes), ("p", 4));
        let (_, a2) = join(&mut s, "o1", T0).unwrap();
        assert_eq!((a2.task_id.as_str(), a2.max_episodes), ("c", 4));
        // Both lines have 2 left; the session is capped to the deficit.
        let (_, a3) = join(&mut s, "o2", T0).unwrap();
        assert_eq!((a3.task_id.as_str(), a3.max_episodes), ("p", 2));
        // An operator with a session open: the caller closes that session on its worker.
        assert_eq!(
            s.decide("o0", "t", T0),
            Decision::StillOpen {
                session_id: a1.session_id.clone(),
                worker_id: "w1".into()
            }
        );
    }

    #[test]
    fn episodes_count_once_and_aborted_or_uncommitted_never() {
        let mut s = state(two_rows(), 1, 6);
        s.worker_hello(&hello("w1", 2));
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        use EpisodeOutcome::*;
        assert_eq!(
            s.episode_report(&ok(&a, 0), T0).unwrap(),
            ReportEffect::Counted
        );
        assert_eq!(
            s.episode_report(&ok(&a, 0), T0).unwrap(),
            ReportEffect::Duplicate
        );
        s.episode_report(&report(&a, 1, true, Aborted), T0).unwrap();
        s.episode_report(&report(&a, 2, false, Success), T0)
            .unwrap();
        // Reported as aborted, or not committed (quarantined, refused): not counted, and
        // visible as such.
        assert_eq!(s.progress().not_counted, 2);
        s.episode_report(&report(&a, 3, true, Truncated), T0)
            .unwrap();
        // A refused commit retried and then committed counts, once.
        assert_eq!(
            s.episode_report(&report(&a, 2, true, Success), T0).unwrap(),
            ReportEffect::Counted
        );
        assert_eq!(
            s.episode_report(&report(&a, 2, true, Success), T0).unwrap(),
            ReportEffect::Duplicate
        );
        let p = s.progress();
        assert_eq!(p.committed["p"], 3);
        assert_eq!(p.successes["p"], 2);
        assert_eq!(p.not_counted, 1, "the retried episode counts now");
        assert_eq!(p.per_operator["o0"], 3, "identity from the session");
        assert!(!p.per_operator.contains_key("claimed-by-worker"));
    }

    #[test]
    fn the_max_share_is_never_exceeded_even_by_reservations() {
        let mut row = PlanRow::simple("p", "pendulum", 10, 20.0);
        row.max_share = 0.4;
        let mut s = state(plan(PlanCount::Successes, vec![row]), 3, 10);
        s.worker_hello(&hello("w1", 4));
        // A session of 10 would give o0 everything: it gets its cap, 4.
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        assert_eq!(a.max_episodes, 4);
        finish(&mut s, &a, EpisodeOutcome::Success, T0 + MIN);
        // At the cap: nothing more for o0, ever (not worth retrying).
        assert!(matches!(
            s.decide("o0", "t", T0 + 2 * MIN),
            Decision::NoWork { retry: false, ref reason } if reason.contains("largest share")
        ));
        // Failures do not count towards a target of successes, nor towards the cap.
        let (_, b) = join(&mut s, "o1", T0 + 2 * MIN).unwrap();
        assert_eq!(b.max_episodes, 4);
        finish(&mut s, &b, EpisodeOutcome::Failure, T0 + 3 * MIN);
        let (_, b) = join(&mut s, "o1", T0 + 3 * MIN).unwrap();
        assert_eq!(b.max_episodes, 4);
        finish(&mut s, &b, EpisodeOutcome::Success, T0 + 4 * MIN);
        let (_, c) = join(&mut s, "o2", T0 + 4 * MIN).unwrap();
        assert_eq!(c.max_episodes, 2, "the deficit, below the cap");
        finish(&mut s, &c, EpisodeOutcome::Success, T0 + 5 * MIN);
        let st = s.status(T0 + 5 * MIN);
        assert_eq!(st.plan[0].successes, 10);
        assert!((st.plan[0].top_share - 0.4).abs() < 1e-9);
        assert!(st.plan_complete);
        for op in ["o0", "o1", "o2"] {
            let o = &s.rows[0].ops[op];
            assert!(o.successes <= 4, "{op} holds {}", o.successes);
        }
    }

    #[test]
    fn lines_short_of_distinct_operators_go_to_new_operators_first() {
        let mut c = PlanRow::simple("c", "cartpole", 4, 50.0);
        c.min_operators = 3;
        let p = PlanRow::simple("p", "pendulum", 20, 20.0);
        let mut s = state(plan(PlanCount::Committed, vec![p, c]), 4, 10);
        s.worker_hello(&hello("w1", 8));
        // o0 is new to `c`, which needs operators: `c` wins over p's larger deficit, and leaves
        // one episode each for the two operators still missing.
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        assert_eq!((a.task_id.as_str(), a.max_episodes), ("c", 2));
        let (_, b) = join(&mut s, "o1", T0).unwrap();
        assert_eq!((b.task_id.as_str(), b.max_episodes), ("c", 1));
        // o2: both lines lack one operator now; the larger deficit (p) wins the tie.
        let (_, d) = join(&mut s, "o2", T0).unwrap();
        assert_eq!(d.task_id, "p");
        // o3: p has its operator, `c` still lacks one.
        let (_, c) = join(&mut s, "o3", T0).unwrap();
        assert_eq!((c.task_id.as_str(), c.max_episodes), ("c", 1));
        for x in [&a, &b, &c] {
            finish(&mut s, x, EpisodeOutcome::Success, T0 + MIN);
        }
        let st = s.status(T0 + MIN);
        assert_eq!((st.plan[1].committed, st.plan[1].operators), (4, 3));
    }

    #[test]
    fn session_limits_break_and_daily_cap_with_a_manual_clock() {
        let mut cfg = config(two_rows(), 1, 100);
        cfg.plan.rows[0].target = 10_000;
        cfg.limits.daily_cap_s = 3600.0;
        let mut s = State::open(cfg, None, T0).unwrap();
        s.worker_hello(&hello("w1", 2));
        let (p, a) = join(&mut s, "o0", T0).unwrap();
        assert_eq!(p.limits.ends_at_ns, T0 + 30 * MIN);
        assert_eq!(p.limits.warn_at_ns, T0 + 25 * MIN);
        assert_eq!(p.limits.grace_s, 60.0);
        let st = s.status(T0 + 10 * MIN);
        assert_eq!(st.operators[0].state, "in_session");
        assert_eq!(st.operators[0].session_left_s, Some(1200.0));
        // Closed at 20 min; rejoining at once continues the stretch to 30 min.
        s.session_closed(&a.session_id, 0, "operator", T0 + 20 * MIN)
            .unwrap();
        let (p, a) = join(&mut s, "o0", T0 + 20 * MIN).unwrap();
        assert_eq!(p.limits.ends_at_ns, T0 + 30 * MIN);
        s.session_closed(&a.session_id, 0, "time", T0 + 30 * MIN)
            .unwrap();
        match s.decide("o0", "t", T0 + 31 * MIN) {
            Decision::NoWork {
                reason,
                retry: true,
            } => {
                assert!(
                    reason.contains("break") && reason.contains("9 min 0 s"),
                    "{reason}"
                )
            }
            other => panic!("{other:?}"),
        }
        let st = s.status(T0 + 31 * MIN);
        assert_eq!(st.operators[0].state, "on_break");
        assert_eq!(st.operators[0].break_left_s, Some(540.0));
        assert_eq!(st.operators[0].today_s, 1800.0);
        // After the break, 30 min of the daily hour remain: a full session.
        let (p, a) = join(&mut s, "o0", T0 + 40 * MIN).unwrap();
        assert_eq!(p.limits.ends_at_ns, T0 + 70 * MIN);
        s.session_closed(&a.session_id, 0, "time", T0 + 70 * MIN)
            .unwrap();
        match s.decide("o0", "t", T0 + 90 * MIN) {
            Decision::NoWork {
                reason,
                retry: false,
            } => {
                assert!(
                    reason.contains("daily cap") && reason.contains("14 h 30 min"),
                    "{reason}"
                )
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(s.status(T0 + 90 * MIN).operators[0].state, "daily_cap");
    }

    #[test]
    fn overrunning_sessions_are_closed_once() {
        let mut s = state(two_rows(), 1, 4);
        s.worker_hello(&hello("w1", 2));
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        assert!(
            s.overdue(T0 + 30 * MIN + 60 * S).is_empty(),
            "grace still running"
        );
        let late = T0 + 32 * MIN;
        assert_eq!(
            s.overdue(late),
            vec![(a.session_id.clone(), "w1".to_string())]
        );
        assert!(s.overdue(late + S).is_empty());
    }

    #[test]
    fn a_dead_worker_aborts_the_running_episode_and_its_sessions_move_to_another_worker() {
        let mut s = state(two_rows(), 2, 4);
        s.worker_hello(&hello("w1", 4));
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        assert_eq!(a.worker_id, "w1");
        s.worker_hello(&hello("w2", 1));
        s.episode_started(&a.session_id, &format!("{}-e000", a.session_id));
        s.episode_ended(&a.session_id, &format!("{}-e000", a.session_id));
        s.episode_started(&a.session_id, &format!("{}-e001", a.session_id));
        let lost = s.worker_left("w1", T0 + MIN).unwrap();
        assert_eq!(lost.len(), 1);
        let l = &lost[0];
        assert_eq!(
            (l.operator_id.as_str(), l.remaining, l.recorded),
            ("o0", 3, 1)
        );
        assert_eq!(s.progress().open_sessions, 0);
        // Its reservation is released: the replacement gets the line's episodes again.
        let p = s.replacement(l, T0 + MIN).unwrap();
        assert_eq!(p.workers, vec!["w2".to_string()]);
        assert_eq!((s.plan_row(p.row).task_id.as_str(), p.episodes), ("p", 3));
        let b = s.assignment(&p, "w2");
        s.session_opened(&p, &b, T0 + MIN).unwrap();
        // Late reports from the dead worker: the finished episode counts (it is in the
        // dataset), the aborted one never, and neither twice.
        assert_eq!(
            s.episode_report(&ok(&a, 0), T0 + MIN).unwrap(),
            ReportEffect::Counted
        );
        assert_eq!(
            s.episode_report(&ok(&a, 1), T0 + MIN).unwrap(),
            ReportEffect::Aborted
        );
        assert_eq!(
            s.episode_report(&ok(&a, 0), T0 + MIN).unwrap(),
            ReportEffect::Duplicate
        );
        assert_eq!(s.progress().committed["p"], 1);
        // The new session's reservation is intact: 6 − 1 counted − 3 reserved = 2 left on p.
        s.worker_hello(&hello("w3", 4));
        let (_, c) = join(&mut s, "o1", T0 + MIN).unwrap();
        assert_eq!((c.task_id.as_str(), c.max_episodes), ("c", 4));
        // The lost session's history ends when the worker died; the stretch goes on.
        assert_eq!(p.limits.ends_at_ns, T0 + 30 * MIN);
    }

    #[test]
    fn state_survives_a_kill_and_restart_with_exact_counts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.db");
        let mut row = PlanRow::simple("p", "pendulum", 6, 20.0);
        row.max_share = 0.5;
        let plan = plan(PlanCount::Successes, vec![row]);
        let (a, b);
        {
            let mut s = State::open(config(plan.clone(), 2, 3), Some(&path), T0).unwrap();
            s.worker_hello(&hello("w1", 4));
            a = join(&mut s, "o0", T0).unwrap().1;
            b = join(&mut s, "o1", T0).unwrap().1;
            s.episode_report(&ok(&a, 0), T0 + MIN).unwrap();
            s.episode_report(&ok(&a, 1), T0 + MIN).unwrap();
            s.episode_report(&report(&b, 0, true, EpisodeOutcome::Failure), T0 + MIN)
                .unwrap();
            s.episode_report(&ok(&b, 1), T0 + MIN).unwrap();
            s.session_closed(&b.session_id, 2, "done", T0 + 2 * MIN)
                .unwrap();
            // Dropped without any shutdown: what a kill leaves.
        }
        let mut s = State::open(config(plan.clone(), 2, 3), Some(&path), T0 + 5 * MIN).unwrap();
        let p = s.progress();
        assert_eq!((p.successes["p"], p.committed["p"]), (3, 4));
        assert_eq!(p.per_operator["o0"], 2);
        assert_eq!(p.open_sessions, 0, "open sessions are cut by the restart");
        s.worker_hello(&hello("w1", 4));
        // o0's session was cut: it may join again; its stretch goes on from T0.
        let (p0, a2) = join(&mut s, "o0", T0 + 5 * MIN).unwrap();
        assert_eq!(p0.limits.ends_at_ns, T0 + 30 * MIN);
        // o0 holds 2 of its cap of 3: one more.
        assert_eq!(a2.max_episodes, 1);
        // A late report for the cut session counts once; repeats after the restart never.
        assert_eq!(
            s.episode_report(&ok(&a, 2), T0 + 6 * MIN).unwrap(),
            ReportEffect::Counted
        );
        assert_eq!(
            s.episode_report(&ok(&a, 0), T0 + 6 * MIN).unwrap(),
            ReportEffect::Duplicate
        );
        assert_eq!(s.progress().successes["p"], 4);
        drop(s);
        let s = State::open(config(plan, 2, 3), Some(&path), T0 + 7 * MIN).unwrap();
        assert_eq!(s.progress().successes["p"], 4);
        assert_eq!(s.progress().committed["p"], 5);
        assert_eq!(
            s.store.plan_progress(),
            vec![("p".to_string(), "pendulum".to_string(), 5, 4)]
        );
    }

    #[test]
    fn a_worker_hosting_sessions_the_coordinator_cut_is_told_to_close_them() {
        let mut s = state(two_rows(), 1, 4);
        let mut h = hello("w1", 2);
        h.active_sessions = vec!["s-old-1".into()];
        assert_eq!(s.worker_hello(&h), vec!["s-old-1".to_string()]);
        // Its slot stays taken until the worker closes it.
        assert_eq!(s.status(T0).workers[0].sessions, 1);
        s.session_closed("s-old-1", 3, "closed", T0).unwrap();
        assert_eq!(s.status(T0).workers[0].sessions, 0);
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        h.active_sessions = vec![a.session_id.clone()];
        assert!(
            s.worker_hello(&h).is_empty(),
            "its own open session is not stale"
        );
    }

    #[test]
    fn a_replaced_registry_refuses_revoked_and_old_tokens_and_admits_new_operators() {
        let mut s = state(two_rows(), 2, 4);
        s.worker_hello(&hello("w1", 4));
        let (_, a) = join(&mut s, "o0", T0).unwrap();
        s.episode_report(&ok(&a, 0), T0).unwrap();
        // o0 revoked, o1's token rotated to `t2`, o2 added.
        let mut reg = Registry::new(&[
            OperatorEntry {
                id: "o1".into(),
                token_hash: Some(crate::hash_token(&[1; 16], "t2")),
                token: None,
                proficiency: "okay".into(),
            },
            OperatorEntry::with_token("o2", "t", "better").unwrap(),
        ])
        .unwrap();
        reg.set_revoked(["o0".to_string()]);
        assert_eq!(s.replace_registry(reg), vec!["o0".to_string()]);
        // The caller closes o0's open session on its worker.
        assert_eq!(
            s.open_session("o0"),
            Some((a.session_id.clone(), "w1".to_string()))
        );
        assert_eq!(s.open_session("o1"), None);
        assert_eq!(
            s.decide("o0", "t", T0),
            Decision::Refuse("operator `o0` is revoked".into())
        );
        assert_eq!(
            s.decide("o1", "t", T0),
            Decision::Refuse("bad token".into())
        );
        assert!(matches!(s.decide("o1", "t2", T0), Decision::Assign(_)));
        let (p, _) = join(&mut s, "o2", T0).unwrap();
        assert_eq!(p.proficiency, "better");
        // What o0 collected still counts, and so do its session's late reports.
        assert_eq!(
            s.episode_report(&ok(&a, 1), T0).unwrap(),
            ReportEffect::Counted
        );
        assert_eq!(s.progress().per_operator["o0"], 2);
        // Once its worker closes the session, nothing is left to close for o0. An operator
        // removed from the registry (not kept as revoked) is refused as unknown, and its open
        // session is returned for closing like a revoked one's.
        s.session_closed(&a.session_id, 2, "operator revoked", T0 + MIN)
            .unwrap();
        assert_eq!(s.open_session("o0"), None);
        assert_eq!(
            s.replace_registry(Registry::new(&entries(1)).unwrap()),
            vec!["o2".to_string()]
        );
        assert_eq!(
            s.decide("o1", "t2", T0 + MIN),
            Decision::Refuse("unknown operator `o1`".into())
        );
    }
}
