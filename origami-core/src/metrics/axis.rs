//! Joint-axis geometry of the truth at a chosen demo frame, and the two axis errors.

use crate::error::{OrigamiError, Result};
use crate::truth::{Truth, TruthJoint};
use nalgebra::{Matrix3, Vector3};

/// A line in the camera frame: a point on it and a unit direction.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Line {
    pub point: Vector3<f64>,
    pub dir: Vector3<f64>,
}

/// Rotation and translation of link `link` at demo frame `frame` (local -> camera).
fn pose(truth: &Truth, frame: usize, link: usize) -> (Matrix3<f64>, Vector3<f64>) {
    let p = &truth.link_poses_demo[frame][link];
    let r = Matrix3::from_fn(|i, j| p[i][j]);
    (r, Vector3::new(p[0][3], p[1][3], p[2][3]))
}

/// The true axis of `joint` in the camera frame at `frame`: its local axis and origin live in
/// the parent's frame, so both go through the parent's pose at that frame.
///
/// # Errors
/// [`OrigamiError::InvalidInput`] when the true axis is not a usable direction.
pub(crate) fn true_axis(truth: &Truth, joint: &TruthJoint, frame: usize) -> Result<Line> {
    let (r, t) = pose(truth, frame, joint.parent);
    let dir = r * Vector3::from(joint.axis_local);
    let n = dir.norm();
    if !(n.is_finite() && n > 1e-12) {
        return Err(OrigamiError::invalid(format!(
            "truth joint {} -> {}: axis_local {:?} is not a direction",
            joint.parent, joint.child, joint.axis_local
        )));
    }
    Ok(Line {
        point: r * Vector3::from(joint.origin_local) + t,
        dir: dir / n,
    })
}

/// The true child link's keypoint centroid in the camera frame at `frame`.
pub(crate) fn child_centroid(truth: &Truth, joint: &TruthJoint, frame: usize) -> Vector3<f64> {
    let (r, t) = pose(truth, frame, joint.child);
    r * Vector3::from(truth.links[joint.child].centroid_local) + t
}

/// Angle between two axis directions in degrees, ignoring their signs (an axis and its
/// reverse describe the same joint with q negated). `atan2` keeps small angles accurate,
/// where `acos` of a dot product near 1 loses half the digits.
pub(crate) fn direction_error_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let (a, b) = (a.normalize(), b.normalize());
    a.cross(&b).norm().atan2(a.dot(&b).abs()).to_degrees()
}

/// The point of `line` nearest `p`.
pub(crate) fn nearest_point(line: &Line, p: &Vector3<f64>) -> Vector3<f64> {
    line.point + line.dir * (p - line.point).dot(&line.dir)
}

/// Distance from `p` to `line` (metres).
pub(crate) fn distance_to_line(line: &Line, p: &Vector3<f64>) -> f64 {
    (p - nearest_point(line, p)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_error_is_sign_free_and_exact_for_small_angles() {
        let z = Vector3::z();
        let tilt = 1e-6f64;
        let t = Vector3::new(tilt.sin(), 0.0, tilt.cos());
        assert!((direction_error_deg(&z, &t) - tilt.to_degrees()).abs() < 1e-15);
        assert!((direction_error_deg(&z, &-t) - tilt.to_degrees()).abs() < 1e-15);
        assert!((direction_error_deg(&z, &Vector3::x()) - 90.0).abs() < 1e-12);
    }

    #[test]
    fn distance_to_a_line() {
        let line = Line {
            point: Vector3::new(1.0, 2.0, 0.0),
            dir: Vector3::z(),
        };
        assert!((distance_to_line(&line, &Vector3::new(4.0, 6.0, 9.0)) - 5.0).abs() < 1e-12);
        assert_eq!(
            nearest_point(&line, &Vector3::new(4.0, 6.0, 9.0)),
            Vector3::new(1.0, 2.0, 9.0)
        );
    }
}
