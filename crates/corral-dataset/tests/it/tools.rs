//! The dataset tools: statistics, merge, filter and recover, through the library functions the
//! `corral dataset` subcommands call.

use std::fs;
use std::path::Path;

use corral_dataset::filter::{Filter, ValidationFilter, filter_dataset, parse_time};
use corral_dataset::merge::merge;
use corral_dataset::recover::recover;
use corral_dataset::stats::{EpisodeStats, GroupBy, dataset_stats};
use corral_dataset::{
    CommitTags, DatasetReader, DatasetWriter, Validation, WriterOptions, content_hash,
};
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::fixtures;
use crate::gate::clean;

fn no_progress() -> impl FnMut(corral_dataset::merge::Progress) {
    |_| {}
}

fn small() -> WriterOptions {
    WriterOptions {
        shard_max_bytes: 1 << 30,
        chunk_size: 512,
    }
}

/// A pendulum episode whose numbers depend on `salt`, so that equal ids can differ in content.
fn pendulum(id: &str, salt: f64) -> EpisodeRecord {
    let mut e = clean(id, 30);
    for s in &mut e.steps {
        s.state.joint_velocities[0] += salt;
        s.reward -= salt;
    }
    e
}

/// Stats of the concatenation of every step of every episode of a dataset, from scratch.
fn from_scratch(dir: &Path) -> EpisodeStats {
    let reader = DatasetReader::open(dir).unwrap();
    let mut all = EpisodeStats::default();
    for m in reader.episodes() {
        for step in &reader.read_episode(&m.episode_id).unwrap().steps {
            all.push_step(step);
        }
    }
    all
}

#[test]
fn merge_two_robots_with_overlapping_ids() {
    let tmp = tempfile::tempdir().unwrap();
    // Site A: pendulum episodes.
    let a: Vec<_> = (0..4)
        .map(|i| pendulum(&format!("s1-e{i:03}"), f64::from(i)))
        .collect();
    let a_dir = crate::write_dataset(tmp.path(), "a", small(), &a);
    // Site B: a 3-joint arm with cameras; one id clashes with different content, one episode is
    // identical to one of A's.
    let b = vec![
        fixtures::full_episode("s1-e000", 6),
        a[2].clone(),
        fixtures::full_episode("s7-e000", 8),
    ];
    let b_dir = crate::write_dataset(tmp.path(), "b", small(), &b);
    let out = tmp.path().join("merged");
    let summary = merge(
        &[a_dir.clone(), b_dir.clone()],
        &out,
        small(),
        &mut no_progress(),
    )
    .unwrap();
    assert_eq!(summary.episodes, 6);
    assert_eq!(summary.duplicates, 1);
    assert_eq!(summary.renamed.len(), 1);
    let renamed = &summary.renamed[0];
    assert_eq!(renamed.from, "s1-e000");
    let hash = content_hash(&b[0]);
    assert_eq!(renamed.to, format!("s1-e000-m{}", &hash[..8]));
    // A's shard needed no change: copied byte for byte.
    assert_eq!(summary.shards_copied, 1);
    assert_eq!(summary.episodes_copied, 4);
    assert_eq!(summary.episodes_rewritten, 2);

    let reader = DatasetReader::open(&out).unwrap();
    let mut ids: Vec<&str> = reader
        .episodes()
        .iter()
        .map(|m| m.episode_id.as_str())
        .collect();
    ids.sort_unstable();
    let before = ids.len();
    ids.dedup();
    assert_eq!(ids.len(), before, "ids are unique");
    assert_eq!(reader.read_episode("s1-e000").unwrap(), a[0]);
    // The renamed episode is B's, under its new id, with its origin recorded.
    let moved = reader.read_episode(&renamed.to).unwrap();
    assert_eq!(moved.steps, {
        let mut s = b[0].steps.clone();
        s.iter_mut().for_each(|s| s.episode_id = renamed.to.clone());
        s
    });
    let source: serde_json::Value =
        serde_json::from_str(reader.entry(&renamed.to).unwrap().source.unwrap()).unwrap();
    assert_eq!(source["episode_id"], "s1-e000");
    assert_eq!(source["content_hash"], hash.as_str());
    let robots = reader.info().unwrap().robots;
    assert_eq!(robots["pendulum"], 4);
    assert_eq!(robots["panda"], 2);

    // Statistics carried over equal statistics recomputed from the merged data, exactly.
    let stored = dataset_stats(&reader, None).unwrap();
    assert_eq!(stored.len(), 1);
    let scratch = from_scratch(&out);
    assert_eq!(stored[0].stats.steps, scratch.steps);
    for group in corral_dataset::stats::GROUPS {
        let (x, y) = (&stored[0].stats.groups[group], &scratch.groups[group]);
        assert_eq!(x.len(), y.len());
        for (d1, d2) in x.iter().zip(y) {
            assert_eq!(
                (d1.n, d1.excluded, d1.min, d1.max),
                (d2.n, d2.excluded, d2.min, d2.max)
            );
            assert_eq!(d1.hist, d2.hist);
            assert_eq!(d1.mean().map(f64::to_bits), d2.mean().map(f64::to_bits));
            assert_eq!(d1.std().map(f64::to_bits), d2.std().map(f64::to_bits));
            for q in [0.01, 0.5, 0.99] {
                assert_eq!(d1.quantile(q), d2.quantile(q));
            }
        }
    }
    // Merging again into a non-empty directory is refused, not mixed.
    let err = merge(&[a_dir], &out, small(), &mut no_progress()).unwrap_err();
    assert!(err.to_string().contains("not empty"), "{err}");
}

