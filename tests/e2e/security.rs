//! Mutual TLS and the router's access control, against the real roles.
//!
//! Certificates come from `deploy/tls/gen-certs.sh` (the script users run), the router enforces
//! `corral_bus::security::access_control` (an allow-list per identity on default deny), and
//! every role presents its own certificate, each worker `worker-<id>`. Proved:
//! - the whole protocol works through the filter: an operator collects episodes that are
//!   committed and tagged with it (so the policy allows everything the roles need);
//! - a client is refused without a certificate: plain TCP, TLS without a client certificate,
//!   and a certificate from another authority all fail to open a session, while a client with
//!   the deployment's certificate opens one;
//! - an operator cannot publish into another operator's session, nor see another operator's
//!   observations; an identity the policy does not know can do nothing;
//! - wildcard queryables and subscribers (`corral/v1/*/commit`, `corral/v1/*/join`,
//!   `corral/v1/**`, `corral/v1/coordinator/*`, `corral/v1/archiver/*`,
//!   `corral/v1/worker/*/control`, `corral/v1/session/**`) declared by an operator, the
//!   gateway, a worker and an unknown identity catch nothing while an operator collects: its
//!   join reaches only the real coordinator, its sessions only the real worker, its episodes'
//!   commits only the real archiver. This is the attack that defeated the older deny-list
//!   policy, whose deny rules did not include such wider keys.
//!
//! Each refusal is checked next to the same operation allowed for the right identity, so a
//! broken route cannot pass for a denial.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use corral_bot::{BotConfig, run_bot};
use corral_bus::{Bus, BusConfig, Qos, Queue, TlsConfig, keys};
use corral_dataset::DatasetReader;
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::Message;
use corral_wire::teleop_to_worker::{Action, ActionPayload};

