//! Exact, mergeable statistics: per episode and per dimension, sufficient statistics of the
//! state, the executed action and the reward, stored with the episode (the `stats` tag, see
//! `docs/dataset-format.md` §4.1) so that `corral dataset stats` and `merge` never rescan data.
//!
//! Why it adds up exactly:
//!
//! * **Sums are exact.** [`ExactSum`] keeps a sum as non-overlapping floating-point partials
//!   (Shewchuk's algorithm, as Python's `math.fsum`): adding a value or another sum loses
//!   nothing, so the represented value is the exact sum whatever the order or grouping, and
//!   [`ExactSum::value`] rounds it once, correctly. Squares enter as the exact pair
//!   `x·x = hi + lo` (fused multiply-add). Mean, min and max of merged statistics are therefore
//!   bit-identical to those of the concatenated data, and so is the standard deviation, which is
//!   computed from the exact expression `Σx² − 2μΣx + nμ²` rounded once. (Tolerance: zero, except
//!   for values below about 1e-150, whose squares underflow.)
//! * **Histograms add.** Every dimension uses the same fixed log-linear binning of the real
//!   line ([`bin_of`]): 32 linear bins per power of two for `2⁻³² ≤ |x| < 2³²`, one bin around
//!   zero, one overflow bin per sign. Counts of the same bin simply add, so quantiles of merged
//!   statistics equal those of the concatenation exactly. A quantile is the centre of its bin
//!   (clamped to `[min, max]`): within 1/64 ≈ 1.6 % of the true value.
//!
//! Values that are not finite, or larger in magnitude than [`MAX_MAGNITUDE`] (which would
//! overflow the sums of squares), are counted as `excluded` and left out of everything else.

use std::collections::BTreeMap;

use corral_wire::record::{EpisodeMeta, Step};
use serde::{Deserialize, Serialize};

/// Largest magnitude that enters the statistics; larger values are excluded.
pub const MAX_MAGNITUDE: f64 = 1e100;

/// Linear bins per power of two.
const SUB_BINS: i32 = 32;
/// Smallest binned exponent: `|x| < 2^MIN_EXP` goes to the zero bin.
const MIN_EXP: i32 = -32;
/// `|x| >= 2^MAX_EXP` goes to the overflow bin of its sign.
const MAX_EXP: i32 = 32;
/// Index of the positive overflow bin (the negative one is its negation).
const OVERFLOW_BIN: i32 = (MAX_EXP - MIN_EXP) * SUB_BINS + 1;

/// The histogram bin of a finite `x`: 0 for `|x| < 2⁻³²`; for `2^e·(1 + f)` with
/// `-32 <= e < 32`, `1 + (e + 32)·32 + ⌊32 f⌋`, negated for negative `x`; ±2049 beyond.
/// Bin order is value order.
pub fn bin_of(x: f64) -> i32 {
    let a = x.abs();
    let sign = if x < 0.0 { -1 } else { 1 };
    if a.is_nan() || a < f64::powi(2.0, MIN_EXP) {
        return 0;
    }
    if a >= f64::powi(2.0, MAX_EXP) {
        return sign * OVERFLOW_BIN;
    }
    let bits = a.to_bits();
    // `a` is normal here: the biased exponent and the top five mantissa bits give the bin
    // exactly, without any rounding.
    let exp = i32::try_from((bits >> 52) & 0x7ff).unwrap_or(0) - 1023;
    let sub = i32::try_from((bits >> 47) & 0x1f).unwrap_or(0);
    sign * (1 + (exp - MIN_EXP) * SUB_BINS + sub)
}

/// `[low, high)` of bin `index` (for negative bins the mirror image, `(low, high]`), as used
/// for quantiles.
pub fn bin_range(index: i32) -> (f64, f64) {
    let k = index.saturating_abs();
    let (lo, hi) = if k == 0 {
        let z = f64::powi(2.0, MIN_EXP);
        return (-z, z);
    } else if k >= OVERFLOW_BIN {
        (f64::powi(2.0, MAX_EXP), f64::MAX)
    } else {
        let e = (k - 1) / SUB_BINS + MIN_EXP;
        let sub = f64::from((k - 1) % SUB_BINS);
        let base = f64::powi(2.0, e);
        let width = f64::from(SUB_BINS);
        (
            base * (1.0 + sub / width),
            base * (1.0 + (sub + 1.0) / width),
        )
    };
    if index < 0 { (-hi, -lo) } else { (lo, hi) }
}

