//! The policy interface of the SO-101 manipulation tasks, shared by the simulator
//! (origami-sim's `SimEnv` and its camera observation modes) and the real arm (the `deploy`
//! binary), so that a policy sees the same vector and its action means the same motion in both.
//!
//! Observation layout: arm joint positions (6, rad), joint velocities (6, rad/s), the tool
//! point (3, m, arm base frame), then the object part: for the `origami` mode Δq̂ = q̂_goal - q̂
//! (one value per model joint, from [`DeltaQ`]) and, when switched on, the root link's planar
//! displacement (dx, dy, dyaw) toward its goal pose ([`RootDisplacement`]), and, when switched
//! on, where the object is: the root's planar pose `[x, y, cos yaw, sin yaw]` in the arm base
//! frame ([`ObjectPose`], [`planar_pose_features`]) followed by the joint positions (q̂ from
//! [`DeltaQ::held_q`] in the camera modes, in the model's coordinates; the true q in `gt`),
//! because where the links to push lie follows from the root's pose only with q (Δq alone
//! does not say where a blade's knob or a ruler's second segment is). Every value is clipped
//! into the observation space's bounds ([`clip_observation`]).
//!
//! Action: a in [-1, 1]^3, the tool point's displacement over one control step in units of
//! [`ToolControl::max_step_m`], kept inside a box and off the base's axis
//! ([`ToolControl::target`]); origami-core's IK turns it into joint goals.

use crate::arm::{JOINTS, NUM_JOINTS};
use crate::error::Result;
use crate::estimator::OnlineEstimator;
use crate::estimator::online::PointMemo;
use crate::estimator::rigid::kabsch;
use crate::model::KinematicModel;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};

/// Values of the arm part of the observation: positions, velocities, tool point.
pub const ARM_OBS_LEN: usize = 2 * NUM_JOINTS + 3;

/// Bound on the root's planar displacement, m (it stays on a table of this size).
pub const ROOT_DISPLACEMENT_BOUND_M: f32 = 1.0;

/// Bounds of the arm part for a tool kept in `workspace_m` ([lo, hi] corners, m): the joint
/// limits, 1.05 x the joint speed limits, the box widened by 1 cm.
pub fn arm_bounds(workspace_m: &[[f64; 3]; 2]) -> (Vec<f32>, Vec<f32>) {
    let mut low: Vec<f32> = JOINTS.iter().map(|j| j.lower_rad as f32).collect();
    let mut high: Vec<f32> = JOINTS.iter().map(|j| j.upper_rad as f32).collect();
    let vmax: Vec<f32> = JOINTS
        .iter()
        .map(|j| j.max_velocity_rad_s as f32 * 1.05)
        .collect();
    low.extend(vmax.iter().map(|v| -v));
    high.extend(&vmax);
    low.extend(workspace_m[0].iter().map(|v| *v as f32 - 0.01));
    high.extend(workspace_m[1].iter().map(|v| *v as f32 + 0.01));
    (low, high)
}

/// Bounds of Δq for joints with limits `q_limits` (the widest difference they allow), when
/// `root_pose` of the root displacement, and when `object_pose` of the object's pose and its
/// joint positions (the limits widened by their width on both sides, which also holds a
/// model's q̂, measured from its reference configuration inside the limits): what every
/// source writes in these parts, in this order.
pub fn displacement_bounds(
    q_limits: &[[f64; 2]],
    root_pose: bool,
    object_pose: bool,
) -> (Vec<f32>, Vec<f32>) {
    let mut lo = Vec::new();
    let mut hi = Vec::new();
    for [a, b] in q_limits {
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
        for [a, b] in q_limits {
            let w = b - a;
            lo.push((a - w) as f32);
            hi.push((b + w) as f32);
        }
    }
    (lo, hi)
}

/// Values of the object part for `num_joints` joints: Δq, then 3 with the root
/// displacement, then [`OBJECT_POSE_DIM`] + `num_joints` with the object's pose (its planar
/// pose and q).
pub fn object_part_len(num_joints: usize, root_pose: bool, object_pose: bool) -> usize {
    num_joints
        + if root_pose { 3 } else { 0 }
        + if object_pose {
            OBJECT_POSE_DIM + num_joints
        } else {
            0
        }
}

/// Number of values [`planar_pose_features`] writes.
pub const OBJECT_POSE_DIM: usize = 4;

/// Where an object lies for a policy that must reach it: `[x, y, cos yaw, sin yaw]` of a
/// point on the root link and of its heading in the arm base frame, m. The heading enters as
/// a unit vector so that the wrap at +-pi is no discontinuity.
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

