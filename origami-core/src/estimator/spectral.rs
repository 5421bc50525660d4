//! Spectral clustering: symmetric normalised Laplacian, eigengap, row-normalised embedding and
//! k-means with k-means++ seeding and restarts (§III-C, Eq. 3).

use crate::error::{OrigamiError, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{Mat, Par};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Eigenvalues (ascending) and eigenvectors of L_sym = I - D^-1/2 W D^-1/2.
pub struct Spectrum {
    /// Eigenvalues of L_sym, ascending.
    pub values: Vec<f64>,
    /// Eigenvectors as columns, N x N, in the order of `values`.
    pub vectors: Mat<f64>,
}

/// Parallelism for faer: sequential for one thread, else the current rayon pool.
pub fn faer_par(threads: usize) -> Par {
    if threads <= 1 {
        Par::Seq
    } else {
        Par::rayon(threads)
    }
}

/// Eigen-decomposition of the normalised Laplacian of the (row-major, symmetric) affinity `w`.
pub fn laplacian_spectrum(w: &[f64], n: usize, par: Par) -> Result<Spectrum> {
    let deg: Vec<f64> = (0..n)
        .map(|i| w[i * n..(i + 1) * n].iter().sum::<f64>())
        .collect();
    let inv_sqrt: Vec<f64> = deg
        .iter()
        .map(|&d| if d > 0.0 { 1.0 / d.sqrt() } else { 0.0 })
        .collect();
    // Decompose the normalised affinity (eigenvalues 1 - lambda) : same vectors, better scaled.
    let a = Mat::<f64>::from_fn(n, n, |i, j| w[i * n + j] * inv_sqrt[i] * inv_sqrt[j]);
    let mut s = faer::diag::Diag::<f64>::zeros(n);
    let mut u = Mat::<f64>::zeros(n, n);
    let scratch =
        evd::self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::Yes, par, Default::default());
    let mut mem = MemBuffer::new(scratch);
    evd::self_adjoint_evd(
        a.as_ref(),
        s.as_mut(),
        Some(u.as_mut()),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .map_err(|e| {
        OrigamiError::Numerical(format!(
            "eigen-decomposition of the Laplacian failed: {e:?}"
        ))
    })?;
    // faer sorts ascending; the Laplacian's order is the reverse.
    let values: Vec<f64> = (0..n).rev().map(|k| 1.0 - s[k]).collect();
    let vectors = Mat::<f64>::from_fn(n, n, |i, k| u[(i, n - 1 - k)]);
    Ok(Spectrum { values, vectors })
}

/// Number of clusters from the largest eigengap among the first `k_max` eigenvalues (Eq. 3).
pub fn eigengap(values: &[f64], k_max: usize) -> usize {
    let top = k_max.min(values.len().saturating_sub(1));
    (1..=top)
        .max_by(|&a, &b| {
            (values[a] - values[a - 1])
                .total_cmp(&(values[b] - values[b - 1]))
                .then(b.cmp(&a))
        })
        .unwrap_or(1)
}

/// Rows of the first `k` eigenvectors, each normalised to unit length (N x k, row-major).
pub fn embedding(spec: &Spectrum, k: usize) -> Vec<f64> {
    let n = spec.vectors.nrows();
    let mut e = vec![0.0; n * k];
    for i in 0..n {
        let row = &mut e[i * k..(i + 1) * k];
        for (c, v) in row.iter_mut().enumerate() {
            *v = spec.vectors[(i, c)];
        }
        let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > 0.0 {
            row.iter_mut().for_each(|v| *v /= norm);
        }
    }
    e
}

/// k-means on `n` points of dimension `d` (row-major): k-means++ seeding, Lloyd iterations,
/// best of `restarts` by inertia. Deterministic for a seed.
pub fn kmeans(x: &[f64], n: usize, d: usize, k: usize, restarts: usize, seed: u64) -> Vec<usize> {
    if k <= 1 || n <= k {
        return (0..n).map(|i| if k <= 1 { 0 } else { i }).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(f64, Vec<usize>)> = None;
    for _ in 0..restarts.max(1) {
        let centres = kmeans_pp(x, n, d, k, &mut rng);
        let (inertia, labels) = lloyd(x, n, d, centres, 100);
        if best.as_ref().is_none_or(|(b, _)| inertia < *b) {
            best = Some((inertia, labels));
        }
    }
    best.map(|(_, l)| l).unwrap_or_default()
}

#[inline]
fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn kmeans_pp(x: &[f64], n: usize, d: usize, k: usize, rng: &mut impl Rng) -> Vec<f64> {
    let mut centres = Vec::with_capacity(k * d);
    let first = rng.random_range(0..n);
    centres.extend_from_slice(&x[first * d..(first + 1) * d]);
    let mut dmin: Vec<f64> = (0..n)
        .map(|i| sq_dist(&x[i * d..(i + 1) * d], &centres[..d]))
        .collect();
    for _ in 1..k {
        let total: f64 = dmin.iter().sum();
        let pick = if total > 0.0 {
            let mut r = rng.random::<f64>() * total;
            let mut idx = n - 1;
            for (i, &w) in dmin.iter().enumerate() {
                if r < w {
                    idx = i;
                    break;
                }
                r -= w;
            }
            idx
        } else {
            rng.random_range(0..n)
        };
        let c = x[pick * d..(pick + 1) * d].to_vec();
        for (i, dm) in dmin.iter_mut().enumerate() {
            *dm = dm.min(sq_dist(&x[i * d..(i + 1) * d], &c));
        }
        centres.extend_from_slice(&c);
    }
    centres
}

fn lloyd(
    x: &[f64],
    n: usize,
    d: usize,
    mut centres: Vec<f64>,
    max_iter: usize,
) -> (f64, Vec<usize>) {
    let k = centres.len() / d;
    let mut labels = vec![usize::MAX; n];
    let mut inertia = f64::INFINITY;
    for _ in 0..max_iter {
        let mut changed = false;
        inertia = 0.0;
        for i in 0..n {
            let p = &x[i * d..(i + 1) * d];
            let (best, dist) = (0..k)
                .map(|c| (c, sq_dist(p, &centres[c * d..(c + 1) * d])))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((0, 0.0));
            inertia += dist;
            if labels[i] != best {
                labels[i] = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        let mut sums = vec![0.0; k * d];
        let mut counts = vec![0usize; k];
        for i in 0..n {
            counts[labels[i]] += 1;
            for a in 0..d {
                sums[labels[i] * d + a] += x[i * d + a];
            }
        }
        for c in 0..k {
            if counts[c] > 0 {
                for a in 0..d {
                    centres[c * d + a] = sums[c * d + a] / counts[c] as f64;
                }
            }
        }
    }
    (inertia, labels)
}

/// Spectral clustering of a sub-graph into `k` parts (used to split a non-rigid cluster).
pub fn cluster_subgraph(
    w: &[f64],
    n: usize,
    members: &[usize],
    k: usize,
    seed: u64,
) -> Result<Vec<usize>> {
    let m = members.len();
    let sub: Vec<f64> = members
        .iter()
        .flat_map(|&i| members.iter().map(move |&j| w[i * n + j]))
        .collect();
    let spec = laplacian_spectrum(&sub, m, Par::Seq)?;
    let emb = embedding(&spec, k);
    Ok(kmeans(&emb, m, k, k, 8, seed))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Block-diagonal affinity: `sizes` blocks of ones, weak links between blocks.
    fn blocks(sizes: &[usize], eps: f64) -> (Vec<f64>, usize, Vec<usize>) {
        let n: usize = sizes.iter().sum();
        let truth: Vec<usize> = sizes
            .iter()
            .enumerate()
            .flat_map(|(b, &s)| std::iter::repeat_n(b, s))
            .collect();
        let w = (0..n * n)
            .map(|k| {
                if truth[k / n] == truth[k % n] {
                    1.0
                } else {
                    eps
                }
            })
            .collect();
        (w, n, truth)
    }

    #[test]
    fn disconnected_blocks_give_zero_eigenvalues_and_the_right_gap() {
        let (w, n, truth) = blocks(&[10, 7, 12, 5], 0.0);
        let spec = laplacian_spectrum(&w, n, Par::Seq).unwrap();
        for v in &spec.values[..4] {
            assert!(v.abs() < 1e-10, "{v}");
        }
        // With W_ii = 1 each block of ones is J / n_b after normalising: the rest are exactly 1.
        assert!((spec.values[4] - 1.0).abs() < 1e-10);
        assert_eq!(eigengap(&spec.values, 10), 4);
        let labels = kmeans(&embedding(&spec, 4), n, 4, 4, 5, 0);
        for i in 0..n {
            for j in 0..n {
                assert_eq!(labels[i] == labels[j], truth[i] == truth[j]);
            }
        }
    }

    #[test]
    fn weakly_coupled_blocks_are_still_separated() {
        let (w, n, truth) = blocks(&[20, 15, 25], 0.02);
        let spec = laplacian_spectrum(&w, n, Par::Seq).unwrap();
        assert_eq!(eigengap(&spec.values, 8), 3);
        let labels = kmeans(&embedding(&spec, 3), n, 3, 3, 5, 1);
        for i in 0..n {
            for j in 0..n {
                assert_eq!(labels[i] == labels[j], truth[i] == truth[j]);
            }
        }
    }

    #[test]
    fn kmeans_is_deterministic_for_a_seed() {
        let x: Vec<f64> = (0..60).map(|i| ((i * 37) % 11) as f64 / 11.0).collect();
        assert_eq!(kmeans(&x, 30, 2, 3, 4, 9), kmeans(&x, 30, 2, 3, 4, 9));
    }
}
