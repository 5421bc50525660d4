//! Articulated mechanisms as data: links made of boxes, 1-DOF joints, forward kinematics.
//!
//! Frame convention: every link has a local frame. The root's local frame is placed in the
//! world by a root pose; a child's local frame sits at its joint's `origin_local` with axes
//! parallel to the parent's when q = 0, so the joint motion is a rotation about (or a
//! translation along) `axis_local` through that origin. This is exactly what `truth.json`
//! (FORMATS.md §4) describes with `axis_local` and `origin_local` in the parent's frame.

use crate::error::{OrigamiError, Result};
use crate::model::JointType;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

/// A box (cuboid) rigidly attached to a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Cuboid {
    /// Pose of the box (its centre and axes) in the link's local frame.
    pub pose: Isometry3<f64>,
    /// Half the box's size along its own x, y and z axes (m).
    pub half_extents: Vector3<f64>,
}

impl Cuboid {
    /// An axis-aligned box centred at `center` (link frame) with the given half-extents.
    pub fn new(center: [f64; 3], half_extents: [f64; 3]) -> Self {
        Self {
            pose: Isometry3::from_parts(
                Translation3::from(Vector3::from(center)),
                UnitQuaternion::identity(),
            ),
            half_extents: Vector3::from(half_extents),
        }
    }

    /// The same box turned by `angle` about `axis` (link frame) around its own centre.
    pub fn rotated(mut self, axis: [f64; 3], angle: f64) -> Self {
        let r = UnitQuaternion::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), angle);
        self.pose.rotation = r * self.pose.rotation;
        self
    }

    /// Total surface area (m^2).
    pub fn area(&self) -> f64 {
        let h = self.half_extents;
        8.0 * (h.x * h.y + h.y * h.z + h.z * h.x)
    }

    /// The eight corners in the link's local frame.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let h = self.half_extents;
        std::array::from_fn(|k| {
            let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            self.pose * Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)
        })
    }

    /// Whether `p` (in the box's own frame) lies inside the box, with a tolerance.
    pub fn contains_local(&self, p: &Point3<f64>, tol: f64) -> bool {
        (0..3).all(|k| p[k].abs() <= self.half_extents[k] + tol)
    }
}

/// Where a ray `o + t d` (box frame) crosses an axis-aligned box of half-extents `h`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SlabHit {
    /// Ray parameter where the ray enters the box.
    pub t_enter: f64,
    /// Ray parameter where the ray leaves the box.
    pub t_exit: f64,
    /// Box axis (0, 1, 2) of the face the ray enters through.
    pub axis: usize,
    /// +1 or -1: which of the two faces on that axis.
    pub sign: f64,
}

