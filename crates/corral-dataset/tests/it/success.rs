//! Success re-derived from the recorded state, and executed joint targets against the URDF's
//! joint limits: on episodes the real simulator recorded for every built-in task, the gate
//! finds nothing; a success claim the recorded state does not support and a joint target past
//! its limit are each flagged with their code.

use corral_dataset::validate::{Defect, GateConfig, JointLimits, check_episode_with};
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::gate::recorded_from_sim;

fn limits_of(e: &EpisodeRecord) -> JointLimits {
    let robot = corral_sim::embodiment::find(&e.meta.embodiment).unwrap();
    JointLimits::from_urdf(&robot.urdf_text, &e.meta.joint_names).unwrap()
}

/// A successful expert episode of `task`, with the seed that made it.
fn successful(task: &str) -> EpisodeRecord {
    for seed in 1..12 {
        let e = recorded_from_sim(task, "s9-e000", seed, true);
        if e.meta.success {
            return e;
        }
    }
    panic!("the {task} expert never succeeded in 11 seeds");
}

fn flags(e: &EpisodeRecord) -> Vec<Defect> {
    let report = check_episode_with(e, &GateConfig::default(), Some(&limits_of(e)));
    report.defects()
}

#[test]
fn recorded_episodes_of_every_task_pass_with_success_rederived() {
    let mut successes = 0;
    for task in corral_sim::tasks() {
        for seed in [1, 2, 3] {
            let e = recorded_from_sim(task, "s9-e000", seed, true);
            let report = check_episode_with(&e, &GateConfig::default(), Some(&limits_of(&e)));
            assert!(
                report.passed(),
                "{task} seed {seed}: {:#?}",
                report.findings
            );
            assert!(
                !report
                    .skipped
                    .iter()
                    .any(|s| s.contains("success re-derivation")),
                "{task}: {:?}",
                report.skipped
            );
            successes += u32::from(e.meta.success);
        }
    }
    // The check was exercised on successful episodes, not only on failures.
    assert!(successes >= 8, "{successes} successful episodes");
}

#[test]
fn a_success_the_recorded_arm_state_never_reached_is_contradicted() {
    for (task, object) in [("lift", "cube"), ("push", "block"), ("pick-place", "cube")] {
        let mut e = successful(task);
        assert!(flags(&e).is_empty(), "{task}: {:?}", flags(&e));
        // The object never moves from where it started; tag, outcome and flags still say success.
        let rest = e.steps[0]
            .objects
            .iter()
            .find(|o| o.name == object)
            .unwrap()
            .pose;
        for step in &mut e.steps {
            step.objects
                .iter_mut()
                .find(|o| o.name == object)
                .unwrap()
                .pose = rest;
        }
        assert_eq!(flags(&e), vec![Defect::SuccessContradicted], "{task}");
    }
    let mut e = successful("reach");
    let last = e.steps.last().unwrap();
    let target = last
        .objects
        .iter()
        .find(|o| o.name == "target")
        .unwrap()
        .pose
        .position;
    for step in &mut e.steps {
        let ee = step.state.ee_pose.as_mut().unwrap();
        ee.position = [target[0] + 0.25, target[1], target[2]];
    }
    assert_eq!(flags(&e), vec![Defect::SuccessContradicted], "reach");
}

#[test]
fn a_success_the_recorded_classic_state_never_reached_is_contradicted() {
    // Pendulum: one step inside the final hold not upright.
    let mut e = successful("pendulum-swingup");
    let k = e.steps.len() - 3;
    e.steps[k].state.joint_positions[0] += 1.0;
    assert_eq!(flags(&e), vec![Defect::SuccessContradicted]);
    // A step just before the hold may be anything (the hold starts after it).
    let mut e = successful("pendulum-swingup");
    let before_hold = e.steps.len() - corral_wire::tasks::PENDULUM_HOLD_STEPS as usize;
    e.steps[before_hold].state.joint_positions[0] += 1.0;
    assert!(flags(&e).is_empty(), "{:?}", flags(&e));
    // Cart-pole: the pole past 12° before the end.
    let mut e = successful("cartpole-balance");
    let k = e.steps.len() - 10;
    e.steps[k].state.joint_positions[1] = 0.5;
    assert_eq!(flags(&e), vec![Defect::SuccessContradicted]);
    // Cart-pole: cut short but still labelled a success.
    let mut e = successful("cartpole-balance");
    e.steps.truncate(400);
    e.meta.length = 400;
    assert_eq!(flags(&e), vec![Defect::SuccessContradicted]);
}

