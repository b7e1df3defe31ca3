//! `audit` judging operators: a jerky operator is flagged on jerk whatever its share of the
//! task (a quarter, half, three quarters) and nobody else is; gentle and aggressive operators
//! get different style profiles and no flag; a duplicated episode or two identical episodes
//! cannot shrink a spread into false flags; the quality score orders a worse operator below a
//! better one and scores operators on par at 50 whatever the task's scale; clip rate and idle
//! share are measured from the steps as documented; the JSON keeps its documented shape.
//!
//! The metrics are built directly (known values, a deterministic ±15 % jitter per episode), so
//! each test states exactly what the data hold.

use std::collections::BTreeSet;

use corral_dataset::audit::{
    AuditOptions, AuditReport, EpisodeMetrics, FlagRatios, Metric, audit, quality_scores,
    render_html, robust_z_scores,
};
use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
use corral_wire::teleop_to_worker::ActionPayload;

use crate::fixtures::{self, Spec};

/// A deterministic number in [−1, 1] from a string (FNV-1a).
fn jitter(key: &str) -> f64 {
    let h = key.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    ((h % 2001) as f64) / 1000.0 - 1.0
}

/// How an operator drives, before the per-episode jitter.
#[derive(Debug, Clone, Copy)]
struct Habit {
    jerk: f64,
    chatter: f64,
    magnitude: f64,
    duration_s: f64,
    clip_rate: f64,
    idle_share: f64,
    /// Every `fail_every`-th episode fails (0: none fails).
    fail_every: usize,
}

// Relative jerk (jerk / magnitude) 0.2, as the scripted operators drive.
const NOMINAL: Habit = Habit {
    jerk: 0.05,
    chatter: 1.3,
    magnitude: 0.25,
    duration_s: 6.0,
    clip_rate: 0.005,
    idle_share: 0.03,
    fail_every: 0,
};

/// Episode `k` of `operator` on `task`: every metric its habit's value ±15 %.
fn metrics(operator: &str, task: &str, k: usize, habit: Habit) -> EpisodeMetrics {
    let id = format!("{operator}-{task}-e{k:03}");
    let vary = |what: &str, v: f64| v * (1.0 + 0.15 * jitter(&format!("{id}/{what}")));
    let success = habit.fail_every == 0 || !(k + 1).is_multiple_of(habit.fail_every);
    let duration_s = vary("duration", habit.duration_s);
    EpisodeMetrics {
        episode_id: id.clone(),
        operator_id: operator.to_owned(),
        proficiency: String::new(),
        embodiment: "arm".to_owned(),
        task_id: task.to_owned(),
        success,
        outcome: if success {
            EpisodeOutcome::Success
        } else {
            EpisodeOutcome::Failure
        },
        length: (duration_s * 50.0).round() as u32,
        action_magnitude: Some(vary("magnitude", habit.magnitude)),
        jerk: Some(vary("jerk", habit.jerk)),
        chatter: Some(vary("chatter", habit.chatter)),
        clip_rate: Some(vary("clip", habit.clip_rate)),
        idle_share: Some(vary("idle", habit.idle_share)),
        duration_s: Some(duration_s),
        achieved_rate_hz: None,
        control_rate_hz: 50.0,
        lockstep: true,
        latencies_ns: Vec::new(),
        quarantine_reasons: None,
        stored_reasons: None,
    }
}

/// `n` episodes of `operator` on `task`, numbered from `from`.
fn episodes(
    operator: &str,
    task: &str,
    from: usize,
    n: usize,
    habit: Habit,
) -> Vec<EpisodeMetrics> {
    (from..from + n)
        .map(|k| metrics(operator, task, k, habit))
        .collect()
}

/// (operator, task, metric) of every operator flag.
fn flags(report: &AuditReport) -> BTreeSet<(String, String, Metric)> {
    report
        .operator_flags
        .iter()
        .map(|f| (f.operator.clone(), f.task.clone(), f.comparison.metric))
        .collect()
}

fn run(list: &[EpisodeMetrics]) -> AuditReport {
    audit("mem", list.to_vec(), &AuditOptions::default(), None)
}

