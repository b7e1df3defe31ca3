//! The archiver's commit decision (`archive_episode`, what its writer thread runs for every
//! request): a clean episode is committed as passed; a defective one is committed too, in
//! quarantine with its reasons, visible in `info`; a structurally broken one is refused.

use corral_archiver::{Archived, archive_episode};
use corral_dataset::validate::GateConfig;
use corral_dataset::{DatasetReader, DatasetWriter, Validation, WriterOptions};
use corral_wire::record::{
    ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

fn episode(id: &str, steps: u32) -> EpisodeRecord {
    let start: u64 = 1_760_000_000_000_000_000;
    let steps: Vec<Step> = (0..steps)
        .map(|i| {
            let wall = start + u64::from(i + 1) * 20_000_000;
            Step {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                index: i,
                times: StepTimes {
                    sim_time_s: 0.02 * f64::from(i + 1),
                    worker_wall_ns: wall,
                    operator_sent_ns: Some(wall - 2),
                    worker_received_ns: Some(wall - 1),
                },
                state: RobotState {
                    joint_positions: vec![0.01 * f64::from(i)],
                    joint_velocities: vec![0.5],
                    ee_pose: None,
                },
                gripper: None,
                action_commanded: Some(ActionPayload::JointEfforts(vec![1.0])),
                action_seq: Some(u64::from(i) + 1),
                action_executed: vec![1.0],
                reward: -1.0,
                success: false,
                images: vec![],
                objects: vec![],
            }
        })
        .collect();
    EpisodeRecord {
        meta: EpisodeMeta {
            episode_id: id.into(),
            task_id: "pendulum-swingup".into(),
            operator_id: "alice".into(),
            proficiency: "better".into(),
            embodiment: "pendulum".into(),
            instruction: "swing the pendulum up".into(),
            control_rate_hz: 50.0,
            seed: 1,
            success: false,
            outcome: EpisodeOutcome::Truncated,
            length: steps.len() as u32,
            started_at_ns: start,
            ended_at_ns: start + 1_000_000_000,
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

#[test]
fn a_defective_episode_is_committed_in_quarantine_with_its_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let gate = GateConfig::default();
    let mut writer = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();

    let good = episode("s1-e000", 10);
    assert_eq!(
        archive_episode(&mut writer, &good, &gate).unwrap(),
        Archived::Committed { written: true }
    );
    let mut bad = episode("s1-e001", 10);
    bad.steps[4].action_executed[0] = 7.5; // the pendulum's motor gives ±2 N·m
    let Archived::Quarantined { written, reasons } =
        archive_episode(&mut writer, &bad, &gate).unwrap()
    else {
        panic!("not quarantined");
    };
    assert!(written);
    assert_eq!(reasons.len(), 1);
    assert!(
        reasons[0].starts_with("action_out_of_bounds:"),
        "{reasons:?}"
    );
    // A re-send is recognised, and still quarantined (so it is never counted).
    assert!(matches!(
        archive_episode(&mut writer, &bad, &gate).unwrap(),
        Archived::Quarantined { written: false, .. }
    ));
    // Structure the dataset cannot use is refused, not quarantined.
    let mut broken = episode("s1-e002", 10);
    broken.steps[3].index = 9;
    assert!(matches!(
        archive_episode(&mut writer, &broken, &gate).unwrap(),
        Archived::Refused { .. }
    ));
    // NaN cannot be stored at all (the format has no NaN): refused.
    let mut nan = episode("s1-e003", 10);
    nan.steps[2].reward = f64::NAN;
    assert!(matches!(
        archive_episode(&mut writer, &nan, &gate).unwrap(),
        Archived::Refused { .. }
    ));
    // Timestamps going backwards are a quality defect, not a structural one: quarantined.
    let mut late = episode("s1-e004", 10);
    late.steps[5].times.worker_wall_ns = late.steps[4].times.worker_wall_ns;
    assert!(matches!(
        archive_episode(&mut writer, &late, &gate).unwrap(),
        Archived::Quarantined { written: true, .. }
    ));
    writer.finish().unwrap();

    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 3);
    assert_eq!(
        reader.entry("s1-e000").unwrap().validation,
        Validation::Passed
    );
    let entry = reader.entry("s1-e001").unwrap();
    assert_eq!(entry.validation, Validation::Quarantined(reasons.clone()));
    // Kept whole: the quarantined episode reads back exactly.
    assert_eq!(reader.read_episode("s1-e001").unwrap(), bad);
    let info = reader.info().unwrap();
    assert_eq!((info.passed, info.quarantined), (1, 2));
    assert_eq!(info.quarantine_reasons["action_out_of_bounds"], 1);
    assert_eq!(info.quarantine_reasons["non_monotonic_time"], 1);
    let text = info.to_string();
    assert!(text.contains("1 passed, 2 quarantined"), "{text}");
    assert!(text.contains("action_out_of_bounds"), "{text}");
}
