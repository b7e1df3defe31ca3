//! Tests of the input module: every built-in robot and action space, the mapping file's
//! errors, the mapper's timing.

use super::*;
use corral_sim::embodiment::{ActionSpaceDecl, builtin, builtin_names};
use corral_sim::{EnvConfig, build_env, embodiments_for, tasks};

/// One robot and action space as the simulator declares them.
struct Robot {
    name: String,
    space: ActionSpace,
    rate: f64,
    state: RobotState,
}

/// Every built-in robot (config/robots) × every action space it declares, with the space,
/// rate and initial state of a real environment (built once per test binary).
fn robots() -> &'static [Robot] {
    static ROBOTS: std::sync::OnceLock<Vec<Robot>> = std::sync::OnceLock::new();
    ROBOTS.get_or_init(build_robots)
}

fn build_robots() -> Vec<Robot> {
    let mut out = Vec::new();
    for name in builtin_names() {
        let e = builtin(&name).unwrap();
        for decl in &e.declaration.action_spaces {
            let task = if e.is_arm() {
                match decl {
                    ActionSpaceDecl::JointPositions => "reach-joints".to_owned(),
                    _ => "reach".to_owned(),
                }
            } else {
                tasks()
                    .iter()
                    .find(|t| embodiments_for(t).unwrap_or_default().contains(&name))
                    .unwrap()
                    .to_string()
            };
            let mut env = build_env(&EnvConfig::on(&task, &name)).unwrap();
            let observed = env.reset(0);
            out.push(Robot {
                name: name.clone(),
                space: env.spec().action_space.clone(),
                rate: env.spec().control_rate_hz,
                state: observed.state,
            });
        }
    }
    out
}

fn robot(name: &str, kind: ActionKind) -> &'static Robot {
    robots()
        .iter()
        .find(|r| r.name == name && r.space.kind == kind)
        .unwrap()
}

fn mapper(r: &Robot) -> Mapper {
    let mut m = Mapper::new(&Mapping::builtin(), &r.name, &r.space, r.rate).unwrap();
    m.reset(&r.state);
    m
}

fn at(t0: Instant, tick: u32, rate: f64) -> Instant {
    t0 + Duration::from_secs_f64(f64::from(tick) / rate)
}

/// Holds `key` for `ticks` control ticks and returns the last action.
fn hold(m: &mut Mapper, key: &str, ticks: u32, rate: f64, t0: Instant) -> ActionPayload {
    m.key(key, true, t0);
    let mut last = None;
    for k in 0..ticks {
        last = Some(m.action(at(t0, k, rate)));
    }
    m.key(key, false, at(t0, ticks, rate));
    last.unwrap()
}

fn ee(p: &ActionPayload) -> ([f64; 3], [f64; 3], Option<f64>) {
    match p {
        ActionPayload::EndEffectorDelta {
            translation,
            rotation,
            gripper,
        } => (*translation, *rotation, *gripper),
        other => panic!("expected an end-effector delta, got {other:?}"),
    }
}

#[test]
fn the_builtin_file_maps_every_robot_and_space_in_config_robots() {
    let mapping = Mapping::builtin();
    let all = robots();
    assert!(
        all.len() >= 8,
        "expected every robot's spaces, got {}",
        all.len()
    );
    for r in all {
        assert!(
            mapping.covers(&r.name, r.space.kind),
            "config/teleop.toml has no [embodiments.{}.{}] section",
            r.name,
            Kind::of(r.space.kind).name()
        );
        let m = mapper(r);
        let legend = m.legend();
        // Every dimension the space lets move has a key each way.
        let moving = match m.layout {
            Layout::Ee { active, .. } => active.iter().filter(|a| **a).count(),
            Layout::Joints { .. } | Layout::Efforts { .. } | Layout::Discrete { .. } => 1,
            Layout::Gripper => 0,
        };
        let motion_lines = legend.iter().filter(|(k, _)| k.contains('/')).count();
        assert!(
            motion_lines >= moving,
            "{} {:?}: {motion_lines} motion lines for {moving} axes: {legend:?}",
            r.name,
            r.space.kind
        );
        for cmd in [
            "start episode",
            "discard take, record again",
            "end take, next",
            "pause",
            "quit",
        ] {
            assert!(
                legend.iter().any(|(_, w)| w == cmd),
                "{}: no key for {cmd}",
                r.name
            );
        }
        if m.layout.has_gripper() {
            assert!(
                legend.iter().any(|(_, w)| w.starts_with("gripper")),
                "{}",
                r.name
            );
        }
    }
}