/// Yaw of `rotation` about the base's vertical axis: the heading of its x axis, rad.
pub fn yaw_of(rotation: &Matrix3<f64>) -> f64 {
    rotation[(1, 0)].atan2(rotation[(0, 0)])
}

/// Where the object (or one of its links, [`Self::for_link`]) is, from its keypoints: the
/// motion (in the base frame) that carries the root's keypoints from the model's reference
/// frame to where they are seen now, a Kabsch fit over the root keypoints visible, applied to
/// their reference centroid, and that motion's yaw
/// (so the heading is relative to the demonstration's, a constant per object). With fewer
/// than 3 usable keypoints the last pose is held (zeros before any).
#[derive(Clone, Debug)]
pub struct ObjectPose {
    members: Vec<(usize, Vector3<f64>)>,
    centroid: Vector3<f64>,
    held: [f32; OBJECT_POSE_DIM],
    fitted: bool,
    xs: Vec<Vector3<f64>>,
    ys: Vec<Vector3<f64>>,
    /// The frame `held` was computed from (each member's point bits and visibility, and the
    /// camera): a root lying still is not fitted again.
    last_frame: PointMemo,
    last_camera: Option<Isometry3<f64>>,
}

impl ObjectPose {
    /// For the root link of `model`; fails when fewer than 3 of its keypoints have a
    /// reference position.
    pub fn new(model: &KinematicModel) -> Result<Self> {
        Self::for_link(model, model.root)
    }

    /// For link `link` of `model` (its keypoints' reference centroid and heading); fails
    /// when fewer than 3 of its keypoints have a reference position.
    pub fn for_link(model: &KinematicModel, link: usize) -> Result<Self> {
        let label = link as i64;
        let members: Vec<(usize, Vector3<f64>)> = (0..model.labels.len())
            .filter(|&i| model.labels[i] == label)
            .filter_map(|i| {
                model
                    .reference_points
                    .get(i)
                    .copied()
                    .flatten()
                    .map(|r| (i, Vector3::from(r)))
            })
            .collect();
        if members.len() < 3 {
            return Err(crate::OrigamiError::invalid(format!(
                "model: {} keypoints of link {link} with a reference position, 3 are needed \
                 to locate it",
                members.len()
            )));
        }
        let centroid = members.iter().map(|(_, r)| r).sum::<Vector3<f64>>() / members.len() as f64;
        Ok(Self {
            xs: Vec::with_capacity(members.len()),
            ys: Vec::with_capacity(members.len()),
            last_frame: PointMemo::new(members.len()),
            last_camera: None,
            members,
            centroid,
            held: [0.0; OBJECT_POSE_DIM],
            fitted: false,
        })
    }

    /// Whether a pose has been fitted since construction or the last [`Self::reset`] (before
    /// that [`Self::compute`] holds zeros, which locate nothing).
    pub fn fitted(&self) -> bool {
        self.fitted
    }

    /// Forgets the held pose (a new episode).
    pub fn reset(&mut self) {
        self.held = [0.0; OBJECT_POSE_DIM];
        self.fitted = false;
        self.last_camera = None;
    }

    /// The pose for this frame's keypoints (camera frame), in the frame `base_from_camera`
    /// maps camera points to.
    pub fn compute(
        &mut self,
        points: &[[f64; 3]],
        visible: &[bool],
        base_from_camera: &Isometry3<f64>,
    ) -> [f32; OBJECT_POSE_DIM] {
        let mut same = self.last_camera.as_ref() == Some(base_from_camera);
        for (k, (i, _)) in self.members.iter().enumerate() {
            same &= !self.last_frame.changed(k, &points[*i], visible[*i]);
        }
        if same {
            return self.held;
        }
        self.last_camera = Some(*base_from_camera);
        self.xs.clear();
        self.ys.clear();
        for (i, r) in &self.members {
            if visible[*i] {
                self.xs.push(*r);
                self.ys.push(Vector3::from(points[*i]));
            }
        }
        if let Some(p) = (self.xs.len() >= 3)
            .then(|| kabsch(&self.xs, &self.ys))
            .flatten()
        {
            let w = base_from_camera;
            let wr: Matrix3<f64> = *w.rotation.to_rotation_matrix().matrix();
            let r = wr * p.r * wr.transpose();
            let c = w * Point3::from(p.apply(&self.centroid));
            self.held = planar_pose_features(c.x, c.y, yaw_of(&r));
            self.fitted = true;
        }
        self.held
    }
}