/// Commands sawing back and forth: chatter 5× (as the corrupted-dataset generator's jerky
/// operator measures), relative jerk only 2×, below its flag ratio.
fn jerky() -> Habit {
    Habit {
        jerk: 2.0 * NOMINAL.jerk,
        chatter: 5.0 * NOMINAL.chatter,
        ..NOMINAL
    }
}

#[test]
fn audit_flags_a_jerky_operator_whatever_its_share_of_the_group() {
    // 12 episodes of one task: the jerky operator holds 3, 6 or 9 of them.
    let cases: [(&str, Vec<(&str, usize)>); 4] = [
        (
            "a quarter",
            vec![("jay", 3), ("ann", 3), ("bob", 3), ("cat", 3)],
        ),
        ("half", vec![("jay", 6), ("ann", 3), ("bob", 3)]),
        ("three quarters", vec![("jay", 9), ("ann", 3)]),
        // The others too few to be judged themselves, enough together.
        (
            "three quarters, one episode each",
            vec![("jay", 9), ("ann", 1), ("bob", 1), ("cat", 1)],
        ),
    ];
    for (case, operators) in cases {
        let mut list = Vec::new();
        for (op, n) in &operators {
            let habit = if *op == "jay" { jerky() } else { NOMINAL };
            list.extend(episodes(op, "stack", 0, *n, habit));
        }
        let report = run(&list);
        let expected = BTreeSet::from([("jay".to_owned(), "stack".to_owned(), Metric::Chatter)]);
        assert_eq!(
            flags(&report),
            expected,
            "{case}: {:#?}",
            report.operator_flags
        );
        let flag = &report.operator_flags[0];
        let c = &flag.comparison;
        assert_eq!(c.n_operator, operators[0].1 as u64, "{case}");
        assert_eq!(c.n_others, (12 - operators[0].1) as u64, "{case}");
        let ratio = c.ratio.unwrap();
        assert!((3.5..7.5).contains(&ratio), "{case}: ratio {ratio}");
        assert!(c.standardized_difference.unwrap() >= 3.0, "{case}: {c:?}");
        // The reason carries the numbers.
        for needle in [
            format!("{:.2}", c.operator_value),
            format!("{:.2}", c.reference),
            format!("{ratio:.2}×"),
            format!("median of {} episodes", c.n_operator),
        ] {
            assert!(
                flag.reason.contains(&needle),
                "{case}: {needle} in {}",
                flag.reason
            );
        }
        assert!(
            report
                .to_string()
                .contains("FLAG jay on stack/arm: chatter"),
            "{case}"
        );
        // The jerky operator scores below every clean one.
        let score = |op: &str| {
            report
                .operators
                .iter()
                .find(|o| o.operator_id == op)
                .and_then(|o| o.quality_score)
                .unwrap()
        };
        for (op, _) in &operators[1..] {
            assert!(
                score("jay") < score(op),
                "{case}: jay {} vs {op} {}",
                score("jay"),
                score(op)
            );
        }
    }
}

/// Four operators on two tasks: gentle (small commands, slower, less jerk), aggressive (large
/// commands, faster, 6× the gentle one's jerk, as the scripted styles on the arms: jerk grows
/// with how hard one drives), two nominal.
fn styled_dataset() -> Vec<EpisodeMetrics> {
    let gentle = Habit {
        magnitude: 0.1,
        duration_s: 10.0,
        jerk: 0.4 * NOMINAL.jerk,
        ..NOMINAL
    };
    let aggressive = Habit {
        magnitude: 0.55,
        duration_s: 3.5,
        jerk: 2.5 * NOMINAL.jerk,
        ..NOMINAL
    };
    let mut list = Vec::new();
    for task in ["stack", "wipe"] {
        list.extend(episodes("gil", task, 0, 5, gentle));
        list.extend(episodes("ari", task, 0, 4, aggressive));
        list.extend(episodes("nia", task, 0, 6, NOMINAL));
        list.extend(episodes("ned", task, 0, 4, NOMINAL));
    }
    list
}