#[test]
fn end_effector_keys_move_one_axis_each_with_the_right_sign() {
    // (key, dimension in [dx dy dz rx ry rz], sign)
    let table = [
        ("w", 0, -1.0),
        ("s", 0, 1.0),
        ("a", 1, -1.0),
        ("d", 1, 1.0),
        ("r", 2, 1.0),
        ("f", 2, -1.0),
        ("u", 3, 1.0),
        ("o", 3, -1.0),
        ("i", 4, 1.0),
        ("k", 4, -1.0),
        ("j", 5, 1.0),
        ("l", 5, -1.0),
    ];
    for name in ["franka", "ur5", "planar2"] {
        let r = robot(name, ActionKind::EndEffectorDelta);
        for (key, dim, sign) in table {
            let mut m = mapper(r);
            let (t, rot, g) = ee(&hold(&mut m, key, 60, r.rate, Instant::now()));
            let v = [t[0], t[1], t[2], rot[0], rot[1], rot[2]];
            let moves = r.space.high[dim] > 0.0;
            for (i, x) in v.iter().enumerate() {
                if i == dim && moves {
                    assert!(
                        x * sign > 0.0,
                        "{name} {key}: dim {i} = {x}, want sign {sign}"
                    );
                    let full = if i < 3 {
                        m.speeds().translation_m_s
                    } else {
                        m.speeds().rotation_rad_s
                    } / r.rate;
                    assert!(
                        (x.abs() - full).abs() < 1e-3 * full,
                        "{name} {key}: {x} vs {full}"
                    );
                } else {
                    assert_eq!(*x, 0.0, "{name} {key}: dim {i} moved");
                }
            }
            assert_eq!(
                g.is_some(),
                r.space.low.len() == 7,
                "{name}: gripper presence"
            );
        }
    }
    // planar2 moves only in the plane: z and rotations are bounded to 0.
    let r = robot("planar2", ActionKind::EndEffectorDelta);
    assert_eq!(r.space.low.len(), 6);
}

#[test]
fn gripper_is_a_toggle_kept_across_motion_and_opened_by_reset() {
    for kind in [ActionKind::EndEffectorDelta, ActionKind::JointPositions] {
        let r = robot("franka", kind);
        let mut m = mapper(r);
        let t0 = Instant::now();
        let gripper = |p: &ActionPayload| *p.values().last().unwrap();
        assert_eq!(gripper(&m.action(t0)), 0.0);
        assert_eq!(m.key("space", true, t0), Some(UiCommand::ToggleGripper));
        m.key("space", false, t0);
        let moved = hold(&mut m, "w", 10, r.rate, t0);
        assert_eq!(gripper(&moved), 1.0, "{kind:?}: closed while moving");
        assert_eq!(
            gripper(&m.action(t0)),
            1.0,
            "{kind:?}: still closed at rest"
        );
        assert_eq!(m.key("space", true, t0), Some(UiCommand::ToggleGripper));
        assert_eq!(gripper(&m.action(t0)), 0.0);
        m.key("space", false, t0);
        m.toggle_gripper();
        assert_eq!(m.gripper_closed(), Some(true));
        m.reset(&r.state);
        assert_eq!(m.gripper_closed(), Some(false));
    }
    let r = robot("planar2", ActionKind::EndEffectorDelta);
    let mut m = mapper(r);
    m.toggle_gripper();
    assert_eq!(m.gripper_closed(), None);
    assert_eq!(ee(&m.action(Instant::now())).2, None);
}

#[test]
fn efforts_and_discrete_keys_per_robot() {
    let r = robot("pendulum", ActionKind::JointEfforts);
    for (key, sign) in [("a", 1.0), ("left", 1.0), ("d", -1.0), ("right", -1.0)] {
        let mut m = mapper(r);
        let ActionPayload::JointEfforts(u) = hold(&mut m, key, 20, r.rate, Instant::now()) else {
            panic!("pendulum takes efforts");
        };
        assert_eq!(u.len(), 1);
        assert!((u[0] - sign * 2.0).abs() < 1e-9, "{key}: {u:?}");
    }
    let r = robot("cartpole", ActionKind::Discrete { n: 2 });
    for (key, want) in [("a", 0), ("left", 0), ("d", 1), ("right", 1)] {
        let mut m = mapper(r);
        for tick in 0..3 {
            let t0 = Instant::now();
            m.key(key, true, t0);
            assert_eq!(
                m.action(t0),
                ActionPayload::Discrete(want),
                "{key} tick {tick}"
            );
        }
    }
}

