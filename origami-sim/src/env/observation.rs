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

    /// The values at the start of this source's part that are the goal as a displacement
    /// from the state now, which goal relabelling rewrites: Δq = q_goal - q (in the source's
    /// own estimate of q), and with the root's displacement its (dx, dy, dyaw) after it; None
    /// (the default) when the part carries the goal otherwise, or something else that
    /// depends on it.
    fn goal_displacement(&self, _object: &ObjectSpec) -> Option<GoalDisplacement> {
        None
    }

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
/// ([`planar_pose_features`] of the root link's centre of mass and heading); when `links` is
/// set, every link relative to the fingertip ([`link_features`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GtSource {
    /// Append the root's planar displacement.
    pub root_pose: bool,
    /// Append the root's planar pose in the world (arm base) frame.
    pub object_pose: bool,
    /// Append every link's place relative to the fingertip ([`link_features`]).
    pub links: bool,
}

/// Where every link of the object lies relative to the fingertip, ours
/// (`EnvConfig::link_obs`): per link, its centre of mass minus the tool point (x, y, m, base
/// frame) and its heading as (cos, sin) ([`planar_pose_features`], OBJECT_POSE_DIM values
/// a link). What to push, and from where, is then a difference the
/// policy reads instead of the object's forward kinematics it would have to learn from q.
/// Independent of the goal, so hindsight relabelling leaves it as it is.
pub fn link_features(scene: &Scene, out: &mut Vec<f32>) {
    let tool = scene.tool_pose().translation.vector;
    for l in 0..scene.object().links.len() {
        let com = scene.object_link_com(l);
        let r = scene.object_link_pose(l).rotation.to_rotation_matrix();
        out.extend(planar_pose_features(
            com.x - tool.x,
            com.y - tool.y,
            yaw_of(r.matrix()),
        ));
    }
}

/// Bounds of [`link_features`] for `num_links` links: [`object_pose_bounds`]' for each
/// (offsets within the table's extent).
pub fn link_feature_bounds(num_links: usize) -> (Vec<f32>, Vec<f32>) {
    let (lo, hi) = object_pose_bounds();
    (lo.repeat(num_links), hi.repeat(num_links))
}

pub use origami_core::env::so101::{
    OBJECT_POSE_DIM, ROOT_DISPLACEMENT_BOUND_M, object_pose_bounds, planar_pose_features, yaw_of,
};

/// Where an observation part carries its goal as a displacement from the state now
/// ([`ObservationSource::goal_displacement`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GoalDisplacement {
    /// Values, from the start of the part.
    pub len: usize,
    /// Offsets among them that are angles, rad, wrapped into (-pi, pi].
    pub angles: Vec<usize>,
}

impl GoalDisplacement {
    /// Δq of `dof` joints, then with `root_pose` the root's (dx, dy, dyaw).
    pub fn new(dof: usize, root_pose: bool) -> Self {
        if root_pose {
            Self {
                len: dof + 3,
                angles: vec![dof + 2],
            }
        } else {
            Self {
                len: dof,
                angles: Vec::new(),
            }
        }
    }
}

/// Bounds of Δq for `object` (the widest difference its limits allow), when `root_pose` of
/// the root displacement, and when `object_pose` of the object's pose: what every source
/// writes in these parts (origami-core's
/// [`so101::displacement_bounds`](origami_core::env::so101::displacement_bounds), shared with
/// the real arm's deploy loop).
pub fn displacement_bounds(
    object: &ObjectSpec,
    root_pose: bool,
    object_pose: bool,
) -> (Vec<f32>, Vec<f32>) {
    origami_core::env::so101::displacement_bounds(&object.q_limits(), root_pose, object_pose)
}

impl ObservationSource for GtSource {
    fn name(&self) -> &str {
        "gt"
    }

    fn bounds(&self, object: &ObjectSpec) -> (Vec<f32>, Vec<f32>) {
        let (mut lo, mut hi) = displacement_bounds(object, self.root_pose, self.object_pose);
        if self.links {
            let (l, h) = link_feature_bounds(object.links.len());
            lo.extend(l);
            hi.extend(h);
        }
        (lo, hi)
    }

    fn goal_displacement(&self, object: &ObjectSpec) -> Option<GoalDisplacement> {
        // The root's displacement target - pose (base frame, yaw wrapped) is a difference
        // of states like Δq: relabelled as the root's motion between the two steps.
        Some(GoalDisplacement::new(object.dof(), self.root_pose))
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
            out.extend(q.iter().map(|&v| v as f32));
        }
        if self.links {
            link_features(scene, out);
        }
        Ok(())
    }
}