#[test]
fn audit_gives_gentle_and_aggressive_operators_style_profiles_and_no_flag() {
    let report = run(&styled_dataset());
    assert!(
        report.operator_flags.is_empty(),
        "{:#?}",
        report.operator_flags
    );
    assert!(report.outliers.is_empty(), "{:#?}", report.outliers);
    for task in ["stack", "wipe"] {
        let labels = |op: &str| {
            report
                .style_profiles
                .iter()
                .find(|p| p.operator == op && p.task == task)
                .unwrap()
                .labels
                .clone()
        };
        assert_eq!(labels("gil"), vec!["gentle", "slower"], "{task}");
        assert_eq!(labels("ari"), vec!["aggressive", "faster"], "{task}");
        assert!(
            labels("nia").is_empty() && labels("ned").is_empty(),
            "{task}"
        );
        let gil = report
            .style_profiles
            .iter()
            .find(|p| p.operator == "gil" && p.task == task)
            .unwrap();
        let magnitude = gil.action_magnitude.as_ref().unwrap();
        assert!(magnitude.ratio.unwrap() < 0.5, "{magnitude:?}");
        assert_eq!((magnitude.n_operator, magnitude.n_others), (5, 14));
    }
    let text = report.to_string();
    assert!(
        text.contains("Operator flags") && text.contains("aggressive, faster"),
        "{text}"
    );
}

#[test]
fn audit_one_duplicated_episode_flags_nothing_new() {
    // Clean styles, and a dataset with a jerky operator: every single episode duplicated in
    // turn (an exact copy under a new id) leaves the flags and the outliers as they were.
    let mut jerky_list = episodes("jay", "stack", 0, 3, jerky());
    for op in ["ann", "bob", "cat"] {
        jerky_list.extend(episodes(op, "stack", 0, 3, NOMINAL));
    }
    for list in [styled_dataset(), jerky_list] {
        let before = run(&list);
        let outliers = |r: &AuditReport| -> BTreeSet<(String, Metric)> {
            r.outliers
                .iter()
                .map(|o| (o.episode_id.clone(), o.metric))
                .collect()
        };
        for k in 0..list.len() {
            let mut copy = list[k].clone();
            copy.episode_id.push_str("-copy");
            let mut with = list.clone();
            with.push(copy);
            let after = run(&with);
            assert!(
                flags(&after).is_subset(&flags(&before)),
                "duplicating {}: {:#?}",
                list[k].episode_id,
                after.operator_flags
            );
            let new: Vec<_> = outliers(&after)
                .difference(&outliers(&before))
                .filter(|(id, _)| !id.ends_with("-copy"))
                .cloned()
                .collect();
            assert!(
                new.is_empty(),
                "duplicating {}: {new:?}",
                list[k].episode_id
            );
        }
    }
}

#[test]
fn audit_two_identical_episodes_cannot_shrink_the_spread_into_a_flag() {
    // A group of five: two identical episodes of ann, three of bob with 36 % more chatter.
    let mut list = vec![
        metrics("ann", "stack", 0, NOMINAL),
        metrics("ann", "stack", 0, NOMINAL),
    ];
    list[1].episode_id.push_str("-twin");
    for (k, factor) in [1.36, 1.37, 1.355].into_iter().enumerate() {
        let mut e = metrics("bob", "stack", k, NOMINAL);
        e.chatter = Some(list[0].chatter.unwrap() * factor);
        list.push(e);
    }
    let chatter: Vec<f64> = list.iter().map(|e| e.chatter.unwrap()).collect();
    // Median and MAD alone call the twins far out (the problem this rule replaces).
    assert!(
        robust_z_scores(&chatter).iter().any(|z| z.abs() > 10.0),
        "{chatter:?}"
    );

    // Default options, and with the minimum evidence lowered so that ann and bob are compared.
    let compared = AuditOptions {
        operator_min_episodes: 2,
        others_min_episodes: 2,
        ..AuditOptions::default()
    };
    for options in [AuditOptions::default(), compared.clone()] {
        let report = audit("mem", list.clone(), &options, None);
        assert!(
            report.operator_flags.is_empty(),
            "{:#?}",
            report.operator_flags
        );
        assert!(report.outliers.is_empty(), "{:#?}", report.outliers);
    }
    // What holds it back is the effect size: require only 1.2× and bob is flagged (the floored
    // spread, 10 % of the reference, puts 36 % at 3.6 spreads).
    let loose = AuditOptions {
        flag_ratios: FlagRatios {
            chatter: 1.2,
            ..FlagRatios::default()
        },
        ..compared
    };
    let report = audit("mem", list, &loose, None);
    let expected = BTreeSet::from([("bob".to_owned(), "stack".to_owned(), Metric::Chatter)]);
    assert_eq!(flags(&report), expected);
    let d = report.operator_flags[0]
        .comparison
        .standardized_difference
        .unwrap();
    assert!((d - 3.6).abs() < 0.1, "{d}");
}

