//! What the coordinator signs and what it believes: its signing key, the session grants and
//! per-session secrets it hands out, the archiver key it trusts, and the checks every session
//! event and episode report passes before it may change the state.
//!
//! - A join that is granted gets a fresh capability (for the operator and the worker) and a
//!   fresh event key (for the worker only), and a grant signed with the coordinator key that
//!   binds them to one operator, worker, task, seed base and set of limits.
//! - A session event changes the state only if its key names the session's operator and
//!   session, its payload names the same session, and its MAC verifies under the session's event
//!   key (which no operator holds): nobody but the session's worker can close it, end its
//!   episodes or claim what it recorded.
//! - An episode report counts only with a commit receipt signed by the trusted archiver key,
//!   and then with the receipt's tags, never the report's.

use std::collections::HashMap;
use std::path::PathBuf;

use corral_wire::Message;
use corral_wire::auth::{
    self, CommitReceipt, Key32, SessionGrant, SignedGrant, SigningKey, hash, hex, random_key,
};
use corral_wire::coordinator_to_worker::{OpenSession, SessionLimits};
use corral_wire::provenance::{KeyRotation, Signed};
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::worker_to_coordinator::{ArchiverHello, EpisodeReport, WorkerHello};
use corral_wire::worker_to_teleop::SessionEvent;

use crate::CoordinatorError;
use crate::worker_keys::{Registered, WorkerKeys};

/// How the coordinator comes to trust an archiver key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ArchiverTrust {
    /// Exactly this key (`--archiver-key`).
    Pinned(Key32),
    /// The first key an archiver announces is pinned (logged), and kept in `pin_file` if set;
    /// a different key later is refused.
    FirstUse {
        /// Where the pinned key is kept across restarts.
        pin_file: Option<PathBuf>,
    },
}

/// The secrets of one session, as the coordinator keeps them (in memory only: sessions open
/// at a crash are cut on restart).
#[derive(Debug, Clone)]
struct Secrets {
    operator_id: String,
    capability: Key32,
    event_key: Key32,
}

/// Counts of what the guard refused, by kind.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Refusals {
    /// Session events that failed a check (forged, for an unknown session, bad MAC).
    pub events: u64,
    /// Episode reports without a receipt the trusted archiver signed.
    pub reports: u64,
    /// Archiver hellos with a key other than the trusted one.
    pub archiver_hellos: u64,
    /// Worker hellos with a key the coordinator does not take (another key for a known worker
    /// without a hand-over signed by its trusted key, or a retired key).
    pub worker_hellos: u64,
}

#[derive(Debug)]
pub(crate) struct Guard {
    key: SigningKey,
    /// The coordinator key's rotations, oldest first (its history file), sent with every
    /// `OpenSession` so workers that pinned an older key follow them.
    rotations: Vec<Signed<KeyRotation>>,
    /// The worker keys it trusts.
    workers: WorkerKeys,
    /// How a worker key registered now is bound (`first-use`, or `tls-hello` when the bus is
    /// TLS: the hello came on the worker's own key, which only its certificate may use).
    bound_by: &'static str,
    trust: ArchiverTrust,
    archiver: Option<Key32>,
    grant_ttl_ns: u64,
    sessions: HashMap<String, Secrets>,
    /// Sessions forgotten lately (bounded): their late events are dropped without a warning.
    closed: std::collections::VecDeque<String>,
    refusals: Refusals,
    /// Sources already logged, so a flood logs once per source and kind.
    logged: std::collections::HashSet<(String, &'static str)>,
}

/// A session ready to be opened on a worker.
pub(crate) struct Granted {
    pub(crate) open: OpenSession,
}

impl Guard {
    pub(crate) fn new(
        key: SigningKey,
        rotations: Vec<Signed<KeyRotation>>,
        workers: WorkerKeys,
        tls: bool,
        trust: ArchiverTrust,
        grant_ttl_ns: u64,
    ) -> Result<Guard, CoordinatorError> {
        let archiver = match &trust {
            ArchiverTrust::Pinned(k) => Some(*k),
            ArchiverTrust::FirstUse {
                pin_file: Some(path),
            } => corral_bus::keyfile::load_pinned(path)?,
            ArchiverTrust::FirstUse { pin_file: None } => None,
        };
        Ok(Guard {
            key,
            rotations,
            workers,
            bound_by: if tls { "tls-hello" } else { "first-use" },
            trust,
            archiver,
            grant_ttl_ns,
            sessions: HashMap::new(),
            closed: Default::default(),
            refusals: Refusals::default(),
            logged: Default::default(),
        })
    }

