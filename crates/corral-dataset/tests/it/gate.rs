//! The validation gate: one test per defect, each on an otherwise clean episode, asserting that
//! exactly that defect is flagged; and clean data (hand-built and recorded from the simulator)
//! flagged by nothing.

use corral_dataset::validate::{Defect, GateConfig, check_episode};
use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeMeta, EpisodeOutcome, ImageEncoding, ObjectState,
    Pose, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::fixtures;

/// A clean 30-step pendulum-like episode at 50 Hz with one camera whose frame changes every
/// step, within bounds, with every tag.
pub fn clean(id: &str, steps: u32) -> EpisodeRecord {
    let start: u64 = 1_760_000_000_000_000_000;
    let period: u64 = 20_000_000;
    let steps: Vec<Step> = (0..steps)
        .map(|i| {
            let x = f64::from(i);
            let wall = start + u64::from(i + 1) * period;
            Step {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                index: i,
                times: StepTimes {
                    sim_time_s: 0.02 * (x + 1.0),
                    worker_wall_ns: wall,
                    operator_sent_ns: (i > 0).then(|| wall - 3_000_000),
                    worker_received_ns: (i > 0).then(|| wall - 1_000_000),
                },
                state: RobotState {
                    joint_positions: vec![0.05 * x],
                    joint_velocities: vec![2.5],
                    ee_pose: Some(Pose {
                        position: [0.5 * (0.05 * x).sin(), 0.0, -0.5 * (0.05 * x).cos()],
                        orientation: [0.0, 0.0, 0.0, 1.0],
                    }),
                },
                gripper: None,
                action_commanded: (i > 0).then(|| ActionPayload::JointEfforts(vec![1.5])),
                action_seq: (i > 0).then(|| u64::from(i)),
                action_executed: vec![if i > 0 { 1.5 } else { 0.0 }],
                reward: -0.1 * x,
                success: false,
                images: vec![CameraImage {
                    camera: "front".into(),
                    width: 4,
                    height: 3,
                    encoding: ImageEncoding::PngRgb8,
                    data: fixtures::png_rgb8(4, 3, i as u8),
                }],
                objects: vec![ObjectState {
                    name: "goal".into(),
                    pose: Pose::IDENTITY,
                }],
            }
        })
        .collect();
    let length = steps.len() as u32;
    EpisodeRecord {
        meta: EpisodeMeta {
            episode_id: id.into(),
            task_id: "pendulum-swingup".into(),
            operator_id: "alice".into(),
            proficiency: "better".into(),
            embodiment: "pendulum".into(),
            instruction: "swing the pendulum up and balance it upright".into(),
            control_rate_hz: 50.0,
            // Episodes with other ids are other demonstrations (distinct fingerprints).
            seed: fixtures::seed_of(id),
            success: false,
            outcome: EpisodeOutcome::Truncated,
            length,
            started_at_ns: start,
            ended_at_ns: start + u64::from(length + 1) * period,
            session_id: "s1".into(),
            worker_id: "worker-1".into(),
            software_version: "0.1.0".into(),
            joint_names: vec!["hinge".into()],
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![-2.0],
                high: vec![2.0],
                names: vec!["hinge".into()],
            },
            env_config: String::new(),
            lockstep: false,
        },
        steps,
    }
}

/// Asserts that the gate flags exactly `defect` (once) on `episode`.
fn flags_exactly(episode: &EpisodeRecord, defect: Defect) {
    let report = check_episode(episode, &GateConfig::default());
    assert_eq!(report.defects(), vec![defect], "{:#?}", report.findings);
    assert!(!report.passed());
    let reason = &report.reasons()[0];
    assert!(reason.starts_with(defect.code()), "{reason}");
}

#[test]
fn the_clean_fixture_passes() {
    let report = check_episode(&clean("s1-e000", 30), &GateConfig::default());
    assert!(report.passed(), "{:#?}", report.findings);
    assert!(report.skipped.is_empty());
    let rate = report.achieved_rate_hz.unwrap();
    assert!((rate - 50.0).abs() < 1e-9, "{rate}");
}

#[test]
fn length_mismatch() {
    let mut e = clean("s1-e000", 30);
    e.meta.length = 31;
    flags_exactly(&e, Defect::LengthMismatch);
}

#[test]
fn state_dimension() {
    let mut e = clean("s1-e000", 30);
    e.steps[4].state.joint_velocities.push(0.0);
    flags_exactly(&e, Defect::StateDimension);
}

