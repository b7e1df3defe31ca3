//! Rank correlation: does the operator quality score order operators the way their policies
//! do?
//!
//! [`spearman`] is Spearman's ρ, the Pearson correlation of the two samples' ranks, with tied
//! values given the mean of the ranks they share. [`permutation_p`] is its exact one-sided p
//! value: the share of the n! orderings of the second sample whose ρ is at least the observed
//! one, so it needs no normal approximation (which is poor for the handful of operators a
//! comparison has). Exact enumeration is limited to [`MAX_EXACT`] values (8! = 40,320
//! orderings).

use serde::Serialize;

/// The largest sample [`permutation_p`] enumerates.
pub const MAX_EXACT: usize = 8;

/// Spearman's ρ of paired samples with its exact one-sided p value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RankCorrelation {
    /// Pairs.
    pub n: usize,
    /// Spearman's ρ in [−1, 1].
    pub rho: f64,
    /// P(ρ ≥ observed) when the pairing is random; `None` past [`MAX_EXACT`] pairs.
    pub p_one_sided: Option<f64>,
}

impl RankCorrelation {
    /// ρ and p of `x` against `y`; `None` when fewer than 3 pairs, lengths differ, a value is
    /// not finite or either sample is constant (ρ undefined).
    pub fn of(x: &[f64], y: &[f64]) -> Option<RankCorrelation> {
        let rho = spearman(x, y)?;
        Some(RankCorrelation {
            n: x.len(),
            rho,
            p_one_sided: permutation_p(x, y),
        })
    }
}

/// Ranks from 1, ties sharing the mean of their ranks.
pub fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        // Ranks i+1 ..= j+1 share their mean.
        #[allow(clippy::cast_precision_loss)]
        let mean = (i + j + 2) as f64 / 2.0;
        for &k in &order[i..=j] {
            out[k] = mean;
        }
        i = j + 1;
    }
    out
}

/// Pearson correlation; `None` if a sample is constant.
fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    #[allow(clippy::cast_precision_loss)]
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| (sxy / (sxx * syy).sqrt()).clamp(-1.0, 1.0))
}

/// Spearman's ρ (see the [module docs](self)).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 3 || !x.iter().chain(y).all(|v| v.is_finite()) {
        return None;
    }
    pearson(&ranks(x), &ranks(y))
}

/// The exact one-sided permutation p of [`spearman`]`(x, y)`: every ordering of `y` against `x`
/// enumerated (Heap's algorithm). `None` when ρ is undefined or there are more than
/// [`MAX_EXACT`] pairs.
pub fn permutation_p(x: &[f64], y: &[f64]) -> Option<f64> {
    let observed = spearman(x, y)?;
    if x.len() > MAX_EXACT {
        return None;
    }
    let rx = ranks(x);
    let mut ry = ranks(y);
    // Round-off: an ordering equal to the observed one must count.
    let threshold = observed - 1e-12;
    let (mut at_least, mut total) = (0u64, 0u64);
    let mut count = |r: &[f64]| {
        total += 1;
        if pearson(&rx, r).is_some_and(|rho| rho >= threshold) {
            at_least += 1;
        }
    };
    // Heap's algorithm, iterative.
    let n = ry.len();
    let mut c = vec![0usize; n];
    count(&ry);
    let mut i = 1;
    while i < n {
        if c[i] < i {
            if i % 2 == 0 {
                ry.swap(0, i);
            } else {
                ry.swap(c[i], i);
            }
            count(&ry);
            c[i] += 1;
            i = 1;
        } else {
            c[i] = 0;
            i += 1;
        }
    }
    #[allow(clippy::cast_precision_loss)]
    Some(at_least as f64 / total as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_share_ties() {
        assert_eq!(ranks(&[10.0, 30.0, 20.0, 30.0]), vec![1.0, 3.5, 2.0, 3.5]);
    }

    #[test]
    fn spearman_by_hand() {
        // d = rank differences 0, 0, 1, -1, 0: ρ = 1 − 6·Σd²/(n(n²−1)) = 1 − 12/120 = 0.9.
        let rho = spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[5.0, 6.0, 8.0, 7.0, 9.0]).unwrap();
        assert!((rho - 0.9).abs() < 1e-12, "{rho}");
        let rho = spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]).unwrap();
        assert!((rho + 1.0).abs() < 1e-12, "{rho}");
    }

    #[test]
    fn spearman_with_ties_is_pearson_of_mean_ranks() {
        // x ranks 1, 2.5, 2.5, 4; y ranks 1, 2, 3, 4. Means 2.5; Σxy-dev = 1.5·1.5 + 0 + 0
        // + 1.5·1.5 = 4.5; Σx² = 4.5; Σy² = 5: ρ = 4.5 / √22.5.
        let rho = spearman(&[1.0, 2.0, 2.0, 3.0], &[10.0, 20.0, 30.0, 40.0]).unwrap();
        assert!((rho - 4.5 / 22.5f64.sqrt()).abs() < 1e-12, "{rho}");
    }

    #[test]
    fn undefined_cases() {
        assert_eq!(spearman(&[1.0, 2.0], &[1.0, 2.0]), None);
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(spearman(&[1.0, f64::NAN, 3.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[1.0, 2.0]), None);
    }

    #[test]
    fn exact_p_counts_orderings() {
        // A perfect order of 4: only the identity reaches ρ = 1, so p = 1/24.
        let p = permutation_p(&[1.0, 2.0, 3.0, 4.0], &[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((p - 1.0 / 24.0).abs() < 1e-12, "{p}");
        // A reversed order: every ordering has ρ ≥ −1.
        let p = permutation_p(&[1.0, 2.0, 3.0, 4.0], &[4.0, 3.0, 2.0, 1.0]).unwrap();
        assert!((p - 1.0).abs() < 1e-12, "{p}");
        // Six values, one adjacent swap (ρ = 1 − 6·2/210 = 0.943): the identity and the 5
        // adjacent swaps reach it, 6 of 720.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let y = [1.0, 2.0, 3.0, 5.0, 4.0, 6.0];
        let c = RankCorrelation::of(&x, &y).unwrap();
        assert!((c.rho - (1.0 - 12.0 / 210.0)).abs() < 1e-12);
        assert!((c.p_one_sided.unwrap() - 6.0 / 720.0).abs() < 1e-12);
    }

    #[test]
    fn large_samples_get_rho_without_exact_p() {
        let x: Vec<f64> = (0..12).map(f64::from).collect();
        let c = RankCorrelation::of(&x, &x).unwrap();
        assert!((c.rho - 1.0).abs() < 1e-12);
        assert_eq!(c.p_one_sided, None);
    }
}
