//! Faults with every role in its own process: a worker killed with SIGKILL mid-run, and the
//! coordinator killed with SIGKILL and restarted on its SQLite state. Both prove the same
//! promise: the plan still completes, and no episode is counted twice or lost from the counts —
//! the coordinator's per-task counts equal what the dataset holds.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::multiprocess::{BIN, Proc, log_of};

struct Setup {
    _tmp: tempfile::TempDir,
    dir: std::path::PathBuf,
    endpoint: String,
    config: String,
    data: String,
}

fn setup() -> Setup {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_path_buf();
    let endpoint = corral_bus::free_tcp_endpoint().unwrap();
    std::fs::write(
        dir.join("plan.toml"),
        r#"
count = "successes"
[[task]]
task_id = "pendulum-swingup"
embodiment = "pendulum"
target = 4
min_operators = 2
max_share = 0.5
control_rate_hz = 20.0
[[task]]
task_id = "cartpole-balance"
embodiment = "cartpole"
target = 4
min_operators = 2
max_share = 0.5
control_rate_hz = 50.0
"#,
    )
    .unwrap();
    let mut ops = String::new();
    for i in 1..=4 {
        ops.push_str(&format!("[[coordinator.operators]]\nid = \"op{i}\"\ntoken = \"secret-{i}\"\nproficiency = \"better\"\n\n"));
    }
    std::fs::write(
        dir.join("corral.toml"),
        format!(
            "[bus]\nmode = \"client\"\nconnect = [\"{endpoint}\"]\n\n[coordinator]\nepisodes_per_session = 2\nplan_file = \"plan.toml\"\nstate_path = \"coordinator.sqlite\"\n\n{ops}"
        ),
    )
    .unwrap();
    let config = dir.join("corral.toml").to_str().unwrap().to_string();
    let data = dir.join("dataset").to_str().unwrap().to_string();
    Setup {
        _tmp: tmp,
        dir,
        endpoint,
        config,
        data,
    }
}

fn kill9(p: &Proc) {
    let pid = p.pid().to_string();
    assert!(
        Command::new("kill")
            .args(["-KILL", &pid])
            .status()
            .unwrap()
            .success()
    );
}

fn bots(s: &Setup) -> Vec<Proc> {
    const NAMES: [&str; 4] = ["op1", "op2", "op3", "op4"];
    (1..=4usize)
        .map(|i| {
            let token = format!("secret-{i}");
            Proc::start(
                NAMES[i - 1],
                &[
                    "--config",
                    &s.config,
                    "teleop",
                    "--bot",
                    "--operator",
                    NAMES[i - 1],
                    "--token",
                    &token,
                ],
                &s.dir,
            )
        })
        .collect()
}

fn wait_bots(s: &Setup, bots: &mut [Proc]) {
    for b in bots.iter_mut() {
        let name = b.name;
        let status = b.wait(Duration::from_secs(240));
        assert!(status.success(), "{name} failed:\n{}", log_of(&s.dir, name));
    }
}