#[test]
fn executed_action_dimension() {
    let mut e = clean("s1-e000", 30);
    e.steps[3].action_executed.push(0.0);
    flags_exactly(&e, Defect::ActionDimension);
}

#[test]
fn commanded_action_kind() {
    let mut e = clean("s1-e000", 30);
    e.steps[5].action_commanded = Some(ActionPayload::Discrete(1));
    flags_exactly(&e, Defect::ActionKind);
}

#[test]
fn malformed_action_space() {
    let mut e = clean("s1-e000", 30);
    e.meta.action_space.low = vec![3.0];
    e.meta.action_space.high = vec![2.0];
    flags_exactly(&e, Defect::BadActionSpace);
}

#[test]
fn infinity_in_the_state() {
    let mut e = clean("s1-e000", 30);
    e.steps[7].state.joint_velocities[0] = f64::INFINITY;
    flags_exactly(&e, Defect::NonFinite);
}

#[test]
fn nan_in_reward_objects_gripper_or_sim_time() {
    for k in 0..4 {
        let mut e = clean("s1-e000", 30);
        match k {
            0 => e.steps[2].reward = f64::NAN,
            1 => e.steps[2].objects[0].pose.position[1] = f64::NAN,
            2 => {
                e.steps[2].gripper = Some(corral_wire::record::GripperState {
                    width_m: f64::NEG_INFINITY,
                    force_n: 0.0,
                });
            }
            _ => e.steps[29].times.sim_time_s = f64::NAN,
        }
        flags_exactly(&e, Defect::NonFinite);
    }
}

#[test]
fn executed_action_outside_the_embodiments_bounds() {
    let mut e = clean("s1-e000", 30);
    // 2.5 N·m is outside the pendulum's ±2, though within any "global" sanity limit.
    e.steps[10].action_executed[0] = 2.5;
    flags_exactly(&e, Defect::ActionOutOfBounds);
    // The same value is fine for an embodiment that declares ±3.
    e.meta.action_space.low = vec![-3.0];
    e.meta.action_space.high = vec![3.0];
    assert!(check_episode(&e, &GateConfig::default()).passed());
}

#[test]
fn commanded_action_outside_bounds_is_clipped_not_a_defect() {
    // The worker clips a finite command to the bounds and records what it executed.
    let mut e = clean("s1-e000", 30);
    e.steps[10].action_commanded = Some(ActionPayload::JointEfforts(vec![-2.0001]));
    assert!(check_episode(&e, &GateConfig::default()).passed());
    // What the actuators got must be within the bounds.
    e.steps[10].action_executed = vec![-2.0001];
    flags_exactly(&e, Defect::ActionOutOfBounds);
}

#[test]
fn commands_clipped_on_too_many_steps() {
    // A client that scales its stick wrongly: every other command beyond the ±2 bound.
    let mut e = clean("s1-e000", 30);
    for s in e.steps.iter_mut().skip(1).step_by(2) {
        s.action_commanded = Some(ActionPayload::JointEfforts(vec![2.4]));
        s.action_executed = vec![2.0];
    }
    flags_exactly(&e, Defect::CommandsClipped);
    let report = check_episode(&e, &GateConfig::default());
    let reason = &report.reasons()[0];
    assert!(reason.contains("15 of 29 commanded steps"), "{reason}");
    // The share is a threshold of the config.
    let lenient = GateConfig {
        max_clipped_fraction: 0.6,
        ..GateConfig::default()
    };
    assert!(check_episode(&e, &lenient).passed());
}

#[test]
fn an_absurd_command_is_a_defect_even_once() {
    // −1e300 N·m passes as "clipped to −2" but no operator ever sent it.
    let mut e = clean("s1-e000", 30);
    e.steps[10].action_commanded = Some(ActionPayload::JointEfforts(vec![-1e300]));
    e.steps[10].action_executed = vec![-2.0];
    flags_exactly(&e, Defect::AbsurdCommand);
    let reason = &check_episode(&e, &GateConfig::default()).reasons()[0];
    assert!(reason.contains("steps[10].action_commanded[0]"), "{reason}");
    // 1000 ranges is the default line: 4 × 999 beyond the bound is still a (clipped) command.
    e.steps[10].action_commanded = Some(ActionPayload::JointEfforts(vec![-2.0 - 4.0 * 999.0]));
    assert!(check_episode(&e, &GateConfig::default()).passed());
}

