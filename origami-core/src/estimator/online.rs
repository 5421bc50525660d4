//! Online joint-position estimation (§III-F, Eq. 9-10): q of one frame from its keypoints.
//!
//! A parent link's pose relative to its reference shape is a Kabsch solve over its visible
//! keypoints (with one trimmed refit that drops mistracked points). A revolute q is by default
//! a one-parameter fit of the child's points about the model's fixed axis
//! ([`OnlineMethod::FixedAxis`]); the paper's Eq. 9 with the model's reference vector is
//! [`OnlineMethod::Eq9`]. A prismatic q is the displacement of the child's centroid along the
//! axis in the parent's frame (the centroid, not the camera origin, so that rotation noise is
//! not multiplied by the camera distance). q = 0 at the model's reference frame.
//! The single-frame call allocates nothing: all buffers live in the estimator. A link whose
//! visible keypoints are bit for bit those of the frame before keeps its pose, and a joint
//! whose two links both kept theirs keeps its q: a tracker reports a still link unchanged, and
//! most links lie still most of the time (the result is the same as computing afresh).
//! Where the tracking noise is known (the model's `point_rms_m` diagnostic, or
//! [`OnlineEstimator::set_point_noise`]), a joint is also invalid in a frame where its parent's
//! visible keypoints lie so nearly on a line that their pose's rotation leaves q uncertain by
//! more than [`MAX_Q_STD_RAD`] or [`MAX_Q_STD_M`] (occlusion can leave a link's visible points
//! on a line even where the link as a whole is wide), and [`OnlineEstimator::warnings`] names
//! the joints whose q is noisy even with every keypoint visible.

use super::rigid::{Pose, rotation_if_determined};
use crate::error::{OrigamiError, Result};
use crate::model::{JointType, KinematicModel};
use crate::tracks::Tracks;
use nalgebra::{Matrix3, Vector3};

struct OnlineLink {
    members: Vec<usize>,
    /// Reference positions minus the reference centroid.
    centred: Vec<Vector3<f64>>,
    centroid: Vector3<f64>,
}

/// A revolute joint whose q a frame's poses leave uncertain by more than this (standard
/// deviation, rad) is invalid in that frame: three times the 0.1 rad that moves a 10 cm
/// link's far end by the paper's 1 cm success tolerance, a q that is not an estimate.
pub const MAX_Q_STD_RAD: f64 = 0.3;
/// The same for a prismatic joint (m): three times the paper's 1 cm success tolerance.
pub const MAX_Q_STD_M: f64 = 0.03;
/// With every keypoint visible, a q uncertain by more than this gets a warning (rad): the
/// 0.1 rad of discovery's thin-link warning.
const WARN_Q_STD_RAD: f64 = 0.1;
/// The same for a prismatic joint (m).
const WARN_Q_STD_M: f64 = 0.01;

struct OnlineJoint {
    parent: usize,
    child: usize,
    joint_type: JointType,
    axis: Vector3<f64>,
    origin: Vector3<f64>,
    v: Vector3<f64>,
    axis_cross_v: Vector3<f64>,
}

/// How q is computed from a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum OnlineMethod {
    /// One-parameter least squares about the model's fixed axis: the child's visible keypoints,
    /// mapped into the parent's reference frame, are aligned with the child's reference shape
    /// by a rotation about the axis line (revolute) or a shift along it (prismatic). Every point
    /// weighs by its lever arm, so a thin link's poorly observed roll does not enter q.
    FixedAxis,
    /// The paper's Eq. 9 from the relative rotation of the two links' Kabsch poses (revolute);
    /// the child's centroid displacement along the axis (prismatic).
    Eq9,
}

/// q of a sequence of frames (T x J) with per-joint validity (T x J).
pub type QSeries = (Vec<Vec<f64>>, Vec<Vec<bool>>);

