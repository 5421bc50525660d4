//! Rigid motions: Kabsch-Umeyama alignment, its RANSAC wrapper, and SO(3) log/exp helpers.
//!
//! Convention used throughout the estimator: a [`Pose`] maps reference coordinates `x` to
//! current coordinates `y = R x + t`; the Kabsch solve of reference points X onto current points
//! Y gives `R` and `t = mean(Y) - R mean(X)` (the translation of Eq. 4 derived properly: the
//! printed formula uses the reference centroid twice).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};

/// A rigid motion y = R x + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation.
    pub r: Matrix3<f64>,
    /// Translation (m).
    pub t: Vector3<f64>,
}

impl Pose {
    /// The identity motion.
    pub fn identity() -> Self {
        Self {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// Applies the motion to a point.
    #[inline]
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r * x + self.t
    }

    /// The inverse motion.
    #[inline]
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        Self {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// Composition `self ∘ other` (apply `other` first).
    #[inline]
    pub fn compose(&self, other: &Pose) -> Self {
        Self {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// Inverse-applies the motion to a point: R^T (y - t).
    #[inline]
    pub fn apply_inverse(&self, y: &Vector3<f64>) -> Vector3<f64> {
        self.r.transpose() * (y - self.t)
    }
}

/// Rotation minimising sum |R (x_i - mx) - (y_i - my)|^2 given the cross-covariance
/// H = sum (x_i - mx)(y_i - my)^T; reflections are excluded (det R = +1).
#[inline]
pub fn rotation_from_covariance(h: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = h.svd(true, true);
    rotation_from_svd(svd.u, svd.v_t)
}

/// [`rotation_from_covariance`], or None when the points were (nearly) collinear or spread
/// nowhere (`spread` = sum |x_i - mx|^2): one SVD answers both.
#[inline]
pub fn rotation_if_determined(h: &Matrix3<f64>, spread: f64) -> Option<Matrix3<f64>> {
    if spread.is_nan() || spread <= 0.0 {
        return None;
    }
    let svd = h.svd(true, true);
    if !is_non_collinear(&svd.singular_values, spread) {
        return None;
    }
    Some(rotation_from_svd(svd.u, svd.v_t))
}

#[inline]
fn rotation_from_svd(u: Option<Matrix3<f64>>, v_t: Option<Matrix3<f64>>) -> Matrix3<f64> {
    let (Some(u), Some(v_t)) = (u, v_t) else {
        return Matrix3::identity();
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant();
    let mut s = Matrix3::identity();
    if d < 0.0 {
        s[(2, 2)] = -1.0;
    }
    v * s * u.transpose()
}

/// Kabsch-Umeyama (without scale) of `xs` onto `ys` with optional weights.
///
/// Returns None when fewer than 3 pairs are given or the points are degenerate (collinear).
pub fn kabsch(xs: &[Vector3<f64>], ys: &[Vector3<f64>]) -> Option<Pose> {
    debug_assert_eq!(xs.len(), ys.len());
    let n = xs.len();
    if n < 3 {
        return None;
    }
    let inv = 1.0 / n as f64;
    let mx = xs.iter().sum::<Vector3<f64>>() * inv;
    let my = ys.iter().sum::<Vector3<f64>>() * inv;
    let mut h = Matrix3::zeros();
    let mut spread = 0.0;
    for (x, y) in xs.iter().zip(ys) {
        let dx = x - mx;
        h += dx * (y - my).transpose();
        spread += dx.norm_squared();
    }
    let r = rotation_if_determined(&h, spread)?;
    Some(Pose { r, t: my - r * mx })
}

/// A cross-covariance from (nearly) collinear points has rank <= 1: its second singular value
/// (of `sv`, its singular values) vanishes relative to the spread, and the rotation about
/// that line is undetermined.
#[inline]
fn is_non_collinear(sv: &nalgebra::Vector3<f64>, spread: f64) -> bool {
    let mut s = [sv[0], sv[1], sv[2]];
    s.sort_by(|a, b| b.total_cmp(a));
    s[1] > 1e-6 * spread
}

/// Settings of [`kabsch_ransac`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacConfig {
    /// Number of random 3-point hypotheses when the all-points fit is not already clean.
    pub iterations: usize,
    /// A pair is an inlier when its residual is below this distance (m).
    pub inlier_threshold_m: f64,
    /// Fraction of inliers above which the all-points fit is accepted without sampling.
    pub accept_fraction: f64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            iterations: 24,
            inlier_threshold_m: 0.004,
            accept_fraction: 0.9,
        }
    }
}

/// Kabsch wrapped in RANSAC: robust to keypoints that belong to another link or were mistracked.
///
/// Fast path: the all-points fit is kept (refitted on its inliers) when it explains at least
/// `accept_fraction` of the pairs; otherwise minimal 3-point hypotheses are scored by inlier
/// count and the best one is refitted on its inliers. `inliers` receives the final inlier mask.
pub fn kabsch_ransac(
    xs: &[Vector3<f64>],
    ys: &[Vector3<f64>],
    cfg: &RansacConfig,
    rng: &mut impl Rng,
    inliers: &mut Vec<bool>,
) -> Option<Pose> {
    let n = xs.len();
    inliers.clear();
    inliers.resize(n, false);
    let thr2 = cfg.inlier_threshold_m * cfg.inlier_threshold_m;
    let count = |p: &Pose, mask: &mut Vec<bool>| {
        let mut c = 0;
        for k in 0..n {
            let ok = (p.apply(&xs[k]) - ys[k]).norm_squared() < thr2;
            mask[k] = ok;
            c += ok as usize;
        }
        c
    };
    let all = kabsch(xs, ys)?;
    let mut best_count = count(&all, inliers);
    let mut best = all;
    if (best_count as f64) < cfg.accept_fraction * n as f64 {
        let mut mask = vec![false; n];
        let (mut sx, mut sy) = ([Vector3::zeros(); 3], [Vector3::zeros(); 3]);
        for _ in 0..cfg.iterations {
            let i = rng.random_range(0..n);
            let j = rng.random_range(0..n);
            let k = rng.random_range(0..n);
            if i == j || j == k || i == k {
                continue;
            }
            sx[0] = xs[i];
            sx[1] = xs[j];
            sx[2] = xs[k];
            sy[0] = ys[i];
            sy[1] = ys[j];
            sy[2] = ys[k];
            let Some(p) = kabsch(&sx, &sy) else { continue };
            let c = count(&p, &mut mask);
            if c > best_count {
                best_count = c;
                best = p;
                inliers.copy_from_slice(&mask);
            }
        }
    }
    if best_count < 3 {
        return Some(best);
    }
    let (xi, yi): (Vec<_>, Vec<_>) = xs
        .iter()
        .zip(ys)
        .zip(inliers.iter())
        .filter(|(_, m)| **m)
        .map(|((x, y), _)| (*x, *y))
        .unzip();
    Some(kabsch(&xi, &yi).unwrap_or(best))
}

/// Rotation vector (axis times angle, |.| <= pi) of a rotation matrix.
#[inline]
pub fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    // atan2 of the skew part and the trace stays finite when rounding pushes the trace past
    // ±3 (an acos of the trace alone returns NaN there).
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let sin = v.norm();
    let cos = (r.trace() - 1.0) * 0.5;
    let theta = sin.atan2(cos);
    if theta < std::f64::consts::PI - 1e-3 {
        return if sin < 1e-12 { v } else { v * (theta / sin) };
    }
    // Near a half-turn the skew part vanishes and carries no axis; the symmetric part does:
    // (R + Rᵀ)/2 - cos θ I = (1 - cos θ) a aᵀ, whose largest column is along a. The skew
    // part, sin θ a, still gives the sign where it is not lost in rounding.
    let b = (r + r.transpose()) * 0.5 - Matrix3::identity() * cos;
    let j = (0..3)
        .max_by(|&i, &k| b[(i, i)].total_cmp(&b[(k, k)]))
        .unwrap_or(0);
    let col: Vector3<f64> = b.column(j).into_owned();
    let Some(a) = col.try_normalize(0.0) else {
        return Vector3::zeros();
    };
    if a.dot(&v) < 0.0 {
        -a * theta
    } else {
        a * theta
    }
}

/// Rotation matrix of a rotation vector.
#[inline]
pub fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::new(*w).matrix()
}

