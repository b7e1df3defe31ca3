//! The registry file is reloaded while the coordinator runs: an operator added to the file can
//! join without a restart, a rotated token works only in its new form, and a revoked operator's
//! next join is refused while its open session is asked (on its worker's control key) to close
//! at the next episode boundary.

use std::time::Duration;

use corral_bus::{Bus, BusConfig, keys};
use corral_coordinator::{CoordinatorConfig, Plan, PlanFile, RegistryFile};
use corral_test_support::{free_endpoint, within};
use corral_wire::Message;
use corral_wire::coordinator_to_worker::{CloseSession, OpenSessionReply};
use corral_wire::record::{ActionKind, ActionSpace};
use corral_wire::teleop_to_coordinator::{Join, JoinReply};
use corral_wire::worker_to_coordinator::WorkerHello;
use tokio::sync::mpsc;

const T: Duration = Duration::from_secs(5);

const PLAN: &str = r#"
[[task]]
task_id = "pendulum-swingup"
embodiment = "pendulum"
target = 6
max_share = 1.0
control_rate_hz = 20.0
"#;

fn join_message(operator: &str, token: &str) -> Message {
    Message::Join(Join {
        operator_id: operator.into(),
        token: token.into(),
        client: "test".into(),
        software_version: "test".into(),
    })
}

async fn join(bus: &Bus, operator: &str, token: &str) -> JoinReply {
    match bus
        .query(
            &keys::coordinator_join(operator),
            &join_message(operator, token),
            T,
        )
        .await
        .unwrap()
    {
        Message::JoinReply(r) => r,
        other => panic!("{other:?}"),
    }
}

/// Joins until `accept` takes the reply (the coordinator reloads within about a second).
async fn join_until(
    bus: &Bus,
    operator: &str,
    token: &str,
    what: &str,
    accept: impl Fn(&JoinReply) -> bool,
) -> JoinReply {
    within(10, what, async {
        loop {
            let reply = join(bus, operator, token).await;
            if accept(&reply) {
                return reply;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
}

fn refused_with(reply: &JoinReply, words: &str) -> bool {
    matches!(reply, JoinReply::Refused { reason } if reason.contains(words))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registry_changes_apply_without_a_restart_and_revocation_closes_the_session() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("operators.toml");
    let mut file = RegistryFile::load_or_empty(&path).unwrap();
    let alice = file.add("alice", "better").unwrap();
    file.save().unwrap();

    let endpoint = free_endpoint();
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
        .await
        .unwrap();
    let client = Bus::open(&BusConfig::client(vec![endpoint.clone()]))
        .await
        .unwrap();
    // A stand-in worker: opens every session, passes every close request on to the test.
    let control = client
        .queryable(&keys::worker_control("w1"), 16)
        .await
        .unwrap();
    let (closes_tx, mut closes) = mpsc::channel::<CloseSession>(16);
    let worker = tokio::spawn(async move {
        while let Some(req) = control.recv().await {
            let reply = match &req.message {
                Message::OpenSession(_) => Message::OpenSessionReply(OpenSessionReply::Opened {
                    instruction: "swing up".into(),
                    action_space: ActionSpace {
                        kind: ActionKind::JointEfforts,
                        low: vec![-2.0],
                        high: vec![2.0],
                        names: vec!["tau".into()],
                    },
                }),
                Message::CloseSession(close) => {
                    let _ = closes_tx.send(close.clone()).await;
                    Message::Ack
                }
                _ => Message::Ack,
            };
            req.reply(&reply).await.unwrap();
        }
    });

    let archiver = corral_wire::auth::SigningKey::from_seed([9; 32]);
    let mut config = CoordinatorConfig::new(
        BusConfig::client(vec![endpoint.clone()]),
        vec![],
        Plan::from_toml(PLAN, "test").unwrap(),
    );
    config.episodes_per_session = 2;
    config.registry_path = Some(path.clone());
    config.archiver_trust = corral_coordinator::ArchiverTrust::Pinned(archiver.public());
    let coordinator = tokio::spawn(corral_coordinator::run(
        config,
        std::future::pending(),
        None,
    ));
    let hello = Message::WorkerHello(WorkerHello {
        worker_id: "w1".into(),
        capacity: 4,
        embodiments: vec!["pendulum".into()],
        active_sessions: vec![],
        software_version: "test".into(),
        worker_key: corral_wire::auth::SigningKey::from_seed([3; 32]).public(),
        key_rotation: None,
    });
    within(20, "coordinator answering hello", async {
        while !matches!(
            client
                .query(&keys::coordinator_worker("w1"), &hello, T)
                .await,
            Ok(Message::Ack)
        ) {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;

    // bob is not registered yet; added to the file, he joins without a restart. The same
    // save rotates alice's token.
    assert!(refused_with(
        &join(&client, "bob", "anything").await,
        "unknown operator"
    ));
    let bob = file.add("bob", "okay").unwrap();
    let alice2 = file.rotate("alice").unwrap();
    file.save().unwrap();
    let JoinReply::Assigned(session) =
        join_until(&client, "bob", &bob, "bob admitted after the reload", |r| {
            matches!(r, JoinReply::Assigned(_))
        })
        .await
    else {
        unreachable!()
    };
    assert_eq!(session.operator_id, "bob");

    // The reload that admitted bob rotated alice's token: the old one is refused, the new
    // one joins.
    assert!(refused_with(
        &join(&client, "alice", &alice).await,
        "bad token"
    ));
    assert!(matches!(
        join(&client, "alice", &alice2).await,
        JoinReply::Assigned(_)
    ));

    // bob revoked: his open session is asked to close after its running episode, and his
    // next join is refused.
    file.revoke("bob").unwrap();
    file.save().unwrap();
    let close = within(10, "bob's session asked to close", closes.recv())
        .await
        .unwrap();
    assert_eq!(close.session_id, session.session_id);
    assert!(
        close.after_episode,
        "closed at the episode boundary, not cut"
    );
    assert!(close.reason.contains("revoked"), "{}", close.reason);
    assert!(refused_with(&join(&client, "bob", &bob).await, "revoked"));

    // A broken file is not loaded: the registry before it stays, so alice is still known
    // (her join is told to retry once her open session is closed, not refused).
    std::fs::write(&path, "[[operator]]\nid = \"alice\"\n").unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(matches!(
        join(&client, "alice", &alice2).await,
        JoinReply::NoWork { retry: true, .. }
    ));

    coordinator.abort();
    let _ = coordinator.await;
    worker.abort();
    client.close().await;
    router.close().await;
}