/// Maps frames of keypoints to the model's joint-position vector q.
pub struct OnlineEstimator {
    links: Vec<OnlineLink>,
    joints: Vec<OnlineJoint>,
    num_keypoints: usize,
    min_points: usize,
    trim_factor: f64,
    method: OnlineMethod,
    is_parent: Vec<bool>,
    poses: Vec<Option<Pose>>,
    /// Per link, the rotation information of the keypoints its pose was fitted to and their
    /// centroid (reference coordinates), valid where `poses` holds a pose.
    spreads: Vec<PoseSpread>,
    /// Per-axis tracking noise σ (m), where known.
    sigma_m: Option<f64>,
    /// Joints whose q is too uncertain even with every keypoint visible.
    warnings: Vec<String>,
    residuals: Vec<f64>,
    keep: Vec<bool>,
    pairs: Vec<(Vector3<f64>, Vector3<f64>)>,
    median: Vec<f64>,
    /// The last frame's keypoints, what the memo compares against.
    last_frame: PointMemo,
    /// Links whose keypoints changed in this frame (all of them when `memo_ready` is false).
    link_changed: Vec<bool>,
    /// The last frame's q.
    last_q: Vec<f64>,
    /// The last frame's q uncertainty from the poses (see [`OnlineEstimator::last_q_std`]).
    last_q_std: Vec<f64>,
    /// Whether the last_* fields hold a frame estimated with the current settings.
    memo_ready: bool,
}

impl OnlineEstimator {
    /// Prepares the estimator for a validated model.
    pub fn new(model: &KinematicModel) -> Result<Self> {
        model.validate()?;
        let mut links: Vec<OnlineLink> = Vec::with_capacity(model.num_links());
        for l in 0..model.num_links() {
            let members: Vec<usize> = (0..model.num_keypoints)
                .filter(|&i| model.labels[i] == l as i64 && model.reference_points[i].is_some())
                .collect();
            if members.len() < 3 {
                return Err(OrigamiError::invalid(format!(
                    "link {l} has {} keypoints with a reference position; 3 are needed",
                    members.len()
                )));
            }
            let refs: Vec<Vector3<f64>> = members
                .iter()
                .map(|&i| Vector3::from(model.reference_points[i].unwrap_or_default()))
                .collect();
            let centroid = refs.iter().sum::<Vector3<f64>>() / refs.len() as f64;
            links.push(OnlineLink {
                members,
                centred: refs.iter().map(|x| x - centroid).collect(),
                centroid,
            });
        }
        let joints = model
            .joints
            .iter()
            .map(|j| {
                let axis = Vector3::from(j.axis);
                let v = j
                    .reference_vector
                    .map(Vector3::from)
                    .unwrap_or_else(|| super::fit_joint::perpendicular(&axis));
                OnlineJoint {
                    parent: j.parent,
                    child: j.child,
                    joint_type: j.joint_type,
                    axis,
                    origin: j.origin.map(Vector3::from).unwrap_or_else(Vector3::zeros),
                    v,
                    axis_cross_v: axis.cross(&v),
                }
            })
            .collect();
        let max_members = links.iter().map(|l| l.members.len()).max().unwrap_or(0);
        let is_parent = (0..links.len())
            .map(|l| model.joints.iter().any(|j| j.parent == l))
            .collect();
        let sigma_m = model
            .diagnostics
            .as_ref()
            .and_then(|d| d.get("point_rms_m"))
            .and_then(|v| v.as_f64())
            .map(|rms| rms / 3f64.sqrt())
            .filter(|s| s.is_finite() && *s > 0.0);
        let mut est = Self {
            is_parent,
            poses: vec![None; links.len()],
            spreads: vec![PoseSpread::default(); links.len()],
            sigma_m,
            warnings: Vec::new(),
            links,
            joints,
            num_keypoints: model.num_keypoints,
            min_points: 4,
            trim_factor: 3.0,
            method: OnlineMethod::FixedAxis,
            residuals: Vec::with_capacity(max_members),
            keep: Vec::with_capacity(max_members),
            pairs: Vec::with_capacity(max_members),
            median: Vec::with_capacity(max_members),
            last_frame: PointMemo::new(model.num_keypoints),
            link_changed: vec![true; model.num_links()],
            last_q: vec![f64::NAN; model.joints.len()],
            last_q_std: vec![f64::NAN; model.joints.len()],
            memo_ready: false,
        };
        est.note_uncertain_joints();
        Ok(est)
    }

