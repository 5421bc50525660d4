//! Scene settings: physics rates, the table, the camera and domain randomisation. Plain data with
//! serde, so a run can store and load them as JSON ([`SceneConfig::load`]).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use origami_core::{Intrinsics, OrigamiError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Control period of the environment: 20 Hz (§IV-A; ManiSkill3's default for the SO-101).
pub const CONTROL_DT_S: f64 = 0.05;

/// Physics integration settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics steps per 20 Hz control step.
    pub substeps: usize,
    /// Physics steps of a quiet control step: the tool point at least
    /// [`quiet_distance_m`](Self::quiet_distance_m) from every object link's bounding box and
    /// every link at rest. Nothing can touch the object in such a step; 0 (the default) holds
    /// the object still and only moves the arm, which also stops resting contact from
    /// creeping (about 1 mm in 2 s for a resting knife at 2 physics steps per control step).
    /// Set it to `substeps` to always simulate in full.
    pub quiet_substeps: usize,
    /// Distance from the tool point to an object link's bounding box below which a step is
    /// not quiet, m (the tool moves at most 1 cm per step).
    pub quiet_distance_m: f64,
    /// Rapier velocity-solver iterations per physics step.
    pub solver_iterations: usize,
    /// Gravity along -z, m/s^2.
    pub gravity_m_s2: f64,
    /// A link moving faster than this is a blow-up, m/s.
    pub max_link_speed_m_s: f64,
    /// A link turning faster than this is a blow-up, rad/s.
    pub max_link_spin_rad_s: f64,
    /// A contact deeper than this is a blow-up, m.
    pub max_penetration_m: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            substeps: 10,
            quiet_substeps: 0,
            quiet_distance_m: 0.05,
            solver_iterations: 4,
            gravity_m_s2: 9.81,
            max_link_speed_m_s: 3.0,
            max_link_spin_rad_s: 60.0,
            max_penetration_m: 0.01,
        }
    }
}

impl PhysicsConfig {
    /// Physics step, s.
    pub fn dt_s(&self) -> f64 {
        CONTROL_DT_S / self.substeps as f64
    }
}

/// The table: a box whose top face is the plane z = 0, in front of the arm's base.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TableConfig {
    /// Centre of the top face in the world (z must be 0), m.
    pub top_center_m: [f64; 3],
    /// Half extents along x and y, m.
    pub half_size_m: [f64; 2],
    /// Friction coefficient of the top.
    pub friction: f64,
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            top_center_m: [0.25, 0.0, 0.0],
            half_size_m: [0.45, 0.5],
            friction: 0.4,
        }
    }
}

/// A pinhole RGB-D camera looking at the table; the pose in the OpenCV convention.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Optical centre in the world, m.
    pub eye_m: [f64; 3],
    /// A point on the optical axis, m.
    pub target_m: [f64; 3],
    /// World direction that shows as "up" in the image.
    pub up: [f64; 3],
    /// Intrinsics (256 x 256 px by default).
    pub intrinsics: Intrinsics,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            // In front of and above the workspace, looking back down at it at about 43 degrees
            // (the arm to the far side of the image, the objects in the middle). From higher
            // up (0.55, 0, 0.55), until 2026-12-18, the gripper above the knife's knob hid
            // every blade keypoint for much of a push: Δq̂ was off by more than 1 mm on 9.6%
            // of the knife-a expert's steps, 3.2% from here (PERCEPTION.md).
            eye_m: [0.65, 0.0, 0.40],
            target_m: [0.22, 0.0, 0.0],
            up: [-1.0, 0.0, 0.0],
            intrinsics: Intrinsics::default_256(),
        }
    }
}

impl CameraConfig {
    /// The camera frame in the world (camera to world): x right, y down, z along the view.
    pub fn world_from_camera(&self) -> Result<Isometry3<f64>> {
        let eye = Vector3::from(self.eye_m);
        let z = Vector3::from(self.target_m) - eye;
        let up = Vector3::from(self.up);
        let x = z.cross(&up);
        if !(z.norm() > 1e-9 && x.norm() > 1e-9 && eye.iter().all(|v| v.is_finite())) {
            return Err(OrigamiError::invalid(format!(
                "camera: eye {:?}, target {:?} and up {:?} do not define a view",
                self.eye_m, self.target_m, self.up
            )));
        }
        let z = z.normalize();
        let x = x.normalize();
        let y = z.cross(&x);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Ok(Isometry3::from_parts(
            Translation3::from(eye),
            UnitQuaternion::from_rotation_matrix(&rot),
        ))
    }
}

