//! The one boundary between origami's nalgebra f64 math and Rapier's glam f32 math
//! (`rapier3d::math`, glam through `glamx` since Rapier 0.32). Every conversion in the crate goes
//! through these functions, so precision loss (f64 -> f32) happens in one known place.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};

/// A nalgebra vector as a Rapier vector (rounded to f32).
pub fn vec_to_rapier(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A point as a Rapier vector (Rapier uses vectors for points).
pub fn point_to_rapier(p: &Point3<f64>) -> Vector {
    vec_to_rapier(&p.coords)
}

/// A Rapier vector as a nalgebra vector.
pub fn vec_from_rapier(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// A Rapier vector as a nalgebra point.
pub fn point_from_rapier(v: Vector) -> Point3<f64> {
    Point3::from(vec_from_rapier(v))
}

/// A unit quaternion as a Rapier rotation.
pub fn rot_to_rapier(q: &UnitQuaternion<f64>) -> Rotation {
    // Renormalised in f32 so Rapier never sees a slightly non-unit quaternion.
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

/// A Rapier rotation as a unit quaternion.
pub fn rot_from_rapier(r: Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        r.w as f64, r.x as f64, r.y as f64, r.z as f64,
    ))
}

/// A rigid transform as a Rapier pose.
pub fn pose_to_rapier(iso: &Isometry3<f64>) -> Pose {
    Pose::from_parts(
        vec_to_rapier(&iso.translation.vector),
        rot_to_rapier(&iso.rotation),
    )
}

/// A Rapier pose as a rigid transform.
pub fn pose_from_rapier(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(vec_from_rapier(p.translation)),
        rot_from_rapier(p.rotation),
    )
}

/// The exact bits of a Rapier pose (f32 translation and rotation), for telling whether a body
/// or collider moved at all between two frames.
pub fn pose_bits(p: &Pose) -> [u32; 7] {
    let (t, r) = (p.translation, p.rotation);
    [t.x, t.y, t.z, r.x, r.y, r.z, r.w].map(f32::to_bits)
}

/// True when every component of a Rapier vector is finite.
pub fn is_finite(v: Vector) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_round_trip_within_f32() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.05),
            UnitQuaternion::from_euler_angles(0.3, -1.1, 2.5),
        );
        let back = pose_from_rapier(&pose_to_rapier(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-7);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-6);
        // The same point mapped by both sides agrees: the quaternion layouts match.
        let p = Point3::new(0.1, 0.2, -0.3);
        let a = iso * p;
        let b = point_from_rapier(pose_to_rapier(&iso) * point_to_rapier(&p));
        assert!((a - b).norm() < 1e-6, "{a} vs {b}");
    }
}
