//! `corral dataset augment`: copies reproducible from their seed, tagged with their provenance,
//! never confused with collected episodes (ids, `source` tag, the audit), each transform doing
//! what it says, and odd input refused or handled without a panic.

use std::path::Path;

use corral_dataset::augment::{
    AugmentRequest, Provenance, Transform, augment_dataset_with, augmented_id, is_augmented,
    is_derived_id,
};
use corral_dataset::validate::{GateConfig, check_episode};
use corral_dataset::{
    AuditOptions, CommitTags, DatasetReader, DatasetWriter, Validation, WriterOptions, audit_dir,
    augment_dataset, augment_episode, content_hash,
};
use corral_wire::record::{ImageEncoding, Pose};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::fixtures;
use crate::gate::{clean, recorded_from_sim};

fn t(spec: &str) -> Transform {
    Transform::parse(spec).unwrap()
}

/// Every transform at once.
fn all_transforms() -> Vec<Transform> {
    [
        "obs-noise:0.01",
        "action-noise:0.05",
        "subsample:2",
        "image-noise:4",
        "crop:0.25",
    ]
    .map(t)
    .to_vec()
}

fn rgb_pixels(image: &corral_wire::record::CameraImage) -> Vec<u8> {
    match image.encoding {
        ImageEncoding::RawRgb8 => image.data.clone(),
        ImageEncoding::PngRgb8 => {
            let decoder = png::Decoder::new(std::io::Cursor::new(&image.data));
            let mut reader = decoder.read_info().unwrap();
            let mut buf = vec![0; reader.output_buffer_size().unwrap()];
            let info = reader.next_frame(&mut buf).unwrap();
            assert_eq!((info.width, info.height), (image.width, image.height));
            assert_eq!(info.color_type, png::ColorType::Rgb);
            buf.truncate(info.buffer_size());
            buf
        }
        ImageEncoding::PngDepthMm16 => panic!("not an RGB frame"),
    }
}

/// A dataset `dir/name` of a simulated pendulum episode and two clean hand-built ones, the
/// second quarantined.
fn source_dataset(dir: &Path, name: &str) -> (std::path::PathBuf, Vec<EpisodeRecord>) {
    let episodes = vec![
        recorded_from_sim("pendulum-swingup", "s9-e000", 3, false),
        clean("s1-e000", 40),
        clean("s1-e001", 40),
    ];
    let path = dir.join(name);
    let mut w = DatasetWriter::create_or_open(&path, WriterOptions::default()).unwrap();
    for (i, e) in episodes.iter().enumerate() {
        let validation = if i == 2 {
            Validation::Quarantined(vec!["missing_frames: made up for the test".into()])
        } else {
            Validation::Passed
        };
        let tags = CommitTags {
            validation,
            ..CommitTags::default()
        };
        w.commit_with(e, &tags).unwrap();
    }
    w.finish().unwrap();
    (path, episodes)
}

