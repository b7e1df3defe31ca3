//! Operators judged against the other operators of the same task × embodiment: quality flags,
//! style profiles and the quality score (`docs/audit.md` states the rules and the formula).
//!
//! Every comparison is leave-one-operator-out: an operator's median on a metric against the
//! **reference** of the others, the median of the other operators' per-operator medians (each
//! operator one vote, so that neither the judged operator nor one prolific colleague sets it),
//! measured in a **spread** `max(1.4826 · MAD of the others' episodes, relative floor ·
//! |reference|, absolute floor)` that near-identical or duplicated episodes cannot shrink
//! towards zero. Quality metrics are one-sided: only worse than the others is a defect, so when
//! two operators share a task and differ, only the worse of the two can be flagged (the audit
//! cannot tell whether one is unusually rough or the other unusually smooth; either way the
//! flagged one's data is worse than anyone else's on that task).

use std::collections::BTreeMap;

use corral_wire::record::EpisodeOutcome;
use serde::Serialize;

use crate::validate::{Defect, defect_codes};

use super::{
    AuditOptions, EpisodeMetrics, Interval, Metric, MetricRole, floored_spread, median, share,
    wilson_interval,
};

/// Defects that make an episode's recorded numbers or its attribution untrustworthy: an
/// episode with one of them says nothing about how its operator drives (a single `-1e300`
/// command would otherwise be an operator's jerk), so it is left out of the comparison. The
/// gate already reports it.
const UNTRUSTED: [Defect; 12] = [
    Defect::NonFinite,
    Defect::AbsurdCommand,
    Defect::ActionDimension,
    Defect::StateDimension,
    Defect::ActionKind,
    Defect::BadActionSpace,
    Defect::ActionOutOfBounds,
    Defect::LengthMismatch,
    Defect::NonMonotonicTime,
    Defect::TooShort,
    Defect::ContentDuplicate,
    Defect::MissingTag,
];

/// Whether an episode counts when operators are judged (and in the episode outliers): not
/// aborted (its worker died; nobody's driving ended it), attributed to an operator, and without
/// a defect of [`UNTRUSTED`] by the current gate (a content duplicate would count one
/// demonstration twice; a non-finite or absurd value, a wrong dimension or broken clocks make
/// its metrics meaningless). Other quarantined episodes count: how an operator drove does not
/// stop being true because the gate failed the episode for clipping, a rate or camera problem
/// or a contradicted success, and an operator whose every episode is clipped must show in the
/// clip rate.
pub fn is_judged(e: &EpisodeMetrics) -> bool {
    e.outcome != EpisodeOutcome::Aborted
        && !e.operator_id.trim().is_empty()
        && !e.quarantine_reasons.as_ref().is_some_and(|reasons| {
            let codes = defect_codes(reasons);
            UNTRUSTED.iter().any(|d| codes.contains(&d.code()))
        })
}

/// One operator against the other operators on one metric in one task × embodiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Which metric.
    pub metric: Metric,
    /// The operator's value: the median of its episodes (success rate: its share of successful
    /// episodes).
    pub operator_value: f64,
    /// The others' reference: the median of the other operators' per-operator medians (success
    /// rate: the share of successes over all their episodes).
    pub reference: f64,
    /// `operator_value / reference`; `None` when the reference is 0.
    pub ratio: Option<f64>,
    /// The floored spread ([`super::floored_spread`] of the others' episodes); `None` for the
    /// success rate, which is judged by intervals.
    pub spread: Option<f64>,
    /// `(operator_value − reference) / spread`; `None` for the success rate.
    pub standardized_difference: Option<f64>,
    /// The operator's episodes with a value.
    pub n_operator: u64,
    /// The other operators' episodes with a value.
    pub n_others: u64,
    /// Other operators with at least one such episode.
    pub other_operators: u64,
    /// Success rate only: the operator's Wilson 95 % interval.
    pub operator_interval: Option<Interval>,
    /// Success rate only: the others' Wilson 95 % interval.
    pub reference_interval: Option<Interval>,
}

impl Comparison {
    /// Enough episodes on both sides to flag or label (the options' minimum evidence).
    pub fn has_evidence(&self, options: &AuditOptions) -> bool {
        self.n_operator >= options.operator_min_episodes as u64
            && self.n_others >= options.others_min_episodes.max(1) as u64
    }