#[test]
fn merge_drops_the_same_demonstration_under_another_id_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let a: Vec<_> = (0..3)
        .map(|i| pendulum(&format!("s1-e{i:03}"), f64::from(i)))
        .collect();
    let a_dir = crate::write_dataset(tmp.path(), "a", small(), &a);
    // Site B re-labelled A's second episode: a new id, another operator, other wall times.
    let mut copy = a[1].clone();
    copy.meta.episode_id = "s9-e000".into();
    copy.meta.operator_id = "mallory".into();
    copy.meta.session_id = "s9".into();
    for s in &mut copy.steps {
        s.episode_id = "s9-e000".into();
        s.times.worker_wall_ns += 1_000_000_000;
    }
    assert_ne!(content_hash(&copy), content_hash(&a[1]));
    assert_eq!(
        corral_dataset::content_fingerprint(&copy),
        corral_dataset::content_fingerprint(&a[1])
    );
    let b = vec![copy, pendulum("s9-e001", 7.0)];
    let b_dir = crate::write_dataset(tmp.path(), "b", small(), &b);
    let out = tmp.path().join("merged");
    let summary = merge(&[a_dir, b_dir.clone()], &out, small(), &mut no_progress()).unwrap();
    assert_eq!(summary.episodes, 4);
    assert_eq!(summary.duplicates, 0);
    assert_eq!(summary.content_duplicates.len(), 1);
    let d = &summary.content_duplicates[0];
    assert_eq!(
        (d.episode_id.as_str(), d.same_as.as_str(), &d.dataset),
        ("s9-e000", "s1-e001", &b_dir)
    );
    let reader = DatasetReader::open(&out).unwrap();
    assert!(reader.entry("s9-e000").is_none());
    assert!(reader.entry("s9-e001").is_some());
    // The writer knows every fingerprint of the merged dataset, from its manifest.
    let writer = DatasetWriter::create_or_open(&out, small()).unwrap();
    let fingerprint = corral_dataset::content_fingerprint(&b[0]);
    assert_eq!(writer.content_duplicate_of(&fingerprint), Some("s1-e001"));
    assert_eq!(
        reader.raw_tags("s1-e001").unwrap()[corral_dataset::FINGERPRINT_TAG],
        fingerprint
    );
}