#[test]
fn the_same_seed_gives_the_same_copy_and_another_seed_another() {
    let transforms = all_transforms();
    for source in [clean("s1-e000", 40), fixtures::full_episode("s2-e000", 12)] {
        let a = augment_episode(&source, &transforms, 7).unwrap();
        let b = augment_episode(&source, &transforms, 7).unwrap();
        assert_eq!(a, b);
        assert_eq!(content_hash(&a), content_hash(&b));
        let c = augment_episode(&source, &transforms, 8).unwrap();
        assert_ne!(content_hash(&a), content_hash(&c));
        assert_ne!(a.steps, {
            let mut s = c.steps.clone();
            s.iter_mut()
                .for_each(|s| s.episode_id.clone_from(&a.meta.episode_id));
            s
        });
        // The same seed on another episode draws other noise.
        let other = {
            let mut e = source.clone();
            e.meta.episode_id = "s7-e000".into();
            e.steps
                .iter_mut()
                .for_each(|s| s.episode_id = "s7-e000".into());
            augment_episode(&e, &transforms, 7).unwrap()
        };
        assert_ne!(
            a.steps[1].state.joint_positions,
            other.steps[1].state.joint_positions
        );
    }

    // Whole datasets: two runs with the same seed hold the same episodes, hash for hash.
    let tmp = tempfile::tempdir().unwrap();
    let (src, _) = source_dataset(tmp.path(), "src");
    let hashes = |dir: &Path| -> Vec<(String, String)> {
        let reader = DatasetReader::open(dir).unwrap();
        reader
            .entries()
            .iter()
            .map(|e| (e.meta.episode_id.clone(), e.content_hash.to_owned()))
            .collect()
    };
    let mut runs = Vec::new();
    for (name, seed) in [("a", 11), ("b", 11), ("c", 12)] {
        let out = tmp.path().join(name);
        augment_dataset(&src, &out, &transforms, 2, seed, false).unwrap();
        runs.push(hashes(&out));
    }
    assert_eq!(runs[0], runs[1]);
    assert_eq!(runs[0].len(), 6);
    let (ids_a, ids_c): (Vec<_>, Vec<_>) = (
        runs[0].iter().map(|(id, _)| id).collect(),
        runs[2].iter().map(|(id, _)| id).collect(),
    );
    assert_ne!(ids_a, ids_c);
    // Seed 12 is copy 1 of the run with seed 11 and copy 0 of the run with seed 12: the same
    // episode, the same content.
    for (id, hash) in &runs[2] {
        if id.ends_with("~s12") {
            assert!(runs[0].contains(&(id.clone(), hash.clone())), "{id}");
        }
    }
}

#[test]
fn copies_carry_provenance_and_originals_are_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, sources) = source_dataset(tmp.path(), "src");
    let source_hashes: Vec<String> = sources.iter().map(content_hash).collect();
    let out = tmp.path().join("out");
    let transforms = [t("obs-noise:0.01"), t("subsample:2")];
    let summary = augment_dataset(&src, &out, &transforms, 2, 100, true).unwrap();
    assert_eq!(summary.considered, 3);
    assert_eq!(summary.originals, 3);
    assert_eq!(summary.augmented.len(), 6);
    assert_eq!(summary.episodes, 9);
    assert_eq!(summary.augmentation, "obs-noise:0.01+subsample:2");

    // The input dataset is unchanged.
    let reader = DatasetReader::open(&src).unwrap();
    assert_eq!(reader.episodes().len(), 3);
    for (e, hash) in sources.iter().zip(&source_hashes) {
        assert_eq!(&reader.read_episode(&e.meta.episode_id).unwrap(), e);
        assert_eq!(reader.entry(&e.meta.episode_id).unwrap().content_hash, hash);
    }

    let reader = DatasetReader::open(&out).unwrap();
    let entries = reader.entries();
    let mut ids: Vec<&str> = entries.iter().map(|e| e.meta.episode_id.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 9, "ids are distinct");
    for (source, hash) in sources.iter().zip(&source_hashes) {
        let id = source.meta.episode_id.as_str();
        // The original, as it was.
        let original = reader.entry(id).unwrap();
        assert!(!is_augmented(&original));
        assert!(original.source.is_none());
        assert_eq!(original.content_hash, hash);
        assert_eq!(&reader.read_episode(id).unwrap(), source);
        // Its copies, with seeds 100 and 101.
        for seed in [100, 101] {
            let copy_id = augmented_id(id, &transforms, seed);
            assert_eq!(copy_id, format!("{id}~obs-noise:0.01+subsample:2~s{seed}"));
            assert!(is_derived_id(&copy_id));
            let entry = reader.entry(&copy_id).unwrap();
            assert!(is_augmented(&entry));
            let provenance = Provenance::from_tag(entry.source.unwrap()).unwrap();
            assert_eq!(
                provenance,
                Provenance {
                    dataset: src.display().to_string(),
                    episode_id: id.to_owned(),
                    content_hash: hash.clone(),
                    augmentation: "obs-noise:0.01+subsample:2".into(),
                    seed,
                }
            );
            // The raw tag, as a reader outside Rust sees it.
            let raw: serde_json::Value = serde_json::from_str(entry.source.unwrap()).unwrap();
            assert_eq!(raw["augmentation_seed"], seed.to_string());
            assert_eq!(raw["episode_id"], id);
            let copy = reader.read_episode(&copy_id).unwrap();
            // The written copy is exactly what augment_episode makes, hashed the writer's way.
            assert_eq!(copy, augment_episode(source, &transforms, seed).unwrap());
            assert_eq!(entry.content_hash, content_hash(&copy));
            // Who, what and where survive; the rate says it was subsampled.
            let (m, s) = (&copy.meta, &source.meta);
            assert_eq!(
                (
                    &m.operator_id,
                    &m.proficiency,
                    &m.task_id,
                    &m.embodiment,
                    m.success
                ),
                (
                    &s.operator_id,
                    &s.proficiency,
                    &s.task_id,
                    &s.embodiment,
                    s.success
                )
            );
            assert_eq!(m.control_rate_hz, s.control_rate_hz / 2.0);
            // Statistics are those of the copy's own steps.
            let stats = reader.episode_stats(&copy_id).unwrap();
            assert_eq!(stats.steps, copy.steps.len() as u64);
        }
    }
    // A copy of a quarantined episode stays in quarantine, whatever the gate says of it.
    let q = reader
        .entry(&augmented_id("s1-e001", &transforms, 100))
        .unwrap();
    assert!(q.validation.is_quarantined());
    assert!(
        q.validation
            .reasons()
            .iter()
            .any(|r| r.starts_with("source_quarantined: ") && r.contains("made up for the test")),
        "{:?}",
        q.validation
    );
    let passed = reader
        .entry(&augmented_id("s1-e000", &transforms, 100))
        .unwrap();
    assert_eq!(passed.validation, Validation::Passed);
}