/// An exact sum of floats: non-overlapping partials in increasing magnitude.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ExactSum {
    partials: Vec<f64>,
}

impl ExactSum {
    /// Adds `x` exactly (finite `x` whose running sums do not overflow).
    pub fn add(&mut self, mut x: f64) {
        let mut i = 0;
        for j in 0..self.partials.len() {
            let mut y = self.partials[j];
            if x.abs() < y.abs() {
                std::mem::swap(&mut x, &mut y);
            }
            let hi = x + y;
            let lo = y - (hi - x);
            if lo != 0.0 {
                self.partials[i] = lo;
                i += 1;
            }
            x = hi;
        }
        self.partials.truncate(i);
        self.partials.push(x);
    }

    /// Adds another exact sum, exactly.
    pub fn merge(&mut self, other: &ExactSum) {
        for p in &other.partials {
            self.add(*p);
        }
    }

    /// The sum, correctly rounded to the nearest `f64`.
    pub fn value(&self) -> f64 {
        let p = &self.partials;
        let mut n = p.len();
        if n == 0 {
            return 0.0;
        }
        n -= 1;
        let mut hi = p[n];
        let mut lo = 0.0;
        while n > 0 {
            let x = hi;
            n -= 1;
            let y = p[n];
            hi = x + y;
            let yr = hi - x;
            lo = y - yr;
            if lo != 0.0 {
                break;
            }
        }
        // Round half-way cases correctly: look at the sign of the next partial.
        if n > 0 && ((lo < 0.0 && p[n - 1] < 0.0) || (lo > 0.0 && p[n - 1] > 0.0)) {
            let y = lo * 2.0;
            let x = hi + y;
            let yr = x - hi;
            if y == yr {
                hi = x;
            }
        }
        hi
    }

    /// Whether every partial is finite (a sum read from a file may not be).
    fn is_finite(&self) -> bool {
        self.partials.iter().all(|p| p.is_finite())
    }
}

/// `a·b` as `hi + lo` exactly (barring underflow).
fn two_product(a: f64, b: f64) -> (f64, f64) {
    let hi = a * b;
    (hi, a.mul_add(b, -hi))
}

/// Sufficient statistics of one dimension.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DimStats {
    /// Values that entered the statistics.
    pub n: u64,
    /// Values left out: not finite, or beyond [`MAX_MAGNITUDE`].
    pub excluded: u64,
    /// Exact sum of the values.
    pub sum: ExactSum,
    /// Exact sum of their squares.
    pub sum_sq: ExactSum,
    /// Smallest value (`None` if `n = 0`).
    pub min: Option<f64>,
    /// Largest value (`None` if `n = 0`).
    pub max: Option<f64>,
    /// Counts per [`bin_of`] index; bins without values are absent.
    pub hist: BTreeMap<i32, u64>,
}

impl DimStats {
    /// Adds one value.
    pub fn push(&mut self, x: f64) {
        if !x.is_finite() || x.abs() > MAX_MAGNITUDE {
            self.excluded += 1;
            return;
        }
        self.n += 1;
        self.sum.add(x);
        let (hi, lo) = two_product(x, x);
        self.sum_sq.add(hi);
        self.sum_sq.add(lo);
        self.min = Some(self.min.map_or(x, |m| m.min(x)));
        self.max = Some(self.max.map_or(x, |m| m.max(x)));
        *self.hist.entry(bin_of(x)).or_default() += 1;
    }

    /// Adds the statistics of other values, exactly.
    pub fn merge(&mut self, other: &DimStats) {
        self.n += other.n;
        self.excluded += other.excluded;
        self.sum.merge(&other.sum);
        self.sum_sq.merge(&other.sum_sq);
        self.min = match (self.min, other.min) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        self.max = match (self.max, other.max) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
        for (bin, count) in &other.hist {
            *self.hist.entry(*bin).or_default() += count;
        }
    }

    /// Mean; `None` if `n = 0`.
    pub fn mean(&self) -> Option<f64> {
        // Counts are far below 2^53: the conversion is exact.
        #[allow(clippy::cast_precision_loss)]
        (self.n > 0).then(|| self.sum.value() / self.n as f64)
    }

