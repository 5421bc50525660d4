//! Scores of one joint's q estimates on the test set: range error, displacement RMSE, and the
//! consistency profile of §III-F (absolute bias across the range, error against |Δq*|).
//!
//! A model's q may differ from the truth by a sign and a constant offset (FORMATS.md §4), so
//! everything here is computed from the residual r = q-hat - s q* with its offset removed.

use crate::model::JointType;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The display unit of a joint's q metrics: degrees for revolute, millimetres for prismatic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    /// Degrees (revolute q).
    Deg,
    /// Millimetres (prismatic q).
    Mm,
}

impl Unit {
    /// The unit in which metrics of a joint of this type are reported.
    pub fn of(joint_type: JointType) -> Self {
        match joint_type {
            JointType::Revolute => Self::Deg,
            JointType::Prismatic => Self::Mm,
        }
    }

    /// Factor from SI (rad or m) to this unit.
    pub fn per_si(self) -> f64 {
        match self {
            Self::Deg => 180.0 / PI,
            Self::Mm => 1000.0,
        }
    }

    /// Short name for tables.
    pub fn symbol(self) -> &'static str {
        match self {
            Self::Deg => "deg",
            Self::Mm => "mm",
        }
    }
}

/// Mean offset-free bias of q-hat over one bin of q*.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BiasBin {
    /// Lower edge of the bin in q* (the joint's unit).
    pub lo: f64,
    /// Upper edge of the bin in q*.
    pub hi: f64,
    /// Test configurations that fell into the bin.
    pub count: usize,
    /// Mean of q-hat - s q* - offset over the bin; None for an empty bin.
    pub mean: Option<f64>,
}

/// Displacement error over the test pairs whose |Δq*| falls into one quantile bin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DispBin {
    /// Smallest |Δq*| in the bin (the joint's unit).
    pub lo: f64,
    /// Largest |Δq*| in the bin.
    pub hi: f64,
    /// Pairs in the bin.
    pub count: usize,
    /// Mean of |Δq-hat - s Δq*| over the bin.
    pub mean_abs_err: f64,
}

/// q metrics of one matched joint, all in [`QScores::unit`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QScores {
    /// Degrees or millimetres.
    pub unit: Unit,
    /// The sign s (±1) that best aligns q-hat with q*: the sign of their correlation.
    pub sign: i8,
    /// The least-squares constant offset of q-hat - s q*.
    pub offset: f64,
    /// Test configurations where this joint was estimated.
    pub valid_rows: usize,
    /// Test pairs that entered the displacement RMSE.
    pub pairs: usize,
    /// (max - min) of q-hat over the valid test configurations.
    pub range_est: f64,
    /// (max - min) of q* over the same configurations.
    pub range_true: f64,
    /// |range_est - range_true|.
    pub range_err: f64,
    /// RMSE of Δq-hat - s Δq* over the test pairs; None when no pair had both ends valid.
    pub disp_rmse: Option<f64>,
    /// RMS of q-hat - s q* - offset: the absolute error left once the offset is removed.
    pub abs_rms: f64,
    /// Offset-free bias binned over q* (equal-width bins).
    pub bias: Vec<BiasBin>,
    /// Largest |mean| over the non-empty bias bins.
    pub max_abs_bias: f64,
    /// Displacement error binned by |Δq*| (quantile bins, so none is empty).
    pub disp_error: Vec<DispBin>,
}

fn mean(v: impl ExactSizeIterator<Item = f64>) -> f64 {
    let n = v.len() as f64;
    v.sum::<f64>() / n
}

fn span(v: &[f64]) -> (f64, f64) {
    v.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        })
}

/// Sign s and residual r = q-hat - s q* (offset still in), on the valid rows.
fn residual(est: &[f64], truth: &[f64], revolute: bool) -> (i8, Vec<f64>) {
    let est = if revolute {
        crate::unwrap_circular(est)
    } else {
        est.to_vec()
    };
    let (me, mt) = (mean(est.iter().copied()), mean(truth.iter().copied()));
    let cov: f64 = est
        .iter()
        .zip(truth)
        .map(|(e, t)| (e - me) * (t - mt))
        .sum();
    let sign: i8 = if cov < 0.0 { -1 } else { 1 };
    let mut r: Vec<f64> = est
        .iter()
        .zip(truth)
        .map(|(e, t)| e - f64::from(sign) * t)
        .collect();
    if revolute {
        // Any 2π jump the truth-free unwrapping missed shows as a jump of the residual:
        // re-centre every residual within ±π of their circular mean.
        let c = mean(r.iter().map(|x| x.sin())).atan2(mean(r.iter().map(|x| x.cos())));
        r.iter_mut()
            .for_each(|x| *x = c + crate::wrap_angle(*x - c));
    }
    (sign, r)
}

/// Equal-width bins of the offset-free residual over q*.
fn bias_bins(truth: &[f64], bias: &[f64], bins: usize, k: f64) -> Vec<BiasBin> {
    let (lo, hi) = span(truth);
    let width = (hi - lo) / bins as f64;
    let mut sum = vec![0.0; bins];
    let mut count = vec![0usize; bins];
    for (&t, &b) in truth.iter().zip(bias) {
        let i = if width > 0.0 {
            (((t - lo) / width) as usize).min(bins - 1)
        } else {
            0
        };
        sum[i] += b;
        count[i] += 1;
    }
    (0..bins)
        .map(|i| BiasBin {
            lo: (lo + width * i as f64) * k,
            hi: (lo + width * (i + 1) as f64) * k,
            count: count[i],
            mean: (count[i] > 0).then(|| sum[i] / count[i] as f64 * k),
        })
        .collect()
}

