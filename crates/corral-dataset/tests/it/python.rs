//! The independent Python reader (`tests/read_dataset.py`, PyPI `mcap`) agrees with this crate.
//! Skipped, with a note on stderr, where `python3` with the `mcap` package is not installed —
//! except under `CORRAL_REQUIRE_PYTHON=1` (set by `.ci/run`), where that is a failure.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use corral_dataset::{DatasetWriter, WriterOptions};

use crate::fixtures::{self, Spec};

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/read_dataset.py")
}

fn python_with_mcap() -> bool {
    Command::new("python3")
        .args(["-c", "import mcap.reader"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn python_reader_agrees() {
    if !python_with_mcap() {
        // CI installs the package and sets CORRAL_REQUIRE_PYTHON, so there the check cannot
        // be skipped silently.
        assert!(
            std::env::var_os("CORRAL_REQUIRE_PYTHON").is_none(),
            "CORRAL_REQUIRE_PYTHON is set but python3 with the `mcap` package is missing"
        );
        eprintln!("skipped: python3 with the `mcap` package is not installed (pip install mcap)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let options = WriterOptions {
        shard_max_bytes: 8 * 1024,
        chunk_size: 2048,
    };
    let mut w = DatasetWriter::create_or_open(&dir, options.clone()).unwrap();
    for (i, op) in ["alice", "bob", "alice", "carol"].iter().enumerate() {
        let id = format!("s1-e{i:03}");
        w.commit(&fixtures::episode(&Spec {
            operator: op,
            steps: 6,
            ..Spec::new(&id)
        }))
        .unwrap();
    }
    w.finish().unwrap();
    // A second session that crashes after two commits, with a torn tail.
    let mut w = DatasetWriter::create_or_open(&dir, options).unwrap();
    w.commit(&fixtures::episode(&Spec {
        operator: "dave",
        steps: 3,
        ..Spec::new("s2-e000")
    }))
    .unwrap();
    w.commit(&fixtures::minimal_episode("s2-e001")).unwrap();
    std::mem::forget(w);
    let last = crate::shard_files(&dir).pop().unwrap();
    OpenOptions::new()
        .append(true)
        .open(&last)
        .unwrap()
        .write_all(&[6, 0xff, 0xff, 0, 0])
        .unwrap();

    let run = |args: &[&str]| {
        let out = Command::new("python3")
            .arg(script())
            .arg(&dir)
            .args(args)
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned()
                + &String::from_utf8_lossy(&out.stderr),
        )
    };
    let (ok, text) = run(&[
        "--expect-episodes",
        "6",
        "--expect-operators",
        "alice,bob,carol,dave",
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("6 episodes"), "{text}");
    let (ok, text) = run(&["--expect-episodes", "7"]);
    assert!(!ok, "a wrong expectation must fail:\n{text}");
    let (ok, text) = run(&["--expect-operators", "alice,bob"]);
    assert!(!ok, "a wrong expectation must fail:\n{text}");
}
