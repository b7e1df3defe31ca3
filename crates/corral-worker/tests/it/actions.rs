//! What reaches physics, and what the worker records: stale and reordered sequence numbers are
//! dropped, an out-of-bounds action is clipped and applied (recorded as sent, executed as
//! clipped), and `EndEpisode` records the running take at once.

use std::future::Future;
use std::time::Duration;

use corral_bus::{Bus, BusConfig, Latest, Publisher, Qos, Queue, keys};
use corral_wire::Message;
use corral_wire::auth::{self, SessionGrant, SigningKey};
use corral_wire::coordinator_to_worker::{OpenSession, OpenSessionReply, SessionLimits};
use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::teleop_to_worker::{Action, ActionPayload, ControlCommand, SessionControl};
use corral_wire::worker_to_archiver::{CommitReply, EpisodeRecord};
use corral_wire::worker_to_teleop::{Observation, SessionEventKind};
use tokio::sync::mpsc;

pub const T: Duration = Duration::from_secs(5);
pub const SID: &str = "wtest-1";

pub async fn within<F: Future>(secs: u64, what: &str, fut: F) -> F::Output {
    match tokio::time::timeout(Duration::from_secs(secs), fut).await {
        Ok(v) => v,
        Err(_) => panic!("timed out after {secs} s: {what}"),
    }
}

/// The stand-in coordinator's key (the worker pins it: [`worker_config`]).
pub fn coordinator_key() -> SigningKey {
    SigningKey::from_seed([1; 32])
}

/// The stand-in archiver's key, named in the grant.
pub fn archiver_key() -> SigningKey {
    SigningKey::from_seed([2; 32])
}

/// The session's capability and event key.
pub const CAP: [u8; 32] = [3; 32];
pub const EVENT_KEY: [u8; 32] = [4; 32];

/// Worker `w1`'s signing key.
pub fn worker_key() -> SigningKey {
    SigningKey::from_seed([5; 32])
}

/// Worker `w1` obeying the stand-in coordinator.
pub fn worker_config(client: &BusConfig) -> corral_worker::WorkerConfig {
    let mut cfg = corral_worker::WorkerConfig::new("w1", client.clone());
    cfg.coordinator_trust = corral_worker::CoordinatorTrust::Pinned(coordinator_key().public());
    cfg.signing_key = Some(worker_key());
    cfg
}

pub fn open_session() -> Message {
    let mut open = OpenSession {
        assignment: Assignment {
            session_id: SID.into(),
            operator_id: "alice".into(),
            worker_id: "w1".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            instruction: String::new(),
            control_rate_hz: 20.0,
            max_episodes: 5,
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![-2.0],
                high: vec![2.0],
                names: vec!["hinge".into()],
            },
            lockstep: true,
            capability: CAP,
        },
        proficiency: "better".into(),
        seed_base: 3,
        limits: SessionLimits {
            ends_at_ns: u64::MAX,
            grace_s: 0.0,
            warn_at_ns: u64::MAX,
        },
        env_options: String::new(),
        grant: coordinator_key()
            .sign_grant(SessionGrant {
                operator_id: "alice".into(),
                proficiency: "better".into(),
                session_id: SID.into(),
                worker_id: "w1".into(),
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                seed_base: 3,
                max_episodes: 5,
                lockstep: true,
                control_rate_hz: 20.0,
                limits: SessionLimits::NONE,
                env_options_hash: auth::hash(b""),
                capability_hash: auth::hash(&CAP),
                event_key_hash: auth::hash(&EVENT_KEY),
                archiver_key: archiver_key().public(),
                worker_key: worker_key().public(),
                issued_at_ns: corral_wire::unix_now_ns(),
                expires_at_ns: corral_wire::unix_now_ns() + 60_000_000_000,
            })
            .unwrap(),
        event_key: EVENT_KEY,
        worker_keys: coordinator_key()
            .sign_statement(corral_wire::provenance::WorkerKeyList {
                issued_at_ns: 0,
                keys: vec![corral_wire::provenance::WorkerKey {
                    worker_id: "w1".into(),
                    key: worker_key().public(),
                    valid_from_ns: 0,
                    valid_until_ns: None,
                    bound_by: "first-use".into(),
                }],
            })
            .unwrap(),
        coordinator_rotations: vec![],
    };
    open.limits = open.grant.grant.limits;
    Message::OpenSession(Box::new(open))
}

