//! Tests of the joint states, transforms, embodiment definitions and standardized actions.

use super::*;
use crate::fixtures;

fn pose(p: [f64; 3], q: [f64; 4]) -> Option<Pose> {
    Some(Pose {
        position: p,
        orientation: q,
    })
}

fn steps_with(actions: Vec<Option<ActionPayload>>, poses: Vec<Option<Pose>>) -> Vec<Step> {
    let mut steps = fixtures::full_episode("s1-e000", actions.len() as u32).steps;
    for ((step, action), pose) in steps.iter_mut().zip(actions).zip(poses) {
        step.action_commanded = action;
        step.state.ee_pose = pose;
    }
    steps
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
}

#[test]
fn end_effector_delta_is_the_command_itself() {
    let cmd = |g| {
        Some(ActionPayload::EndEffectorDelta {
            translation: [0.01, -0.02, 0.03],
            rotation: [0.1, 0.0, -0.2],
            gripper: g,
        })
    };
    let p = pose([0.3, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]);
    let mut steps = steps_with(vec![cmd(Some(0.75)), cmd(None)], vec![p, p]);
    steps[0].gripper = Some(corral_wire::record::GripperState {
        width_m: 0.04,
        force_n: 0.0,
    });
    steps[1].gripper = steps[0].gripper;
    let a = standard_action(&steps, 0);
    assert_eq!(a.values, [0.01, -0.02, 0.03, 0.1, 0.0, -0.2, 0.75]);
    assert_eq!(a.mask, [true; 7]);
    // The last step still has its command; a command without gripper masks the gripper.
    let b = standard_action(&steps, 1);
    assert_eq!(b.mask, [true, true, true, true, true, true, false]);
    assert_eq!(b.values[6], 0.0);
    // Without a gripper in the state, a gripper command is masked out.
    steps[0].gripper = None;
    assert!(!standard_action(&steps, 0).mask[6]);
}

#[test]
fn other_kinds_use_the_realized_end_effector_motion() {
    let half = std::f64::consts::FRAC_1_SQRT_2;
    // From identity to 90° about z, moving +0.1 in x and −0.05 in z.
    let poses = vec![
        pose([0.3, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]),
        pose([0.4, 0.0, 0.15], [0.0, 0.0, half, half]),
        pose([0.4, 0.0, 0.15], [0.0, 0.0, half, half]),
    ];
    for action in [
        Some(ActionPayload::JointEfforts(vec![0.5])),
        Some(ActionPayload::JointPositions(vec![0.1, 0.2])),
        Some(ActionPayload::Discrete(2)),
        None,
    ] {
        let steps = steps_with(vec![action.clone(); 3], poses.clone());
        let a = standard_action(&steps, 0);
        assert!(
            close(
                &a.values,
                &[0.1, 0.0, -0.05, 0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0]
            ),
            "{action:?}: {a:?}"
        );
        assert_eq!(a.mask, [true, true, true, true, true, true, false]);
        // No motion between equal poses; the last step has no next pose.
        let b = standard_action(&steps, 1);
        assert!(close(&b.values, &[0.0; 7]) && b.mask[..6] == [true; 6]);
        assert_eq!(standard_action(&steps, 2), StandardAction::UNKNOWN);
    }
}

