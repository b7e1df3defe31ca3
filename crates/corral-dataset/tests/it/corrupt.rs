//! Damaged and foreign files give errors, never panics.

use std::collections::BTreeMap;
use std::fs;

use corral_dataset::{DatasetError, DatasetReader, WriterOptions};

use crate::fixtures;
use crate::write_dataset;

#[test]
fn garbage_file_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&str, Vec<u8>); 4] = [
        (
            "garbage.mcap",
            (0..4096u32)
                .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
                .collect(),
        ),
        ("empty.mcap", Vec::new()),
        ("magic-only.mcap", b"\x89MCAP0\r\n".to_vec()),
        (
            "magic-then-junk.mcap",
            [&b"\x89MCAP0\r\n"[..], &[0xff; 64]].concat(),
        ),
    ];
    for (name, bytes) in cases {
        let path = tmp.path().join(name);
        fs::write(&path, bytes).unwrap();
        let err = DatasetReader::open(&path).unwrap_err();
        assert!(
            matches!(
                err,
                DatasetError::NotADataset { .. } | DatasetError::Corrupt { .. }
            ),
            "{name}: {err}"
        );
        assert!(err.to_string().contains(name), "{err}");
    }
}

#[test]
fn foreign_mcap_is_not_a_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("foreign.mcap");
    let mut w =
        mcap::Writer::new(std::io::BufWriter::new(fs::File::create(&path).unwrap())).unwrap();
    let channel = w
        .add_channel(0, "/chatter", "json", &BTreeMap::new())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        },
        b"{}",
    )
    .unwrap();
    w.finish().unwrap();
    drop(w);
    let err = DatasetReader::open(&path).unwrap_err();
    assert!(matches!(err, DatasetError::NotADataset { .. }), "{err}");

    // The same file, unfinished.
    let bytes = fs::read(&path).unwrap();
    fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = DatasetReader::open(&path).unwrap_err();
    assert!(matches!(err, DatasetError::NotADataset { .. }), "{err}");
}

#[test]
fn bad_directories_and_manifests_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let err = DatasetReader::open(tmp.path()).unwrap_err();
    assert!(matches!(err, DatasetError::NotADataset { .. }), "{err}");

    let dir = write_dataset(
        tmp.path(),
        "ds",
        WriterOptions::default(),
        &[fixtures::minimal_episode("s1-e000")],
    );
    let manifest = dir.join("manifest.json");
    let good = fs::read_to_string(&manifest).unwrap();

    fs::write(&manifest, "{ not json").unwrap();
    assert!(matches!(
        DatasetReader::open(&dir),
        Err(DatasetError::Corrupt { .. })
    ));

    fs::write(
        &manifest,
        good.replace("\"format_version\": 1", "\"format_version\": 99"),
    )
    .unwrap();
    let err = DatasetReader::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::UnsupportedVersion { .. }),
        "{err}"
    );

    fs::write(
        &manifest,
        good.replace("episodes-00000.mcap", "episodes-00042.mcap"),
    )
    .unwrap();
    assert!(matches!(
        DatasetReader::open(&dir),
        Err(DatasetError::Corrupt { .. })
    ));

    fs::write(
        &manifest,
        good.replace("episodes-00000.mcap", "../../etc/passwd"),
    )
    .unwrap();
    assert!(matches!(
        DatasetReader::open(&dir),
        Err(DatasetError::Corrupt { .. })
    ));

    fs::write(&manifest, good.replace("s1-e000", "s1-e999")).unwrap();
    let err = DatasetReader::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::Corrupt { .. }) && err.to_string().contains("s1-e999"),
        "{err}"
    );

    fs::write(&manifest, &good).unwrap();
    assert_eq!(DatasetReader::open(&dir).unwrap().episodes().len(), 1);
}

/// Reads everything a reader offers; anything read must be the original.
fn read_all(
    path: &std::path::Path,
    originals: &[corral_wire::worker_to_archiver::EpisodeRecord],
) -> usize {
    let Ok(reader) = DatasetReader::open(path) else {
        return 0;
    };
    let mut good = 0;
    for meta in reader.episodes() {
        if let Ok(e) = reader.read_episode(&meta.episode_id) {
            let original = originals
                .iter()
                .find(|o| o.meta.episode_id == e.meta.episode_id)
                .unwrap();
            assert_eq!(&e, original);
            good += 1;
        }
    }
    let _ = reader.info();
    good
}

#[test]
fn truncated_shards_never_panic_and_lose_only_the_tail() {
    let tmp = tempfile::tempdir().unwrap();
    let originals: Vec<_> = (0..3)
        .map(|i| fixtures::full_episode(&format!("s1-e{i:03}"), 3))
        .collect();
    let dir = write_dataset(
        tmp.path(),
        "ds",
        WriterOptions {
            shard_max_bytes: 1 << 30,
            chunk_size: 256,
        },
        &originals,
    );
    let bytes = fs::read(dir.join("episodes-00000.mcap")).unwrap();
    let cut_path = tmp.path().join("cut.mcap");
    let mut last = 0;
    for len in (0..bytes.len()).step_by(19) {
        fs::write(&cut_path, &bytes[..len]).unwrap();
        let good = read_all(&cut_path, &originals);
        assert!(
            good >= last,
            "cutting at {len} lost episodes ({good} < {last})"
        );
        last = good;
    }
    // Once the footer is gone, the summary is too: the last whole episode is still read.
    assert_eq!(last, 3);
}

#[test]
fn flipped_bytes_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let originals = vec![
        fixtures::full_episode("s1-e000", 3),
        fixtures::minimal_episode("s1-e001"),
    ];
    let dir = write_dataset(
        tmp.path(),
        "ds",
        WriterOptions {
            shard_max_bytes: 1 << 30,
            chunk_size: 256,
        },
        &originals,
    );
    let bytes = fs::read(dir.join("episodes-00000.mcap")).unwrap();
    let path = tmp.path().join("flipped.mcap");
    for at in (0..bytes.len()).step_by(9) {
        let mut damaged = bytes.clone();
        damaged[at] ^= 0x5a;
        fs::write(&path, &damaged).unwrap();
        read_all(&path, &originals);
    }
}
