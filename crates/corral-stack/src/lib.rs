//! The whole corral system in one process: a router on a loopback port, then the archiver,
//! the coordinator, the workers and (optionally) scripted operators, each a task with its own
//! Zenoh session connected to that router — the same topology as a multi-machine deployment.
//! `corral up`, the benchmarks and the tests' `LocalStack` all start it through [`Stack`].
//!
//! The archiver, the coordinator and the workers run until they are stopped: the first of them
//! to fail (or to end on its own) stops every other role at once, and its error is what
//! [`Stack::failed`], [`Stack::wait_committed`] and [`Stack::stop`] return. Scripted operators
//! are clients, not roles: they end when their episodes are done and their outcomes are
//! collected with [`Stack::take_bots`].
//!
//! ```no_run
//! # async fn demo(plan: corral_coordinator::Plan) -> Result<(), corral_stack::StackError> {
//! use corral_stack::{Stack, StackOptions};
//! let mut stack = Stack::start(StackOptions::new("data".into(), plan)).await?;
//! stack.wait_committed(4, 60).await?;
//! let report = stack.stop().await?;
//! println!("{} committed", report.archiver.committed);
//! # Ok(()) }
//! ```

mod error;
pub mod plan;

use std::future::Future;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use corral_archiver::{ArchiverConfig, ArchiverReport};
use corral_bot::{BotConfig, BotError, BotReport, OperatorProfile};
use corral_bus::{Bus, BusConfig};
use corral_coordinator::{CoordinatorConfig, LimitsConfig, OperatorEntry, Plan, Progress};
use corral_wire::auth::EmbeddedKeys;
use corral_worker::{WorkerConfig, WorkerReport};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

pub use error::StackError;
pub use plan::{DEFAULT_TASKS, parse_profiles, plan_for, profile_for, task_mix};

/// How long the other roles get to stop once one has failed; their own errors follow from it.
const STOP_AFTER_FAILURE: Duration = Duration::from_secs(5);

/// A scripted operator the stack starts once the roles are up.
#[derive(Debug, Clone)]
pub struct BotSpec {
    /// Operator id (registered in [`StackOptions::operators`]).
    pub operator_id: String,
    /// Its token.
    pub token: String,
    /// How it drives.
    pub profile: OperatorProfile,
    /// Its random seed.
    pub seed: u64,
    /// Episodes it collects before it stops; `None`: until stopped.
    pub episodes: Option<u32>,
}

/// What to start.
#[derive(Debug, Clone)]
pub struct StackOptions {
    /// Dataset directory.
    pub out: PathBuf,
    /// The router's endpoint; `None`: a free port on 127.0.0.1.
    pub listen: Option<String>,
    /// Join the router already listening at this endpoint instead of starting one (a
    /// benchmark measuring raw Zenoh through the same router first). Replaces `listen`.
    pub connect: Option<String>,
    /// Mutual TLS and the router's access control: the directory of certificates made by
    /// `deploy/tls/gen-certs.sh`. `None`: plain TCP, no filtering.
    pub tls: Option<PathBuf>,
    /// The run's keys; `None`: fresh ones.
    pub keys: Option<EmbeddedKeys>,
    /// Registered operators.
    pub operators: Vec<OperatorEntry>,
    /// What the coordinator collects.
    pub plan: Plan,
    /// Coordinator session limits.
    pub limits: LimitsConfig,
    /// Coordinator state file; `None`: in memory.
    pub state_path: Option<PathBuf>,
    /// Episodes per session.
    pub episodes_per_session: u32,
    /// Lockstep sessions.
    pub lockstep: bool,
    /// Worker ids.
    pub workers: Vec<String>,
    /// Sessions per worker.
    pub capacity: u32,
    /// How long a worker keeps a session whose operator's presence is gone; `None`: the
    /// worker's default.
    pub abandon_grace: Option<Duration>,
    /// Scripted operators to start.
    pub bots: Vec<BotSpec>,
}

impl StackOptions {
    /// No operators or bots, one worker `worker-1` of capacity 4, the coordinator's default
    /// limits, in-memory state, 4 episodes per session, real time, fresh keys.
    pub fn new(out: PathBuf, plan: Plan) -> StackOptions {
        StackOptions {
            out,
            listen: None,
            connect: None,
            tls: None,
            keys: None,
            operators: Vec::new(),
            plan,
            limits: LimitsConfig::default(),
            state_path: None,
            episodes_per_session: 4,
            lockstep: false,
            workers: vec!["worker-1".into()],
            capacity: 4,
            abandon_grace: None,
            bots: Vec::new(),
        }
    }
}

