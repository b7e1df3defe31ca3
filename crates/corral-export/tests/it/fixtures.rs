//! Small datasets with everything an export carries: joints, end-effector pose, gripper,
//! objects, a camera, several operators, proficiencies, tasks and embodiments.

use std::path::Path;

use corral_dataset::{DatasetWriter, WriterOptions};
use corral_wire::record::*;
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

pub const W: u32 = 8;
pub const H: u32 = 6;

pub fn png(phase: u32) -> (Vec<u8>, Vec<u8>) {
    let mut raw = Vec::new();
    for y in 0..H {
        for x in 0..W {
            raw.extend([
                (x * 30 + phase) as u8,
                (y * 40) as u8,
                (phase * 7 % 256) as u8,
            ]);
        }
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, W, H);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().unwrap();
    w.write_image_data(&raw).unwrap();
    w.finish().unwrap();
    (out, raw)
}

/// An episode of `steps` steps on `embodiment` (2 joints), task `task`.
pub fn episode(
    id: &str,
    embodiment: &str,
    task: &str,
    operator: &str,
    proficiency: &str,
    steps: usize,
) -> EpisodeRecord {
    let seed = id.bytes().map(u64::from).sum::<u64>();
    let mut out = Vec::new();
    for i in 0..steps {
        let t = i as f64 * 0.1 + seed as f64 * 0.001;
        out.push(Step {
            episode_id: id.into(),
            task_id: task.into(),
            index: i as u32,
            times: StepTimes {
                sim_time_s: (i + 1) as f64 * 0.1,
                worker_wall_ns: 1_700_000_000_000_000_000 + i as u64 * 100_000_000,
                operator_sent_ns: (i > 0).then_some(1_700_000_000_000_000_000),
                worker_received_ns: (i > 0).then_some(1_700_000_000_000_000_001),
            },
            state: RobotState {
                joint_positions: vec![t.sin(), 0.5 * t],
                joint_velocities: vec![t.cos(), -0.25],
                ee_pose: Some(Pose {
                    position: [0.3 + t, 0.1, 0.2 - t],
                    orientation: [0.0, 0.0, 0.0, 1.0],
                }),
            },
            gripper: Some(GripperState {
                width_m: 0.04 - 0.001 * i as f64,
                force_n: i as f64,
            }),
            // The first step has no command yet.
            action_commanded: (i > 0).then(|| ActionPayload::JointPositions(vec![t, -t])),
            action_seq: (i > 0).then_some(i as u64),
            action_executed: vec![t, -t],
            reward: -(i as f64),
            success: i + 1 == steps,
            images: vec![CameraImage {
                camera: "front".into(),
                width: W,
                height: H,
                encoding: ImageEncoding::PngRgb8,
                data: png(i as u32 + seed as u32).0,
            }],
            objects: vec![ObjectState {
                name: "cube".into(),
                pose: Pose {
                    position: [0.5, -0.1 * t, 0.02],
                    orientation: [0.0, 0.0, 0.1, 0.99498743710662],
                },
            }],
        });
    }
    EpisodeRecord {
        meta: EpisodeMeta {
            episode_id: id.into(),
            task_id: task.into(),
            operator_id: operator.into(),
            proficiency: proficiency.into(),
            embodiment: embodiment.into(),
            instruction: format!("Do {task}"),
            control_rate_hz: 10.0,
            seed,
            success: true,
            outcome: EpisodeOutcome::Success,
            length: steps as u32,
            started_at_ns: 1_700_000_000_000_000_000,
            ended_at_ns: 1_700_000_001_000_000_000,
            session_id: "s1".into(),
            worker_id: "w1".into(),
            software_version: corral_wire::SOFTWARE_VERSION.into(),
            joint_names: vec!["shoulder".into(), "elbow".into()],
            action_space: ActionSpace {
                kind: ActionKind::JointPositions,
                low: vec![-3.0, -3.0],
                high: vec![3.0, 3.0],
                names: vec!["shoulder".into(), "elbow".into()],
            },
            env_config: "{\"task\":\"x\"}".into(),
            lockstep: true,
        },
        steps: out,
    }
}

/// Writes `episodes` as a dataset at `dir`.
pub fn write(dir: &Path, episodes: &[EpisodeRecord]) {
    let mut w = DatasetWriter::create_or_open(dir, WriterOptions::default()).unwrap();
    for e in episodes {
        w.commit(e).unwrap();
    }
    w.finish().unwrap();
}

/// One embodiment, two tasks, two operators (better, worse), three episodes of 5, 7, 4 steps.
pub fn single_embodiment() -> Vec<EpisodeRecord> {
    vec![
        episode("s1-e000", "arm", "reach", "alice", "better", 5),
        episode("s1-e001", "arm", "push", "bob", "worse", 7),
        episode("s1-e002", "arm", "reach", "bob", "worse", 4),
    ]
}

/// Two embodiments: adds a `crane` episode to [`single_embodiment`].
pub fn mixed() -> Vec<EpisodeRecord> {
    let mut v = single_embodiment();
    v.push(episode("s2-e000", "crane", "reach", "carol", "okay", 3));
    v
}