#[test]
fn discrete_neutral_is_zero_net_push() {
    let r = robot("cartpole", ActionKind::Discrete { n: 2 });
    let mut m = mapper(r);
    let t0 = Instant::now();
    let idle: Vec<_> = (0..6).map(|_| m.action(t0)).collect();
    let pushes: u32 = idle
        .iter()
        .map(|p| match p {
            ActionPayload::Discrete(v) => *v,
            other => panic!("{other:?}"),
        })
        .sum();
    assert_eq!(pushes, 3, "alternating 0/1: {idle:?}");
    assert_ne!(idle[0], idle[1]);
    // Both directions held cancel out.
    m.key("a", true, t0);
    m.key("d", true, t0);
    assert!(m.any_motion_held(t0));
    let (a, b) = (m.action(t0), m.action(t0));
    assert_ne!(a, b, "both held: neutral alternation");
    // An odd number of choices has a true middle.
    let space = ActionSpace {
        kind: ActionKind::Discrete { n: 3 },
        low: vec![],
        high: vec![],
        names: vec!["push".into()],
    };
    let mut m = Mapper::new(&Mapping::builtin(), "cartpole", &space, 50.0).unwrap();
    assert_eq!(m.action(t0), ActionPayload::Discrete(1));
    assert_eq!(m.action(t0), ActionPayload::Discrete(1));
    m.key("d", true, t0);
    assert_eq!(m.action(t0), ActionPayload::Discrete(2));
}

#[test]
fn releasing_stops_motion_on_the_next_action() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let mut m = mapper(r);
    let t0 = Instant::now();
    m.key("d", true, t0);
    for k in 0..20 {
        m.action(at(t0, k, r.rate));
    }
    assert!(ee(&m.action(at(t0, 20, r.rate))).0[1] > 0.0);
    assert!(m.any_motion_held(at(t0, 20, r.rate)));
    m.key("d", false, at(t0, 21, r.rate));
    assert!(!m.any_motion_held(at(t0, 21, r.rate)));
    let (t, rot, _) = ee(&m.action(at(t0, 21, r.rate)));
    assert_eq!(
        (t, rot),
        ([0.0; 3], [0.0; 3]),
        "no smoothing tail after release"
    );
    // Efforts too.
    let r = robot("pendulum", ActionKind::JointEfforts);
    let mut m = mapper(r);
    hold(&mut m, "a", 10, r.rate, t0);
    assert_eq!(m.action(t0), ActionPayload::JointEfforts(vec![0.0]));
    // Focus lost: everything released.
    m.key("a", true, t0);
    m.release_all();
    assert_eq!(m.action(t0), ActionPayload::JointEfforts(vec![0.0]));
}

#[test]
fn without_release_events_keys_release_after_the_adaptive_hold_window() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let mut m = mapper(r);
    m.set_release_events(false);
    let t0 = Instant::now();
    let ms = |n: u64| t0 + Duration::from_millis(n);
    let moving = |m: &mut Mapper, t: Instant| ee(&m.action(t)).0[1] != 0.0;
    // A single tap holds for the first-press window (covering the repeat delay).
    m.key("d", true, t0);
    assert!(moving(&mut m, ms(300)));
    assert!(moving(&mut m, ms(540)));
    assert!(
        !moving(&mut m, ms(560)),
        "released 0.55 s after a lone press"
    );
    // Auto-repeat: delay 500 ms, then every 33 ms.
    let start = 1000;
    m.key("d", true, ms(start));
    let mut last = start + 500;
    m.key("d", true, ms(last));
    for _ in 0..20 {
        last += 33;
        assert_eq!(m.key("d", true, ms(last)), None);
        assert!(moving(&mut m, ms(last + 1)));
    }
    // 2.5 × 33 ms = 82 ms, clamped up to hold_min_s = 100 ms.
    assert!(moving(&mut m, ms(last + 90)));
    assert!(
        !moving(&mut m, ms(last + 101)),
        "released after the repeats stopped"
    );
    assert!(!m.any_motion_held(ms(last + 101)));
    // A keyboard with a slow repeat (100 ms) gets a window of 250 ms. (The repeat rate is
    // the keyboard's, learnt once per client: a new mapper stands for another keyboard.)
    let mut m = mapper(r);
    m.set_release_events(false);
    let base = last + 1000;
    m.key("d", true, ms(base));
    m.key("d", true, ms(base + 500));
    m.key("d", true, ms(base + 600));
    m.key("d", true, ms(base + 700));
    assert!(moving(&mut m, ms(base + 940)));
    assert!(!moving(&mut m, ms(base + 960)));
    // A real release still counts at once.
    m.key("d", true, ms(base + 2000));
    m.key("d", false, ms(base + 2010));
    assert!(!moving(&mut m, ms(base + 2011)));
}

#[test]
fn tapped_effort_keys_release_by_their_hold_window() {
    // The pendulum in a terminal without releases: `a` tapped three times, then `d`.
    let r = robot("pendulum", ActionKind::JointEfforts);
    let mut m = mapper(r);
    m.set_release_events(false);
    let t0 = Instant::now();
    let ms = |n: u64| t0 + Duration::from_millis(n);
    let u = |m: &mut Mapper, t: Instant| match m.action(t) {
        ActionPayload::JointEfforts(u) => u[0],
        other => panic!("{other:?}"),
    };
    for t in [110, 264, 418] {
        m.key("a", true, ms(t));
        assert!(u(&mut m, ms(t + 5)) > 0.0, "a at {t} ms");
    }
    assert!(
        u(&mut m, ms(700)) > 0.0,
        "within 2.5 × 154 ms of the last tap"
    );
    assert_eq!(u(&mut m, ms(900)), 0.0, "a released by its hold window");
    m.key("d", true, ms(1376));
    let mut last = 0.0;
    for t in (1380..1500).step_by(50) {
        last = u(&mut m, ms(t));
    }
    assert!(last < -0.5, "d drives clockwise: {last}");
}