#[test]
fn audit_quality_score_orders_a_worse_operator_below_a_better_one() {
    let better = Habit {
        fail_every: 10,
        ..NOMINAL
    };
    let worse = Habit {
        jerk: 2.5 * NOMINAL.jerk,
        idle_share: 0.15,
        duration_s: 8.0,
        fail_every: 2,
        ..NOMINAL
    };
    let mut list = Vec::new();
    // Two tasks ten times apart in jerk: normalised against each group, they compare.
    for (task, scale) in [("stack", 1.0), ("wipe", 10.0)] {
        let scaled = |h: Habit| Habit {
            jerk: h.jerk * scale,
            ..h
        };
        list.extend(episodes("bea", task, 0, 10, scaled(better)));
        list.extend(episodes("wes", task, 0, 10, scaled(worse)));
        list.extend(episodes("nia", task, 0, 10, scaled(better)));
    }
    let scores = quality_scores(&list, &AuditOptions::default());
    let of = |op: &str| scores.iter().find(|q| q.operator_id == op).unwrap();
    let (bea, wes) = (of("bea"), of("wes"));
    let (b, w) = (bea.score.unwrap(), wes.score.unwrap());
    assert!(w < b, "wes {w} vs bea {b}");
    assert!((0.0..=100.0).contains(&w) && (0.0..=100.0).contains(&b));
    assert!(w < 35.0 && b > 50.0, "wes {w}, bea {b}");
    let (bc, wc) = (bea.components, wes.components);
    assert!(wc.success_rate.unwrap() < bc.success_rate.unwrap());
    assert!(wc.jerk.unwrap() < bc.jerk.unwrap());
    assert!(wc.idle_share.unwrap() < bc.idle_share.unwrap());
    assert!(wc.time_to_success.unwrap() < bc.time_to_success.unwrap());
    assert_eq!((bea.episodes, bea.groups), (20, 2));
    // The report shows the same numbers.
    let report = run(&list);
    let row = report
        .operators
        .iter()
        .find(|o| o.operator_id == "wes")
        .unwrap();
    assert_eq!(row.quality_score, wes.score);
    assert_eq!(row.quality_components, wes.components);
    // The worse operator is also flagged where it is far worse, on both tasks: idle share 5×
    // the others'. Its relative jerk, 2.5× theirs, lowers its score but is never a flag. Its success rate, 50 % of 10 against 90 % of 20, is not: the
    // Wilson intervals ([24, 76 %] and [70, 97 %]) overlap.
    let flagged: BTreeSet<(String, Metric)> = report
        .operator_flags
        .iter()
        .map(|f| (format!("{}/{}", f.operator, f.task), f.comparison.metric))
        .collect();
    let expected: BTreeSet<(String, Metric)> = ["wes/stack", "wes/wipe"]
        .into_iter()
        .flat_map(|g| [(g.to_owned(), Metric::IdleShare)])
        .collect();
    assert_eq!(flagged, expected);

    // Operators on par score 50, whatever the task's scale.
    let mut same = Vec::new();
    for (task, scale) in [("stack", 1.0), ("wipe", 10.0)] {
        for op in ["ann", "bob"] {
            let mut list = episodes("ann", task, 0, 4, NOMINAL);
            for e in &mut list {
                e.operator_id = op.to_owned();
                e.episode_id = format!("{op}-{}", e.episode_id);
                e.jerk = e.jerk.map(|j| j * scale);
            }
            same.extend(list);
        }
    }
    for q in quality_scores(&same, &AuditOptions::default()) {
        assert!((q.score.unwrap() - 50.0).abs() < 1e-9, "{q:?}");
    }
    // Alone on its tasks, nobody to compare with: no score.
    let alone = episodes("solo", "stack", 0, 4, NOMINAL);
    assert_eq!(
        quality_scores(&alone, &AuditOptions::default())[0].score,
        None
    );
}

