//! `corral bc compare` from the command line: the preset and its overrides reach the run, the
//! operators' quality scores and own-data policies are reported with the rank correlation, and
//! a bad option is refused with a clear error before anything is collected.

use std::process::Command;

use crate::{BIN, text};

#[test]
fn compare_reports_scores_policies_and_the_rank_correlation() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("report");
    let out = Command::new(BIN)
        .args([
            "bc",
            "compare",
            "--preset",
            "reach",
            "--episodes",
            "3",
            "--seeds",
            "3",
            "--epochs",
            "1",
            "--hidden",
            "8,8",
            "--no-augment",
            "-o",
        ])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("| quality score | own-data policy success |"),
        "{stdout}"
    );
    assert!(
        stdout.contains("quality score vs own-data policy success"),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("compare.json")).unwrap())
            .unwrap();
    assert_eq!(report["task"], "reach");
    assert_eq!(report["episodes_per_operator"], 3);
    assert!(report["training"].as_str().unwrap().contains("[8, 8]"));
    let rows = report["rows"].as_array().unwrap();
    // No augmentation: one row per group that has successes, groups and operators alike.
    assert!(rows.iter().all(|r| r["augmentation"].is_null()));
    assert!(rows.iter().any(|r| r["per_operator"] == true));
    for o in report["operators"].as_array().unwrap() {
        assert!(o["quality_score"].is_number(), "{o}");
    }
}

#[test]
fn an_unknown_preset_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(BIN)
        .args(["bc", "compare", "--preset", "pick", "-o"])
        .arg(tmp.path().join("report"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("unknown preset \"pick\"; expected lift or reach"),
        "{stderr}"
    );
    assert!(!tmp.path().join("report").exists());
}
