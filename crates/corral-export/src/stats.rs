//! Per-feature statistics in LeRobot's form: `min`, `max`, `mean`, `std`, `count` and the
//! quantiles `q01`, `q10`, `q50`, `q90`, `q99`.
//!
//! Mean and standard deviation come from [`corral_dataset::stats::DimStats`] (exact sums,
//! rounded once), minimum and maximum are exact, and quantiles are computed from the exported
//! values themselves (sorted, linear interpolation between the two nearest ranks, which is
//! numpy's default `np.quantile`). Camera frames are summarised per channel from exact 256-bin
//! histograms of the pixel values scaled to `[0, 1]`.

use corral_dataset::stats::DimStats;
use corral_wire::quantile::quantile_sorted;
use serde_json::{Value, json};

/// The quantiles LeRobot stores, with their keys.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// The statistic names, in the order they are written.
pub const STAT_NAMES: [&str; 10] = [
    "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
];

/// Statistics of a vector feature, one entry per dimension.
#[derive(Debug, Clone, Default)]
pub struct VectorStats {
    dims: Vec<DimStats>,
    values: Vec<Vec<f64>>,
}

/// The summary of one vector feature: per statistic one value per dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// `min`, `max`, `mean`, `std`, `q01` … `q99`, each one value per dimension.
    pub values: Vec<(&'static str, Vec<f64>)>,
    /// Values counted per dimension (equal for every dimension).
    pub count: u64,
}

impl VectorStats {
    /// Statistics of `width` dimensions, no values yet.
    pub fn new(width: usize) -> Self {
        VectorStats {
            dims: vec![DimStats::default(); width],
            values: vec![Vec::new(); width],
        }
    }

    /// Adds the rows of a row-major `rows × width` array.
    pub fn push_rows(&mut self, data: &[f64]) {
        let width = self.dims.len();
        if width == 0 {
            return;
        }
        for row in data.chunks_exact(width) {
            for (k, v) in row.iter().enumerate() {
                self.dims[k].push(*v);
                if v.is_finite() {
                    self.values[k].push(*v);
                }
            }
        }
    }

    /// Adds other statistics of the same width.
    pub fn merge(&mut self, other: &VectorStats) {
        for (a, b) in self.dims.iter_mut().zip(&other.dims) {
            a.merge(b);
        }
        for (a, b) in self.values.iter_mut().zip(&other.values) {
            a.extend_from_slice(b);
        }
    }

    /// The summary; `None` without values.
    pub fn summary(&mut self) -> Option<Summary> {
        let count = self.dims.first()?.n;
        if count == 0 {
            return None;
        }
        let mut out: Vec<(&'static str, Vec<f64>)> = Vec::new();
        let pick = |f: &dyn Fn(&DimStats) -> Option<f64>| -> Vec<f64> {
            self.dims.iter().map(|d| f(d).unwrap_or(0.0)).collect()
        };
        out.push(("min", pick(&|d| d.min)));
        out.push(("max", pick(&|d| d.max)));
        out.push(("mean", pick(&|d| d.mean())));
        out.push(("std", pick(&|d| d.std())));
        for values in &mut self.values {
            values.sort_by(f64::total_cmp);
        }
        for (key, q) in QUANTILES {
            out.push((
                key,
                self.values
                    .iter()
                    .map(|v| quantile_sorted(v, q).unwrap_or(0.0))
                    .collect(),
            ));
        }
        Some(Summary { values: out, count })
    }
}

impl Summary {
    /// The statistics as LeRobot's `stats.json` entry: lists per statistic, `count` as `[n]`.
    pub fn to_json(&self) -> Value {
        let mut map = serde_json::Map::new();
        for (key, values) in &self.values {
            map.insert((*key).to_owned(), json!(values));
        }
        map.insert("count".into(), json!([self.count]));
        Value::Object(map)
    }
}

/// Per-channel statistics of RGB frames, from exact pixel histograms.
#[derive(Debug, Clone)]
pub struct ImageStats {
    hist: [[u64; 256]; 3],
}

impl Default for ImageStats {
    fn default() -> Self {
        ImageStats {
            hist: [[0; 256]; 3],
        }
    }
}

impl ImageStats {
    /// Adds one `H × W × 3` frame.
    pub fn push_rgb(&mut self, rgb: &[u8]) {
        for px in rgb.chunks_exact(3) {
            for (c, v) in px.iter().enumerate() {
                self.hist[c][usize::from(*v)] += 1;
            }
        }
    }

