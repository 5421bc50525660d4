//! The scene: where the object stands on the table and where the camera looks from.
//!
//! World frame: the table plane is z = 0 with z up; the camera stands on the world's -y side,
//! its image x axis along world +x, looking down at the object at the elevation angle.

use super::kinds::MechanismKind;
use crate::camera::Intrinsics;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Elevation of the optical axis below the horizontal: 50 degrees, +- the jitter.
pub const ELEVATION_DEG: f64 = 50.0;
/// Per-seed jitter of the elevation (degrees).
pub const ELEVATION_JITTER_DEG: f64 = 5.0;
/// The camera never comes closer to the object's centre than this (m).
pub const MIN_DISTANCE: f64 = 0.45;
/// Pixels kept free at every image border when fitting the camera.
pub const IMAGE_MARGIN_PX: f64 = 6.0;
/// Per-seed jitter of the object's position on the table (m, each horizontal axis).
pub const PLACEMENT_JITTER: f64 = 0.02;
/// Per-seed jitter of the object's yaw on the table (rad): about 11 degrees.
pub const YAW_JITTER: f64 = 0.2;

/// Pose of the root's rest frame on the table for one seed: the kind's base yaw plus jitter,
/// a few centimetres off the table's origin.
pub(crate) fn sample_placement(kind: MechanismKind, rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let yaw = kind.base_yaw() + rng.random_range(-YAW_JITTER..YAW_JITTER);
    let x = rng.random_range(-PLACEMENT_JITTER..PLACEMENT_JITTER);
    let y = rng.random_range(-PLACEMENT_JITTER..PLACEMENT_JITTER);
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

/// The camera's elevation for one seed (rad).
pub(crate) fn sample_elevation(rng: &mut ChaCha8Rng) -> f64 {
    (ELEVATION_DEG + rng.random_range(-ELEVATION_JITTER_DEG..ELEVATION_JITTER_DEG)).to_radians()
}

/// Rotation world -> camera of a camera on the -y side looking down at `elevation` (rad):
/// rows are the camera's x (right), y (down) and z (forward) axes in world coordinates.
fn camera_rotation(elevation: f64) -> Matrix3<f64> {
    let (s, c) = elevation.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -s, -c, 0.0, c, -s)
}

/// The camera pose (world -> camera) that looks at the centre of the points' bounding box at
/// `elevation` and stands just far enough back that every point projects inside the image with
/// [`IMAGE_MARGIN_PX`] to spare, and no closer than `min_distance`.
///
/// With the look-at point fixed, a point's offset (a, b) across and along the optical axis
/// projects to f a / (b + d) pixels off the principal point, so the least distance d that keeps
/// it inside is closed-form: d >= f |a| / half_width - b.
pub fn fit_camera(
    points: &[Point3<f64>],
    elevation: f64,
    k: &Intrinsics,
    min_distance: f64,
) -> Isometry3<f64> {
    let (lo, hi) = points.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(&p.coords), hi.sup(&p.coords)),
    );
    let target = if points.is_empty() {
        Vector3::zeros()
    } else {
        0.5 * (lo + hi)
    };
    let r = camera_rotation(elevation);
    let half_u = k.cx.min(k.width as f64 - k.cx) - IMAGE_MARGIN_PX;
    let half_v = k.cy.min(k.height as f64 - k.cy) - IMAGE_MARGIN_PX;
    let mut d = min_distance;
    for p in points {
        let rel = r * (p.coords - target);
        d = d
            .max(k.fx * rel.x.abs() / half_u - rel.z)
            .max(k.fy * rel.y.abs() / half_v - rel.z);
        // Keep every point at least 10 cm in front of the camera.
        d = d.max(0.1 - rel.z);
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    // Camera centre C = target - d * forward; world -> camera is x_c = R (x - C).
    let centre = target - d * r.row(2).transpose();
    Isometry3::from_parts(Translation3::from(-(r * centre)), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn camera_looks_down_at_the_target() {
        let k = Intrinsics::default_256();
        let el = 50f64.to_radians();
        let cam = fit_camera(&[Point3::new(0.0, 0.0, 0.0)], el, &k, 0.6);
        // The target lands on the optical axis, 0.6 m ahead.
        let p = cam * Point3::new(0.0, 0.0, 0.0);
        assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12 && (p.z - 0.6).abs() < 1e-12);
        // A point above the target appears higher in the image (smaller v); world +x is image right.
        assert!((cam * Point3::new(0.0, 0.0, 0.1)).y < 0.0);
        assert!((cam * Point3::new(0.1, 0.0, 0.0)).x > 0.0);
        // The camera centre is above the table, on the -y side, at 50 degrees elevation.
        let c = cam.inverse() * Point3::origin();
        assert!(c.y < 0.0 && c.z > 0.0 && ((c.z / -c.y).atan() - el).abs() < 1e-12);
        assert!((cam.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn fitted_camera_keeps_all_points_in_the_image() {
        let k = Intrinsics::default_256();
        let pts: Vec<Point3<f64>> = [
            [-0.4, -0.1, 0.0],
            [0.5, 0.3, 0.0],
            [0.0, 0.0, 0.3],
            [0.2, -0.2, 0.1],
        ]
        .iter()
        .map(|&p| Point3::from(p))
        .collect();
        let cam = fit_camera(&pts, 45f64.to_radians(), &k, 0.3);
        let mut tight = false;
        for p in &pts {
            let uv = k.project((cam * p).coords.into()).unwrap();
            assert!(
                uv.iter().all(
                    |&c| (IMAGE_MARGIN_PX - 1e-6..=256.0 - IMAGE_MARGIN_PX + 1e-6).contains(&c)
                ),
                "{uv:?}"
            );
            // The fitted edges are cx -+ (cx - margin), i.e. 6 and 249 px.
            tight |= uv
                .iter()
                .any(|&c| (c - 6.0).abs() < 1e-6 || (c - 249.0).abs() < 1e-6);
        }
        assert!(tight, "the camera should stand no farther back than needed");
    }

    #[test]
    fn placement_jitter_is_bounded() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..20 {
            let p = sample_placement(MechanismKind::Ruler, &mut rng);
            assert!(
                p.translation.vector.norm() <= PLACEMENT_JITTER * 2f64.sqrt()
                    && p.rotation.angle() <= YAW_JITTER
            );
            let el = sample_elevation(&mut rng).to_degrees();
            assert!((45.0..=55.0).contains(&el));
        }
    }
}
