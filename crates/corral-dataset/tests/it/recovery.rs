//! Crash recovery: a shard whose writer died has no footer; every episode whose commit returned
//! is still read, and whatever follows it is ignored.

use std::fs::{self, OpenOptions};
use std::io::Write;

use corral_dataset::{CommitOutcome, DatasetReader, DatasetWriter, WriterOptions};

use crate::fixtures;

fn small() -> WriterOptions {
    WriterOptions {
        shard_max_bytes: 1 << 30,
        chunk_size: 512,
    }
}

/// Simulates a crash: the writer's destructors never run, so the shard gets no footer.
fn crash(writer: DatasetWriter) {
    std::mem::forget(writer);
}

#[test]
fn torn_tail_after_two_commits_is_ignored() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let a = fixtures::full_episode("s1-e000", 5);
    let b = fixtures::full_episode("s1-e001", 7);
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    w.commit(&a).unwrap();
    w.commit(&b).unwrap();
    crash(w);

    let shard = dir.join("episodes-00000.mcap");
    let clean_len = fs::metadata(&shard).unwrap().len();
    // A half-written record: an opcode, a length pointing past the end, garbage.
    let mut f = OpenOptions::new().append(true).open(&shard).unwrap();
    f.write_all(&[0x06]).unwrap();
    f.write_all(&4096u64.to_le_bytes()).unwrap();
    f.write_all(b"\x28\xb5\x2f\xfd garbage that is not a chunk")
        .unwrap();
    drop(f);

    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 2);
    assert_eq!(reader.read_episode("s1-e000").unwrap(), a);
    assert_eq!(reader.read_episode("s1-e001").unwrap(), b);
    let info = reader.info().unwrap();
    assert!(!info.shards[0].finished);
    assert_eq!(
        info.shards[0].torn_tail_bytes,
        fs::metadata(&shard).unwrap().len() - clean_len
    );
    assert!(info.to_string().contains("torn tail ignored"));
    // The shard read on its own says the same.
    let single = DatasetReader::open(&shard).unwrap();
    assert_eq!(single.read_episode("s1-e001").unwrap(), b);
}

#[test]
fn crash_in_the_middle_of_a_commit_loses_only_that_commit() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let episodes: Vec<_> = (0..3)
        .map(|i| fixtures::full_episode(&format!("s1-e{i:03}"), 8))
        .collect();
    let shard = dir.join("episodes-00000.mcap");
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    w.commit(&episodes[0]).unwrap();
    w.commit(&episodes[1]).unwrap();
    let manifest_after_two = fs::read(dir.join("manifest.json")).unwrap();
    let len_after_two = fs::metadata(&shard).unwrap().len();
    w.commit(&episodes[2]).unwrap();
    let len_after_three = fs::metadata(&shard).unwrap().len();
    crash(w);
    // Put the disk back to a moment inside the third commit: part of its chunks are written, its
    // metadata record and the manifest update are not.
    fs::write(dir.join("manifest.json"), &manifest_after_two).unwrap();
    let f = OpenOptions::new().write(true).open(&shard).unwrap();
    f.set_len(len_after_two + (len_after_three - len_after_two) / 2)
        .unwrap();
    drop(f);

    let reader = DatasetReader::open(&dir).unwrap();
    let ids: Vec<_> = reader
        .episodes()
        .iter()
        .map(|m| m.episode_id.as_str())
        .collect();
    assert_eq!(ids, ["s1-e000", "s1-e001"]);
    assert_eq!(reader.read_episode("s1-e001").unwrap(), episodes[1]);

    // The retry after the restart writes the third episode into a new shard; the damaged shard
    // is not touched.
    let damaged = fs::read(&shard).unwrap();
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    assert!(w.contains("s1-e001"));
    assert!(!w.contains("s1-e002"));
    assert_eq!(
        w.commit(&episodes[0]).unwrap(),
        CommitOutcome::AlreadyPresent
    );
    assert_eq!(w.commit(&episodes[2]).unwrap(), CommitOutcome::Written);
    w.finish().unwrap();
    assert_eq!(fs::read(&shard).unwrap(), damaged);
    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 3);
    for e in &episodes {
        assert_eq!(&reader.read_episode(&e.meta.episode_id).unwrap(), e);
    }
    let info = reader.info().unwrap();
    assert_eq!(info.shards.len(), 2);
    assert!(!info.shards[0].finished && info.shards[1].finished);
}

#[test]
fn episode_durable_before_the_manifest_update_is_not_written_twice() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let a = fixtures::full_episode("s1-e000", 3);
    let b = fixtures::full_episode("s1-e001", 3);
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    w.commit(&a).unwrap();
    let manifest_after_one = fs::read(dir.join("manifest.json")).unwrap();
    w.commit(&b).unwrap();
    crash(w);
    // The crash came after the shard's fsync but before the manifest's rename.
    fs::write(dir.join("manifest.json"), &manifest_after_one).unwrap();

    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 2);
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    assert!(w.contains("s1-e001"));
    assert_eq!(w.commit(&b).unwrap(), CommitOutcome::AlreadyPresent);
    w.finish().unwrap();
    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 2);
    assert_eq!(reader.read_episode("s1-e001").unwrap(), b);
}

#[test]
fn a_shard_torn_at_creation_is_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let a = fixtures::full_episode("s1-e000", 3);
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    w.commit(&a).unwrap();
    w.finish().unwrap();
    // A writer died right after creating its shard file: only part of the magic is there.
    fs::write(dir.join("episodes-00001.mcap"), &b"\x89MCA"[..]).unwrap();

    let reader = DatasetReader::open(&dir).unwrap();
    assert_eq!(reader.episodes().len(), 1);
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    w.commit(&fixtures::full_episode("s1-e001", 2)).unwrap();
    w.finish().unwrap();
    assert!(dir.join("episodes-00002.mcap").exists());
    assert_eq!(DatasetReader::open(&dir).unwrap().episodes().len(), 2);
}

#[test]
fn dropping_the_writer_finishes_the_shard() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let a = fixtures::full_episode("s1-e000", 3);
    let mut w = DatasetWriter::create_or_open(&dir, small()).unwrap();
    w.commit(&a).unwrap();
    drop(w);
    let reader = DatasetReader::open(&dir).unwrap();
    let info = reader.info().unwrap();
    assert!(info.shards[0].finished);
    assert_eq!(reader.read_episode("s1-e000").unwrap(), a);
}