    /// LeRobot's image entry: every statistic shaped `(3, 1, 1)`, values in `[0, 1]`;
    /// `count` is the number of frames. `None` without pixels.
    pub fn to_json(&self, frames: u64) -> Option<Value> {
        let mut per_channel: Vec<Vec<(&str, f64)>> = Vec::new();
        for hist in &self.hist {
            let n: u64 = hist.iter().sum();
            if n == 0 {
                return None;
            }
            let level = |i: usize| {
                #[allow(clippy::cast_precision_loss)]
                let v = i as f64 / 255.0;
                v
            };
            let min = hist.iter().position(|c| *c > 0).map_or(0.0, level);
            let max = hist.iter().rposition(|c| *c > 0).map_or(0.0, level);
            #[allow(clippy::cast_precision_loss)]
            let nf = n as f64;
            #[allow(clippy::cast_precision_loss)]
            let mean = hist
                .iter()
                .enumerate()
                .map(|(i, c)| level(i) * *c as f64)
                .sum::<f64>()
                / nf;
            #[allow(clippy::cast_precision_loss)]
            let var = hist
                .iter()
                .enumerate()
                .map(|(i, c)| (level(i) - mean).powi(2) * *c as f64)
                .sum::<f64>()
                / nf;
            let mut stats = vec![
                ("min", min),
                ("max", max),
                ("mean", mean),
                ("std", var.sqrt()),
            ];
            for (key, q) in QUANTILES {
                stats.push((key, hist_quantile(hist, n, q)));
            }
            per_channel.push(stats);
        }
        let mut map = serde_json::Map::new();
        for (k, (key, _)) in per_channel[0].iter().enumerate() {
            let v: Vec<Value> = per_channel.iter().map(|c| json!([[c[k].1]])).collect();
            map.insert((*key).to_owned(), Value::Array(v));
        }
        map.insert("count".into(), json!([frames]));
        Some(Value::Object(map))
    }
}

/// The interpolated `q`-quantile of the `n` values a 256-level histogram counts, scaled to
/// `[0, 1]`.
fn hist_quantile(hist: &[u64; 256], n: u64, q: f64) -> f64 {
    #[allow(clippy::cast_precision_loss)]
    let pos = q * (n - 1) as f64;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let lo = pos.floor() as u64;
    let hi = (lo + 1).min(n - 1);
    let value_at = |rank: u64| {
        let mut seen = 0;
        for (i, c) in hist.iter().enumerate() {
            seen += c;
            if seen > rank {
                #[allow(clippy::cast_precision_loss)]
                return i as f64 / 255.0;
            }
        }
        1.0
    };
    #[allow(clippy::cast_precision_loss)]
    let frac = pos - lo as f64;
    let a = value_at(lo);
    a + (value_at(hi) - a) * frac
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_stats_match_direct_computation() {
        let mut s = VectorStats::new(2);
        s.push_rows(&[1.0, 10.0, 2.0, 20.0, 3.0, 60.0]);
        let sum = s.summary().unwrap();
        assert_eq!(sum.count, 3);
        let get = |k: &str| sum.values.iter().find(|(n, _)| *n == k).unwrap().1.clone();
        assert_eq!(get("min"), vec![1.0, 10.0]);
        assert_eq!(get("max"), vec![3.0, 60.0]);
        assert_eq!(get("mean"), vec![2.0, 30.0]);
        let std1 = (2.0f64 / 3.0).sqrt();
        assert!((get("std")[0] - std1).abs() < 1e-15);
        assert_eq!(get("q50"), vec![2.0, 20.0]);
    }

    #[test]
    fn image_stats_per_channel() {
        let mut s = ImageStats::default();
        s.push_rgb(&[0, 255, 51, 255, 255, 51]);
        let v = s.to_json(1).unwrap();
        assert_eq!(v["min"][0][0][0], 0.0);
        assert_eq!(v["max"][0][0][0], 1.0);
        assert_eq!(v["mean"][0][0][0], 0.5);
        assert_eq!(v["mean"][1][0][0], 1.0);
        assert!((v["mean"][2][0][0].as_f64().unwrap() - 0.2).abs() < 1e-12);
        assert_eq!(v["count"][0], 1);
    }
}
