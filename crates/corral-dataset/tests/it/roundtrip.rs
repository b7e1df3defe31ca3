//! Write → read is lossless.

use corral_dataset::{DatasetReader, WriterOptions, content_hash};
use corral_wire::record::ImageEncoding;
use corral_wire::teleop_to_worker::ActionPayload;

use crate::fixtures::{self, Spec};
use crate::write_dataset;

#[test]
fn episodes_with_everything_round_trip_bit_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let episodes = vec![
        fixtures::full_episode("s1-e000", 12),
        fixtures::minimal_episode("s1-e001"),
        fixtures::episode(&Spec {
            steps: 0,
            ..Spec::new("s1-e002")
        }),
    ];
    // The fixture covers what the test claims to cover.
    let steps = &episodes[0].steps;
    let kinds: std::collections::BTreeSet<_> = steps
        .iter()
        .filter_map(|s| {
            s.action_commanded
                .as_ref()
                .map(|a| format!("{:?}", a.kind()))
        })
        .collect();
    assert_eq!(kinds.len(), 5, "every action payload kind: {kinds:?}");
    assert!(steps.iter().any(|s| s.action_commanded.is_none()));
    assert!(steps.iter().any(|s| s.state.ee_pose.is_some()));
    assert!(steps.iter().any(|s| s.state.ee_pose.is_none()));
    assert!(steps.iter().any(|s| s.gripper.is_some()));
    assert!(steps.iter().any(|s| s.gripper.is_none()));
    for encoding in [
        ImageEncoding::PngRgb8,
        ImageEncoding::RawRgb8,
        ImageEncoding::PngDepthMm16,
    ] {
        assert!(steps[0].images.iter().any(|i| i.encoding == encoding));
    }
    assert!(matches!(
        episodes[0].meta.action_space.high[0],
        f64::INFINITY
    ));

    let dir = write_dataset(tmp.path(), "ds", WriterOptions::default(), &episodes);
    let reader = DatasetReader::open(&dir).unwrap();
    let metas: Vec<_> = episodes.iter().map(|e| e.meta.clone()).collect();
    assert_eq!(reader.episodes(), metas.as_slice());
    for original in &episodes {
        let read = reader.read_episode(&original.meta.episode_id).unwrap();
        assert_eq!(&read, original);
        // PartialEq treats -0.0 == 0.0; the hash compares bits.
        assert_eq!(content_hash(&read), content_hash(original));
    }
    // Negative zero survived as negative zero.
    let read = reader.read_episode("s1-e000").unwrap();
    assert!(read.steps[3].action_executed[1].is_sign_negative());
    assert_eq!(
        read.steps[2].state.joint_positions[0].to_bits(),
        5e-324f64.to_bits()
    );
    match &read.steps[5].action_commanded {
        Some(ActionPayload::JointEfforts(v)) => assert_eq!(v[0], 1.797_693_134_862_315_7e308),
        other => panic!("step 5 action: {other:?}"),
    }
}

#[test]
fn a_single_shard_file_opens_on_its_own() {
    let tmp = tempfile::tempdir().unwrap();
    let episode = fixtures::full_episode("s2-e000", 3);
    let dir = write_dataset(
        tmp.path(),
        "ds",
        WriterOptions::default(),
        std::slice::from_ref(&episode),
    );
    let shard = dir.join("episodes-00000.mcap");
    let reader = DatasetReader::open(&shard).unwrap();
    assert_eq!(reader.episodes().len(), 1);
    assert_eq!(reader.read_episode("s2-e000").unwrap(), episode);
}

#[test]
fn unknown_episode_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = write_dataset(
        tmp.path(),
        "ds",
        WriterOptions::default(),
        &[fixtures::minimal_episode("s3-e000")],
    );
    let reader = DatasetReader::open(&dir).unwrap();
    let err = reader.read_episode("nope").unwrap_err();
    assert!(
        matches!(err, corral_dataset::DatasetError::EpisodeNotFound { .. }),
        "{err}"
    );
}

#[test]
fn content_hash_is_deterministic_and_content_sensitive() {
    let a = fixtures::full_episode("s4-e000", 3);
    let b = fixtures::full_episode("s4-e000", 3);
    assert_eq!(content_hash(&a), content_hash(&b));
    assert_eq!(content_hash(&a).len(), 64);
    let mut c = b.clone();
    c.steps[1].state.joint_velocities[0] = -c.steps[1].state.joint_velocities[0];
    // 0.0 → -0.0 is a different episode: bits, not values.
    assert_ne!(content_hash(&a), content_hash(&c));
    let mut d = b;
    d.steps[2].images[0].data[10] ^= 1;
    assert_ne!(content_hash(&a), content_hash(&d));
}

mod props {
    //! The JSON float encoding is bit-exact for every non-NaN f64.
    use proptest::prelude::*;

    use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions, content_hash};

    use crate::fixtures;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
        #[test]
        fn any_non_nan_float_round_trips(bits in proptest::collection::vec(any::<u64>(), 1..16)) {
            let values: Vec<f64> = bits
                .into_iter()
                .map(f64::from_bits)
                .filter(|v| !v.is_nan())
                .collect();
            let mut e = fixtures::minimal_episode("p1-e000");
            e.steps[0].state.joint_positions = values.clone();
            e.steps[0].action_executed = values.clone();
            e.meta.action_space.low = values;
            let tmp = tempfile::tempdir().unwrap();
            let dir = tmp.path().join("ds");
            let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
            w.commit(&e).unwrap();
            w.finish().unwrap();
            let read = DatasetReader::open(&dir).unwrap().read_episode("p1-e000").unwrap();
            prop_assert_eq!(content_hash(&read), content_hash(&e));
        }
    }
}