#[test]
fn audit_flags_success_only_when_the_intervals_do_not_overlap() {
    let poor = Habit {
        fail_every: 1,
        ..NOMINAL
    };
    // 0 of 3 against 9 of 9: Wilson [0, 56 %] against [70, 100 %].
    let mut list = episodes("pat", "stack", 0, 3, poor);
    list.extend(episodes("ann", "stack", 0, 9, NOMINAL));
    let report = run(&list);
    assert_eq!(
        flags(&report),
        BTreeSet::from([("pat".to_owned(), "stack".to_owned(), Metric::SuccessRate)])
    );
    assert!(report.operator_flags[0].reason.contains("do not overlap"));
    // 0 of 3 against 4 of 4 overlaps ([0, 56 %] against [51, 100 %]): no flag.
    let mut list = episodes("pat", "stack", 0, 3, poor);
    list.extend(episodes("ann", "stack", 0, 4, NOMINAL));
    assert!(run(&list).operator_flags.is_empty());
}

#[test]
fn audit_json_keeps_the_documented_shape() {
    let mut list = episodes("jay", "stack", 0, 4, jerky());
    list.extend(episodes("ann", "stack", 0, 4, NOMINAL));
    let report = run(&list);
    let json = serde_json::to_value(&report).unwrap();
    let flag = &json["operator_flags"][0];
    for key in [
        "operator",
        "task",
        "embodiment",
        "metric",
        "operator_value",
        "reference",
        "ratio",
        "spread",
        "standardized_difference",
        "reason",
        "n_operator",
        "n_others",
        "other_operators",
    ] {
        assert!(
            flag.get(key).is_some(),
            "operator_flags[0].{key} missing: {flag}"
        );
    }
    assert_eq!(flag["operator"], "jay");
    assert_eq!(flag["metric"], "chatter");
    assert_eq!(
        (flag["n_operator"].as_u64(), flag["n_others"].as_u64()),
        (Some(4), Some(4))
    );
    let op = &json["operators"][0];
    assert!(op["quality_score"].is_number(), "{op}");
    for key in [
        "success_rate",
        "time_to_success",
        "jerk",
        "clip_rate",
        "idle_share",
    ] {
        assert!(op["quality_components"][key].is_number(), "{key}: {op}");
    }
    let style = &json["style_profiles"][0];
    assert!(style["action_magnitude"]["ratio"].is_number(), "{style}");
    assert!(style["labels"].is_array());
    // The HTML has the new sections and still exactly its six plots.
    let html = render_html(&report).unwrap();
    for section in ["Operator flags", "Style profiles", "quality"] {
        assert!(html.contains(section), "{section}");
    }
    assert_eq!(html.matches("<svg").count(), 6);
}

/// An episode on a one-dimensional space of `kind` over [-2, 2] commanding `actions` (one per
/// step; `None` = nothing arrived yet).
fn measured(kind: ActionKind, actions: &[Option<f64>]) -> EpisodeMetrics {
    let mut e = fixtures::episode(&Spec {
        steps: actions.len() as u32,
        images: false,
        ..Spec::new("m1-e000")
    });
    e.meta.action_space = ActionSpace {
        kind,
        low: vec![-2.0],
        high: vec![2.0],
        names: vec!["a".into()],
    };
    for (s, a) in e.steps.iter_mut().zip(actions) {
        s.action_commanded = a.map(|v| match kind {
            ActionKind::JointPositions => ActionPayload::JointPositions(vec![v]),
            _ => ActionPayload::JointEfforts(vec![v]),
        });
    }
    EpisodeMetrics::from_record(&e)
}