#[test]
fn end_effector_commands_are_judged_against_their_bounds() {
    let mut e = clean("s1-e000", 30);
    e.meta.action_space = ActionSpace {
        kind: ActionKind::EndEffectorDelta,
        low: vec![-0.01, -0.01, -0.01, -0.05, -0.05, -0.05, 0.0],
        high: vec![0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 1.0],
        names: ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
            .map(String::from)
            .to_vec(),
    };
    let command = |dx: f64| ActionPayload::EndEffectorDelta {
        translation: [dx, 0.0, 0.0],
        rotation: [0.0; 3],
        gripper: Some(1.0),
    };
    for s in &mut e.steps {
        // Joint targets after inverse kinematics: one value per actuator.
        s.action_executed = vec![0.1, 0.2];
    }
    for s in e.steps.iter_mut().skip(1) {
        s.action_commanded = Some(command(0.005));
    }
    assert!(check_episode(&e, &GateConfig::default()).passed());
    // dx = 0.12 m against a 0.01 m bound on every step.
    for s in e.steps.iter_mut().skip(1) {
        s.action_commanded = Some(command(0.12));
    }
    flags_exactly(&e, Defect::CommandsClipped);
}

#[test]
fn sim_time_skipping_ticks_in_lockstep_too() {
    for lockstep in [false, true] {
        let mut e = clean("s1-e000", 30);
        e.meta.lockstep = lockstep;
        // Three periods between steps 14 and 15, then the period again.
        for s in &mut e.steps[15..] {
            s.times.sim_time_s += 0.04;
        }
        flags_exactly(&e, Defect::SimTimeGap);
        let reason = &check_episode(&e, &GateConfig::default()).reasons()[0];
        assert!(
            reason.contains("steps[15]") && reason.contains("3.00 periods"),
            "{reason}"
        );
    }
    // Rounding of an accumulated clock is not a gap.
    let mut e = clean("s1-e000", 30);
    for (i, s) in e.steps.iter_mut().enumerate() {
        s.times.sim_time_s = (0..=i).map(|_| 0.02).sum::<f64>();
    }
    assert!(check_episode(&e, &GateConfig::default()).passed());
}

#[test]
fn discrete_choice_not_below_n() {
    let mut e = clean("s1-e000", 30);
    e.meta.action_space = ActionSpace {
        kind: ActionKind::Discrete { n: 2 },
        low: vec![],
        high: vec![],
        names: vec!["push".into()],
    };
    for s in &mut e.steps {
        if s.action_commanded.is_some() {
            s.action_commanded = Some(ActionPayload::Discrete(1));
        }
    }
    assert!(check_episode(&e, &GateConfig::default()).passed());
    e.steps[6].action_commanded = Some(ActionPayload::Discrete(2));
    flags_exactly(&e, Defect::ActionOutOfBounds);
}

#[test]
fn too_short() {
    let e = clean("s1-e000", 4);
    flags_exactly(&e, Defect::TooShort);
    let config = GateConfig {
        min_steps: 3,
        ..GateConfig::default()
    };
    assert!(check_episode(&e, &config).passed());
}

#[test]
fn sim_time_standing_still() {
    // At the last step, so that no later step is a period away from the stalled clock (which
    // would be a sim-time gap as well).
    let mut e = clean("s1-e000", 30);
    e.steps[29].times.sim_time_s = e.steps[28].times.sim_time_s;
    flags_exactly(&e, Defect::NonMonotonicTime);
    // In the middle, the stall is also two periods to the next step.
    let mut e = clean("s1-e000", 30);
    e.steps[12].times.sim_time_s = e.steps[11].times.sim_time_s;
    let report = check_episode(&e, &GateConfig::default());
    assert_eq!(
        report.defects(),
        [Defect::NonMonotonicTime, Defect::SimTimeGap],
        "{:#?}",
        report.findings
    );
}

#[test]
fn worker_wall_time_going_back() {
    let mut e = clean("s1-e000", 30);
    e.steps[12].times.worker_wall_ns = e.steps[11].times.worker_wall_ns - 1;
    flags_exactly(&e, Defect::NonMonotonicTime);
}

#[test]
fn operator_send_time_going_back() {
    let mut e = clean("s1-e000", 30);
    let t = e.steps[12].times.operator_sent_ns.unwrap();
    e.steps[13].times.operator_sent_ns = Some(t - 1);
    flags_exactly(&e, Defect::NonMonotonicTime);
    // Standing still is allowed: the same action applied on two steps.
    let mut e = clean("s1-e000", 30);
    e.steps[13].times.operator_sent_ns = Some(t);
    e.steps[13].times.worker_received_ns = e.steps[12].times.worker_received_ns;
    assert!(check_episode(&e, &GateConfig::default()).passed());
}

