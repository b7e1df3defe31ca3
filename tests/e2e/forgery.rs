//! Nothing forgeable on the bus: the attacks a fellow operator, a compromised gateway or worker
//! host, or a client written to misbehave could mount, each against the real roles, on plain
//! TCP and over mutual TLS with the router's access control.
//!
//! Proved, on both transports:
//! - a forged `OpenSession` opens nothing: no grant, a grant signed by another key, a grant for
//!   another worker, an expired grant, a grant that does not match its request, a replayed one
//!   (next to a correctly signed one, which opens: the refusals are the checks, not a broken
//!   route);
//! - another operator can neither start, end nor discard episodes in a session that is not its
//!   own, nor drive it, nor replay the owner's captured control bytes; one action with
//!   `seq = u64::MAX` locks nobody out;
//! - session events forged by an operator (a `SessionClosed` for someone else's session, a
//!   billion episodes "recorded") change nothing at the coordinator;
//! - a made-up `EpisodeReport` is not counted, nor one with a receipt from another key, while
//!   the archiver's own receipt is (the negative control of the check);
//! - an abandoned session (its operator's presence gone) is closed and its slot freed;
//! - on plain TCP, where nothing stops a rogue queryable, one answering every commit with a
//!   forged receipt cannot make an episode vanish: the real archiver still stores it and the
//!   coordinator counts it.
//!
//! Over TLS many of these attacks are already stopped at the router (the query finds no
//! queryable, the put is dropped); the assertions accept either refusal and always check the
//! effect that matters: nothing opened, nothing driven, nothing counted.

use std::path::Path;
use std::time::Duration;

use corral_bot::{BotConfig, run_bot};
use corral_bus::{Bus, Qos, keys};
use corral_test_support::auth as sealed;
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::Message;
use corral_wire::auth::SigningKey;
use corral_wire::coordinator_to_worker::{OpenSessionReply, SessionLimits};
use corral_wire::record::{ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome};
use corral_wire::teleop_to_coordinator::{Assignment, Join, JoinReply};
use corral_wire::teleop_to_worker::{ActionPayload, ControlCommand};
use corral_wire::worker_to_coordinator::EpisodeReport;
use corral_wire::worker_to_teleop::{SessionEvent, SessionEventKind};

const T: Duration = Duration::from_secs(5);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Plain,
    Tls,
}

/// The default stack (alice, bob; worker `w1`; lockstep pendulum and cart-pole), over
/// `transport`; `tweak` adjusts the options first.
async fn stack(
    transport: Transport,
    dir: &Path,
    tweak: impl FnOnce(&mut StackOptions),
) -> LocalStack {
    let mut options = StackOptions::new(&dir.join("data"));
    tweak(&mut options);
    if transport == Transport::Tls {
        let certs = dir.join("certs");
        options.tls = Some(certs.clone());
        let ids = options.tls_identities();
        let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
        crate::security::gen_certs(&certs, &ids);
    }
    within(60, "the stack", LocalStack::start(options)).await
}

fn join_message(op: &str, token: &str) -> Message {
    Message::Join(Join {
        operator_id: op.into(),
        token: token.into(),
        client: "test".into(),
        software_version: "test".into(),
    })
}

