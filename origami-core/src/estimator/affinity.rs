//! Pairwise distance MAD over mutually visible frames and the affinity matrix (§III-C, Eq. 2).

use crate::tracks::Tracks;
use rayon::prelude::*;

/// Distance-MAD of every keypoint pair; `NaN` marks pairs seen together in too few frames.
#[derive(Clone, Debug)]
pub struct MadMatrix {
    n: usize,
    /// Row-major N x N, symmetric, zero diagonal.
    values: Vec<f32>,
}

impl MadMatrix {
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for a 0 x 0 matrix.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// MAD of pair (i, j) in metres, None when the pair was discarded.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> Option<f32> {
        let v = self.values[i * self.n + j];
        (!v.is_nan()).then_some(v)
    }

    /// Raw row i (NaN = discarded pair).
    pub fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.n..(i + 1) * self.n]
    }

    /// Number of valid off-diagonal pairs (i < j).
    pub fn valid_pairs(&self) -> usize {
        (0..self.n)
            .map(|i| self.row(i)[i + 1..].iter().filter(|v| !v.is_nan()).count())
            .sum()
    }
}

/// Median of a slice of non-negative floats (reorders it). Sorting the bit patterns as
/// integers is order-preserving for non-negative IEEE floats and faster than float compares.
fn median_nonneg(v: &mut [u32]) -> f32 {
    let n = v.len();
    let mid = n / 2;
    let (lo, m, _) = v.select_nth_unstable(mid);
    let upper = f32::from_bits(*m);
    if n % 2 == 1 {
        upper
    } else {
        let lower = lo
            .iter()
            .copied()
            .max()
            .map(f32::from_bits)
            .unwrap_or(upper);
        0.5 * (lower + upper)
    }
}

/// Keypoints laid out per point (structure of arrays) with a visibility bitset, so that the
/// distance series of a pair is a contiguous, vectorisable loop.
struct Soa {
    t: usize,
    xyz: Vec<f32>,
    words: usize,
    vis: Vec<u64>,
}

impl Soa {
    fn new(tracks: &Tracks) -> Self {
        let (t, n) = (tracks.num_frames(), tracks.num_points());
        let words = t.div_ceil(64);
        let mut xyz = vec![0f32; 3 * t * n];
        let mut vis = vec![0u64; words * n];
        for i in 0..n {
            for s in 0..t {
                if tracks.is_visible(s, i) {
                    let p = tracks.point(s, i);
                    for a in 0..3 {
                        xyz[(3 * i + a) * t + s] = p[a] as f32;
                    }
                    vis[i * words + s / 64] |= 1 << (s % 64);
                }
            }
        }
        Self { t, xyz, words, vis }
    }

    #[inline]
    fn coords(&self, i: usize, a: usize) -> &[f32] {
        &self.xyz[(3 * i + a) * self.t..(3 * i + a + 1) * self.t]
    }

    #[inline]
    fn vis(&self, i: usize) -> &[u64] {
        &self.vis[i * self.words..(i + 1) * self.words]
    }
}

/// Computes Eq. (2) for every pair with at least `min_covisible` mutually visible frames
/// (the paper's floor(T/4)); runs on the current rayon pool.
pub fn distance_mad(tracks: &Tracks, min_covisible: usize) -> MadMatrix {
    let n = tracks.num_points();
    let soa = Soa::new(tracks);
    let t = soa.t;
    let rows: Vec<Vec<f32>> = (0..n)
        .into_par_iter()
        .map_init(
            || (vec![0f32; t], Vec::<u32>::with_capacity(t)),
            |(dist, sel), i| {
                let mut row = vec![f32::NAN; n - i - 1];
                let (xi, yi, zi) = (soa.coords(i, 0), soa.coords(i, 1), soa.coords(i, 2));
                let vi = soa.vis(i);
                for (k, j) in (i + 1..n).enumerate() {
                    let vj = soa.vis(j);
                    let co: u32 = vi.iter().zip(vj).map(|(a, b)| (a & b).count_ones()).sum();
                    if (co as usize) < min_covisible.max(1) {
                        continue;
                    }
                    let (xj, yj, zj) = (soa.coords(j, 0), soa.coords(j, 1), soa.coords(j, 2));
                    for s in 0..t {
                        let (dx, dy, dz) = (xi[s] - xj[s], yi[s] - yj[s], zi[s] - zj[s]);
                        dist[s] = (dx * dx + dy * dy + dz * dz).sqrt();
                    }
                    sel.clear();
                    for (w, (a, b)) in vi.iter().zip(vj).enumerate() {
                        let mut bits = a & b;
                        while bits != 0 {
                            let s = w * 64 + bits.trailing_zeros() as usize;
                            sel.push(dist[s].to_bits());
                            bits &= bits - 1;
                        }
                    }
                    let med = median_nonneg(sel);
                    for v in sel.iter_mut() {
                        *v = (f32::from_bits(*v) - med).abs().to_bits();
                    }
                    row[k] = median_nonneg(sel);
                }
                row
            },
        )
        .collect();
    let mut values = vec![f32::NAN; n * n];
    for (i, row) in rows.into_iter().enumerate() {
        values[i * n + i] = 0.0;
        for (k, v) in row.into_iter().enumerate() {
            let j = i + 1 + k;
            values[i * n + j] = v;
            values[j * n + i] = v;
        }
    }
    MadMatrix { n, values }
}