/// Appends the arm part: joint positions (rad), velocities (rad/s) and the tool point (m).
pub fn push_arm(
    q_rad: &[f64; NUM_JOINTS],
    qvel_rad_s: &[f64; NUM_JOINTS],
    tool_m: &Vector3<f64>,
    out: &mut Vec<f32>,
) {
    out.extend(q_rad.iter().map(|v| *v as f32));
    out.extend(qvel_rad_s.iter().map(|v| *v as f32));
    out.extend(tool_m.iter().map(|v| *v as f32));
}

/// Clips every value into `[lo, hi]` (NaN becomes 0): the bounds are the space's contract.
pub fn clip_observation(out: &mut [f32], lo: &[f32], hi: &[f32]) {
    for ((v, lo), hi) in out.iter_mut().zip(lo).zip(hi) {
        *v = if v.is_nan() { 0.0 } else { v.clamp(*lo, *hi) };
    }
}

/// Δq̂ of the `origami` mode: the online estimate of each joint on this frame's keypoints
/// against the goal's, where a joint that cannot be estimated now (or was not in the goal
/// view) keeps its last estimate.
pub struct DeltaQ {
    estimator: OnlineEstimator,
    goal_q: Vec<f64>,
    goal_valid: Vec<bool>,
    q: Vec<f64>,
    valid: Vec<bool>,
    held_q: Vec<f64>,
    invalid_joint_frames: usize,
}

impl DeltaQ {
    /// For `model`; the goal is q = 0 (the model's reference frame) until [`Self::set_goal`].
    pub fn new(model: &KinematicModel) -> Result<Self> {
        let estimator = OnlineEstimator::new(model)?;
        let j = estimator.num_joints();
        Ok(Self {
            estimator,
            goal_q: vec![0.0; j],
            goal_valid: vec![false; j],
            q: vec![0.0; j],
            valid: vec![false; j],
            held_q: vec![0.0; j],
            invalid_joint_frames: 0,
        })
    }

    /// Number of joints.
    pub fn num_joints(&self) -> usize {
        self.goal_q.len()
    }

    /// Takes the goal from the keypoints of a goal view (a joint it cannot estimate gets goal
    /// 0 and never counts as valid); the held estimates start at the goal.
    pub fn set_goal(&mut self, points: &[[f64; 3]], visible: &[bool]) -> Result<()> {
        self.estimator
            .estimate(points, visible, &mut self.goal_q, &mut self.goal_valid)?;
        for k in 0..self.goal_q.len() {
            if !self.goal_valid[k] {
                self.goal_q[k] = 0.0;
            }
        }
        self.held_q.copy_from_slice(&self.goal_q);
        Ok(())
    }

    /// Sets the goal q directly (every joint valid); the held estimates start at it.
    pub fn set_goal_q(&mut self, goal_q: &[f64]) -> Result<()> {
        if goal_q.len() != self.goal_q.len() || goal_q.iter().any(|v| !v.is_finite()) {
            return Err(crate::OrigamiError::invalid(format!(
                "goal q needs {} finite values, got {goal_q:?}",
                self.goal_q.len()
            )));
        }
        self.goal_q.copy_from_slice(goal_q);
        self.goal_valid.fill(true);
        self.held_q.copy_from_slice(goal_q);
        Ok(())
    }

    /// Estimates this frame and appends Δq̂ = q̂_goal - q̂ (held where not estimable).
    pub fn push(
        &mut self,
        points: &[[f64; 3]],
        visible: &[bool],
        out: &mut Vec<f32>,
    ) -> Result<()> {
        self.estimator
            .estimate(points, visible, &mut self.q, &mut self.valid)?;
        for k in 0..self.q.len() {
            if self.valid[k] && self.goal_valid[k] {
                self.held_q[k] = self.q[k];
            } else {
                self.invalid_joint_frames += 1;
            }
            out.push((self.goal_q[k] - self.held_q[k]) as f32);
        }
        Ok(())
    }

    /// The goal q̂.
    pub fn goal_q(&self) -> &[f64] {
        &self.goal_q
    }

    /// Which goal joints were estimated.
    pub fn goal_valid(&self) -> &[bool] {
        &self.goal_valid
    }

    /// The q̂ in use after the last [`Self::push`] (held values included).
    pub fn held_q(&self) -> &[f64] {
        &self.held_q
    }

    /// Appends [`Self::held_q`], the joint positions of the object-pose part.
    pub fn push_q(&self, out: &mut Vec<f32>) {
        out.extend(self.held_q.iter().map(|&q| q as f32));
    }

    /// Which joints the last frame estimated.
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// Joint estimates that could not be made (and were held) so far.
    pub fn invalid_joint_frames(&self) -> usize {
        self.invalid_joint_frames
    }
}