#[test]
fn subsampling_keeps_every_kth_step() {
    let source = clean("s1-e000", 30);
    for k in [2u32, 3, 4, 7] {
        let copy =
            augment_episode(&source, &[Transform::TemporalSubsample { every: k }], 1).unwrap();
        let kept: Vec<usize> = (0..30).step_by(k as usize).collect();
        assert_eq!(copy.steps.len(), kept.len(), "k = {k}");
        assert_eq!(copy.meta.length as usize, kept.len());
        for (j, &i) in kept.iter().enumerate() {
            let (a, b) = (&copy.steps[j], &source.steps[i]);
            assert_eq!(a.index as usize, j);
            assert_eq!(a.episode_id, copy.meta.episode_id);
            // Everything else verbatim, the clocks included.
            assert_eq!(
                (
                    &a.times,
                    &a.state,
                    &a.action_commanded,
                    &a.action_executed,
                    a.reward,
                    &a.images
                ),
                (
                    &b.times,
                    &b.state,
                    &b.action_commanded,
                    &b.action_executed,
                    b.reward,
                    &b.images
                )
            );
        }
        assert_eq!(copy.meta.control_rate_hz, 50.0 / f64::from(k));
        // The wall clock shows the new rate, so the gate's rate check holds.
        let report = check_episode(&copy, &GateConfig::default());
        let rate = report.achieved_rate_hz.unwrap();
        assert!((rate - 50.0 / f64::from(k)).abs() < 1e-6, "k = {k}: {rate}");
        if copy.steps.len() >= 5 {
            assert!(report.passed(), "k = {k}: {:#?}", report.findings);
        }
    }
    // A factor larger than the episode keeps the first step; an empty episode stays empty.
    let one = augment_episode(&source, &[Transform::TemporalSubsample { every: 1000 }], 1).unwrap();
    assert_eq!(one.steps.len(), 1);
    assert_eq!(one.steps[0].times, source.steps[0].times);
    let empty = clean("s1-e009", 0);
    let copy = augment_episode(&empty, &all_transforms(), 1).unwrap();
    assert!(copy.steps.is_empty());
    assert_eq!(copy.meta.length, 0);
}

