//! The Python client (`clients/python/corral_client.py`, on PyPI's `eclipse-zenoh` and `blake3`
//! and the byte layout of `docs/protocol.md`) against a real system: coordinator, worker and
//! archiver on a loopback router. It exists so the protocol stays speakable from Python, where
//! most robot-learning users live: the client joins with an operator's token, takes the session's
//! capability from its `JoinReply`, MACs every action and control with it, drives the assigned
//! pendulum episode with its scripted policy, and the episode must then be in the archive,
//! tagged with that operator. A worker drops anything whose MAC or sequence number is wrong, so
//! a recorded episode whose every step carries one of the client's actions shows the client's
//! MACs and counters right. A second run (a new process, so a new session) ends its episode
//! early with `EndEpisode`.
//!
//! Skipped (with the reason printed) when `python3` cannot `import zenoh, blake3`, unless
//! `CORRAL_REQUIRE_PYTHON` is set (as `.ci/run` does), where that is a failure.

use std::path::Path;
use std::process::Stdio;

use corral_dataset::DatasetReader;
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::record::EpisodeOutcome;

/// Whether `python3` with the `zenoh` and `blake3` modules is available; panics instead under
/// `CORRAL_REQUIRE_PYTHON`.
fn python_zenoh() -> bool {
    let have = std::process::Command::new("python3")
        .args(["-c", "import zenoh, blake3"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("CORRAL_REQUIRE_PYTHON").is_none(),
            "CORRAL_REQUIRE_PYTHON is set but python3 with the `zenoh` and `blake3` modules \
             (PyPI eclipse-zenoh, blake3) is missing"
        );
        eprintln!(
            "skipped the Python client test: python3 cannot import zenoh and blake3 \
             (pip install eclipse-zenoh==1.10.2 blake3)"
        );
    }
    have
}

/// Runs the client to completion; returns its output, failing the test if it fails.
async fn run_client(endpoint: &str, extra: &[&str]) -> String {
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../clients/python/corral_client.py");
    let mut cmd = tokio::process::Command::new("python3");
    cmd.arg(script)
        .args(["--connect", endpoint])
        .args(["--operator", "alice", "--token", "alice-token"])
        .args(extra)
        .stdin(Stdio::null())
        .kill_on_drop(true);
    let out = within(120, "the Python client", cmd.output())
        .await
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the Python client failed:\n{text}");
    println!("{}", text.trim());
    text
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_client_records_a_tagged_episode() {
    if !python_zenoh() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let mut opts = StackOptions::new(tmp.path());
    opts.plan.truncate(1); // pendulum only: one continuous torque in [-2, 2]
    opts.plan[0].2 = 2;
    let mut stack = LocalStack::start(opts).await;

    let first = run_client(&stack.endpoint, &["--episodes", "1"]).await;
    assert!(first.contains("task pendulum-swingup"), "{first}");
    assert!(first.contains("1 episodes recorded as alice"), "{first}");
    // The second take is ended by the client after 30 steps, unless the pendulum (its start is
    // drawn from the session's seed) reaches the top and ends the episode itself before that.
    let second = run_client(&stack.endpoint, &["--episodes", "1", "--max-steps", "30"]).await;
    let early_success = second
        .split("Success after ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse::<u32>().ok())
        .filter(|&n| n < 30);
    assert!(
        second.contains("Failure after 30 steps") || early_success.is_some(),
        "{second}"
    );

    stack.wait_committed(2, 30).await;
    let report = within(30, "stack stop", stack.stop()).await;
    assert_eq!(report.archiver.committed, 2);
    assert_eq!(report.progress.per_operator.get("alice"), Some(&2));
    // The client clips to the bounds itself, and numbers its actions in order.
    assert_eq!(report.workers[0].actions_clipped, 0);

    let reader = DatasetReader::open(tmp.path()).unwrap();
    let episodes = reader.episodes();
    assert_eq!(episodes.len(), 2);
    let printed = |meta: &corral_wire::record::EpisodeMeta, text: &str| {
        text.contains(&format!("episode {} ", meta.episode_id))
    };
    for meta in episodes {
        assert_eq!(meta.operator_id, "alice", "tagged from the registry");
        assert_eq!(meta.proficiency, "better");
        assert_eq!(meta.task_id, "pendulum-swingup");
        assert!(
            printed(meta, &first) != printed(meta, &second),
            "one run reported {}:\n{first}\n{second}",
            meta.episode_id
        );
        let record = reader.read_episode(&meta.episode_id).unwrap();
        assert_eq!(record.steps.len(), meta.length as usize);
        // Lockstep: every step but the first answers one of the client's actions, in order.
        let seqs: Vec<u64> = record.steps.iter().filter_map(|s| s.action_seq).collect();
        assert_eq!(seqs.len(), record.steps.len(), "every step has an action");
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
        let torques: Vec<f64> = record
            .steps
            .iter()
            .flat_map(|s| s.action_executed.iter().copied())
            .collect();
        assert!(
            torques.iter().all(|u| u.abs() <= 2.0) && torques.iter().any(|u| u.abs() > 0.1),
            "the policy drives the pendulum within its bounds: {torques:?}"
        );
    }
    let (ended, natural): (Vec<_>, Vec<_>) = episodes.iter().partition(|m| printed(m, &second));
    let (natural, ended) = (natural[0], ended[0]);
    assert_ne!(natural.outcome, EpisodeOutcome::Aborted);
    match early_success {
        Some(steps) => {
            assert_eq!(ended.outcome, EpisodeOutcome::Success);
            assert_eq!(ended.length, steps);
        }
        None => {
            assert_eq!(ended.outcome, EpisodeOutcome::Failure);
            assert_eq!(ended.length, 30);
        }
    }
}
