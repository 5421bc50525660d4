//! Joint fitting for a pair of links (§III-D, Eq. 4-8): relative motion, axis, type, axis
//! position and the residual of the 1-DOF model.
//!
//! Robust rules (default) and the paper's literal rules differ as follows:
//! - Axis: robust takes the dominant direction of the rotation vectors log(R_t R̄^T) about the
//!   chordal mean R̄ of the relative rotations. Each link's reference shape carries a fixed
//!   rotation error C, so R_t = Rot(a, θ_t) C; R_t R̄^T = Rot(a, θ_t - θ̄) cancels C exactly,
//!   where the paper's per-frame axis-angle of R_t is tilted by C in every frame.
//! - Pivot: robust fits the child's centroid path y_t = Rot(a, φ_t) u + o in the plane normal to
//!   the axis (C-invariant, and free of the lever arm of camera coordinates); the paper solves
//!   (R_t - I) o = -t_t (Eq. 6). Both report the point of the axis nearest the links' centroids.
//! - Type: robust compares the rotation range times the child's size with the extent of the
//!   child's centroid path (a dimensionless ratio: scaling the object leaves it unchanged) and
//!   requires the revolute model to fit better than the prismatic one; the paper compares
//!   accumulated rotation with accumulated camera-frame translation, Θ/Δ, whose value scales
//!   with 1 / (distance of the axis from the camera) and with per-frame rotation noise.
//! - Residual: robust is the mean squared displacement of the child's centroid off the 1-DOF
//!   model plus its size squared times the squared off-model rotation (m^2 for both types, so
//!   revolute and prismatic pairs compare in the spanning tree); the paper uses Eq. 7 / 8.

use super::motion::{LinkMotion, relative_motions};
use super::rigid::{Pose, log_so3, project_to_so3};
use crate::model::JointType;
use nalgebra::{Matrix3, Matrix4, SymmetricEigen, Vector3, Vector4};

/// Which rules of joint fitting to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Rules {
    /// The project's robust rules (see the module documentation).
    Robust,
    /// The paper's literal rules.
    Paper,
}

/// Thresholds of joint fitting.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FitConfig {
    /// Robust type test: revolute when rotation range x child size / centroid-path extent
    /// exceeds this (dimensionless).
    pub rho: f64,
    /// Robust type test: revolute also when the rotation range exceeds this, whatever the
    /// ratio (rad). For a hinge the ratio is the child's size over its distance from the
    /// axis, so a small part far from its hinge (a lamp's head) has a small ratio however far
    /// it turns; rotation noise of a sliding part stays far below this.
    pub min_turn_rad: f64,
    /// Paper type test: revolute when Θ/Δ exceeds this (rad per metre).
    pub rho_paper_rad_per_m: f64,
    /// Paper: frames with a relative rotation below this angle are dropped from the axis
    /// consensus (rad).
    pub eps_theta_rad: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            rho: 0.1,
            min_turn_rad: 20f64.to_radians(),
            rho_paper_rad_per_m: 1.0,
            eps_theta_rad: 0.5f64.to_radians(),
        }
    }
}

/// The fitted 1-DOF model of a link pair.
#[derive(Clone, Debug)]
pub struct JointFit {
    /// Revolute or prismatic.
    pub joint_type: JointType,
    /// Unit axis in the parent's reference coordinates.
    pub axis: Vector3<f64>,
    /// Point on a revolute axis nearest the midpoint of the two links' centroids.
    pub origin: Option<Vector3<f64>>,
    /// Fitting residual (m^2 for robust rules; Eq. 7/8 for the paper's).
    pub residual: f64,
    /// Rotation range over the demonstration (rad, robust percentile range).
    pub rotation_range_rad: f64,
    /// Extent of the child's centroid path (m, robust percentile range).
    pub translation_range_m: f64,
    /// The dimensionless type statistic of the robust rules.
    pub type_ratio: f64,
    /// Frames used.
    pub frames: usize,
}