#[test]
fn an_executed_joint_target_past_its_urdf_limit_is_out_of_bounds() {
    for task in ["lift", "reach"] {
        let mut e = recorded_from_sim(task, "s9-e000", 2, true);
        let limits = limits_of(&e);
        assert!(flags(&e).is_empty(), "{task}: {:?}", flags(&e));
        let k = e.steps.len() / 2;
        e.steps[k].action_executed[1] = limits.upper[1] + 0.5;
        assert_eq!(flags(&e), vec![Defect::ActionOutOfBounds], "{task}");
        let report = check_episode_with(&e, &GateConfig::default(), Some(&limits));
        assert!(
            report.reasons()[0].contains(&format!("joint {}", e.meta.joint_names[1])),
            "{:?}",
            report.reasons()
        );
        // Without limits the gate cannot see it, and says so.
        let report = corral_dataset::validate::check_episode(&e, &GateConfig::default());
        assert!(report.passed());
        assert!(
            report
                .skipped
                .iter()
                .any(|s| s.contains("joint limits are not known")),
            "{:?}",
            report.skipped
        );
    }
}

#[test]
fn joint_limits_come_from_the_urdf_in_joint_name_order() {
    let robot = corral_sim::embodiment::find("franka").unwrap();
    let names: Vec<String> = robot.joints.iter().map(|j| j.name.clone()).collect();
    let limits = JointLimits::from_urdf(&robot.urdf_text, &names).unwrap();
    for (j, info) in robot.joints.iter().enumerate() {
        assert_eq!(
            (limits.lower[j], limits.upper[j]),
            (info.lower, info.upper),
            "{}",
            info.name
        );
    }
    let err = JointLimits::from_urdf(&robot.urdf_text, &["elbow_of_r2d2".to_owned()]).unwrap_err();
    assert!(err.contains("no joint \"elbow_of_r2d2\""), "{err}");
    assert!(JointLimits::from_urdf("<robot", &names).is_err());
}

#[test]
fn a_stored_dataset_is_judged_with_the_urdf_its_shard_holds() {
    use corral_dataset::{DatasetReader, DatasetWriter, EmbodimentDefinition, WriterOptions};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("d");
    let good = recorded_from_sim("reach", "s9-e000", 2, true);
    let mut bad = recorded_from_sim("reach", "s9-e001", 3, true);
    let limits = limits_of(&bad);
    bad.steps[4].action_executed[0] = limits.lower[0] - 1.0;
    let mut writer = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    writer.set_embodiment_resolver(|name| {
        let robot = corral_sim::embodiment::find(name).ok()?;
        Some(EmbodimentDefinition {
            name: robot.name,
            urdf: robot.urdf_text,
            declaration_json: "{}".into(),
        })
    });
    // The writer gives the archiver the limits of the URDF it will store.
    assert_eq!(writer.joint_limits(&good.meta), Some(Ok(limits.clone())));
    writer.commit(&good).unwrap();
    writer.commit(&bad).unwrap();
    let mut writer = Some(writer);
    for finished in [false, true] {
        if finished {
            writer.take().unwrap().finish().unwrap();
        }
        // Read back linearly (an open shard) and through the summary (a finished one).
        let reader = DatasetReader::open(&dir).unwrap();
        assert_eq!(reader.joint_limits(&good.meta), Some(Ok(limits.clone())));
        let verdicts =
            corral_dataset::verdicts::judge_dataset(&reader, &GateConfig::default(), &mut |_| {});
        let by_id: std::collections::BTreeMap<_, _> = verdicts
            .episodes
            .iter()
            .map(|v| (v.episode_id.as_str(), v.report.defects()))
            .collect();
        assert_eq!(
            by_id["s9-e000"],
            Vec::<Defect>::new(),
            "finished {finished}"
        );
        assert_eq!(
            by_id["s9-e001"],
            vec![Defect::ActionOutOfBounds],
            "finished {finished}"
        );
    }
    // A dataset whose shard has no URDF says the check was skipped.
    let plain = tmp.path().join("plain");
    let mut writer = DatasetWriter::create_or_open(&plain, WriterOptions::default()).unwrap();
    writer.commit(&bad).unwrap();
    writer.finish().unwrap();
    let reader = DatasetReader::open(&plain).unwrap();
    assert_eq!(reader.joint_limits(&bad.meta), None);
    let verdicts =
        corral_dataset::verdicts::judge_dataset(&reader, &GateConfig::default(), &mut |_| {});
    let v = &verdicts.episodes[0];
    assert!(v.passed, "{:?}", v.report.findings);
    assert!(
        v.report
            .skipped
            .iter()
            .any(|s| s.contains("joint limits are not known")),
        "{:?}",
        v.report.skipped
    );
}
