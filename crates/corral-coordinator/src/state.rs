//! The coordinator's bookkeeping: workers, sessions and plan progress. Pure data, no I/O, so
//! every rule is unit-testable.

use std::collections::{BTreeMap, HashMap, HashSet};

use corral_wire::record::EpisodeOutcome;
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::worker_to_coordinator::{EpisodeReport, WorkerHello};

use crate::{CoordinatorConfig, PlanTask};

/// Progress of the plan, as `corral up` and operators' dashboards see it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Progress {
    /// Committed, non-aborted episodes per task.
    pub committed: BTreeMap<String, u32>,
    /// Of those, successful ones per task.
    pub successes: BTreeMap<String, u32>,
    /// Committed episodes per operator.
    pub per_operator: BTreeMap<String, u32>,
    /// Target per task.
    pub targets: BTreeMap<String, u32>,
    /// Sessions open now.
    pub open_sessions: u32,
    /// Sessions opened since start.
    pub sessions_opened: u32,
    /// Workers present now.
    pub workers: u32,
}

impl Progress {
    /// Committed episodes over all tasks.
    pub fn total_committed(&self) -> u32 {
        self.committed.values().sum()
    }
}

#[derive(Debug)]
struct Worker {
    capacity: u32,
    embodiments: Vec<String>,
    sessions: HashSet<String>,
}

#[derive(Debug)]
struct Session {
    operator_id: String,
    worker_id: String,
    task_id: String,
    /// Episodes still expected from this session (reserved against the plan).
    remaining: u32,
    /// Episodes reported so far.
    reported: u32,
}

/// A closed session whose recorded episodes are not all reported yet.
#[derive(Debug)]
struct Draining {
    task_id: String,
    pending: u32,
}

#[derive(Debug)]
pub(crate) struct State {
    tasks: Vec<PlanTask>,
    workers: HashMap<String, Worker>,
    sessions: HashMap<String, Session>,
    draining: HashMap<String, Draining>,
    counted: HashSet<String>,
    progress: Progress,
    next_session: u64,
    epoch_ms: u64,
}

impl State {
    pub(crate) fn new(config: &CoordinatorConfig) -> State {
        let mut progress = Progress::default();
        for t in &config.plan.tasks {
            *progress.targets.entry(t.task_id.clone()).or_insert(0) += t.target_episodes;
            progress.committed.entry(t.task_id.clone()).or_insert(0);
            progress.successes.entry(t.task_id.clone()).or_insert(0);
        }
        State {
            tasks: config.plan.tasks.clone(),
            workers: HashMap::new(),
            sessions: HashMap::new(),
            draining: HashMap::new(),
            counted: HashSet::new(),
            progress,
            next_session: 0,
            epoch_ms: corral_wire::unix_now_ns() / 1_000_000,
        }
    }

    pub(crate) fn progress(&self) -> Progress {
        let mut p = self.progress.clone();
        p.open_sessions = self.sessions.len() as u32;
        p.workers = self.workers.len() as u32;
        p
    }

    pub(crate) fn plan_complete(&self) -> bool {
        self.tasks
            .iter()
            .all(|t| self.committed(&t.task_id) >= t.target_episodes)
    }

    fn committed(&self, task_id: &str) -> u32 {
        self.progress.committed.get(task_id).copied().unwrap_or(0)
    }

    /// Episodes expected but not yet reported: what open sessions may still record, plus what
    /// closed sessions recorded that is still on its way to the archiver.
    fn reserved(&self, task_id: &str) -> u32 {
        let open: u32 = self
            .sessions
            .values()
            .filter(|s| s.task_id == task_id)
            .map(|s| s.remaining)
            .sum();
        let draining: u32 = self
            .draining
            .values()
            .filter(|d| d.task_id == task_id)
            .map(|d| d.pending)
            .sum();
        open + draining
    }

