//! The assignment benchmark (`cargo bench -p corral-coordinator`): join decisions of the pure
//! state machine, no bus, at fleet scale.
//!
//! 1000 operators and 200 workers of 5 slots; a plan of 4 lines with diversity rules. Operators
//! join in turn; every join is a full decision (authentication, session limits, plan deficit,
//! share cap, worker by load). A granted session is opened (a write to the store), and when all
//! slots are taken the oldest session reports its episodes and closes, so the state churns like
//! a busy day. The clock moves 50 ms per join, so limits and breaks come into play.

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use corral_wire::record::{ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome};
use corral_wire::worker_to_coordinator::{EpisodeReport, WorkerHello};

use crate::registry::{OperatorEntry, Registry};
use crate::state::{Decision, State, StateConfig};
use crate::{CoordinatorError, LimitsConfig, Plan, PlanCount, PlanRow};

/// Figures of one run.
#[derive(Debug, Clone)]
pub struct AssignReport {
    /// Operators registered.
    pub operators: usize,
    /// Workers present.
    pub workers: usize,
    /// Join decisions measured.
    pub decisions: usize,
    /// Of those, sessions granted.
    pub assigned: usize,
    /// Decision time, median.
    pub p50: Duration,
    /// Decision time, 99th percentile.
    pub p99: Duration,
    /// Decision time, worst.
    pub max: Duration,
    /// Joins handled per second (decision + recording the session; episode reports and
    /// closes included in the elapsed time).
    pub joins_per_s: f64,
}

impl std::fmt::Display for AssignReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        write!(
            f,
            "assignment: {} operators, {} workers, {} decisions ({} assigned): p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {:.0} joins/s",
            self.operators,
            self.workers,
            self.decisions,
            self.assigned,
            us(self.p50),
            us(self.p99),
            us(self.max),
            self.joins_per_s
        )
    }
}

/// Runs the benchmark; `state_path` `None` keeps the store in memory.
pub fn assign(
    operators: usize,
    workers: usize,
    decisions: usize,
    state_path: Option<&Path>,
) -> Result<AssignReport, CoordinatorError> {
    let salt = [3u8; crate::SALT_LEN];
    let entries: Vec<OperatorEntry> = (0..operators)
        .map(|i| OperatorEntry {
            id: format!("op{i}"),
            token_hash: Some(crate::hash_token(&salt, &format!("t{i}"))),
            token: None,
            proficiency: "okay".into(),
        })
        .collect();
    let mut rows = Vec::new();
    for (i, (task, emb)) in [
        ("pendulum-swingup", "pendulum"),
        ("cartpole-balance", "cartpole"),
        ("reach", "arm"),
        ("push", "arm2"),
    ]
    .iter()
    .enumerate()
    {
        let mut r = PlanRow::simple(task, emb, 1_000_000, 20.0);
        r.min_operators = 50;
        r.max_share = 0.01 + 0.01 * i as f64;
        rows.push(r);
    }
    let plan = Plan {
        count: PlanCount::Successes,
        rows,
        origin: "<bench>".into(),
    };
    let registry = Registry::new(&entries)?;
    let mut now: u64 = 1_700_000_000_000_000_000;
    let mut state = State::open(
        StateConfig {
            plan,
            limits: LimitsConfig::default(),
            per_session: 5,
            lockstep: true,
            registry,
        },
        state_path,
        now,
    )?;
    for w in 0..workers {
        state.worker_hello(&WorkerHello {
            worker_id: format!("w{w}"),
            capacity: 5,
            embodiments: vec![
                "pendulum".into(),
                "cartpole".into(),
                "arm".into(),
                "arm2".into(),
            ],
            active_sessions: vec![],
            software_version: "bench".into(),
            worker_key: [0; 32],
            key_rotation: None,
        });
    }
    let mut open: VecDeque<(String, corral_wire::teleop_to_coordinator::Assignment)> =
        VecDeque::new();
    let mut times = Vec::with_capacity(decisions);
    let mut assigned = 0;
    let mut episode = 0u64;
    let started = Instant::now();
    for j in 0..decisions {
        now += 50_000_000;
        let i = j % operators;
        let (id, token) = (format!("op{i}"), format!("t{i}"));
        let t = Instant::now();
        let decision = state.decide(&id, &token, now);
        times.push(t.elapsed());
        if let Decision::Assign(p) = decision
            && let Some(worker) = p.workers.first()
        {
            let a = state.assignment(&p, worker);
            state.session_opened(&p, &a, now)?;
            open.push_back((p.session_id.clone(), a));
            assigned += 1;
        }
        // Keep the fleet full but churning: the oldest session finishes once slots run low.
        while open.len() >= workers * 5 - 10 {
            let Some((sid, a)) = open.pop_front() else {
                break;
            };
            for k in 0..a.max_episodes {
                episode += 1;
                state.episode_report(&report(&a, episode, k % 3 != 0), now)?;
            }
            state.session_closed(&sid, a.max_episodes, "done", now)?;
        }
    }
    let elapsed = started.elapsed();
    times.sort();
    let pct = |q: f64| corral_wire::quantile::duration_quantile(&times, q).unwrap_or_default();
    Ok(AssignReport {
        operators,
        workers,
        decisions,
        assigned,
        p50: pct(0.50),
        p99: pct(0.99),
        max: times.last().copied().unwrap_or_default(),
        joins_per_s: decisions as f64 / elapsed.as_secs_f64(),
    })
}

fn report(
    a: &corral_wire::teleop_to_coordinator::Assignment,
    n: u64,
    success: bool,
) -> EpisodeReport {
    EpisodeReport {
        committed: true,
        // The state machine counts what `lib.rs` verified; the receipt is checked there.
        receipt: None,
        meta: EpisodeMeta {
            episode_id: format!("{}-e{n}", a.session_id),
            task_id: a.task_id.clone(),
            operator_id: a.operator_id.clone(),
            proficiency: String::new(),
            embodiment: a.embodiment.clone(),
            instruction: String::new(),
            control_rate_hz: a.control_rate_hz,
            seed: n,
            success,
            outcome: if success {
                EpisodeOutcome::Success
            } else {
                EpisodeOutcome::Failure
            },
            length: 10,
            started_at_ns: 0,
            ended_at_ns: 0,
            session_id: a.session_id.clone(),
            worker_id: a.worker_id.clone(),
            software_version: String::new(),
            joint_names: vec![],
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![],
                high: vec![],
                names: vec![],
            },
            env_config: String::new(),
            lockstep: true,
        },
    }
}