    /// Whether this comparison is a quality flag under `options`.
    pub fn is_flag(&self, options: &AuditOptions) -> bool {
        if self.metric.role() != MetricRole::Quality || !self.has_evidence(options) {
            return false;
        }
        if self.metric == Metric::SuccessRate {
            return match (self.operator_interval, self.reference_interval) {
                (Some(mine), Some(theirs)) => mine.high < theirs.low,
                _ => false,
            };
        }
        let Some(threshold) = options.flag_ratios.of(self.metric) else {
            return false;
        };
        let large = match self.ratio {
            Some(r) => r >= threshold,
            None => self.operator_value > 0.0,
        };
        large
            && self
                .standardized_difference
                .is_some_and(|d| d >= options.flag_z)
    }

    /// The comparison in words, with its numbers.
    pub fn reason(&self, options: &AuditOptions) -> String {
        let d = self.metric.decimals();
        let name = self.metric.name();
        let whom = if self.other_operators == 1 {
            format!(
                "median of the only other operator's {} episodes",
                self.n_others
            )
        } else {
            format!(
                "median of {} other operators' medians over {} episodes",
                self.other_operators, self.n_others
            )
        };
        if self.metric == Metric::SuccessRate {
            let interval = |i: Option<Interval>| {
                i.map_or_else(
                    || "n/a".to_owned(),
                    |i| format!("[{:.0}–{:.0} %]", i.low * 100.0, i.high * 100.0),
                )
            };
            return format!(
                "success rate {:.0} % over {} episodes (95 % Wilson {}) against {:.0} % over the \
                 other {} operator(s)' {} episodes ({}): the intervals do not overlap",
                self.operator_value * 100.0,
                self.n_operator,
                interval(self.operator_interval),
                self.reference * 100.0,
                self.other_operators,
                self.n_others,
                interval(self.reference_interval),
            );
        }
        let ratio = self
            .ratio
            .map_or_else(|| "above".to_owned(), |r| format!("{r:.2}×"));
        format!(
            "{name} {:.d$} (median of {} episodes) is {ratio} the others' reference {:.d$} \
             ({whom}) and {:+.1} spreads from it (spread {:.d$}: 1.4826·MAD of their episodes, \
             at least {} % of the reference and {}); flagged at ≥ {}× and ≥ {} spreads",
            self.operator_value,
            self.n_operator,
            self.reference,
            self.standardized_difference.unwrap_or(0.0),
            self.spread.unwrap_or(0.0),
            options.spread_relative_floor * 100.0,
            self.metric.floor(&options.spread_floors),
            options.flag_ratios.of(self.metric).unwrap_or(f64::NAN),
            options.flag_z,
        )
    }
}

/// A quality flag: an operator far worse than the other operators of a task × embodiment on
/// one quality metric, with enough episodes on both sides.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorFlag {
    /// Operator id.
    pub operator: String,
    /// Task id.
    pub task: String,
    /// Embodiment.
    pub embodiment: String,
    /// The numbers (`metric`, `operator_value`, `reference`, `ratio`, `spread`,
    /// `standardized_difference`, `n_operator`, `n_others`, …, flattened into the flag).
    #[serde(flatten)]
    pub comparison: Comparison,
    /// Why, in words, with the numbers.
    pub reason: String,
}

/// How an operator drives relative to the others of one task × embodiment: a profile, never a
/// flag.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StyleProfile {
    /// Operator id.
    pub operator: String,
    /// Task id.
    pub task: String,
    /// Embodiment.
    pub embodiment: String,
    /// Action magnitude against the others.
    pub action_magnitude: Option<Comparison>,
    /// Time to success against the others.
    pub time_to_success: Option<Comparison>,
    /// `gentle` / `aggressive` (magnitude ratio at most 1 / `style_ratio` or at least
    /// `style_ratio`), `faster` / `slower` (time to success likewise); empty when typical or
    /// without the minimum evidence.
    pub labels: Vec<String>,
}

/// Components of the quality score, each 0–100 (50 = on par with the others).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct QualityComponents {
    /// Success rate.
    pub success_rate: Option<f64>,
    /// Time to success.
    pub time_to_success: Option<f64>,
    /// Smoothness (jerk).
    pub jerk: Option<f64>,
    /// Clip rate.
    pub clip_rate: Option<f64>,
    /// Idle share.
    pub idle_share: Option<f64>,
}

impl QualityComponents {
    /// The components with their weights, in a fixed order.
    fn weighted(&self, options: &AuditOptions) -> [(Option<f64>, f64); 5] {
        let w = &options.quality_weights;
        [
            (self.success_rate, w.success_rate),
            (self.time_to_success, w.time_to_success),
            (self.jerk, w.jerk),
            (self.clip_rate, w.clip_rate),
            (self.idle_share, w.idle_share),
        ]
    }
}

