//! Integration tests of the dataset format: write with `DatasetWriter`, read back with
//! `DatasetReader`, and check what is on disk.

// clippy's allow-unwrap-in-tests covers `#[test]` functions only, not the helpers they share.
#![allow(clippy::unwrap_used)]

mod fixtures;

mod audit;
mod audit_operators;
mod augment;
mod commit;
mod corrupt;
mod gate;
mod info;
mod provenance;
mod python;
mod recovery;
mod roundtrip;
mod shards;
mod success;
mod tools;

use std::path::{Path, PathBuf};

use corral_dataset::{DatasetWriter, WriterOptions};
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Writes `episodes` into a fresh dataset `dir/name`, finishes it and returns its path.
pub fn write_dataset(
    dir: &Path,
    name: &str,
    options: WriterOptions,
    episodes: &[EpisodeRecord],
) -> PathBuf {
    let path = dir.join(name);
    let mut writer = DatasetWriter::create_or_open(&path, options).unwrap();
    for e in episodes {
        writer.commit(e).unwrap();
    }
    writer.finish().unwrap();
    path
}

/// Shard files of a dataset, in name order.
pub fn shard_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    files
}
