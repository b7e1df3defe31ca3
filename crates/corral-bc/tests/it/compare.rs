//! `compare` end to end: a tiny run writes its dataset, policies and reports; the default run
//! (minutes, release build) prints the table.

use corral_bc::TrainOptions;
use corral_bc::compare::{CompareOptions, compare};

#[test]
fn tiny_comparison_writes_dataset_policies_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let options = CompareOptions {
        episodes: 2,
        seeds: 2,
        train: TrainOptions {
            epochs: 1,
            hidden: vec![8],
            ..TrainOptions::default()
        },
        out: out.clone(),
        ..CompareOptions::default()
    };
    let report = compare(&options, &mut |_| {}).unwrap();
    assert_eq!(report.operators.len(), 6);
    assert!(report.operators.iter().all(|o| o.episodes == 2));
    let reader = corral_dataset::DatasetReader::open(&out.join("dataset")).unwrap();
    assert_eq!(reader.episodes().len(), 12);
    // Groups with successful episodes get four rows each (plain + three augmentations).
    assert!(!report.rows.is_empty() && report.rows.len() <= 5 * 4);
    assert_eq!(report.rows.len() % 4, 0);
    for row in &report.rows {
        assert_eq!(row.eval.episodes, 2);
        corral_bc::Policy::load(&row.policy).unwrap();
    }
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert!(md.contains("| dataset | episodes | steps | train loss | success rate | 95 % CI |"));
    let html = std::fs::read_to_string(out.join("compare.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("success rate"));
    // A second run into the same directory refuses to mix datasets.
    let err = compare(&options, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("already exists"), "{err}");
}

/// The default comparison, as `corral bc compare` runs it.
#[test]
#[ignore = "a few minutes in a release build: cargo test --release -p corral-bc --test it default_comparison -- --ignored --nocapture"]
fn default_comparison() {
    let dir = tempfile::tempdir().unwrap();
    let options = CompareOptions {
        out: dir.path().join("report"),
        ..CompareOptions::default()
    };
    let report = compare(&options, &mut |line| eprintln!("{line}")).unwrap();
    println!("{}", report.operators_markdown());
    println!("{}", report.table_markdown());
    println!("{}.", report.ordering());
    println!("{:.0} s", report.seconds);
}