    pub(crate) fn public_key(&self) -> Key32 {
        self.key.public()
    }

    pub(crate) fn archiver_key(&self) -> Option<Key32> {
        self.archiver
    }

    /// A worker's hello: takes its key (first use, or a signed hand-over); `Err` is the
    /// refusal, counted and logged once per worker.
    pub(crate) fn worker_hello(&mut self, hello: &WorkerHello, now: u64) -> Result<(), String> {
        match self.workers.register(
            &hello.worker_id,
            hello.worker_key,
            hello.key_rotation.as_ref(),
            self.bound_by,
            now,
        ) {
            Ok(Registered::Known) => Ok(()),
            Ok(Registered::New) => {
                tracing::info!(worker = %hello.worker_id, key = %hex(&hello.worker_key), "trusting a new worker's key on first use");
                Ok(())
            }
            Ok(Registered::Rotated) => {
                tracing::info!(worker = %hello.worker_id, key = %hex(&hello.worker_key), "worker key rotated");
                Ok(())
            }
            Err(why) => {
                self.refuse(&hello.worker_id, "worker_hello", &why);
                Err(why)
            }
        }
    }

    pub(crate) fn refusals(&self) -> &Refusals {
        &self.refusals
    }

    fn refuse(&mut self, source: &str, kind: &'static str, why: &str) {
        match kind {
            "event" => self.refusals.events += 1,
            "report" => self.refusals.reports += 1,
            "worker_hello" => self.refusals.worker_hellos += 1,
            _ => self.refusals.archiver_hellos += 1,
        }
        if self.logged.len() < 10_000 && self.logged.insert((source.to_string(), kind)) {
            tracing::warn!(
                source,
                kind,
                why,
                "refusing (logged once per source and kind)"
            );
        }
    }

    /// An archiver announced its key: trusted if it is the pinned one, or on first use.
    pub(crate) fn archiver_hello(&mut self, hello: &ArchiverHello) -> Result<(), String> {
        match self.archiver {
            Some(k) if k == hello.archiver_key => Ok(()),
            Some(k) => {
                let why = format!(
                    "archiver key {} is not the trusted {}",
                    hex(&hello.archiver_key),
                    hex(&k)
                );
                self.refuse("archiver", "archiver_hello", &why);
                Err(why)
            }
            None => {
                if let ArchiverTrust::FirstUse {
                    pin_file: Some(path),
                } = &self.trust
                    && let Err(e) = corral_bus::keyfile::store_public_key(path, &hello.archiver_key)
                {
                    return Err(format!("cannot pin the archiver key: {e}"));
                }
                tracing::warn!(
                    key = %hex(&hello.archiver_key),
                    "trusting the archiver key on first use (pin it with --archiver-key)"
                );
                self.archiver = Some(hello.archiver_key);
                Ok(())
            }
        }
    }

    /// Makes the secrets and the signed grant for `assignment` on its worker; `None` when the
    /// worker has no trusted key (it never said hello with one).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn grant(
        &mut self,
        assignment: &Assignment,
        proficiency: &str,
        seed_base: u64,
        limits: SessionLimits,
        env_options: String,
        now: u64,
    ) -> Result<Option<Granted>, CoordinatorError> {
        let Some(worker_key) = self.workers.current(&assignment.worker_id) else {
            return Ok(None);
        };
        let signing = |e: auth::AuthError| CoordinatorError::Config(format!("cannot sign: {e}"));
        let worker_keys = self
            .key
            .sign_statement(self.workers.list(Some(&assignment.worker_id), now))
            .map_err(signing)?;
        let random = |e: getrandom::Error| CoordinatorError::Random(e.to_string());
        let capability = random_key().map_err(random)?;
        let event_key = random_key().map_err(random)?;
        let grant = SessionGrant {
            operator_id: assignment.operator_id.clone(),
            proficiency: proficiency.to_string(),
            session_id: assignment.session_id.clone(),
            worker_id: assignment.worker_id.clone(),
            task_id: assignment.task_id.clone(),
            embodiment: assignment.embodiment.clone(),
            seed_base,
            max_episodes: assignment.max_episodes,
            lockstep: assignment.lockstep,
            control_rate_hz: assignment.control_rate_hz,
            limits,
            env_options_hash: hash(env_options.as_bytes()),
            capability_hash: hash(&capability),
            event_key_hash: hash(&event_key),
            archiver_key: self.archiver.unwrap_or([0; 32]),
            worker_key,
            issued_at_ns: now,
            expires_at_ns: now.saturating_add(self.grant_ttl_ns),
        };
        let grant: SignedGrant = self
            .key
            .sign_grant(grant)
            .map_err(|e| CoordinatorError::Config(format!("cannot sign a grant: {e}")))?;
        self.sessions.insert(
            assignment.session_id.clone(),
            Secrets {
                operator_id: assignment.operator_id.clone(),
                capability,
                event_key,
            },
        );
        let open = OpenSession {
            assignment: Assignment {
                capability,
                ..assignment.clone()
            },
            proficiency: proficiency.to_string(),
            seed_base,
            limits,
            env_options,
            grant,
            event_key,
            worker_keys,
            coordinator_rotations: self.rotations.clone(),
        };
        Ok(Some(Granted { open }))
    }

