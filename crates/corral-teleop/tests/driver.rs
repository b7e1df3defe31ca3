//! The operator loop against a real system (router, coordinator, worker, archiver in process):
//! a person's keys become recorded actions, releasing them stops motion, a discarded take is
//! recorded again, `next` ends a take, a recording replays step for step.

use corral_dataset::DatasetReader;
use corral_teleop::client::{ClientConfig, Frame, Input, Phase, drive, drive_replay};
use corral_teleop::input::{Mapping, UiCommand};
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::record::EpisodeOutcome;
use corral_wire::teleop_to_worker::ActionPayload;
use tokio::sync::{mpsc, watch};

fn pendulum_only(out: &std::path::Path, target: u32) -> StackOptions {
    let mut options = StackOptions::new(out);
    options.plan = vec![("pendulum-swingup".into(), "pendulum".into(), target, 20.0)];
    options.episodes_per_session = 4;
    options
}

/// Waits until a frame satisfies `pred`.
async fn frame_where(
    frames: &mut watch::Receiver<Frame>,
    what: &str,
    pred: impl Fn(&Frame) -> bool,
) -> Frame {
    within(20, what, frames.wait_for(|f| pred(f)))
        .await
        .unwrap_or_else(|_| panic!("driver stopped before: {what}"))
        .clone()
}

fn key(key: &str, down: bool, id: u64) -> Input {
    Input::Key {
        key: key.into(),
        down,
        id: Some(id),
    }
}

