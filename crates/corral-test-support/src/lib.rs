//! Test support shared by corral's integration and end-to-end tests: a timeout on every await,
//! free loopback endpoints, and [`LocalStack`], a thin test wrapper over `corral_stack::Stack`
//! (router, coordinator, archiver and workers in-process on an ephemeral port, each role with
//! its own Zenoh session) that panics instead of returning errors.
//!
//! ```no_run
//! # async fn demo() {
//! use corral_test_support::{within, LocalStack, StackOptions};
//! let dir = std::env::temp_dir().join("demo-dataset");
//! let stack = LocalStack::start(StackOptions::new(&dir)).await;
//! // … run operators against stack.client() …
//! let done = within(30, "stack shutdown", stack.stop()).await;
//! # }
//! ```

// Test support panics by design: a failed precondition is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

pub mod auth;
pub mod browser;

use std::future::Future;
use std::path::{Path, PathBuf};
use std::time::Duration;

use corral_bus::BusConfig;
use corral_coordinator::{LimitsConfig, OperatorEntry, Plan, PlanTask, Progress, SimplePlan};
use corral_stack::Stack;
use tokio::sync::watch;

pub use corral_stack::StackReport;

/// Awaits `fut` for at most `secs` seconds; panics naming `what` if it takes longer, so a hung
/// test fails with a reason instead of eating CI.
pub async fn within<F: Future>(secs: u64, what: &str, fut: F) -> F::Output {
    match tokio::time::timeout(Duration::from_secs(secs), fut).await {
        Ok(v) => v,
        Err(_) => panic!("timed out after {secs} s: {what}"),
    }
}

/// A free TCP endpoint on loopback.
pub fn free_endpoint() -> String {
    corral_bus::free_tcp_endpoint().expect("a free loopback port")
}

/// What to start.
#[derive(Debug, Clone)]
pub struct StackOptions {
    /// Dataset directory.
    pub out: PathBuf,
    /// Registered operators `(id, token, proficiency)`.
    pub operators: Vec<(String, String, String)>,
    /// Plan lines `(task, embodiment, target, rate)`: the simple form, which counts every
    /// committed episode and has no diversity rules.
    pub plan: Vec<(String, String, u32, f64)>,
    /// A full plan (targets of successes, diversity rules); replaces `plan` when set.
    pub full_plan: Option<Plan>,
    /// Coordinator session limits.
    pub limits: LimitsConfig,
    /// Coordinator state file; `None`: in memory.
    pub state_path: Option<PathBuf>,
    /// Episodes per session.
    pub episodes_per_session: u32,
    /// Lockstep sessions.
    pub lockstep: bool,
    /// Worker ids (each with capacity `capacity`).
    pub workers: Vec<String>,
    /// Sessions per worker.
    pub capacity: u32,
    /// Mutual TLS and the router's access control: the directory of certificates made by
    /// `deploy/tls/gen-certs.sh` (`router`, `coordinator`, `archiver`, `gateway`, the
    /// operators, and `worker-<id>` for each worker: see [`StackOptions::tls_identities`]).
    /// `None`: plain TCP, no filtering.
    pub tls: Option<PathBuf>,
    /// How long a worker keeps a session whose operator's presence is gone.
    pub abandon_grace: Duration,
}

impl StackOptions {
    /// Two operators (`alice`/better, `bob`/okay), one worker `w1` of capacity 4, lockstep, a
    /// plan of 2 pendulum + 2 cart-pole episodes, 2 episodes per session.
    pub fn new(out: &Path) -> StackOptions {
        StackOptions {
            out: out.to_path_buf(),
            operators: vec![
                ("alice".into(), "alice-token".into(), "better".into()),
                ("bob".into(), "bob-token".into(), "okay".into()),
            ],
            plan: vec![
                ("pendulum-swingup".into(), "pendulum".into(), 2, 20.0),
                ("cartpole-balance".into(), "cartpole".into(), 2, 50.0),
            ],
            full_plan: None,
            limits: LimitsConfig::default(),
            state_path: None,
            episodes_per_session: 2,
            lockstep: true,
            workers: vec!["w1".into()],
            capacity: 4,
            tls: None,
            abandon_grace: Duration::from_secs(60),
        }
    }