/// The root link's planar displacement toward its goal pose: a Kabsch fit of the root
/// keypoints seen now onto their goal positions, mapped to the base (world) frame.
#[derive(Clone, Debug)]
pub struct RootDisplacement {
    members: Vec<usize>,
    xs: Vec<Vector3<f64>>,
    ys: Vec<Vector3<f64>>,
}

impl RootDisplacement {
    /// For the root link of `model`.
    pub fn new(model: &KinematicModel) -> Self {
        let root = model.root as i64;
        let members: Vec<usize> = (0..model.labels.len())
            .filter(|&i| model.labels[i] == root)
            .collect();
        Self {
            xs: Vec::with_capacity(members.len()),
            ys: Vec::with_capacity(members.len()),
            members,
        }
    }

    /// (dx, dy, dyaw) in the frame `world_from_camera` maps camera points to; zeros with
    /// fewer than 3 root keypoints seen in both views.
    pub fn compute(
        &mut self,
        points: &[[f64; 3]],
        visible: &[bool],
        goal_points: &[[f64; 3]],
        goal_visible: &[bool],
        world_from_camera: &Isometry3<f64>,
    ) -> [f64; 3] {
        self.xs.clear();
        self.ys.clear();
        for &i in &self.members {
            if visible[i] && goal_visible[i] {
                self.xs.push(Vector3::from(points[i]));
                self.ys.push(Vector3::from(goal_points[i]));
            }
        }
        let Some(p) = (self.xs.len() >= 3)
            .then(|| kabsch(&self.xs, &self.ys))
            .flatten()
        else {
            return [0.0; 3];
        };
        let w = world_from_camera;
        let wr: Matrix3<f64> = *w.rotation.to_rotation_matrix().matrix();
        // The motion current -> goal in the world: W P W^-1.
        let r = wr * p.r * wr.transpose();
        let centroid = self.xs.iter().sum::<Vector3<f64>>() / self.xs.len() as f64;
        let c_world = w * Point3::from(centroid);
        let moved = w * Point3::from(p.apply(&centroid));
        let d = moved - c_world;
        [d.x, d.y, yaw_of(&r)]
    }
}

/// End-effector delta control: where one action sends the tool point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolControl {
    /// Largest tool displacement per axis and control step, m.
    pub max_step_m: f64,
    /// Lowest tool-point height, m.
    pub tool_z_min_m: f64,
    /// Box the tool point is kept in, m (z_lo raised to `tool_z_min_m`).
    pub workspace_m: [[f64; 3]; 2],
    /// The tool point keeps at least this far from the base's vertical axis, m.
    pub min_tool_radius_m: f64,
}