    /// The worker did not open it after all.
    pub(crate) fn forget(&mut self, session_id: &str) {
        if self.sessions.remove(session_id).is_some() {
            if self.closed.len() >= 4096 {
                self.closed.pop_front();
            }
            self.closed.push_back(session_id.to_string());
        }
    }

    /// Whether a session event received on `key` may change the state.
    pub(crate) fn check_event(&mut self, key: &str, event: &SessionEvent) -> bool {
        if !self.sessions.contains_key(&event.session_id) && self.closed.contains(&event.session_id)
        {
            // Late, or our own closing announcement echoed back: the session is over anyway.
            return false;
        }
        let why = self.event_problem(key, event);
        match why {
            None => true,
            Some(why) => {
                self.refuse(key, "event", &why);
                false
            }
        }
    }

    fn event_problem(&self, key: &str, event: &SessionEvent) -> Option<String> {
        // corral/v1/session/{operator}/{session}/event
        let chunks: Vec<&str> = key.split('/').collect();
        let [_, _, "session", operator, session, "event"] = chunks.as_slice() else {
            return Some(format!("not a session event key: {key}"));
        };
        if *session != event.session_id {
            return Some(format!(
                "payload names session `{}`, the key `{session}`",
                event.session_id
            ));
        }
        let Some(secrets) = self.sessions.get(*session) else {
            return Some(format!("no open session `{session}`"));
        };
        if secrets.operator_id != *operator {
            return Some(format!(
                "session `{session}` belongs to `{}`, the key names `{operator}`",
                secrets.operator_id
            ));
        }
        let message = Message::SessionEvent(event.clone());
        auth::verify(&message, &secrets.event_key)
            .err()
            .map(|e| format!("{e} (not signed by the session's worker)"))
    }

    /// The receipt of a report, if the trusted archiver signed it.
    pub(crate) fn receipt<'r>(
        &mut self,
        source: &str,
        report: &'r EpisodeReport,
    ) -> Option<&'r CommitReceipt> {
        let why = match (&report.receipt, self.archiver) {
            (None, _) => "no commit receipt".to_string(),
            (Some(_), None) => "no archiver key is trusted yet".to_string(),
            (Some(r), Some(trusted)) => match r.verify(&trusted) {
                Ok(()) if r.receipt.episode_id == report.meta.episode_id => {
                    return report.receipt.as_ref().map(|r| &r.receipt);
                }
                Ok(()) => "the receipt is for another episode".to_string(),
                Err(e) => e.to_string(),
            },
        };
        self.refuse(source, "report", &why);
        None
    }

    /// A `Reassigned` assignment for the operator of `old_session`: its capability sealed with
    /// the old session's.
    pub(crate) fn sealed_for(&self, old_session: &str, assignment: &Assignment) -> Assignment {
        let old = self
            .sessions
            .get(old_session)
            .map(|s| s.capability)
            .unwrap_or([0; 32]);
        Assignment {
            capability: auth::seal_capability(&old, &assignment.session_id, &assignment.capability),
            ..assignment.clone()
        }
    }

    /// Seals an event the coordinator publishes on a session's key with its event key.
    pub(crate) fn seal_event(&self, message: &mut Message, session_id: &str) {
        if let Some(s) = self.sessions.get(session_id)
            && let Err(e) = auth::seal(message, &s.event_key)
        {
            tracing::warn!(error = %e, "cannot seal an event");
        }
    }
}