#[test]
fn stats_group_and_match_a_direct_computation() {
    let tmp = tempfile::tempdir().unwrap();
    let mut episodes: Vec<_> = (0..3)
        .map(|i| pendulum(&format!("s1-e{i:03}"), f64::from(i) * 0.1))
        .collect();
    episodes[2].meta.operator_id = "bob".into();
    let dir = crate::write_dataset(tmp.path(), "ds", small(), &episodes);
    let reader = DatasetReader::open(&dir).unwrap();
    let groups = dataset_stats(&reader, Some(GroupBy::Operator)).unwrap();
    let keys: Vec<&str> = groups.iter().map(|g| g.key.as_str()).collect();
    assert_eq!(keys, ["alice", "bob"]);
    assert_eq!(groups[0].episodes, 2);
    let summary = groups[1].summary();
    let velocity = summary
        .iter()
        .find(|d| d.group == "state.joint_velocities")
        .unwrap();
    assert_eq!(velocity.name, "hinge");
    assert_eq!(velocity.n, 30);
    // Every velocity of bob's episode is 2.5 + 0.2.
    assert_eq!(velocity.mean, Some(2.5 + 0.2));
    assert_eq!(velocity.std, Some(0.0));
    assert_eq!(velocity.min, Some(2.5 + 0.2));
    let reward = summary.iter().find(|d| d.group == "reward").unwrap();
    let direct: Vec<f64> = episodes[2].steps.iter().map(|s| s.reward).collect();
    let mean = direct.iter().sum::<f64>() / 30.0;
    assert!((reward.mean.unwrap() - mean).abs() < 1e-12);
}

