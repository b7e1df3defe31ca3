//! `corral replay` against real collections: every episode a worker recorded — in lockstep and
//! in real time, driven by operators of different profiles — re-simulates bit for bit from its
//! recorded environment config, seed and commanded actions; and an episode whose recorded
//! action was changed does not.
//!
//! Why: the dataset promises that its steps are what the simulator did with those commands.
//! This is the test that the worker records everything it applies (the latest accepted action
//! on every tick, the neutral action before the first) and builds every episode's world from
//! what it records.

use std::path::Path;
use std::process::Command;

use corral_bot::{BotConfig, OperatorProfile, Proficiency, Style, run_bot};
use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions};
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::teleop_to_worker::ActionPayload;

use crate::multiprocess::BIN;

/// Runs `corral replay` on one episode; returns (exit success, the JSON report).
fn replay(dataset: &Path, episode: &str) -> (bool, serde_json::Value) {
    let out = Command::new(BIN)
        .args(["replay", episode, "--json", "--dataset"])
        .arg(dataset)
        .output()
        .unwrap();
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "replay {episode}: {e}\nstdout: {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.success(), report)
}

/// Replays every episode of `dir` and asserts each is bit for bit; returns how many.
fn assert_all_replay_exactly(dir: &Path) -> usize {
    let reader = DatasetReader::open(dir).unwrap();
    for meta in reader.episodes() {
        assert!(
            !meta.env_config.is_empty(),
            "{} has no env_config",
            meta.episode_id
        );
        let (ok, report) = replay(dir, &meta.episode_id);
        assert!(ok, "{}: {report:#}", meta.episode_id);
        assert_eq!(report["max_divergence"], 0.0, "{report:#}");
        assert_eq!(
            report["steps_compared"],
            u64::from(meta.length),
            "{report:#}"
        );
    }
    reader.episodes().len()
}

fn bot(stack: &LocalStack, id: &str, profile: OperatorProfile, episodes: u32) -> BotConfig {
    let mut cfg = BotConfig::new(id, &format!("{id}-token"), stack.client());
    cfg.profile = profile;
    cfg.episodes = Some(episodes);
    cfg.seed = 11;
    cfg
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_lockstep_episode_replays_bit_for_bit_and_a_tampered_one_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let mut stack = LocalStack::start(StackOptions::new(&data)).await;
    let alice = bot(
        &stack,
        "alice",
        OperatorProfile {
            style: Style::Aggressive,
            proficiency: Proficiency::Okay,
            reaction_delay: 1,
            recovery: false,
        },
        2,
    );
    let bob = bot(
        &stack,
        "bob",
        OperatorProfile {
            style: Style::Gentle,
            proficiency: Proficiency::Worse,
            reaction_delay: 0,
            recovery: true,
        },
        2,
    );
    let (a, b) = within(180, "two bots", async {
        tokio::join!(
            run_bot(alice, std::future::pending()),
            run_bot(bob, std::future::pending())
        )
    })
    .await;
    assert_eq!(a.unwrap().episodes.len(), 2);
    assert_eq!(b.unwrap().episodes.len(), 2);
    stack.wait_committed(4, 60).await;
    within(60, "stack stop", stack.stop()).await;
    assert_eq!(assert_all_replay_exactly(&data), 4);

    // Tamper with one recorded action of a pendulum episode and write it to a new dataset.
    let reader = DatasetReader::open(&data).unwrap();
    let meta = reader
        .episodes()
        .iter()
        .find(|m| m.task_id == "pendulum-swingup" && m.length > 10)
        .expect("a pendulum episode of more than 10 steps")
        .clone();
    let mut record = reader.read_episode(&meta.episode_id).unwrap();
    let k = 5;
    let was = record.steps[k].action_executed[0];
    record.steps[k].action_commanded = Some(ActionPayload::JointEfforts(vec![if was > 0.0 {
        -2.0
    } else {
        2.0
    }]));
    let tampered = tmp.path().join("tampered");
    let mut writer = DatasetWriter::create_or_open(&tampered, WriterOptions::default()).unwrap();
    writer.commit(&record).unwrap();
    writer.finish().unwrap();
    let (ok, report) = replay(&tampered, &meta.episode_id);
    assert!(!ok, "a tampered episode must fail replay: {report:#}");
    assert_eq!(report["ok"], false);
    // Infinite divergences are written as null; finite ones must be positive.
    assert!(
        report["max_divergence"].is_null() || report["max_divergence"].as_f64().unwrap() > 0.0,
        "{report:#}"
    );
    // It drifts exactly where the action was changed.
    assert_eq!(report["first"]["step"], k as u64, "{report:#}");
    assert_eq!(report["first"]["field"], "action_executed[0]", "{report:#}");
}

/// In real time the worker applies the latest accepted action on every tick (the same one on
/// several ticks when the operator is slower than the clock, none before the first); replay
/// must reproduce that from the recording alone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_real_time_episode_replays_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let mut opts = StackOptions::new(&data);
    opts.lockstep = false;
    opts.plan.truncate(1); // the pendulum: about 3 s of real time per episode
    opts.plan[0].2 = 1;
    opts.operators.truncate(1);
    let mut stack = LocalStack::start(opts).await;
    let alice = bot(
        &stack,
        "alice",
        OperatorProfile {
            reaction_delay: 2,
            ..OperatorProfile::expert()
        },
        1,
    );
    let report = within(
        60,
        "one real-time episode",
        run_bot(alice, std::future::pending()),
    )
    .await
    .unwrap();
    assert_eq!(report.episodes.len(), 1);
    stack.wait_committed(1, 30).await;
    within(60, "stack stop", stack.stop()).await;
    let reader = DatasetReader::open(&data).unwrap();
    let meta = &reader.episodes()[0];
    assert!(!meta.lockstep);
    let record = reader.read_episode(&meta.episode_id).unwrap();
    assert!(record.steps.iter().any(|s| s.action_commanded.is_some()));
    assert_eq!(assert_all_replay_exactly(&data), 1);
}