fn top_eigenvector(m: &Matrix3<f64>) -> (Vector3<f64>, f64, f64) {
    let e = SymmetricEigen::new(*m);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
    (
        e.eigenvectors.column(idx[0]).into_owned(),
        e.eigenvalues[idx[0]],
        e.eigenvalues[idx[1]],
    )
}

/// Any unit vector perpendicular to `a`.
pub fn perpendicular(a: &Vector3<f64>) -> Vector3<f64> {
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    a.cross(&helper).normalize()
}

fn percentile_range(mut v: Vec<f64>) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    at(0.98) - at(0.02)
}

/// Fits the joint between `parent` and `child` from their motions.
pub fn fit_joint(
    parent: &LinkMotion,
    child: &LinkMotion,
    rules: Rules,
    cfg: &FitConfig,
) -> Option<JointFit> {
    let rel = relative_motions(parent, child);
    if rel.len() < 3 {
        return None;
    }
    let mid = 0.5 * (parent.centroid + child.centroid);
    match rules {
        Rules::Robust => Some(fit_robust(&rel, parent, child, &mid, cfg)),
        Rules::Paper => fit_paper(&rel, child, &mid, cfg),
    }
}

fn fit_robust(
    rel: &[(usize, Pose)],
    parent: &LinkMotion,
    child: &LinkMotion,
    mid: &Vector3<f64>,
    cfg: &FitConfig,
) -> JointFit {
    let n = rel.len() as f64;
    let mean_r = project_to_so3(&rel.iter().map(|(_, m)| m.r).sum());
    let omegas: Vec<Vector3<f64>> = rel
        .iter()
        .map(|(_, m)| log_so3(&(m.r * mean_r.transpose())))
        .collect();
    let ys: Vec<Vector3<f64>> = rel.iter().map(|(_, m)| m.apply(&child.centroid)).collect();
    let s2 = child.size_m * child.size_m;

    // Revolute: axis from the rotation vectors, pivot from the centroid's circular path.
    let axis = weighted_axis(&omegas, parent, child, &mean_r);
    let phis: Vec<f64> = omegas.iter().map(|w| w.dot(&axis)).collect();
    let (origin, rev_res) = fit_pivot(&axis, &phis, &ys, mid);
    let rot_off: f64 = omegas
        .iter()
        .zip(&phis)
        .map(|(w, p)| (w - axis * *p).norm_squared())
        .sum::<f64>()
        / n;
    let rev_residual = rev_res + s2 * rot_off;

    // Prismatic: direction from the centroid path, constant rotation.
    let mean_y = ys.iter().sum::<Vector3<f64>>() / n;
    let cov: Matrix3<f64> = ys
        .iter()
        .map(|y| (y - mean_y) * (y - mean_y).transpose())
        .sum();
    let (dir, _, _) = top_eigenvector(&cov);
    let qs: Vec<f64> = ys.iter().map(|y| (y - mean_y).dot(&dir)).collect();
    let off: f64 = ys
        .iter()
        .zip(&qs)
        .map(|(y, q)| (y - mean_y - dir * *q).norm_squared())
        .sum::<f64>()
        / n;
    let rot_all: f64 = omegas.iter().map(|w| w.norm_squared()).sum::<f64>() / n;
    let pri_residual = off + s2 * rot_all;

    let rotation_range_rad = percentile_range(phis);
    let translation_range_m = percentile_range(qs);
    let type_ratio = rotation_range_rad * child.size_m / translation_range_m.max(1e-12);
    let revolute = (type_ratio > cfg.rho || rotation_range_rad > cfg.min_turn_rad)
        && rev_residual < pri_residual;
    let (joint_type, axis, origin, residual) = if revolute {
        (JointType::Revolute, axis, Some(origin), rev_residual)
    } else {
        (JointType::Prismatic, dir, None, pri_residual)
    };
    JointFit {
        joint_type,
        axis,
        origin,
        residual,
        rotation_range_rad,
        translation_range_m,
        type_ratio,
        frames: rel.len(),
    }
}

