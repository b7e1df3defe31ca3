//! The coordinator is killed mid-run (its task aborted: no shutdown, no goodbye) and restarted
//! on the same state file: the counts it reports are exactly those it acknowledged, late and
//! repeated reports for the cut session count once, and the operator may join again.

use std::time::Duration;

use corral_bus::{Bus, BusConfig, keys};
use corral_coordinator::{CoordinatorConfig, OperatorEntry, Plan, PlanFile};
use corral_test_support::{free_endpoint, within};
use corral_wire::Message;
use corral_wire::coordinator_to_client::Status;
use corral_wire::coordinator_to_worker::OpenSessionReply;
use corral_wire::record::{ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome};
use corral_wire::teleop_to_coordinator::{Assignment, Join, JoinReply};
use corral_wire::worker_to_coordinator::{EpisodeReport, WorkerHello};

const T: Duration = Duration::from_secs(5);

const PLAN: &str = r#"
[[task]]
task_id = "pendulum-swingup"
embodiment = "pendulum"
target = 4
max_share = 1.0
control_rate_hz = 20.0
"#;

fn config(endpoint: &str, state: &std::path::Path) -> CoordinatorConfig {
    let mut c = CoordinatorConfig::new(
        BusConfig::client(vec![endpoint.to_string()]),
        vec![OperatorEntry::with_token("alice", "alice-token", "better").unwrap()],
        Plan::from_toml(PLAN, "test").unwrap(),
    );
    c.episodes_per_session = 3;
    c.state_path = Some(state.to_path_buf());
    c.archiver_trust = corral_coordinator::ArchiverTrust::Pinned(archiver().public());
    c
}

/// The stand-in archiver's receipt key.
fn archiver() -> corral_wire::auth::SigningKey {
    corral_wire::auth::SigningKey::from_seed([9; 32])
}

/// Says hello as worker `w1` until the coordinator answers.
async fn hello(bus: &Bus) {
    let m = Message::WorkerHello(WorkerHello {
        worker_id: "w1".into(),
        capacity: 2,
        embodiments: vec!["pendulum".into()],
        active_sessions: vec![],
        software_version: "test".into(),
        worker_key: corral_wire::auth::SigningKey::from_seed([3; 32]).public(),
        key_rotation: None,
    });
    within(20, "coordinator answering hello", async {
        loop {
            if let Ok(Message::Ack) = bus.query(&keys::coordinator_worker("w1"), &m, T).await {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
}

async fn status(bus: &Bus) -> Status {
    match bus
        .query(keys::COORDINATOR_STATUS, &Message::StatusRequest, T)
        .await
        .unwrap()
    {
        Message::Status(s) => *s,
        other => panic!("{other:?}"),
    }
}

async fn send_report(bus: &Bus, a: &Assignment, k: u32, committed: bool, success: bool) {
    let outcome = if success {
        EpisodeOutcome::Success
    } else {
        EpisodeOutcome::Failure
    };
    // What the archiver signs for a committed episode.
    let receipt = archiver()
        .sign_receipt(corral_wire::auth::CommitReceipt {
            episode_id: format!("{}-e{k:03}", a.session_id),
            session_id: a.session_id.clone(),
            operator_id: a.operator_id.clone(),
            task_id: a.task_id.clone(),
            embodiment: a.embodiment.clone(),
            outcome,
            success,
            length: 10,
            content_hash: [0; 32],
            quarantined: !committed,
            at_ns: 0,
        })
        .unwrap();
    let report = Message::EpisodeReport(Box::new(EpisodeReport {
        committed,
        receipt: Some(receipt),
        meta: EpisodeMeta {
            episode_id: format!("{}-e{k:03}", a.session_id),
            task_id: a.task_id.clone(),
            operator_id: a.operator_id.clone(),
            proficiency: "better".into(),
            embodiment: a.embodiment.clone(),
            instruction: String::new(),
            control_rate_hz: a.control_rate_hz,
            seed: u64::from(k),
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
            software_version: "test".into(),
            joint_names: vec![],
            action_space: a.action_space.clone(),
            env_config: String::new(),
            lockstep: false,
        },
    }));
    assert_eq!(
        bus.query(keys::COORDINATOR_EPISODE, &report, T)
            .await
            .unwrap(),
        Message::Ack
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_coordinator_restarts_on_its_state_file_with_exact_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("coordinator.db");
    let endpoint = free_endpoint();
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
        .await
        .unwrap();
    let client = Bus::open(&BusConfig::client(vec![endpoint.clone()]))
        .await
        .unwrap();
    // A stand-in worker: opens every session it is asked to, checking the limits it gets.
    let control = client
        .queryable(&keys::worker_control("w1"), 16)
        .await
        .unwrap();
    let worker = tokio::spawn(async move {
        while let Some(req) = control.recv().await {
            let reply = match &req.message {
                Message::OpenSession(open) => {
                    assert!(open.limits.ends_at_ns > corral_wire::unix_now_ns());
                    assert_eq!(open.limits.grace_s, 60.0);
                    Message::OpenSessionReply(OpenSessionReply::Opened {
                        instruction: "swing up".into(),
                        action_space: ActionSpace {
                            kind: ActionKind::JointEfforts,
                            low: vec![-2.0],
                            high: vec![2.0],
                            names: vec!["tau".into()],
                        },
                    })
                }
                _ => Message::Ack,
            };
            req.reply(&reply).await.unwrap();
        }
    });

    let first = tokio::spawn(corral_coordinator::run(
        config(&endpoint, &state),
        std::future::pending(),
        None,
    ));
    hello(&client).await;
    let join = Message::Join(Join {
        operator_id: "alice".into(),
        token: "alice-token".into(),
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
    assert_eq!((a.worker_id.as_str(), a.max_episodes), ("w1", 3));
    send_report(&client, &a, 0, true, true).await;
    send_report(&client, &a, 1, true, false).await;
    send_report(&client, &a, 1, true, false).await; // a retry
    let before = status(&client).await;
    assert_eq!((before.plan[0].successes, before.plan[0].committed), (1, 2));
    assert_eq!(before.operators[0].state, "in_session");
    assert!(before.operators[0].session_left_s.unwrap() > 1700.0);
    assert_eq!(before.workers[0].sessions, 1);

    // Killed: no shutdown path runs.
    first.abort();
    assert!(first.await.unwrap_err().is_cancelled());

    let second = tokio::spawn(corral_coordinator::run(
        config(&endpoint, &state),
        std::future::pending(),
        None,
    ));
    hello(&client).await;
    let after = status(&client).await;
    assert_eq!((after.plan[0].successes, after.plan[0].committed), (1, 2));
    assert_eq!(after.operators[0].committed, 2);
    assert_eq!(after.operators[0].state, "idle", "the open session was cut");
    // The cut session's episodes still count when reported, once.
    send_report(&client, &a, 0, true, true).await;
    send_report(&client, &a, 2, true, true).await;
    send_report(&client, &a, 2, true, true).await;
    let late = status(&client).await;
    assert_eq!((late.plan[0].successes, late.plan[0].committed), (2, 3));
    // The operator may join again; 2 successes are still wanted.
    let Message::JoinReply(JoinReply::Assigned(b)) = client
        .query(&keys::coordinator_join("alice"), &join, T)
        .await
        .unwrap()
    else {
        panic!("not assigned after the restart");
    };
    assert_ne!(b.session_id, a.session_id);
    assert_eq!(b.max_episodes, 2);

    second.abort();
    let _ = second.await;
    worker.abort();
    client.close().await;
    router.close().await;
}
