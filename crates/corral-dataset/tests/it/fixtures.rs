//! Hand-built episodes for the tests and the `write_sample` example (included by path from both,
//! and from the crate's unit tests, so one builder serves all of them).

// Each includer uses part of the builder. Unwraps only touch constant in-memory data (encoding a
// tiny PNG), where a failure is a bug in the fixture, not a condition to handle.
#![allow(dead_code, clippy::unwrap_used)]

use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeMeta, EpisodeOutcome, GripperState, ImageEncoding,
    ObjectState, Pose, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Floats that break naive encodings: not exactly representable in decimal, negative zero,
/// subnormal, extreme exponents.
pub const AWKWARD: [f64; 8] = [
    0.1 + 0.2,
    -0.0,
    5e-324,
    f64::MIN_POSITIVE,
    1.797_693_134_862_315_7e308,
    -1e-300,
    std::f64::consts::PI,
    123_456_789.123_456_79,
];

/// What varies between the episodes of a test.
#[derive(Debug, Clone)]
pub struct Spec<'a> {
    pub id: &'a str,
    pub operator: &'a str,
    pub embodiment: &'a str,
    pub task: &'a str,
    pub success: bool,
    pub steps: u32,
    /// Camera frames (PNG RGB, raw RGB, PNG depth) on every step.
    pub images: bool,
}

impl<'a> Spec<'a> {
    pub fn new(id: &'a str) -> Self {
        Spec {
            id,
            operator: "alice",
            embodiment: "panda",
            task: "pick-cube",
            success: true,
            steps: 4,
            images: true,
        }
    }
}

/// The seed an episode id gets, as the coordinator deals them: the session's seed base plus
/// the episode's index (the digits after the last `-e`), so that every fixture episode is its
/// own demonstration (a distinct content fingerprint) and the episodes of one session follow
/// their grant. Above 2^53, so that readers must keep u64 exact.
pub fn seed_of(id: &str) -> u64 {
    let (session, index) = match id.rsplit_once("-e") {
        Some((s, i)) if !i.is_empty() && i.bytes().all(|b| b.is_ascii_digit()) => {
            (s, i.parse::<u64>().unwrap_or(0))
        }
        _ => (id, 0),
    };
    // FNV-1a: stable across platforms and builds.
    let hash = session.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    (u64::MAX / 2) + (hash % (1 << 40)) * 1024 + index
}

/// A small real PNG, 8-bit RGB.
pub fn png_rgb8(width: u32, height: u32, seed: u8) -> Vec<u8> {
    let data: Vec<u8> = (0..width * height * 3)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect();
    encode_png(
        width,
        height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &data,
    )
}

/// A small real PNG, 16-bit grayscale (depth in mm).
pub fn png_depth16(width: u32, height: u32, seed: u16) -> Vec<u8> {
    let data: Vec<u8> = (0..width * height)
        .flat_map(|i| (500 + i as u16 * 7 + seed).to_be_bytes())
        .collect();
    encode_png(
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &data,
    )
}

fn encode_png(w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, w, h);
    encoder.set_color(color);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
    out
}

/// Raw RGB8 bytes of a `width × height` frame.
pub fn raw_rgb8(width: u32, height: u32, seed: u8) -> Vec<u8> {
    (0..width * height * 3)
        .map(|i| (i as u8).wrapping_mul(7) ^ seed)
        .collect()
}

/// Every action payload kind, in turn; `None` for step 0 (no action has arrived yet).
pub fn action_for(index: u32) -> Option<ActionPayload> {
    let x = f64::from(index);
    match index % 6 {
        0 => None,
        1 => Some(ActionPayload::JointPositions(vec![
            0.1 * x,
            -0.0,
            AWKWARD[2],
        ])),
        2 => Some(ActionPayload::EndEffectorDelta {
            translation: [0.01, -0.02, AWKWARD[0]],
            rotation: [0.0, std::f64::consts::FRAC_PI_8, -1e-9],
            gripper: Some(0.75),
        }),
        3 => Some(ActionPayload::Gripper(1.0 / 3.0)),
        4 => Some(ActionPayload::Discrete(index)),
        _ => Some(ActionPayload::JointEfforts(vec![
            AWKWARD[4],
            -AWKWARD[3],
            2.5,
        ])),
    }
}