#[test]
fn action_perturbation_stays_within_the_action_space() {
    // Commanded 1.5 in [-2, 2]: noise of std 1 pushes half the steps past a bound.
    let source = clean("s1-e000", 200);
    let copy = augment_episode(&source, &[t("action-noise:1")], 3).unwrap();
    let (mut clipped, mut changed) = (0, 0);
    for (a, b) in copy.steps.iter().zip(&source.steps) {
        match (&a.action_commanded, &b.action_commanded) {
            (Some(ActionPayload::JointEfforts(x)), Some(ActionPayload::JointEfforts(y))) => {
                assert!((-2.0..=2.0).contains(&x[0]), "{x:?}");
                clipped += usize::from(x[0].abs() == 2.0);
                changed += usize::from(x[0] != y[0]);
                // Joint efforts are executed in the same coordinates: the same action.
                assert_eq!(a.action_executed, *x);
            }
            (None, None) => assert_eq!(a.action_executed, b.action_executed),
            other => panic!("action kinds changed: {other:?}"),
        }
        assert_eq!(a.state, b.state);
    }
    assert!(changed >= 190, "{changed}");
    assert!(clipped > 20, "{clipped} of 200 at a bound");
    let report = check_episode(&copy, &GateConfig::default());
    assert!(report.passed(), "{:#?}", report.findings);

    // Every payload kind of the full fixture (end-effector space with bounds on dx, dy, dz).
    let source = fixtures::full_episode("s2-e000", 24);
    let copy = augment_episode(&source, &[t("action-noise:0.5")], 3).unwrap();
    let space = &source.meta.action_space;
    for (a, b) in copy.steps.iter().zip(&source.steps) {
        match (&a.action_commanded, &b.action_commanded) {
            (
                Some(ActionPayload::EndEffectorDelta {
                    translation,
                    gripper,
                    ..
                }),
                Some(ActionPayload::EndEffectorDelta { .. }),
            ) => {
                for (d, v) in translation.iter().enumerate() {
                    assert!(space.low[d] <= *v && *v <= space.high[d], "dim {d}: {v}");
                }
                assert!(gripper.is_some_and(|g| (0.0..=1.0).contains(&g)));
                // The executed joint targets came from inverse kinematics: kept as recorded.
                assert_eq!(a.action_executed, b.action_executed);
            }
            (Some(ActionPayload::Gripper(g)), Some(ActionPayload::Gripper(_))) => {
                assert!((0.0..=1.0).contains(g));
            }
            (Some(ActionPayload::Discrete(x)), Some(ActionPayload::Discrete(y))) => {
                assert_eq!(x, y);
            }
            (Some(ActionPayload::JointPositions(x)), Some(ActionPayload::JointPositions(y))) => {
                assert_ne!(x, y);
                assert!(x[1] >= space.low[1] && x[1] <= space.high[1]);
            }
            (Some(ActionPayload::JointEfforts(_)), Some(ActionPayload::JointEfforts(_)))
            | (None, None) => {}
            other => panic!("action kinds changed: {other:?}"),
        }
    }
}

