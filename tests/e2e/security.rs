//! Mutual TLS and the router's access control, against the real roles.
//!
//! Certificates come from `deploy/tls/gen-certs.sh` (the script users run), the router enforces
//! `corral_bus::security::access_control`, and every role presents its own certificate. Proved:
//! - the whole protocol works through the filter: an operator collects episodes that are
//!   committed and tagged with it (so the policy allows everything the roles need);
//! - a client is refused without a certificate: plain TCP, TLS without a client certificate,
//!   and a certificate from another authority all fail to open a session, while a client with
//!   the deployment's certificate opens one;
//! - an operator cannot publish into another operator's session, nor see another operator's
//!   observations; an identity the policy does not know can do nothing;
//! - a worker cannot take the coordinator's role.
//!
//! Each refusal is checked next to the same operation allowed for the right identity, so a
//! broken route cannot pass for a denial.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use corral_bus::{Bus, BusConfig, Qos, Queue, TlsConfig, keys};
use corral_dataset::DatasetReader;
use corral_teleop::{BotConfig, run_bot};
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::Message;
use corral_wire::teleop_to_worker::{Action, ActionPayload};

/// `deploy/tls/gen-certs.sh DIR IDENTITY…`.
fn gen_certs(dir: &Path, identities: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/tls/gen-certs.sh");
    let out = Command::new("bash")
        .arg(&script)
        .arg(dir)
        .args(identities)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "gen-certs.sh failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn action(operator: &str, session: &str, seq: u64) -> Message {
    Message::Action(Action {
        session_id: session.into(),
        episode_id: format!("{session}-e000"),
        operator_id: operator.into(),
        seq,
        sent_at_ns: 0,
        payload: ActionPayload::JointEfforts(vec![0.5]),
    })
}

/// The next message on `queue` within `ms`, if any.
async fn next_within(queue: &mut Queue, ms: u64) -> Option<Message> {
    tokio::time::timeout(Duration::from_millis(ms), queue.recv())
        .await
        .ok()
        .flatten()
        .map(|r| r.message)
}