/// A range to draw a multiplicative or additive perturbation from, uniformly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Range {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Range {
    /// The range [lo, hi].
    pub const fn new(lo: f64, hi: f64) -> Self {
        Self { lo, hi }
    }

    /// The range that changes nothing for a factor.
    pub const ONE: Range = Range::new(1.0, 1.0);
    /// The range that changes nothing for an offset.
    pub const ZERO: Range = Range::new(0.0, 0.0);

    fn validate(&self, name: &str) -> Result<()> {
        if self.lo.is_finite() && self.hi.is_finite() && self.lo <= self.hi {
            Ok(())
        } else {
            Err(OrigamiError::invalid(format!(
                "randomisation {name}: range [{}, {}]",
                self.lo, self.hi
            )))
        }
    }
}

/// Domain randomisation, off by default (every range neutral). Physics and camera entries are
/// drawn at every reset from the episode's generator; the sensor entries (pixel and depth noise,
/// tracker drift and dropout) are carried for the simulated camera and tracker to apply.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Randomisation {
    /// Factor on every friction coefficient (table, object, joints).
    pub friction_scale: Range,
    /// Factor on every object link's mass.
    pub mass_scale: Range,
    /// Added joint damping, N m s/rad or N s/m.
    pub joint_damping: Range,
    /// Offset of the camera eye along each world axis, m.
    pub camera_eye_offset_m: Range,
    /// Offset of the camera target along each world axis, m.
    pub camera_target_offset_m: Range,
    /// Factor on the focal lengths.
    pub focal_scale: Range,
    /// Offset of the principal point along u and v, pixels.
    pub principal_offset_px: Range,
    /// Standard deviation of the pixel jitter of tracked points, pixels.
    pub pixel_noise_px: f64,
    /// Standard deviation of the depth noise, m.
    pub depth_noise_m: f64,
    /// Tracker drift: standard deviation of a point's random-walk step per frame, pixels.
    pub tracker_drift_px: f64,
    /// Probability that a visible point is reported invisible in a frame.
    pub tracker_dropout: f64,
}

impl Default for Randomisation {
    fn default() -> Self {
        Self {
            friction_scale: Range::ONE,
            mass_scale: Range::ONE,
            joint_damping: Range::ZERO,
            camera_eye_offset_m: Range::ZERO,
            camera_target_offset_m: Range::ZERO,
            focal_scale: Range::ONE,
            principal_offset_px: Range::ZERO,
            pixel_noise_px: 0.0,
            depth_noise_m: 0.0,
            tracker_drift_px: 0.0,
            tracker_dropout: 0.0,
        }
    }
}

impl Randomisation {
    /// A moderate setting for sim-to-real training: +-30% friction, +-20% mass, up to 2 cm of
    /// camera offset, +-3% focal length, 0.5 px jitter, 2 mm depth noise, 2% dropout.
    pub fn moderate() -> Self {
        Self {
            friction_scale: Range::new(0.7, 1.3),
            mass_scale: Range::new(0.8, 1.2),
            joint_damping: Range::new(0.0, 1e-3),
            camera_eye_offset_m: Range::new(-0.02, 0.02),
            camera_target_offset_m: Range::new(-0.01, 0.01),
            focal_scale: Range::new(0.97, 1.03),
            principal_offset_px: Range::new(-2.0, 2.0),
            pixel_noise_px: 0.5,
            depth_noise_m: 0.002,
            tracker_drift_px: 0.05,
            tracker_dropout: 0.02,
        }
    }