#[test]
fn observation_noise_touches_observations_only() {
    let std = 0.01;
    let source = clean("s1-e000", 2000);
    let copy = augment_episode(&source, &[Transform::ObservationNoise { std }], 5).unwrap();
    let mut diffs = Vec::new();
    for (a, b) in copy.steps.iter().zip(&source.steps) {
        diffs.push(a.state.joint_positions[0] - b.state.joint_positions[0]);
        diffs.push(a.state.joint_velocities[0] - b.state.joint_velocities[0]);
        let (pa, pb) = (a.state.ee_pose.unwrap(), b.state.ee_pose.unwrap());
        diffs.extend((0..3).map(|d| pa.position[d] - pb.position[d]));
        let norm: f64 = pa.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-12);
        // A rotation of about std rad: the quaternion moved by about std / 2 per axis.
        assert_ne!(pa.orientation, pb.orientation);
        assert!(angle_between(&pa, &pb) < 10.0 * std);
        assert_ne!(a.objects[0].pose, b.objects[0].pose);
        assert_eq!(
            (
                &a.times,
                &a.action_commanded,
                &a.action_executed,
                a.reward,
                &a.images
            ),
            (
                &b.times,
                &b.action_commanded,
                &b.action_executed,
                b.reward,
                &b.images
            )
        );
    }
    let n = diffs.len() as f64;
    let mean = diffs.iter().sum::<f64>() / n;
    let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
    // 10 000 draws: the mean within 4 standard errors, the sd within 5 %.
    assert!(mean.abs() < 4.0 * std / n.sqrt(), "mean {mean}");
    assert!((sd / std - 1.0).abs() < 0.05, "sd {sd}");

    // Gripper width and force stay non-negative.
    let source = fixtures::full_episode("s2-e000", 30);
    let copy = augment_episode(&source, &[t("obs-noise:0.5")], 5).unwrap();
    for (a, b) in copy.steps.iter().zip(&source.steps) {
        assert_eq!(a.gripper.is_some(), b.gripper.is_some());
        if let Some(g) = a.gripper {
            assert!(g.width_m >= 0.0 && g.force_n >= 0.0, "{g:?}");
        }
        assert_eq!(a.state.ee_pose.is_some(), b.state.ee_pose.is_some());
    }
}

/// Rotation angle between two unit quaternions, rad.
fn angle_between(a: &Pose, b: &Pose) -> f64 {
    let dot: f64 = a
        .orientation
        .iter()
        .zip(&b.orientation)
        .map(|(x, y)| x * y)
        .sum();
    2.0 * dot.abs().min(1.0).acos()
}

#[test]
fn image_transforms_change_rgb_frames_only() {
    let source = fixtures::full_episode("s2-e000", 6);
    for spec in ["image-noise:20", "crop:0.5"] {
        let copy = augment_episode(&source, &[t(spec)], 9).unwrap();
        let mut differ = 0;
        for (a, b) in copy.steps.iter().zip(&source.steps) {
            assert_eq!(a.state, b.state);
            assert_eq!(a.images.len(), b.images.len());
            for (x, y) in a.images.iter().zip(&b.images) {
                assert_eq!(
                    (&x.camera, x.width, x.height, x.encoding),
                    (&y.camera, y.width, y.height, y.encoding)
                );
                if x.encoding == ImageEncoding::PngDepthMm16 {
                    assert_eq!(x.data, y.data, "{spec}: depth frames are kept");
                    continue;
                }
                let (px, py) = (rgb_pixels(x), rgb_pixels(y));
                assert_eq!(px.len(), (x.width * x.height * 3) as usize);
                differ += usize::from(px != py);
            }
        }
        // Two RGB cameras on six steps; a 4×3 or 5×2 crop may by chance reproduce a frame
        // only if the frame is uniform, which the fixture's are not.
        assert!(differ >= 10, "{spec}: {differ} of 12 frames differ");
    }
    // No noise and no crop leave every pixel as it was.
    for spec in ["image-noise:0", "crop:0"] {
        let copy = augment_episode(&source, &[t(spec)], 9).unwrap();
        for (a, b) in copy.steps.iter().zip(&source.steps) {
            for (x, y) in a.images.iter().zip(&b.images) {
                if x.encoding != ImageEncoding::PngDepthMm16 {
                    assert_eq!(rgb_pixels(x), rgb_pixels(y), "{spec}");
                }
            }
        }
    }
    // An episode without images is fine; a frame that does not decode is an error naming it.
    let minimal = fixtures::minimal_episode("s3-e000");
    let copy = augment_episode(&minimal, &all_transforms(), 1).unwrap();
    assert_eq!(copy.steps.len(), 1);
    let mut broken = fixtures::full_episode("s2-e001", 3);
    broken.steps[1].images[0].data = b"not a png".to_vec();
    let err = augment_episode(&broken, &[t("crop:0.1")], 1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("s2-e001") && err.contains("steps[1]"), "{err}");
    assert!(
        err.contains("\"front\"") && err.contains("crop:0.1"),
        "{err}"
    );
}