    /// Joints whose q the tracking noise leaves noisy (by more than 0.1 rad or 1 cm, standard
    /// deviation) even in a frame where every keypoint is visible; beyond [`MAX_Q_STD_RAD`] or
    /// [`MAX_Q_STD_M`] such a joint is never valid. Empty where the noise is unknown.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Sets the per-axis tracking noise σ (m) that the per-frame certainty check uses; None
    /// turns the check off. By default the model's `point_rms_m` diagnostic over √3.
    pub fn set_point_noise(&mut self, sigma_m: Option<f64>) -> Result<()> {
        if let Some(s) = sigma_m
            && !(s.is_finite() && s > 0.0)
        {
            return Err(OrigamiError::invalid(format!(
                "the point noise must be a positive number of metres, got {s}"
            )));
        }
        self.sigma_m = sigma_m;
        self.memo_ready = false;
        self.note_uncertain_joints();
        Ok(())
    }

    /// Per joint, the standard deviation of the last frame's q that the tracking noise leaves
    /// through the rotations of the poses of the links it was read from (rad or m; the
    /// parent's, and with [`OnlineMethod::Eq9`] the child's): σ √(aᵀ J⁻¹ a) for a revolute
    /// axis a, J the rotation information of the keypoints the pose was fitted to. NaN where
    /// the joint is invalid or the noise unknown. Not included, as they are small beside a
    /// thin link's roll: the child's own points (about σ / √(Σ lever arm²)) and the poses'
    /// translations (about σ / √n, n the parent's visible keypoints).
    pub fn last_q_std(&self) -> &[f64] {
        &self.last_q_std
    }

    /// Fills `warnings` from every link's full reference shape.
    fn note_uncertain_joints(&mut self) {
        self.warnings.clear();
        let Some(sigma) = self.sigma_m else {
            return;
        };
        let full: Vec<PoseSpread> = self
            .links
            .iter()
            .map(|l| PoseSpread::of(&l.centred, &l.centroid))
            .collect();
        for (k, j) in self.joints.iter().enumerate() {
            let std = j.q_std(&full, &self.links[j.child].centroid, sigma, self.method);
            let limit = j.max_q_std();
            let (warn, unit, scale) = match j.joint_type {
                JointType::Revolute => (WARN_Q_STD_RAD, "deg", 180.0 / std::f64::consts::PI),
                JointType::Prismatic => (WARN_Q_STD_M, "mm", 1e3),
            };
            if std > warn {
                let what = if std <= limit {
                    "it is estimated, noisily"
                } else {
                    "it is never estimated"
                };
                self.warnings.push(format!(
                    "joint {k} ({} -> {}): at {:.2} mm of tracking noise its links' keypoints leave q uncertain by {:.1} {unit} per frame even with all of them visible ({what}; frames beyond {:.0} {unit} are invalid): they lie too nearly on a line",
                    j.parent,
                    j.child,
                    sigma * 1e3,
                    std * scale,
                    limit * scale
                ));
            }
        }
    }

    /// Number of joints J (length of q).
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Chooses how q is computed (default [`OnlineMethod::FixedAxis`]).
    pub fn set_method(&mut self, method: OnlineMethod) {
        self.method = method;
        self.memo_ready = false;
        self.note_uncertain_joints();
    }

    /// Sets the fewest visible keypoints a link needs for its pose (default 4, at least 3).
    pub fn set_min_points(&mut self, n: usize) {
        self.min_points = n.max(3);
        self.memo_ready = false;
    }

