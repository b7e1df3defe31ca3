//! The terminal and replay clients end to end, as people and scripts run them.
//!
//! - `a_person_at_the_terminal_records_a_tagged_episode`: the real `corral teleop` binary runs in
//!   a tmux pane of 120 × 40 (a pseudo-terminal, exactly what an SSH session gives), against an
//!   in-process system. The test types as an operator would — start, motion keys, next, quit —
//!   reads the screen back with `tmux capture-pane`, and asserts the HUD shows the assignment's
//!   instruction and the episode; then that the dataset holds that episode, tagged with that
//!   operator, with the torques the keys commanded. Why: the terminal client is code no unit
//!   test drives through a real terminal (raw mode, alternate screen, key events, teardown).
//!   Skipped with a reason when tmux is missing, unless `CORRAL_REQUIRE_TMUX=1` (CI).
//! - `a_recorded_episode_replays_through_the_operator_protocol`: a scripted operator records
//!   an episode, `corral teleop --replay` streams its commands as another operator, and a new
//!   episode with as many steps is archived under the replaying operator. Why: replay is how
//!   demos and load tests drive the system without a person, so it must speak the protocol
//!   exactly as a client does.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use corral_bot::{BotConfig, OperatorProfile, Proficiency, Style, run_bot};
use corral_dataset::DatasetReader;
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::record::EpisodeOutcome;
use corral_wire::teleop_to_worker::ActionPayload;

use crate::multiprocess::BIN;

/// One pendulum line (so the assignment, its instruction and keys are known), lockstep.
fn pendulum_stack(data: &Path, target: u32) -> StackOptions {
    let mut options = StackOptions::new(data);
    options.plan = vec![("pendulum-swingup".into(), "pendulum".into(), target, 20.0)];
    options
}

/// A tmux server of our own (its own socket), killed when dropped.
struct Tmux {
    socket: String,
}

