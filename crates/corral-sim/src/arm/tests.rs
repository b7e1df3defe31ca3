//! Tests of the arm environments, their experts and their cameras.

use corral_wire::teleop_to_worker::ActionPayload;

use corral_wire::record::{ActionKind, ImageEncoding};

use super::*;
use crate::config::{EnvConfig, Randomization};
use corral_wire::rng::SplitMix64;

fn config(task: &str, embodiment: &str, randomized: bool) -> EnvConfig {
    let mut c = EnvConfig::on(task, embodiment);
    if !randomized {
        c.options.randomization = Randomization::off();
    }
    c
}

fn env(task: &str, embodiment: &str, randomized: bool) -> Box<dyn Env> {
    crate::build_env(&config(task, embodiment, randomized)).unwrap()
}

/// Runs the expert for one episode; returns (success, steps).
fn expert_episode(task: &str, embodiment: &str, seed: u64, pace: f64) -> (bool, u32) {
    let c = config(task, embodiment, true);
    let mut env = crate::build_env(&c).unwrap();
    let mut expert = crate::expert_for(&c).unwrap();
    expert.reset();
    let mut obs = env.reset(seed);
    let mut steps = 0;
    loop {
        let action = expert.act(&obs, pace);
        crate::validate_action(&env.spec().action_space, &action).unwrap();
        let r = env.step(Some(&action)).unwrap();
        steps += 1;
        if r.done() {
            return (r.success, steps);
        }
        obs = r.observed;
    }
}

/// Runs a uniformly random policy for one episode; returns success.
fn random_episode(task: &str, embodiment: &str, seed: u64) -> bool {
    let mut env = env(task, embodiment, true);
    let space = env.spec().action_space.clone();
    let mut rng = SplitMix64::new(seed ^ 0x5eed);
    env.reset(seed);
    loop {
        let v: Vec<f64> = space
            .low
            .iter()
            .zip(&space.high)
            .map(|(l, h)| rng.uniform(*l, *h))
            .collect();
        let action = match space.kind {
            ActionKind::EndEffectorDelta => ActionPayload::EndEffectorDelta {
                translation: [v[0], v[1], v[2]],
                rotation: [v[3], v[4], v[5]],
                gripper: v.get(6).copied(),
            },
            _ => ActionPayload::JointPositions(v),
        };
        let r = env.step(Some(&action)).unwrap();
        if r.done() {
            return r.success;
        }
    }
}

/// Expert success over `seeds` seeds (randomisation on) at least `min`, random policy at most
/// `max_random`.
fn check_rates(task: &str, embodiment: &str, seeds: u64, min: f64, max_random: f64) {
    let mut ok = 0;
    let mut lengths = Vec::new();
    for seed in 0..seeds {
        let (success, steps) = expert_episode(task, embodiment, seed, 1.0);
        ok += u32::from(success);
        lengths.push(steps);
    }
    let random = (0..seeds)
        .filter(|&s| random_episode(task, embodiment, s))
        .count();
    let rate = f64::from(ok) / seeds as f64;
    let random_rate = random as f64 / seeds as f64;
    eprintln!(
        "{task} on {embodiment}: expert {ok}/{seeds} (lengths {lengths:?}), random {random}/{seeds}"
    );
    assert!(rate >= min, "{task} on {embodiment}: expert success {rate}");
    assert!(
        random_rate <= max_random,
        "{task} on {embodiment}: random success {random_rate}"
    );
}

#[test]
fn franka_reach_expert_succeeds_random_does_not() {
    check_rates(REACH, "franka", 20, 0.95, 0.10);
}

#[test]
fn planar2_reach_expert_succeeds_random_does_not() {
    check_rates(REACH, "planar2", 20, 0.95, 0.10);
}

#[test]
fn ur5_tasks_expert_succeeds_random_does_not() {
    for task in [REACH, LIFT, PUSH, PICK_PLACE] {
        check_rates(task, "ur5", 10, 0.9, 0.10);
    }
}