#[test]
fn commands_are_edge_triggered() {
    let r = robot("ur5", ActionKind::EndEffectorDelta);
    for release_events in [true, false] {
        let mut m = mapper(r);
        m.set_release_events(release_events);
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        assert_eq!(m.key("enter", true, ms(0)), Some(UiCommand::Start));
        assert_eq!(m.key("enter", true, ms(500)), None, "auto-repeat");
        assert_eq!(m.key("enter", true, ms(530)), None, "auto-repeat");
        m.key("enter", false, ms(540));
        assert_eq!(m.key("enter", true, ms(2000)), Some(UiCommand::Start));
        assert_eq!(m.key("backspace", true, ms(2000)), Some(UiCommand::Discard));
        assert_eq!(m.key("n", true, ms(2000)), Some(UiCommand::Next));
        assert_eq!(m.key("p", true, ms(2000)), Some(UiCommand::Pause));
        assert_eq!(m.key("q", true, ms(2000)), Some(UiCommand::Quit));
        assert_eq!(m.key("esc", true, ms(2000)), Some(UiCommand::Quit));
        assert_eq!(
            m.key("w", true, ms(2000)),
            None,
            "motion keys give no command"
        );
        assert_eq!(m.key("x", true, ms(2000)), None, "unbound");
    }
}

#[test]
fn smoothing_converges_and_the_rate_limit_holds() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let mut m = mapper(r);
    let full = m.speeds().translation_m_s / r.rate;
    let max_step = full * (1.0 / r.rate) / m.feel().ramp_s;
    let t0 = Instant::now();
    m.key("s", true, t0);
    let mut prev = 0.0;
    let mut xs = Vec::new();
    for k in 0..100 {
        let x = ee(&m.action(at(t0, k, r.rate))).0[0];
        assert!(
            x - prev <= max_step + 1e-12,
            "tick {k}: step {} > {max_step}",
            x - prev
        );
        assert!(x >= prev, "monotone toward the target");
        xs.push(x);
        prev = x;
    }
    assert!(xs[0] < full, "the first tick is not a full step: {}", xs[0]);
    assert!(
        (prev - full).abs() < 1e-6 * full,
        "converged: {prev} vs {full}"
    );

    // The filter alone (no rate limit): the first-order step response 1 - (1 - α)^k.
    let fast = Mapping::builtin()
        .overlay("[feel]\nramp_s = 0.000001\n", "test.toml")
        .unwrap();
    let mut m = Mapper::new(&fast, "franka", &r.space, r.rate).unwrap();
    m.key("s", true, t0);
    let alpha = 1.0 - (-(1.0 / r.rate) / m.feel().smoothing_s).exp();
    for k in 1..=10 {
        let x = ee(&m.action(t0)).0[0];
        let want = full * (1.0 - (1.0 - alpha).powi(k));
        assert!((x - want).abs() < 1e-12, "tick {k}: {x} vs {want}");
    }
    // No smoothing, rate limit only: a linear ramp reaching full speed after ramp_s.
    let ramp = Mapping::builtin()
        .overlay("[feel]\nsmoothing_s = 0.0\nramp_s = 0.1\n", "test.toml")
        .unwrap();
    let mut m = Mapper::new(&ramp, "franka", &r.space, r.rate).unwrap();
    m.key("s", true, t0);
    let xs: Vec<f64> = (0..6).map(|_| ee(&m.action(t0)).0[0]).collect();
    for (k, x) in xs.iter().enumerate() {
        let want = (full * 0.2 * (k as f64 + 1.0)).min(full);
        assert!((x - want).abs() < 1e-12, "tick {k}: {x} vs {want}");
    }
}

/// What every action leaving a client goes through: the one rule, unclippable values neutral.
fn neutral_clip(space: &ActionSpace, payload: &mut ActionPayload) -> bool {
    let clipped = space.clip(payload, Unclippable::Neutral);
    *payload = clipped.action;
    clipped.outcome == corral_wire::record::ClipOutcome::Clipped
}

