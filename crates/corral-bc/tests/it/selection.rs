//! What a policy trains on: the default rules (successful, not quarantined, not augmented),
//! tag filters, and augmentation added to or replacing the originals.

use corral_bc::{AugmentMode, BcError, Selection, TagFilter, TrainOptions, train};
use corral_dataset::augment::{Transform, augment_dataset};
use corral_dataset::{CommitTags, DatasetReader, DatasetWriter, Validation, WriterOptions};
use corral_sim::scripted::{OperatorProfile, Proficiency, Style};

use crate::support;

fn tiny() -> TrainOptions {
    TrainOptions {
        epochs: 1,
        hidden: vec![8],
        ..TrainOptions::default()
    }
}

#[test]
fn default_rules_and_filters() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source");
    let config = support::reach();
    let better = OperatorProfile {
        style: Style::Gentle,
        proficiency: Proficiency::Better,
        ..OperatorProfile::default()
    };
    let mut episodes = support::scripted(&config, &better, "alice", 0, 3);
    // bob's episodes: one quarantined, and random ones that fail.
    let mut bob = support::scripted(&config, &OperatorProfile::expert(), "bob", 100, 2);
    let failures = support::random(&config, "carol", 200, 2);
    assert!(failures.iter().all(|e| !e.meta.success));
    let quarantined = bob.pop().unwrap();
    episodes.extend(bob);
    episodes.extend(failures);
    {
        let mut writer = DatasetWriter::create_or_open(&source, WriterOptions::default()).unwrap();
        for e in &episodes {
            writer.commit(e).unwrap();
        }
        writer
            .commit_with(
                &quarantined,
                &CommitTags {
                    validation: Validation::Quarantined(vec!["test: made up".into()]),
                    ..CommitTags::default()
                },
            )
            .unwrap();
        writer.finish().unwrap();
    }
    // A dataset with the originals and one augmented copy of each.
    let data = dir.path().join("augmented");
    augment_dataset(
        &source,
        &data,
        &[Transform::parse("obs-noise:0.01").unwrap()],
        1,
        5,
        true,
    )
    .unwrap();
    let reader = DatasetReader::open(&data).unwrap();
    // alice 3, bob 1 + 1 quarantined, carol 2: seven originals and seven copies.
    assert_eq!(reader.episodes().len(), 2 * 7);

    let report = Selection::default().select(&reader);
    assert_eq!(report.considered, 14);
    assert_eq!(report.augmented, 7, "{report}");
    assert_eq!(report.quarantined, 1, "{report}");
    assert_eq!(report.unsuccessful, 2, "{report}");
    assert_eq!(report.selected.len(), 4, "{report}");
    assert!(report.selected.iter().all(|id| !id.contains('~')));

    let only = |filters: &[&str]| Selection {
        filters: filters
            .iter()
            .map(|f| f.parse::<TagFilter>().unwrap())
            .collect(),
        ..Selection::default()
    };
    let alice = only(&["operator=alice"]).select(&reader);
    assert_eq!(alice.selected.len(), 3);
    assert!(alice.selected.iter().all(|id| id.starts_with("bc-alice")));
    assert_eq!(
        only(&["operator=alice", "proficiency=expert"])
            .select(&reader)
            .selected
            .len(),
        0
    );
    let either = only(&["operator=alice,bob"]).select(&reader);
    assert_eq!(either.selected.len(), 4);
    let repeated = only(&["operator=alice", "operator=bob"]).select(&reader);
    assert_eq!(repeated.selected, either.selected);

    let everything = Selection {
        include_failures: true,
        include_quarantined: true,
        include_augmented: true,
        ..Selection::default()
    }
    .select(&reader);
    assert_eq!(everything.selected.len(), 14);

    // Nothing to train on: a clear error.
    let err = train(&data, &only(&["operator=dave"]), &tiny(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, BcError::NoData(_)), "{err}");
    assert!(err.to_string().contains("14 filtered out"), "{err}");
}

#[test]
fn augmentation_adds_or_replaces_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let config = support::reach();
    let episodes = support::scripted(&config, &OperatorProfile::expert(), "expert", 0, 3);
    let steps: usize = episodes.iter().map(|e| e.steps.len()).sum();
    support::write(&data, &episodes);
    let run = |augment: &[&str], mode: AugmentMode, copies: usize| {
        let (policy, _) = train(
            &data,
            &Selection::default(),
            &TrainOptions {
                augment: augment.iter().map(|s| s.to_string()).collect(),
                mode,
                copies,
                ..tiny()
            },
            &mut |_| {},
        )
        .unwrap();
        policy.meta().training.clone()
    };
    let plain = run(&[], AugmentMode::Add, 1);
    assert_eq!(plain.samples, steps);
    assert_eq!(plain.augmented_copies, 0);
    assert!(plain.augment.is_empty());

    let noisy = run(&["obs-noise:0.01"], AugmentMode::Add, 2);
    assert_eq!(noisy.samples, 3 * steps);
    assert_eq!(noisy.augment, vec!["obs-noise:0.01".to_string()]);
    assert_eq!(noisy.augmented_copies, 2);
    assert_eq!(noisy.steps, steps);

    let sub = run(&["subsample:2"], AugmentMode::Replace, 1);
    let expected: usize = episodes.iter().map(|e| e.steps.len().div_ceil(2)).sum();
    assert_eq!(sub.samples, expected);
    assert_eq!(sub.augment_mode, AugmentMode::Replace);

    // The same seed trains the same policy; another seed another.
    let again = run(&["obs-noise:0.01"], AugmentMode::Add, 2);
    assert_eq!(again.loss, noisy.loss);

    let err = train(
        &data,
        &Selection::default(),
        &TrainOptions {
            augment: vec!["blur:3".into()],
            ..tiny()
        },
        &mut |_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("blur:3"), "{err}");
}