#[test]
fn augmented_data_passes_the_gate_and_the_audit_does_not_count_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, _) = source_dataset(tmp.path(), "src");
    let out = tmp.path().join("out");
    let summary = augment_dataset(&src, &out, &all_transforms(), 3, 1, true).unwrap();
    assert_eq!(summary.augmented.len(), 9);
    // Only the copies of the quarantined source are quarantined.
    assert_eq!(summary.quarantined, 3);
    let reader = DatasetReader::open(&out).unwrap();
    for a in &summary.augmented {
        let entry = reader.entry(&a.episode_id).unwrap();
        let report = check_episode(
            &reader.read_episode(&a.episode_id).unwrap(),
            &GateConfig::default(),
        );
        assert!(report.passed(), "{}: {:#?}", a.episode_id, report.findings);
        assert_eq!(entry.validation.is_quarantined(), a.source == "s1-e001");
        assert_eq!(a.quarantined, a.source == "s1-e001");
    }

    let report = audit_dir(&out, &AuditOptions::default(), None, |_, _| {}).unwrap();
    assert_eq!(report.episodes, 3, "only the originals were collected");
    assert_eq!(report.augmented.len(), 9);
    let alice = report
        .operators
        .iter()
        .find(|o| o.operator_id == "alice")
        .unwrap();
    assert_eq!(alice.episodes, 2);
    assert!(report.to_string().contains("Augmented episodes: 9"));

    // Augmenting the output again augments only the originals.
    let again = tmp.path().join("again");
    let summary = augment_dataset(&out, &again, &[t("obs-noise:0.02")], 1, 5, true).unwrap();
    assert_eq!(summary.already_augmented.len(), 9);
    assert_eq!(summary.originals, 12);
    assert_eq!(summary.augmented.len(), 3);
    assert!(summary.augmented.iter().all(|a| !is_derived_id(&a.source)));

    // A merge keeps the tags (no id clashes here) and the audit still tells copies apart.
    let merged = tmp.path().join("merged");
    corral_dataset::merge::merge(
        &[src.clone(), out.clone()],
        &merged,
        WriterOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let report = audit_dir(&merged, &AuditOptions::default(), None, |_, _| {}).unwrap();
    assert_eq!(report.episodes, 3);
    assert_eq!(report.augmented.len(), 9);
}

#[test]
fn bad_requests_are_refused_without_writing() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, sources) = source_dataset(tmp.path(), "src");
    let out = tmp.path().join("out");
    let request = |transforms: Vec<Transform>, copies| AugmentRequest {
        transforms,
        copies,
        seed: 0,
        keep_originals: true,
        signer: None,
    };
    for (r, needle) in [
        (request(vec![], 1), "no transform"),
        (request(vec![t("obs-noise:0.1")], 0), "at least 1"),
    ] {
        let err = augment_dataset_with(&src, &out, &r, WriterOptions::default(), &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{err}");
        assert!(!out.exists());
    }
    assert!(augment_episode(&sources[0], &[], 1).is_err());
    // The input is not an output.
    let err = augment_dataset(&src, &src, &[t("obs-noise:0.1")], 1, 0, true)
        .unwrap_err()
        .to_string();
    assert!(err.contains("not empty"), "{err}");
    assert_eq!(DatasetReader::open(&src).unwrap().episodes().len(), 3);
}
