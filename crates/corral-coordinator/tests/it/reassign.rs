//! A worker disappears with a session open: the coordinator reopens the session on another
//! worker and announces it on the old session's events within 2 s.

use std::time::{Duration, Instant};

use corral_bus::{AliveToken, Bus, BusConfig, keys};
use corral_coordinator::{CoordinatorConfig, OperatorEntry, Plan, PlanFile};
use corral_test_support::{free_endpoint, within};
use corral_wire::Message;
use corral_wire::coordinator_to_worker::OpenSessionReply;
use corral_wire::record::{ActionKind, ActionSpace};
use corral_wire::teleop_to_coordinator::{Join, JoinReply};
use corral_wire::worker_to_coordinator::WorkerHello;
use corral_wire::worker_to_teleop::SessionEventKind;

const T: Duration = Duration::from_secs(5);

/// A stand-in worker on its own bus session: present (liveliness), registered, and opening
/// every session it is asked to.
async fn fake_worker(endpoint: &str, id: &str, capacity: u32) -> (Bus, AliveToken) {
    let bus = Bus::open(&BusConfig::client(vec![endpoint.to_string()]))
        .await
        .unwrap();
    let alive = bus.alive(&keys::alive_worker(id)).await.unwrap();
    let control = bus.queryable(&keys::worker_control(id), 16).await.unwrap();
    tokio::spawn(async move {
        while let Some(req) = control.recv().await {
            let reply = match &req.message {
                Message::OpenSession(_) => Message::OpenSessionReply(OpenSessionReply::Opened {
                    instruction: String::new(),
                    action_space: ActionSpace {
                        kind: ActionKind::JointEfforts,
                        low: vec![-2.0],
                        high: vec![2.0],
                        names: vec!["tau".into()],
                    },
                }),
                _ => Message::Ack,
            };
            let _ = req.reply(&reply).await;
        }
    });
    let hello = Message::WorkerHello(WorkerHello {
        worker_id: id.into(),
        capacity,
        embodiments: vec!["pendulum".into()],
        active_sessions: vec![],
        software_version: "test".into(),
        worker_key: corral_wire::auth::SigningKey::from_seed([3; 32]).public(),
        key_rotation: None,
    });
    within(20, "hello", async {
        while bus
            .query(&keys::coordinator_worker(id), &hello, T)
            .await
            .ok()
            != Some(Message::Ack)
        {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    (bus, alive)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dead_workers_session_is_reassigned_within_two_seconds() {
    let endpoint = free_endpoint();
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
        .await
        .unwrap();
    let mut cfg = CoordinatorConfig::new(
        BusConfig::client(vec![endpoint.clone()]),
        vec![OperatorEntry::with_token("alice", "tok", "better").unwrap()],
        Plan::from_toml(
            "[[task]]\ntask_id = \"pendulum-swingup\"\nembodiment = \"pendulum\"\ntarget = 5\nmax_share = 1.0\ncontrol_rate_hz = 20.0\n",
            "test",
        )
        .unwrap(),
    );
    cfg.episodes_per_session = 5;
    // Joins wait until an archiver key is trusted; this test has no archiver.
    cfg.archiver_trust = corral_coordinator::ArchiverTrust::Pinned(
        corral_wire::auth::SigningKey::from_seed([9; 32]).public(),
    );
    let coordinator = tokio::spawn(corral_coordinator::run(cfg, std::future::pending(), None));
    // w1 has more free slots, so it gets the session.
    let (w1, w1_alive) = fake_worker(&endpoint, "w1", 4).await;
    let (w2, _w2_alive) = fake_worker(&endpoint, "w2", 1).await;
    let client = Bus::open(&BusConfig::client(vec![endpoint.clone()]))
        .await
        .unwrap();
    let join = Message::Join(Join {
        operator_id: "alice".into(),
        token: "tok".into(),
        client: "test".into(),
        software_version: "test".into(),
    });
    let Message::JoinReply(JoinReply::Assigned(a)) = client
        .query(&keys::coordinator_join("alice"), &join, T)
        .await
        .unwrap()
    else {
        panic!("not assigned");
    };
    assert_eq!(a.worker_id, "w1");
    let mut events = client
        .subscribe_queue(&keys::session_event(&a.operator_id, &a.session_id), 16)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;

    let died = Instant::now();
    drop(w1_alive);
    w1.close().await;
    let next = within(10, "reassignment", async {
        loop {
            let ev = events.recv().await.unwrap();
            if let Message::SessionEvent(e) = ev.message
                && let SessionEventKind::Reassigned { assignment } = e.kind
            {
                assert_eq!(e.session_id, a.session_id);
                break assignment;
            }
        }
    })
    .await;
    let took = died.elapsed();
    assert!(took < Duration::from_secs(2), "reassigned after {took:?}");
    assert_eq!(next.worker_id, "w2");
    assert_eq!(next.operator_id, "alice");
    assert_eq!(next.task_id, a.task_id);
    assert_ne!(next.session_id, a.session_id);
    let Message::Status(st) = client
        .query(keys::COORDINATOR_STATUS, &Message::StatusRequest, T)
        .await
        .unwrap()
    else {
        panic!()
    };
    assert_eq!(st.workers.len(), 1);
    assert_eq!(
        st.operators[0].session_id.as_deref(),
        Some(next.session_id.as_str())
    );

    coordinator.abort();
    let _ = coordinator.await;
    client.close().await;
    w2.close().await;
    router.close().await;
}
