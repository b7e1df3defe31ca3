//! Provenance a dataset carries, end to end: datasets collected by two sites (two coordinators
//! with their own keys) verify with `corral dataset verify` against their own coordinator's key
//! and not another's; their merge verifies against both keys and only both; and the archiver
//! on the bus refuses, and stores nothing of, episodes whose provenance does not hold (an
//! unsigned record, a compromised worker re-tagging an episode, a stranger's grant), on plain
//! TCP and over mutual TLS, while the honest control is committed.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use corral_bot::{BotConfig, run_bot};
use corral_bus::{Bus, keys};
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::Message;
use corral_wire::auth::{SessionGrant, SignedGrant, SigningKey, hex};
use corral_wire::coordinator_to_worker::SessionLimits;
use corral_wire::provenance::{WorkerKey, WorkerKeyList};
use corral_wire::record::{
    ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::{CommitReply, EpisodeRecord, SignedEpisode};

use crate::multiprocess::BIN;

const T: Duration = Duration::from_secs(10);

/// Collects `episodes` lockstep episodes with alice and bob on a fresh stack in `dir`.
async fn collect(dir: &Path, episodes: u32) -> (LocalStack, std::path::PathBuf) {
    let out = dir.join("data");
    let mut options = StackOptions::new(&out);
    options.plan = vec![("pendulum-swingup".into(), "pendulum".into(), episodes, 20.0)];
    let mut stack = within(60, "the stack", LocalStack::start(options)).await;
    let bots = ["alice", "bob"].map(|op| {
        let mut bot = BotConfig::new(op, &format!("{op}-token"), stack.client_as(op));
        bot.episodes = Some(episodes / 2);
        tokio::spawn(run_bot(bot, std::future::pending()))
    });
    for bot in bots {
        within(120, "a bot", bot).await.unwrap().unwrap();
    }
    stack.wait_committed(episodes, 60).await;
    (stack, out)
}

fn verify(dir: &Path, keys: &[String]) -> std::process::Output {
    let mut cmd = Command::new(BIN);
    cmd.args(["dataset", "verify"]).arg(dir);
    for k in keys {
        cmd.args(["--coordinator-key", k]);
    }
    cmd.output().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_sites_datasets_and_their_merge_verify_against_their_coordinators_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, data_a) = collect(&tmp.path().join("a"), 4).await;
    let key_a = hex(&a.keys.coordinator.public());
    within(30, "site a stops", a.stop()).await;
    let (b, data_b) = collect(&tmp.path().join("b"), 2).await;
    let key_b = hex(&b.keys.coordinator.public());
    within(30, "site b stops", b.stop()).await;
    assert_ne!(key_a, key_b);

    let ok = verify(&data_a, std::slice::from_ref(&key_a));
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(text.contains("4 episodes: 4 verified, 0 failed"), "{text}");
    // The negative control: another site's key does not vouch for them.
    let wrong = verify(&data_a, std::slice::from_ref(&key_b));
    assert!(!wrong.status.success());
    assert!(
        String::from_utf8_lossy(&wrong.stdout).contains("grant_signer"),
        "{}",
        String::from_utf8_lossy(&wrong.stdout)
    );

    let merged = tmp.path().join("merged");
    let status = Command::new(BIN)
        .args(["dataset", "merge"])
        .arg(&data_a)
        .arg(&data_b)
        .arg("-o")
        .arg(&merged)
        .status()
        .unwrap();
    assert!(status.success());
    let both = verify(&merged, &[key_a.clone(), key_b.clone()]);
    let text = String::from_utf8_lossy(&both.stdout);
    assert!(both.status.success(), "{text}");
    assert!(text.contains("6 episodes: 6 verified, 0 failed"), "{text}");
    let one = verify(&merged, &[key_a]);
    let text = String::from_utf8_lossy(&one.stdout);
    assert!(!one.status.success());
    assert!(text.contains("6 episodes: 4 verified, 2 failed"), "{text}");
}