#[test]
fn franka_lift_expert_succeeds_random_does_not() {
    check_rates(LIFT, "franka", 20, 0.9, 0.10);
}

#[test]
fn franka_pick_place_expert_succeeds_random_does_not() {
    check_rates(PICK_PLACE, "franka", 20, 0.9, 0.10);
}

#[test]
fn franka_push_expert_succeeds_random_does_not() {
    check_rates(PUSH, "franka", 20, 0.9, 0.10);
}

#[test]
fn expert_honours_pace() {
    // Pace scales the expert's speed limit: gentle commands stay within half the nominal
    // 6 mm per step, aggressive ones go beyond it; all of them succeed, gentle ones slower.
    let run = |pace: f64| {
        let c = config(REACH, "franka", true);
        let mut env = crate::build_env(&c).unwrap();
        let mut expert = crate::expert_for(&c).unwrap();
        let mut obs = env.reset(3);
        let mut fastest: f64 = 0.0;
        for steps in 1.. {
            let a = expert.act(&obs, pace);
            if let ActionPayload::EndEffectorDelta { translation, .. } = &a {
                fastest = translation.iter().fold(fastest, |m, t| m.max(t.abs()));
            }
            let r = env.step(Some(&a)).unwrap();
            if r.done() {
                assert!(r.success, "pace {pace}");
                return (steps, fastest);
            }
            obs = r.observed;
        }
        unreachable!()
    };
    let (slow_steps, slow) = run(0.5);
    let (steps, nominal) = run(1.0);
    let (_, fast) = run(1.6);
    assert!(
        slow <= 0.003 + 1e-12 && nominal <= 0.006 + 1e-12 && fast > 0.006,
        "{slow} {nominal} {fast}"
    );
    assert!(slow_steps > steps, "{slow_steps} {steps}");
}

#[test]
fn ee_delta_moves_the_tool_centre_point_by_the_command() {
    // 20 steps of +5 mm along x and -3 mm along z (0.25 / 0.15 m/s), then 30 steps of rest: the
    // tool centre point ends within 5 mm of the 10 cm / 6 cm commanded, orientation kept within
    // 0.02 rad. (Faster commands than the arm can follow are cut by the 0.06 rad target lead.)
    let mut env = env(REACH, "franka", false);
    let start = env.reset(0).state.ee_pose.unwrap();
    let mut last = None;
    for k in 0..50 {
        let t = if k < 20 {
            [0.005, 0.0, -0.003]
        } else {
            [0.0; 3]
        };
        let r = env
            .step(Some(&ActionPayload::EndEffectorDelta {
                translation: t,
                rotation: [0.0; 3],
                gripper: Some(0.0),
            }))
            .unwrap();
        last = r.observed.state.ee_pose;
    }
    let end = last.unwrap();
    let moved: Vec<f64> = (0..3)
        .map(|i| end.position[i] - start.position[i])
        .collect();
    eprintln!("moved {moved:?}");
    assert!((moved[0] - 0.10).abs() < 0.005, "{moved:?}");
    assert!(moved[1].abs() < 0.005, "{moved:?}");
    assert!((moved[2] + 0.06).abs() < 0.005, "{moved:?}");
    let dot: f64 = (0..4)
        .map(|i| start.orientation[i] * end.orientation[i])
        .sum();
    assert!(
        2.0 * dot.abs().min(1.0).acos() < 0.02,
        "{start:?} → {end:?}"
    );

    // A rotation command turns the gripper by about the commanded angle.
    let before = env.observe().state.ee_pose.unwrap();
    for _ in 0..10 {
        env.step(Some(&ActionPayload::EndEffectorDelta {
            translation: [0.0; 3],
            rotation: [0.0, 0.0, 0.02],
            gripper: Some(0.0),
        }))
        .unwrap();
    }
    for _ in 0..20 {
        env.step(None).unwrap();
    }
    let after = env.observe().state.ee_pose.unwrap();
    let dot: f64 = (0..4)
        .map(|i| before.orientation[i] * after.orientation[i])
        .sum();
    let angle = 2.0 * dot.abs().min(1.0).acos();
    assert!((angle - 0.2).abs() < 0.02, "turned {angle} rad");
}