/// What the roles reported when stopped.
#[derive(Debug)]
pub struct StackReport {
    /// Coordinator's final progress.
    pub progress: Progress,
    /// Per worker, in the order of [`StackOptions::workers`].
    pub workers: Vec<WorkerReport>,
    /// Archiver.
    pub archiver: ArchiverReport,
}

/// The first role failure, and the token cancelled when it is recorded.
#[derive(Debug, Clone, Default)]
struct Failure {
    first: Arc<Mutex<Option<StackError>>>,
    failed: CancellationToken,
}

impl Failure {
    fn record(&self, error: StackError) {
        if let Ok(mut first) = self.first.lock()
            && first.is_none()
        {
            *first = Some(error);
        }
        self.failed.cancel();
    }

    /// The first failure, if any (each call gets its own copy).
    fn get(&self) -> Option<StackError> {
        let first = self.first.lock().ok()?;
        first.as_ref().and_then(StackError::role_copy)
    }
}

/// Spawns `role` under supervision: its error, or its ending before `stopped` is cancelled,
/// is recorded as the stack's failure (which stops every role). Returns its result only when
/// it stopped as asked.
fn supervise<T, E, F>(
    role: String,
    stopped: CancellationToken,
    failure: Failure,
    run: F,
) -> JoinHandle<Option<T>>
where
    T: Send + 'static,
    E: std::error::Error + Send + Sync + 'static,
    F: Future<Output = Result<T, E>> + Send + 'static,
{
    tokio::spawn(async move {
        // Its own task, so that a panic is seen here as a `JoinError`.
        let error = match tokio::spawn(run).await {
            Ok(Ok(v)) if stopped.is_cancelled() => return Some(v),
            Ok(Ok(_)) => StackError::RoleEnded { role },
            Ok(Err(e)) => StackError::RoleFailed {
                role,
                source: Arc::new(e),
            },
            Err(e) => StackError::RoleTask {
                role,
                source: Arc::new(e),
            },
        };
        failure.record(error);
        None
    })
}

/// Roles running in this process, connected through one router.
#[derive(Debug)]
pub struct Stack {
    /// The router's endpoint.
    pub endpoint: String,
    /// The certificates, when the stack runs over mutual TLS with access control.
    pub tls: Option<PathBuf>,
    /// The coordinator's and the archiver's keys (every role pins them).
    pub keys: EmbeddedKeys,
    /// Plan progress, updated by the coordinator.
    pub progress: watch::Receiver<Progress>,
    /// `None` when the stack joined a router it does not own.
    router: Option<Bus>,
    // Roles stop in order: operators, workers (which deliver what they still hold and report
    // it), the coordinator (which counts those reports), and last the archiver.
    stop_bots: CancellationToken,
    stop_workers: CancellationToken,
    stop_coordinator: CancellationToken,
    stop_archiver: CancellationToken,
    failure: Failure,
    archiver: JoinHandle<Option<ArchiverReport>>,
    coordinator: JoinHandle<Option<Progress>>,
    workers: Vec<JoinHandle<Option<WorkerReport>>>,
    bots: Vec<JoinHandle<Result<BotReport, BotError>>>,
}

/// A client of `endpoint`, over mutual TLS as `identity` when `tls` holds the certificates.
fn client_config(endpoint: &str, tls: Option<&std::path::Path>, identity: &str) -> BusConfig {
    let mut config = BusConfig::client(vec![endpoint.to_string()]);
    config.tls = tls.map(|dir| corral_bus::TlsConfig {
        dir: dir.to_path_buf(),
        identity: identity.to_string(),
    });
    config
}