    /// The task with the largest unreserved deficit whose robot some worker can simulate, and
    /// how many episodes the session should collect.
    pub(crate) fn next_task(&self, per_session: u32) -> Option<(PlanTask, u32)> {
        self.tasks
            .iter()
            .filter(|t| {
                self.workers
                    .values()
                    .any(|w| w.embodiments.contains(&t.embodiment))
            })
            .map(|t| {
                let have = self.committed(&t.task_id) + self.reserved(&t.task_id);
                (t, t.target_episodes.saturating_sub(have))
            })
            .filter(|(_, deficit)| *deficit > 0)
            // Largest deficit first; ties go to the earlier plan line.
            .max_by(|a, b| a.1.cmp(&b.1).then(std::cmp::Ordering::Greater))
            .map(|(t, deficit)| (t.clone(), deficit.min(per_session)))
    }

    /// Live workers that can simulate `embodiment` and have a free slot, most free first.
    pub(crate) fn workers_for(&self, embodiment: &str) -> Vec<String> {
        let mut ws: Vec<(&String, u32)> = self
            .workers
            .iter()
            .filter(|(_, w)| w.embodiments.iter().any(|e| e == embodiment))
            .map(|(id, w)| (id, w.capacity.saturating_sub(w.sessions.len() as u32)))
            .filter(|(_, free)| *free > 0)
            .collect();
        ws.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
        ws.into_iter().map(|(id, _)| id.clone()).collect()
    }

    pub(crate) fn open_session_of(&self, operator_id: &str) -> Option<String> {
        self.sessions
            .iter()
            .find(|(_, s)| s.operator_id == operator_id)
            .map(|(id, _)| id.clone())
    }

    pub(crate) fn new_session_id(&mut self) -> String {
        self.next_session += 1;
        format!("s{}-{}", self.epoch_ms, self.next_session)
    }