    fn validate(&self) -> Result<()> {
        self.friction_scale.validate("friction_scale")?;
        self.mass_scale.validate("mass_scale")?;
        self.joint_damping.validate("joint_damping")?;
        self.camera_eye_offset_m.validate("camera_eye_offset_m")?;
        self.camera_target_offset_m
            .validate("camera_target_offset_m")?;
        self.focal_scale.validate("focal_scale")?;
        self.principal_offset_px.validate("principal_offset_px")?;
        if self.friction_scale.lo < 0.0 || self.mass_scale.lo <= 0.0 || self.joint_damping.lo < 0.0
        {
            return Err(OrigamiError::invalid(
                "randomisation: friction and mass factors and damping must be positive",
            ));
        }
        if self.focal_scale.lo <= 0.0 {
            return Err(OrigamiError::invalid(
                "randomisation: focal_scale must be positive",
            ));
        }
        for (name, v) in [
            ("pixel_noise_px", self.pixel_noise_px),
            ("depth_noise_m", self.depth_noise_m),
            ("tracker_drift_px", self.tracker_drift_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(OrigamiError::invalid(format!("randomisation {name} = {v}")));
            }
        }
        // 1 would hide every keypoint of every frame: a demonstration with nothing in it.
        if !(0.0..1.0).contains(&self.tracker_dropout) {
            return Err(OrigamiError::invalid(format!(
                "randomisation tracker_dropout = {} (0 to below 1; 1 hides every keypoint)",
                self.tracker_dropout
            )));
        }
        Ok(())
    }
}

/// Everything about the world but the object and the task.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Physics rates and blow-up bounds.
    pub physics: PhysicsConfig,
    /// The table.
    pub table: TableConfig,
    /// The camera.
    pub camera: CameraConfig,
    /// Domain randomisation (off by default).
    pub randomisation: Randomisation,
}

impl SceneConfig {
    /// Checks every number.
    pub fn validate(&self) -> Result<()> {
        let p = &self.physics;
        if !(1..=200).contains(&p.substeps)
            || p.quiet_substeps > p.substeps
            || !(1..=50).contains(&p.solver_iterations)
        {
            return Err(OrigamiError::invalid(format!(
                "physics: substeps {} (1..=200), quiet_substeps {} (0..=substeps), \
                 solver_iterations {} (1..=50)",
                p.substeps, p.quiet_substeps, p.solver_iterations
            )));
        }
        for (name, v) in [
            ("gravity_m_s2", p.gravity_m_s2),
            ("max_link_speed_m_s", p.max_link_speed_m_s),
            ("max_link_spin_rad_s", p.max_link_spin_rad_s),
            ("max_penetration_m", p.max_penetration_m),
            ("quiet_distance_m", p.quiet_distance_m),
            ("table friction", self.table.friction),
            ("table half_size x", self.table.half_size_m[0]),
            ("table half_size y", self.table.half_size_m[1]),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(OrigamiError::invalid(format!("scene config: {name} = {v}")));
            }
        }
        if self.table.top_center_m[2] != 0.0 {
            return Err(OrigamiError::invalid(
                "scene config: the table's top must be the plane z = 0",
            ));
        }
        self.camera.intrinsics.validate()?;
        self.camera.world_from_camera()?;
        self.randomisation.validate()
    }

    /// Reads a JSON scene config; every missing key takes its default. Errors name the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = origami_core::fsutil::read_input_text(path)?;
        let cfg: Self = serde_json::from_str(&text)
            .map_err(|e| OrigamiError::bad_file(path, None, format!("not a scene config: {e}")))?;
        cfg.validate()
            .map_err(|e| OrigamiError::bad_file(path, None, e.to_string()))?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_looks_at_its_target_with_opencv_axes() {
        let cam = CameraConfig::default();
        let pose = cam.world_from_camera().unwrap();
        let target = nalgebra::Point3::from(cam.target_m);
        let in_cam = pose.inverse() * target;
        // On the optical axis, in front.
        assert!(in_cam.x.abs() < 1e-12 && in_cam.y.abs() < 1e-12 && in_cam.z > 0.0);
        // World "up" shows as image up (-y in the camera frame).
        let up_cam = pose.rotation.inverse() * Vector3::from(cam.up);
        assert!(up_cam.y < 0.0, "{up_cam}");
        assert!((pose.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_config_files_name_the_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("scene.json");
        std::fs::write(&p, r#"{"physics": {"substepz": 3}}"#).unwrap();
        let msg = SceneConfig::load(&p).unwrap_err().to_string();
        assert!(
            msg.contains("scene.json") && msg.contains("substepz"),
            "{msg}"
        );
        std::fs::write(&p, r#"{"physics": {"substeps": 0}}"#).unwrap();
        let msg = SceneConfig::load(&p).unwrap_err().to_string();
        assert!(
            msg.contains("scene.json") && msg.contains("substeps 0"),
            "{msg}"
        );
        std::fs::write(&p, r#"{"physics": {"substeps": 8}}"#).unwrap();
        assert_eq!(SceneConfig::load(&p).unwrap().physics.substeps, 8);
    }
}