impl Stack {
    /// Starts the router, archiver, coordinator, workers and scripted operators. Returns once
    /// each is spawned; [`Stack::workers_ready`] waits for the workers to register.
    pub async fn start(options: StackOptions) -> Result<Stack, StackError> {
        let mut endpoint = match (&options.connect, &options.listen) {
            (Some(e), _) | (None, Some(e)) => e.clone(),
            (None, None) => corral_bus::free_tcp_endpoint().map_err(StackError::Port)?,
        };
        let mut router_config = BusConfig::router(vec![endpoint.clone()]);
        if let Some(dir) = &options.tls {
            // The certificate names the router `localhost`.
            endpoint = endpoint.replace("tcp/127.0.0.1:", "tls/localhost:");
            router_config.listen = vec![endpoint.clone()];
            router_config.tls = Some(corral_bus::TlsConfig {
                dir: dir.clone(),
                identity: "router".into(),
            });
            router_config.access_control = Some(corral_bus::Identities {
                operators: options.operators.iter().map(|o| o.id.clone()).collect(),
                workers: options.workers.clone(),
            });
        }
        let router = match options.connect {
            Some(_) => None,
            None => Some(
                Bus::open(&router_config)
                    .await
                    .map_err(|source| StackError::Router {
                        endpoint: endpoint.clone(),
                        source: Box::new(source),
                    })?,
            ),
        };
        // One process: every role pins the others' keys exactly; nothing is trusted on first use.
        let keys = match options.keys {
            Some(keys) => keys,
            None => EmbeddedKeys::generate().map_err(StackError::Keys)?,
        };
        let as_role = |identity: &str| client_config(&endpoint, options.tls.as_deref(), identity);
        let failure = Failure::default();
        let stop_bots = CancellationToken::new();
        let stop_workers = CancellationToken::new();
        let stop_coordinator = CancellationToken::new();
        let stop_archiver = CancellationToken::new();

        let archiver = supervise(
            "archiver".into(),
            stop_archiver.clone(),
            failure.clone(),
            corral_archiver::run(
                ArchiverConfig::new(as_role("archiver"), options.out.clone()).embedded(&keys),
                stop_archiver.clone().cancelled_owned(),
            ),
        );

        let (progress_tx, progress) = watch::channel(Progress::default());
        let mut ccfg =
            CoordinatorConfig::new(as_role("coordinator"), options.operators, options.plan);
        ccfg.embedded(&keys);
        ccfg.episodes_per_session = options.episodes_per_session;
        ccfg.lockstep = options.lockstep;
        ccfg.limits = options.limits;
        ccfg.state_path = options.state_path;
        let coordinator = supervise(
            "coordinator".into(),
            stop_coordinator.clone(),
            failure.clone(),
            corral_coordinator::run(
                ccfg,
                stop_coordinator.clone().cancelled_owned(),
                Some(progress_tx),
            ),
        );

        let workers = options
            .workers
            .iter()
            .map(|id| {
                // Each worker presents its own certificate under TLS.
                let identity = corral_bus::security::worker_identity(id);
                let mut cfg = WorkerConfig::new(id, as_role(&identity));
                cfg.capacity = options.capacity;
                cfg.embedded(&keys);
                if let Some(grace) = options.abandon_grace {
                    cfg.abandon_grace = grace;
                }
                supervise(
                    format!("worker {id}"),
                    stop_workers.clone(),
                    failure.clone(),
                    corral_worker::run(cfg, stop_workers.clone().cancelled_owned()),
                )
            })
            .collect();

        let bots = options
            .bots
            .iter()
            .map(|b| {
                let mut cfg = BotConfig::new(&b.operator_id, &b.token, as_role(&b.operator_id));
                cfg.episodes = b.episodes;
                cfg.profile = b.profile;
                cfg.seed = b.seed;
                tokio::spawn(corral_bot::run_bot(
                    cfg,
                    stop_bots.clone().cancelled_owned(),
                ))
            })
            .collect();

        // The first failure stops every role at once, operators included.
        {
            let failed = failure.failed.clone();
            let stops = [
                stop_bots.clone(),
                stop_workers.clone(),
                stop_coordinator.clone(),
                stop_archiver.clone(),
            ];
            tokio::spawn(async move {
                failed.cancelled().await;
                for stop in stops {
                    stop.cancel();
                }
            });
        }

        Ok(Stack {
            endpoint,
            tls: options.tls,
            keys,
            progress,
            router,
            stop_bots,
            stop_workers,
            stop_coordinator,
            stop_archiver,
            failure,
            archiver,
            coordinator,
            workers,
            bots,
        })
    }

    /// A client bus config presenting `identity`'s certificate (plain TCP without TLS).
    pub fn client_as(&self, identity: &str) -> BusConfig {
        client_config(&self.endpoint, self.tls.as_deref(), identity)
    }

