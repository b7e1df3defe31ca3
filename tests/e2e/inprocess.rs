//! Roles as tasks of this test, each with its own Zenoh session on one router: for what the
//! multi-process test cannot reach — malformed bytes on the bus, invalid and stale actions,
//! refused joins.

use corral_bot::{BotConfig, run_bot};
use corral_bus::{Bus, Qos, keys};
use corral_test_support::auth as sealed;
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::Message;
use corral_wire::teleop_to_coordinator::{Join, JoinReply};
use corral_wire::teleop_to_worker::{ActionPayload, ControlCommand};
use corral_wire::worker_to_teleop::SessionEventKind;

use crate::checks::{Expect, check_dataset};

fn join(op: &str, token: &str) -> Message {
    Message::Join(Join {
        operator_id: op.into(),
        token: token.into(),
        client: "test".into(),
        software_version: "test".into(),
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_bytes_everywhere_are_dropped_and_collection_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let mut stack = LocalStack::start(StackOptions::new(tmp.path())).await;
    let client = Bus::open(&stack.client()).await.unwrap();
    // Garbage on every key a role listens on: puts and queries.
    let junk: [&[u8]; 4] = [b"", b"\x01", b"\x01\x00\xff\xff\xff\xff", &[0xAB; 300]];
    for key in [
        keys::session_action("alice", "s-any"),
        keys::session_event("alice", "s-any"),
    ] {
        let p = client.publisher(&key, Qos::Reliable).await.unwrap();
        for j in junk {
            p.put_bytes(j.to_vec()).await.unwrap();
        }
    }
    for key in [
        keys::coordinator_join("alice").as_str(),
        keys::coordinator_worker("w1").as_str(),
        keys::COORDINATOR_EPISODE,
        keys::ARCHIVER_COMMIT,
    ] {
        // A malformed query gets an error reply (never a crash); a valid-but-wrong message gets
        // a refusal.
        for j in junk {
            let r = client
                .query_bytes(key, j.to_vec(), std::time::Duration::from_secs(5))
                .await;
            assert!(
                matches!(r, Err(corral_bus::BusError::BadReply { .. })),
                "{key}: {r:?}"
            );
        }
        let wrong = client
            .query(key, &Message::Ack, std::time::Duration::from_secs(5))
            .await
            .unwrap();
        assert!(
            matches!(
                wrong,
                Message::Refused { .. } | Message::JoinReply(JoinReply::Refused { .. })
            ),
            "{key}: {wrong:?}"
        );
    }
    // Unknown operator and bad token are refused.
    let r = client
        .query(
            &keys::coordinator_join("mallory"),
            &join("mallory", "x"),
            std::time::Duration::from_secs(5),
        )
        .await
        .unwrap();
    assert!(
        matches!(r, Message::JoinReply(JoinReply::Refused { .. })),
        "{r:?}"
    );
    let r = client
        .query(
            &keys::coordinator_join("alice"),
            &join("alice", "wrong"),
            std::time::Duration::from_secs(5),
        )
        .await
        .unwrap();
    assert!(
        matches!(r, Message::JoinReply(JoinReply::Refused { ref reason }) if reason.contains("token")),
        "{r:?}"
    );

    // The system still collects.
    let mut a = BotConfig::new("alice", "alice-token", stack.client());
    a.episodes = Some(2);
    let mut b = BotConfig::new("bob", "bob-token", stack.client());
    b.episodes = Some(2);
    let (ra, rb) = within(120, "two bots", async {
        tokio::join!(
            run_bot(a, std::future::pending()),
            run_bot(b, std::future::pending())
        )
    })
    .await;
    assert_eq!(ra.unwrap().episodes.len(), 2);
    assert_eq!(rb.unwrap().episodes.len(), 2);
    stack.wait_committed(4, 30).await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(report.archiver.committed, 4);
    assert_eq!(report.progress.per_operator.get("alice"), Some(&2));
    check_dataset(
        tmp.path(),
        &Expect {
            operators: &[("alice", "better", 2), ("bob", "okay", 2)],
            workers: &["w1"],
        },
    );
    client.close().await;
}

/// A NaN, a wrong-size, a wrong-kind, a stale and a wrong-episode action never reach physics
/// (an out-of-bounds one is clipped and applied): in lockstep, only an accepted action
/// advances the episode by a step.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn invalid_and_stale_actions_never_reach_physics() {
    let tmp = tempfile::tempdir().unwrap();
    let mut opts = StackOptions::new(tmp.path());
    opts.plan.truncate(1); // pendulum: one continuous torque in [-2, 2]
    opts.plan[0].2 = 1;
    let stack = LocalStack::start(opts).await;
    let bus = Bus::open(&stack.client()).await.unwrap();
    let t = std::time::Duration::from_secs(5);
    let Message::JoinReply(JoinReply::Assigned(a)) = bus
        .query(
            &keys::coordinator_join("alice"),
            &join("alice", "alice-token"),
            t,
        )
        .await
        .unwrap()
    else {
        panic!("not assigned");
    };
    let sid = a.session_id.clone();
    let mut obs = bus
        .subscribe_latest(&keys::session_obs("alice", &sid))
        .await
        .unwrap();
    let mut events = bus
        .subscribe_queue(&keys::session_event("alice", &sid), 64)
        .await
        .unwrap();
    let actions = bus
        .publisher(&keys::session_action("alice", &sid), Qos::Teleop)
        .await
        .unwrap();
    let control = sealed::control(&a, 1, ControlCommand::StartEpisode);
    assert_eq!(
        bus.query_bytes(&keys::session_control("alice", &sid), control, t)
            .await
            .unwrap(),
        Message::Ack
    );
    let episode_id = loop {
        let ev = within(10, "episode start", events.recv()).await.unwrap();
        if let Message::SessionEvent(e) = ev.message
            && let SessionEventKind::EpisodeStarted { episode_id, .. } = e.kind
        {
            break episode_id;
        }
    };
    let first = within(10, "first observation", obs.changed())
        .await
        .unwrap();
    let Message::Observation(first) = first.message else {
        panic!()
    };
    assert_eq!(first.step, 0);
    let send =
        |seq: u64, episode: &str, payload: ActionPayload| sealed::action(&a, episode, seq, payload);
    // One good action: step 1.
    actions
        .put_bytes(send(
            10,
            &episode_id,
            ActionPayload::JointEfforts(vec![0.5]),
        ))
        .await
        .unwrap();
    let o = loop {
        let r = within(10, "observation of step 1", obs.changed())
            .await
            .unwrap();
        let Message::Observation(o) = r.message else {
            panic!()
        };
        if o.step == 1 {
            break o;
        }
    };
    assert_eq!(o.last_action_seq, Some(10));
    // Bad ones, each given time to arrive.
    let bad = [
        send(11, &episode_id, ActionPayload::JointEfforts(vec![f64::NAN])),
        send(13, &episode_id, ActionPayload::JointEfforts(vec![0.1, 0.1])),
        send(14, &episode_id, ActionPayload::Discrete(1)),
        send(9, &episode_id, ActionPayload::JointEfforts(vec![0.1])), // stale
        send(
            15,
            "some-other-episode",
            ActionPayload::JointEfforts(vec![0.1]),
        ),
    ];
    for m in bad {
        actions.put_bytes(m).await.unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    // Republished observations (the worker's lockstep resend) may arrive, but never a step 2.
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_millis(800);
    while let Ok(Some(r)) = tokio::time::timeout_at(deadline, obs.changed()).await {
        let Message::Observation(o) = r.message else {
            panic!()
        };
        assert_eq!(o.step, 1, "a rejected action advanced the episode");
        assert_eq!(o.last_action_seq, Some(10));
    }
    // A good action still works afterwards.
    actions
        .put_bytes(send(
            16,
            &episode_id,
            ActionPayload::JointEfforts(vec![-0.5]),
        ))
        .await
        .unwrap();
    let o = loop {
        let r = within(10, "observation of step 2", obs.changed())
            .await
            .unwrap();
        let Message::Observation(o) = r.message else {
            panic!()
        };
        if o.step == 2 {
            break o;
        }
    };
    assert_eq!(o.last_action_seq, Some(16));
    let discard = sealed::control(&a, 2, ControlCommand::Discard);
    assert_eq!(
        bus.query_bytes(&keys::session_control("alice", &sid), discard, t)
            .await
            .unwrap(),
        Message::Ack
    );
    bus.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(
        report.archiver.committed, 0,
        "a discarded take is not archived"
    );
}

/// The worker enforces a session's time limits on its own: it announces them, warns before
/// the end, lets the running episode go on through the grace period, then cuts it (never
/// archived), closes the session and stops taking its actions; a new episode after the limit is
/// refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_worker_enforces_session_time_limits_itself() {
    use corral_wire::coordinator_to_worker::{OpenSession, OpenSessionReply, SessionLimits};
    use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
    use corral_wire::teleop_to_coordinator::Assignment;

    let tmp = tempfile::tempdir().unwrap();
    let stack = LocalStack::start(StackOptions::new(tmp.path())).await;
    let bus = Bus::open(&stack.client()).await.unwrap();
    let t = std::time::Duration::from_secs(5);
    let open = |sid: &str, ends_in_ms: u64, grace_s: f64| {
        let now = corral_wire::unix_now_ns();
        let assignment = Assignment {
            session_id: sid.into(),
            operator_id: "alice".into(),
            worker_id: "w1".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            instruction: String::new(),
            control_rate_hz: 20.0,
            max_episodes: 5,
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![],
                high: vec![],
                names: vec![],
            },
            lockstep: false,
            capability: [0; 32],
        };
        let limits = SessionLimits {
            ends_at_ns: now + ends_in_ms * 1_000_000,
            grace_s,
            warn_at_ns: now + ends_in_ms * 1_000_000 / 2,
        };
        // Signed with the coordinator's key, as the coordinator would.
        sealed::open_session(&stack.keys, &stack.keys.coordinator, assignment, 7, limits)
    };
    let start = |open: &OpenSession, seq: u64| {
        sealed::control(&open.assignment, seq, ControlCommand::StartEpisode)
    };

    // 1. An episode running at the limit is cut when the grace period is over. The pendulum
    //    episode with no actions would run 10 s; the limit is 1.2 s + 0.6 s grace.
    let sid = "limit-test-1";
    let mut events = bus
        .subscribe_queue(&keys::session_event("alice", sid), 64)
        .await
        .unwrap();
    let opened = open(sid, 1200, 0.6);
    let r = bus
        .query(
            &keys::worker_control("w1"),
            &Message::OpenSession(Box::new(opened.clone())),
            t,
        )
        .await
        .unwrap();
    assert!(
        matches!(
            r,
            Message::OpenSessionReply(OpenSessionReply::Opened { .. })
        ),
        "{r:?}"
    );
    assert_eq!(
        bus.query_bytes(&keys::session_control("alice", sid), start(&opened, 1), t)
            .await
            .unwrap(),
        Message::Ack
    );
    let started = std::time::Instant::now();
    let mut kinds = Vec::new();
    loop {
        let ev = within(10, "session events", events.recv()).await.unwrap();
        let Message::SessionEvent(e) = ev.message else {
            continue;
        };
        let closed = matches!(e.kind, SessionEventKind::SessionClosed { .. });
        kinds.push(e.kind);
        if closed {
            break;
        }
    }
    let took = started.elapsed();
    assert!(
        matches!(kinds[0], SessionEventKind::Limits { .. }),
        "{kinds:?}"
    );
    assert!(
        kinds
            .iter()
            .any(|k| matches!(k, SessionEventKind::Warning { .. })),
        "{kinds:?}"
    );
    assert!(
        kinds.iter().any(|k| matches!(
            k,
            SessionEventKind::EpisodeEnded {
                outcome: EpisodeOutcome::Aborted,
                ..
            }
        )),
        "{kinds:?}"
    );
    let Some(SessionEventKind::SessionClosed {
        reason,
        episodes_recorded,
    }) = kinds.last()
    else {
        panic!()
    };
    assert!(reason.contains("grace"), "{reason}");
    assert_eq!(*episodes_recorded, 0);
    assert!(
        took >= std::time::Duration::from_millis(1700) && took < std::time::Duration::from_secs(5),
        "{took:?}"
    );
    // The session is over: its control key answers that it is closed.
    let after = bus
        .query_bytes(&keys::session_control("alice", sid), start(&opened, 2), t)
        .await
        .unwrap();
    assert!(
        matches!(&after, Message::Refused { reason } if reason.contains("closed")),
        "{after:?}"
    );

    // 2. After the limit, no new episode starts.
    let sid = "limit-test-2";
    let mut events = bus
        .subscribe_queue(&keys::session_event("alice", sid), 64)
        .await
        .unwrap();
    let r = bus
        .query(
            &keys::worker_control("w1"),
            &Message::OpenSession(Box::new(open(sid, 300, 0.0))),
            t,
        )
        .await
        .unwrap();
    assert!(
        matches!(
            r,
            Message::OpenSessionReply(OpenSessionReply::Opened { .. })
        ),
        "{r:?}"
    );
    loop {
        let ev = within(10, "session close at its limit", events.recv())
            .await
            .unwrap();
        if let Message::SessionEvent(e) = ev.message
            && let SessionEventKind::SessionClosed { reason, .. } = e.kind
        {
            assert!(reason.contains("time limit"), "{reason}");
            break;
        }
    }
    bus.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(
        report.archiver.committed, 0,
        "a cut episode is never archived"
    );
}
