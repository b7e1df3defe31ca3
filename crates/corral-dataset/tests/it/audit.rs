//! `audit`: datasets with known properties (a gentle and an aggressive operator, a task collected
//! by one person, one episode ten times longer than its peers, a hand-checked success rate, a
//! plan) written with `DatasetWriter`, audited from disk, and the HTML report checked for
//! well-formedness and self-containment.

use std::collections::BTreeMap;

use corral_dataset::audit::{
    AuditOptions, BiasKind, EpisodeMetrics, Metric, audit, audit_dir, render_html, robust_z_scores,
    wilson_interval,
};
use corral_dataset::{CommitTags, DatasetWriter, Validation, WriterOptions};
use corral_plan::{Plan, PlanCount, PlanRow};
use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::fixtures::{self, Spec};

/// An episode on a one-dimensional torque space [-2, 2] N·m whose commanded action at step `i`
/// is `action(i)`.
fn episode(
    id: &str,
    operator: &str,
    task: &str,
    steps: u32,
    success: bool,
    action: impl Fn(u32) -> f64,
) -> EpisodeRecord {
    let mut e = fixtures::episode(&Spec {
        operator,
        task,
        embodiment: "pendulum",
        success,
        steps,
        images: false,
        ..Spec::new(id)
    });
    e.meta.action_space = ActionSpace {
        kind: ActionKind::JointEfforts,
        low: vec![-2.0],
        high: vec![2.0],
        names: vec!["hinge".into()],
    };
    for s in &mut e.steps {
        let a = action(s.index);
        s.action_commanded = Some(ActionPayload::JointEfforts(vec![a]));
        s.action_executed = vec![a];
    }
    e
}

/// Gentle: a slow sine of amplitude 0.2 N·m. Aggressive: ±1.8 N·m, switching every step.
fn gentle(i: u32) -> f64 {
    0.2 * (f64::from(i) * 0.05).sin()
}
fn aggressive(i: u32) -> f64 {
    if i.is_multiple_of(2) { 1.8 } else { -1.8 }
}

fn write(dir: &std::path::Path, episodes: &[EpisodeRecord]) -> std::path::PathBuf {
    crate::write_dataset(dir, "audited", WriterOptions::default(), episodes)
}

fn row<'a>(
    report: &'a corral_dataset::AuditReport,
    operator: &str,
) -> &'a corral_dataset::audit::OperatorRow {
    report
        .operators
        .iter()
        .find(|o| o.operator_id == operator)
        .unwrap()
}

#[test]
fn aggressive_operator_has_larger_magnitude_and_jerk() {
    let dir = tempfile::tempdir().unwrap();
    let mut episodes = Vec::new();
    for k in 0..3 {
        episodes.push(episode(
            &format!("a{k}-e000"),
            "gentle-ann",
            "swing",
            40,
            true,
            gentle,
        ));
        episodes.push(episode(
            &format!("b{k}-e000"),
            "rough-bob",
            "swing",
            40,
            true,
            aggressive,
        ));
    }
    let path = write(dir.path(), &episodes);
    let report = audit_dir(&path, &AuditOptions::default(), None, |_, _| {}).unwrap();
    assert_eq!(report.episodes, 6);
    let a = row(&report, "gentle-ann");
    let b = row(&report, "rough-bob");
    let (am, bm) = (a.action_magnitude.unwrap(), b.action_magnitude.unwrap());
    let (aj, bj) = (a.jerk.unwrap(), b.jerk.unwrap());
    assert!(bm > 5.0 * am, "magnitude {am} vs {bm}");
    assert!(bj > 100.0 * aj, "jerk {aj} vs {bj}");
    // ±1.8 on a bound of 2: |a| / 2 = 0.9 on every step; Δ²a = ±7.2 on a range of 4: 1.8.
    assert!((bm - 0.9).abs() < 1e-12, "{bm}");
    assert!((bj - 1.8).abs() < 1e-12, "{bj}");
    // The fixture's clocks: 20 ms per step (50 Hz), 2 ms operator → worker.
    let rate = b.achieved_rate_hz.unwrap();
    assert!((rate - 50.0).abs() < 1e-6, "{rate}");
    assert_eq!(b.latency_p50_ms, Some(2.0));
    // One distinct action per step but the first (which has none).
    assert_eq!(b.latency_samples, 3 * 39);
    assert_eq!(b.embodiments, vec!["pendulum".to_owned()]);
    assert_eq!(b.tasks, vec!["swing".to_owned()]);
    // The stored validation tag is read: every episode passed.
    assert!(report.validation.available);
    assert_eq!(report.validation.passed, 6);
    assert!(report.unreadable.is_empty());
}