impl Tmux {
    /// `None` (with the reason printed) when tmux is not installed and not required.
    fn start(command: &str) -> Option<Tmux> {
        let available = Command::new("tmux")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success());
        if !available {
            assert!(
                std::env::var("CORRAL_REQUIRE_TMUX").as_deref() != Ok("1"),
                "CORRAL_REQUIRE_TMUX=1 but tmux is not installed"
            );
            println!("skipped: tmux is not installed (set CORRAL_REQUIRE_TMUX=1 to fail instead)");
            return None;
        }
        let tmux = Tmux {
            socket: format!("corral-e2e-{}", std::process::id()),
        };
        let status = Command::new("tmux")
            .args(["-L", &tmux.socket, "-f", "/dev/null", "new-session", "-d"])
            .args(["-x", "120", "-y", "40", "-s", "teleop", command])
            .status()
            .unwrap();
        assert!(status.success(), "tmux new-session failed");
        Some(tmux)
    }

    fn keys(&self, keys: &[&str]) {
        let status = Command::new("tmux")
            .args(["-L", &self.socket, "send-keys", "-t", "teleop"])
            .args(keys)
            .status()
            .unwrap();
        assert!(status.success(), "tmux send-keys {keys:?}");
    }

    fn pane(&self) -> String {
        let out = Command::new("tmux")
            .args(["-L", &self.socket, "capture-pane", "-p", "-t", "teleop"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Waits until the pane satisfies `ok`; panics with the pane and the client's log.
    async fn wait(&self, what: &str, secs: u64, log: &Path, ok: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + Duration::from_secs(secs);
        loop {
            let pane = self.pane();
            if ok(&pane) {
                return pane;
            }
            assert!(
                Instant::now() < deadline,
                "timed out after {secs} s waiting for {what}; pane:\n{pane}\nlog:\n{}",
                std::fs::read_to_string(log).unwrap_or_default()
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = Command::new("tmux")
            .args(["-L", &self.socket, "kill-server"])
            .status();
    }
}

/// The step counter the HUD shows (`step N`).
fn hud_step(pane: &str) -> Option<u32> {
    // " step " (not the "lockstep" label).
    let at = pane.find(" step ")?;
    pane[at + 6..]
        .split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

/// The episode id the HUD shows (`{session}-e{index:03}`).
fn hud_episode(pane: &str) -> Option<String> {
    pane.split(|c: char| c.is_whitespace() || c == '│')
        .find(|w| w.len() > 5 && w.rsplit_once("-e").is_some_and(|(_, n)| n.len() == 3))
        .map(str::to_owned)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_person_at_the_terminal_records_a_tagged_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let log = tmp.path().join("teleop.log");
    let mut stack = LocalStack::start(pendulum_stack(&data, 1)).await;
    let command = format!(
        "RUST_LOG=info '{BIN}' teleop --operator alice --token alice-token --connect '{}' \
         --log '{}'; echo EXIT=$?; sleep 600",
        stack.endpoint,
        log.display()
    );
    let Some(tmux) = Tmux::start(&command) else {
        stack.stop().await;
        return;
    };

    let pane = tmux
        .wait("the assignment on the HUD", 60, &log, |p| {
            p.contains("READY") && p.contains("pendulum-swingup")
        })
        .await;
    assert!(pane.contains("corral · alice"), "{pane}");
    assert!(pane.contains("swing the pendulum up"), "{pane}");
    assert!(pane.contains("counter-clockwise"), "key legend:\n{pane}");

    tmux.keys(&["Enter"]); // start
    tmux.wait("the episode running", 30, &log, |p| p.contains("RECORDING"))
        .await;
    // Motion: counter-clockwise torque, tapped (tmux reports no releases: the hold timeout
    // is the dead-man), then clockwise.
    for key in ["a", "a", "a"] {
        tmux.keys(&[key]);
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    // Let the hold window of `a` (0.55 s after the last press) run out, or `a` and `d`
    // would be held together and cancel.
    tokio::time::sleep(Duration::from_millis(800)).await;
    for key in ["d", "d"] {
        tmux.keys(&[key]);
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    let pane = tmux
        .wait("some steps", 30, &log, |p| {
            hud_step(p).is_some_and(|s| s >= 20)
        })
        .await;
    let episode = hud_episode(&pane).unwrap_or_else(|| panic!("no episode id on\n{pane}"));
    assert!(pane.contains("time 00:0"), "episode timer:\n{pane}");
    tmux.keys(&["n"]); // next: end the take now
    // The HUD counts it; with the plan complete the client may already have left and
    // printed its summary.
    tmux.wait("the episode recorded", 30, &log, |p| {
        p.contains("1 recorded") || p.contains("1 episodes recorded")
    })
    .await;
    tmux.keys(&["q"]);
    let pane = tmux
        .wait("the client to exit", 30, &log, |p| p.contains("EXIT="))
        .await;
    assert!(pane.contains("EXIT=0"), "{pane}");
    assert!(pane.contains("alice: 1 episodes recorded"), "{pane}");
    // The alternate screen is gone: the summary is on the normal screen, the HUD is not.
    assert!(!pane.contains("RECORDING"), "{pane}");

    stack.wait_committed(1, 30).await;
    within(60, "stack shutdown", stack.stop()).await;
    let reader = DatasetReader::open(&data).unwrap();
    let meta = reader
        .episodes()
        .iter()
        .find(|m| m.episode_id == episode)
        .unwrap_or_else(|| panic!("{episode} not archived: {:?}", reader.episodes()));
    assert_eq!(meta.operator_id, "alice");
    assert_eq!(meta.task_id, "pendulum-swingup");
    assert!(meta.length >= 20, "{} steps", meta.length);
    // The keys reached the robot: both torque directions were commanded. (`d` comes after the
    // hold window of the tapped `a` has run out: a terminal without key releases must not keep
    // a tapped key held.)
    let record = reader.read_episode(&episode).unwrap();
    let efforts: Vec<f64> = record
        .steps
        .iter()
        .filter_map(|s| match &s.action_commanded {
            Some(ActionPayload::JointEfforts(u)) => u.first().copied(),
            _ => None,
        })
        .collect();
    let t0 = record.steps.first().map_or(0, |s| s.times.worker_wall_ns);
    let timeline: Vec<(u64, Option<u64>)> = record
        .steps
        .iter()
        .map(|s| ((s.times.worker_wall_ns - t0) / 1_000_000, s.action_seq))
        .collect();
    assert!(efforts.iter().any(|&u| u > 0.5), "{efforts:?} {timeline:?}");
    assert!(
        efforts.iter().any(|&u| u < -0.5),
        "{efforts:?} {timeline:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_episode_replays_through_the_operator_protocol() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let mut stack = LocalStack::start(pendulum_stack(&data, 3)).await;
    // A slow, clumsy operator: its swing-ups mostly fail, so its episodes run to the step
    // limit, and the replay (in a world with another seed) runs as long.
    let mut bot = BotConfig::new("alice", "alice-token", stack.client());
    bot.profile = OperatorProfile {
        style: Style::Gentle,
        proficiency: Proficiency::Worse,
        reaction_delay: 25,
        recovery: false,
    };
    bot.episodes = Some(2);
    let recorded = within(120, "the bot", run_bot(bot, std::future::pending()))
        .await
        .unwrap();
    assert_eq!(recorded.episodes.len(), 2, "{recorded:?}");
    let source = recorded
        .episodes
        .iter()
        .find(|e| e.outcome == EpisodeOutcome::Truncated)
        .unwrap_or(&recorded.episodes[0])
        .clone();
    stack.wait_committed(2, 30).await;

    let out = tokio::process::Command::new(BIN)
        .args(["teleop", "--replay", &source.episode_id, "--dataset"])
        .arg(&data)
        .args(["--operator", "bob", "--token", "bob-token"])
        .args(["--connect", &stack.endpoint])
        .output();
    let out = within(120, "corral teleop --replay", out).await.unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(
        stdout.contains(&format!(
            "replayed {} as bob: 1 episodes",
            source.episode_id
        )),
        "{stdout}"
    );
    assert!(!stderr.contains("warning: assigned"), "same task: {stderr}");

    stack.wait_committed(3, 30).await;
    within(60, "stack shutdown", stack.stop()).await;
    let reader = DatasetReader::open(&data).unwrap();
    let original = reader
        .episodes()
        .iter()
        .find(|m| m.episode_id == source.episode_id)
        .unwrap();
    let replayed: Vec<_> = reader
        .episodes()
        .iter()
        .filter(|m| m.operator_id == "bob")
        .collect();
    assert_eq!(replayed.len(), 1, "{:?}", reader.episodes());
    let replayed = replayed[0];
    assert_eq!(replayed.task_id, original.task_id);
    // Same commands, same count of steps — unless the new world (another seed) let the task
    // succeed, which ends an episode early, or the recording itself ended by success.
    if !replayed.success && !original.success {
        assert_eq!(replayed.length, original.length, "{replayed:?}");
    } else {
        println!(
            "replay {} steps ({:?}), recording {} steps ({:?}): a success ended one early",
            replayed.length, replayed.outcome, original.length, original.outcome
        );
        assert!(replayed.length > 0);
    }
    // Step k of the replay applied the recording's action k.
    let a = reader.read_episode(&original.episode_id).unwrap();
    let b = reader.read_episode(&replayed.episode_id).unwrap();
    let n = a.steps.len().min(b.steps.len());
    for k in 0..n {
        assert_eq!(
            b.steps[k].action_commanded, a.steps[k].action_commanded,
            "step {k}"
        );
    }
}
