//! The archiver's commit decision (`archive_episode`, what its writer thread runs for every
//! request): a clean episode is committed as passed; a defective one is committed too, in
//! quarantine with its reasons, visible in `info`; a structurally broken one is refused; one
//! whose provenance does not hold is refused and nothing of it is stored.

#![allow(clippy::unwrap_used)]

use corral_archiver::{Archived, CoordinatorTrust, Trust, archive_episode};
use corral_dataset::validate::GateConfig;
use corral_dataset::{DatasetReader, DatasetWriter, Validation, WriterOptions};
use corral_wire::auth::{SessionGrant, SignedGrant, SigningKey, hash};
use corral_wire::coordinator_to_worker::SessionLimits;
use corral_wire::provenance::{Signed, WorkerKey, WorkerKeyList};
use corral_wire::record::{
    ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;
use corral_wire::worker_to_archiver::SignedEpisode;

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
            seed: 1 + id[4..].parse::<u64>().unwrap(),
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

/// The keys of one site, and the grant of session `s1` (alice, pendulum, seed base 1) on
/// `worker-1`.
struct Site {
    coordinator: SigningKey,
    worker: SigningKey,
    archiver: SigningKey,
    grant: SignedGrant,
    worker_keys: Signed<WorkerKeyList>,
}

impl Site {
    fn new(seed: u8) -> Site {
        let coordinator = SigningKey::from_seed([seed; 32]);
        let worker = SigningKey::from_seed([seed + 1; 32]);
        let archiver = SigningKey::from_seed([seed + 2; 32]);
        let grant = coordinator
            .sign_grant(SessionGrant {
                operator_id: "alice".into(),
                proficiency: "better".into(),
                session_id: "s1".into(),
                worker_id: "worker-1".into(),
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                seed_base: 1,
                max_episodes: 10,
                lockstep: false,
                control_rate_hz: 50.0,
                limits: SessionLimits::NONE,
                env_options_hash: hash(b""),
                capability_hash: [0; 32],
                event_key_hash: [0; 32],
                archiver_key: archiver.public(),
                worker_key: worker.public(),
                issued_at_ns: 1_760_000_000_000_000_000,
                expires_at_ns: 1_760_000_060_000_000_000,
            })
            .unwrap();
        let worker_keys = coordinator
            .sign_statement(WorkerKeyList {
                issued_at_ns: 1_760_000_000_000_000_000,
                keys: vec![WorkerKey {
                    worker_id: "worker-1".into(),
                    key: worker.public(),
                    valid_from_ns: 0,
                    valid_until_ns: None,
                    bound_by: "first-use".into(),
                }],
            })
            .unwrap();
        Site {
            coordinator,
            worker,
            archiver,
            grant,
            worker_keys,
        }
    }

    /// `record` as the worker sends it: signed under the session's grant.
    fn sign(&self, record: EpisodeRecord) -> SignedEpisode {
        let index = record.meta.episode_id[4..].parse().unwrap();
        SignedEpisode::sign(
            record,
            index,
            self.grant.clone(),
            &self.worker,
            self.worker_keys.clone(),
            vec![],
            1_760_000_100_000_000_000,
        )
        .unwrap()
    }

    fn trust(&self) -> Trust {
        Trust::new(&CoordinatorTrust::Pinned(self.coordinator.public())).unwrap()
    }
}

fn committed(archived: &Archived) -> bool {
    matches!(archived, Archived::Committed { written: true, .. })
}

#[test]
fn a_defective_episode_is_committed_in_quarantine_with_its_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let gate = GateConfig::default();
    let mut writer = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    let site = Site::new(1);
    let mut trust = site.trust();
    let mut archive = |record: &EpisodeRecord| {
        archive_episode(
            &mut writer,
            &site.sign(record.clone()),
            &gate,
            &site.archiver,
            &mut trust,
        )
        .unwrap()
    };

    let good = episode("s1-e000", 10);
    assert!(committed(&archive(&good)));
    let mut bad = episode("s1-e001", 10);
    bad.steps[4].action_executed[0] = 7.5; // the pendulum's motor gives ±2 N·m
    let Archived::Quarantined {
        written,
        reasons,
        receipt,
    } = archive(&bad)
    else {
        panic!("not quarantined");
    };
    assert!(written);
    assert!(receipt.receipt.quarantined);
    assert_eq!(reasons.len(), 1);
    assert!(
        reasons[0].starts_with("action_out_of_bounds:"),
        "{reasons:?}"
    );
    // A re-send is recognised, and still quarantined (so it is never counted).
    assert!(matches!(
        archive(&bad),
        Archived::Quarantined { written: false, .. }
    ));
    // Structure the dataset cannot use is refused, not quarantined.
    let mut broken = episode("s1-e002", 10);
    broken.steps[3].index = 9;
    assert!(matches!(archive(&broken), Archived::Refused { .. }));
    // NaN cannot be stored at all (the format has no NaN): refused.
    let mut nan = episode("s1-e003", 10);
    nan.steps[2].reward = f64::NAN;
    assert!(matches!(archive(&nan), Archived::Refused { .. }));
    // Timestamps going backwards are a quality defect, not a structural one: quarantined.
    let mut late = episode("s1-e004", 10);
    late.steps[5].times.worker_wall_ns = late.steps[4].times.worker_wall_ns;
    assert!(matches!(
        archive(&late),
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

/// The same demonstration arriving again under another session (here: a coordinator restored
/// from an old state granted the same seed base twice) is kept in quarantine as a content
/// duplicate naming the first copy, and never counted; the first copy is untouched.
#[test]
fn the_same_demonstration_under_another_id_is_quarantined_as_a_content_duplicate() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let gate = GateConfig::default();
    let mut writer = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    let site = Site::new(1);
    let mut trust = site.trust();
    let first = episode("s1-e000", 10);
    let archived = archive_episode(
        &mut writer,
        &site.sign(first.clone()),
        &gate,
        &site.archiver,
        &mut trust,
    )
    .unwrap();
    assert!(committed(&archived));

    let mut again = site.grant.grant.clone();
    again.session_id = "s2".into();
    let second_site = Site {
        grant: site.coordinator.sign_grant(again).unwrap(),
        coordinator: SigningKey::from_seed([1; 32]),
        worker: SigningKey::from_seed([2; 32]),
        archiver: SigningKey::from_seed([3; 32]),
        worker_keys: site.worker_keys.clone(),
    };
    let mut copy = first.clone();
    copy.meta.episode_id = "s2-e000".into();
    copy.meta.session_id = "s2".into();
    for s in &mut copy.steps {
        s.episode_id = "s2-e000".into();
        s.times.worker_wall_ns += 5_000_000_000;
    }
    let archived = archive_episode(
        &mut writer,
        &second_site.sign(copy.clone()),
        &gate,
        &site.archiver,
        &mut trust,
    )
    .unwrap();
    let Archived::Quarantined {
        written, reasons, ..
    } = archived
    else {
        panic!("not quarantined: {archived:?}");
    };
    assert!(written);
    assert_eq!(reasons.len(), 1, "{reasons:?}");
    assert!(
        reasons[0].starts_with("content_duplicate:") && reasons[0].contains("s1-e000"),
        "{reasons:?}"
    );
    // Re-sending the first copy is still a plain re-send, not a duplicate of itself.
    let archived = archive_episode(
        &mut writer,
        &site.sign(first),
        &gate,
        &site.archiver,
        &mut trust,
    )
    .unwrap();
    assert!(
        matches!(archived, Archived::Committed { written: false, .. }),
        "{archived:?}"
    );
    writer.finish().unwrap();
    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(
        reader.entry("s1-e000").unwrap().validation,
        Validation::Passed
    );
    assert!(reader.entry("s2-e000").unwrap().validation.is_quarantined());
}

/// Every way an episode's provenance can fail is refused by the archiver, naming the check, and
/// nothing of it is stored; the untouched episode (the control) is committed, and the stored
/// dataset verifies offline against the site's coordinator key only.
#[test]
fn an_episode_whose_provenance_does_not_hold_is_refused_and_not_stored() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let gate = GateConfig::default();
    let mut writer = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    let site = Site::new(1);
    let other = Site::new(11);
    let mut trust = site.trust();
    let mut archive = |episode: &SignedEpisode| {
        archive_episode(&mut writer, episode, &gate, &site.archiver, &mut trust).unwrap()
    };
    let refused = |archived: Archived| match archived {
        Archived::Unproven(refusal) => refusal.check,
        other => panic!("not refused: {other:?}"),
    };

    // Re-tagged as bob after signing: the content no longer matches the statement.
    let mut retagged = site.sign(episode("s1-e000", 10));
    retagged.record.meta.operator_id = "bob".into();
    assert_eq!(refused(archive(&retagged)), "content_hash");
    // Re-tagged and re-signed by the worker (a compromised worker): the grant says alice.
    let mut bobs = episode("s1-e000", 10);
    bobs.meta.operator_id = "bob".into();
    assert_eq!(refused(archive(&site.sign(bobs))), "tags");
    // The grant says pendulum-swingup; an episode of another task under it is refused.
    let mut task = episode("s1-e000", 10);
    task.meta.task_id = "cartpole-balance".into();
    for step in &mut task.steps {
        step.task_id = "cartpole-balance".into();
    }
    assert_eq!(refused(archive(&site.sign(task))), "tags");
    // A seed other than seed_base + index.
    let mut seed = episode("s1-e000", 10);
    seed.meta.seed = 99;
    assert_eq!(refused(archive(&site.sign(seed))), "tags");
    // Signed by a key the grant does not name (an unknown worker key).
    let mut stranger = site.sign(episode("s1-e000", 10));
    stranger = SignedEpisode::sign(
        stranger.record,
        0,
        site.grant.clone(),
        &other.worker,
        site.worker_keys.clone(),
        vec![],
        0,
    )
    .unwrap();
    assert_eq!(refused(archive(&stranger)), "worker_key");
    // A whole chain from another coordinator (its grant, its worker, its list).
    let foreign = SignedEpisode {
        worker_keys: other.worker_keys.clone(),
        ..SignedEpisode::sign(
            episode("s1-e000", 10),
            0,
            other.grant.clone(),
            &other.worker,
            other.worker_keys.clone(),
            vec![],
            0,
        )
        .unwrap()
    };
    assert_eq!(refused(archive(&foreign)), "coordinator_key");
    // A truncated signature.
    let mut truncated = site.sign(episode("s1-e000", 10));
    truncated.statement.signature.truncate(63);
    assert_eq!(refused(archive(&truncated)), "statement_signature");
    // The worker's key retired (rotated) before the grant was issued: not listed for it.
    let mut retired = site.sign(episode("s1-e000", 10));
    let mut list = site.worker_keys.value.clone();
    list.keys[0].valid_until_ns = Some(site.grant.grant.issued_at_ns - 1);
    retired.worker_keys = site.coordinator.sign_statement(list).unwrap();
    assert_eq!(refused(archive(&retired)), "worker_keys");
    // A grant for another archiver.
    let mut elsewhere = site.sign(episode("s1-e000", 10));
    let mut grant = site.grant.grant.clone();
    grant.archiver_key = other.archiver.public();
    elsewhere = SignedEpisode::sign(
        elsewhere.record,
        0,
        site.coordinator.sign_grant(grant).unwrap(),
        &site.worker,
        site.worker_keys.clone(),
        vec![],
        0,
    )
    .unwrap();
    assert_eq!(refused(archive(&elsewhere)), "archiver_key");

    // The control: the same episode, untouched.
    assert!(committed(&archive(&site.sign(episode("s1-e000", 10)))));
    writer.finish().unwrap();
    assert_eq!(DatasetReader::open(&dir).unwrap().episodes().len(), 1);
    let anchors = corral_dataset::provenance::Anchors {
        coordinators: vec![corral_wire::provenance::TrustedKey::always(
            site.coordinator.public(),
        )],
        sites: vec![],
    };
    let report = corral_dataset::provenance::verify_dataset(&dir, &anchors).unwrap();
    assert_eq!(report.failed().count(), 0, "{:?}", report.episodes);
    let wrong = corral_dataset::provenance::Anchors {
        coordinators: vec![corral_wire::provenance::TrustedKey::always(
            other.coordinator.public(),
        )],
        sites: vec![],
    };
    let report = corral_dataset::provenance::verify_dataset(&dir, &wrong).unwrap();
    assert_eq!(report.failed().count(), 1);
}