    /// Population standard deviation, from `Σx² − 2μΣx + nμ²` evaluated exactly and rounded
    /// once; `None` if `n = 0`.
    pub fn std(&self) -> Option<f64> {
        let mean = self.mean()?;
        #[allow(clippy::cast_precision_loss)]
        let n = self.n as f64;
        let mut m2 = self.sum_sq.clone();
        for p in &self.sum.partials {
            let (hi, lo) = two_product(-2.0 * mean, *p);
            m2.add(hi);
            m2.add(lo);
        }
        let (a, b) = two_product(mean, mean);
        for part in [a, b] {
            let (hi, lo) = two_product(n, part);
            m2.add(hi);
            m2.add(lo);
        }
        Some((m2.value().max(0.0) / n).sqrt())
    }

    /// The `q`-quantile (`q` in `[0, 1]`) from the histogram: the centre of the bin holding the
    /// value of rank `⌊q·(n − 1)⌋`, clamped to `[min, max]`; exactly `min` for rank 0 and `max`
    /// for rank `n − 1`. `None` if `n = 0`.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let (min, max) = (self.min?, self.max?);
        if self.n == 0 {
            return None;
        }
        // Rank of the quantile among n values, 0-based; truncation is the definition.
        #[allow(
            clippy::cast_precision_loss,
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss
        )]
        let rank = (q.clamp(0.0, 1.0) * (self.n - 1) as f64).floor() as u64;
        if rank == 0 {
            return Some(min);
        }
        if rank + 1 >= self.n {
            return Some(max);
        }
        let mut seen = 0u64;
        for (bin, count) in &self.hist {
            seen += count;
            if seen > rank {
                let (lo, hi) = bin_range(*bin);
                let centre = lo + (hi - lo) / 2.0;
                return Some(centre.clamp(min, max));
            }
        }
        Some(max)
    }

    /// Whether the statistics read from a file are usable (finite sums, counts that agree).
    pub fn is_consistent(&self) -> bool {
        self.sum.is_finite()
            && self.sum_sq.is_finite()
            && self.hist.values().sum::<u64>() == self.n
            && (self.n == 0) == self.min.is_none()
            && (self.n == 0) == self.max.is_none()
    }
}

/// The groups of dimensions the statistics cover, in the order they are printed.
pub const GROUPS: [&str; 5] = [
    "state.joint_positions",
    "state.joint_velocities",
    "state.ee_position",
    "action_executed",
    "reward",
];

/// Statistics of one episode (or of many, merged): per group of [`GROUPS`], one [`DimStats`]
/// per dimension.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Steps covered.
    pub steps: u64,
    /// Group name → per-dimension statistics.
    pub groups: BTreeMap<String, Vec<DimStats>>,
}

fn push_all(group: &mut Vec<DimStats>, values: &[f64]) {
    if group.len() < values.len() {
        group.resize_with(values.len(), DimStats::default);
    }
    for (dim, v) in group.iter_mut().zip(values) {
        dim.push(*v);
    }
}

impl EpisodeStats {
    /// Statistics of `steps`.
    pub fn of_steps(steps: &[Step]) -> Self {
        let mut stats = EpisodeStats::default();
        for step in steps {
            stats.push_step(step);
        }
        stats
    }

    /// Adds one step.
    pub fn push_step(&mut self, step: &Step) {
        self.steps += 1;
        let [positions, velocities, ee, executed, reward] = GROUPS;
        let mut group = |name: &str, values: &[f64]| {
            push_all(self.groups.entry(name.to_owned()).or_default(), values);
        };
        group(positions, &step.state.joint_positions);
        group(velocities, &step.state.joint_velocities);
        if let Some(pose) = &step.state.ee_pose {
            group(ee, &pose.position);
        }
        group(executed, &step.action_executed);
        group(reward, &[step.reward]);
    }

    /// Adds other statistics, exactly.
    pub fn merge(&mut self, other: &EpisodeStats) {
        self.steps += other.steps;
        for (name, dims) in &other.groups {
            let mine = self.groups.entry(name.clone()).or_default();
            if mine.len() < dims.len() {
                mine.resize_with(dims.len(), DimStats::default);
            }
            for (a, b) in mine.iter_mut().zip(dims) {
                a.merge(b);
            }
        }
    }

