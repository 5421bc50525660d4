//! Segmentation quality: the adjusted Rand index (Hubert and Arabie) of two labelings.

use crate::error::{OrigamiError, Result};
use std::collections::HashMap;

/// Adjusted Rand index between the true partition and an estimated one.
///
/// Every distinct value of `est` is one cluster, so the keypoints a model left unassigned (-1)
/// form one extra cluster, as FORMATS.md §4 prescribes. The formula is the pair-counting form
/// that scikit-learn's `adjusted_rand_score` uses, including its convention that two
/// labelings which agree on every pair (identical partitions up to renaming, or fewer than
/// two points) score exactly 1.
///
/// # Errors
/// [`OrigamiError::InvalidInput`] when the two labelings have different lengths.
pub fn adjusted_rand_index(truth: &[usize], est: &[i64]) -> Result<f64> {
    if truth.len() != est.len() {
        return Err(OrigamiError::invalid(format!(
            "ARI: the true labeling has {} entries, the estimated one {}",
            truth.len(),
            est.len()
        )));
    }
    let mut cells: HashMap<(usize, i64), u64> = HashMap::new();
    let mut rows: HashMap<usize, u64> = HashMap::new();
    let mut cols: HashMap<i64, u64> = HashMap::new();
    for (&t, &e) in truth.iter().zip(est) {
        *cells.entry((t, e)).or_default() += 1;
        *rows.entry(t).or_default() += 1;
        *cols.entry(e).or_default() += 1;
    }
    // Ordered pair counts, in exact integers: n^4 overflows f64's integer range only far
    // beyond any keypoint count, but i128 keeps the special case `fp == fn == 0` exact.
    fn pairs<'a>(counts: impl Iterator<Item = &'a u64>) -> i128 {
        counts.map(|&c| i128::from(c) * (i128::from(c) - 1)).sum()
    }
    let n = truth.len() as i128;
    let tp = pairs(cells.values());
    let same_true = pairs(rows.values());
    let same_est = pairs(cols.values());
    let fn_ = same_true - tp;
    let fp = same_est - tp;
    let tn = n * (n - 1) - tp - fn_ - fp;
    if fn_ == 0 && fp == 0 {
        return Ok(1.0);
    }
    let num = 2.0 * (tp as f64 * tn as f64 - fn_ as f64 * fp as f64);
    let den = (tp + fn_) as f64 * (fn_ + tn) as f64 + (tp + fp) as f64 * (fp + tn) as f64;
    Ok(num / den)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ari(a: &[usize], b: &[i64]) -> f64 {
        adjusted_rand_index(a, b).unwrap()
    }

    #[test]
    fn identical_and_renamed_partitions_score_one() {
        assert_eq!(ari(&[0, 0, 1, 1, 2], &[0, 0, 1, 1, 2]), 1.0);
        assert_eq!(ari(&[0, 0, 1, 1, 2], &[5, 5, -1, -1, 3]), 1.0);
        assert_eq!(ari(&[0, 0, 0], &[7, 7, 7]), 1.0);
        assert_eq!(ari(&[], &[]), 1.0);
        assert_eq!(ari(&[3], &[-1]), 1.0);
    }

    #[test]
    fn textbook_values() {
        // Hand-computed from the contingency table: index 1, expected 1/3, max 3/2 -> 4/7.
        assert!((ari(&[0, 0, 1, 1], &[0, 0, 1, 2]) - 4.0 / 7.0).abs() < 1e-15);
        // Crossed halves: index 0, expected 2/3, max 2 -> -1/2.
        assert!((ari(&[0, 0, 1, 1], &[0, 1, 0, 1]) + 0.5).abs() < 1e-15);
        // One cluster against singletons carries no agreement beyond chance.
        assert_eq!(ari(&[0, 0, 0, 0], &[0, 1, 2, 3]), 0.0);
        assert_eq!(ari(&[0, 1, 2, 3], &[0, 0, 0, 0]), 0.0);
    }

    #[test]
    fn unassigned_keypoints_are_one_cluster() {
        // Two keypoints of link 1 left unassigned together are still "together".
        assert_eq!(ari(&[0, 0, 1, 1], &[0, 0, -1, -1]), 1.0);
        assert!(ari(&[0, 0, 1, 1, 2, 2], &[0, 0, -1, -1, -1, -1]) < 1.0);
    }

    #[test]
    fn length_mismatch_is_invalid_input() {
        let e = adjusted_rand_index(&[0, 1], &[0]).unwrap_err();
        assert!(matches!(e, OrigamiError::InvalidInput(_)));
    }
}