/// Joins as `op` (with `op`'s certificate over TLS) and returns the bus and the assignment.
async fn join(stack: &LocalStack, op: &str, token: &str) -> (Bus, Assignment) {
    let bus = Bus::open(&stack.client_as(op)).await.unwrap();
    let reply = within(20, "join", async {
        loop {
            match bus
                .query(&keys::coordinator_join(op), &join_message(op, token), T)
                .await
            {
                Ok(Message::JoinReply(JoinReply::Assigned(a))) => return a,
                Ok(Message::JoinReply(JoinReply::NoWork { retry: true, .. })) | Err(_) => {
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                Ok(other) => panic!("join of {op}: {other:?}"),
            }
        }
    })
    .await;
    (bus, reply)
}

/// Whether a query was refused: an error reply or no reply at all (the router's filter), or a
/// `Refused`/`OpenSessionReply::Refused`.
fn refused(answer: &Result<Message, corral_bus::BusError>) -> bool {
    matches!(
        answer,
        Err(_)
            | Ok(Message::Refused { .. })
            | Ok(Message::OpenSessionReply(OpenSessionReply::Refused { .. }))
    )
}

fn pendulum_assignment(session_id: &str, worker_id: &str) -> Assignment {
    Assignment {
        session_id: session_id.into(),
        operator_id: "alice".into(),
        worker_id: worker_id.into(),
        task_id: "pendulum-swingup".into(),
        embodiment: "pendulum".into(),
        instruction: String::new(),
        control_rate_hz: 20.0,
        max_episodes: 2,
        action_space: ActionSpace {
            kind: ActionKind::JointEfforts,
            low: vec![],
            high: vec![],
            names: vec![],
        },
        lockstep: true,
        capability: [0; 32],
    }
}

async fn forged_open_sessions_open_nothing(transport: Transport) {
    let tmp = tempfile::tempdir().unwrap();
    let stack = stack(transport, tmp.path(), |_| {}).await;
    let keys = stack.keys.clone();
    let stranger = SigningKey::from_seed([0x77; 32]);
    let open = |sid: &str, signer: &SigningKey| {
        sealed::open_session(
            &keys,
            signer,
            pendulum_assignment(sid, "w1"),
            1,
            SessionLimits::NONE,
        )
    };
    let mut forgeries = Vec::new();
    // 1. No grant worth the name: the signature is zeros.
    let mut unsigned = open("forged-1", &keys.coordinator);
    unsigned.grant.signature = vec![0; 64];
    forgeries.push(("unsigned", unsigned));
    // 2. Signed by another key, which also claims to be the signer.
    let mut other = open("forged-2", &stranger);
    other.grant.signer = keys.coordinator.public();
    forgeries.push(("signed by another key", other));
    // 3. Signed by another key that names itself (what trust on first use would take).
    forgeries.push(("another key, self-named", open("forged-3", &stranger)));
    // 4. Correctly signed, but for another worker.
    let mut elsewhere = open("forged-4", &keys.coordinator);
    elsewhere.grant = keys
        .coordinator
        .sign_grant(corral_wire::auth::SessionGrant {
            worker_id: "w9".into(),
            ..elsewhere.grant.grant.clone()
        })
        .unwrap();
    forgeries.push(("for another worker", elsewhere));
    // 5. Correctly signed, expired.
    let mut expired = open("forged-5", &keys.coordinator);
    expired.grant = keys
        .coordinator
        .sign_grant(corral_wire::auth::SessionGrant {
            issued_at_ns: 1,
            expires_at_ns: 2,
            ..expired.grant.grant.clone()
        })
        .unwrap();
    forgeries.push(("expired", expired));
    // 6. Correctly signed for alice, the request says expert bob with another seed.
    let mut swapped = open("forged-6", &keys.coordinator);
    swapped.assignment.operator_id = "bob".into();
    swapped.proficiency = "expert".into();
    swapped.seed_base = 666;
    forgeries.push(("request differs from its grant", swapped));

    // Every identity that is not the coordinator tries each; over TLS the router stops most.
    let attackers: &[&str] = match transport {
        Transport::Plain => &["bob"],
        Transport::Tls => &["bob", "gateway", "worker-w1"],
    };
    for who in attackers {
        let bus = Bus::open(&stack.client_as(who)).await.unwrap();
        for (what, open) in &forgeries {
            let answer = bus
                .query(
                    &keys::worker_control("w1"),
                    &Message::OpenSession(Box::new(open.clone())),
                    Duration::from_secs(2),
                )
                .await;
            assert!(refused(&answer), "{who}, {what}: {answer:?}");
        }
        bus.close().await;
    }
    // The control: the same request, correctly signed by the coordinator's key, opens, from
    // the coordinator's identity; sent again, the replay is refused.
    let coordinator = Bus::open(&stack.client_as("coordinator")).await.unwrap();
    let good = Message::OpenSession(Box::new(open("genuine-1", &keys.coordinator)));
    let answer = coordinator
        .query(&keys::worker_control("w1"), &good, T)
        .await;
    assert!(
        matches!(
            answer,
            Ok(Message::OpenSessionReply(OpenSessionReply::Opened { .. }))
        ),
        "{answer:?}"
    );
    let replay = coordinator
        .query(&keys::worker_control("w1"), &good, T)
        .await;
    assert!(refused(&replay), "{replay:?}");
    coordinator.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    let refusals = report.workers[0].grants_refused;
    match transport {
        // Every forgery reached the worker, and the replay.
        Transport::Plain => assert_eq!(refusals, forgeries.len() as u64 + 1),
        // Only what the router let through reached it: at least the replay.
        Transport::Tls => assert!(refusals >= 1, "{refusals}"),
    }
    assert_eq!(report.archiver.committed, 0);
    assert_eq!(report.progress.total_committed(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_open_sessions_open_nothing_over_tcp() {
    forged_open_sessions_open_nothing(Transport::Plain).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_open_sessions_open_nothing_over_tls() {
    forged_open_sessions_open_nothing(Transport::Tls).await;
}

/// The next observation's step within `ms`, if any.
async fn next_step(obs: &mut corral_bus::Latest, ms: u64) -> Option<(u32, Option<u64>)> {
    match tokio::time::timeout(Duration::from_millis(ms), obs.changed()).await {
        Ok(Some(r)) => match r.message {
            Message::Observation(o) => Some((o.step, o.last_action_seq)),
            _ => None,
        },
        _ => None,
    }
}

/// Waits for observation `step` (earlier ones, resent, are skipped).
async fn step(obs: &mut corral_bus::Latest, want: u32) -> Option<u64> {
    within(10, &format!("step {want}"), async {
        loop {
            if let Some((s, seq)) = next_step(obs, 10_000).await
                && s >= want
            {
                assert_eq!(s, want, "a step too many");
                return seq;
            }
        }
    })
    .await
}

/// No observation beyond `at` within `ms`.
async fn stays_at(obs: &mut corral_bus::Latest, at: u32, ms: u64) {
    let deadline = tokio::time::Instant::now() + Duration::from_millis(ms);
    while tokio::time::Instant::now() < deadline {
        if let Some((s, _)) = next_step(obs, 100).await {
            assert_eq!(s, at, "someone else's action moved the episode");
        }
    }
}

async fn foreign_sessions_cannot_be_driven(transport: Transport) {
    let tmp = tempfile::tempdir().unwrap();
    let stack = stack(transport, tmp.path(), |o| {
        o.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 4, 20.0)];
    })
    .await;
    let (alice, a) = join(&stack, "alice", "alice-token").await;
    let (mallory, m) = join(&stack, "bob", "bob-token").await;
    assert_ne!(a.capability, m.capability);
    let mut obs = alice
        .subscribe_latest(&keys::session_obs("alice", &a.session_id))
        .await
        .unwrap();
    let control_key = keys::session_control("alice", &a.session_id);
    // bob cannot start alice's episode: with his own capability, or none.
    for forged in [
        sealed::control_with(&a, &m.capability, 1, ControlCommand::StartEpisode),
        sealed::control_with(&a, &[0; 32], 1, ControlCommand::StartEpisode),
    ] {
        let answer = mallory
            .query_bytes(&control_key, forged, Duration::from_secs(2))
            .await;
        assert!(refused(&answer), "{answer:?}");
    }
    stays_at(&mut obs, u32::MAX, 300).await; // no episode, so no observation at all
    // alice starts it herself; bob replays her captured bytes: refused (each seq once).
    let start = sealed::control(&a, 1, ControlCommand::StartEpisode);
    assert_eq!(
        alice
            .query_bytes(&control_key, start.clone(), T)
            .await
            .unwrap(),
        Message::Ack
    );
    let replay = mallory
        .query_bytes(&control_key, start, Duration::from_secs(2))
        .await;
    assert!(refused(&replay), "{replay:?}");
    assert_eq!(step(&mut obs, 0).await, None);
    let episode = format!("{}-e000", a.session_id);
    // bob drives: his capability, a zero MAC, and the lock-out attempt — nothing moves.
    let actions = mallory
        .publisher(&keys::session_action("alice", &a.session_id), Qos::Teleop)
        .await
        .unwrap();
    for forged in [
        sealed::action_with(
            &a,
            &m.capability,
            &episode,
            1,
            ActionPayload::JointEfforts(vec![2.0]),
        ),
        sealed::action_with(
            &a,
            &[0; 32],
            &episode,
            2,
            ActionPayload::JointEfforts(vec![2.0]),
        ),
        sealed::action_with(
            &a,
            &m.capability,
            &episode,
            u64::MAX,
            ActionPayload::JointEfforts(vec![2.0]),
        ),
    ] {
        actions.put_bytes(forged).await.unwrap();
        // Actions are latest-wins: give the worker time to examine each.
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    stays_at(&mut obs, 0, 600).await;
    // alice herself sends u64::MAX by mistake (or a stolen device does): refused, and her next
    // ordinary action still drives.
    let own = alice
        .publisher(&keys::session_action("alice", &a.session_id), Qos::Teleop)
        .await
        .unwrap();
    own.put_bytes(sealed::action(
        &a,
        &episode,
        u64::MAX,
        ActionPayload::JointEfforts(vec![1.0]),
    ))
    .await
    .unwrap();
    stays_at(&mut obs, 0, 400).await;
    own.put_bytes(sealed::action(
        &a,
        &episode,
        1,
        ActionPayload::JointEfforts(vec![1.0]),
    ))
    .await
    .unwrap();
    assert_eq!(step(&mut obs, 1).await, Some(1));
    // bob cannot end or discard it either.
    for command in [
        ControlCommand::EndEpisode,
        ControlCommand::Discard,
        ControlCommand::EndSession,
    ] {
        let answer = mallory
            .query_bytes(
                &control_key,
                sealed::control_with(&a, &m.capability, 9, command),
                Duration::from_secs(2),
            )
            .await;
        assert!(refused(&answer), "{answer:?}");
    }
    own.put_bytes(sealed::action(
        &a,
        &episode,
        2,
        ActionPayload::JointEfforts(vec![1.0]),
    ))
    .await
    .unwrap();
    assert_eq!(step(&mut obs, 2).await, Some(2));
    // alice ends her take: recorded, tagged alice, with exactly her two steps. (Two steps
    // are too short for the gate: it is stored in quarantine, which is fine here.)
    assert_eq!(
        alice
            .query_bytes(
                &control_key,
                sealed::control(&a, 2, ControlCommand::EndEpisode),
                T
            )
            .await
            .unwrap(),
        Message::Ack
    );
    alice.close().await;
    mallory.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(report.archiver.committed + report.archiver.quarantined, 1);
    let reader = corral_dataset::DatasetReader::open(&tmp.path().join("data")).unwrap();
    let episodes = reader.episodes();
    assert_eq!(episodes.len(), 1);
    assert_eq!(episodes[0].operator_id, "alice");
    assert_eq!(episodes[0].length, 2);
    if transport == Transport::Plain {
        // Everything bob sent reached the worker, and was turned away there.
        assert!(
            report.workers[0].actions_rejected >= 4,
            "{:?}",
            report.workers[0]
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foreign_sessions_cannot_be_driven_over_tcp() {
    foreign_sessions_cannot_be_driven(Transport::Plain).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foreign_sessions_cannot_be_driven_over_tls() {
    foreign_sessions_cannot_be_driven(Transport::Tls).await;
}

async fn forged_events_and_reports_change_nothing(transport: Transport) {
    let tmp = tempfile::tempdir().unwrap();
    let mut stack = stack(transport, tmp.path(), |o| {
        o.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 4, 20.0)];
    })
    .await;
    let (alice, a) = join(&stack, "alice", "alice-token").await;
    let (mallory, m) = join(&stack, "bob", "bob-token").await;
    let closed = |sid: &str, recorded: u32| {
        Message::SessionEvent(SessionEvent {
            session_id: sid.into(),
            at_ns: corral_wire::unix_now_ns(),
            kind: SessionEventKind::SessionClosed {
                reason: "forged".into(),
                episodes_recorded: recorded,
            },
            mac: [0; 32],
        })
    };
    // bob closes alice's session (on her key, and naming it on his own), and his own with a
    // billion episodes recorded (which would reserve the whole plan).
    for (key, message) in [
        (
            keys::session_event("alice", &a.session_id),
            closed(&a.session_id, 0),
        ),
        (
            keys::session_event("bob", &m.session_id),
            closed(&a.session_id, 0),
        ),
        (
            keys::session_event("bob", &m.session_id),
            closed(&m.session_id, 1_000_000_000),
        ),
    ] {
        if let Ok(p) = mallory.publisher(&key, Qos::Reliable).await {
            let _ = p.put(&message).await;
        }
    }
    tokio::time::sleep(Duration::from_millis(800)).await;
    let p = stack.progress.borrow().clone();
    assert_eq!(
        p.open_sessions, 2,
        "a forged SessionClosed closed a session: {p:?}"
    );
    if transport == Transport::Plain {
        assert!(p.refused.events >= 3, "{:?}", p.refused);
    }
    // bob cannot get a second session by "closing" his first.
    let again = mallory
        .query(
            &keys::coordinator_join("bob"),
            &join_message("bob", "bob-token"),
            T,
        )
        .await
        .unwrap();
    assert!(
        matches!(again, Message::JoinReply(JoinReply::NoWork { .. })),
        "{again:?}"
    );

    // Made-up reports: no receipt, a receipt from another key; from the worker's identity.
    let worker = Bus::open(&stack.client_as("worker-w1")).await.unwrap();
    let meta = |k: u32| EpisodeMeta {
        episode_id: format!("{}-e{k:03}", m.session_id),
        task_id: m.task_id.clone(),
        operator_id: "bob".into(),
        proficiency: "okay".into(),
        embodiment: m.embodiment.clone(),
        instruction: String::new(),
        control_rate_hz: m.control_rate_hz,
        seed: 0,
        success: true,
        outcome: EpisodeOutcome::Success,
        length: 10,
        started_at_ns: 0,
        ended_at_ns: 0,
        session_id: m.session_id.clone(),
        worker_id: m.worker_id.clone(),
        software_version: String::new(),
        joint_names: vec![],
        action_space: m.action_space.clone(),
        env_config: String::new(),
        lockstep: true,
    };
    let receipt = |k: u32, key: &SigningKey| sealed::receipt(key, &meta(k), [0; 32], false);
    let stranger = SigningKey::from_seed([0x66; 32]);
    for report in [
        EpisodeReport {
            meta: meta(0),
            committed: true,
            receipt: None,
        },
        EpisodeReport {
            meta: meta(1),
            committed: true,
            receipt: Some(receipt(1, &stranger)),
        },
        // A genuine receipt for another episode, pasted onto this one.
        EpisodeReport {
            meta: meta(2),
            committed: true,
            receipt: Some(receipt(3, &stack.keys.archiver)),
        },
    ] {
        let _ = worker
            .query(
                keys::COORDINATOR_EPISODE,
                &Message::EpisodeReport(Box::new(report)),
                T,
            )
            .await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(stack.progress.borrow().total_committed(), 0);
    assert!(stack.progress.borrow().refused.reports >= 3);
    // The control: the archiver's own receipt counts (for the operator it names).
    let genuine = EpisodeReport {
        meta: meta(4),
        committed: true,
        receipt: Some(receipt(4, &stack.keys.archiver)),
    };
    assert_eq!(
        worker
            .query(
                keys::COORDINATOR_EPISODE,
                &Message::EpisodeReport(Box::new(genuine)),
                T
            )
            .await
            .unwrap(),
        Message::Ack
    );
    let p = stack.wait_committed(1, 10).await;
    assert_eq!(p.per_operator.get("bob"), Some(&1));
    worker.close().await;
    alice.close().await;
    mallory.close().await;
    within(30, "stack stop", stack.stop()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_events_and_reports_change_nothing_over_tcp() {
    forged_events_and_reports_change_nothing(Transport::Plain).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_events_and_reports_change_nothing_over_tls() {
    forged_events_and_reports_change_nothing(Transport::Tls).await;
}

/// A session whose operator never shows its presence (or loses it) is closed after the grace
/// period, and the coordinator frees the slot.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn abandoned_sessions_close_and_free_their_slot() {
    let tmp = tempfile::tempdir().unwrap();
    let mut stack = stack(Transport::Plain, tmp.path(), |o| {
        o.abandon_grace = Duration::from_secs(2);
        o.capacity = 1;
    })
    .await;
    // A client that joins and vanishes without ever declaring its presence.
    let (bus, a) = join(&stack, "alice", "alice-token").await;
    let mut events = bus
        .subscribe_queue(&keys::session_event("alice", &a.session_id), 16)
        .await
        .unwrap();
    let reason = within(10, "the abandoned session closing", async {
        loop {
            if let Some(r) = events.recv().await
                && let Message::SessionEvent(e) = r.message
                && let SessionEventKind::SessionClosed { reason, .. } = e.kind
            {
                return reason;
            }
        }
    })
    .await;
    assert!(reason.contains("gone"), "{reason}");
    within(
        10,
        "the slot freed",
        stack.progress.wait_for(|p| p.open_sessions == 0),
    )
    .await
    .unwrap();
    // The freed slot (capacity 1) takes bob's session.
    let (bob, b) = join(&stack, "bob", "bob-token").await;
    assert_eq!(b.worker_id, "w1");
    bob.close().await;
    bus.close().await;
    within(30, "stack stop", stack.stop()).await;
}

/// On plain TCP nothing stops a rogue from declaring the archiver's queryable; it answers every
/// commit at once with a receipt of its own. The worker takes only a receipt from the
/// archiver its grant names, so the episode still reaches the real archiver and counts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rogue_archiver_cannot_make_an_episode_vanish() {
    let tmp = tempfile::tempdir().unwrap();
    let mut stack = stack(Transport::Plain, tmp.path(), |o| {
        o.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 1, 20.0)];
        o.episodes_per_session = 1;
    })
    .await;
    let rogue = Bus::open(&stack.client()).await.unwrap();
    let commits = rogue.queryable("corral/v1/*/commit", 16).await.unwrap();
    let fake = SigningKey::from_seed([0x55; 32]);
    let answered = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let count = answered.clone();
    let impostor = tokio::spawn(async move {
        while let Some(request) = commits.recv().await {
            let Message::SignedEpisode(episode) = &request.message else {
                continue;
            };
            let m = &episode.record.meta;
            let receipt = sealed::receipt(&fake, m, episode.statement.value.content_hash, false);
            let reply =
                Message::CommitReply(corral_wire::worker_to_archiver::CommitReply::Committed {
                    episode_id: m.episode_id.clone(),
                    receipt,
                });
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let _ = request.reply(&reply).await;
        }
    });
    let mut bot = BotConfig::new("alice", "alice-token", stack.client());
    bot.episodes = Some(1);
    within(60, "alice's episode", run_bot(bot, std::future::pending()))
        .await
        .unwrap();
    let p = stack.wait_committed(1, 30).await;
    assert_eq!(p.per_operator.get("alice"), Some(&1));
    assert!(
        answered.load(std::sync::atomic::Ordering::Relaxed) >= 1,
        "the rogue saw no commit"
    );
    impostor.abort();
    rogue.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(report.archiver.committed, 1);
    assert_eq!(report.workers[0].episodes_undelivered, 0);
    let reader = corral_dataset::DatasetReader::open(&tmp.path().join("data")).unwrap();
    assert_eq!(reader.episodes().len(), 1);
}

async fn a_flood_costs_nobody_else_a_step(transport: Transport) {
    let tmp = tempfile::tempdir().unwrap();
    let mut stack = stack(transport, tmp.path(), |o| {
        o.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 2, 20.0)];
        o.episodes_per_session = 1;
    })
    .await;
    let (mallory, m) = join(&stack, "bob", "bob-token").await;
    let episode = format!("{}-e000", m.session_id);
    let flood = mallory
        .publisher(&keys::session_action("bob", &m.session_id), Qos::Teleop)
        .await
        .unwrap();
    // Sealed correctly with bob's own capability, far ahead: the worker has to check each.
    let bytes = sealed::action(
        &m,
        &episode,
        u64::MAX,
        ActionPayload::JointEfforts(vec![2.0]),
    );
    let stop = tokio_util::sync::CancellationToken::new();
    let flooding = tokio::spawn({
        let stop = stop.clone();
        async move {
            let started = std::time::Instant::now();
            let mut sent = 0u64;
            while !stop.is_cancelled() {
                for _ in 0..256 {
                    let _ = flood.put_bytes(bytes.clone()).await;
                    sent += 1;
                }
                tokio::task::yield_now().await;
            }
            (sent, started.elapsed())
        }
    });
    // The flood runs 2 s on its own first, then alice collects a whole lockstep episode on the
    // same worker, and the flood lasts at least 3 s in all.
    let flood_started = std::time::Instant::now();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut bot = BotConfig::new("alice", "alice-token", stack.client_as("alice"));
    bot.episodes = Some(1);
    let report = within(
        90,
        "alice's episode during the flood",
        run_bot(bot, std::future::pending()),
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_secs(3).saturating_sub(flood_started.elapsed())).await;
    stop.cancel();
    let (sent, flooded_for) = flooding.await.unwrap();
    assert!(
        sent > 3_000,
        "the flood was too small to mean anything: {sent}"
    );
    let episode = &report.episodes[0];
    // Every step of her episode happened: lockstep steps only on her accepted actions, and the
    // episode ran to its end (success or the task's step limit), not cut by a lost worker.
    assert!(
        matches!(
            episode.outcome,
            EpisodeOutcome::Success | EpisodeOutcome::Truncated
        ),
        "{episode:?}"
    );
    let p = stack.wait_committed(1, 30).await;
    assert_eq!(p.per_operator.get("alice"), Some(&1));
    assert_eq!(
        p.sessions_opened, 2,
        "a session was reassigned: the worker was lost"
    );
    eprintln!(
        "flood: {sent} actions from bob in {flooded_for:?} while alice recorded {} steps",
        episode.steps
    );
    mallory.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    let rate = sent as f64 / flooded_for.as_secs_f64();
    let w = &report.workers[0];
    eprintln!(
        "flood: {rate:.0} actions/s sent, {} reached the worker, which dropped {} undecoded (its \
         cap is 10000/s a session)",
        w.actions_arrived, w.actions_capped
    );
    // The sender's and the router's queues drop some of a flood (actions travel with Drop), so
    // what reaches the worker varies with the machine's load. Whenever more arrived than the
    // cap lets through in the flood's one-second windows, the cap must have dropped the rest.
    let windows = flooded_for.as_secs() + 2;
    if w.actions_arrived > 10_000 * windows {
        assert!(
            w.actions_capped >= w.actions_arrived - 10_000 * windows,
            "{w:?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_costs_nobody_else_a_step_over_tcp() {
    a_flood_costs_nobody_else_a_step(Transport::Plain).await;
}

/// Over TLS the flood also crosses the router's per-operator limit. It used to cost the worker
/// its link (or crash the process) now and then: Zenoh 1.10.2's TLS link read and wrote one
/// rustls stream from two tasks at once; `vendor/zenoh-link-tls` is the patched link.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_costs_nobody_else_a_step_over_tls() {
    a_flood_costs_nobody_else_a_step(Transport::Tls).await;
}

/// Over TLS a token is good only with its operator's certificate: bob's link cannot reach
/// alice's join key at all, and a `Join` for alice sent on bob's own key is refused by the
/// coordinator. alice, with her own certificate and token, is assigned (the control).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_is_good_only_with_its_operators_certificate() {
    let tmp = tempfile::tempdir().unwrap();
    let stack = stack(Transport::Tls, tmp.path(), |_| {}).await;
    let bob = Bus::open(&stack.client_as("bob")).await.unwrap();
    // Bob's link is up (his own status answers), so what follows is a refusal, not a dead link.
    let up = within(20, "bob's link", async {
        loop {
            if let Ok(m) = bob
                .query(
                    &keys::coordinator_status_of("bob"),
                    &Message::StatusRequest,
                    T,
                )
                .await
            {
                return m;
            }
        }
    })
    .await;
    assert!(matches!(up, Message::Status(_)), "{up:?}");
    let on_alices_key = bob
        .query(
            &keys::coordinator_join("alice"),
            &join_message("alice", "alice-token"),
            Duration::from_secs(2),
        )
        .await;
    assert!(on_alices_key.is_err(), "{on_alices_key:?}");
    let on_his_key = bob
        .query(
            &keys::coordinator_join("bob"),
            &join_message("alice", "alice-token"),
            T,
        )
        .await
        .unwrap();
    assert!(
        matches!(on_his_key, Message::JoinReply(JoinReply::Refused { .. })),
        "{on_his_key:?}"
    );
    // Nobody got alice's session; she gets it herself.
    let (alice, a) = join(&stack, "alice", "alice-token").await;
    assert_eq!(a.operator_id, "alice");
    alice.close().await;
    bob.close().await;
    within(30, "stack stop", stack.stop()).await;
}

/// Bytes captured from an earlier session (on plain TCP anyone may subscribe to them) replayed
/// into the operator's next session: refused, because that session has a capability of its own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bytes_from_an_earlier_session_do_nothing_in_the_next() {
    let tmp = tempfile::tempdir().unwrap();
    let stack = stack(Transport::Plain, tmp.path(), |o| {
        o.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 4, 20.0)];
    })
    .await;
    let (bus, first) = join(&stack, "alice", "alice-token").await;
    let key = |a: &Assignment| keys::session_control("alice", &a.session_id);
    let start = sealed::control(&first, 1, ControlCommand::StartEpisode);
    assert_eq!(
        bus.query_bytes(&key(&first), start.clone(), T)
            .await
            .unwrap(),
        Message::Ack
    );
    let old_action = sealed::action(
        &first,
        &format!("{}-e000", first.session_id),
        1,
        ActionPayload::JointEfforts(vec![1.0]),
    );
    let end = sealed::control(&first, 2, ControlCommand::EndSession);
    assert_eq!(
        bus.query_bytes(&key(&first), end, T).await.unwrap(),
        Message::Ack
    );
    // The next session (once the first is closed).
    let (_, second) = join(&stack, "alice", "alice-token").await;
    assert_ne!(second.session_id, first.session_id);
    assert_ne!(second.capability, first.capability);
    let mut obs = bus
        .subscribe_latest(&keys::session_obs("alice", &second.session_id))
        .await
        .unwrap();
    // The old StartEpisode, as captured, then re-addressed to the new session (same MAC).
    let replayed = bus
        .query_bytes(&key(&second), start, Duration::from_secs(2))
        .await;
    assert!(refused(&replayed), "{replayed:?}");
    stays_at(&mut obs, u32::MAX, 300).await;
    // The owner starts it; the old action, replayed into it, does not drive.
    assert_eq!(
        bus.query_bytes(
            &key(&second),
            sealed::control(&second, 1, ControlCommand::StartEpisode),
            T
        )
        .await
        .unwrap(),
        Message::Ack
    );
    assert_eq!(step(&mut obs, 0).await, None);
    let actions = bus
        .publisher(
            &keys::session_action("alice", &second.session_id),
            Qos::Teleop,
        )
        .await
        .unwrap();
    actions.put_bytes(old_action).await.unwrap();
    stays_at(&mut obs, 0, 600).await;
    let episode = format!("{}-e000", second.session_id);
    actions
        .put_bytes(sealed::action(
            &second,
            &episode,
            1,
            ActionPayload::JointEfforts(vec![1.0]),
        ))
        .await
        .unwrap();
    assert_eq!(step(&mut obs, 1).await, Some(1));
    bus.close().await;
    within(30, "stack stop", stack.stop()).await;
}
