//! `corral dataset stats` re-runs the gate as `info` does: an episode stored as passed that
//! today's gate fails shows in the current counts (by defect code) beside the stored ones, and
//! `--stored` reports only what was stored.

use corral_dataset::CommitTags;
use corral_dataset::verdicts::GATE_VERSION;
use corral_wire::record::EpisodeOutcome;

use crate::{collect, corral, json, rewrite, text};

#[test]
fn stats_shows_current_and_stored_verdicts() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    collect(&data);
    // The first episode cut to 2 steps (`too_short` for today's gate) yet stored as passed,
    // by a gate before the version tag existed; the others stored by this build's gate.
    let dataset = tmp.path().join("stale");
    rewrite(&data, &dataset, |i, record| {
        if i == 0 {
            record.steps.truncate(2);
            record.meta.length = 2;
            // Ended by the operator at step 2, as the task judged it then.
            record.meta.success = record.steps[1].success;
            record.meta.outcome = if record.meta.success {
                EpisodeOutcome::Success
            } else {
                EpisodeOutcome::Failure
            };
            return CommitTags::default();
        }
        CommitTags {
            gate_version: Some(GATE_VERSION),
            ..CommitTags::default()
        }
    });

    let out = corral(&["dataset", "stats", "--json"], &dataset);
    assert!(out.status.success(), "{}", text(&out));
    let report = json(&out);
    let v = &report["validation"];
    assert_eq!(v["stored"]["passed"], 4, "{v:#}");
    assert_eq!(v["stored"]["quarantined"], 0, "{v:#}");
    assert_eq!(
        v["stored"]["gate_versions"],
        serde_json::json!({"1": 1, (GATE_VERSION.to_string()): 3}),
        "{v:#}"
    );
    let current = &v["current"];
    assert_eq!(current["gate_version"], GATE_VERSION, "{v:#}");
    assert_eq!(current["passed"], 3, "{v:#}");
    assert_eq!(current["failed"], 1, "{v:#}");
    assert_eq!(
        current["failing_checks"],
        serde_json::json!({"too_short": 1}),
        "{v:#}"
    );
    assert_eq!(current["judged_differently"], 1, "{v:#}");
    // The statistics are still there.
    assert_eq!(report["groups"][0]["episodes"], 4, "{report:#}");

    let out = corral(&["dataset", "stats"], &dataset);
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!(
            "validation: current gate v{GATE_VERSION}: 3 passed, 1 failed; failing checks: \
             too_short 1"
        )),
        "{stdout}"
    );
    assert!(
        stdout.contains("stored at commit: 4 passed, 0 quarantined")
            && stdout.contains("1 judged differently now"),
        "{stdout}"
    );

    // --stored: only the tags.
    let out = corral(&["dataset", "stats", "--stored", "--json"], &dataset);
    assert!(out.status.success(), "{}", text(&out));
    let v = json(&out)["validation"].clone();
    assert_eq!(v["stored"]["passed"], 4, "{v:#}");
    assert!(v["current"].is_null(), "{v:#}");
    let out = corral(&["dataset", "stats", "--stored"], &dataset);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("stored at commit, not re-checked: 4 passed, 0 quarantined"),
        "{stdout}"
    );
}