    /// A seed base unique to the session, so no two sessions replay the same episodes.
    pub(crate) fn seed_for(&self, session_id: &str) -> u64 {
        // FNV-1a: stable across builds and platforms, unlike std's hasher.
        session_id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        }) & 0x0000_ffff_ffff_ff00
    }

    pub(crate) fn session_opened(&mut self, a: &Assignment) {
        if let Some(w) = self.workers.get_mut(&a.worker_id) {
            w.sessions.insert(a.session_id.clone());
        }
        self.sessions.insert(
            a.session_id.clone(),
            Session {
                operator_id: a.operator_id.clone(),
                worker_id: a.worker_id.clone(),
                task_id: a.task_id.clone(),
                remaining: a.max_episodes,
                reported: 0,
            },
        );
        self.progress.sessions_opened += 1;
    }

    /// The worker closed a session after recording `recorded` episodes; those not yet reported
    /// stay reserved until they are.
    pub(crate) fn session_closed(&mut self, session_id: &str, recorded: u32) {
        if let Some(s) = self.sessions.remove(session_id) {
            if let Some(w) = self.workers.get_mut(&s.worker_id) {
                w.sessions.remove(session_id);
            }
            let pending = recorded.saturating_sub(s.reported);
            if pending > 0 {
                self.draining.insert(
                    session_id.to_string(),
                    Draining {
                        task_id: s.task_id,
                        pending,
                    },
                );
            }
        }
    }

    pub(crate) fn worker_hello(&mut self, hello: &WorkerHello) {
        let w = self
            .workers
            .entry(hello.worker_id.clone())
            .or_insert(Worker {
                capacity: hello.capacity,
                embodiments: Vec::new(),
                sessions: HashSet::new(),
            });
        w.capacity = hello.capacity;
        w.embodiments = hello.embodiments.clone();
        w.sessions.extend(hello.active_sessions.iter().cloned());
    }

    /// A worker disappeared: its sessions are gone, their reservations released. Returns how
    /// many sessions were open on it.
    pub(crate) fn worker_left(&mut self, worker_id: &str) -> usize {
        self.workers.remove(worker_id);
        let before = self.sessions.len();
        self.sessions.retain(|_, s| s.worker_id != worker_id);
        before - self.sessions.len()
    }

    /// Counts a committed episode once, whatever the number of reports.
    pub(crate) fn episode_report(&mut self, report: &EpisodeReport) {
        let m = &report.meta;
        if self.counted.contains(&m.episode_id) {
            return;
        }
        if let Some(s) = self.sessions.get_mut(&m.session_id) {
            s.remaining = s.remaining.saturating_sub(1);
            s.reported += 1;
        } else if let Some(d) = self.draining.get_mut(&m.session_id) {
            d.pending = d.pending.saturating_sub(1);
            if d.pending == 0 {
                self.draining.remove(&m.session_id);
            }
        }
        if !report.committed || m.outcome == EpisodeOutcome::Aborted {
            return;
        }
        if !self.counted.insert(m.episode_id.clone()) {
            return;
        }
        *self
            .progress
            .committed
            .entry(m.task_id.clone())
            .or_insert(0) += 1;
        if m.success {
            *self
                .progress
                .successes
                .entry(m.task_id.clone())
                .or_insert(0) += 1;
        }
        *self
            .progress
            .per_operator
            .entry(m.operator_id.clone())
            .or_insert(0) += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{OperatorEntry, Plan};
    use corral_wire::record::{ActionKind, ActionSpace, EpisodeMeta};

    fn config() -> CoordinatorConfig {
        CoordinatorConfig {
            bus: corral_bus::BusConfig::default(),
            operators: vec![OperatorEntry {
                id: "a".into(),
                token: "t".into(),
                proficiency: String::new(),
            }],
            plan: Plan {
                tasks: vec![
                    PlanTask {
                        task_id: "p".into(),
                        embodiment: "pendulum".into(),
                        target_episodes: 6,
                        control_rate_hz: 20.0,
                    },
                    PlanTask {
                        task_id: "c".into(),
                        embodiment: "cartpole".into(),
                        target_episodes: 6,
                        control_rate_hz: 50.0,
                    },
                ],
            },
            episodes_per_session: 4,
            lockstep: false,
        }
    }

    fn hello(id: &str, capacity: u32) -> WorkerHello {
        WorkerHello {
            worker_id: id.into(),
            capacity,
            embodiments: vec!["pendulum".into(), "cartpole".into()],
            active_sessions: vec![],
            software_version: "test".into(),
        }
    }

    fn assignment(
        state: &mut State,
        op: &str,
        task: &PlanTask,
        episodes: u32,
        worker: &str,
    ) -> Assignment {
        Assignment {
            session_id: state.new_session_id(),
            operator_id: op.into(),
            worker_id: worker.into(),
            task_id: task.task_id.clone(),
            embodiment: task.embodiment.clone(),
            instruction: String::new(),
            control_rate_hz: task.control_rate_hz,
            max_episodes: episodes,
            action_space: ActionSpace {
                kind: ActionKind::Discrete { n: 2 },
                low: vec![],
                high: vec![],
                names: vec![],
            },
            lockstep: false,
        }
    }

    fn report(a: &Assignment, k: u32, committed: bool, outcome: EpisodeOutcome) -> EpisodeReport {
        EpisodeReport {
            committed,
            meta: EpisodeMeta {
                episode_id: format!("{}-e{k:03}", a.session_id),
                task_id: a.task_id.clone(),
                operator_id: a.operator_id.clone(),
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
            },
        }
    }

    #[test]
    fn no_task_without_a_worker_for_its_robot() {
        let state = State::new(&config());
        assert!(state.next_task(4).is_none());
    }

    #[test]
    fn deficits_spread_sessions_over_tasks_and_cap_the_last_session() {
        let mut state = State::new(&config());
        state.worker_hello(&hello("w1", 8));
        let (t1, n1) = state.next_task(4).unwrap();
        assert_eq!((t1.task_id.as_str(), n1), ("p", 4));
        let a1 = assignment(&mut state, "a", &t1, n1, "w1");
        state.session_opened(&a1);
        let (t2, n2) = state.next_task(4).unwrap();
        assert_eq!((t2.task_id.as_str(), n2), ("c", 4));
        let a2 = assignment(&mut state, "b", &t2, n2, "w1");
        state.session_opened(&a2);
        // Both tasks have 2 left; the session is capped to the deficit.
        let (t3, n3) = state.next_task(4).unwrap();
        assert_eq!((t3.task_id.as_str(), n3), ("p", 2));
    }

    #[test]
    fn episodes_count_once_and_aborted_or_uncommitted_never() {
        let mut state = State::new(&config());
        state.worker_hello(&hello("w1", 2));
        let task = config().plan.tasks[0].clone();
        let a = assignment(&mut state, "a", &task, 4, "w1");
        state.session_opened(&a);
        state.episode_report(&report(&a, 0, true, EpisodeOutcome::Success));
        state.episode_report(&report(&a, 0, true, EpisodeOutcome::Success)); // duplicate
        state.episode_report(&report(&a, 1, true, EpisodeOutcome::Aborted));
        state.episode_report(&report(&a, 2, false, EpisodeOutcome::Success));
        state.episode_report(&report(&a, 3, true, EpisodeOutcome::Truncated));
        let p = state.progress();
        assert_eq!(p.committed["p"], 2);
        assert_eq!(p.successes["p"], 1);
        assert_eq!(p.per_operator["a"], 2);
    }

    #[test]
    fn workers_are_chosen_by_free_capacity_and_a_dead_worker_releases_its_sessions() {
        let mut state = State::new(&config());
        state.worker_hello(&hello("w1", 1));
        state.worker_hello(&hello("w2", 3));
        assert_eq!(
            state.workers_for("pendulum"),
            vec!["w2".to_string(), "w1".to_string()]
        );
        let task = config().plan.tasks[0].clone();
        let a = assignment(&mut state, "a", &task, 4, "w2");
        state.session_opened(&a);
        assert_eq!(state.open_session_of("a"), Some(a.session_id.clone()));
        state.worker_left("w2");
        assert_eq!(state.open_session_of("a"), None);
        assert_eq!(state.workers_for("pendulum"), vec!["w1".to_string()]);
        assert_eq!(state.next_task(4).unwrap().1, 4);
    }

    #[test]
    fn a_closed_session_keeps_its_unreported_episodes_reserved() {
        let mut cfg = config();
        cfg.plan.tasks.truncate(1);
        cfg.plan.tasks[0].target_episodes = 2;
        let mut state = State::new(&cfg);
        state.worker_hello(&hello("w1", 2));
        let task = cfg.plan.tasks[0].clone();
        let a = assignment(&mut state, "a", &task, 2, "w1");
        state.session_opened(&a);
        state.episode_report(&report(&a, 0, true, EpisodeOutcome::Success));
        // Closed after recording both; the second is still uploading.
        state.session_closed(&a.session_id, 2);
        assert!(
            state.next_task(4).is_none(),
            "the in-flight episode stays reserved"
        );
        assert_eq!(
            state.open_session_of("a"),
            None,
            "the operator may join again"
        );
        state.episode_report(&report(&a, 1, true, EpisodeOutcome::Success));
        assert!(state.plan_complete());
    }

    #[test]
    fn plan_completes_when_every_target_is_committed() {
        let mut cfg = config();
        cfg.plan.tasks.truncate(1);
        cfg.plan.tasks[0].target_episodes = 1;
        let mut state = State::new(&cfg);
        state.worker_hello(&hello("w1", 1));
        let task = cfg.plan.tasks[0].clone();
        let a = assignment(&mut state, "a", &task, 1, "w1");
        state.session_opened(&a);
        assert!(!state.plan_complete());
        assert!(state.next_task(4).is_none(), "the only episode is reserved");
        state.episode_report(&report(&a, 0, true, EpisodeOutcome::Failure));
        assert!(state.plan_complete());
    }
}
