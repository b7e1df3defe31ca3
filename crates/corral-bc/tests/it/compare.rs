//! `compare` end to end: a tiny run writes its dataset, policies and reports, scores the
//! operators and correlates; the default run (minutes, release build) shows the thesis.

use corral_bc::TrainOptions;
use corral_bc::compare::{CompareOptions, CompareReport, Preset, compare};
use corral_bc::rank::spearman;

fn tiny(out: std::path::PathBuf, threads: usize) -> CompareOptions {
    CompareOptions {
        episodes: 3,
        seeds: 4,
        train: TrainOptions {
            epochs: 1,
            hidden: vec![8],
            ..TrainOptions::default()
        },
        out,
        threads,
        ..CompareOptions::preset(Preset::Reach)
    }
}

#[test]
fn tiny_comparison_writes_dataset_policies_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let options = tiny(out.clone(), 2);
    let report = compare(&options, &mut |_| {}).unwrap();
    assert_eq!(report.operators.len(), 6);
    assert!(report.operators.iter().all(|o| o.episodes == 3));
    let reader = corral_dataset::DatasetReader::open(&out.join("dataset")).unwrap();
    assert_eq!(reader.episodes().len(), 18);
    // Groups of several operators get four rows each (plain + three augmentations); each
    // operator with a successful episode one (plain only).
    let (own, groups): (Vec<_>, Vec<_>) = report.rows.iter().partition(|r| r.per_operator);
    assert!(!groups.is_empty() && groups.len() <= 5 * 4);
    assert_eq!(groups.len() % 4, 0);
    assert!(own.iter().all(|r| r.augmentation.is_none()));
    let trained = report.operators.iter().filter(|o| o.successes > 0).count();
    assert_eq!(own.len(), trained);
    for row in &report.rows {
        assert_eq!(row.eval.episodes, 4);
        corral_bc::Policy::load(&row.policy).unwrap();
    }
    // Every operator shares the task with the others, so each has a quality score, and each
    // own-data policy's success is its row's.
    for o in &report.operators {
        assert!(o.quality_score.is_some(), "{o:?}");
        let row = own.iter().find(|r| r.group == o.operator);
        assert_eq!(o.own_policy_success, row.map(|r| r.eval.success_rate));
    }
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert!(md.contains("| dataset | episodes | steps | train loss | success rate | 95 % CI |"));
    assert!(
        md.contains("quality score vs own-data policy success"),
        "{md}"
    );
    let html = std::fs::read_to_string(out.join("compare.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("own-data policy success"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    assert_eq!(json["operators"].as_array().unwrap().len(), 6);
    // A second run into the same directory refuses to mix datasets.
    let err = compare(&options, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("already exists"), "{err}");
}

/// The quality scores are the audit's own, read back from the dataset it wrote.
#[test]
fn quality_scores_are_the_audits() {
    let dir = tempfile::tempdir().unwrap();
    let mut options = tiny(dir.path().join("report"), 2);
    options.augmentations.clear();
    options.per_operator = false;
    let report = compare(&options, &mut |_| {}).unwrap();
    let audit = corral_dataset::audit::audit_dir(
        &report.dataset,
        &corral_dataset::audit::AuditOptions::default(),
        None,
        |_, _| {},
    )
    .unwrap();
    for o in &report.operators {
        let row = audit
            .operators
            .iter()
            .find(|a| a.operator_id == o.operator)
            .unwrap();
        assert_eq!(o.quality_score, row.quality_score);
        assert_eq!(o.own_policy_success, None);
    }
    assert!(report.rows.iter().all(|r| !r.per_operator));
    assert_eq!(report.correlation, None);
}

/// Results do not depend on how many threads evaluate.
#[test]
fn threads_do_not_change_the_results() {
    let dir = tempfile::tempdir().unwrap();
    let strip = |r: CompareReport| {
        r.rows
            .into_iter()
            .map(|r| (r.label, r.train_loss.to_bits(), r.eval.successes))
            .collect::<Vec<_>>()
    };
    let mut one = tiny(dir.path().join("one"), 1);
    one.augmentations.clear();
    let mut three = tiny(dir.path().join("three"), 3);
    three.augmentations.clear();
    let a = compare(&one, &mut |_| {}).unwrap();
    let b = compare(&three, &mut |_| {}).unwrap();
    assert_eq!(a.correlation, b.correlation);
    assert_eq!(strip(a), strip(b));
}

/// The default comparison, as `corral bc compare` runs it: on Franka lift, the better
/// operators' data must beat the worse operators' with 95 % intervals apart, and the quality
/// score must rank the operators as their own-data policies do.
#[test]
#[ignore = "under 3 min in a release build: RAYON_NUM_THREADS=1 cargo test --release --workspace --test it default_comparison -- --ignored --nocapture"]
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
    println!("{}.", report.correlation_sentence());
    println!("{:.0} s", report.seconds);
    let plain = |group: &str| {
        report
            .rows
            .iter()
            .find(|r| r.group == group && !r.per_operator && r.augmentation.is_none())
            .unwrap()
    };
    let (better, worse) = (plain("better"), plain("worse"));
    assert!(
        better.eval.interval[0] > worse.eval.interval[1],
        "better {:?} vs worse {:?}",
        better.eval.interval,
        worse.eval.interval
    );
    let c = report.correlation.unwrap();
    assert_eq!(c.n, 6);
    assert!(c.rho > 0.8, "{c:?}");
    // The reported ρ is the one of the table.
    let (s, p): (Vec<f64>, Vec<f64>) = report
        .operators
        .iter()
        .map(|o| (o.quality_score.unwrap(), o.own_policy_success.unwrap()))
        .unzip();
    assert_eq!(spearman(&s, &p), Some(c.rho));
}