/// Whether a session opens and reaches the coordinator within `secs`. A refused client keeps
/// retrying, and Zenoh's open then blocks the thread polling it, so the attempt runs on a
/// thread and runtime of its own, left behind (until the test process exits) when it hangs.
async fn opens(config: &BusConfig, secs: u64) -> bool {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let config = config.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let reached = rt.block_on(async {
            let Ok(bus) = Bus::open(&config).await else {
                return false;
            };
            // A client session may open before its first link: prove it reached the router.
            let reached = bus
                .query(
                    keys::COORDINATOR_STATUS,
                    &Message::StatusRequest,
                    Duration::from_secs(secs),
                )
                .await
                .is_ok();
            bus.close().await;
            reached
        });
        let _ = tx.send(reached);
    });
    matches!(
        tokio::time::timeout(Duration::from_secs(secs), rx).await,
        Ok(Ok(true))
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operators_are_confined_to_their_own_sessions_over_mutual_tls() {
    let tmp = tempfile::tempdir().unwrap();
    let certs = tmp.path().join("certs");
    gen_certs(
        &certs,
        &[
            "coordinator",
            "archiver",
            "worker",
            "gateway",
            "alice",
            "bob",
            "mallory",
        ],
    );
    let data = tmp.path().join("data");
    let mut options = StackOptions::new(&data);
    options.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 2, 20.0)];
    options.tls = Some(certs.clone());
    let mut stack = within(60, "the stack over mutual TLS", LocalStack::start(options)).await;
    assert!(stack.endpoint.starts_with("tls/"), "{}", stack.endpoint);

    eprintln!("security: 1. The real protocol");
    // 1. The real protocol passes the filter: alice collects two tagged episodes.
    let mut bot = BotConfig::new("alice", "alice-token", stack.client_as("alice"));
    bot.episodes = Some(2);
    let report = within(120, "alice's bot", run_bot(bot, std::future::pending()))
        .await
        .unwrap();
    assert_eq!(report.episodes.len(), 2, "{report:?}");
    stack.wait_committed(2, 60).await;

    eprintln!("security: 2. No certificate");
    // 2. No certificate of this deployment, no session.
    assert!(
        opens(&stack.client_as("bob"), 10).await,
        "bob's certificate is refused"
    );
    let mut plain = stack.client_as("bob");
    plain.tls = None;
    plain.connect = vec![stack.endpoint.replace("tls/", "tcp/")];
    assert!(!opens(&plain, 4).await, "plain TCP opened a session");
    let no_client_cert = tmp.path().join("no-client-cert.json5");
    std::fs::write(
        &no_client_cert,
        format!(
            "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {:?} }} }} }} }}",
            certs.join("ca.pem").display().to_string()
        ),
    )
    .unwrap();
    let mut anonymous = BusConfig::client(vec![stack.endpoint.clone()]);
    anonymous.zenoh_config = Some(no_client_cert);
    assert!(
        !opens(&anonymous, 4).await,
        "TLS without a client certificate opened a session"
    );
    let rogue = tmp.path().join("rogue");
    gen_certs(&rogue, &["alice"]);
    let mut forged = BusConfig::client(vec![stack.endpoint.clone()]);
    forged.tls = Some(TlsConfig {
        dir: rogue,
        identity: "alice".into(),
    });
    assert!(
        !opens(&forged, 4).await,
        "another authority's certificate opened a session"
    );

    eprintln!("security: 3. Actions");
    // 3. Actions: the worker's view of alice's and bob's sessions.
    let worker = Bus::open(&stack.client_as("worker")).await.unwrap();
    let mut alice_actions = worker
        .subscribe_queue(&keys::session_action("alice", "s-test"), 64)
        .await
        .unwrap();
    let mut bob_actions = worker
        .subscribe_queue(&keys::session_action("bob", "s-test"), 64)
        .await
        .unwrap();
    let alice = Bus::open(&stack.client_as("alice")).await.unwrap();
    let mallory = Bus::open(&stack.client_as("mallory")).await.unwrap();
    let own = alice
        .publisher(&keys::session_action("alice", "s-test"), Qos::Reliable)
        .await
        .unwrap();
    let into_bob = alice
        .publisher(&keys::session_action("bob", "s-test"), Qos::Reliable)
        .await
        .unwrap();
    let by_mallory = mallory
        .publisher(&keys::session_action("alice", "s-test"), Qos::Reliable)
        .await
        .unwrap();
    // Allowed first (the route is up), then the forbidden ones, then allowed again.
    within(10, "alice's own action to arrive", async {
        loop {
            own.put(&action("alice", "s-test", 1)).await.unwrap();
            if next_within(&mut alice_actions, 300).await.is_some() {
                break;
            }
        }
    })
    .await;
    for seq in 2..5 {
        into_bob.put(&action("alice", "s-test", seq)).await.unwrap();
        by_mallory
            .put(&action("mallory", "s-test", seq))
            .await
            .unwrap();
    }
    own.put(&action("alice", "s-test", 9)).await.unwrap();
    match next_within(&mut alice_actions, 3000).await {
        Some(Message::Action(a)) => assert_eq!(
            (a.operator_id.as_str(), a.seq),
            ("alice", 9),
            "mallory's action reached alice's session"
        ),
        other => panic!("alice's second action did not arrive: {other:?}"),
    }
    assert!(
        next_within(&mut bob_actions, 1500).await.is_none(),
        "alice published into bob's session"
    );
    assert!(
        next_within(&mut alice_actions, 500).await.is_none(),
        "an unknown identity published into alice's session"
    );

    eprintln!("security: 4. Observations");
    // 4. Observations: bob sees his own, alice never sees bob's.
    let bob = Bus::open(&stack.client_as("bob")).await.unwrap();
    let mut bob_sees = bob
        .subscribe_queue(&keys::session_obs("bob", "s-test"), 64)
        .await
        .unwrap();
    let mut alice_snoops = alice
        .subscribe_queue(&keys::session_obs("bob", "s-test"), 64)
        .await
        .unwrap();
    let obs = worker
        .publisher(&keys::session_obs("bob", "s-test"), Qos::Reliable)
        .await
        .unwrap();
    // Any message will do: the filter acts on the key, not on the content.
    let observation = Message::StatusRequest;
    within(10, "bob's observation to arrive", async {
        loop {
            obs.put(&observation).await.unwrap();
            if next_within(&mut bob_sees, 300).await.is_some() {
                break;
            }
        }
    })
    .await;
    obs.put(&observation).await.unwrap();
    assert!(
        next_within(&mut alice_snoops, 1500).await.is_none(),
        "alice received bob's observation"
    );

    eprintln!("security: 5. Only the coordinator");
    // 5. Only the coordinator holds the coordinator's role.
    let impostor_key = format!("{}/coordinator/impostor", keys::ROOT);
    let impostor = worker.queryable(&impostor_key, 4).await.unwrap();
    let answer = tokio::spawn(async move {
        while let Some(request) = impostor.recv().await {
            let _ = request.reply(&Message::Ack).await;
        }
    });
    let coordinator = Bus::open(&stack.client_as("coordinator")).await.unwrap();
    let real_key = format!("{}/coordinator/genuine", keys::ROOT);
    let genuine = coordinator.queryable(&real_key, 4).await.unwrap();
    let answer_genuine = tokio::spawn(async move {
        while let Some(request) = genuine.recv().await {
            let _ = request.reply(&Message::Ack).await;
        }
    });
    let asker = Bus::open(&stack.client_as("gateway")).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t = Duration::from_secs(3);
    assert_eq!(
        asker
            .query(&real_key, &Message::StatusRequest, t)
            .await
            .unwrap(),
        Message::Ack,
        "the coordinator's own queryable does not answer"
    );
    assert!(
        asker
            .query(&impostor_key, &Message::StatusRequest, t)
            .await
            .is_err(),
        "a worker answered on the coordinator's keys"
    );
    answer.abort();
    answer_genuine.abort();
    for b in [worker, alice, mallory, bob, coordinator, asker] {
        b.close().await;
    }

    within(60, "stack shutdown", stack.stop()).await;
    let reader = DatasetReader::open(&data).unwrap();
    assert_eq!(reader.episodes().len(), 2);
    assert!(reader.episodes().iter().all(|m| m.operator_id == "alice"));
}

/// The error a role gets for a missing certificate names the file and the script.
#[test]
fn a_missing_certificate_is_a_clear_error() {
    let mut config = BusConfig::client(vec!["tls/localhost:7447".into()]);
    config.tls = Some(TlsConfig {
        dir: PathBuf::from("/nonexistent/certs"),
        identity: "alice".into(),
    });
    let err = config.to_zenoh().unwrap_err().to_string();
    assert!(err.contains("/nonexistent/certs/ca.pem"), "{err}");
    assert!(err.contains("gen-certs.sh"), "{err}");
}
