//! Datasets recorded from the real simulator for the tests.

use std::path::Path;

use corral_bc::compare::record_episode;
use corral_dataset::{DatasetWriter, WriterOptions};
use corral_sim::EnvConfig;
use corral_sim::scripted::{OperatorProfile, ScriptedOperator};
use corral_wire::record::{ActionKind, EpisodeMeta, Step, StepTimes};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// The planar arm reaching task with default (randomised) options.
pub fn reach() -> EnvConfig {
    EnvConfig::on("reach", "planar2")
}

/// `n` episodes of `profile` on `config`, seeds `seed0..seed0 + n`.
pub fn scripted(
    config: &EnvConfig,
    profile: &OperatorProfile,
    operator: &str,
    seed0: u64,
    n: u32,
) -> Vec<EpisodeRecord> {
    let mut env = corral_sim::build_env(config).unwrap();
    let mut bot = ScriptedOperator::new(config, 11, profile).unwrap();
    (0..n)
        .map(|i| {
            record_episode(
                config,
                env.as_mut(),
                &mut bot,
                seed0 + u64::from(i),
                operator,
                profile.proficiency.as_str(),
                i,
            )
            .unwrap()
        })
        .collect()
}

/// `n` episodes of uniformly random actions on `config`.
pub fn random(config: &EnvConfig, operator: &str, seed0: u64, n: u32) -> Vec<EpisodeRecord> {
    let mut env = corral_sim::build_env(config).unwrap();
    let spec = env.spec().clone();
    let space = spec.action_space.clone();
    let mut state = 0x1234_5678_9abc_def1u64 ^ seed0;
    let mut unit = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = Vec::new();
    for i in 0..n {
        let seed = seed0 + u64::from(i);
        let episode_id = format!("bc-{operator}-e{i:03}");
        let mut observed = env.reset(seed);
        let mut steps = Vec::new();
        loop {
            let v: Vec<f64> = space
                .low
                .iter()
                .zip(&space.high)
                .map(|(l, h)| l + (h - l) * unit())
                .collect();
            let action = match space.kind {
                ActionKind::EndEffectorDelta => ActionPayload::EndEffectorDelta {
                    translation: [v[0], v[1], v[2]],
                    rotation: [v[3], v[4], v[5]],
                    gripper: v.get(6).copied(),
                },
                ActionKind::JointEfforts => ActionPayload::JointEfforts(v),
                _ => ActionPayload::JointPositions(v),
            };
            let r = env.step(Some(&action)).unwrap();
            let index = steps.len() as u32;
            steps.push(Step {
                episode_id: episode_id.clone(),
                task_id: spec.task_id.clone(),
                index,
                times: StepTimes {
                    sim_time_s: r.observed.sim_time_s,
                    worker_wall_ns: 1,
                    operator_sent_ns: Some(1),
                    worker_received_ns: Some(1),
                },
                state: observed.state,
                gripper: observed.gripper,
                action_commanded: Some(action),
                action_seq: Some(u64::from(index) + 1),
                action_executed: r.executed.clone(),
                reward: r.reward,
                success: r.success,
                images: vec![],
                objects: observed.objects,
            });
            let done = r.done();
            let success = r.success;
            let outcome = r.outcome();
            observed = r.observed;
            if done {
                out.push(EpisodeRecord {
                    meta: EpisodeMeta {
                        episode_id,
                        task_id: spec.task_id.clone(),
                        operator_id: operator.into(),
                        proficiency: String::new(),
                        embodiment: spec.embodiment.clone(),
                        instruction: spec.instruction.clone(),
                        control_rate_hz: spec.control_rate_hz,
                        seed,
                        success,
                        outcome: outcome.unwrap(),
                        length: steps.len() as u32,
                        started_at_ns: 1,
                        ended_at_ns: 2,
                        session_id: format!("bc-{operator}"),
                        worker_id: "test".into(),
                        software_version: corral_wire::SOFTWARE_VERSION.into(),
                        joint_names: spec.joint_names.clone(),
                        action_space: space.clone(),
                        env_config: config.to_json(),
                        lockstep: true,
                    },
                    steps,
                });
                break;
            }
        }
    }
    out
}

/// Writes `episodes` to a new dataset at `dir`.
pub fn write(dir: &Path, episodes: &[EpisodeRecord]) {
    let mut writer = DatasetWriter::create_or_open(dir, WriterOptions::default()).unwrap();
    for e in episodes {
        writer.commit(e).unwrap();
    }
    writer.finish().unwrap();
}