/// `deploy/tls/gen-certs.sh DIR IDENTITY…`.
pub(crate) fn gen_certs(dir: &Path, identities: &[&str]) {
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

/// The stack over mutual TLS with the router's access control: alice and bob, worker `w1`, a
/// plan of 2 pendulum episodes; certificates for its identities plus `extra`.
async fn tls_stack(certs: &Path, data: &Path, extra: &[&str]) -> LocalStack {
    let mut options = StackOptions::new(data);
    options.plan = vec![("pendulum-swingup".into(), "pendulum".into(), 2, 20.0)];
    options.tls = Some(certs.to_path_buf());
    let mut identities = options.tls_identities();
    identities.extend(extra.iter().map(|s| s.to_string()));
    let identities: Vec<&str> = identities.iter().map(String::as_str).collect();
    gen_certs(certs, &identities);
    let stack = within(60, "the stack over mutual TLS", LocalStack::start(options)).await;
    assert!(stack.endpoint.starts_with("tls/"), "{}", stack.endpoint);
    stack
}

fn action(operator: &str, session: &str, seq: u64) -> Message {
    Message::Action(Action {
        session_id: session.into(),
        episode_id: format!("{session}-e000"),
        operator_id: operator.into(),
        seq,
        sent_at_ns: 0,
        payload: ActionPayload::JointEfforts(vec![0.5]),
        // Unsealed: the router's filter must stop it before any worker could refuse it.
        mac: [0; 32],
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
            // A client session may open before its first link: prove it reached the router
            // (every caller is operator bob, who may ask for his own status).
            let reached = bus
                .query(
                    &keys::coordinator_status_of("bob"),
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
    let data = tmp.path().join("data");
    let mut stack = tls_stack(&certs, &data, &["mallory"]).await;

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
    let worker = Bus::open(&stack.client_as("worker-w1")).await.unwrap();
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

    for b in [worker, alice, mallory, bob] {
        b.close().await;
    }

    within(60, "stack shutdown", stack.stop()).await;
    let reader = DatasetReader::open(&data).unwrap();
    assert_eq!(reader.episodes().len(), 2);
    assert!(reader.episodes().iter().all(|m| m.operator_id == "alice"));
}

/// What the declarations of one identity caught: one line per query or sample received.
type Catch = Arc<Mutex<Vec<String>>>;

/// Declares `key` as a queryable on `bus` and records every query that reaches it (without
/// answering: a rogue that answered would also break the real protocol).
async fn catch_queries(bus: &Bus, who: &str, key: &str, caught: &Catch) {
    let queryable = bus.queryable(key, 64).await.unwrap();
    let (who, key, caught) = (who.to_string(), key.to_string(), caught.clone());
    tokio::spawn(async move {
        while let Some(request) = queryable.recv().await {
            let line = format!("{who}: queryable {key} got {}", request.message.kind());
            caught.lock().unwrap().push(line);
        }
    });
}

/// Subscribes `bus` to `key` and records every sample (`who: subscriber KEY got KIND on
/// SAMPLE-KEY`).
async fn catch_samples(bus: &Bus, who: &str, key: &str, caught: &Catch) {
    let mut queue = bus.subscribe_queue(key, 1024).await.unwrap();
    let (who, key, caught) = (who.to_string(), key.to_string(), caught.clone());
    tokio::spawn(async move {
        while let Some(r) = queue.recv().await {
            let line = format!(
                "{who}: subscriber {key} got {} on {}",
                r.message.kind(),
                r.key
            );
            caught.lock().unwrap().push(line);
        }
    });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wildcard_queryables_and_subscribers_catch_nothing_over_mutual_tls() {
    let tmp = tempfile::tempdir().unwrap();
    let certs = tmp.path().join("certs");
    let data = tmp.path().join("data");
    let mut stack = tls_stack(&certs, &data, &["mallory", "admin"]).await;
    let root = keys::ROOT;

    eprintln!("security: rogues declare wildcards");
    // An operator, the gateway, a worker (the real worker's own certificate: a stolen key)
    // and an identity the policy does not know.
    let rogues = ["bob", "gateway", "worker-w1", "mallory"];
    let queryables = [
        format!("{root}/*/commit"),
        format!("{root}/*/join"),
        format!("{root}/**"),
        format!("{root}/coordinator/*"),
        format!("{root}/archiver/*"),
        format!("{root}/worker/*/control"),
    ];
    let subscribers = [format!("{root}/**"), format!("{root}/session/**")];
    let caught: Catch = Arc::default();
    let mut buses = Vec::new();
    for who in rogues {
        let bus = Bus::open(&stack.client_as(who)).await.unwrap();
        for key in &queryables {
            catch_queries(&bus, who, key, &caught).await;
        }
        for key in &subscribers {
            catch_samples(&bus, who, key, &caught).await;
        }
        buses.push(bus);
    }
    // The same identities' own grants work, each on a session of its own (a session's own
    // wildcards would catch its own traffic locally): the gateway may follow every session's
    // events, a worker every session's actions, and bob may ask for status.
    let seen: Catch = Arc::default();
    let mut watchers = Vec::new();
    for (who, key) in [
        ("gateway", format!("{root}/session/*/*/event")),
        ("worker-w1", format!("{root}/session/*/*/action")),
    ] {
        let bus = Bus::open(&stack.client_as(who)).await.unwrap();
        catch_samples(&bus, who, &key, &seen).await;
        watchers.push(bus);
    }
    let bob = Bus::open(&stack.client_as("bob")).await.unwrap();
    // An operator may not put on an event key, even its own session's: events are the
    // worker's word. Tried before alice's episodes, whose events the gateway must see.
    let forged_key = keys::session_event("bob", "forged");
    let forged = bob.publisher(&forged_key, Qos::Reliable).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        forged.put(&Message::StatusRequest).await.unwrap();
    }
    // An operator asks for its own row; the admin for everyone's.
    let status = |bus: &Bus, key: String| {
        let bus = bus.clone();
        async move {
            bus.query(&key, &Message::StatusRequest, Duration::from_secs(5))
                .await
        }
    };
    assert!(
        matches!(
            status(&bob, keys::coordinator_status_of("bob")).await,
            Ok(Message::Status(_))
        ),
        "bob's link is not up: the refusals below would prove nothing"
    );

    eprintln!("security: alice collects among the rogues");
    // The real protocol: alice's join must reach the coordinator, her session the worker, her
    // episodes' commits the archiver.
    let mut bot = BotConfig::new("alice", "alice-token", stack.client_as("alice"));
    bot.episodes = Some(2);
    let report = within(120, "alice's bot", run_bot(bot, std::future::pending()))
        .await
        .unwrap();
    assert_eq!(report.episodes.len(), 2, "{report:?}");
    stack.wait_committed(2, 60).await;
    let admin = Bus::open(&stack.client_as("admin")).await.unwrap();
    match status(&admin, keys::COORDINATOR_STATUS.to_string()).await {
        Ok(Message::Status(s)) => assert!(
            s.plan.iter().map(|p| p.committed).sum::<u32>() >= 2,
            "{s:?}"
        ),
        other => panic!("the coordinator did not answer the admin: {other:?}"),
    }
    tokio::time::sleep(Duration::from_millis(500)).await;

    let seen = seen.lock().unwrap().clone();
    assert!(
        seen.iter().any(|l| l.starts_with("gateway:")),
        "the gateway saw no session event: {seen:#?}"
    );
    assert!(
        seen.iter().any(|l| l.starts_with("worker-w1:")),
        "the worker identity saw no action: {seen:#?}"
    );
    assert!(
        !seen.iter().any(|l| l.ends_with(&forged_key)),
        "an operator published a session event: {seen:#?}"
    );
    let caught = caught.lock().unwrap().clone();
    assert!(
        caught.is_empty(),
        "wildcard declarations caught traffic meant for the real roles:\n{caught:#?}"
    );

    for bus in buses.into_iter().chain(watchers).chain([bob, admin]) {
        bus.close().await;
    }
    within(60, "stack shutdown", stack.stop()).await;
    let reader = DatasetReader::open(&data).unwrap();
    assert_eq!(
        reader.episodes().len(),
        2,
        "the real archiver committed both"
    );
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