    /// The `stats` tag value.
    pub fn to_tag(&self) -> String {
        // A struct of numbers, strings and maps always serialises.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Parses a `stats` tag; the error is a human-readable reason.
    pub fn from_tag(tag: &str) -> Result<Self, String> {
        let stats: EpisodeStats =
            serde_json::from_str(tag).map_err(|e| format!("the stats tag does not parse: {e}"))?;
        if !stats.groups.values().flatten().all(DimStats::is_consistent) {
            return Err("the stats tag is inconsistent (non-finite sums or wrong counts)".into());
        }
        Ok(stats)
    }
}

/// Names of the dimensions of a group, for display: joint names, `x y z`, action names.
pub fn dimension_names(meta: &EpisodeMeta, group: &str) -> Vec<String> {
    match group {
        "state.joint_positions" | "state.joint_velocities" => meta.joint_names.clone(),
        "state.ee_position" => vec!["x".into(), "y".into(), "z".into()],
        "action_executed" => meta.action_space.names.clone(),
        "reward" => vec!["reward".into()],
        _ => Vec::new(),
    }
}

/// How `corral dataset stats` groups episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupBy {
    /// By `operator_id`.
    Operator,
    /// By `embodiment`.
    Embodiment,
    /// By `task_id`.
    Task,
}

/// Merged statistics of a group of episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupStats {
    /// The group's operator, embodiment or task; `all` without grouping.
    pub key: String,
    /// Episodes merged.
    pub episodes: u64,
    /// The merged statistics.
    pub stats: EpisodeStats,
    /// Per group of [`GROUPS`], the dimension names (from the episodes' tags; empty where
    /// episodes disagree).
    pub names: BTreeMap<String, Vec<String>>,
}

/// One dimension, summarised for display.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DimSummary {
    /// Group of [`GROUPS`].
    pub group: String,
    /// Index within the group.
    pub index: usize,
    /// Dimension name, or `[index]`.
    pub name: String,
    /// Values.
    pub n: u64,
    /// Values left out (not finite or too large).
    pub excluded: u64,
    /// Mean.
    pub mean: Option<f64>,
    /// Population standard deviation.
    pub std: Option<f64>,
    /// Minimum.
    pub min: Option<f64>,
    /// Maximum.
    pub max: Option<f64>,
    /// 1 % quantile (histogram bin centre).
    pub q01: Option<f64>,
    /// Median (histogram bin centre).
    pub q50: Option<f64>,
    /// 99 % quantile (histogram bin centre).
    pub q99: Option<f64>,
}

impl GroupStats {
    /// Every dimension of every group, in [`GROUPS`] order.
    pub fn summary(&self) -> Vec<DimSummary> {
        let mut out = Vec::new();
        for group in GROUPS {
            let Some(dims) = self.stats.groups.get(group) else {
                continue;
            };
            let names = self.names.get(group);
            for (index, d) in dims.iter().enumerate() {
                let name = names
                    .and_then(|n| n.get(index))
                    .filter(|n| !n.is_empty())
                    .cloned()
                    .unwrap_or_else(|| format!("[{index}]"));
                out.push(DimSummary {
                    group: group.to_owned(),
                    index,
                    name,
                    n: d.n,
                    excluded: d.excluded,
                    mean: d.mean(),
                    std: d.std(),
                    min: d.min,
                    max: d.max,
                    q01: d.quantile(0.01),
                    q50: d.quantile(0.5),
                    q99: d.quantile(0.99),
                });
            }
        }
        out
    }
}