/// The within-link noise floor: the median over keypoints of each one's `k`-th smallest valid
/// MAD. A keypoint's nearest neighbours in MAD are on its own link (every link has more than
/// `k` keypoints), so this measures tracking noise, not joint motion, whatever the number of
/// links; the paper's median of all MADs is a between-link value once L >= 4.
pub fn noise_floor(mad: &MadMatrix, k: usize) -> f32 {
    let mut per_point: Vec<f32> = (0..mad.len())
        .filter_map(|i| {
            let mut row: Vec<f32> = mad
                .row(i)
                .iter()
                .enumerate()
                .filter(|&(j, v)| j != i && !v.is_nan())
                .map(|(_, &v)| v)
                .collect();
            if row.is_empty() {
                return None;
            }
            let kk = k.clamp(1, row.len()) - 1;
            let (_, v, _) = row.select_nth_unstable_by(kk, f32::total_cmp);
            Some(*v)
        })
        .collect();
    if per_point.is_empty() {
        return 0.0;
    }
    let mid = per_point.len() / 2;
    let (_, v, _) = per_point.select_nth_unstable_by(mid, f32::total_cmp);
    *v
}

/// The paper's scale: the median of all nonzero valid off-diagonal MADs.
pub fn paper_gamma(mad: &MadMatrix) -> f32 {
    let mut v: Vec<f32> = (0..mad.len())
        .flat_map(|i| mad.row(i)[i + 1..].iter().copied())
        .filter(|v| !v.is_nan() && *v > 0.0)
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    *m
}

/// Affinity W_ij = exp(-m_ij^2 / gamma^2), W_ii = 1, 0 for discarded pairs; row-major f64.
pub fn affinity(mad: &MadMatrix, gamma: f32) -> Vec<f64> {
    let n = mad.len();
    let g2 = (gamma as f64).powi(2).max(f64::MIN_POSITIVE);
    let mut w = vec![0.0; n * n];
    for i in 0..n {
        for (j, &m) in mad.row(i).iter().enumerate() {
            w[i * n + j] = if i == j {
                1.0
            } else if m.is_nan() {
                0.0
            } else {
                (-(m as f64).powi(2) / g2).exp()
            };
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Median absolute deviation straight from its definition, with sorting.
    fn mad_reference(d: &[f64]) -> f64 {
        fn median(v: &[f64]) -> f64 {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            let n = s.len();
            if n % 2 == 1 {
                s[n / 2]
            } else {
                0.5 * (s[n / 2 - 1] + s[n / 2])
            }
        }
        let m = median(d);
        median(&d.iter().map(|x| (x - m).abs()).collect::<Vec<_>>())
    }

    #[test]
    fn mad_matches_the_definition_over_mutually_visible_frames() {
        // Point 0 fixed, point 1 moves along x; point 2 rigid with 0; visibility gaps differ.
        let t = 11;
        let mut pts = Vec::new();
        let mut vis = Vec::new();
        for s in 0..t {
            let x = 0.1 + 0.01 * (s * s % 7) as f64;
            pts.extend([[0.0, 0.0, 1.0], [x, 0.0, 1.0], [0.0, 0.05, 1.0]]);
            vis.extend([s != 3, s != 4 && s != 8, true]);
        }
        let tr = Tracks::new(t, 3, pts, vis).unwrap();
        let mad = distance_mad(&tr, 2);
        let d01: Vec<f64> = (0..t)
            .filter(|&s| s != 3 && s != 4 && s != 8)
            .map(|s| 0.1 + 0.01 * (s * s % 7) as f64)
            .collect();
        assert!((mad.get(0, 1).unwrap() as f64 - mad_reference(&d01)).abs() < 1e-6);
        assert!(mad.get(0, 2).unwrap() < 1e-7);
        assert_eq!(mad.get(1, 0), mad.get(0, 1));
        // Too few mutually visible frames: discarded.
        let strict = distance_mad(&tr, 9);
        assert!(strict.get(0, 1).is_none());
        assert!(strict.get(0, 2).is_some());
    }

    #[test]
    fn affinity_follows_the_formula() {
        let mad = MadMatrix {
            n: 2,
            values: vec![0.0, 0.002, 0.002, 0.0],
        };
        let w = affinity(&mad, 0.001);
        assert!((w[1] - (-4.0f64).exp()).abs() < 1e-9);
        assert_eq!(w[0], 1.0);
        let mad = MadMatrix {
            n: 2,
            values: vec![0.0, f32::NAN, f32::NAN, 0.0],
        };
        assert_eq!(affinity(&mad, 0.001)[1], 0.0);
    }
}