#[test]
fn audit_measures_clip_rate_and_idle_share_from_the_steps() {
    // Efforts (rate-like): zero (within 1 % of the bound, 0.02) is idle.
    let e = measured(
        ActionKind::JointEfforts,
        &[
            None,
            Some(0.0),
            Some(0.01),
            Some(1.0),
            Some(3.0),
            Some(-2.5),
            Some(1.0),
            Some(-0.5),
        ],
    );
    // 7 commanded steps, 2 outside [-2, 2].
    assert_eq!(e.clip_rate, Some(2.0 / 7.0));
    // Nothing yet, 0 and 0.01: 3 of 8.
    assert_eq!(e.idle_share, Some(3.0 / 8.0));
    // 8 steps at 50 Hz.
    assert_eq!(e.duration_s, Some(8.0 / 50.0));

    // Positions (hold-like): an unchanged target (within 1 % of the range, 0.04) is idle, a
    // held non-zero target too; the first command is not.
    let e = measured(
        ActionKind::JointPositions,
        &[
            Some(1.0),
            Some(1.0),
            Some(1.03),
            Some(1.5),
            Some(1.5),
            Some(0.0),
        ],
    );
    assert_eq!(e.idle_share, Some(3.0 / 6.0));
    assert_eq!(e.clip_rate, Some(0.0));
}

#[test]
fn audit_measures_chatter_from_consecutive_increments() {
    let chatter = |actions: &[f64]| {
        let steps: Vec<Option<f64>> = actions.iter().copied().map(Some).collect();
        measured(ActionKind::JointEfforts, &steps).chatter
    };
    // Smooth: the increments never change sign.
    assert_eq!(chatter(&[0.0, 0.1, 0.2, 0.3, 0.4]), Some(1.0));
    // Sawing on every step: every window alternates, floored at 1 − p = 0.01.
    let saw = chatter(&[0.5, -0.5, 0.5, -0.5, 0.5]).unwrap();
    assert!((saw - 100.0).abs() < 1e-9, "{saw}");
    // Increments +1, −1, +1, +1, −0.5: windows (+−+) alternate, (−++) and (++−) do not, so
    // p = 1/3 and chatter = 1 / (2/3).
    let mixed = chatter(&[0.0, 1.0, 0.0, 1.0, 2.0, 1.5]).unwrap();
    assert!((mixed - 1.5).abs() < 1e-12, "{mixed}");
    // A held value is no increment: the window through it drops out, the next alternates.
    let held = chatter(&[0.1, 0.1, 0.2, 0.1, 0.2]).unwrap();
    assert!((held - 100.0).abs() < 1e-9, "{held}");
    // Three commands make no window; a step without a command breaks the run.
    assert_eq!(chatter(&[0.0, 1.0, 0.0]), None);
    let broken = measured(
        ActionKind::JointEfforts,
        &[Some(0.0), Some(1.0), None, Some(0.0), Some(1.0), Some(0.0)],
    );
    assert_eq!(broken.chatter, None);
}

/// A bang-bang swing-up driven hard has 4.4× the relative jerk of gentle and nominal drivers
/// (measured on the pendulum) without sawing back and forth: no flag, only a lower smoothness
/// component. A sawing operator in the same group is flagged on chatter.
#[test]
fn audit_flags_chatter_not_the_relative_jerk_of_a_bang_bang_style() {
    let bang_bang = Habit {
        jerk: 4.4 * NOMINAL.jerk,
        ..NOMINAL
    };
    let mut list = episodes("agg", "swing", 0, 5, bang_bang);
    list.extend(episodes("gen", "swing", 0, 5, NOMINAL));
    list.extend(episodes("nom", "swing", 0, 5, NOMINAL));
    let report = run(&list);
    assert!(
        report.operator_flags.is_empty(),
        "{:#?}",
        report.operator_flags
    );
    let agg = quality_scores(&list, &AuditOptions::default())
        .into_iter()
        .find(|q| q.operator_id == "agg")
        .unwrap();
    assert!(agg.components.jerk.unwrap() < 10.0, "{agg:?}");

    list.extend(episodes("saw", "swing", 0, 5, jerky()));
    assert_eq!(
        flags(&run(&list)),
        BTreeSet::from([("saw".to_owned(), "swing".to_owned(), Metric::Chatter)])
    );
}