    /// Estimates q for one frame: `points` and `visible` have N entries; `q` and `valid` get J.
    /// A joint is invalid (q = NaN) when either of its links has too few visible keypoints, or
    /// (with a known noise) when its parent's visible keypoints leave q too uncertain.
    pub fn estimate(
        &mut self,
        points: &[[f64; 3]],
        visible: &[bool],
        q: &mut [f64],
        valid: &mut [bool],
    ) -> Result<()> {
        if points.len() != self.num_keypoints || visible.len() != self.num_keypoints {
            return Err(OrigamiError::invalid(format!(
                "a frame needs {} keypoints and visibility flags, got {} and {}",
                self.num_keypoints,
                points.len(),
                visible.len()
            )));
        }
        if q.len() != self.joints.len() || valid.len() != self.joints.len() {
            return Err(OrigamiError::invalid(format!(
                "q and valid need {} entries",
                self.joints.len()
            )));
        }
        self.note_changes(points, visible);
        for l in 0..self.links.len() {
            if !self.link_changed[l] {
                continue;
            }
            // The fixed-axis method needs the poses of parents only; a leaf link enters through
            // its keypoints.
            let needed = self.method == OnlineMethod::Eq9 || self.is_parent[l];
            let fit = if needed {
                self.link_pose(l, points, visible)
            } else {
                None
            };
            self.poses[l] = fit.map(|(pose, spread)| {
                self.spreads[l] = spread;
                pose
            });
        }
        for (k, j) in self.joints.iter().enumerate() {
            if !(self.link_changed[j.parent] || self.link_changed[j.child]) {
                q[k] = self.last_q[k];
                valid[k] = q[k].is_finite();
                continue;
            }
            self.last_q_std[k] = f64::NAN;
            let Some(pa) = self.poses[j.parent] else {
                q[k] = f64::NAN;
                valid[k] = false;
                continue;
            };
            let pb = self.poses[j.child];
            q[k] = match (self.method, j.joint_type) {
                (OnlineMethod::Eq9, _) if pb.is_none() => f64::NAN,
                (OnlineMethod::Eq9, JointType::Revolute) => {
                    let pb = pb.unwrap_or_else(Pose::identity);
                    let vp = pa.r.transpose() * (pb.r * j.v);
                    j.axis_cross_v.dot(&vp).atan2(j.v.dot(&vp))
                }
                (OnlineMethod::Eq9, JointType::Prismatic) => {
                    let pb = pb.unwrap_or_else(Pose::identity);
                    let c = self.links[j.child].centroid;
                    (pa.apply_inverse(&pb.apply(&c)) - c).dot(&j.axis)
                }
                (OnlineMethod::FixedAxis, _) => {
                    let scratch = (
                        &mut self.residuals,
                        &mut self.keep,
                        &mut self.pairs,
                        &mut self.median,
                    );
                    fixed_axis_q(
                        j,
                        &self.links[j.child],
                        &pa,
                        points,
                        visible,
                        (self.trim_factor, self.min_points),
                        scratch,
                    )
                    .unwrap_or(f64::NAN)
                }
            };
            if let Some(sigma) = self.sigma_m
                && q[k].is_finite()
            {
                let c = &self.links[j.child].centroid;
                let std = j.q_std(&self.spreads, c, sigma, self.method);
                if std <= j.max_q_std() {
                    self.last_q_std[k] = std;
                } else {
                    q[k] = f64::NAN;
                }
            }
            valid[k] = q[k].is_finite();
        }
        self.last_q.copy_from_slice(q);
        self.memo_ready = true;
        Ok(())
    }

    /// Marks the links whose visible keypoints differ from the last frame's (all of them
    /// without one) and remembers this frame's.
    fn note_changes(&mut self, points: &[[f64; 3]], visible: &[bool]) {
        for (l, link) in self.links.iter().enumerate() {
            let mut changed = !self.memo_ready;
            for &i in &link.members {
                changed |= self.last_frame.changed(i, &points[i], visible[i]);
            }
            self.link_changed[l] = changed;
        }
    }

