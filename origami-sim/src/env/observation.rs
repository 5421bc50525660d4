//! What the policy sees of the object: the extension point for observation modes.
//!
//! The environment writes the arm's proprioception itself (joint positions, velocities, the
//! tool point) and asks an [`ObservationSource`] for the object part, at reset (with the scene
//! posed at the goal configuration, so a camera-based source can take its goal view) and after
//! every step. [`GtSource`] is the `gt` mode; a camera-and-estimator mode (`origami`,
//! `keypoints`) implements the same trait and is handed to [`SimEnv::with_source`](super::SimEnv::with_source).

use super::task::Episode;
use crate::object::ObjectSpec;
use crate::scene::Scene;
use origami_core::Result;
use origami_core::env::EnvRng;

/// Fills the object part of the observation vector.
pub trait ObservationSource: Send {
    /// The mode's name (`gt`, ...), as command lines spell it.
    fn name(&self) -> &str;

    /// Lower and upper bounds of the values [`observe`](Self::observe) writes, for `object`;
    /// their length is the number of values.
    fn bounds(&self, object: &ObjectSpec) -> (Vec<f32>, Vec<f32>);

    /// Starts an episode. The scene shows the goal configuration (arm at its home pose); the
    /// environment poses the start configuration after this returns. `rng` is the episode's
    /// generator, for sensor noise.
    fn reset(&mut self, scene: &mut Scene, episode: &Episode, rng: &mut EnvRng) -> Result<()>;

    /// Appends the object part of the observation for the scene's current state.
    fn observe(
        &mut self,
        scene: &Scene,
        episode: &Episode,
        rng: &mut EnvRng,
        out: &mut Vec<f32>,
    ) -> Result<()>;
}

/// Ground truth (`gt`): Δq = q_goal - q (the simulator's joint positions); when
/// `root_pose` is set, the root's planar pose displacement (x, y, yaw) from its target in the
/// world frame (off: the paper's observation); when `object_pose` is set, where the object is
/// ([`planar_pose_features`] of the root link's centre of mass and yaw).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GtSource {
    /// Append the root's planar displacement.
    pub root_pose: bool,
    /// Append the root's planar pose in the world (arm base) frame.
    pub object_pose: bool,
}

/// Number of values [`planar_pose_features`] writes.
pub const OBJECT_POSE_DIM: usize = 4;

/// Where an object lies for a policy that must reach it: `[x, y, cos yaw, sin yaw]` of a
/// point on the root link and of its heading in the world (arm base) frame, m. The heading
/// enters as a unit vector so that the wrap at +-pi is no discontinuity.
pub fn planar_pose_features(x_m: f64, y_m: f64, yaw_rad: f64) -> [f32; OBJECT_POSE_DIM] {
    [
        x_m as f32,
        y_m as f32,
        yaw_rad.cos() as f32,
        yaw_rad.sin() as f32,
    ]
}

/// Bounds of [`planar_pose_features`]: the table's extent and the unit circle.
pub fn object_pose_bounds() -> ([f32; OBJECT_POSE_DIM], [f32; OBJECT_POSE_DIM]) {
    let r = ROOT_DISPLACEMENT_BOUND_M;
    ([-r, -r, -1.0, -1.0], [r, r, 1.0, 1.0])
}

/// Yaw of `rotation` about the world's vertical axis: the heading of its x axis, rad.
pub fn yaw_of(rotation: &nalgebra::Matrix3<f64>) -> f64 {
    rotation[(1, 0)].atan2(rotation[(0, 0)])
}

/// Bound on the root's planar displacement, m (it stays on a table of this size).
pub const ROOT_DISPLACEMENT_BOUND_M: f32 = 1.0;

/// Bounds of Δq for `object` (the widest difference its limits allow), when `root_pose` of
/// the root displacement, and when `object_pose` of the object's pose: what every source
/// writes in these parts, in this order.
pub fn displacement_bounds(
    object: &ObjectSpec,
    root_pose: bool,
    object_pose: bool,
) -> (Vec<f32>, Vec<f32>) {
    let mut lo = Vec::new();
    let mut hi = Vec::new();
    for [a, b] in object.q_limits() {
        let w = (b - a) as f32;
        lo.push(-w);
        hi.push(w);
    }
    if root_pose {
        let pi = std::f32::consts::PI;
        let r = ROOT_DISPLACEMENT_BOUND_M;
        lo.extend([-r, -r, -pi]);
        hi.extend([r, r, pi]);
    }
    if object_pose {
        let (l, h) = object_pose_bounds();
        lo.extend(l);
        hi.extend(h);
    }
    (lo, hi)
}

impl ObservationSource for GtSource {
    fn name(&self) -> &str {
        "gt"
    }

    fn bounds(&self, object: &ObjectSpec) -> (Vec<f32>, Vec<f32>) {
        displacement_bounds(object, self.root_pose, self.object_pose)
    }

    fn reset(&mut self, _scene: &mut Scene, _episode: &Episode, _rng: &mut EnvRng) -> Result<()> {
        Ok(())
    }

    fn observe(
        &mut self,
        scene: &Scene,
        episode: &Episode,
        _rng: &mut EnvRng,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        let q = scene.object_configuration();
        out.extend(q.iter().zip(&episode.goal_q).map(|(q, g)| (g - q) as f32));
        if self.root_pose {
            let root = scene.object_link_pose(scene.object().root);
            out.extend(
                super::task::planar_displacement(&root, &episode.root_pose).map(|v| v as f32),
            );
        }
        if self.object_pose {
            let root = scene.object().root;
            let com = scene.object_link_com(root);
            let r = scene.object_link_pose(root).rotation.to_rotation_matrix();
            out.extend(planar_pose_features(com.x, com.y, yaw_of(r.matrix())));
        }
        Ok(())
    }
}