#[test]
fn clip_clamps_to_the_bounds() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let mut p = ActionPayload::EndEffectorDelta {
        translation: [0.5, -0.5, 0.005],
        rotation: [f64::NAN, 0.0, 1.0],
        gripper: Some(3.0),
    };
    assert!(neutral_clip(&r.space, &mut p));
    assert_eq!(
        p,
        ActionPayload::EndEffectorDelta {
            translation: [0.01, -0.01, 0.005],
            rotation: [0.0, 0.0, 0.05],
            gripper: Some(1.0),
        }
    );
    assert!(!neutral_clip(&r.space, &mut p), "already inside");
    corral_sim::validate_action(&r.space, &p).unwrap();
    // planar2: z and rotations are bounded to 0; no gripper.
    let r = robot("planar2", ActionKind::EndEffectorDelta);
    let mut p = ActionPayload::EndEffectorDelta {
        translation: [0.001, 0.002, 0.003],
        rotation: [0.1, 0.0, 0.0],
        gripper: Some(1.0),
    };
    assert!(neutral_clip(&r.space, &mut p));
    corral_sim::validate_action(&r.space, &p).unwrap();
    assert_eq!(ee(&p), ([0.001, 0.002, 0.0], [0.0; 3], None));
    // Efforts, joints and discrete choices.
    let r = robot("pendulum", ActionKind::JointEfforts);
    let mut p = ActionPayload::JointEfforts(vec![-7.0]);
    assert!(neutral_clip(&r.space, &mut p));
    assert_eq!(p, ActionPayload::JointEfforts(vec![-2.0]));
    let r = robot("cartpole", ActionKind::Discrete { n: 2 });
    let mut p = ActionPayload::Discrete(5);
    assert!(neutral_clip(&r.space, &mut p));
    assert_eq!(p, ActionPayload::Discrete(1));
    let r = robot("ur5", ActionKind::JointPositions);
    let mut p = ActionPayload::JointPositions(vec![100.0; r.space.low.len()]);
    assert!(neutral_clip(&r.space, &mut p));
    assert_eq!(p.values(), r.space.high);
    // Wrong size or kind: left for the worker to reject.
    let mut p = ActionPayload::JointPositions(vec![100.0; 2]);
    assert!(!neutral_clip(&r.space, &mut p));
    assert_eq!(p, ActionPayload::JointPositions(vec![100.0; 2]));
}

#[test]
fn too_fast_a_mapping_is_clipped_client_side() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let fast = Mapping::builtin()
        .overlay(
            "[embodiments.franka.end_effector_delta]\ntranslation_m_s = 5.0\n",
            "fast.toml",
        )
        .unwrap();
    let mut m = Mapper::new(&fast, "franka", &r.space, r.rate).unwrap();
    let p = hold(&mut m, "d", 40, r.rate, Instant::now());
    assert!(m.clipped());
    assert_eq!(ee(&p).0, [0.0, 0.01, 0.0]);
    corral_sim::validate_action(&r.space, &p).unwrap();
    assert!(!{
        m.action(Instant::now());
        m.clipped()
    });
}

#[test]
fn joint_jog_starts_from_the_measured_joints_and_holds_when_released() {
    for name in ["franka", "ur5", "planar2"] {
        let r = robot(name, ActionKind::JointPositions);
        let n = r.state.joint_positions.len();
        let mut m = mapper(r);
        let t0 = Instant::now();
        let joints = |p: &ActionPayload| match p {
            ActionPayload::JointPositions(v) => v[..n].to_vec(),
            other => panic!("{other:?}"),
        };
        // At rest: exactly the measured joints.
        let rest = m.action(t0);
        assert_eq!(joints(&rest), r.state.joint_positions, "{name}");
        assert_eq!(rest.values().len(), r.space.low.len());
        // Select the last joint with its digit, jog it up.
        let last = n.min(7);
        m.key(&last.to_string(), true, t0);
        m.key(&last.to_string(), false, t0);
        assert_eq!(m.selected_joint().unwrap().0, last - 1);
        let moved = joints(&hold(&mut m, "w", 10, r.rate, t0));
        for (j, (now, was)) in moved.iter().zip(&r.state.joint_positions).enumerate() {
            if j == last - 1 {
                assert!(now > was, "{name}: joint {j} did not rise");
                assert!(now - was < m.speeds().joint_speed * 10.0 / r.rate + 1e-12);
            } else {
                assert_eq!(now, was, "{name}: joint {j} moved");
            }
        }
        // Released: the target holds, whatever the measurement does.
        let mut drifted = r.state.clone();
        drifted.joint_positions[last - 1] -= 0.01;
        m.observe(&drifted);
        for _ in 0..5 {
            assert_eq!(joints(&m.action(t0)), moved, "{name}: target held");
        }
        // select-/select+ cycle, and jog down moves the first joint.
        m.key("1", true, t0);
        m.key("1", false, t0);
        let down = joints(&hold(&mut m, "s", 5, r.rate, t0));
        assert!(down[0] < moved[0], "{name}: joint 0 went down");
        m.key("a", true, t0);
        assert_eq!(
            m.selected_joint().unwrap().0,
            n - 1,
            "{name}: select- wraps"
        );
        // A new episode starts from the new measurement.
        m.reset(&drifted);
        assert_eq!(joints(&m.action(t0)), drifted.joint_positions);
    }
}