    /// Pose of link `l` (reference -> current): Kabsch on the visible keypoints, then a refit
    /// without those whose residual exceeds `trim_factor` times the median.
    fn link_pose(
        &mut self,
        l: usize,
        points: &[[f64; 3]],
        visible: &[bool],
    ) -> Option<(Pose, PoseSpread)> {
        let link = &self.links[l];
        self.keep.clear();
        for &i in &link.members {
            let p = points[i];
            self.keep
                .push(visible[i] && p.iter().all(|c| c.is_finite()));
        }
        let first = solve(link, points, &self.keep, self.min_points)?;
        // One residual per member (NaN where not kept), the median over the kept ones.
        self.residuals.clear();
        self.residuals
            .extend(
                link.members
                    .iter()
                    .zip(&self.keep)
                    .enumerate()
                    .map(|(k, (&i, &kept))| {
                        if kept {
                            (first.0.apply(&(link.centred[k] + link.centroid))
                                - Vector3::from(points[i]))
                            .norm()
                        } else {
                            f64::NAN
                        }
                    }),
            );
        let limit = trim_limit(
            &self.residuals,
            &self.keep,
            &mut self.median,
            self.trim_factor,
        );
        let mut dropped = 0;
        for (kept, r) in self.keep.iter_mut().zip(&self.residuals) {
            if *kept && *r > limit {
                *kept = false;
                dropped += 1;
            }
        }
        if dropped == 0 {
            return Some(first);
        }
        solve(link, points, &self.keep, self.min_points).or(Some(first))
    }

    /// q for every frame of `tracks`: (T x J values, T x J validity).
    pub fn estimate_tracks(&mut self, tracks: &Tracks) -> Result<QSeries> {
        if tracks.num_frames() == 0 {
            return Err(OrigamiError::invalid(
                "the frames to estimate hold no frame (T = 0)",
            ));
        }
        let j = self.num_joints();
        let mut qs = Vec::with_capacity(tracks.num_frames());
        let mut vs = Vec::with_capacity(tracks.num_frames());
        for t in 0..tracks.num_frames() {
            let mut q = vec![0.0; j];
            let mut v = vec![false; j];
            self.estimate(
                tracks.frame_points(t),
                tracks.frame_visible(t),
                &mut q,
                &mut v,
            )?;
            qs.push(q);
            vs.push(v);
        }
        Ok((qs, vs))
    }
}

/// Keypoints of the last frame, bit for bit, in slots: what tells a still link (whose
/// estimate can be kept) from a moved one.
#[derive(Clone, Debug)]
pub(crate) struct PointMemo {
    bits: Vec<[u64; 3]>,
    visible: Vec<bool>,
}

impl PointMemo {
    /// `n` slots, none holding a frame yet (an invisible point each).
    pub(crate) fn new(n: usize) -> Self {
        Self {
            bits: vec![[0; 3]; n],
            visible: vec![false; n],
        }
    }

    /// Whether this keypoint's visibility, or its point where visible, differs from what
    /// slot `k` held; slot `k` holds it from now on.
    #[inline]
    pub(crate) fn changed(&mut self, k: usize, point: &[f64; 3], visible: bool) -> bool {
        let bits = point.map(f64::to_bits);
        let changed = visible != self.visible[k] || (visible && bits != self.bits[k]);
        self.bits[k] = bits;
        self.visible[k] = visible;
        changed
    }
}

/// `trim` times the median of the kept `residuals`, selected in `buf`; floored so that a
/// noise-free frame does not trim points over rounding-level residuals.
fn trim_limit(residuals: &[f64], keep: &[bool], buf: &mut Vec<f64>, trim: f64) -> f64 {
    buf.clear();
    buf.extend(
        residuals
            .iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|(r, _)| *r),
    );
    let mid = buf.len() / 2;
    let (_, med, _) = buf.select_nth_unstable_by(mid, f64::total_cmp);
    (*med * trim).max(1e-4)
}