fn commit_all(dir: &Path, episodes: &[(EpisodeRecord, Validation)]) {
    let mut w = DatasetWriter::create_or_open(dir, small()).unwrap();
    for (e, v) in episodes {
        let tags = CommitTags {
            validation: v.clone(),
            ..CommitTags::default()
        };
        w.commit_with(e, &tags).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn each_filter_selects_exactly_the_right_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let hour: u64 = 3_600_000_000_000;
    let mut episodes = Vec::new();
    for i in 0..6u32 {
        let mut e = pendulum(&format!("s1-e{i:03}"), f64::from(i));
        e.meta.operator_id = ["alice", "bob", "carol"][i as usize % 3].into();
        if i >= 3 {
            e.meta.embodiment = "pendulum-long".into();
        }
        if i % 2 == 1 {
            e.meta.task_id = "pendulum-balance".into();
            e.steps
                .iter_mut()
                .for_each(|s| s.task_id = "pendulum-balance".into());
        }
        e.meta.success = i == 0 || i == 4;
        e.meta.started_at_ns = 1_760_000_000_000_000_000 + u64::from(i) * hour;
        let v = if i == 5 {
            Validation::Quarantined(vec!["too_short: test".into()])
        } else {
            Validation::Passed
        };
        episodes.push((e, v));
    }
    commit_all(&dir, &episodes);
    let t0 = 1_760_000_000_000_000_000u64;
    let cases: Vec<(Filter, Vec<u32>)> = vec![
        (
            Filter {
                operators: vec!["bob".into()],
                ..Filter::default()
            },
            vec![1, 4],
        ),
        (
            Filter {
                operators: vec!["alice".into(), "carol".into()],
                ..Filter::default()
            },
            vec![0, 2, 3, 5],
        ),
        (
            Filter {
                embodiments: vec!["pendulum-long".into()],
                ..Filter::default()
            },
            vec![3, 4, 5],
        ),
        (
            Filter {
                tasks: vec!["pendulum-balance".into()],
                ..Filter::default()
            },
            vec![1, 3, 5],
        ),
        (
            Filter {
                success: Some(true),
                ..Filter::default()
            },
            vec![0, 4],
        ),
        (
            Filter {
                success: Some(false),
                ..Filter::default()
            },
            vec![1, 2, 3, 5],
        ),
        (
            Filter {
                since_ns: Some(t0 + 2 * hour),
                ..Filter::default()
            },
            vec![2, 3, 4, 5],
        ),
        (
            Filter {
                until_ns: Some(t0 + 2 * hour),
                ..Filter::default()
            },
            vec![0, 1],
        ),
        (
            Filter {
                validation: Some(ValidationFilter::Quarantined),
                ..Filter::default()
            },
            vec![5],
        ),
        (
            Filter {
                validation: Some(ValidationFilter::Passed),
                success: Some(false),
                ..Filter::default()
            },
            vec![1, 2, 3],
        ),
    ];
    for (k, (filter, want)) in cases.iter().enumerate() {
        let out = tmp.path().join(format!("out-{k}"));
        let summary = filter_dataset(&dir, &out, filter, small(), &mut no_progress()).unwrap();
        let want: Vec<String> = want.iter().map(|i| format!("s1-e{i:03}")).collect();
        assert_eq!(summary.selected, want, "{filter:?}");
        let reader = DatasetReader::open(&out).unwrap();
        let got: Vec<String> = reader
            .episodes()
            .iter()
            .map(|m| m.episode_id.clone())
            .collect();
        assert_eq!(got, want);
        for id in &got {
            let i: usize = id[5..].parse().unwrap();
            assert_eq!(reader.read_episode(id).unwrap(), episodes[i].0);
            assert_eq!(reader.entry(id).unwrap().validation, episodes[i].1);
        }
    }
    assert_eq!(
        parse_time("2025-10-09T08:53:20Z"),
        Ok(1_760_000_000_000_000_000)
    );
}

/// Episodes committed one by one into a shard whose writer then "dies" (no footer); returns
/// the episodes, the shard and its length after each commit (the end of each episode record).
fn crashed_shard(dir: &Path, n: u32) -> (Vec<EpisodeRecord>, std::path::PathBuf, Vec<u64>) {
    let episodes: Vec<_> = (0..n)
        .map(|i| fixtures::full_episode(&format!("s1-e{i:03}"), 4 + i % 3))
        .collect();
    let mut w = DatasetWriter::create_or_open(dir, small()).unwrap();
    let shard = dir.join("episodes-00000.mcap");
    let mut ends = Vec::new();
    for e in &episodes {
        w.commit(e).unwrap();
        ends.push(fs::metadata(&shard).unwrap().len());
    }
    std::mem::forget(w);
    (episodes, shard, ends)
}

#[test]
fn recover_after_truncation_at_random_offsets_loses_only_the_torn_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let (episodes, shard, ends) = crashed_shard(&tmp.path().join("ds"), 6);
    let full = fs::read(&shard).unwrap();
    let mut seed: u64 = 0x2545_f491_4f6c_dd1d;
    for round in 0..40 {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        let cut = (seed % (full.len() as u64 + 1)) as usize;
        let file = tmp.path().join(format!("cut-{round}.mcap"));
        fs::write(&file, &full[..cut]).unwrap();
        let out = tmp.path().join(format!("out-{round}"));
        let report = match recover(&file, Some(&out), small()) {
            Ok(r) => r,
            // Cut inside the magic or header: not recognisable as a shard at all.
            Err(e) => {
                assert!(cut < 64, "cut {cut}: {e}");
                continue;
            }
        };
        let whole = ends.iter().filter(|&&end| end as usize <= cut).count();
        let want: Vec<&str> = episodes[..whole]
            .iter()
            .map(|e| e.meta.episode_id.as_str())
            .collect();
        assert_eq!(report.kept(), want, "cut at {cut}");
        // What is lost is at most the one torn episode, and its bytes are exactly the cut tail.
        assert!(report.lost.len() <= 1, "{:?}", report.lost);
        let boundary = if whole == 0 {
            None
        } else {
            Some(ends[whole - 1])
        };
        if let (Some(b), Some(l)) = (boundary, report.lost.first()) {
            assert_eq!(l.bytes, cut as u64 - b, "cut at {cut}");
            if let Some(id) = &l.episode_id {
                assert_eq!(id, &episodes[whole].meta.episode_id);
            }
        }
        if boundary.is_some_and(|b| (cut as u64) > b) {
            assert_eq!(report.lost.len(), 1, "cut at {cut}");
        }
        let reader = DatasetReader::open(&out).unwrap();
        for e in &episodes[..whole] {
            assert_eq!(&reader.read_episode(&e.meta.episode_id).unwrap(), e);
        }
    }
}