#[test]
fn joint_positions_action_space_drives_the_joints() {
    let mut env = env("lift-joints", "franka", false);
    assert_eq!(env.spec().action_space.kind, ActionKind::JointPositions);
    assert_eq!(env.spec().action_space.low.len(), 8);
    let obs = env.reset(0);
    let mut target = obs.state.joint_positions.clone();
    target[0] += 0.3;
    target[3] = -3.5; // below the limit: clipped by the action space check
    let mut action = target.clone();
    action.push(1.0);
    assert!(matches!(
        env.step(Some(&ActionPayload::JointPositions(action.clone()))),
        Err(SimError::ActionOutOfBounds { index: 3, .. })
    ));
    target[3] = obs.state.joint_positions[3];
    action = target.clone();
    action.push(1.0);
    let mut r = None;
    for _ in 0..60 {
        r = Some(
            env.step(Some(&ActionPayload::JointPositions(action.clone())))
                .unwrap(),
        );
    }
    let r = r.unwrap();
    assert_eq!(r.executed, action);
    let q = &r.observed.state.joint_positions;
    assert!((q[0] - target[0]).abs() < 0.01, "{q:?} vs {target:?}");
    // Closed on nothing.
    assert!(r.observed.gripper.unwrap().width_m < 0.002);
    // Joint-position tasks have no expert.
    assert!(crate::expert_for(&EnvConfig::on("lift-joints", "franka")).is_err());
}

#[test]
fn executed_is_the_clipped_ik_targets_and_the_gripper() {
    let mut env = env(LIFT, "franka", false);
    let obs = env.reset(0);
    let r = env
        .step(Some(&ActionPayload::EndEffectorDelta {
            translation: [0.01, 0.0, 0.0],
            rotation: [0.0; 3],
            gripper: Some(0.25),
        }))
        .unwrap();
    assert_eq!(r.executed.len(), 8);
    assert_eq!(r.executed[7], 0.25);
    let e = crate::embodiment::builtin("franka").unwrap();
    for ((q, q0), j) in r
        .executed
        .iter()
        .zip(&obs.state.joint_positions)
        .zip(&e.joints)
    {
        assert!(*q >= j.lower && *q <= j.upper);
        // Within one step of the speed limit.
        assert!((q - q0).abs() <= j.velocity / 50.0 + 1e-9, "{q} {q0}");
    }
    assert_ne!(r.executed[..7], obs.state.joint_positions[..]);
}

#[test]
fn same_seed_same_actions_bitwise_identical() {
    let run = |seed: u64| {
        let c = config(PICK_PLACE, "franka", true);
        let mut env = crate::build_env(&c).unwrap();
        let mut expert = crate::expert_for(&c).unwrap();
        // Dirty the environment first: the episode must not depend on history.
        env.reset(seed + 1);
        for _ in 0..5 {
            env.step(None).unwrap();
        }
        let mut obs = env.reset(seed);
        let mut out = vec![obs.clone()];
        for _ in 0..120 {
            let a = expert.act(&obs, 1.0);
            let r = env.step(Some(&a)).unwrap();
            obs = r.observed.clone();
            out.push(r.observed);
            if r.terminated || r.truncated {
                break;
            }
        }
        out
    };
    let a = run(7);
    let b = run(7);
    assert_eq!(a, b);
    let c = run(8);
    assert_ne!(a[0].objects, c[0].objects);
    assert_ne!(a[0].state.joint_positions, c[0].state.joint_positions);
}

