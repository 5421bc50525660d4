//! Hand-eye calibration: the rigid transform from the arm's base frame to the camera frame,
//! from the tool point seen by the camera at several arm poses against forward kinematics
//! (a least-squares rigid fit: origami-core's Kabsch-Umeyama). Saved as JSON so that `deploy`
//! can put keypoints and the arm in one frame:
//!
//! ```json
//! {"format": "origami-hand-eye/1",
//!  "camera_from_base": [[r00, r01, r02, tx], [r10, r11, r12, ty], [r20, r21, r22, tz]],
//!  "rms_m": 0.0012, "max_m": 0.0025, "num_poses": 12}
//! ```
//! `p_camera = R p_base + t`, metres, camera frame in the OpenCV convention.

use crate::error::{HwError, Result};
use nalgebra::{Matrix3, Vector3};
use origami_core::arm::{NUM_JOINTS, So101};
use origami_core::estimator::rigid::{Pose, kabsch};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag of the file.
pub const FORMAT: &str = "origami-hand-eye/1";

/// A solved hand-eye calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandEye {
    /// Maps base-frame points to camera-frame points.
    pub camera_from_base: Pose,
    /// Root-mean-square residual of the fit, metres.
    pub rms_m: f64,
    /// Largest residual, metres.
    pub max_m: f64,
    /// Poses used.
    pub num_poses: usize,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct HandEyeFile {
    format: String,
    camera_from_base: [[f64; 4]; 3],
    rms_m: f64,
    max_m: f64,
    num_poses: usize,
}

/// Solves the transform from joint angles (`q_rad[i]`, six per pose) and the tool point the
/// camera saw at each (`tool_camera_m[i]`, metres). Needs three poses or more whose tool points
/// are not collinear.
pub fn solve(q_rad: &[[f64; NUM_JOINTS]], tool_camera_m: &[[f64; 3]]) -> Result<HandEye> {
    if q_rad.len() != tool_camera_m.len() {
        return Err(HwError::invalid(format!(
            "hand-eye: {} arm poses but {} camera points",
            q_rad.len(),
            tool_camera_m.len()
        )));
    }
    if q_rad.len() < 3 {
        return Err(HwError::invalid(format!(
            "hand-eye: {} poses, at least 3 needed",
            q_rad.len()
        )));
    }
    if let Some(i) = tool_camera_m
        .iter()
        .position(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(HwError::invalid(format!(
            "hand-eye: camera point {i} is not finite"
        )));
    }
    let arm = So101::new();
    let base: Vec<Vector3<f64>> = q_rad
        .iter()
        .enumerate()
        .map(|(i, q)| {
            arm.tool_pose(q)
                .map(|p| p.translation.vector)
                .map_err(|e| HwError::invalid(format!("hand-eye pose {i}: {e}")))
        })
        .collect::<Result<_>>()?;
    let cam: Vec<Vector3<f64>> = tool_camera_m.iter().map(|p| Vector3::from(*p)).collect();
    let pose = kabsch(&base, &cam).ok_or_else(|| {
        HwError::invalid("hand-eye: the tool points are collinear (or coincide); move the arm through poses that span a volume")
    })?;
    let res: Vec<f64> = base
        .iter()
        .zip(&cam)
        .map(|(b, c)| (pose.apply(b) - c).norm())
        .collect();
    let rms_m = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
    let max_m = res.iter().copied().fold(0.0, f64::max);
    Ok(HandEye {
        camera_from_base: pose,
        rms_m,
        max_m,
        num_poses: res.len(),
    })
}

impl HandEye {
    /// A camera-frame point in the arm's base frame.
    pub fn base_from_camera_point(&self, p_camera_m: &[f64; 3]) -> [f64; 3] {
        let v = self
            .camera_from_base
            .apply_inverse(&Vector3::from(*p_camera_m));
        [v.x, v.y, v.z]
    }