impl ToolControl {
    /// The tool target for the tool at `p` and a clipped action `a` (3 values in [-1, 1]).
    pub fn target(&self, p: &Vector3<f64>, action: &[f32]) -> Vector3<f64> {
        let mut lo = Vector3::from(self.workspace_m[0]);
        let hi = Vector3::from(self.workspace_m[1]);
        lo.z = lo.z.max(self.tool_z_min_m);
        let mut want = Vector3::zeros();
        for k in 0..3 {
            want[k] = (p[k] + action[k] as f64 * self.max_step_m).clamp(lo[k], hi[k].max(lo[k]));
        }
        let r = want.x.hypot(want.y);
        if r < self.min_tool_radius_m {
            let (ux, uy) = if r > 1e-9 {
                (want.x / r, want.y / r)
            } else {
                (1.0, 0.0)
            };
            want.x = ux * self.min_tool_radius_m;
            want.y = uy * self.min_tool_radius_m;
        }
        want
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arm_part_layout_and_clipping() {
        let q = [0.1, -0.2, 0.3, 1.5, 0.0, 0.4];
        let v = [1.0, 0.0, -1.0, 0.0, 100.0, 0.0];
        let mut out = Vec::new();
        push_arm(&q, &v, &Vector3::new(0.2, 0.0, 0.08), &mut out);
        assert_eq!(out.len(), ARM_OBS_LEN);
        assert_eq!(out[3], 1.5);
        assert_eq!(out[12], 0.2);
        let (lo, hi) = arm_bounds(&[[-0.1, -0.36, 0.0], [0.4, 0.36, 0.25]]);
        clip_observation(&mut out, &lo, &hi);
        // 100 rad/s is beyond every joint's speed: clipped to 1.05 x its limit.
        let vmax = JOINTS[4].max_velocity_rad_s as f32 * 1.05;
        assert_eq!(out[10], vmax);
        assert_eq!(hi[14], 0.26);
    }

    #[test]
    fn the_object_part_length_is_what_its_bounds_describe() {
        // object_part_len (deploy reads a policy's layout from its width) and the bounds every
        // source writes must agree for every switch.
        for nj in 1..4 {
            let limits = vec![[-0.5, 0.5]; nj];
            for root in [false, true] {
                for pose in [false, true] {
                    let (lo, hi) = displacement_bounds(&limits, root, pose);
                    assert_eq!(lo.len(), object_part_len(nj, root, pose));
                    assert_eq!(hi.len(), lo.len());
                }
            }
        }
    }

    #[test]
    fn object_pose_is_the_motion_of_the_reference_root_and_holds_when_unseen() {
        use crate::model::KinematicModel;
        // Root keypoints at the corners of a 4 x 2 cm plate (camera frame), one other link.
        let refs = [
            [0.0, 0.0, 0.5],
            [0.04, 0.0, 0.5],
            [0.0, 0.02, 0.5],
            [0.04, 0.02, 0.5],
        ];
        let mut model: KinematicModel = serde_json::from_value(serde_json::json!({
            "format": "origami-model/1", "num_keypoints": 5, "labels": [0, 0, 0, 0, 1],
            "root": 0, "links": [], "joints": [], "reference_frame": 0,
            "reference_points": [refs[0], refs[1], refs[2], refs[3], [0.1, 0.1, 0.5]],
        }))
        .unwrap();
        let mut pose = ObjectPose::new(&model).unwrap();
        // Camera looking straight down from 0.5 m: camera x = base x, camera y = -base y.
        let cam = Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 0.5),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        // The plate turned by 30 degrees about the base's z and moved: in the camera frame
        // that is a turn of -30 degrees about the camera's z.
        let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), -30f64.to_radians());
        let shift = Vector3::new(0.1, -0.05, 0.0);
        let mut seen: Vec<[f64; 3]> = refs
            .iter()
            .map(|r| (turn * Vector3::from(*r) + shift).into())
            .collect();
        seen.push([f64::NAN; 3]);
        let vis = [true, true, true, true, false];
        let f = pose.compute(&seen, &vis, &cam);
        let c = Vector3::new(0.02, 0.01, 0.5);
        let want = cam * Point3::from(turn * c + shift);
        assert!((f[0] as f64 - want.x).abs() < 1e-6 && (f[1] as f64 - want.y).abs() < 1e-6);
        let yaw = (f[3] as f64).atan2(f[2] as f64);
        assert!((yaw - 30f64.to_radians()).abs() < 1e-6, "{yaw}");
        // The same frame again, a moved root, and back: each as a fresh fit gives it.
        assert_eq!(pose.compute(&seen, &vis, &cam), f);
        let moved: Vec<[f64; 3]> = seen.iter().map(|p| [p[0] + 0.01, p[1], p[2]]).collect();
        let fm = pose.compute(&moved, &vis, &cam);
        assert_ne!(fm, f);
        let mut fresh = ObjectPose::new(&model).unwrap();
        assert_eq!(fm, fresh.compute(&moved, &vis, &cam));
        assert_eq!(pose.compute(&seen, &vis, &cam), f);
        // Two root keypoints seen: the last pose is held.
        let held = pose.compute(&seen, &[true, true, false, false, false], &cam);
        assert_eq!(held, f);
        assert!(pose.fitted());
        pose.reset();
        assert!(!pose.fitted());
        assert_eq!(pose.compute(&seen, &[false; 5], &cam), [0.0; 4]);
        assert!(!pose.fitted());
        // Link 1 by its own keypoints: it has one, fewer than the 3 a fit needs.
        let e = ObjectPose::for_link(&model, 1).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("link 1"), "{e}");
        model.labels = vec![0, 0, 1, 1, 1];
        assert!(ObjectPose::new(&model).unwrap_err().is_bad_input());
        assert!(ObjectPose::for_link(&model, 1).is_ok());
    }

    #[test]
    fn tool_target_keeps_the_box_and_the_radius() {
        let c = ToolControl {
            max_step_m: 0.01,
            tool_z_min_m: 0.003,
            workspace_m: [[-0.1, -0.36, 0.0], [0.4, 0.36, 0.25]],
            min_tool_radius_m: 0.09,
        };
        let t = c.target(&Vector3::new(0.2, 0.0, 0.004), &[1.0, -0.5, -1.0]);
        assert!(
            (t - Vector3::new(0.21, -0.005, 0.003)).norm() < 1e-12,
            "{t}"
        );
        let t = c.target(&Vector3::new(0.05, 0.0, 0.1), &[0.0, 0.0, 0.0]);
        assert!((t.x - 0.09).abs() < 1e-12 && t.y == 0.0, "{t}");
    }
}