#[test]
fn lockstep_episodes_have_no_achieved_rate() {
    let mut e = episode("l1-e000", "ann", "swing", 10, true, gentle);
    e.meta.lockstep = true;
    let m = EpisodeMetrics::from_record(&e);
    assert_eq!(m.achieved_rate_hz, None);
    let report = audit("mem", vec![m], &AuditOptions::default(), None);
    assert_eq!(report.operators[0].achieved_rate_hz, None);
    assert_eq!(report.operators[0].lockstep_episodes, 1);
    assert!(report.to_string().contains("n/a"));
}

#[test]
fn single_operator_task_and_dominant_share_are_flagged() {
    let mut episodes = Vec::new();
    // "solo": only ann. "shared": ann 3, bob 1 (75 % > 50 %). "fair": ann 2, bob 2.
    for k in 0..3 {
        episodes.push(episode(
            &format!("s{k}-e000"),
            "ann",
            "solo",
            10,
            true,
            gentle,
        ));
        episodes.push(episode(
            &format!("h{k}-e000"),
            "ann",
            "shared",
            10,
            true,
            gentle,
        ));
    }
    episodes.push(episode("h9-e000", "bob", "shared", 10, true, gentle));
    for k in 0..2 {
        episodes.push(episode(
            &format!("fa{k}-e000"),
            "ann",
            "fair",
            10,
            true,
            gentle,
        ));
        episodes.push(episode(
            &format!("fb{k}-e000"),
            "bob",
            "fair",
            10,
            true,
            gentle,
        ));
    }
    let metrics: Vec<EpisodeMetrics> = episodes.iter().map(EpisodeMetrics::from_record).collect();

    let report = audit("mem", metrics.clone(), &AuditOptions::default(), None);
    let flags: BTreeMap<&str, BiasKind> = report
        .bias_flags
        .iter()
        .map(|f| (f.task_id.as_str(), f.kind))
        .collect();
    assert_eq!(flags.get("solo"), Some(&BiasKind::SingleOperator));
    assert_eq!(flags.get("shared"), Some(&BiasKind::ShareExceeded));
    assert_eq!(flags.get("fair"), None);
    let shared = report
        .groups
        .iter()
        .find(|g| g.task_id == "shared")
        .unwrap();
    assert_eq!(
        (shared.top_operator.as_str(), shared.top_share),
        ("ann", 0.75)
    );
    assert!(report.to_string().contains("only ann contributed"));

    // A looser threshold clears "shared"; a single operator is flagged whatever the threshold.
    let loose = AuditOptions {
        max_share: 0.8,
        ..AuditOptions::default()
    };
    let report = audit("mem", metrics.clone(), &loose, None);
    let tasks: Vec<&str> = report
        .bias_flags
        .iter()
        .map(|f| f.task_id.as_str())
        .collect();
    assert_eq!(tasks, vec!["solo"]);

    // A plan line's max_share replaces the default for that line only.
    let plan = Plan {
        count: PlanCount::Committed,
        rows: vec![PlanRow {
            task_id: "fair".into(),
            embodiment: "pendulum".into(),
            target: 4,
            min_operators: 2,
            max_share: 0.4,
            ..PlanRow::simple("", "", 0, 1.0)
        }],
        ..Plan::default()
    };
    let report = audit("mem", metrics, &loose, Some(&plan));
    let fair = report
        .bias_flags
        .iter()
        .find(|f| f.task_id == "fair")
        .unwrap();
    assert_eq!((fair.kind, fair.threshold), (BiasKind::ShareExceeded, 0.4));
}