/// An operator's quality score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorQuality {
    /// Operator id.
    pub operator_id: String,
    /// 0–100, 50 = on par with the other operators of the same task × embodiment pairs; `None`
    /// when the operator shared none with another operator.
    pub score: Option<f64>,
    /// The components, each 0–100.
    pub components: QualityComponents,
    /// The operator's judged episodes in task × embodiment pairs shared with another operator.
    pub episodes: u64,
    /// Those task × embodiment pairs.
    pub groups: u64,
}

/// What [`judge`] finds.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Judgement {
    pub flags: Vec<OperatorFlag>,
    pub styles: Vec<StyleProfile>,
    pub quality: BTreeMap<String, OperatorQuality>,
}

/// One operator against the others on one metric; `None` when either side has no value.
fn compare(
    metric: Metric,
    operator: &str,
    group: &BTreeMap<&str, Vec<&EpisodeMetrics>>,
    options: &AuditOptions,
) -> Option<Comparison> {
    let values = |list: &[&EpisodeMetrics]| -> Vec<f64> {
        list.iter()
            .filter_map(|e| metric.of(e))
            .filter(|v| v.is_finite())
            .collect()
    };
    let mine = values(group.get(operator)?);
    let others: Vec<Vec<f64>> = group
        .iter()
        .filter(|(op, _)| **op != operator)
        .map(|(_, list)| values(list))
        .filter(|v| !v.is_empty())
        .collect();
    if mine.is_empty() || others.is_empty() {
        return None;
    }
    let pooled = others.concat();
    let (n_operator, n_others) = (mine.len() as u64, pooled.len() as u64);
    let other_operators = others.len() as u64;
    if metric == Metric::SuccessRate {
        let successes = |v: &[f64]| v.iter().filter(|&&x| x > 0.5).count() as u64;
        let (mine_k, theirs_k) = (successes(&mine), successes(&pooled));
        let operator_value = share(mine_k, n_operator);
        let reference = share(theirs_k, n_others);
        return Some(Comparison {
            metric,
            operator_value,
            reference,
            ratio: (reference > 0.0).then(|| operator_value / reference),
            spread: None,
            standardized_difference: None,
            n_operator,
            n_others,
            other_operators,
            operator_interval: wilson_interval(mine_k, n_operator),
            reference_interval: wilson_interval(theirs_k, n_others),
        });
    }
    let operator_value = median(&mine)?;
    let medians: Vec<f64> = others.iter().filter_map(|v| median(v)).collect();
    let reference = median(&medians)?;
    let spread = floored_spread(
        &pooled,
        reference,
        options.spread_relative_floor,
        metric.floor(&options.spread_floors),
    );
    Some(Comparison {
        metric,
        operator_value,
        reference,
        ratio: (reference > 0.0).then(|| operator_value / reference),
        spread: Some(spread),
        standardized_difference: (spread > 0.0).then(|| (operator_value - reference) / spread),
        n_operator,
        n_others,
        other_operators,
        operator_interval: None,
        reference_interval: None,
    })
}

/// A quality comparison as a score in [0, 1] (0.5 = on par): the success rate by its difference,
/// `0.5 + (operator − reference)`; the others (higher is worse) by the smoothed ratio
/// `ρ = (operator + floor) / (reference + floor)` as `0.5 − 0.5 · log2 ρ`; both clamped to
/// [0, 1] (so half the others' jerk scores 1, twice their jerk 0).
fn component(c: &Comparison, options: &AuditOptions) -> f64 {
    let raw = if c.metric == Metric::SuccessRate {
        0.5 + (c.operator_value - c.reference)
    } else {
        let floor = c.metric.floor(&options.spread_floors);
        let (mine, theirs) = (c.operator_value + floor, c.reference + floor);
        if mine <= 0.0 && theirs <= 0.0 {
            0.5
        } else if theirs <= 0.0 {
            0.0
        } else if mine <= 0.0 {
            1.0
        } else {
            0.5 - 0.5 * (mine / theirs).log2()
        }
    };
    raw.clamp(0.0, 1.0)
}

/// The metrics of the quality score, in [`QualityComponents`] order.
const SCORED: [Metric; 5] = [
    Metric::SuccessRate,
    Metric::TimeToSuccess,
    Metric::RelativeJerk,
    Metric::ClipRate,
    Metric::IdleShare,
];