#[test]
fn low_control_rate_but_not_in_lockstep() {
    let mut e = clean("s1-e000", 30);
    // 40 Hz achieved for a nominal 50 Hz: 80 %.
    let start = e.steps[0].times.worker_wall_ns;
    for (i, s) in e.steps.iter_mut().enumerate() {
        s.times.worker_wall_ns = start + i as u64 * 25_000_000;
        s.times.operator_sent_ns = s.times.operator_sent_ns.map(|_| s.times.worker_wall_ns - 3);
        s.times.worker_received_ns = s
            .times
            .worker_received_ns
            .map(|_| s.times.worker_wall_ns - 1);
    }
    flags_exactly(&e, Defect::LowControlRate);
    let report = check_episode(&e, &GateConfig::default());
    assert!((report.achieved_rate_hz.unwrap() - 40.0).abs() < 1e-9);
    // A lockstep episode is not judged by its wall-clock rate, and says so.
    e.meta.lockstep = true;
    let report = check_episode(&e, &GateConfig::default());
    assert!(report.passed(), "{:#?}", report.findings);
    assert_eq!(report.skipped.len(), 1);
    assert!(
        report.skipped[0].contains("lockstep"),
        "{:?}",
        report.skipped
    );
}

#[test]
fn frozen_camera_while_the_robot_moves() {
    let mut e = clean("s1-e000", 60);
    let frozen = e.steps[10].images[0].data.clone();
    for s in &mut e.steps[10..40] {
        s.images[0].data = frozen.clone();
    }
    flags_exactly(&e, Defect::FrozenCamera);
}

#[test]
fn a_repeated_frame_of_a_robot_at_rest_is_not_frozen() {
    let mut e = clean("s1-e000", 60);
    let frame = e.steps[10].images[0].data.clone();
    for s in &mut e.steps[10..40] {
        s.images[0].data = frame.clone();
        s.state.joint_positions = vec![0.5];
    }
    assert!(check_episode(&e, &GateConfig::default()).passed());
}

#[test]
fn missing_frames() {
    let mut e = clean("s1-e000", 30);
    e.steps[8].images.clear();
    flags_exactly(&e, Defect::MissingFrames);
}

#[test]
fn a_success_tag_the_outcome_contradicts() {
    // Relabelled a success while the outcome (and every step) says the task was not done.
    let mut e = clean("s1-e000", 30);
    e.meta.success = true;
    flags_exactly(&e, Defect::SuccessContradicted);
    // The reverse.
    let mut e = clean("s1-e000", 30);
    e.meta.outcome = EpisodeOutcome::Success;
    flags_exactly(&e, Defect::SuccessContradicted);
    // Both agreeing: the tags are consistent, but the recorded pendulum never was upright.
    e.meta.success = true;
    let report = check_episode(&e, &GateConfig::default());
    assert_eq!(report.defects(), vec![Defect::SuccessContradicted]);
    assert!(
        report.reasons()[0].contains("upright"),
        "{:?}",
        report.reasons()
    );
    // On a task without a known success predicate, agreeing tags pass and the gate says what
    // it could not check.
    e.meta.task_id = "stack-blocks".into();
    for step in &mut e.steps {
        step.task_id = "stack-blocks".into();
    }
    let report = check_episode(&e, &GateConfig::default());
    assert!(report.passed(), "{:?}", report.findings);
    assert!(
        report
            .skipped
            .iter()
            .any(|s| s.contains("no success predicate")),
        "{:?}",
        report.skipped
    );
}

#[test]
fn missing_instruction() {
    let mut e = clean("s1-e000", 30);
    e.meta.instruction = "  ".into();
    flags_exactly(&e, Defect::MissingInstruction);
}

#[test]
fn missing_tags() {
    for k in 0..5 {
        let mut e = clean("s1-e000", 30);
        match k {
            0 => e.meta.operator_id.clear(),
            1 => e.meta.embodiment.clear(),
            2 => e.meta.session_id.clear(),
            3 => e.meta.worker_id.clear(),
            _ => {
                e.meta.task_id.clear();
                for s in &mut e.steps {
                    s.task_id.clear();
                }
            }
        }
        flags_exactly(&e, Defect::MissingTag);
    }
}