/// A structurally sound pendulum episode `session-e{index}` of `operator` on `w1`, seeded as
/// a grant with seed base 100 says.
fn record(session: &str, index: u32, operator: &str) -> EpisodeRecord {
    let id = format!("{session}-e{index:03}");
    let start = corral_wire::unix_now_ns();
    let steps: Vec<Step> = (0..12)
        .map(|i| {
            let wall = start + u64::from(i + 1) * 50_000_000;
            Step {
                episode_id: id.clone(),
                task_id: "pendulum-swingup".into(),
                index: i,
                times: StepTimes {
                    sim_time_s: 0.05 * f64::from(i + 1),
                    worker_wall_ns: wall,
                    operator_sent_ns: Some(wall - 2),
                    worker_received_ns: Some(wall - 1),
                },
                state: RobotState {
                    joint_positions: vec![0.01 * f64::from(i)],
                    joint_velocities: vec![0.2],
                    ee_pose: None,
                },
                gripper: None,
                action_commanded: Some(ActionPayload::JointEfforts(vec![0.5])),
                action_seq: Some(u64::from(i) + 1),
                action_executed: vec![0.5],
                reward: -1.0,
                success: false,
                images: vec![],
                objects: vec![],
            }
        })
        .collect();
    EpisodeRecord {
        meta: EpisodeMeta {
            episode_id: id,
            task_id: "pendulum-swingup".into(),
            operator_id: operator.into(),
            proficiency: "better".into(),
            embodiment: "pendulum".into(),
            instruction: "swing the pendulum up".into(),
            control_rate_hz: 20.0,
            seed: 100 + u64::from(index),
            success: false,
            outcome: EpisodeOutcome::Truncated,
            length: steps.len() as u32,
            started_at_ns: start,
            ended_at_ns: start + 1_000_000_000,
            session_id: session.into(),
            worker_id: "w1".into(),
            software_version: corral_wire::SOFTWARE_VERSION.into(),
            joint_names: vec!["hinge".into()],
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![-2.0],
                high: vec![2.0],
                names: vec!["hinge".into()],
            },
            env_config: String::new(),
            lockstep: true,
        },
        steps,
    }
}

/// A grant for alice's session `session` on `w1`, signed by `coordinator`.
fn grant(
    coordinator: &SigningKey,
    archiver: [u8; 32],
    worker: &SigningKey,
    session: &str,
) -> SignedGrant {
    let now = corral_wire::unix_now_ns();
    coordinator
        .sign_grant(SessionGrant {
            operator_id: "alice".into(),
            proficiency: "better".into(),
            session_id: session.into(),
            worker_id: "w1".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            seed_base: 100,
            max_episodes: 4,
            lockstep: true,
            control_rate_hz: 20.0,
            limits: SessionLimits::NONE,
            env_options_hash: [0; 32],
            capability_hash: [0; 32],
            event_key_hash: [0; 32],
            archiver_key: archiver,
            worker_key: worker.public(),
            issued_at_ns: now,
            expires_at_ns: now + 60_000_000_000,
        })
        .unwrap()
}

fn signed(
    record: EpisodeRecord,
    grant: SignedGrant,
    coordinator: &SigningKey,
    worker: &SigningKey,
) -> Vec<u8> {
    let list = coordinator
        .sign_statement(WorkerKeyList {
            issued_at_ns: 0,
            keys: vec![WorkerKey {
                worker_id: "w1".into(),
                key: worker.public(),
                valid_from_ns: 0,
                valid_until_ns: None,
                bound_by: "first-use".into(),
            }],
        })
        .unwrap();
    let index = record
        .meta
        .episode_id
        .rsplit("-e")
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let episode = SignedEpisode::sign(record, index, grant, worker, list, vec![], 0).unwrap();
    corral_wire::encode(&Message::SignedEpisode(Box::new(episode))).unwrap()
}