fn torque(payload: Option<&ActionPayload>) -> f64 {
    match payload {
        None => 0.0,
        Some(ActionPayload::JointEfforts(v)) => v[0],
        Some(other) => panic!("pendulum takes efforts, got {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_drive_a_recorded_episode_and_release_stops_motion() {
    let dir = tempfile::tempdir().unwrap();
    let mut stack = LocalStack::start(pendulum_only(dir.path(), 1)).await;
    let mut config = ClientConfig::new("alice", "alice-token", "terminal", stack.client());
    config.episodes = Some(1);
    let (tx, rx) = mpsc::channel(64);
    let (ftx, mut frames) = watch::channel(Frame::default());
    let driver = tokio::spawn(drive(config, Mapping::builtin(), rx, ftx));
    tx.send(Input::ReleaseEvents(true)).await.unwrap();

    let ready = frame_where(&mut frames, "assigned", |f| f.hud.phase == Phase::Ready).await;
    assert_eq!(ready.hud.task_id, "pendulum-swingup");
    assert!(
        !ready.hud.legend.is_empty(),
        "the HUD lists the key bindings"
    );
    tx.send(Input::Command(UiCommand::Start)).await.unwrap();
    frame_where(&mut frames, "episode running", |f| {
        f.hud.phase == Phase::Running && f.hud.step > 2
    })
    .await;
    // Hold "left" (counter-clockwise torque) for a while, then let go.
    tx.send(key("left", true, 1)).await.unwrap();
    let held = frame_where(&mut frames, "key acknowledged", |f| {
        f.acked_input == Some(1)
    })
    .await;
    assert!(held.hud.rtt_ms.is_some(), "round trip measured");
    let held_step = held.hud.step;
    frame_where(&mut frames, "held 20 steps", |f| {
        f.hud.step > held_step + 20
    })
    .await;
    tx.send(key("left", false, 2)).await.unwrap();
    let released = frame_where(&mut frames, "release acknowledged", |f| {
        f.acked_input == Some(2)
    })
    .await;
    let released_step = released.hud.step;
    frame_where(&mut frames, "10 steps after release", |f| {
        f.hud.step > released_step + 10
    })
    .await;
    tx.send(Input::Command(UiCommand::Next)).await.unwrap();
    let report = within(20, "driver ends after its episode", driver)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(report.episodes.len(), 1, "{report:?}");
    assert_ne!(report.episodes[0].1, EpisodeOutcome::Aborted);
    stack.wait_committed(1, 20).await;
    stack.stop().await;

    let reader = DatasetReader::open(dir.path()).unwrap();
    let metas = reader.episodes();
    assert_eq!(metas.len(), 1);
    assert_eq!(metas[0].operator_id, "alice", "tagged with the operator");
    let episode = reader.read_episode(&metas[0].episode_id).unwrap();
    let torques: Vec<f64> = episode
        .steps
        .iter()
        .map(|s| torque(s.action_commanded.as_ref()))
        .collect();
    // While held, the torque ramps up to the limit (2 N·m) counter-clockwise; after the
    // release acknowledgement it is exactly zero (dead-man), never a smoothing tail.
    let max = torques.iter().copied().fold(f64::MIN, f64::max);
    assert!(max > 1.5, "held key reached near full torque: {max}");
    let after: Vec<f64> = torques[(released_step as usize + 1).min(torques.len())..].to_vec();
    assert!(!after.is_empty(), "steps recorded after the release");
    assert!(
        after.iter().all(|t| *t == 0.0),
        "no torque after release: {after:?}"
    );
    assert!(
        torques[..(held_step as usize).saturating_sub(1)]
            .iter()
            .all(|t| *t == 0.0),
        "no torque before the key"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn discard_records_the_take_again_and_quit_leaves() {
    let dir = tempfile::tempdir().unwrap();
    let mut stack = LocalStack::start(pendulum_only(dir.path(), 2)).await;
    let config = ClientConfig::new("bob", "bob-token", "terminal", stack.client());
    let (tx, rx) = mpsc::channel(64);
    let (ftx, mut frames) = watch::channel(Frame::default());
    let driver = tokio::spawn(drive(config, Mapping::builtin(), rx, ftx));

    frame_where(&mut frames, "assigned", |f| f.hud.phase == Phase::Ready).await;
    tx.send(Input::Command(UiCommand::Start)).await.unwrap();
    let first = frame_where(&mut frames, "first take running", |f| {
        f.hud.phase == Phase::Running && f.hud.step > 3
    })
    .await;
    let first_serial = first.serial;
    tx.send(Input::Command(UiCommand::Discard)).await.unwrap();
    // The take is recorded again under the same episode index (a discarded take does not
    // count), so the new take is told apart by the outcome shown and a fresh step count.
    let second = frame_where(&mut frames, "second take running", |f| {
        f.serial > first_serial
            && f.hud.phase == Phase::Running
            && f.hud.last_outcome.as_deref() == Some("discarded")
            && f.hud.step >= 1
    })
    .await;
    assert_eq!(second.hud.episode_id, first.hud.episode_id);
    // Swing a little, so the validation gate sees a moving scene and counts the take.
    tx.send(key("left", true, 1)).await.unwrap();
    let step = second.hud.step;
    frame_where(&mut frames, "second take swinging", |f| {
        f.hud.step > step + 15
    })
    .await;
    tx.send(key("left", false, 2)).await.unwrap();
    tx.send(Input::Command(UiCommand::Next)).await.unwrap();
    frame_where(&mut frames, "second take recorded", |f| {
        f.hud.episodes_recorded == 1
    })
    .await;
    tx.send(Input::Command(UiCommand::Quit)).await.unwrap();
    let report = within(20, "driver quits", driver).await.unwrap().unwrap();
    assert_eq!(report.discarded, 1);
    assert_eq!(report.episodes.len(), 1);
    assert_eq!(report.stop_reason, "quit");
    stack.wait_committed(1, 20).await;
    stack.stop().await;
    let reader = DatasetReader::open(dir.path()).unwrap();
    let ids: Vec<&str> = reader
        .episodes()
        .iter()
        .map(|m| m.episode_id.as_str())
        .collect();
    assert_eq!(
        ids,
        vec![report.episodes[0].0.as_str()],
        "the discarded take is not archived"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_replays_step_for_step() {
    let dir = tempfile::tempdir().unwrap();
    let mut stack = LocalStack::start(pendulum_only(dir.path(), 1)).await;
    // A bang-bang recording: 30 steps one way, 30 the other, then nothing.
    let mut recorded: Vec<ActionPayload> = (0..30)
        .map(|_| ActionPayload::JointEfforts(vec![2.0]))
        .chain((0..30).map(|_| ActionPayload::JointEfforts(vec![-2.0])))
        .collect();
    recorded.push(ActionPayload::JointEfforts(vec![0.0]));
    let config = ClientConfig::new("alice", "alice-token", "replay", stack.client());
    let (_tx, rx) = mpsc::channel(1);
    let (ftx, _frames) = watch::channel(Frame::default());
    let report = within(
        60,
        "replay",
        drive_replay(config, recorded.clone(), 1, rx, ftx),
    )
    .await
    .unwrap();
    assert_eq!(report.episodes.len(), 1);
    stack.wait_committed(1, 20).await;
    stack.stop().await;
    let reader = DatasetReader::open(dir.path()).unwrap();
    let id = &reader.episodes()[0].episode_id;
    let episode = reader.read_episode(id).unwrap();
    for (k, step) in episode.steps.iter().enumerate() {
        let want = recorded.get(k).unwrap_or(&recorded[recorded.len() - 1]);
        assert_eq!(step.action_commanded.as_ref(), Some(want), "step {k}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_for_another_robot_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let stack = LocalStack::start(pendulum_only(dir.path(), 1)).await;
    let config = ClientConfig::new("alice", "alice-token", "replay", stack.client());
    let (_tx, rx) = mpsc::channel(1);
    let (ftx, _frames) = watch::channel(Frame::default());
    let wrong = vec![ActionPayload::Discrete(1); 10];
    let err = within(
        30,
        "replay refused",
        drive_replay(config, wrong, 1, rx, ftx),
    )
    .await
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("Discrete") && err.contains("JointEfforts"),
        "names both spaces: {err}"
    );
    stack.stop().await;
}