#[test]
fn joint_jog_leads_the_measurement_by_at_most_the_max_lead_and_stops_at_limits() {
    let r = robot("franka", ActionKind::JointPositions);
    let mut m = mapper(r);
    let t0 = Instant::now();
    let lead = m.speeds().joint_max_lead;
    // Measurement stuck (a blocked joint): the target stops at measured + lead.
    let p = hold(&mut m, "w", 200, r.rate, t0);
    let target = p.values()[0];
    assert!(
        (target - (r.state.joint_positions[0] + lead)).abs() < 1e-9,
        "{target}"
    );
    // Measured at the upper limit: the target stays at the limit and reports clipping.
    let mut at_limit = r.state.clone();
    at_limit.joint_positions[0] = r.space.high[0];
    m.reset(&at_limit);
    let p = hold(&mut m, "w", 20, r.rate, t0);
    assert_eq!(p.values()[0], r.space.high[0]);
    assert!(m.clipped());
    corral_sim::validate_action(&r.space, &p).unwrap();
}

#[test]
fn gamepad_sticks_have_a_radial_deadzone_and_map_per_embodiment() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let mut m = mapper(r);
    let t0 = Instant::now();
    let mut pad = PadState::default();
    // Inside the deadzone on each axis and radially: nothing moves.
    pad.axes[pad_axis::LEFT_X] = 0.1;
    pad.axes[pad_axis::LEFT_Y] = 0.1;
    m.pad(&pad, t0);
    assert!(!m.any_motion_held(t0));
    assert_eq!(ee(&m.action(t0)).0, [0.0; 3]);
    // Each axis inside 0.15 but the deflection (0.17) outside: radial, so it moves.
    pad.axes[pad_axis::LEFT_X] = 0.12;
    pad.axes[pad_axis::LEFT_Y] = 0.12;
    m.pad(&pad, t0);
    assert!(m.any_motion_held(t0));
    let (t, _, _) = ee(&m.action(t0));
    assert!(t[1] > 0.0 && t[0] < 0.0, "stick right+up = +y, -x: {t:?}");
    // Full deflection up: full speed away (-x), nothing else.
    pad.axes = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    m.pad(&pad, t0);
    let mut x = 0.0;
    for _ in 0..100 {
        let (t, rot, _) = ee(&m.action(t0));
        assert_eq!((t[1], t[2], rot), (0.0, 0.0, [0.0; 3]));
        x = t[0];
    }
    let full = m.speeds().translation_m_s / r.rate;
    assert!((x + full).abs() < 1e-6 * full, "{x}");
    // Half deflection: rescaled past the deadzone.
    pad.axes = [0.0, 0.5, 0.0, 0.0, 0.0, 0.0];
    m.pad(&pad, t0);
    for _ in 0..100 {
        x = ee(&m.action(t0)).0[0];
    }
    let want = -full * (0.5 - 0.15) / 0.85;
    assert!((x - want).abs() < 1e-6 * full, "{x} vs {want}");
    // Centred: stops at once.
    m.pad(&PadState::default(), t0);
    assert_eq!(ee(&m.action(t0)).0, [0.0; 3]);
    // Buttons: edges give commands; holding gives nothing more.
    let south = PadState {
        buttons: PadButton::South.bit(),
        ..PadState::default()
    };
    assert_eq!(m.pad(&south, t0), vec![UiCommand::ToggleGripper]);
    assert_eq!(m.gripper_closed(), Some(true));
    assert_eq!(m.pad(&south, t0), vec![]);
    let start = PadState {
        buttons: PadButton::South.bit() | PadButton::Start.bit(),
        ..PadState::default()
    };
    assert_eq!(m.pad(&start, t0), vec![UiCommand::Start]);
    assert_eq!(m.gripper_closed(), Some(true));
    // A d-pad button drives a rotation at full speed.
    let dpad = PadState {
        buttons: PadButton::DPadUp.bit(),
        ..PadState::default()
    };
    m.pad(&dpad, t0);
    assert!(ee(&m.action(t0)).1[1] > 0.0, "dpad up = +pitch");
    // Triggers have a deadzone too (joint spaces: right trigger jogs the selected joint).
    let r = robot("ur5", ActionKind::JointPositions);
    let mut m = mapper(r);
    let mut pad = PadState::default();
    pad.axes[pad_axis::RIGHT_TRIGGER] = 0.1;
    m.pad(&pad, t0);
    assert!(!m.any_motion_held(t0));
    pad.axes[pad_axis::RIGHT_TRIGGER] = 1.0;
    m.pad(&pad, t0);
    let p = m.action(t0);
    assert!(p.values()[0] > r.state.joint_positions[0]);
    // The pendulum's own section: stick right = clockwise = negative torque.
    let r = robot("pendulum", ActionKind::JointEfforts);
    let mut m = mapper(r);
    let pad = PadState {
        axes: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        buttons: 0,
    };
    m.pad(&pad, t0);
    let mut u = 0.0;
    for _ in 0..20 {
        u = m.action(t0).values()[0];
    }
    assert!((u + 2.0).abs() < 1e-9, "{u}");
    // Cart-pole: stick left pushes left.
    let r = robot("cartpole", ActionKind::Discrete { n: 2 });
    let mut m = mapper(r);
    let pad = PadState {
        axes: [-0.9, 0.0, 0.0, 0.0, 0.0, 0.0],
        buttons: 0,
    };
    m.pad(&pad, t0);
    assert_eq!(m.action(t0), ActionPayload::Discrete(0));
    assert_eq!(m.action(t0), ActionPayload::Discrete(0));
}