/// Axis of rotation vectors ω_t = φ_t a + n_t by total least squares after whitening the
/// noise n_t: the relative rotation's noise is the parent's and the child's Kabsch errors,
/// with covariance ∝ J_A⁻¹ + R̄ J_B⁻¹ R̄ᵀ (J = [`LinkMotion::rotation_information`]), so a
/// thin link's poorly observed roll about its long axis is down-weighted instead of tilting a.
fn weighted_axis(
    omegas: &[Vector3<f64>],
    parent: &LinkMotion,
    child: &LinkMotion,
    mean_r: &Matrix3<f64>,
) -> Vector3<f64> {
    let plain = || top_eigenvector(&omegas.iter().map(|w| w * w.transpose()).sum()).0;
    let (Some(ja), Some(jb)) = (
        parent.rotation_information().try_inverse(),
        child.rotation_information().try_inverse(),
    ) else {
        return plain();
    };
    let cov = ja + mean_r * jb * mean_r.transpose();
    let e = SymmetricEigen::new(cov);
    if e.eigenvalues
        .iter()
        .any(|&l| l.is_nan() || l <= 0.0 || !l.is_finite())
    {
        return plain();
    }
    // W^(1/2) = Σ^(-1/2) whitens; the direction found there maps back through Σ^(1/2).
    let inv_sqrt = e.eigenvectors
        * Matrix3::from_diagonal(&e.eigenvalues.map(|l| 1.0 / l.sqrt()))
        * e.eigenvectors.transpose();
    let sqrt = e.eigenvectors
        * Matrix3::from_diagonal(&e.eigenvalues.map(f64::sqrt))
        * e.eigenvectors.transpose();
    let scatter: Matrix3<f64> = omegas
        .iter()
        .map(|w| {
            let v = inv_sqrt * w;
            v * v.transpose()
        })
        .sum();
    let b = top_eigenvector(&scatter).0;
    (sqrt * b).normalize()
}

/// Least-squares pivot: in the plane normal to `axis`, y_t = Rot(φ_t) u + w for unknown u, w.
/// Returns the axis point nearest `mid` and the mean squared residual (including the spread of
/// y along the axis, which a revolute joint keeps constant).
fn fit_pivot(
    axis: &Vector3<f64>,
    phis: &[f64],
    ys: &[Vector3<f64>],
    mid: &Vector3<f64>,
) -> (Vector3<f64>, f64) {
    let e1 = perpendicular(axis);
    let e2 = axis.cross(&e1);
    let mut ata = Matrix4::zeros();
    let mut atb = Vector4::zeros();
    for (phi, y) in phis.iter().zip(ys) {
        let (s, c) = phi.sin_cos();
        let (y1, y2) = (y.dot(&e1), y.dot(&e2));
        let r1 = Vector4::new(c, -s, 1.0, 0.0);
        let r2 = Vector4::new(s, c, 0.0, 1.0);
        ata += r1 * r1.transpose() + r2 * r2.transpose();
        atb += r1 * y1 + r2 * y2;
    }
    let sol = ata
        .try_inverse()
        .map(|m| m * atb)
        .unwrap_or_else(Vector4::zeros);
    let n = ys.len() as f64;
    let along_mean = ys.iter().map(|y| y.dot(axis)).sum::<f64>() / n;
    let mut res = 0.0;
    for (phi, y) in phis.iter().zip(ys) {
        let (s, c) = phi.sin_cos();
        let p1 = c * sol[0] - s * sol[1] + sol[2];
        let p2 = s * sol[0] + c * sol[1] + sol[3];
        res += (y.dot(&e1) - p1).powi(2)
            + (y.dot(&e2) - p2).powi(2)
            + (y.dot(axis) - along_mean).powi(2);
    }
    let origin = e1 * sol[2] + e2 * sol[3] + axis * axis.dot(mid);
    (origin, res / n)
}

