//! Integration tests of the `corral` binary's dataset and behaviour-cloning commands, on
//! datasets `corral up` (or `bc compare`) collects in the test (real simulation, real
//! recording) and copies of them changed through the crate API.
//!
//! - `validate_replay`: `corral dataset validate --replay` finds every fresh episode identical
//!   to its re-simulation, and names the field and step of a recorded value that was changed.
//! - `stats_verdicts`: `corral dataset stats` reports the current gate's verdicts beside the
//!   stored ones, and only the stored ones with `--stored`.
//! - `bc_compare`: `corral bc compare` runs a tiny comparison from its preset and overrides and
//!   reports the operators' quality scores, their own-data policies and the rank correlation.
//! - `up_errors`: `corral up` stops at once with the archiver's error when `--out` is not a
//!   dataset, and with a worker's when the worker cannot spool.

// Tests unwrap by design.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod bc_compare;
mod stats_verdicts;
mod up_errors;
mod validate_replay;

use std::path::Path;
use std::process::{Command, Output};

use corral_dataset::{CommitTags, DatasetReader, DatasetWriter, WriterOptions};
use corral_wire::worker_to_archiver::EpisodeRecord;

pub(crate) const BIN: &str = env!("CARGO_BIN_EXE_corral");

/// Collects a small lockstep dataset with `corral up` (2 operators × 2 episodes over the
/// pendulum and the cart-pole) into `dir`.
pub(crate) fn collect(dir: &Path) {
    let out = Command::new(BIN)
        .args([
            "up",
            "--operators",
            "2",
            "--episodes",
            "2",
            "--lockstep",
            "--out",
        ])
        .arg(dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "corral up failed:\n{}", text(&out));
}

/// Runs `corral ARGS…`.
pub(crate) fn corral(args: &[&str], dataset: &Path) -> Output {
    Command::new(BIN).args(args).arg(dataset).output().unwrap()
}

/// Its stdout parsed as JSON (panics with both streams if it is not).
pub(crate) fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("not JSON ({e}):\n{}", text(out)))
}

/// Both streams, for assertion messages.
pub(crate) fn text(out: &Output) -> String {
    format!(
        "status {}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Copies every episode of `from` into a new dataset `to`, passing each through `change`
/// (which gives the tags to commit it with), in commit order.
pub(crate) fn rewrite(
    from: &Path,
    to: &Path,
    mut change: impl FnMut(usize, &mut EpisodeRecord) -> CommitTags,
) {
    let reader = DatasetReader::open(from).unwrap();
    let mut writer = DatasetWriter::create_or_open(to, WriterOptions::default()).unwrap();
    for (i, meta) in reader.episodes().iter().enumerate() {
        let mut record = reader.read_episode(&meta.episode_id).unwrap();
        let tags = change(i, &mut record);
        writer.commit_with(&record, &tags).unwrap();
    }
    writer.finish().unwrap();
}