/// Records an episode the way the worker does: the frame and state observed before each step,
/// the executed action and reward after it.
pub fn recorded_from_sim(task: &str, id: &str, seed: u64, lockstep: bool) -> EpisodeRecord {
    let mut env = corral_sim::make_env(task).unwrap();
    let config = corral_sim::EnvConfig::new(task);
    let mut operator = corral_sim::scripted::ScriptedOperator::expert(&config, seed).unwrap();
    let spec = env.spec().clone();
    let mut observed = env.reset(seed);
    operator.reset(seed);
    let camera = spec.cameras.first().cloned();
    let mut image = camera.as_ref().map(|c| env.render(c).unwrap());
    let start: u64 = 1_760_000_000_000_000_000;
    let period = (1e9 / spec.control_rate_hz) as u64;
    let mut steps = Vec::new();
    let mut seq = 0;
    loop {
        let action = operator.act(&observed);
        seq += 1;
        let result = env.step(Some(&action)).unwrap();
        let i = steps.len() as u32;
        let wall = start + u64::from(i + 1) * period;
        steps.push(Step {
            episode_id: id.into(),
            task_id: task.into(),
            index: i,
            times: StepTimes {
                sim_time_s: result.observed.sim_time_s,
                worker_wall_ns: wall,
                operator_sent_ns: Some(wall - 2_000_000),
                worker_received_ns: Some(wall - 1_000_000),
            },
            state: observed.state.clone(),
            gripper: observed.gripper,
            action_commanded: Some(action),
            action_seq: Some(seq),
            action_executed: result.executed.clone(),
            reward: result.reward,
            success: result.success,
            images: image.take().into_iter().collect(),
            objects: observed.objects.clone(),
        });
        image = camera.as_ref().map(|c| env.render(c).unwrap());
        observed = result.observed.clone();
        if result.done() {
            let length = steps.len() as u32;
            return EpisodeRecord {
                meta: EpisodeMeta {
                    episode_id: id.into(),
                    task_id: task.into(),
                    operator_id: "bot".into(),
                    proficiency: "expert".into(),
                    embodiment: spec.embodiment.clone(),
                    instruction: spec.instruction.clone(),
                    control_rate_hz: spec.control_rate_hz,
                    seed,
                    success: result.success,
                    outcome: result.outcome().unwrap(),
                    length,
                    started_at_ns: start,
                    ended_at_ns: start + u64::from(length + 1) * period,
                    session_id: "s9".into(),
                    worker_id: "worker-1".into(),
                    software_version: "0.1.0".into(),
                    joint_names: spec.joint_names.clone(),
                    action_space: spec.action_space.clone(),
                    env_config: String::new(),
                    lockstep,
                },
                steps,
            };
        }
    }
}

#[test]
fn episodes_recorded_from_the_simulator_pass() {
    for (task, lockstep) in [("pendulum-swingup", false), ("cartpole-balance", true)] {
        let e = recorded_from_sim(task, "s9-e000", 3, lockstep);
        assert!(e.steps.len() >= 20, "{task}: {} steps", e.steps.len());
        // Successful classic-control episodes are far longer than the minimum length.
        if e.meta.success {
            assert!(e.steps.len() > GateConfig::default().min_steps as usize);
        }
        let report = check_episode(&e, &GateConfig::default());
        assert!(report.passed(), "{task}: {:#?}", report.findings);
    }
}

/// `docs/dataset-format.md` §4.1 is the contract: its table lists exactly the gate's codes.
#[test]
fn the_documented_defect_table_is_the_gates() {
    let doc = include_str!("../../../../docs/dataset-format.md");
    let section = doc
        .split("### 4.1 Validation and quarantine")
        .nth(1)
        .and_then(|rest| rest.split("\n### ").next())
        .expect("dataset-format.md has §4.1");
    let documented: Vec<&str> = section
        .lines()
        .filter_map(|line| line.strip_prefix("| `"))
        .filter_map(|rest| rest.split('`').next())
        .collect();
    let codes: Vec<&str> = Defect::ALL.iter().map(|d| d.code()).collect();
    let mut sorted_doc = documented.clone();
    sorted_doc.sort_unstable();
    let mut sorted_codes = codes.clone();
    sorted_codes.sort_unstable();
    assert_eq!(sorted_doc, sorted_codes, "§4.1 lists {documented:?}");
}