#[test]
fn recover_steps_over_a_corrupted_chunk_and_trailing_garbage() {
    let tmp = tempfile::tempdir().unwrap();
    let (episodes, shard, ends) = crashed_shard(&tmp.path().join("ds"), 5);
    let mut bytes = fs::read(&shard).unwrap();
    // Damage the middle of episode 2's data (its chunks), not its metadata record.
    let (from, to) = (ends[1] as usize, ends[2] as usize);
    let at = from + (to - from) / 3;
    for b in &mut bytes[at..at + 8] {
        *b ^= 0x5a;
    }
    bytes.extend_from_slice(b"garbage that is not an MCAP record at all");
    let file = tmp.path().join("damaged.mcap");
    fs::write(&file, &bytes).unwrap();
    let out = tmp.path().join("out");
    let report = recover(&file, Some(&out), small()).unwrap();
    assert_eq!(report.kept(), ["s1-e000", "s1-e001", "s1-e003", "s1-e004"]);
    assert_eq!(report.lost_ids(), ["s1-e002"]);
    assert_eq!(report.lost[0].offset, Some(ends[1]));
    assert_eq!(report.lost[0].bytes, ends[2] - ends[1]);
    // The garbage is reported as a lost tail of its exact size.
    assert_eq!(report.lost.len(), 2);
    assert_eq!(report.lost[1].bytes, 41);
    let reader = DatasetReader::open(&out).unwrap();
    assert_eq!(reader.episodes().len(), 4);
    assert_eq!(reader.read_episode("s1-e003").unwrap(), episodes[3]);
}

#[test]
fn recover_a_directory_names_lost_episodes_from_the_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let episodes: Vec<_> = (0..3)
        .map(|i| pendulum(&format!("s1-e{i:03}"), 0.0))
        .collect();
    let dir = crate::write_dataset(tmp.path(), "ds", small(), &episodes);
    let shard = dir.join("episodes-00000.mcap");
    let len = fs::metadata(&shard).unwrap().len();
    // Cut the shard in the middle: its footer and summary go, and at least the last episode.
    let f = fs::OpenOptions::new().write(true).open(&shard).unwrap();
    f.set_len(len * 11 / 20).unwrap();
    drop(f);
    assert!(
        DatasetReader::open(&dir).is_err(),
        "the reader refuses a damaged finished dataset"
    );
    let report = recover(&dir, None, small()).unwrap();
    let kept = report.kept();
    assert!(!kept.is_empty() && kept.len() < 3, "{kept:?}");
    // Every episode is either kept or named as lost (the manifest names those whose records
    // are gone entirely), in order.
    let mut all: Vec<&str> = kept.clone();
    all.extend(report.lost_ids());
    assert_eq!(all, ["s1-e000", "s1-e001", "s1-e002"], "{:#?}", report.lost);
    assert!(report.output.is_none());
    // Not a dataset at all: a clear error, no panic.
    let empty = tmp.path().join("empty");
    fs::create_dir(&empty).unwrap();
    let err = recover(&empty, None, small()).unwrap_err();
    assert!(err.to_string().contains("not a corral dataset"), "{err}");
    let text = tmp.path().join("notes.mcap");
    fs::write(&text, "hello").unwrap();
    assert!(recover(&text, None, small()).is_err());
}