/// The buffers [`fixed_axis_q`] works in: residuals, kept flags, point pairs, median.
type AxisScratch<'a> = (
    &'a mut Vec<f64>,
    &'a mut Vec<bool>,
    &'a mut Vec<(Vector3<f64>, Vector3<f64>)>,
    &'a mut Vec<f64>,
);

/// The mean product of a point's lever arms (reference and observed) about a revolute axis
/// below which the fixed-axis angle is undetermined, m^2 (1 mm arms).
const MIN_LEVER_M2: f64 = 1e-6;

/// q of one joint by least squares about the fixed axis (see [`OnlineMethod::FixedAxis`]),
/// with one refit that drops points beyond `trim` times the median residual.
fn fixed_axis_q(
    j: &OnlineJoint,
    child: &OnlineLink,
    parent_pose: &Pose,
    points: &[[f64; 3]],
    visible: &[bool],
    (trim, min_points): (f64, usize),
    (residuals, keep, pairs, median): AxisScratch<'_>,
) -> Option<f64> {
    let a = j.axis;
    // Pairs (reference x, observed y in the parent's reference frame), relative to the axis,
    // computed once per point.
    keep.clear();
    pairs.clear();
    for (k, &i) in child.members.iter().enumerate() {
        let kept = visible[i] && points[i].iter().all(|c| c.is_finite());
        keep.push(kept);
        pairs.push(if kept {
            (
                child.centred[k] + child.centroid - j.origin,
                parent_pose.apply_inverse(&Vector3::from(points[i])) - j.origin,
            )
        } else {
            (Vector3::zeros(), Vector3::zeros())
        });
    }
    let pairs = &*pairs;
    let solve = |keep: &[bool]| -> Option<f64> {
        let (mut num, mut den, mut n) = (0.0, 0.0, 0usize);
        for ((x, y), _) in pairs.iter().zip(keep).filter(|(_, k)| **k) {
            n += 1;
            match j.joint_type {
                JointType::Revolute => {
                    let xp = x - a * a.dot(x);
                    let yp = y - a * a.dot(y);
                    num += a.dot(&xp.cross(&yp));
                    den += xp.dot(&yp);
                }
                JointType::Prismatic => num += (y - x).dot(&a),
            }
        }
        // Points on the axis line do not turn with it: with every lever arm under about 1 mm
        // the angle is noise, so the joint is not estimated. For a rigid turn every point's
        // (num, den) term has the same direction and a length of its two lever arms'
        // product, so |(num, den)| is their sum, with no square root per point.
        if n < min_points
            || (j.joint_type == JointType::Revolute && num.hypot(den) < MIN_LEVER_M2 * n as f64)
        {
            return None;
        }
        Some(match j.joint_type {
            JointType::Revolute => num.atan2(den),
            JointType::Prismatic => num / n as f64,
        })
    };
    let q0 = solve(keep)?;
    let turn = super::rigid::axis_angle(&a, q0);
    let moved = |x: &Vector3<f64>| match j.joint_type {
        JointType::Revolute => turn * x,
        JointType::Prismatic => x + a * q0,
    };
    residuals.clear();
    residuals.extend(pairs.iter().zip(keep.iter()).map(|((x, y), &kept)| {
        if kept {
            (moved(x) - y).norm()
        } else {
            f64::NAN
        }
    }));
    let limit = trim_limit(residuals, keep, median, trim);
    let mut dropped = false;
    for (kept, r) in keep.iter_mut().zip(residuals.iter()) {
        if *kept && *r > limit {
            *kept = false;
            dropped = true;
        }
    }
    if dropped {
        solve(keep).or(Some(q0))
    } else {
        Some(q0)
    }
}

/// What a pose's rotation uncertainty follows from: the rotation information
/// J = Σ (|d|² I - d dᵀ) of the keypoints it was fitted to (offsets d from their centroid, in
/// reference coordinates; a Kabsch rotation has covariance σ² J⁻¹) and that centroid, the point
/// the rotation error turns about.
#[derive(Clone, Copy, Debug, Default)]
struct PoseSpread {
    information: Matrix3<f64>,
    centroid: Vector3<f64>,
}