async fn an_archiver_refuses_episodes_whose_provenance_does_not_hold(tls: bool) {
    let tmp = tempfile::tempdir().unwrap();
    let mut options = StackOptions::new(&tmp.path().join("data"));
    if tls {
        let certs = tmp.path().join("certs");
        options.tls = Some(certs.clone());
        let ids = options.tls_identities();
        let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
        crate::security::gen_certs(&certs, &ids);
    }
    let stack = within(60, "the stack", LocalStack::start(options)).await;
    // What a compromised worker host holds: its own key and the grants it was given (here made
    // as the coordinator makes them); never the coordinator's key.
    let keys = stack.keys.clone();
    let worker = keys.worker("w1");
    let archiver = keys.archiver.public();
    let host = Bus::open(&stack.client_as("worker-w1")).await.unwrap();
    let commit = |bytes: Vec<u8>| {
        let host = host.clone();
        async move {
            within(30, "a commit reply", async {
                loop {
                    if let Ok(m) = host
                        .query_bytes(keys::ARCHIVER_COMMIT, bytes.clone(), T)
                        .await
                    {
                        return m;
                    }
                }
            })
            .await
        }
    };
    let refused = |m: &Message, check: &str| matches!(m, Message::Refused { reason } if reason.contains(&format!("`{check}`")));
    let g = grant(&keys.coordinator, archiver, &worker, "s900");

    // An unsigned record (what a version 2 worker sent).
    let bare = corral_wire::encode(&Message::EpisodeRecord(Box::new(record(
        "s900", 0, "alice",
    ))))
    .unwrap();
    let m = commit(bare).await;
    assert!(refused(&m, "statement"), "{m:?}");
    // Alice's episode re-tagged as bob and re-signed by the worker itself.
    let m = commit(signed(
        record("s900", 0, "bob"),
        g.clone(),
        &keys.coordinator,
        &worker,
    ))
    .await;
    assert!(refused(&m, "tags"), "{m:?}");
    // A grant the worker made up with a key of its own.
    let stranger = SigningKey::from_seed([0x77; 32]);
    let forged = grant(&stranger, archiver, &worker, "s900");
    let m = commit(signed(
        record("s900", 0, "alice"),
        forged,
        &stranger,
        &worker,
    ))
    .await;
    assert!(refused(&m, "coordinator_key"), "{m:?}");
    // Signed with another worker's key than the grant names.
    let other = keys.worker("w2");
    let m = commit(signed(
        record("s900", 1, "alice"),
        g.clone(),
        &keys.coordinator,
        &other,
    ))
    .await;
    assert!(refused(&m, "worker_key"), "{m:?}");
    // The control: the honest episode is committed, with a receipt for its content hash.
    let m = commit(signed(
        record("s900", 0, "alice"),
        g,
        &keys.coordinator,
        &worker,
    ))
    .await;
    assert!(
        matches!(&m, Message::CommitReply(CommitReply::Committed { episode_id, .. }) if episode_id == "s900-e000"),
        "{m:?}"
    );
    host.close().await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(report.archiver.unproven, 4, "{:?}", report.archiver);
    assert_eq!(report.archiver.committed, 1);
    // Nothing of the refused ones is in the dataset, and what is there verifies.
    let dir = tmp.path().join("data");
    let reader = corral_dataset::DatasetReader::open(&dir).unwrap();
    let ids: Vec<&str> = reader
        .episodes()
        .iter()
        .map(|m| m.episode_id.as_str())
        .collect();
    assert_eq!(ids, ["s900-e000"]);
    let out = verify(&dir, &[hex(&keys.coordinator.public())]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_archiver_refuses_episodes_whose_provenance_does_not_hold_over_tcp() {
    an_archiver_refuses_episodes_whose_provenance_does_not_hold(false).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_archiver_refuses_episodes_whose_provenance_does_not_hold_over_tls() {
    an_archiver_refuses_episodes_whose_provenance_does_not_hold(true).await;
}

/// Keys rotated between two runs of the same deployment (each role its own `corral` process,
/// keys in files): the coordinator's and the worker's. The worker and the archiver, which
/// pinned the old coordinator key, follow its signed hand-over; the coordinator takes the
/// worker's new key only with the hand-over; and both episodes verify against the
/// coordinator's keys file, and against its old key alone (through the rotation they carry).
#[test]
fn rotated_coordinator_and_worker_keys_keep_every_episode_verifiable() {
    use crate::multiprocess::{Proc, log_of};
    let tmp = tempfile::tempdir().unwrap();
    let logs = tmp.path();
    let data = tmp.path().join("dataset");
    let state = tmp.path().join("state");
    let spool = tmp.path().join("spool");
    let endpoint = corral_bus::free_tcp_endpoint().unwrap();
    let config = tmp.path().join("corral.toml");
    std::fs::write(
        &config,
        format!(
            r#"
[bus]
mode = "client"
connect = ["{endpoint}"]

[coordinator]
episodes_per_session = 1
state_path = "{}"

[[coordinator.operators]]
id = "alice"
token = "alice-secret"
proficiency = "better"

[[coordinator.plan.tasks]]
task_id = "pendulum-swingup"
embodiment = "pendulum"
target_episodes = 2
control_rate_hz = 20.0

[worker]
spool_dir = "{}"
"#,
            state.join("coordinator.db").display(),
            spool.display()
        ),
    )
    .unwrap();
    let cfg = config.to_str().unwrap();
    let data_s = data.to_str().unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(BIN).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "corral {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let committed = |n: usize| {
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        while log_of(logs, "archiver").matches("committed").count() < n {
            assert!(
                std::time::Instant::now() < deadline,
                "archiver log:\n{}",
                log_of(logs, "archiver")
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let router = Proc::start("router", &["router", "--listen", &endpoint], logs);
    let archiver = Proc::start(
        "archiver",
        &["--config", cfg, "archiver", "--out", data_s],
        logs,
    );
    let collect = |round: &'static str| {
        let coordinator = Proc::start(
            if round == "1" {
                "coordinator-1"
            } else {
                "coordinator-2"
            },
            &["--config", cfg, "coordinator", "--lockstep"],
            logs,
        );
        let worker = Proc::start(
            if round == "1" { "worker-1" } else { "worker-2" },
            &["--config", cfg, "worker", "--id", "w1", "--capacity", "1"],
            logs,
        );
        let name = if round == "1" { "alice-1" } else { "alice-2" };
        let mut alice = Proc::start(
            name,
            &[
                "--config",
                cfg,
                "teleop",
                "--bot",
                "--operator",
                "alice",
                "--token",
                "alice-secret",
                "--episodes",
                "1",
            ],
            logs,
        );
        let status = alice.wait(Duration::from_secs(120));
        assert!(status.success(), "{name}:\n{}", log_of(logs, name));
        (coordinator, worker)
    };

    let (coordinator, worker) = collect("1");
    committed(1);
    let old_key = run(&["--config", cfg, "keys", "show", "coordinator", "--json"]);
    let old: corral_wire::provenance::KeysFile = serde_json::from_str(&old_key).unwrap();
    for p in [coordinator, worker] {
        let name = p.name;
        assert!(
            p.stop(Duration::from_secs(20)).success(),
            "{}",
            log_of(logs, name)
        );
    }
    // Rotated with the roles stopped.
    run(&["--config", cfg, "keys", "rotate", "coordinator"]);
    run(&[
        "--config",
        cfg,
        "keys",
        "rotate",
        "worker",
        "--key",
        spool.join("w1/worker.key").to_str().unwrap(),
    ]);

    let (coordinator, worker) = collect("2");
    committed(2);
    for p in [coordinator, worker] {
        let name = p.name;
        assert!(
            p.stop(Duration::from_secs(20)).success(),
            "{}",
            log_of(logs, name)
        );
    }
    assert!(archiver.stop(Duration::from_secs(20)).success());
    router.stop(Duration::from_secs(10));
    assert!(
        log_of(logs, "coordinator-2").contains("worker key rotated"),
        "{}",
        log_of(logs, "coordinator-2")
    );
    assert!(log_of(logs, "worker-2").contains("following the coordinator's key rotation"));
    assert!(log_of(logs, "archiver").contains("following the coordinator's key rotation"));
    assert!(!log_of(logs, "archiver").contains("provenance check"));

    let keys_file = tmp.path().join("coordinator.keys.json");
    std::fs::write(
        &keys_file,
        run(&["--config", cfg, "keys", "show", "coordinator", "--json"]),
    )
    .unwrap();
    let out = verify(&data, &[keys_file.display().to_string()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("2 episodes: 2 verified, 0 failed"), "{text}");
    // Two coordinator keys signed grants, and the old key alone (as a lab that received only
    // it would hold) still reaches the new one through the rotation each episode carries.
    assert_eq!(text.matches("coordinator key ").count(), 2, "{text}");
    let out = verify(&data, &[hex(&old.keys[0].key)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}
