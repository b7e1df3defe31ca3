//! Idempotent commits, conflicts, refused episodes.

use corral_dataset::{CommitOutcome, DatasetError, DatasetReader, DatasetWriter, WriterOptions};

use crate::fixtures;

#[test]
fn recommitting_the_same_episode_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let e = fixtures::full_episode("s1-e000", 4);
    let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    assert!(!w.contains("s1-e000"));
    assert_eq!(w.commit(&e).unwrap(), CommitOutcome::Written);
    assert!(w.contains("s1-e000"));
    let size = std::fs::metadata(dir.join("episodes-00000.mcap"))
        .unwrap()
        .len();
    assert_eq!(w.commit(&e.clone()).unwrap(), CommitOutcome::AlreadyPresent);
    assert_eq!(
        std::fs::metadata(dir.join("episodes-00000.mcap"))
            .unwrap()
            .len(),
        size
    );
    let summary = w.finish().unwrap();
    assert_eq!(summary.episodes, 1);
    assert_eq!(summary.episodes_written, 1);

    // A later writer knows it too, and adds nothing (not even an empty shard).
    let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    assert!(w.contains("s1-e000"));
    assert_eq!(w.commit(&e).unwrap(), CommitOutcome::AlreadyPresent);
    let summary = w.finish().unwrap();
    assert_eq!(summary.episodes_written, 0);
    assert_eq!(summary.shards, 1);
    assert_eq!(DatasetReader::open(&dir).unwrap().episodes().len(), 1);
}

#[test]
fn same_id_with_different_content_is_a_conflict() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let e = fixtures::full_episode("s1-e000", 4);
    let mut changed = e.clone();
    changed.steps[2].reward += 1.0;
    let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    w.commit(&e).unwrap();
    let err = w.commit(&changed).unwrap_err();
    match &err {
        DatasetError::Conflict {
            episode_id,
            existing,
            new,
        } => {
            assert_eq!(episode_id, "s1-e000");
            assert_eq!(existing, &corral_dataset::content_hash(&e));
            assert_eq!(new, &corral_dataset::content_hash(&changed));
        }
        other => panic!("expected a conflict, got {other}"),
    }
    assert!(err.to_string().contains("s1-e000"));
    w.finish().unwrap();
    // Also across writers.
    let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    assert!(matches!(
        w.commit(&changed),
        Err(DatasetError::Conflict { .. })
    ));
    w.finish().unwrap();
    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.read_episode("s1-e000").unwrap(), e);
}

#[test]
fn inconsistent_episodes_are_refused_before_anything_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();

    let mut wrong_length = fixtures::full_episode("s1-e000", 3);
    wrong_length.meta.length = 4;
    let mut wrong_index = fixtures::full_episode("s1-e001", 3);
    wrong_index.steps[1].index = 5;
    let mut foreign_step = fixtures::full_episode("s1-e002", 3);
    foreign_step.steps[2].episode_id = "other".into();
    let mut nan = fixtures::full_episode("s1-e003", 3);
    nan.steps[1].state.joint_velocities[2] = f64::NAN;
    let mut short_raw = fixtures::full_episode("s1-e004", 3);
    short_raw.steps[0].images[1].data.pop();
    let mut empty_id = fixtures::full_episode("", 0);
    empty_id.meta.length = 0;

    for (bad, needle) in [
        (&wrong_length, "length"),
        (&wrong_index, "index"),
        (&foreign_step, "belongs to episode"),
        (&nan, "NaN"),
        (&short_raw, "raw RGB8"),
        (&empty_id, "empty"),
    ] {
        let err = w.commit(bad).unwrap_err();
        assert!(
            matches!(err, DatasetError::InvalidEpisode { .. }) && err.to_string().contains(needle),
            "{err}"
        );
        assert!(!w.contains(&bad.meta.episode_id));
    }
    // Nothing reached the disk: no shard was even created.
    assert!(crate::shard_files(&dir).is_empty());
    w.commit(&fixtures::full_episode("s1-e005", 2)).unwrap();
    w.finish().unwrap();
    assert_eq!(DatasetReader::open(&dir).unwrap().episodes().len(), 1);
}

#[test]
fn a_directory_with_other_files_is_not_taken_over() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("notes.txt"), "mine").unwrap();
    let err = DatasetWriter::create_or_open(tmp.path(), WriterOptions::default()).unwrap_err();
    assert!(matches!(err, DatasetError::NotADataset { .. }), "{err}");
}

#[test]
fn the_writer_can_move_to_a_blocking_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<DatasetWriter>();
    assert_send::<DatasetReader>();
}