/// Quantile bins of |Δerr| over |Δq*|; `pairs` holds (|Δq*|, |Δerr|) in SI.
fn disp_bins(mut pairs: Vec<(f64, f64)>, bins: usize, k: f64) -> Vec<DispBin> {
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = pairs.len();
    (0..bins)
        .map(|i| &pairs[i * n / bins..(i + 1) * n / bins])
        .filter(|chunk| !chunk.is_empty())
        .map(|chunk| DispBin {
            lo: chunk[0].0 * k,
            hi: chunk[chunk.len() - 1].0 * k,
            count: chunk.len(),
            mean_abs_err: mean(chunk.iter().map(|p| p.1)) * k,
        })
        .collect()
}

/// Scores one joint: `est[i]` is q-hat of test configuration i (None where not estimated),
/// `truth[i]` the true q, `pairs` the test pairs drawn for the displacement metrics.
///
/// Returns None when fewer than two configurations were estimated: no range exists then.
pub(crate) fn score_q(
    est: &[Option<f64>],
    truth: &[f64],
    joint_type: JointType,
    pairs: &[(usize, usize)],
    bins: (usize, usize),
) -> Option<QScores> {
    let rows: Vec<usize> = (0..est.len()).filter(|&i| est[i].is_some()).collect();
    if rows.len() < 2 {
        return None;
    }
    let unit = Unit::of(joint_type);
    let k = unit.per_si();
    let e: Vec<f64> = rows.iter().filter_map(|&i| est[i]).collect();
    let t: Vec<f64> = rows.iter().map(|&i| truth[i]).collect();
    let (sign, r) = residual(&e, &t, joint_type == JointType::Revolute);
    let offset = mean(r.iter().copied());
    let bias: Vec<f64> = r.iter().map(|x| x - offset).collect();
    let aligned: Vec<f64> = t
        .iter()
        .zip(&r)
        .map(|(t, r)| f64::from(sign) * t + r)
        .collect();
    let ((elo, ehi), (tlo, thi)) = (span(&aligned), span(&t));
    // Row i of the test set -> its place among the valid rows.
    let mut slot = vec![None; est.len()];
    rows.iter()
        .enumerate()
        .for_each(|(j, &i)| slot[i] = Some(j));
    let used: Vec<(f64, f64)> = pairs
        .iter()
        .filter_map(|&(a, b)| Some((slot[a]?, slot[b]?)))
        .map(|(a, b)| ((t[b] - t[a]).abs(), (r[b] - r[a]).abs()))
        .collect();
    let disp_rmse = (!used.is_empty()).then(|| mean(used.iter().map(|p| p.1 * p.1)).sqrt() * k);
    let bias_profile = bias_bins(&t, &bias, bins.0, k);
    let max_abs_bias = bias_profile
        .iter()
        .filter_map(|b| b.mean)
        .fold(0.0f64, |m, b| m.max(b.abs()));
    Some(QScores {
        unit,
        sign,
        offset: offset * k,
        valid_rows: rows.len(),
        pairs: used.len(),
        range_est: (ehi - elo) * k,
        range_true: (thi - tlo) * k,
        range_err: ((ehi - elo) - (thi - tlo)).abs() * k,
        disp_rmse,
        abs_rms: mean(bias.iter().map(|b| b * b)).sqrt() * k,
        bias: bias_profile,
        max_abs_bias,
        disp_error: disp_bins(used, bins.1, k),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn unwrapping_removes_jumps_and_keeps_clean_data() {
        let clean = [-1.0, 0.0, 2.0];
        assert_eq!(crate::unwrap_circular(&clean), clean.to_vec());
        // 2.5 .. 3.6 rad seen through atan2: the last value came out as 3.6 - 2π.
        let u = crate::unwrap_circular(&[2.5, 3.0, 3.6 - TAU]);
        assert!(
            (u[2] - u[0] - 1.1).abs() < 1e-12 && (u[1] - u[0] - 0.5).abs() < 1e-12,
            "{u:?}"
        );
    }

    #[test]
    fn bias_bins_cover_the_range() {
        let b = bias_bins(&[0.0, 0.5, 1.0], &[1.0, 2.0, 3.0], 2, 1.0);
        assert_eq!((b[0].count, b[1].count), (1, 2));
        assert_eq!((b[0].mean, b[1].mean), (Some(1.0), Some(2.5)));
        assert_eq!((b[0].lo, b[1].hi), (0.0, 1.0));
    }

    #[test]
    fn disp_bins_split_by_quantile() {
        let d = disp_bins(vec![(4.0, 1.0), (1.0, 0.0), (3.0, 1.0), (2.0, 0.0)], 2, 1.0);
        assert_eq!(d.len(), 2);
        assert_eq!(
            (d[0].lo, d[0].hi, d[0].count, d[0].mean_abs_err),
            (1.0, 2.0, 2, 0.0)
        );
        assert_eq!((d[1].lo, d[1].hi, d[1].mean_abs_err), (3.0, 4.0, 1.0));
    }

    #[test]
    fn too_few_rows_give_no_scores() {
        assert!(
            score_q(
                &[Some(0.1), None],
                &[0.0, 1.0],
                JointType::Revolute,
                &[(0, 1)],
                (8, 4)
            )
            .is_none()
        );
    }
}