#[test]
fn grip_force_while_holding_and_none_in_free_space() {
    let c = config(LIFT, "franka", false);
    let mut env = crate::build_env(&c).unwrap();
    let mut expert = crate::expert_for(&c).unwrap();
    let mut obs = env.reset(0);
    // Open in free space at the start.
    let g = obs.gripper.unwrap();
    assert!(
        g.force_n.abs() < 1e-6 && (g.width_m - 0.08).abs() < 1e-3,
        "{g:?}"
    );
    let mut held = Vec::new();
    loop {
        let a = expert.act(&obs, 1.0);
        let r = env.step(Some(&a)).unwrap();
        obs = r.observed.clone();
        let cube = obs.objects.iter().find(|o| o.name == "cube").unwrap();
        if cube.pose.position[2] > 0.03 {
            held.push(obs.gripper.unwrap());
        }
        if r.done() {
            assert!(r.success);
            break;
        }
    }
    assert!(!held.is_empty());
    for g in &held {
        // Both fingers squeeze with about the declared 20 N each.
        assert!(g.force_n > 5.0 && g.force_n < 60.0, "{g:?}");
        assert!((g.width_m - 0.04).abs() < 0.003, "{g:?}");
    }
}

#[test]
fn invalid_actions_are_errors_and_leave_the_state_untouched() {
    let mut env = env(LIFT, "franka", true);
    env.reset(4);
    env.step(None).unwrap();
    let before = env.observe();
    let ee = |t: [f64; 3], r: [f64; 3], g: Option<f64>| ActionPayload::EndEffectorDelta {
        translation: t,
        rotation: r,
        gripper: g,
    };
    for bad in [
        ee([f64::NAN, 0.0, 0.0], [0.0; 3], Some(0.0)),
        ee([0.0; 3], [0.0, f64::INFINITY, 0.0], Some(0.0)),
        ee([0.02, 0.0, 0.0], [0.0; 3], Some(0.0)),
        ee([0.0; 3], [0.0; 3], Some(1.5)),
        ee([0.0; 3], [0.0; 3], None),
        ActionPayload::JointPositions(vec![0.0; 8]),
        ActionPayload::Gripper(0.5),
        ActionPayload::Discrete(0),
    ] {
        assert!(env.step(Some(&bad)).is_err(), "{bad:?}");
        assert_eq!(env.observe(), before, "{bad:?}");
    }
    env.step(Some(&ee([0.0; 3], [0.0; 3], Some(0.0)))).unwrap();
}

#[test]
fn randomization_off_is_the_nominal_scene_and_on_varies_it() {
    let mut off = env(PICK_PLACE, "franka", false);
    let a = off.reset(1);
    let b = off.reset(2);
    assert_eq!(a, b);
    assert_eq!(a.objects.len(), 2);
    let home = crate::embodiment::builtin("franka")
        .unwrap()
        .declaration
        .home;
    for (q, h) in a.state.joint_positions.iter().zip(&home) {
        assert!((q - h).abs() < 1e-5);
    }
    let mut on = env(PICK_PLACE, "franka", true);
    let mut counts = std::collections::BTreeSet::new();
    for seed in 0..20 {
        let obs = on.reset(seed);
        counts.insert(obs.objects.len());
        let cube = &obs.objects[0];
        assert_eq!(cube.name, "cube");
        assert!((cube.pose.position[0] - 0.45).abs() <= 0.05 + 1e-6);
        for (q, h) in obs.state.joint_positions.iter().zip(&home) {
            assert!((q - h).abs() <= 0.05 + 1e-5);
        }
        // Distractors do not overlap the task objects.
        for d in obs
            .objects
            .iter()
            .filter(|o| o.name.starts_with("distractor-"))
        {
            for t in &obs.objects[..2] {
                let dist = (d.pose.position[0] - t.pose.position[0])
                    .hypot(d.pose.position[1] - t.pose.position[1]);
                assert!(dist > 0.08, "{d:?} {t:?}");
            }
        }
    }
    // 0..=3 distractors by default.
    assert!(counts.len() >= 3, "{counts:?}");
}