#[test]
fn toml_errors_name_the_origin_and_the_key() {
    let cases = [
        (
            "[kinds.discrete]\nkeys = { x = \"+q\" }\n",
            "kinds.discrete.keys.\"x\"",
        ),
        (
            "[kinds.discrete]\nkeys = { ctrl = \"+push\" }\n",
            "unknown key name \"ctrl\"",
        ),
        (
            "[kinds.discrete]\nkeys = { x = \"+x\" }\n",
            "kinds.discrete.keys.\"x\": axis `x` does not belong",
        ),
        ("[feel]\nsmothing_s = 0.1\n", "smothing_s"),
        (
            "[feel]\ndeadzone = 1.5\n",
            "feel.deadzone: 1.5 is not in [0, 1)",
        ),
        ("[feel]\nhold_min_s = 2.0\n", "feel.hold_min_s"),
        (
            "[embodiments.franka.joint_positions]\njoint_speed = -1\n",
            "embodiments.franka.joint_positions.joint_speed",
        ),
        (
            "[embodiments.franka.wheels]\n",
            "embodiments.franka.wheels: unknown action space kind",
        ),
        (
            "[kinds.joint_positions]\npad = { left_x = \"gripper\" }\n",
            "kinds.joint_positions.pad.left_x",
        ),
        (
            "[kinds.joint_positions]\npad = { paddle = \"+j\" }\n",
            "kinds.joint_positions.pad.paddle: unknown gamepad input",
        ),
        (
            "[episode]\nkeys = { z = \"+x\" }\n",
            "episode.keys.\"z\": only commands",
        ),
        (
            "[kinds.joint_positions]\nkeys = { z = \"+j99\" }\n",
            "kinds.joint_positions.keys.\"z\"",
        ),
        (
            "[kinds.discrete]\nkeys = { z = \"select3\" }\n",
            "has no joints to select",
        ),
        (
            "[kinds.discrete]\nlabels = { \"start\" = \"go\" }\n",
            "kinds.discrete.labels",
        ),
    ];
    for (text, want) in cases {
        let e = Mapping::builtin()
            .overlay(text, "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("mine.toml: "), "{e}");
        assert!(e.contains(want), "{text:?}: {e:?} lacks {want:?}");
    }
    // A complete file needs [feel].
    let e = Mapping::from_toml("", "empty.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("empty.toml: feel.smoothing_s: missing"), "{e}");
    let e = Mapping::from_toml("feel = 3", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("bad.toml: "), "{e}");
}

#[test]
fn overlay_replaces_entries_one_by_one() {
    let r = robot("franka", ActionKind::EndEffectorDelta);
    let m2 = Mapping::builtin()
        .overlay(
            "[embodiments.franka.end_effector_delta]\nkeys = { w = \"none\", x = \"+z\" }\n",
            "mine.toml",
        )
        .unwrap();
    assert_eq!(m2.origin(), "mine.toml");
    let mut m = Mapper::new(&m2, "franka", &r.space, r.rate).unwrap();
    m.reset(&r.state);
    let t0 = Instant::now();
    assert_eq!(
        ee(&hold(&mut m, "w", 5, r.rate, t0)).0,
        [0.0; 3],
        "w unbound"
    );
    assert!(
        ee(&hold(&mut m, "x", 5, r.rate, t0)).0[2] > 0.0,
        "x bound to +z"
    );
    assert!(
        ee(&hold(&mut m, "s", 5, r.rate, t0)).0[0] > 0.0,
        "others kept"
    );
    // ur5 is untouched by a franka section.
    let r = robot("ur5", ActionKind::EndEffectorDelta);
    let mut m = Mapper::new(&m2, "ur5", &r.space, r.rate).unwrap();
    assert!(ee(&hold(&mut m, "w", 5, r.rate, t0)).0[0] < 0.0);
    // An embodiment without a section gets the kind's defaults.
    let mut m = Mapper::new(&m2, "someone-elses-arm", &r.space, r.rate).unwrap();
    assert!(ee(&hold(&mut m, "w", 5, r.rate, t0)).0[0] < 0.0);
    assert!(!m2.covers("someone-elses-arm", ActionKind::EndEffectorDelta));
}

#[test]
fn malformed_spaces_and_rates_are_errors() {
    let space = ActionSpace {
        kind: ActionKind::EndEffectorDelta,
        low: vec![-1.0; 5],
        high: vec![1.0; 5],
        names: vec![],
    };
    let mapping = Mapping::builtin();
    assert!(Mapper::new(&mapping, "x", &space, 50.0).is_err());
    let space = ActionSpace {
        kind: ActionKind::JointEfforts,
        low: vec![1.0],
        high: vec![-1.0],
        names: vec![],
    };
    assert!(Mapper::new(&mapping, "x", &space, 50.0).is_err());
    let ok = ActionSpace {
        kind: ActionKind::JointEfforts,
        low: vec![-1.0],
        high: vec![1.0],
        names: vec![],
    };
    assert!(Mapper::new(&mapping, "x", &ok, 0.0).is_err());
    assert!(Mapper::new(&mapping, "x", &ok, f64::NAN).is_err());
    assert!(Mapper::new(&mapping, "x", &ok, 20.0).is_ok());
}

#[test]
fn browser_codes_become_key_names() {
    let cases = [
        ("KeyW", Some("w")),
        ("KeyA", Some("a")),
        ("Digit3", Some("3")),
        ("Numpad7", Some("7")),
        ("ArrowUp", Some("up")),
        ("ArrowLeft", Some("left")),
        ("PageDown", Some("pagedown")),
        ("Space", Some("space")),
        ("Enter", Some("enter")),
        ("NumpadEnter", Some("enter")),
        ("Backspace", Some("backspace")),
        ("Escape", Some("esc")),
        ("BracketLeft", Some("[")),
        ("Equal", Some("=")),
        ("F5", Some("f5")),
        ("F13", None),
        ("ShiftLeft", None),
        ("Keyw", None),
        ("KeyAB", None),
        ("", None),
    ];
    for (code, want) in cases {
        assert_eq!(key_from_browser_code(code).as_deref(), want, "{code}");
    }
    // Every key the built-in file binds can be typed in a browser.
    let codes: Vec<String> = ('A'..='Z')
        .map(|c| format!("Key{c}"))
        .chain(('0'..='9').map(|c| format!("Digit{c}")))
        .chain(
            [
                "ArrowUp",
                "ArrowDown",
                "ArrowLeft",
                "ArrowRight",
                "PageUp",
                "PageDown",
                "Home",
                "End",
                "Space",
                "Enter",
                "Tab",
                "Backspace",
                "Escape",
                "BracketLeft",
                "BracketRight",
                "Comma",
                "Period",
                "Minus",
                "Equal",
            ]
            .map(str::to_owned),
        )
        .collect();
    let typed: Vec<String> = codes
        .iter()
        .filter_map(|c| key_from_browser_code(c))
        .collect();
    let mapping = Mapping::builtin();
    for section in mapping.sections.values() {
        for key in section.keys.keys() {
            assert!(typed.contains(key), "{key} cannot be typed in a browser");
            assert!(is_key_name(key));
        }
    }
    for k in &typed {
        assert!(is_key_name(k), "{k}");
    }
    assert!(!is_key_name("f0") && !is_key_name("f13") && !is_key_name("ctrl") && !is_key_name("W"));
}

#[test]
fn legends_show_only_what_the_space_moves() {
    let franka = mapper(robot("franka", ActionKind::EndEffectorDelta)).legend();
    assert!(
        franka
            .iter()
            .any(|(k, w)| k == "s,down/w,up" && w == "toward/away"),
        "{franka:?}"
    );
    assert!(franka.iter().any(|(_, w)| w == "up/down"), "{franka:?}");
    let planar = mapper(robot("planar2", ActionKind::EndEffectorDelta)).legend();
    assert!(
        !planar
            .iter()
            .any(|(_, w)| w == "up/down" || w.starts_with("roll")),
        "{planar:?}"
    );
    assert!(
        !planar.iter().any(|(_, w)| w.starts_with("gripper")),
        "{planar:?}"
    );
    let pendulum = mapper(robot("pendulum", ActionKind::JointEfforts)).legend();
    assert!(
        pendulum
            .iter()
            .any(|(k, w)| k == "a,left/d,right"
                && w == "torque counter-clockwise/torque clockwise"),
        "{pendulum:?}"
    );
    let joints = mapper(robot("ur5", ActionKind::JointPositions)).legend();
    assert!(
        joints
            .iter()
            .any(|(_, w)| w.contains("select joint (now 1 shoulder_pan_joint)")),
        "{joints:?}"
    );
    let cartpole = mapper(robot("cartpole", ActionKind::Discrete { n: 2 })).pad_legend();
    assert!(
        cartpole
            .iter()
            .any(|(k, w)| k == "left_x" && w.starts_with("push cart right")),
        "{cartpole:?}"
    );
}