/// Opens [`open_session`] on worker `w1` as the coordinator would, retrying until the worker
/// is up; panics unless it is opened.
pub async fn open_on_w1(coordinator: &Bus) {
    let reply = within(20, "worker up", async {
        loop {
            match coordinator
                .query(&keys::worker_control("w1"), &open_session(), T)
                .await
            {
                Ok(r) => break r,
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        }
    })
    .await;
    assert!(
        matches!(
            reply,
            Message::OpenSessionReply(OpenSessionReply::Opened { .. })
        ),
        "{reply:?}"
    );
}

struct Operator {
    control_seq: std::sync::atomic::AtomicU64,
    bus: Bus,
    obs: Latest,
    events: Queue,
    actions: Publisher,
}

impl Operator {
    async fn control(&self, command: ControlCommand) -> Message {
        let seq = self
            .control_seq
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            + 1;
        let mut m = Message::SessionControl(SessionControl {
            session_id: SID.into(),
            operator_id: "alice".into(),
            command,
            seq,
            mac: [0; 32],
        });
        let bytes = auth::seal(&mut m, &CAP).unwrap();
        self.bus
            .query_bytes(&keys::session_control("alice", SID), bytes, T)
            .await
            .unwrap()
    }

    async fn act(&self, seq: u64, episode_id: &str, torque: f64) {
        let m = Message::Action(Action {
            session_id: SID.into(),
            episode_id: episode_id.into(),
            operator_id: "alice".into(),
            seq,
            sent_at_ns: corral_wire::unix_now_ns(),
            payload: ActionPayload::JointEfforts(vec![torque]),
            mac: [0; 32],
        });
        let mut m = m;
        let bytes = auth::seal(&mut m, &CAP).unwrap();
        self.actions.put_bytes(bytes).await.unwrap();
    }

    async fn event(&mut self) -> SessionEventKind {
        loop {
            let r = within(10, "session event", self.events.recv())
                .await
                .unwrap();
            if let Message::SessionEvent(e) = r.message
                && !matches!(e.kind, SessionEventKind::Limits { .. })
            {
                return e.kind;
            }
        }
    }

    async fn started(&mut self) -> String {
        match self.event().await {
            SessionEventKind::EpisodeStarted { episode_id, .. } => episode_id,
            other => panic!("expected EpisodeStarted, got {other:?}"),
        }
    }

    /// The next observation of `step` (repeats of earlier steps, the lockstep resend, are
    /// skipped; a later step is a failure).
    async fn step(&mut self, step: u32) -> Observation {
        loop {
            let r = within(
                10,
                &format!("observation of step {step}"),
                self.obs.changed(),
            )
            .await
            .unwrap();
            let Message::Observation(o) = r.message else {
                panic!("not an observation")
            };
            assert!(o.step <= step, "step {} before step {step}", o.step);
            if o.step == step {
                return o;
            }
        }
    }

    /// No step beyond `step` happens within `ms` milliseconds.
    async fn stays_at(&mut self, step: u32, ms: u64) {
        let deadline = tokio::time::Instant::now() + Duration::from_millis(ms);
        while let Ok(Some(r)) = tokio::time::timeout_at(deadline, self.obs.changed()).await {
            let Message::Observation(o) = r.message else {
                panic!("not an observation")
            };
            assert_eq!(o.step, step, "a rejected action advanced the episode");
        }
    }
}

/// Answers the worker's commits (keeping each record) and episode reports, as the archiver
/// and the coordinator would.
async fn fake_archiver(bus: Bus, records: mpsc::Sender<EpisodeRecord>) {
    let commits = bus.queryable(keys::ARCHIVER_COMMIT, 8).await.unwrap();
    let reports = bus.queryable(keys::COORDINATOR_EPISODE, 8).await.unwrap();
    loop {
        tokio::select! {
            r = commits.recv() => {
                let Some(request) = r else { return };
                let Message::SignedEpisode(episode) = request.message.clone() else { continue };
                // What the worker signed is what it sent, under its own key.
                assert_eq!(episode.statement.signer, worker_key().public());
                assert!(episode.statement.verify().is_ok());
                let record = episode.record;
                let episode_id = record.meta.episode_id.clone();
                let receipt = archiver_key()
                    .sign_receipt(corral_wire::auth::CommitReceipt::of(&record.meta, episode.statement.value.content_hash, false, 0))
                    .unwrap();
                records.send(record).await.unwrap();
                let reply = Message::CommitReply(CommitReply::Committed { episode_id, receipt });
                request.reply(&reply).await.unwrap();
            }
            r = reports.recv() => {
                let Some(request) = r else { return };
                request.reply(&Message::Ack).await.unwrap();
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sequence_numbers_clipping_and_end_episode() {
    let endpoint = corral_bus::free_tcp_endpoint().unwrap();
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
        .await
        .unwrap();
    let client = BusConfig::client(vec![endpoint]);
    let stop = tokio_util::sync::CancellationToken::new();
    let worker = tokio::spawn(corral_worker::run(
        worker_config(&client),
        stop.clone().cancelled_owned(),
    ));
    let (records_tx, mut records) = mpsc::channel(4);
    let archiver = tokio::spawn(fake_archiver(Bus::open(&client).await.unwrap(), records_tx));

    let coordinator = Bus::open(&client).await.unwrap();
    open_on_w1(&coordinator).await;
    let bus = Bus::open(&client).await.unwrap();
    let mut op = Operator {
        control_seq: Default::default(),
        obs: bus
            .subscribe_latest(&keys::session_obs("alice", SID))
            .await
            .unwrap(),
        events: bus
            .subscribe_queue(&keys::session_event("alice", SID), 64)
            .await
            .unwrap(),
        actions: bus
            .publisher(&keys::session_action("alice", SID), Qos::Teleop)
            .await
            .unwrap(),
        bus,
    };

    // Between episodes there is nothing to end.
    assert!(matches!(
        op.control(ControlCommand::EndEpisode).await,
        Message::Refused { .. }
    ));
    assert_eq!(op.control(ControlCommand::StartEpisode).await, Message::Ack);
    let episode = op.started().await;
    op.step(0).await;
    // Nothing to record before the first step.
    let r = op.control(ControlCommand::EndEpisode).await;
    assert!(
        matches!(&r, Message::Refused { reason } if reason.contains("no step")),
        "{r:?}"
    );

    op.act(10, &episode, 0.5).await;
    assert_eq!(op.step(1).await.last_action_seq, Some(10));
    // A duplicate and an older sequence number (reordered in flight) never reach physics.
    for seq in [10, 7] {
        op.act(seq, &episode, -1.5).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    op.stays_at(1, 600).await;
    // Out of bounds: clipped and applied.
    op.act(11, &episode, 9.0).await;
    assert_eq!(op.step(2).await.last_action_seq, Some(11));
    op.act(12, &episode, -0.25).await;
    let last = op.step(3).await;
    assert!(!last.done);

    // End the take now: recorded with the task's verdict at that step (the pendulum is far
    // from held upright after three steps).
    assert_eq!(op.control(ControlCommand::EndEpisode).await, Message::Ack);
    match op.event().await {
        SessionEventKind::EpisodeEnded {
            episode_id,
            outcome,
            steps,
        } => {
            assert_eq!(episode_id, episode);
            assert_eq!(outcome, EpisodeOutcome::Failure);
            assert_eq!(steps, 3);
        }
        other => panic!("expected EpisodeEnded, got {other:?}"),
    }
    let record = within(10, "the episode at the archiver", records.recv())
        .await
        .unwrap();
    assert_eq!(record.meta.episode_id, episode);
    assert_eq!(record.meta.outcome, EpisodeOutcome::Failure);
    assert!(!record.meta.success);
    assert_eq!(record.meta.length, 3);
    let commanded: Vec<_> = record
        .steps
        .iter()
        .map(|s| {
            (
                s.action_seq,
                s.action_commanded.clone(),
                s.action_executed.clone(),
            )
        })
        .collect();
    assert_eq!(
        commanded,
        vec![
            (
                Some(10),
                Some(ActionPayload::JointEfforts(vec![0.5])),
                vec![0.5]
            ),
            (
                Some(11),
                Some(ActionPayload::JointEfforts(vec![9.0])),
                vec![2.0]
            ),
            (
                Some(12),
                Some(ActionPayload::JointEfforts(vec![-0.25])),
                vec![-0.25]
            ),
        ],
        "commanded as received, executed as clipped; the stale actions are nowhere"
    );
    assert_eq!(record.steps.last().unwrap().success, last.success);

    // The next episode starts normally.
    assert_eq!(op.control(ControlCommand::StartEpisode).await, Message::Ack);
    let next = op.started().await;
    assert_ne!(next, episode);
    assert_eq!(op.control(ControlCommand::Discard).await, Message::Ack);
    assert!(matches!(
        op.event().await,
        SessionEventKind::EpisodeEnded {
            outcome: EpisodeOutcome::Aborted,
            ..
        }
    ));
    assert_eq!(op.control(ControlCommand::EndSession).await, Message::Ack);
    assert!(matches!(
        op.event().await,
        SessionEventKind::SessionClosed {
            episodes_recorded: 1,
            ..
        }
    ));

    stop.cancel();
    let report = within(30, "worker stop", worker).await.unwrap().unwrap();
    assert_eq!(report.episodes_committed, 1);
    assert_eq!(report.actions_rejected, 2, "{report:?}");
    assert_eq!(report.actions_clipped, 1, "{report:?}");
    archiver.abort();
    op.bus.close().await;
    coordinator.close().await;
    router.close().await;
}