/// Merges the stored statistics of every episode of `reader`, grouped. Episodes without a
/// `stats` tag (written before it existed) are read and computed once.
pub fn dataset_stats(
    reader: &crate::DatasetReader,
    by: Option<GroupBy>,
) -> Result<Vec<GroupStats>, crate::DatasetError> {
    let mut groups: BTreeMap<String, GroupStats> = BTreeMap::new();
    for meta in reader.episodes() {
        let key = match by {
            None => "all".to_owned(),
            Some(GroupBy::Operator) => meta.operator_id.clone(),
            Some(GroupBy::Embodiment) => meta.embodiment.clone(),
            Some(GroupBy::Task) => meta.task_id.clone(),
        };
        let stats = reader.episode_stats(&meta.episode_id)?;
        let g = groups.entry(key.clone()).or_insert_with(|| GroupStats {
            key,
            episodes: 0,
            stats: EpisodeStats::default(),
            names: BTreeMap::new(),
        });
        g.episodes += 1;
        g.stats.merge(&stats);
        for group in GROUPS {
            let mine = dimension_names(meta, group);
            match g.names.get_mut(group) {
                None => {
                    g.names.insert(group.to_owned(), mine);
                }
                Some(names) => {
                    for (i, n) in names.iter_mut().enumerate() {
                        if mine.get(i) != Some(n) {
                            n.clear();
                        }
                    }
                }
            }
        }
    }
    Ok(groups.into_values().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_sum_is_exact_where_naive_summation_is_not() {
        let values = [1e16, 1.0, -1e16, 1.0, 0.1, 0.2, -0.3];
        let mut s = ExactSum::default();
        for v in values {
            s.add(v);
        }
        // Exact: 2 + 2.8e-17 (0.1 + 0.2 - 0.3 as the doubles they are), which rounds to 2.
        let naive: f64 = values.iter().sum();
        assert_ne!(naive, 2.0);
        assert_eq!(s.value(), 2.0);
    }

    #[test]
    fn exact_sum_does_not_depend_on_grouping() {
        let values: Vec<f64> = (0..1000)
            .map(|i| (f64::from(i) * 0.37).sin() * 1e3)
            .collect();
        let mut all = ExactSum::default();
        values.iter().for_each(|v| all.add(*v));
        let mut a = ExactSum::default();
        let mut b = ExactSum::default();
        values[..333].iter().for_each(|v| a.add(*v));
        values[333..].iter().rev().for_each(|v| b.add(*v));
        b.merge(&a);
        assert_eq!(all.value().to_bits(), b.value().to_bits());
    }

    #[test]
    fn bins_are_in_value_order_and_contain_their_values() {
        let values = [
            -1e12, -3.5, -1.0, -0.7, -1e-12, 0.0, 1e-12, 0.7, 1.0, 1.03, 3.5, 1e9, 1e12,
        ];
        let bins: Vec<i32> = values.iter().map(|v| bin_of(*v)).collect();
        assert!(bins.windows(2).all(|w| w[0] <= w[1]), "{bins:?}");
        for v in [-3.5, -0.7, 0.7, 1.0, 1.03, 3.5, 1e9] {
            let (lo, hi) = bin_range(bin_of(v));
            if v < 0.0 {
                assert!(lo < v && v <= hi, "{v} not in ({lo}, {hi}]");
            } else {
                assert!(lo <= v && v < hi, "{v} not in [{lo}, {hi})");
            }
        }
        assert_eq!(bin_of(1e12), OVERFLOW_BIN);
        assert_eq!(bin_of(-1e12), -OVERFLOW_BIN);
    }

    #[test]
    fn mean_std_and_quantiles_of_a_known_sample() {
        let mut d = DimStats::default();
        for i in 1..=100 {
            d.push(f64::from(i));
        }
        d.push(f64::NAN);
        assert_eq!(d.n, 100);
        assert_eq!(d.excluded, 1);
        assert_eq!(d.mean(), Some(50.5));
        let std = d.std().unwrap();
        assert!((std - 833.25f64.sqrt()).abs() < 1e-12, "{std}");
        let q50 = d.quantile(0.5).unwrap();
        assert!((q50 - 50.0).abs() / 50.0 < 0.02, "{q50}");
        assert_eq!(d.quantile(0.0), Some(1.0));
        assert_eq!(d.quantile(1.0), Some(100.0));
    }

    #[test]
    fn std_is_accurate_for_a_large_mean() {
        let mut d = DimStats::default();
        for i in 0..1000 {
            d.push(1e9 + f64::from(i % 2));
        }
        assert_eq!(d.std(), Some(0.5));
    }

    #[test]
    fn the_tag_round_trips_and_bad_tags_are_refused() {
        let mut s = EpisodeStats::default();
        s.groups
            .entry("reward".into())
            .or_default()
            .push(DimStats::default());
        s.groups.get_mut("reward").unwrap()[0].push(0.1);
        let back = EpisodeStats::from_tag(&s.to_tag()).unwrap();
        assert_eq!(back, s);
        assert!(EpisodeStats::from_tag("{").is_err());
        let mut bad = s.clone();
        bad.groups.get_mut("reward").unwrap()[0].n = 7;
        assert!(EpisodeStats::from_tag(&bad.to_tag()).is_err());
    }
}