pub fn episode(spec: &Spec<'_>) -> EpisodeRecord {
    let start_ns: u64 = 1_760_000_000_000_000_000 + u64::from(spec.id.len() as u32) * 1_000;
    let period_ns: u64 = 20_000_000;
    let joints = ["shoulder", "elbow", "wrist"];
    let steps = (0..spec.steps)
        .map(|i| {
            let x = f64::from(i);
            let wall = start_ns + u64::from(i) * period_ns;
            let images = if spec.images {
                vec![
                    CameraImage {
                        camera: "front".into(),
                        width: 4,
                        height: 3,
                        encoding: ImageEncoding::PngRgb8,
                        data: png_rgb8(4, 3, i as u8),
                    },
                    CameraImage {
                        camera: "wrist".into(),
                        width: 5,
                        height: 2,
                        encoding: ImageEncoding::RawRgb8,
                        data: raw_rgb8(5, 2, i as u8),
                    },
                    CameraImage {
                        camera: "depth".into(),
                        width: 3,
                        height: 3,
                        encoding: ImageEncoding::PngDepthMm16,
                        data: png_depth16(3, 3, i as u16),
                    },
                ]
            } else {
                Vec::new()
            };
            Step {
                episode_id: spec.id.into(),
                task_id: spec.task.into(),
                index: i,
                times: StepTimes {
                    sim_time_s: 0.02 * (x + 1.0),
                    worker_wall_ns: wall,
                    operator_sent_ns: (i > 0).then(|| wall - 3_000_000),
                    worker_received_ns: (i > 0).then(|| wall - 1_000_000),
                },
                state: RobotState {
                    joint_positions: vec![AWKWARD[(i as usize) % 8], 0.5 * x, -0.0],
                    joint_velocities: vec![1e-7 * x, AWKWARD[5], 0.0],
                    // Every other step has no pose, so both cases are covered.
                    ee_pose: (i % 2 == 0).then(|| Pose {
                        position: [0.3 + 0.001 * x, -0.1, AWKWARD[0]],
                        orientation: [
                            0.0,
                            0.0,
                            std::f64::consts::FRAC_1_SQRT_2,
                            std::f64::consts::FRAC_1_SQRT_2,
                        ],
                    }),
                },
                gripper: (i % 3 != 2).then(|| GripperState {
                    width_m: 0.04 - 0.001 * x,
                    force_n: AWKWARD[6] * x,
                }),
                action_commanded: action_for(i),
                action_seq: (i > 0).then(|| u64::from(i) + 100),
                action_executed: vec![0.25 * x, AWKWARD[1], AWKWARD[7]],
                reward: if i + 1 == spec.steps && spec.success {
                    1.0
                } else {
                    -0.01 * x
                },
                success: i + 1 == spec.steps && spec.success,
                images,
                objects: vec![ObjectState {
                    name: "cube".into(),
                    pose: Pose {
                        position: [0.5, x, 0.02],
                        orientation: [0.0, 0.0, 0.0, 1.0],
                    },
                }],
            }
        })
        .collect();
    EpisodeRecord {
        meta: EpisodeMeta {
            episode_id: spec.id.into(),
            task_id: spec.task.into(),
            operator_id: spec.operator.into(),
            proficiency: "better".into(),
            embodiment: spec.embodiment.into(),
            instruction:
                "Pick up the red cube and place it in the bin — gently, \"quoted\" & ünïcode".into(),
            control_rate_hz: 50.0,
            seed: seed_of(spec.id),
            success: spec.success,
            outcome: if spec.success {
                EpisodeOutcome::Success
            } else {
                EpisodeOutcome::Failure
            },
            length: spec.steps,
            started_at_ns: start_ns,
            ended_at_ns: start_ns + u64::from(spec.steps) * period_ns,
            session_id: spec.id.split('-').next().unwrap_or("s").into(),
            worker_id: "worker-1".into(),
            software_version: "0.1.0".into(),
            joint_names: joints.iter().map(|j| j.to_string()).collect(),
            action_space: ActionSpace {
                kind: ActionKind::EndEffectorDelta,
                low: vec![f64::NEG_INFINITY, -0.05, -0.05],
                high: vec![f64::INFINITY, 0.05, AWKWARD[0]],
                names: vec!["dx".into(), "dy".into(), "dz".into()],
            },
            env_config: r#"{"task_id":"pick-cube","embodiment":"franka"}"#.into(),
            lockstep: false,
        },
        steps,
    }
}

/// Images, poses, gripper and every action kind (use at least 6 steps to see all of them).
pub fn full_episode(id: &str, steps: u32) -> EpisodeRecord {
    episode(&Spec {
        steps,
        ..Spec::new(id)
    })
}

/// One step, no images: the smallest episode, with a discrete action space.
pub fn minimal_episode(id: &str) -> EpisodeRecord {
    let mut e = episode(&Spec {
        steps: 1,
        images: false,
        success: false,
        embodiment: "cartpole",
        task: "cartpole-balance",
        ..Spec::new(id)
    });
    e.meta.action_space = ActionSpace {
        kind: ActionKind::Discrete { n: 2 },
        low: vec![],
        high: vec![],
        names: vec!["push".into()],
    };
    e.meta.outcome = EpisodeOutcome::Aborted;
    e.meta.proficiency = String::new();
    e
}
