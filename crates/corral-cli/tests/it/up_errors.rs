//! `corral up` with a role that cannot start (the archiver, a worker): the whole stack stops
//! at once with that role's error, instead of waiting for the collection deadline.

use std::path::Path;
use std::process::{Command, Output};

use crate::{BIN, text};

/// Runs `corral up` (one operator, one episode, lockstep, a 300 s deadline) into `out` and
/// checks that it failed.
fn up(mut command: Command, out: &Path) -> Output {
    let run = command
        .args([
            "up",
            "--operators",
            "1",
            "--episodes",
            "1",
            "--lockstep",
            "--timeout-s",
            "300",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(!run.status.success(), "{}", text(&run));
    run
}

/// The line `main` printed the error on.
fn error_line(stderr: &str) -> &str {
    stderr
        .lines()
        .find(|l| l.starts_with("error: "))
        .unwrap_or_default()
}

#[test]
fn up_into_a_directory_that_is_not_a_dataset_stops_with_the_archivers_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("notes");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("todo.txt"), "not a dataset").unwrap();
    let run = up(Command::new(BIN), &out);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let error = error_line(&stderr);
    assert!(error.contains("the archiver failed"), "{}", text(&run));
    // The archiver's own reason, once (its message already carries its source).
    assert_eq!(
        error.matches("is not a corral dataset").count(),
        1,
        "{error}"
    );
    assert!(
        error.contains("no manifest.json and is not empty"),
        "{error}"
    );
    assert!(!stderr.contains("did not finish within"), "{}", text(&run));
    // Nothing was written into the directory.
    let names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("todo.txt")]);
}

#[test]
fn a_worker_that_cannot_spool_stops_up_at_once_with_the_workers_error() {
    let tmp = tempfile::tempdir().unwrap();
    // The workers spool under the temporary directory: a regular file there makes each
    // worker fail as it starts, before it joins the bus.
    let not_a_dir = tmp.path().join("not-a-directory");
    std::fs::write(&not_a_dir, "").unwrap();
    let started = std::time::Instant::now();
    let mut command = Command::new(BIN);
    command.env("TMPDIR", &not_a_dir);
    let run = up(command, &tmp.path().join("data"));
    assert!(
        started.elapsed() < std::time::Duration::from_secs(30),
        "took {:?}: {}",
        started.elapsed(),
        text(&run)
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    let error = error_line(&stderr);
    assert!(
        error.contains("the worker worker-") && error.contains("failed; stopped everything"),
        "{}",
        text(&run)
    );
    // The worker's own reason.
    assert!(error.contains("spool I/O error on"), "{error}");
    assert!(!stderr.contains("did not finish within"), "{}", text(&run));
}
