//! `DatasetInfo` counts.

use corral_dataset::{DatasetReader, WriterOptions};

use crate::fixtures::{self, Spec};
use crate::write_dataset;

#[test]
fn info_counts_operators_robots_tasks_and_success() {
    let tmp = tempfile::tempdir().unwrap();
    let specs = [
        Spec {
            operator: "alice",
            embodiment: "panda",
            task: "pick-cube",
            success: true,
            steps: 3,
            ..Spec::new("a-e000")
        },
        Spec {
            operator: "alice",
            embodiment: "panda",
            task: "pick-cube",
            success: false,
            steps: 5,
            ..Spec::new("a-e001")
        },
        Spec {
            operator: "bob",
            embodiment: "pendulum",
            task: "swingup",
            success: true,
            steps: 2,
            images: false,
            ..Spec::new("b-e000")
        },
        Spec {
            operator: "carol",
            embodiment: "panda",
            task: "stack",
            success: true,
            steps: 1,
            ..Spec::new("c-e000")
        },
    ];
    let episodes: Vec<_> = specs.iter().map(fixtures::episode).collect();
    let dir = write_dataset(
        tmp.path(),
        "ds",
        WriterOptions {
            shard_max_bytes: 2048,
            chunk_size: 1024,
        },
        &episodes,
    );
    let info = DatasetReader::open(&dir).unwrap().info().unwrap();
    assert_eq!(info.episodes, 4);
    assert_eq!(info.steps, 11);
    assert_eq!(info.successes, 3);
    assert_eq!(info.success_rate(), Some(0.75));
    fn counts(m: &std::collections::BTreeMap<String, u64>) -> Vec<(&str, u64)> {
        m.iter().map(|(k, v)| (k.as_str(), *v)).collect()
    }
    assert_eq!(
        counts(&info.operators),
        [("alice", 2), ("bob", 1), ("carol", 1)]
    );
    assert_eq!(counts(&info.robots), [("panda", 3), ("pendulum", 1)]);
    assert_eq!(
        counts(&info.tasks),
        [("pick-cube", 2), ("stack", 1), ("swingup", 1)]
    );
    let on_disk: u64 = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert_eq!(info.bytes_on_disk, on_disk);
    assert!(info.shards.len() >= 2);

    let text = info.to_string();
    for needle in [
        "episodes       4",
        "steps          11",
        "75.0 %",
        "alice",
        "pendulum",
        "swingup",
        "episodes-00000.mcap",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
    }
    println!("{text}");
}

#[test]
fn empty_dataset_has_no_success_rate() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = write_dataset(tmp.path(), "ds", WriterOptions::default(), &[]);
    let info = DatasetReader::open(&dir).unwrap().info().unwrap();
    assert_eq!(info.episodes, 0);
    assert_eq!(info.success_rate(), None);
    assert!(info.shards.is_empty());
    assert!(info.to_string().contains("success rate   -"));
}