#[test]
fn ten_times_longer_episode_is_the_only_outlier() {
    let lengths = [20, 21, 22, 19, 20, 21, 200];
    let episodes: Vec<EpisodeRecord> = lengths
        .iter()
        .enumerate()
        .map(|(k, &n)| {
            let operator = if k % 2 == 0 { "ann" } else { "bob" };
            episode(&format!("o{k}-e000"), operator, "swing", n, true, gentle)
        })
        .collect();
    let metrics: Vec<EpisodeMetrics> = episodes.iter().map(EpisodeMetrics::from_record).collect();
    let report = audit("mem", metrics, &AuditOptions::default(), None);
    let length_outliers: Vec<&str> = report
        .outliers
        .iter()
        .filter(|o| o.metric == Metric::Length)
        .map(|o| o.episode_id.as_str())
        .collect();
    assert_eq!(length_outliers, vec!["o6-e000"]);
    let o = &report.outliers[0];
    assert_eq!((o.value, o.median), (200.0, 21.0));
    assert!(o.z > 3.5, "{}", o.z);
    assert_eq!(o.operator_id, "ann");

    // The z-scores themselves: median 21, MAD 1 ⇒ 0.6745 × (x − 21).
    let z = robust_z_scores(&lengths.map(f64::from));
    assert!((z[6] - 0.6745 * 179.0).abs() < 1e-9, "{z:?}");
    assert!(z[..6].iter().all(|z| z.abs() < 3.5), "{z:?}");
    // All equal but one: the MAD is 0 and the mean absolute deviation takes over.
    let z = robust_z_scores(&[10.0, 10.0, 10.0, 10.0, 100.0]);
    assert!(z[4] > 3.5 && z[..4].iter().all(|z| *z == 0.0), "{z:?}");
    // All equal: nothing stands out.
    assert_eq!(robust_z_scores(&[3.0; 4]), vec![0.0; 4]);
}

#[test]
fn success_rates_and_wilson_intervals_match_hand_computation() {
    // ann: 8 of 10 successful. Wilson 95 % (z = 1.959964): p = 0.8, z² / n = 0.384146,
    // centre = (0.8 + 0.192073) / 1.384146 = 0.716740, half-width = 1.959964 × √(0.016 +
    // 0.009604) / 1.384146 = 0.226578 ⇒ [0.490162, 0.943318].
    let metrics: Vec<EpisodeMetrics> = (0..10)
        .map(|k| episode(&format!("w{k}-e000"), "ann", "swing", 6, k < 8, gentle))
        .map(|e| EpisodeMetrics::from_record(&e))
        .collect();
    let report = audit("mem", metrics, &AuditOptions::default(), None);
    let ann = row(&report, "ann");
    assert_eq!((ann.episodes, ann.successes), (10, 8));
    assert_eq!(ann.success_rate, Some(0.8));
    let ci = ann.success_interval.unwrap();
    assert!((ci.low - 0.490_162).abs() < 1e-6, "{ci:?}");
    assert!((ci.high - 0.943_318).abs() < 1e-6, "{ci:?}");
    assert!(report.to_string().contains("80 % [49–94]"));

    // Edge cases: 0 of n and n of n stay inside [0, 1] and are not degenerate.
    let none = wilson_interval(0, 5).unwrap();
    assert_eq!(none.low, 0.0);
    assert!((none.high - 0.434_482).abs() < 1e-6, "{none:?}");
    let all = wilson_interval(5, 5).unwrap();
    assert!(
        (all.low - 0.565_518).abs() < 1e-6 && all.high == 1.0,
        "{all:?}"
    );
    assert_eq!(wilson_interval(0, 0), None);
}