/// Projects a matrix onto the nearest rotation (chordal mean of rotations when given their sum).
pub fn project_to_so3(m: &Matrix3<f64>) -> Matrix3<f64> {
    // The nearest rotation to M maximises tr(R^T M): Kabsch with H = M^T.
    rotation_from_covariance(&m.transpose())
}

/// Rotation by `angle_rad` about the unit `axis`.
#[inline]
pub fn axis_angle(axis: &Vector3<f64>, angle_rad: f64) -> Matrix3<f64> {
    *UnitQuaternion::from_scaled_axis(axis * angle_rad)
        .to_rotation_matrix()
        .matrix()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn cloud(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                ) * 0.1
            })
            .collect()
    }

    #[test]
    fn kabsch_recovers_a_known_motion_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs = cloud(&mut rng, 20);
        let r = axis_angle(&Vector3::new(1.0, 2.0, -0.5).normalize(), 0.7);
        let t = Vector3::new(0.1, -0.2, 0.5);
        let ys: Vec<_> = xs.iter().map(|x| r * x + t).collect();
        let p = kabsch(&xs, &ys).unwrap();
        assert!((p.r - r).norm() < 1e-12);
        assert!((p.t - t).norm() < 1e-12);
        // The inverse maps back.
        assert!((p.inverse().apply(&ys[3]) - xs[3]).norm() < 1e-12);
    }

    #[test]
    fn kabsch_rejects_collinear_and_too_few_points() {
        let xs: Vec<_> = (0..5).map(|k| Vector3::new(k as f64, 0.0, 0.0)).collect();
        assert!(kabsch(&xs, &xs).is_none());
        assert!(kabsch(&xs[..2], &xs[..2]).is_none());
    }

    #[test]
    fn kabsch_never_returns_a_reflection() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let xs = cloud(&mut rng, 10);
        let ys: Vec<_> = xs.iter().map(|x| Vector3::new(-x.x, x.y, x.z)).collect();
        let p = kabsch(&xs, &ys).unwrap();
        assert!((p.r.determinant() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn ransac_ignores_a_third_of_gross_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let xs = cloud(&mut rng, 30);
        let r = axis_angle(&Vector3::z(), 0.4);
        let t = Vector3::new(0.0, 0.05, 0.6);
        let mut ys: Vec<_> = xs.iter().map(|x| r * x + t).collect();
        for y in ys.iter_mut().take(10) {
            *y += Vector3::new(0.05, -0.03, 0.02);
        }
        let mut mask = Vec::new();
        let p = kabsch_ransac(&xs, &ys, &RansacConfig::default(), &mut rng, &mut mask).unwrap();
        assert!((p.r - r).norm() < 1e-9, "{}", (p.r - r).norm());
        assert_eq!(mask.iter().filter(|m| !**m).count(), 10);
    }

    #[test]
    fn log_exp_round_trip_and_projection() {
        for w in [
            Vector3::new(0.3, -0.2, 1.1),
            Vector3::new(0.0, 3.1, 0.0),
            Vector3::new(1e-9, 0.0, 0.0),
        ] {
            assert!((log_so3(&exp_so3(&w)) - w).norm() < 1e-9, "{w}");
        }
        // Rounding past the identity: finite and zero.
        let near = Matrix3::identity() * (1.0 + 1e-15);
        assert!(log_so3(&near).norm() < 1e-12);
        // Half-turns and rotations just short of one: the angle is π (it was read as 0) and
        // the axis the one turned about, up to sign at exactly π.
        let pi = std::f64::consts::PI;
        let half = log_so3(&Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0)));
        assert!(
            (half.norm() - pi).abs() < 1e-12 && half.z.abs() > pi - 1e-12,
            "{half}"
        );
        let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
        for gap in [1e-4, 1e-7, 1e-9] {
            let w = axis * (pi - gap);
            assert!((log_so3(&exp_so3(&w)) - w).norm() < 1e-6, "{gap}");
            // Rounding past -1 in the trace (was NaN).
            let r = exp_so3(&w) * (1.0 + 1e-15);
            assert!(log_so3(&r).iter().all(|x| x.is_finite()), "{gap}");
        }
        let r = exp_so3(&Vector3::new(0.3, -0.2, 1.1));
        let noisy = r * 3.0 + Matrix3::from_element(1e-9);
        assert!((project_to_so3(&noisy) - r).norm() < 1e-8);
    }
}
