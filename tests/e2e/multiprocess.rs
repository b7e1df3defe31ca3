//! Proves the spine end to end with every role in its own `corral` process, as users run them
//! on several machines: router, coordinator (from a config file), worker, archiver and two
//! scripted operators, all on loopback with an ephemeral port, driving in real time. The
//! dataset is then read back and checked step by step, and every episode must name the
//! operator the coordinator assigned it to.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::checks::{Expect, check_dataset};

pub(crate) const BIN: &str = env!("CARGO_BIN_EXE_corral");

/// A child process that is killed if the test fails before stopping it.
pub(crate) struct Proc {
    pub(crate) name: &'static str,
    child: Child,
}

impl Proc {
    pub(crate) fn start(name: &'static str, args: &[&str], log_dir: &Path) -> Proc {
        let log = std::fs::File::create(log_dir.join(format!("{name}.log"))).unwrap();
        let child = Command::new(BIN)
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        Proc { name, child }
    }

    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGTERM, then wait for a clean exit.
    pub(crate) fn stop(mut self, within: Duration) -> std::process::ExitStatus {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        self.wait(within)
    }

    pub(crate) fn wait(&mut self, within: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + within;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit within {within:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub(crate) fn log_of(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap_or_default()
}

#[test]
fn two_operators_two_episodes_each_in_separate_processes() {
    let tmp = tempfile::tempdir().unwrap();
    let logs = tmp.path();
    let data = tmp.path().join("dataset");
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
episodes_per_session = 2

[[coordinator.operators]]
id = "alice"
token = "alice-secret"
proficiency = "better"

[[coordinator.operators]]
id = "bob"
token = "bob-secret"
proficiency = "okay"

[[coordinator.plan.tasks]]
task_id = "pendulum-swingup"
embodiment = "pendulum"
target_episodes = 2
control_rate_hz = 20.0

[[coordinator.plan.tasks]]
task_id = "cartpole-balance"
embodiment = "cartpole"
target_episodes = 2
control_rate_hz = 50.0
"#
        ),
    )
    .unwrap();
    let cfg = config.to_str().unwrap();
    let data_s = data.to_str().unwrap();

    let router = Proc::start("router", &["router", "--listen", &endpoint], logs);
    let archiver = Proc::start(
        "archiver",
        &["--config", cfg, "archiver", "--out", data_s],
        logs,
    );
    let coordinator = Proc::start("coordinator", &["--config", cfg, "coordinator"], logs);
    let worker = Proc::start(
        "worker",
        &["--config", cfg, "worker", "--id", "w1", "--capacity", "2"],
        logs,
    );
    let mut alice = Proc::start(
        "alice",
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
            "2",
        ],
        logs,
    );
    let mut bob = Proc::start(
        "bob",
        &[
            "--config",
            cfg,
            "teleop",
            "--bot",
            "--operator",
            "bob",
            "--token",
            "bob-secret",
            "--episodes",
            "2",
            "--skill",
            "0.8",
        ],
        logs,
    );
    for (bot, name) in [(&mut alice, "alice"), (&mut bob, "bob")] {
        let status = bot.wait(Duration::from_secs(120));
        assert!(status.success(), "{name} failed:\n{}", log_of(logs, name));
    }
    // The operators are done; the last episodes may still be on their way to the archiver.
    // Wait until the archiver logged all four commits, then stop everything cleanly.
    let deadline = Instant::now() + Duration::from_secs(30);
    while log_of(logs, "archiver").matches("committed").count() < 4 {
        assert!(
            Instant::now() < deadline,
            "archiver log:\n{}",
            log_of(logs, "archiver")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    for p in [coordinator, worker] {
        let name = p.name;
        assert!(
            p.stop(Duration::from_secs(20)).success(),
            "{name}:\n{}",
            log_of(logs, name)
        );
    }
    assert!(
        archiver.stop(Duration::from_secs(20)).success(),
        "{}",
        log_of(logs, "archiver")
    );
    router.stop(Duration::from_secs(10));

    check_dataset(
        &data,
        &Expect {
            operators: &[("alice", "better", 2), ("bob", "okay", 2)],
            workers: &["w1"],
        },
    );
    // `corral dataset info` reads the same dataset.
    let out = Command::new(BIN)
        .args(["dataset", "info", data_s])
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("alice") && text.contains("bob"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("episodes") && l.trim_end().ends_with('4')),
        "{text}"
    );
}

#[test]
fn an_archiver_that_cannot_write_says_why_and_exits_non_zero() {
    let tmp = tempfile::tempdir().unwrap();
    // A regular file where the dataset directory should be.
    let blocker = tmp.path().join("not-a-dir");
    std::fs::write(&blocker, b"x").unwrap();
    let out = Command::new(BIN)
        .args([
            "archiver",
            "--out",
            blocker.join("data").to_str().unwrap(),
            "--connect",
            "tcp/127.0.0.1:9",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("error:") && err.contains("not-a-dir"), "{err}");
}

#[test]
fn corral_up_collects_tagged_episodes_on_its_embedded_default() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let out = Command::new(BIN)
        .args([
            "up",
            "--operators",
            "2",
            "--episodes",
            "2",
            "--lockstep",
            "--out",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("op1: 2 episodes") && stdout.contains("op2: 2 episodes"),
        "{stdout}"
    );
    check_dataset(
        &data,
        &Expect {
            operators: &[("op1", "better", 2), ("op2", "okay", 2)],
            workers: &["worker-1", "worker-2"],
        },
    );
}