/// Judges every operator of every task × embodiment against the others there.
pub(crate) fn judge(episodes: &[EpisodeMetrics], options: &AuditOptions) -> Judgement {
    let mut groups: BTreeMap<(&str, &str), BTreeMap<&str, Vec<&EpisodeMetrics>>> = BTreeMap::new();
    for e in episodes.iter().filter(|e| is_judged(e)) {
        groups
            .entry((&e.task_id, &e.embodiment))
            .or_default()
            .entry(&e.operator_id)
            .or_default()
            .push(e);
    }
    let mut judgement = Judgement::default();
    // Per operator and scored metric: Σ n · component and Σ n over the groups.
    let mut sums: BTreeMap<&str, [(f64, f64); 5]> = BTreeMap::new();
    let mut shared: BTreeMap<&str, (u64, u64)> = BTreeMap::new();
    for (&(task, embodiment), group) in &groups {
        for (&operator, list) in group {
            sums.entry(operator).or_default();
            if group.len() > 1 {
                let entry = shared.entry(operator).or_default();
                entry.0 += list.len() as u64;
                entry.1 += 1;
            }
            for metric in Metric::QUALITY {
                let Some(c) = compare(metric, operator, group, options) else {
                    continue;
                };
                if c.is_flag(options) {
                    judgement.flags.push(OperatorFlag {
                        operator: operator.to_owned(),
                        task: task.to_owned(),
                        embodiment: embodiment.to_owned(),
                        reason: c.reason(options),
                        comparison: c,
                    });
                }
            }
            for (k, metric) in SCORED.iter().enumerate() {
                if let Some(c) = compare(*metric, operator, group, options) {
                    #[allow(clippy::cast_precision_loss)]
                    let n = c.n_operator as f64;
                    let slot = &mut sums.entry(operator).or_default()[k];
                    slot.0 += n * component(&c, options);
                    slot.1 += n;
                }
            }
            let magnitude = compare(Metric::ActionMagnitude, operator, group, options);
            let time = compare(Metric::TimeToSuccess, operator, group, options);
            if magnitude.is_none() && time.is_none() {
                continue;
            }
            let label = |c: &Option<Comparison>, low: &str, high: &str| {
                let c = c.as_ref().filter(|c| c.has_evidence(options))?;
                let r = c.ratio?;
                if r >= options.style_ratio {
                    Some(high.to_owned())
                } else if r * options.style_ratio <= 1.0 {
                    Some(low.to_owned())
                } else {
                    None
                }
            };
            let labels = [
                label(&magnitude, "gentle", "aggressive"),
                label(&time, "faster", "slower"),
            ]
            .into_iter()
            .flatten()
            .collect();
            judgement.styles.push(StyleProfile {
                operator: operator.to_owned(),
                task: task.to_owned(),
                embodiment: embodiment.to_owned(),
                action_magnitude: magnitude,
                time_to_success: time,
                labels,
            });
        }
    }
    for (operator, slots) in sums {
        let value = |k: usize| {
            let (sum, n) = slots[k];
            (n > 0.0).then(|| 100.0 * sum / n)
        };
        let components = QualityComponents {
            success_rate: value(0),
            time_to_success: value(1),
            jerk: value(2),
            clip_rate: value(3),
            idle_share: value(4),
        };
        let (mut total, mut weight) = (0.0, 0.0);
        for (v, w) in components.weighted(options) {
            if let Some(v) = v
                && w > 0.0
            {
                total += w * v;
                weight += w;
            }
        }
        let (episodes, groups) = shared.get(operator).copied().unwrap_or((0, 0));
        judgement.quality.insert(
            operator.to_owned(),
            OperatorQuality {
                operator_id: operator.to_owned(),
                score: (weight > 0.0).then(|| total / weight),
                components,
                episodes,
                groups,
            },
        );
    }
    judgement.flags.sort_by(|a, b| {
        (&a.operator, &a.task, &a.embodiment, a.comparison.metric).cmp(&(
            &b.operator,
            &b.task,
            &b.embodiment,
            b.comparison.metric,
        ))
    });
    judgement.styles.sort_by(|a, b| {
        (&a.operator, &a.task, &a.embodiment).cmp(&(&b.operator, &b.task, &b.embodiment))
    });
    judgement
}

/// The quality score of every operator with a judged episode, by operator id: per task ×
/// embodiment shared with another operator, each component (success rate, time to success,
/// jerk, clip rate, idle share) scored against the others there (see [`Comparison`]; 0.5 = on
/// par), averaged over the pairs weighted by the operator's episodes in each, then combined
/// as `100 · Σ w_c s_c / Σ w_c` with [`super::QualityWeights`] over the components that have
/// data. Pure: `corral status` and `bc compare` can call it on any set of episodes.
///
/// ```
/// use corral_dataset::audit::{AuditOptions, quality_scores};
/// // No episodes, no scores.
/// assert!(quality_scores(&[], &AuditOptions::default()).is_empty());
/// ```
pub fn quality_scores(episodes: &[EpisodeMetrics], options: &AuditOptions) -> Vec<OperatorQuality> {
    judge(episodes, options).quality.into_values().collect()
}