#[test]
fn plan_completion_counts_per_mode_and_operators() {
    let mut episodes = [
        // swing: ann 3 successes + 1 failure, bob 1 success, cat 1 aborted success.
        episode("p0-e000", "ann", "swing", 6, true, gentle),
        episode("p1-e000", "ann", "swing", 6, true, gentle),
        episode("p2-e000", "ann", "swing", 6, true, gentle),
        episode("p3-e000", "ann", "swing", 6, false, gentle),
        episode("p4-e000", "bob", "swing", 6, true, gentle),
        episode("p5-e000", "cat", "swing", 6, true, gentle),
        // An unplanned task.
        episode("q0-e000", "ann", "other", 6, true, gentle),
    ];
    episodes[5].meta.outcome = EpisodeOutcome::Aborted;
    let metrics: Vec<EpisodeMetrics> = episodes.iter().map(EpisodeMetrics::from_record).collect();
    let line = |target, min_operators| PlanRow {
        task_id: "swing".into(),
        embodiment: "pendulum".into(),
        target,
        min_operators,
        max_share: 0.5,
        ..PlanRow::simple("", "", 0, 1.0)
    };
    let plan = Plan {
        count: PlanCount::Successes,
        rows: vec![
            line(4, 3),
            PlanRow {
                task_id: "absent".into(),
                ..line(2, 1)
            },
        ],
        ..Plan::default()
    };
    let report = audit(
        "mem",
        metrics.clone(),
        &AuditOptions::default(),
        Some(&plan),
    );
    let p = report.plan.as_ref().unwrap();
    let swing = &p.lines[0];
    assert_eq!(
        (swing.counted, swing.successful, swing.committed),
        (4, 4, 5)
    );
    assert_eq!(swing.operators, 2);
    assert_eq!(swing.top_share, 0.75);
    // Target reached, but 2 distinct operators of the 3 required.
    assert!(!swing.complete);
    let absent = &p.lines[1];
    assert_eq!(
        (absent.counted, absent.operators, absent.complete),
        (0, 0, false)
    );
    assert_eq!(
        p.unplanned,
        vec![("other".to_owned(), "pendulum".to_owned())]
    );
    let text = report.to_string();
    assert!(text.contains("4/4") && text.contains("2/3"), "{text}");

    // Counting every committed (non-aborted) episode, with two operators required: complete.
    let plan = Plan {
        count: PlanCount::Committed,
        rows: vec![line(5, 2)],
        ..Plan::default()
    };
    let report = audit("mem", metrics, &AuditOptions::default(), Some(&plan));
    let swing = &report.plan.as_ref().unwrap().lines[0];
    assert_eq!((swing.counted, swing.operators), (5, 2));
    assert!(swing.complete);
}

#[test]
fn quarantine_reasons_are_counted_from_the_validation_tags() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("q");
    let mut writer = DatasetWriter::create_or_open(&path, WriterOptions::default()).unwrap();
    writer
        .commit(&episode("v0-e000", "ann", "swing", 6, true, gentle))
        .unwrap();
    for (id, reasons) in [
        ("v1-e000", vec!["too_short: 3 steps".to_owned()]),
        (
            "v2-e000",
            vec!["too_short: 2 steps".to_owned(), "rate: 10 Hz".to_owned()],
        ),
    ] {
        let tags = CommitTags {
            validation: Validation::Quarantined(reasons),
            ..CommitTags::default()
        };
        writer
            .commit_with(&episode(id, "bob", "swing", 6, true, gentle), &tags)
            .unwrap();
    }
    writer.finish().unwrap();
    let report = audit_dir(&path, &AuditOptions::default(), None, |_, _| {}).unwrap();
    let v = &report.validation;
    assert!(v.available);
    // The stored tags are counted as stored …
    assert_eq!((v.stored_passed, v.stored_quarantined), (1, 2));
    // … but the audit reports what the gate says now: the 6-step episodes are not too short,
    // so the stored verdicts of v1 and v2 are shown as judged differently.
    assert_eq!(v.passed, 3);
    assert!(v.quarantined.is_empty());
    assert_eq!(v.judged_differently, vec!["v1-e000", "v2-e000"]);
    let text = report.to_string();
    assert!(
        text.contains(&format!(
            "current gate v{}): 3 pass, 0 fail",
            corral_dataset::verdicts::GATE_VERSION
        )),
        "{text}"
    );
    assert!(
        text.contains(
            "stored at commit: 1 passed, 2 quarantined; judged differently now: v1-e000, v2-e000"
        ),
        "{text}"
    );
}

