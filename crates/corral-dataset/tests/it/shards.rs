//! Shard roll-over and reading across shards.

use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions};

use crate::fixtures;

#[test]
fn shards_roll_over_and_read_back_across_them() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let options = WriterOptions {
        shard_max_bytes: 4 * 1024,
        chunk_size: 1024,
    };
    let episodes: Vec<_> = (0..7)
        .map(|i| fixtures::full_episode(&format!("s1-e{i:03}"), 6))
        .collect();
    let mut w = DatasetWriter::create_or_open(&dir, options.clone()).unwrap();
    for e in &episodes {
        w.commit(e).unwrap();
    }
    let summary = w.finish().unwrap();
    let files = crate::shard_files(&dir);
    assert!(files.len() >= 3, "expected several shards, got {files:?}");
    assert_eq!(summary.shards, files.len());
    assert_eq!(files[0].file_name().unwrap(), "episodes-00000.mcap");
    assert_eq!(files[1].file_name().unwrap(), "episodes-00001.mcap");
    // Each shard went over the limit only with its last episode.
    let reader = DatasetReader::open(&dir).unwrap();
    let info = reader.info().unwrap();
    for s in &info.shards {
        assert!(s.finished);
        assert!(s.episodes >= 1);
    }
    assert_eq!(info.shards.iter().map(|s| s.episodes).sum::<u64>(), 7);

    let ids: Vec<_> = reader
        .episodes()
        .iter()
        .map(|m| m.episode_id.clone())
        .collect();
    let expected: Vec<_> = episodes.iter().map(|e| e.meta.episode_id.clone()).collect();
    assert_eq!(ids, expected);
    for e in &episodes {
        assert_eq!(&reader.read_episode(&e.meta.episode_id).unwrap(), e);
    }

    // A second writer continues in a new shard and leaves the old ones byte for byte alone.
    let before: Vec<Vec<u8>> = files.iter().map(|f| std::fs::read(f).unwrap()).collect();
    let mut w = DatasetWriter::create_or_open(&dir, options).unwrap();
    let extra = fixtures::full_episode("s2-e000", 2);
    w.commit(&extra).unwrap();
    w.finish().unwrap();
    for (f, bytes) in files.iter().zip(&before) {
        assert_eq!(&std::fs::read(f).unwrap(), bytes, "{} changed", f.display());
    }
    let files_after = crate::shard_files(&dir);
    assert_eq!(files_after.len(), files.len() + 1);
    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 8);
    assert_eq!(reader.read_episode("s2-e000").unwrap(), extra);
    assert_eq!(reader.read_episode("s1-e003").unwrap(), episodes[3]);
}