/// The coordinator's counts (via `corral status --json`) against the dataset's.
fn check_counts(s: &Setup) {
    let out = Command::new(BIN)
        .args([
            "--config",
            &s.config,
            "status",
            "--json",
            "--dataset",
            &s.data,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        status["plan_complete"],
        serde_json::Value::Bool(true),
        "{status:#}"
    );
    let reader = corral_dataset::DatasetReader::open(Path::new(&s.data)).unwrap();
    let mut successes: BTreeMap<String, u64> = BTreeMap::new();
    let mut committed: BTreeMap<String, u64> = BTreeMap::new();
    // The coordinator counts only what passed the gate: an episode committed in quarantine (on a
    // loaded machine, a cart-pole episode that fell below 90 % of its control rate) is stored but
    // never counted, so it is left out here too.
    for entry in reader.entries() {
        if !matches!(entry.validation, corral_dataset::Validation::Passed) {
            continue;
        }
        let m = entry.meta;
        *committed.entry(m.task_id.clone()).or_default() += 1;
        if m.success {
            *successes.entry(m.task_id.clone()).or_default() += 1;
        }
    }
    for row in status["plan"].as_array().unwrap() {
        let task = row["task_id"].as_str().unwrap();
        assert_eq!(
            row["successes"].as_u64(),
            successes.get(task).copied().or(Some(0)),
            "successes of {task}: {status:#}"
        );
        assert_eq!(
            row["committed"].as_u64(),
            committed.get(task).copied().or(Some(0)),
            "committed of {task}: {status:#}"
        );
        assert!(row["successes"].as_u64().unwrap() >= row["target"].as_u64().unwrap());
    }
    // `--dataset` adds each operator's quality: the audit's own score, for every operator.
    let audit = Command::new(BIN)
        .args(["--config", &s.config, "dataset", "audit", "--json", &s.data])
        .output()
        .unwrap();
    assert!(
        audit.status.success(),
        "{}",
        String::from_utf8_lossy(&audit.stderr)
    );
    let audit: serde_json::Value = serde_json::from_slice(&audit.stdout).unwrap();
    let quality = status["operator_quality"]["operators"].as_array().unwrap();
    let audited = audit["operators"].as_array().unwrap();
    assert_eq!(quality.len(), audited.len(), "{status:#}");
    for (q, a) in quality.iter().zip(audited) {
        assert_eq!(q["operator_id"], a["operator_id"]);
        assert_eq!(q["episodes"], a["episodes"]);
        assert_eq!(q["quality_score"], a["quality_score"], "{q}");
    }
    assert!(
        quality.iter().any(|q| q["quality_score"].is_number()),
        "no operator scored: {status:#}"
    );
}

/// Waits until the archiver logged `n` commits.
fn wait_commits(s: &Setup, n: usize, secs: u64) {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while log_of(&s.dir, "archiver").matches(" committed").count() < n {
        assert!(
            Instant::now() < deadline,
            "archiver log:\n{}",
            log_of(&s.dir, "archiver")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_worker_killed_mid_run_loses_no_count_and_the_plan_completes() {
    let s = setup();
    let router = Proc::start("router", &["router", "--listen", &s.endpoint], &s.dir);
    let archiver = Proc::start(
        "archiver",
        &["--config", &s.config, "archiver", "--out", &s.data],
        &s.dir,
    );
    let coordinator = Proc::start(
        "coordinator",
        &["--config", &s.config, "coordinator"],
        &s.dir,
    );
    let workers: Vec<Proc> = ["w1", "w2", "w3"]
        .iter()
        .map(|id| {
            Proc::start(
                id,
                &[
                    "--config",
                    &s.config,
                    "worker",
                    "--id",
                    id,
                    "--capacity",
                    "2",
                ],
                &s.dir,
            )
        })
        .collect();
    let mut bots = bots(&s);
    // Kill a worker with episodes running on it: after the first commits, while cart-pole
    // episodes (10 s each in real time) are still going.
    wait_commits(&s, 1, 120);
    let victim = workers
        .iter()
        .find(|w| log_of(&s.dir, w.name).contains("session open"))
        .unwrap();
    kill9(victim);
    wait_bots(&s, &mut bots);
    let clog = log_of(&s.dir, "coordinator");
    assert!(clog.contains("worker left with sessions open"), "{clog}");
    assert!(clog.contains("session reassigned"), "{clog}");
    // At least one operator followed its session to another worker.
    let moved =
        (1..=4).any(|i| log_of(&s.dir, ["op1", "op2", "op3", "op4"][i - 1]).contains("reassigned"));
    assert!(moved, "no operator log shows a reassignment");
    for w in workers {
        let _ = w.stop(Duration::from_secs(20));
    }
    check_counts(&s);
    let _ = coordinator.stop(Duration::from_secs(20));
    assert!(archiver.stop(Duration::from_secs(20)).success());
    router.stop(Duration::from_secs(10));
}

#[test]
fn a_coordinator_killed_and_restarted_resumes_with_exact_counts() {
    let s = setup();
    let router = Proc::start("router", &["router", "--listen", &s.endpoint], &s.dir);
    let archiver = Proc::start(
        "archiver",
        &["--config", &s.config, "archiver", "--out", &s.data],
        &s.dir,
    );
    let coordinator = Proc::start(
        "coordinator",
        &["--config", &s.config, "coordinator"],
        &s.dir,
    );
    let workers: Vec<Proc> = ["w1", "w2"]
        .iter()
        .map(|id| {
            Proc::start(
                id,
                &[
                    "--config",
                    &s.config,
                    "worker",
                    "--id",
                    id,
                    "--capacity",
                    "4",
                ],
                &s.dir,
            )
        })
        .collect();
    let mut bots = bots(&s);
    wait_commits(&s, 2, 120);
    kill9(&coordinator);
    drop(coordinator);
    std::thread::sleep(Duration::from_millis(500));
    let coordinator = Proc::start(
        "coordinator",
        &["--config", &s.config, "coordinator"],
        &s.dir,
    );
    wait_bots(&s, &mut bots);
    for w in workers {
        let _ = w.stop(Duration::from_secs(20));
    }
    check_counts(&s);
    let _ = coordinator.stop(Duration::from_secs(20));
    assert!(archiver.stop(Duration::from_secs(20)).success());
    router.stop(Duration::from_secs(10));
}