fn fit_paper(
    rel: &[(usize, Pose)],
    child: &LinkMotion,
    mid: &Vector3<f64>,
    cfg: &FitConfig,
) -> Option<JointFit> {
    let n = rel.len() as f64;
    // Per-frame axis-angle (§III-D), small angles dropped, sign-free consensus direction.
    let mut thetas = Vec::with_capacity(rel.len());
    let mut scatter = Matrix3::zeros();
    for (_, m) in rel {
        let theta = ((m.r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
        thetas.push(theta);
        if theta >= cfg.eps_theta_rad && theta.sin().abs() > 1e-9 {
            let k = (m.r - m.r.transpose()) / (2.0 * theta.sin());
            let w = Vector3::new(k[(2, 1)], k[(0, 2)], k[(1, 0)]).normalize();
            scatter += w * w.transpose();
        }
    }
    let big_theta: f64 = thetas.windows(2).map(|w| (w[1] - w[0]).abs()).sum();
    let big_delta: f64 = rel.windows(2).map(|w| (w[1].1.t - w[0].1.t).norm()).sum();
    let revolute =
        big_theta / big_delta.max(1e-12) > cfg.rho_paper_rad_per_m && scatter.norm() > 0.0;
    // σ of Eq. 8: a length scale; the median distance of the child's points from each other is
    // approximated by 2 x its RMS radius, which has the same scaling.
    let sigma = 2.0 * child.size_m;
    let ys: Vec<Vector3<f64>> = rel.iter().map(|(_, m)| m.apply(&child.centroid)).collect();
    let mean_y = ys.iter().sum::<Vector3<f64>>() / n;
    let cov: Matrix3<f64> = ys
        .iter()
        .map(|y| (y - mean_y) * (y - mean_y).transpose())
        .sum();
    let translation_range_m = percentile_range(
        ys.iter()
            .map(|y| (y - mean_y).dot(&top_eigenvector(&cov).0))
            .collect(),
    );
    let rotation_range_rad = percentile_range(thetas.clone());
    if revolute {
        let (axis, _, _) = top_eigenvector(&scatter);
        // Eq. 6: (R_t - I) o = -t_t, least squares; rank 2, so the minimum-norm solution is
        // moved along the axis to the point nearest the links' centroids.
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for (_, m) in rel {
            let a = m.r - Matrix3::identity();
            ata += a.transpose() * a;
            atb -= a.transpose() * m.t;
        }
        let o = ata.pseudo_inverse(1e-12).ok()? * atb;
        let origin = o - axis * axis.dot(&o) + axis * axis.dot(mid);
        let residual = rel
            .iter()
            .map(|(_, m)| ((m.r - Matrix3::identity()) * origin + m.t).norm_squared())
            .sum::<f64>()
            / n;
        Some(JointFit {
            joint_type: JointType::Revolute,
            axis,
            origin: Some(origin),
            residual,
            rotation_range_rad,
            translation_range_m,
            type_ratio: big_theta / big_delta.max(1e-12),
            frames: rel.len(),
        })
    } else {
        let tcov: Matrix3<f64> = rel.iter().map(|(_, m)| m.t * m.t.transpose()).sum();
        let (axis, _, _) = top_eigenvector(&tcov);
        let residual = rel
            .iter()
            .map(|(_, m)| {
                (m.t - axis * m.t.dot(&axis)).norm_squared()
                    + sigma * sigma * (m.r - Matrix3::identity()).norm_squared()
            })
            .sum::<f64>()
            / n;
        Some(JointFit {
            joint_type: JointType::Prismatic,
            axis,
            origin: None,
            residual,
            rotation_range_rad,
            translation_range_m,
            type_ratio: big_theta / big_delta.max(1e-12),
            frames: rel.len(),
        })
    }
}

/// Distance from point `p` to the line through `o` with unit direction `a`.
pub fn point_line_distance(p: &Vector3<f64>, o: &Vector3<f64>, a: &Vector3<f64>) -> f64 {
    let d = p - o;
    (d - a * d.dot(a)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::rigid::axis_angle;

    /// A parent at rest and a child moved by `motion(t)` about its reference pose.
    fn links(
        nt: usize,
        motion: impl Fn(usize) -> Pose,
        c: Matrix3<f64>,
    ) -> (LinkMotion, LinkMotion) {
        let reference: Vec<Vector3<f64>> = (0..12)
            .map(|k| Vector3::new(0.01 * (k % 4) as f64, 0.01 * (k / 4) as f64, 0.6))
            .collect();
        let centroid = reference.iter().sum::<Vector3<f64>>() / 12.0;
        let size_m = (reference
            .iter()
            .map(|x| (x - centroid).norm_squared())
            .sum::<f64>()
            / 12.0)
            .sqrt();
        let parent = LinkMotion {
            members: (0..12).collect(),
            reference: reference.clone(),
            aligned: vec![true; 12],
            poses: vec![Some(Pose::identity()); nt],
            centroid,
            size_m,
        };
        // The child's estimated poses carry a constant reference-shape error C.
        let err = Pose {
            r: c,
            t: centroid - c * centroid,
        };
        let child_ref: Vec<Vector3<f64>> = reference
            .iter()
            .map(|x| x + Vector3::new(0.05, 0.0, 0.0))
            .collect();
        let cc = child_ref.iter().sum::<Vector3<f64>>() / 12.0;
        let err = Pose {
            r: err.r,
            t: cc - err.r * cc,
        };
        let child = LinkMotion {
            members: (12..24).collect(),
            reference: child_ref,
            aligned: vec![true; 12],
            poses: (0..nt).map(|t| Some(motion(t).compose(&err))).collect(),
            centroid: cc,
            size_m,
        };
        (parent, child)
    }

    fn rotation_about(axis: Vector3<f64>, o: Vector3<f64>, angle: f64) -> Pose {
        let r = axis_angle(&axis, angle);
        Pose { r, t: o - r * o }
    }

    #[test]
    fn revolute_axis_and_pivot_are_exact_despite_a_constant_shape_error() {
        let axis = Vector3::new(0.1, -0.3, 1.0).normalize();
        let o = Vector3::new(0.04, 0.01, 0.6);
        let c = axis_angle(&Vector3::new(1.0, 0.0, 0.0), 0.03);
        let (p, ch) = links(50, |t| rotation_about(axis, o, 0.02 * t as f64), c);
        let fit = fit_joint(&p, &ch, Rules::Robust, &FitConfig::default()).unwrap();
        assert_eq!(fit.joint_type, JointType::Revolute);
        assert!(fit.axis.dot(&axis).abs() > 1.0 - 1e-12, "{}", fit.axis);
        assert!(point_line_distance(&fit.origin.unwrap(), &o, &axis) < 1e-9);
        assert!(fit.residual < 1e-12);
        // The paper's per-frame axis-angle is tilted by the same error C.
        let paper = fit_joint(&p, &ch, Rules::Paper, &FitConfig::default()).unwrap();
        assert!(paper.axis.dot(&axis).abs() < 1.0 - 1e-6);
    }

    #[test]
    fn prismatic_joint_is_recognised_with_its_direction() {
        let dir = Vector3::new(1.0, 0.2, -0.1).normalize();
        let (p, ch) = links(
            50,
            |t| Pose {
                r: Matrix3::identity(),
                t: dir * (0.001 * t as f64),
            },
            Matrix3::identity(),
        );
        let fit = fit_joint(&p, &ch, Rules::Robust, &FitConfig::default()).unwrap();
        assert_eq!(fit.joint_type, JointType::Prismatic);
        assert!(fit.axis.dot(&dir).abs() > 1.0 - 1e-12);
        assert!(fit.residual < 1e-12);
        // The 2nd to 98th percentile of 0, 1, ..., 49 mm: sorted entries 1 and 48 (of 0..=49).
        assert!(
            (fit.translation_range_m - 0.047).abs() < 1e-9,
            "{}",
            fit.translation_range_m
        );
    }

    #[test]
    fn compound_motion_has_a_large_residual() {
        // Rotation about an axis whose pivot slides: no single 1-DOF joint explains it.
        let (p, ch) = links(
            50,
            |t| {
                let o = Vector3::new(0.04 + 0.002 * t as f64, 0.0, 0.6);
                rotation_about(Vector3::z(), o, 0.03 * t as f64)
            },
            Matrix3::identity(),
        );
        let fit = fit_joint(&p, &ch, Rules::Robust, &FitConfig::default()).unwrap();
        assert!(fit.residual > 1e-6, "{}", fit.residual);
    }
}