    /// The identities `deploy/tls/gen-certs.sh` must make certificates for to run these
    /// options over TLS (the router's is always made).
    pub fn tls_identities(&self) -> Vec<String> {
        ["coordinator", "archiver", "gateway"]
            .into_iter()
            .map(String::from)
            .chain(
                self.workers
                    .iter()
                    .map(|id| corral_bus::security::worker_identity(id)),
            )
            .chain(self.operators.iter().map(|(id, _, _)| id.clone()))
            .collect()
    }
}

/// Roles running in this process, connected through one router on an ephemeral port.
#[derive(Debug)]
pub struct LocalStack {
    /// The router's endpoint.
    pub endpoint: String,
    /// The certificates, when the stack runs over mutual TLS with access control.
    pub tls: Option<PathBuf>,
    /// The coordinator's and the archiver's keys (every role pins them).
    pub keys: corral_wire::auth::EmbeddedKeys,
    /// Plan progress, updated by the coordinator.
    pub progress: watch::Receiver<Progress>,
    stack: Stack,
}

impl LocalStack {
    /// Starts router, archiver, coordinator and workers; returns once the coordinator knows
    /// every worker.
    pub async fn start(options: StackOptions) -> LocalStack {
        let operators = options
            .operators
            .iter()
            .map(|(id, token, proficiency)| {
                OperatorEntry::with_token(id, token, proficiency).unwrap()
            })
            .collect();
        let plan = options.full_plan.clone().unwrap_or_else(|| {
            Plan::from(SimplePlan {
                tasks: options
                    .plan
                    .iter()
                    .map(|(t, e, n, r)| PlanTask {
                        task_id: t.clone(),
                        embodiment: e.clone(),
                        target_episodes: *n,
                        control_rate_hz: *r,
                    })
                    .collect(),
            })
        });
        let mut stack = Stack::start(corral_stack::StackOptions {
            tls: options.tls.clone(),
            operators,
            limits: options.limits,
            state_path: options.state_path.clone(),
            episodes_per_session: options.episodes_per_session,
            lockstep: options.lockstep,
            workers: options.workers.clone(),
            capacity: options.capacity,
            abandon_grace: Some(options.abandon_grace),
            ..corral_stack::StackOptions::new(options.out.clone(), plan)
        })
        .await
        .unwrap();
        let n = options.workers.len() as u32;
        stack.workers_ready(n, 20).await.unwrap();
        LocalStack {
            endpoint: stack.endpoint.clone(),
            tls: stack.tls.clone(),
            keys: stack.keys.clone(),
            progress: stack.progress.clone(),
            stack,
        }
    }

    /// A client bus config pointing at this stack's router. Over TLS it presents the
    /// `gateway` certificate, which may act for every operator.
    pub fn client(&self) -> BusConfig {
        self.client_as("gateway")
    }

    /// A client bus config presenting `identity`'s certificate (plain TCP without TLS).
    pub fn client_as(&self, identity: &str) -> BusConfig {
        self.stack.client_as(identity)
    }

    /// Waits until at least `n` episodes are committed and counted.
    pub async fn wait_committed(&mut self, n: u32, secs: u64) -> Progress {
        // The stack's own limit is a second longer, so that `within` names what hung.
        within(
            secs,
            &format!("{n} episodes committed"),
            self.stack.wait_committed(n, secs + 1),
        )
        .await
        .unwrap()
    }

    /// Stops the workers (they deliver and report what they hold), the coordinator, then the
    /// archiver; returns what they reported.
    pub async fn stop(self) -> StackReport {
        self.stack.stop().await.unwrap()
    }
}