impl PoseSpread {
    /// The spread of centred reference points `centred` of a link whose centroid is `centroid`.
    fn of(centred: &[Vector3<f64>], centroid: &Vector3<f64>) -> Self {
        let c = centred.iter().sum::<Vector3<f64>>() / centred.len().max(1) as f64;
        Self {
            information: super::motion::rotation_information(centred.iter(), &c),
            centroid: c + centroid,
        }
    }
}

impl OnlineJoint {
    /// The q standard deviation beyond which a frame's q is invalid (rad or m).
    fn max_q_std(&self) -> f64 {
        match self.joint_type {
            JointType::Revolute => MAX_Q_STD_RAD,
            JointType::Prismatic => MAX_Q_STD_M,
        }
    }

    /// Standard deviation of q from the rotations of the poses `method` reads it from, their
    /// links' spreads in `spreads`: the parent's, and for Eq. 9's revolute q the child's too.
    fn q_std(
        &self,
        spreads: &[PoseSpread],
        child_c: &Vector3<f64>,
        sigma: f64,
        method: OnlineMethod,
    ) -> f64 {
        let std = self.q_std_from(&spreads[self.parent], child_c, sigma);
        if method == OnlineMethod::Eq9 && self.joint_type == JointType::Revolute {
            std.hypot(self.q_std_from(&spreads[self.child], child_c, sigma))
        } else {
            std
        }
    }

    /// Standard deviation of q that a pose with `spread`'s rotation uncertainty leaves, at
    /// per-axis point noise `sigma` (rad or m); infinite where the rotation is undetermined.
    /// A rotation error δθ turns q by a·δθ (revolute) or moves the child's centroid `child_c`
    /// along the axis by (r × a)·δθ, r its offset from the pose's centroid (prismatic).
    fn q_std_from(&self, spread: &PoseSpread, child_c: &Vector3<f64>, sigma: f64) -> f64 {
        let lever = match self.joint_type {
            JointType::Revolute => self.axis,
            JointType::Prismatic => (child_c - spread.centroid).cross(&self.axis),
        };
        match spread.information.cholesky() {
            Some(ch) => sigma * lever.dot(&ch.solve(&lever)).max(0.0).sqrt(),
            None => f64::INFINITY,
        }
    }
}

/// One-pass Kabsch over the kept members: H = Σ x yᵀ - n x̄ ȳᵀ with centred reference x; the
/// pose and the spread of the points it was fitted to.
fn solve(
    link: &OnlineLink,
    points: &[[f64; 3]],
    keep: &[bool],
    min_points: usize,
) -> Option<(Pose, PoseSpread)> {
    let mut n = 0usize;
    let (mut sx, mut sy) = (Vector3::zeros(), Vector3::zeros());
    let mut sxy = Matrix3::zeros();
    let mut sxx = Matrix3::zeros();
    for (k, &i) in link.members.iter().enumerate() {
        if !keep[k] {
            continue;
        }
        let x = link.centred[k];
        let y = Vector3::from(points[i]);
        n += 1;
        sx += x;
        sy += y;
        sxy += x * y.transpose();
        sxx += x * x.transpose();
    }
    if n < min_points {
        return None;
    }
    let inv = 1.0 / n as f64;
    let (mx, my) = (sx * inv, sy * inv);
    let h = sxy - (mx * my.transpose()) * n as f64;
    let scatter = sxx - (mx * mx.transpose()) * n as f64;
    let spread = scatter.trace();
    // Nearly collinear visible points leave the rotation about their line undetermined.
    let r = rotation_if_determined(&h, spread)?;
    // y = R (x_ref - c) + t'  with t' = ȳ - R x̄ (x̄ of the centred points).
    let tp = my - r * mx;
    Some((
        Pose {
            r,
            t: tp - r * link.centroid,
        },
        PoseSpread {
            information: Matrix3::identity() * spread - scatter,
            centroid: mx + link.centroid,
        },
    ))
}