    /// Resolves once a role has failed (every role is being stopped then); [`Stack::stop`]
    /// returns its error.
    pub fn failed(&self) -> impl Future<Output = ()> + Send + 'static {
        self.failure.failed.clone().cancelled_owned()
    }

    /// The token that stops the scripted operators (e.g. once the plan is met).
    pub fn bots_stop(&self) -> CancellationToken {
        self.stop_bots.clone()
    }

    /// Waits at most `secs` seconds until the coordinator knows `n` workers.
    pub async fn workers_ready(&mut self, n: u32, secs: u64) -> Result<Progress, StackError> {
        self.wait_for(secs, "workers registering with the coordinator", |p| {
            p.workers >= n
        })
        .await
    }

    /// Waits at most `secs` seconds until at least `n` episodes are committed and counted.
    pub async fn wait_committed(&mut self, n: u32, secs: u64) -> Result<Progress, StackError> {
        self.wait_for(secs, &format!("{n} episodes committed"), |p| {
            p.total_committed() >= n
        })
        .await
    }

    /// Waits at most `secs` seconds until `ready` holds for the progress, or a role failed.
    pub async fn wait_for(
        &mut self,
        secs: u64,
        what: &str,
        ready: impl FnMut(&Progress) -> bool,
    ) -> Result<Progress, StackError> {
        let failed = self.failure.failed.clone();
        let timeout = || StackError::Timeout {
            what: what.to_string(),
            secs,
        };
        tokio::select! {
            waited = tokio::time::timeout(Duration::from_secs(secs), self.progress.wait_for(ready)) => {
                match waited {
                    Ok(Ok(p)) => Ok(p.clone()),
                    // The coordinator is gone: its supervisor records why.
                    Ok(Err(_)) => {
                        failed.cancelled().await;
                        Err(self.failure.get().unwrap_or_else(timeout))
                    }
                    Err(_) => Err(timeout()),
                }
            }
            _ = failed.cancelled() => Err(self.failure.get().unwrap_or_else(timeout)),
        }
    }

    /// The scripted operators' tasks, in the order of [`StackOptions::bots`], for the caller
    /// to await (they end after their episodes, or when stopped); [`Stack::stop`] awaits those
    /// not taken.
    pub fn take_bots(&mut self) -> Vec<JoinHandle<Result<BotReport, BotError>>> {
        std::mem::take(&mut self.bots)
    }

    /// Stops the operators, the workers (they deliver and report what they hold), the
    /// coordinator, then the archiver, and returns what they reported; or, if a role failed at
    /// any time, stops everything at once and returns the first role's error.
    pub async fn stop(self) -> Result<StackReport, StackError> {
        if self.failure.failed.is_cancelled() {
            return Err(self.abort().await);
        }
        self.stop_bots.cancel();
        for bot in self.bots {
            let _ = bot.await;
        }
        self.stop_workers.cancel();
        let mut workers = Vec::new();
        for w in self.workers {
            workers.push(w.await);
        }
        self.stop_coordinator.cancel();
        let progress = self.coordinator.await;
        self.stop_archiver.cancel();
        let archiver = self.archiver.await;
        if let Some(router) = self.router {
            router.close().await;
        }
        if let Some(error) = self.failure.get() {
            return Err(error);
        }
        // Without a recorded failure every supervisor returned its role's report.
        let lost = |role: &str| StackError::RoleEnded { role: role.into() };
        Ok(StackReport {
            progress: progress.ok().flatten().ok_or_else(|| lost("coordinator"))?,
            workers: workers
                .into_iter()
                .map(|w| w.ok().flatten().ok_or_else(|| lost("worker")))
                .collect::<Result<_, _>>()?,
            archiver: archiver.ok().flatten().ok_or_else(|| lost("archiver"))?,
        })
    }

    /// Stops every role at once and gives them [`STOP_AFTER_FAILURE`] to end; returns the
    /// first failure.
    async fn abort(self) -> StackError {
        for stop in [
            &self.stop_bots,
            &self.stop_workers,
            &self.stop_coordinator,
            &self.stop_archiver,
        ] {
            stop.cancel();
        }
        let _ = tokio::time::timeout(STOP_AFTER_FAILURE, async {
            for w in self.workers {
                let _ = w.await;
            }
            let _ = self.coordinator.await;
            let _ = self.archiver.await;
            for b in self.bots {
                let _ = b.await;
            }
        })
        .await;
        if let Some(router) = self.router {
            router.close().await;
        }
        self.failure.get().unwrap_or(StackError::RoleEnded {
            role: "stack".into(),
        })
    }
}