#[test]
fn the_audit_fails_what_the_current_gate_fails_whatever_was_stored() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("q");
    let mut writer = DatasetWriter::create_or_open(&path, WriterOptions::default()).unwrap();
    writer
        .commit(&episode("w0-e000", "ann", "swing", 8, true, gentle))
        .unwrap();
    // Stored as passed, yet commanded 1e300 N·m once: an absurd command today's gate catches.
    let mut absurd = episode("w1-e000", "bob", "swing", 8, true, gentle);
    absurd.steps[3].action_commanded = Some(ActionPayload::JointEfforts(vec![1e300]));
    absurd.steps[3].action_executed = vec![2.0];
    writer.commit(&absurd).unwrap();
    writer.finish().unwrap();
    let report = audit_dir(&path, &AuditOptions::default(), None, |_, _| {}).unwrap();
    let v = &report.validation;
    assert_eq!((v.stored_passed, v.stored_quarantined), (2, 0));
    assert_eq!(v.passed, 1);
    assert_eq!(v.quarantined.len(), 1);
    assert_eq!(v.quarantined[0].episode_id, "w1-e000");
    assert!(
        v.quarantined[0].reasons[0].starts_with("absurd_command:"),
        "{:?}",
        v.quarantined[0].reasons
    );
    assert_eq!(v.judged_differently, vec!["w1-e000"]);
}

#[test]
fn no_validation_data_is_said_honestly() {
    let e = episode("n0-e000", "ann", "swing", 6, true, gentle);
    let report = audit(
        "mem",
        vec![EpisodeMetrics::from_record(&e)],
        &AuditOptions::default(),
        None,
    );
    assert!(!report.validation.available);
    assert!(
        report
            .to_string()
            .contains("validation: all passed (no quarantine data)")
    );
}

#[test]
fn progress_is_reported_per_episode() {
    let dir = tempfile::tempdir().unwrap();
    let episodes: Vec<EpisodeRecord> = (0..4)
        .map(|k| episode(&format!("g{k}-e000"), "ann", "swing", 5, true, gentle))
        .collect();
    let path = write(dir.path(), &episodes);
    let mut calls = Vec::new();
    audit_dir(&path, &AuditOptions::default(), None, |done, total| {
        calls.push((done, total));
    })
    .unwrap();
    assert_eq!(calls, vec![(1, 4), (2, 4), (3, 4), (4, 4)]);
}

/// Checks that every tag opened in `html` is closed in order (void elements and `<!…>` aside,
/// self-closing `<…/>` accepted), that no attribute value contains a raw `<`, and returns the
/// tag names seen.
fn check_balanced(html: &str) -> Vec<String> {
    const VOID: [&str; 2] = ["meta", "br"];
    let mut stack: Vec<String> = Vec::new();
    let mut seen = Vec::new();
    let mut rest = html;
    while let Some(start) = rest.find('<') {
        let after = &rest[start + 1..];
        let end = after.find('>').unwrap();
        let tag = &after[..end];
        assert!(!tag.contains('<'), "`<` inside a tag: {tag}");
        rest = &after[end + 1..];
        if tag.starts_with('!') || tag.starts_with('?') {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            let open = stack
                .pop()
                .unwrap_or_else(|| panic!("</{name}> closes nothing"));
            assert_eq!(open, name.trim(), "</{name}> closes <{open}>");
            continue;
        }
        let name: String = tag
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        assert!(!name.is_empty(), "bad tag <{tag}>");
        seen.push(name.clone());
        if tag.ends_with('/') || VOID.contains(&name.as_str()) {
            continue;
        }
        stack.push(name);
    }
    assert!(stack.is_empty(), "unclosed: {stack:?}");
    seen
}