/// The slab test: the interval of `t` for which `o + t d` is inside the box, if any.
pub(crate) fn slab(o: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>) -> Option<SlabHit> {
    let mut hit = SlabHit {
        t_enter: f64::NEG_INFINITY,
        t_exit: f64::INFINITY,
        axis: 0,
        sign: 0.0,
    };
    for k in 0..3 {
        if d[k].abs() < 1e-300 {
            // Parallel to this slab: inside it for every t or for none.
            if o[k].abs() > h[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (mut ta, mut tb) = ((-h[k] - o[k]) * inv, (h[k] - o[k]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        if ta > hit.t_enter {
            // A ray going +k enters through the -k face and vice versa.
            hit = SlabHit {
                t_enter: ta,
                axis: k,
                sign: -d[k].signum(),
                ..hit
            };
        }
        hit.t_exit = hit.t_exit.min(tb);
        if hit.t_enter > hit.t_exit {
            return None;
        }
    }
    Some(hit)
}

/// A rigid link: a name for people and the boxes that make up its shape.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkGeometry {
    /// What the link is ("handle", "upper arm"); for messages and documentation only.
    pub name: String,
    /// The boxes of the link, in its local frame.
    pub boxes: Vec<Cuboid>,
}

impl LinkGeometry {
    /// A link named `name` made of `boxes`.
    pub fn new(name: &str, boxes: Vec<Cuboid>) -> Self {
        Self {
            name: name.to_owned(),
            boxes,
        }
    }
}

/// A 1-DOF joint between a parent and a child link.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSpec {
    /// The parent link (towards the root).
    pub parent: usize,
    /// The child link.
    pub child: usize,
    /// Revolute or prismatic.
    pub joint_type: JointType,
    /// Unit axis in the parent's local frame; positive q turns (right-handed) or slides along it.
    pub axis_local: Unit<Vector3<f64>>,
    /// A point on the axis in the parent's frame; also the origin of the child's frame.
    pub origin_local: Point3<f64>,
    /// Joint limits [min, max] (rad or m).
    pub limits: [f64; 2],
}

impl JointSpec {
    /// A revolute joint about `axis` (normalised here) through `origin`, both in the parent frame.
    pub fn revolute(
        parent: usize,
        child: usize,
        origin: [f64; 3],
        axis: [f64; 3],
        limits: [f64; 2],
    ) -> Self {
        Self::make(JointType::Revolute, parent, child, origin, axis, limits)
    }

    /// A prismatic joint along `axis` (normalised here); `origin` places the child's frame at q = 0.
    pub fn prismatic(
        parent: usize,
        child: usize,
        origin: [f64; 3],
        axis: [f64; 3],
        limits: [f64; 2],
    ) -> Self {
        Self::make(JointType::Prismatic, parent, child, origin, axis, limits)
    }

    fn make(
        joint_type: JointType,
        parent: usize,
        child: usize,
        origin: [f64; 3],
        axis: [f64; 3],
        limits: [f64; 2],
    ) -> Self {
        Self {
            parent,
            child,
            joint_type,
            axis_local: Unit::new_normalize(Vector3::from(axis)),
            origin_local: Point3::from(origin),
            limits,
        }
    }

    /// Pose of the child's frame in the parent's frame at joint position `q`.
    pub fn motion(&self, q: f64) -> Isometry3<f64> {
        let o = Translation3::from(self.origin_local.coords);
        match self.joint_type {
            JointType::Revolute => {
                Isometry3::from_parts(o, UnitQuaternion::from_axis_angle(&self.axis_local, q))
            }
            JointType::Prismatic => Isometry3::from_parts(
                Translation3::from(o.vector + q * self.axis_local.into_inner()),
                UnitQuaternion::identity(),
            ),
        }
    }

    /// Width of the joint range, `limits[1] - limits[0]`.
    pub fn range(&self) -> f64 {
        self.limits[1] - self.limits[0]
    }
}

/// A kinematic tree of box-shaped links.
///
/// `joints` are ordered so that every joint's parent is the root or the child of an earlier
/// joint; the order of `joints` is the order of q.
#[derive(Clone, Debug, PartialEq)]
pub struct Mechanism {
    /// The links, indexed by id.
    pub links: Vec<LinkGeometry>,
    /// The joints, parents before children.
    pub joints: Vec<JointSpec>,
    /// The root (base) link.
    pub root: usize,
}

impl Mechanism {
    /// Number of links L.
    pub fn num_links(&self) -> usize {
        self.links.len()
    }

    /// Number of joints (L - 1).
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Checks that the mechanism is a tree in parent-first order with usable boxes, axes and limits.
    pub fn validate(&self) -> Result<()> {
        let l = self.links.len();
        let bad = |m: String| Err(OrigamiError::invalid(m));
        if l == 0 || self.root >= l {
            return bad(format!("mechanism has {l} links and root {}", self.root));
        }
        if self.joints.len() + 1 != l {
            return bad(format!(
                "a tree of {l} links needs {} joints, found {}",
                l - 1,
                self.joints.len()
            ));
        }
        for (k, link) in self.links.iter().enumerate() {
            let ok = !link.boxes.is_empty()
                && link
                    .boxes
                    .iter()
                    .all(|b| b.half_extents.iter().all(|&h| h.is_finite() && h > 0.0));
            if !ok {
                return bad(format!(
                    "link {k} ({}) needs at least one box with positive half-extents",
                    link.name
                ));
            }
        }
        let mut placed = vec![false; l];
        placed[self.root] = true;
        for (k, j) in self.joints.iter().enumerate() {
            if j.parent >= l || j.child >= l || !placed[j.parent] || placed[j.child] {
                return bad(format!(
                    "joint {k} ({} -> {}): the parent must be placed by an earlier joint and the child by none",
                    j.parent, j.child
                ));
            }
            placed[j.child] = true;
            let finite = j
                .axis_local
                .iter()
                .chain(j.origin_local.iter())
                .chain(&j.limits);
            // `min < max` is false for NaN, so finite limits in order pass it.
            if !(finite.copied().all(f64::is_finite) && j.limits[0] < j.limits[1]) {
                return bad(format!(
                    "joint {k}: axis, origin and limits must be finite with min < max"
                ));
            }
        }
        Ok(())
    }

    /// Poses of all links (local frame -> the frame of `root_pose`) at joint positions `q`.
    ///
    /// # Panics
    /// If `q` does not have one value per joint.
    pub fn forward(&self, root_pose: &Isometry3<f64>, q: &[f64]) -> Vec<Isometry3<f64>> {
        assert_eq!(
            q.len(),
            self.joints.len(),
            "forward kinematics needs one q per joint"
        );
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        poses[self.root] = *root_pose;
        for (j, &qj) in self.joints.iter().zip(q) {
            poses[j.child] = poses[j.parent] * j.motion(qj);
        }
        poses
    }

    /// The middle of every joint range, a configuration that always lies within the limits.
    pub fn mid_configuration(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| 0.5 * (j.limits[0] + j.limits[1]))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn two_links(joint: JointSpec) -> Mechanism {
        let b = Cuboid::new([0.05, 0.0, 0.0], [0.05, 0.01, 0.01]);
        Mechanism {
            links: vec![
                LinkGeometry::new("a", vec![b.clone()]),
                LinkGeometry::new("b", vec![b]),
            ],
            joints: vec![joint],
            root: 0,
        }
    }

    fn close(a: Point3<f64>, b: [f64; 3]) -> bool {
        (a - Point3::from(b)).norm() < 1e-12
    }

    #[test]
    fn revolute_quarter_turn_maps_known_point() {
        // Axis z through (0.1, 0, 0): the child's point (0.1, 0, 0) (local, i.e. 0.2 along the
        // parent's x at q = 0) swings to (0.1, 0.1, 0) after +90 degrees (right-handed about +z).
        let m = two_links(JointSpec::revolute(
            0,
            1,
            [0.1, 0.0, 0.0],
            [0.0, 0.0, 2.0],
            [-3.0, 3.0],
        ));
        m.validate().unwrap();
        let poses = m.forward(&Isometry3::identity(), &[FRAC_PI_2]);
        assert!(close(
            poses[1] * Point3::new(0.1, 0.0, 0.0),
            [0.1, 0.1, 0.0]
        ));
        // Points on the axis do not move.
        assert!(close(
            poses[1] * Point3::new(0.0, 0.0, 0.3),
            [0.1, 0.0, 0.3]
        ));
        // With a root pose, everything is carried along: shift by (1, 2, 3).
        let root = Isometry3::translation(1.0, 2.0, 3.0);
        let poses = m.forward(&root, &[FRAC_PI_2]);
        assert!(close(
            poses[1] * Point3::new(0.1, 0.0, 0.0),
            [1.1, 2.1, 3.0]
        ));
    }

    #[test]
    fn revolute_about_x_turns_y_into_z() {
        let m = two_links(JointSpec::revolute(
            0,
            1,
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [-3.0, 3.0],
        ));
        let poses = m.forward(&Isometry3::identity(), &[FRAC_PI_2]);
        assert!(close(
            poses[1] * Point3::new(0.0, 0.2, 0.0),
            [0.0, 0.0, 0.2]
        ));
    }

    #[test]
    fn prismatic_translates_by_q_along_axis() {
        let m = two_links(JointSpec::prismatic(
            0,
            1,
            [0.01, 0.0, 0.0],
            [3.0, 4.0, 0.0],
            [0.0, 0.05],
        ));
        let poses = m.forward(&Isometry3::identity(), &[0.05]);
        // 0.05 along (0.6, 0.8, 0) from the child's origin (0.01, 0, 0); no rotation.
        assert!(close(
            poses[1] * Point3::new(0.0, 0.0, 0.0),
            [0.04, 0.04, 0.0]
        ));
        assert!(close(
            poses[1] * Point3::new(0.0, 0.0, 1.0),
            [0.04, 0.04, 1.0]
        ));
    }

    #[test]
    fn validate_rejects_bad_trees() {
        let mut m = two_links(JointSpec::revolute(
            0,
            1,
            [0.0; 3],
            [0.0, 0.0, 1.0],
            [-1.0, 1.0],
        ));
        m.joints[0].child = 0;
        assert!(m.validate().is_err());
        let mut m = two_links(JointSpec::revolute(
            0,
            1,
            [0.0; 3],
            [0.0, 0.0, 1.0],
            [1.0, -1.0],
        ));
        assert!(m.validate().is_err());
        m.joints.clear();
        assert!(m.validate().is_err());
    }

    #[test]
    fn slab_finds_entry_face_and_interval() {
        let h = Vector3::new(1.0, 1.0, 1.0);
        // From (0, 0, -5) along +z: enters the -z face at t = 4, leaves at t = 6.
        let hit = slab(
            &Vector3::new(0.0, 0.0, -5.0),
            &Vector3::new(0.0, 0.0, 1.0),
            &h,
        )
        .unwrap();
        assert_eq!((hit.axis, hit.sign), (2, -1.0));
        assert!((hit.t_enter - 4.0).abs() < 1e-12 && (hit.t_exit - 6.0).abs() < 1e-12);
        assert!(
            slab(
                &Vector3::new(2.0, 0.0, -5.0),
                &Vector3::new(0.0, 0.0, 1.0),
                &h
            )
            .is_none()
        );
        let c = Cuboid::new([0.0; 3], [0.1, 0.2, 0.3]).rotated([0.0, 0.0, 1.0], 0.3);
        assert!((c.area() - 8.0 * (0.02 + 0.06 + 0.03)).abs() < 1e-12);
        assert!(
            c.corners()
                .iter()
                .all(|p| (p.coords.norm() - (0.14f64).sqrt()).abs() < 1e-12)
        );
    }
}