#[test]
fn frames_are_the_declared_cameras_at_the_configured_size() {
    let mut c = config(LIFT, "franka", true);
    c.options.cameras.width = 64;
    c.options.cameras.height = 48;
    c.options.cameras.depth = true;
    let mut env = crate::build_env(&c).unwrap();
    env.reset(2);
    let frames = env.frames().unwrap();
    let names: Vec<&str> = frames.iter().map(|f| f.camera.as_str()).collect();
    assert_eq!(names, ["front", "front/depth", "wrist", "wrist/depth"]);
    for f in &frames {
        assert_eq!((f.width, f.height), (64, 48));
        let (w, h, color, depth, samples) = crate::raster::encode::decode_png(&f.data);
        assert_eq!((w, h), (64, 48));
        if f.camera.ends_with("/depth") {
            assert_eq!(f.encoding, ImageEncoding::PngDepthMm16);
            assert_eq!(
                (color, depth),
                (png::ColorType::Grayscale, png::BitDepth::Sixteen)
            );
            // The table is between 0.3 and 3 m from every camera somewhere in the frame.
            let mm: Vec<u16> = samples
                .chunks_exact(2)
                .map(|c| u16::from_be_bytes([c[0], c[1]]))
                .collect();
            assert!(mm.iter().any(|&d| (300..3000).contains(&d)), "{}", f.camera);
        } else {
            assert_eq!(f.encoding, ImageEncoding::PngRgb8);
            assert_eq!(color, png::ColorType::Rgb);
            // Not a blank frame.
            let first = &samples[..3];
            assert!(samples.chunks_exact(3).any(|p| p != first), "{}", f.camera);
        }
    }
    let front = env.render("front").unwrap();
    assert_eq!(front.encoding, ImageEncoding::PngRgb8);
    assert_eq!(front, frames[0]);
    assert!(matches!(
        env.render("top"),
        Err(SimError::UnknownCamera { .. })
    ));
    // Without depth: one frame per camera.
    let mut c = config(LIFT, "franka", false);
    c.options.cameras.depth = false;
    let mut env = crate::build_env(&c).unwrap();
    assert_eq!(env.frames().unwrap().len(), 2);
}

#[test]
fn registry_lists_arm_tasks_and_refuses_mismatches() {
    for task in [REACH, PUSH, LIFT, PICK_PLACE] {
        assert!(crate::tasks().contains(&task));
        let supported = crate::embodiments_for(task).unwrap();
        assert_eq!(supported[0], "franka", "{task}");
    }
    let env = crate::make_env(LIFT).unwrap();
    assert_eq!(env.spec().embodiment, "franka");
    assert_eq!(env.spec().control_rate_hz, 50.0);
    assert_eq!(env.spec().cameras, ["front", "wrist"]);
    assert_eq!(env.spec().instruction, "pick up the red cube and lift it");
    let err = crate::build_env(&EnvConfig::on(LIFT, "pendulum"))
        .err()
        .unwrap();
    assert!(
        matches!(err, SimError::UnsupportedEmbodiment { .. }),
        "{err}"
    );
    assert!(crate::build_env(&EnvConfig::on("lift-sideways", "franka")).is_err());
}