    /// The JSON text.
    pub fn to_json_string(&self) -> String {
        let (r, t) = (&self.camera_from_base.r, &self.camera_from_base.t);
        let file = HandEyeFile {
            format: FORMAT.into(),
            camera_from_base: std::array::from_fn(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)], t[i]]),
            rms_m: self.rms_m,
            max_m: self.max_m,
            num_poses: self.num_poses,
        };
        serde_json::to_string_pretty(&file).expect("plain numbers serialise")
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        origami_core::fsutil::write_atomic(path, self.to_json_string().as_bytes())?;
        Ok(())
    }

    /// Reads and checks a file (format tag, finite numbers, a proper rotation).
    pub fn read(path: &Path) -> Result<Self> {
        let bad = |msg: String| HwError::BadFile {
            path: path.to_path_buf(),
            msg,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let f: HandEyeFile =
            serde_json::from_str(&text).map_err(|e| bad(format!("invalid JSON: {e}")))?;
        if f.format != FORMAT {
            return Err(bad(format!(
                "format is {:?}, expected {FORMAT:?}",
                f.format
            )));
        }
        let m = &f.camera_from_base;
        if m.iter().flatten().any(|v| !v.is_finite())
            || !f.rms_m.is_finite()
            || !f.max_m.is_finite()
        {
            return Err(bad("camera_from_base has a non-finite entry".into()));
        }
        let r = Matrix3::from_fn(|i, j| m[i][j]);
        let ortho = (r.transpose() * r - Matrix3::identity()).norm();
        if ortho > 1e-6 || r.determinant() < 0.0 {
            return Err(bad(format!(
                "camera_from_base is not a rotation (|R^T R - I| = {ortho:.2e})"
            )));
        }
        Ok(Self {
            camera_from_base: Pose {
                r,
                t: Vector3::new(m[0][3], m[1][3], m[2][3]),
            },
            rms_m: f.rms_m,
            max_m: f.max_m,
            num_poses: f.num_poses,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use origami_core::arm::JOINTS;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn synthetic(
        n: usize,
        noise_m: f64,
        seed: u64,
    ) -> (Pose, Vec<[f64; NUM_JOINTS]>, Vec<[f64; 3]>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth = Pose {
            r: *Rotation3::new(Vector3::new(2.1, -0.4, 0.9)).matrix(),
            t: Vector3::new(0.12, -0.35, 0.8),
        };
        let arm = So101::new();
        let mut qs = Vec::new();
        let mut pts = Vec::new();
        for _ in 0..n {
            let q: [f64; NUM_JOINTS] =
                JOINTS.map(|j| rng.random_range(0.6 * j.lower_rad..0.6 * j.upper_rad));
            let p = truth.apply(&arm.tool_pose(&q).unwrap().translation.vector);
            // Gaussian-like noise from the sum of uniforms (Irwin-Hall, variance n/12 each).
            let mut e = || (0..12).map(|_| rng.random::<f64>() - 0.5).sum::<f64>() * noise_m;
            pts.push([p.x + e(), p.y + e(), p.z + e()]);
            qs.push(q);
        }
        (truth, qs, pts)
    }

    #[test]
    fn recovers_a_known_transform_under_noise() {
        let (truth, qs, pts) = synthetic(20, 0.002, 7);
        let he = solve(&qs, &pts).unwrap();
        let dr =
            Rotation3::from_matrix_unchecked(he.camera_from_base.r * truth.r.transpose()).angle();
        let dt = (he.camera_from_base.t - truth.t).norm();
        assert!(
            dr.to_degrees() < 1.0,
            "rotation off by {} deg",
            dr.to_degrees()
        );
        assert!(dt < 0.005, "translation off by {dt} m");
        // The residual is the noise's size: 2 mm per axis, less the 6 of the 60 degrees of
        // freedom the fitted pose absorbs, sqrt(3 * (54 / 60)) * 2 mm = 3.3 mm; one draw of
        // 54 squares spreads by about 10%, so within 30%.
        let want = (3.0f64 * 54.0 / 60.0).sqrt() * 0.002;
        assert!(
            (he.rms_m / want - 1.0).abs() < 0.3,
            "rms {}, {want} expected",
            he.rms_m
        );
        // Exact data: exact transform.
        let (truth, qs, pts) = synthetic(6, 0.0, 8);
        let he = solve(&qs, &pts).unwrap();
        assert!((he.camera_from_base.r - truth.r).norm() < 1e-9);
        assert!((he.camera_from_base.t - truth.t).norm() < 1e-9);
        let back = he.base_from_camera_point(&pts[0]);
        let fk = So101::new().tool_pose(&qs[0]).unwrap().translation.vector;
        assert!((Vector3::from(back) - fk).norm() < 1e-9);
    }

    #[test]
    fn file_round_trip_and_bad_files() {
        let (_t, qs, pts) = synthetic(8, 0.001, 9);
        let he = solve(&qs, &pts).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hand_eye.json");
        he.write(&path).unwrap();
        let back = HandEye::read(&path).unwrap();
        assert!((back.camera_from_base.r - he.camera_from_base.r).norm() < 1e-12);
        assert_eq!(back.num_poses, 8);
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("origami-hand-eye/1", "other/2");
        std::fs::write(&path, text).unwrap();
        assert!(
            HandEye::read(&path)
                .unwrap_err()
                .to_string()
                .contains("format")
        );
        let mut v: serde_json::Value = serde_json::from_str(&he.to_json_string()).unwrap();
        v["camera_from_base"][0][0] = serde_json::json!(2.0);
        std::fs::write(&path, v.to_string()).unwrap();
        assert!(
            HandEye::read(&path)
                .unwrap_err()
                .to_string()
                .contains("not a rotation")
        );
    }

    #[test]
    fn bad_input_is_refused() {
        let (_t, qs, mut pts) = synthetic(5, 0.0, 10);
        assert!(solve(&qs[..2], &pts[..2]).unwrap_err().is_bad_input());
        assert!(solve(&qs, &pts[..4]).unwrap_err().is_bad_input());
        pts[3][1] = f64::NAN;
        assert!(
            solve(&qs, &pts)
                .unwrap_err()
                .to_string()
                .contains("point 3")
        );
        // One pose repeated: the points coincide.
        let same = vec![qs[0]; 5];
        let p = vec![pts[0]; 5];
        assert!(
            solve(&same, &p)
                .unwrap_err()
                .to_string()
                .contains("collinear")
        );
    }
}