#[test]
fn the_rotation_takes_the_short_way_and_ignores_quaternion_sign() {
    // q and −q are the same orientation: no rotation.
    let r = rotation_between([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0]).unwrap();
    assert!(close(&r, &[0.0; 3]), "{r:?}");
    // 270° about +x is 90° about −x.
    let a = 3.0 * std::f64::consts::FRAC_PI_4;
    let r = rotation_between([0.0, 0.0, 0.0, 1.0], [a.sin(), 0.0, 0.0, a.cos()]).unwrap();
    assert!(
        close(&r, &[-std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
        "{r:?}"
    );
    // Composition is in the base frame: from 90° about z, a further 90° about x.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let qa = [0.0, 0.0, h, h];
    let qx = [h, 0.0, 0.0, h];
    // qb = qx ⊗ qa
    let qb = [
        qx[3] * qa[0] + qx[0] * qa[3] + qx[1] * qa[2] - qx[2] * qa[1],
        qx[3] * qa[1] - qx[0] * qa[2] + qx[1] * qa[3] + qx[2] * qa[0],
        qx[3] * qa[2] + qx[0] * qa[1] - qx[1] * qa[0] + qx[2] * qa[3],
        qx[3] * qa[3] - qx[0] * qa[0] - qx[1] * qa[1] - qx[2] * qa[2],
    ];
    let r = rotation_between(qa, qb).unwrap();
    assert!(close(&r, &[std::f64::consts::FRAC_PI_2, 0.0, 0.0]), "{r:?}");
    assert!(rotation_between([0.0; 4], qa).is_none());
}

#[test]
fn no_pose_masks_the_motion_and_a_gripper_action_sets_the_gripper() {
    let g = Some(ActionPayload::Gripper(0.25));
    let mut steps = steps_with(vec![g.clone(), g], vec![None, None]);
    for s in &mut steps {
        s.gripper = Some(corral_wire::record::GripperState {
            width_m: 0.02,
            force_n: 1.0,
        });
    }
    let a = standard_action(&steps, 0);
    assert_eq!(a.mask, [false, false, false, false, false, false, true]);
    assert_eq!(a.values, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25]);
    // No gripper in the state: nothing known at all.
    let steps = steps_with(vec![Some(ActionPayload::Gripper(0.25))], vec![None]);
    let mut steps = steps;
    steps[0].gripper = None;
    assert_eq!(standard_action(&steps, 0), StandardAction::UNKNOWN);
}

#[test]
fn joint_state_schema_is_valid_json_and_declares_every_field() {
    let schema: serde_json::Value = serde_json::from_str(JOINT_STATE_JSON_SCHEMA).unwrap();
    let episode = fixtures::full_episode("s1-e000", 3);
    let message = joint_state(&episode.steps[0], &episode.meta);
    let value = serde_json::to_value(&message).unwrap();
    for (k, _) in value.as_object().unwrap() {
        assert!(
            schema["properties"][k].is_object(),
            "{k} is not in the schema"
        );
    }
    for k in schema["required"].as_array().unwrap() {
        assert!(value.get(k.as_str().unwrap()).is_some(), "{k} missing");
    }
    assert_eq!(
        value["name"],
        serde_json::to_value(&episode.meta.joint_names).unwrap()
    );
    let wall = episode.steps[0].times.worker_wall_ns;
    assert_eq!(value["timestamp"]["sec"], wall / 1_000_000_000);
    assert_eq!(value["timestamp"]["nsec"], wall % 1_000_000_000);
}

/// Each shard holds one `embodiment/<name>` record per embodiment (before its first
/// episode), with the URDF attached when the resolver knows it; a new shard repeats them.
#[test]
fn shards_carry_each_embodiment_once_with_its_urdf_when_known() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let resolver = |name: &str| {
        (name == "panda").then(|| EmbodimentDefinition {
            name: name.to_owned(),
            urdf: "<robot name=\"panda\"><link name=\"base\"/></robot>".into(),
            declaration_json: "{\"joints\":[\"shoulder\"]}".into(),
        })
    };
    let open = || {
        let mut w =
            crate::DatasetWriter::create_or_open(&dir, crate::WriterOptions::default()).unwrap();
        w.set_embodiment_resolver(resolver);
        w
    };
    // Shard 0: two panda episodes and a cart-pole one; shard 1 (a new writer): panda again.
    let mut writer = open();
    writer
        .commit(&fixtures::full_episode("s1-e000", 2))
        .unwrap();
    writer
        .commit(&fixtures::full_episode("s1-e001", 3))
        .unwrap();
    writer
        .commit(&fixtures::minimal_episode("s1-e002"))
        .unwrap();
    writer.finish().unwrap();
    let mut writer = open();
    writer
        .commit(&fixtures::full_episode("s2-e000", 2))
        .unwrap();
    writer.finish().unwrap();
    for (index, name, urdf) in [
        (0, "panda", true),
        (0, "cartpole", false),
        (1, "panda", true),
    ] {
        let path = dir.join(crate::manifest::shard_file_name(index));
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let attachments: Vec<String> = summary
            .attachment_indexes
            .iter()
            .map(|a| a.name.clone())
            .collect();
        let metadata: Vec<String> = summary
            .metadata_indexes
            .iter()
            .map(|m| m.name.clone())
            .collect();
        let embodiment = embodiment_metadata_name(name);
        assert_eq!(
            metadata.iter().filter(|m| **m == embodiment).count(),
            1,
            "{metadata:?}"
        );
        // The embodiment record comes right before the episode's data.
        let at = metadata.iter().position(|m| *m == embodiment).unwrap();
        assert!(metadata[at + 1].starts_with(EPISODE_METADATA_PREFIX));
        let index = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == embodiment)
            .unwrap();
        let tags = mcap::read::metadata(&bytes, index).unwrap().metadata;
        // Only panda has a URDF: one attachment per shard.
        assert_eq!(attachments, [embodiment_attachment_name("panda")]);
        if urdf {
            let a = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
            assert_eq!(a.media_type, URDF_MEDIA_TYPE);
            assert!(a.data.starts_with(b"<robot name=\"panda\">"));
            assert_eq!(tags["source"], "definition");
            assert_eq!(tags["declaration"], "{\"joints\":[\"shoulder\"]}");
        } else {
            assert_eq!(tags["source"], "episode");
            assert!(!tags.contains_key("urdf_attachment"));
        }
    }
    // The records do not disturb reading the episodes back.
    let reader = crate::DatasetReader::open(&dir).unwrap();
    assert_eq!(
        reader.read_episode("s1-e000").unwrap(),
        fixtures::full_episode("s1-e000", 2)
    );
    assert_eq!(
        reader.read_episode("s1-e002").unwrap(),
        fixtures::minimal_episode("s1-e002")
    );
    assert_eq!(reader.episodes().len(), 4);
}

#[test]
fn embodiment_tags_with_and_without_a_definition() {
    let episode = fixtures::full_episode("s1-e000", 2);
    let bare = embodiment_tags(&episode.meta, None);
    assert_eq!(bare["name"], episode.meta.embodiment);
    assert_eq!(bare["source"], "episode");
    assert!(!bare.contains_key("urdf_attachment"));
    let names: Vec<String> = serde_json::from_str(&bare["joint_names"]).unwrap();
    assert_eq!(names, episode.meta.joint_names);
    let space: serde_json::Value = serde_json::from_str(&bare["action_space"]).unwrap();
    assert!(space["low"].is_array() && space["high"].is_array());
    let def = EmbodimentDefinition {
        name: episode.meta.embodiment.clone(),
        urdf: "<robot name=\"x\"/>".into(),
        declaration_json: "{\"joints\":[]}".into(),
    };
    let full = embodiment_tags(&episode.meta, Some(&def));
    assert_eq!(full["source"], "definition");
    assert_eq!(full["declaration"], "{\"joints\":[]}");
    assert_eq!(
        full["urdf_attachment"],
        format!("embodiment/{}.urdf", episode.meta.embodiment)
    );
}