/// Per-step physics and per-frame render cost of the franka in lift with one 96 × 96 camera;
/// run on demand with
/// `cargo test -p corral-sim --release arm_step_and_frame_cost -- --ignored --nocapture`.
#[test]
#[ignore = "measurement, not a check; run on demand"]
fn arm_step_and_frame_cost() {
    let c = config(LIFT, "franka", true);
    let mut env = crate::build_env(&c).unwrap();
    let mut expert = crate::expert_for(&c).unwrap();
    let n = 5000u32;
    let mut steps = 0;
    let mut physics = std::time::Duration::ZERO;
    let mut render = std::time::Duration::ZERO;
    let mut frames = 0u32;
    let mut seed = 0;
    while steps < n {
        let mut obs = env.reset(seed);
        expert.reset();
        seed += 1;
        loop {
            let a = expert.act(&obs, 1.0);
            let t = std::time::Instant::now();
            let r = env.step(Some(&a)).unwrap();
            physics += t.elapsed();
            steps += 1;
            if steps % 5 == 0 {
                let t = std::time::Instant::now();
                std::hint::black_box(env.render("front").unwrap());
                render += t.elapsed();
                frames += 1;
            }
            if r.done() || steps >= n {
                break;
            }
            obs = r.observed;
        }
    }
    eprintln!(
        "franka lift: {:?} per step (physics + IK + observation), {:?} per 96x96 frame (render + PNG), {seed} episodes",
        physics / n,
        render / frames
    );
    // Breakdown on one episode's states: IK alone, one physics step alone, observation alone.
    let mut arm = ArmEnv::new(&c, crate::embodiment::builtin("franka").unwrap()).unwrap();
    let mut obs = arm.reset(0);
    expert.reset();
    let (mut ik, mut world, mut observe) = (
        std::time::Duration::ZERO,
        std::time::Duration::ZERO,
        std::time::Duration::ZERO,
    );
    let mut count = 0u32;
    for _ in 0..100 {
        let a = expert.act(&obs, 1.0);
        let t = std::time::Instant::now();
        std::hint::black_box(arm.targets(&a));
        ik += t.elapsed();
        let t = std::time::Instant::now();
        std::hint::black_box(arm.observe());
        observe += t.elapsed();
        count += 1;
        let t = std::time::Instant::now();
        let r = arm.step(Some(&a)).unwrap();
        world += t.elapsed();
        if r.done() {
            break;
        }
        obs = r.observed;
    }
    // `step` = IK + rapier + observation.
    let rapier = (world / count).saturating_sub(ik / count + observe / count);
    eprintln!(
        "  breakdown: IK {:?}, rapier step {rapier:?}, observe {:?} (mean over {count} steps)",
        ik / count,
        observe / count
    );
}

/// While an arm moves, its wrist camera's frames change: the table top is textured, so the
/// dataset's validation gate (which flags a camera repeating one frame for more than 25 steps
/// while a joint moves) has no reason to call a moving wrist camera frozen.
#[test]
fn wrist_frames_change_while_the_arm_moves() {
    // Gentle operators move least per step, so they are the hardest case.
    let pace = 0.6;
    let mut runs: Vec<(&str, &str, u64)> = (0..12).map(|seed| ("reach", "planar2", seed)).collect();
    runs.extend([
        ("reach", "ur5", 3),
        ("reach", "franka", 3),
        ("lift", "franka", 3),
    ]);
    for (task, embodiment, seed) in runs {
        let c = config(task, embodiment, true);
        let mut env = crate::build_env(&c).unwrap();
        let mut expert = crate::expert_for(&c).unwrap();
        expert.reset();
        let mut obs = env.reset(seed);
        let mut last: Option<Vec<u8>> = None;
        let (mut run, mut longest, mut steps) = (0u32, 0u32, 0u32);
        loop {
            let frame = env.render("wrist").unwrap().data;
            if last.as_ref() == Some(&frame) {
                run += 1;
                longest = longest.max(run);
            } else {
                run = 0;
            }
            last = Some(frame);
            let action = expert.act(&obs, pace);
            let r = env.step(Some(&action)).unwrap();
            steps += 1;
            if r.done() {
                break;
            }
            obs = r.observed;
        }
        assert!(
            longest < 10,
            "{task} on {embodiment}, seed {seed}: the wrist camera repeated a frame {longest} times in {steps} steps"
        );
    }
}