#[test]
fn html_report_is_well_formed_self_contained_and_names_every_operator() {
    let dir = tempfile::tempdir().unwrap();
    let mut episodes = Vec::new();
    let operators = ["gentle-ann", "rough-bob", "o'brien & <co>"];
    for k in 0..4 {
        for (o, op) in operators.iter().enumerate() {
            let action: fn(u32) -> f64 = if o == 1 { aggressive } else { gentle };
            let task = if k == 3 { "solo" } else { "swing" };
            if task == "solo" && o > 0 {
                continue;
            }
            episodes.push(episode(
                &format!("x{k}{o}-e000"),
                op,
                task,
                10 + k,
                k % 2 == 0,
                action,
            ));
        }
    }
    let path = write(dir.path(), &episodes);
    let plan = Plan {
        count: PlanCount::Successes,
        rows: vec![PlanRow {
            task_id: "swing".into(),
            embodiment: "pendulum".into(),
            target: 6,
            min_operators: 3,
            max_share: 0.4,
            ..PlanRow::simple("", "", 0, 1.0)
        }],
        ..Plan::default()
    };
    let report = audit_dir(&path, &AuditOptions::default(), Some(&plan), |_, _| {}).unwrap();
    let html = render_html(&report).unwrap();

    assert!(html.starts_with("<!DOCTYPE html>"));
    let tags = check_balanced(&html);
    // One SVG per plot: success rate, length, magnitude, jerk, latency, episodes per task.
    assert_eq!(tags.iter().filter(|t| *t == "svg").count(), 6);
    assert_eq!(html.matches("<svg").count(), 6);
    for op in ["gentle-ann", "rough-bob", "o&#39;brien &amp; &lt;co&gt;"] {
        assert!(html.contains(op), "{op} missing");
    }
    // Every SVG part is XML on its own: balanced too, with its namespace.
    for part in html.split("<svg").skip(1) {
        let svg = format!("<svg{}", &part[..part.find("</svg>").unwrap() + 6]);
        check_balanced(&svg);
        assert!(svg.contains("xmlns=\"http://www.w3.org/2000/svg\""));
    }
    // Nothing external: no scripts, stylesheets, images or fonts by URL. The SVG namespace is
    // an identifier, not a reference.
    let stripped = html.replace("xmlns=\"http://www.w3.org/2000/svg\"", "");
    for needle in [
        "http://", "https://", "<script", "<link", "src=", "href=", "url(", "@import",
    ] {
        assert!(!stripped.contains(needle), "found {needle}");
    }
    for section in [
        "Operators",
        "Task × embodiment",
        "Style bias",
        "Outlier",
        "Plan completion",
    ] {
        assert!(html.contains(section), "{section} missing");
    }
}

#[test]
fn json_report_has_the_tables() {
    let metrics: Vec<EpisodeMetrics> = (0..3)
        .map(|k| episode(&format!("j{k}-e000"), "ann", "swing", 6, true, gentle))
        .map(|e| EpisodeMetrics::from_record(&e))
        .collect();
    let report = audit("mem", metrics, &AuditOptions::default(), None);
    let json: serde_json::Value = serde_json::to_value(&report).unwrap();
    assert_eq!(json["episodes"], 3);
    assert_eq!(json["operators"][0]["operator_id"], "ann");
    assert_eq!(json["bias_flags"][0]["kind"], "single_operator");
    assert!(json.get("episode_metrics").is_none());
}
