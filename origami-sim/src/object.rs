//! Articulated objects as plain data: links (mass, friction, convex shapes) and 1-DOF joints,
//! URDF-like (each child link's frame is its joint's frame, turned or slid by q). The ruler, the
//! knives and loaded `mobility.urdf` files all become an [`ObjectSpec`]; the scene turns one into
//! Rapier bodies and impulse joints.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use origami_core::{JointType, OrigamiError, Result};

/// A collision shape in its link's frame.
#[derive(Clone, Debug, PartialEq)]
pub enum ShapeSpec {
    /// A box.
    Cuboid {
        /// Pose of the box centre in the link frame.
        pose: Isometry3<f64>,
        /// Half extents along the box's x, y, z, metres.
        half_extents_m: [f64; 3],
    },
    /// The segment from `a_m` to `b_m` swept by a sphere of `radius_m` (link frame).
    Capsule {
        /// First end, metres.
        a_m: [f64; 3],
        /// Second end, metres.
        b_m: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
    /// The convex hull of the points (link frame), e.g. an OBJ mesh of a URDF.
    ConvexHull {
        /// Points, metres.
        points_m: Vec<[f64; 3]>,
    },
}

impl ShapeSpec {
    /// A box centred at `center_m` with the link's axes.
    pub fn cuboid(center_m: [f64; 3], half_extents_m: [f64; 3]) -> Self {
        Self::Cuboid {
            pose: Isometry3::translation(center_m[0], center_m[1], center_m[2]),
            half_extents_m,
        }
    }

    /// Why the shape cannot be simulated (a size not finite and positive, a pose or point not
    /// finite, a hull of under 4 points), or None: a zero or NaN size gives a NaN mass share
    /// and NaN poses downstream.
    pub fn problem(&self) -> Option<String> {
        let finite = |v: &[f64]| v.iter().all(|c| c.is_finite());
        match self {
            Self::Cuboid {
                pose,
                half_extents_m: h,
            } => (!(pose_is_finite(pose) && h.iter().all(|&e| e.is_finite() && e > 0.0)))
                .then(|| format!("box with half extents {h:?} m (finite, > 0) at a finite pose")),
            Self::Capsule { a_m, b_m, radius_m } => (!(finite(a_m)
                && finite(b_m)
                && radius_m.is_finite()
                && *radius_m > 0.0))
                .then(|| {
                    format!("capsule {a_m:?} - {b_m:?} m, radius {radius_m} m (finite, radius > 0)")
                }),
            // A flat hull is refused where the collider is built (the hull itself says so).
            Self::ConvexHull { points_m } => {
                (points_m.len() < 4 || !points_m.iter().all(|p| finite(p))).then(|| {
                    format!(
                        "convex hull of {} points (4 or more, all finite)",
                        points_m.len()
                    )
                })
            }
        }
    }

    /// Volume, m^3 (of the hull's bounding box for hulls: used only to share a link's mass
    /// between its shapes).
    pub fn volume_m3(&self) -> f64 {
        match self {
            Self::Cuboid { half_extents_m, .. } => 8.0 * half_extents_m.iter().product::<f64>(),
            Self::Capsule { a_m, b_m, radius_m } => {
                let len = (Vector3::from(*a_m) - Vector3::from(*b_m)).norm();
                std::f64::consts::PI * radius_m * radius_m * (len + 4.0 / 3.0 * radius_m)
            }
            Self::ConvexHull { points_m } => {
                let mut lo = [f64::INFINITY; 3];
                let mut hi = [f64::NEG_INFINITY; 3];
                for p in points_m {
                    for k in 0..3 {
                        lo[k] = lo[k].min(p[k]);
                        hi[k] = hi[k].max(p[k]);
                    }
                }
                (0..3).map(|k| (hi[k] - lo[k]).max(1e-9)).product()
            }
        }
    }
}

/// One rigid link.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkSpec {
    /// Name (URDF link name, or "root", "left", ...).
    pub name: String,
    /// Mass, kilograms, shared between the shapes by volume.
    pub mass_kg: f64,
    /// Coulomb friction coefficient of its surfaces (combined with the table's by average).
    pub friction: f64,
    /// Collision shapes, link frame.
    pub shapes: Vec<ShapeSpec>,
}

/// Kinds of joints an object may have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis; q in radians.
    Revolute,
    /// Translation along the axis; q in metres.
    Prismatic,
    /// Rigid connection, no q (URDF `fixed`).
    Fixed,
}

impl JointKind {
    /// The origami-core joint type of a moving joint.
    pub fn joint_type(self) -> Option<JointType> {
        match self {
            Self::Revolute => Some(JointType::Revolute),
            Self::Prismatic => Some(JointType::Prismatic),
            Self::Fixed => None,
        }
    }
}

/// One joint between two links.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSpec {
    /// Name (URDF joint name).
    pub name: String,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Kind of motion.
    pub kind: JointKind,
    /// The joint frame in the parent link's frame; the child link's frame at q = 0.
    pub origin: Isometry3<f64>,
    /// The motion axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position limits (rad or m); None for a continuous joint.
    pub limits: Option<[f64; 2]>,
    /// Coulomb friction of the joint: the torque (N m) or force (N) it resists motion with.
    pub friction: f64,
    /// Viscous damping, N m s/rad or N s/m.
    pub damping: f64,
}

impl JointSpec {
    /// The child link's frame in the parent's frame at joint position `q`.
    pub fn child_in_parent(&self, q: f64) -> Isometry3<f64> {
        let motion = match self.kind {
            JointKind::Revolute => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&self.axis, q),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(self.axis.into_inner() * q),
                UnitQuaternion::identity(),
            ),
            JointKind::Fixed => Isometry3::identity(),
        };
        self.origin * motion
    }

    /// The joint position that puts the child's frame at `child_in_parent` (the inverse of
    /// [`child_in_parent`](Self::child_in_parent) on the joint's motion).
    pub fn position_of(&self, child_in_parent: &Isometry3<f64>) -> f64 {
        let motion = self.origin.inverse() * child_in_parent;
        match self.kind {
            JointKind::Revolute => {
                let (axis, angle) = motion
                    .rotation
                    .axis_angle()
                    .map(|(a, t)| (a.into_inner(), t))
                    .unwrap_or((*self.axis, 0.0));
                // axis_angle's angle is in [0, pi] about a signed axis: project onto ours.
                angle * axis.dot(&self.axis).signum()
            }
            JointKind::Prismatic => motion.translation.vector.dot(&self.axis),
            JointKind::Fixed => 0.0,
        }
    }
}

/// Whether every number of `pose` (translation and quaternion) is finite.
fn pose_is_finite(pose: &Isometry3<f64>) -> bool {
    pose.translation.vector.iter().all(|c| c.is_finite())
        && pose.rotation.coords.iter().all(|c| c.is_finite())
}

/// A whole articulated object.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectSpec {
    /// Task or file name.
    pub name: String,
    /// Links; `root` has no parent joint.
    pub links: Vec<LinkSpec>,
    /// Joints, every parent before its children (checked by [`validate`](Self::validate)).
    pub joints: Vec<JointSpec>,
    /// The root link.
    pub root: usize,
}

impl ObjectSpec {
    /// Checks that the links form a tree from `root`, joints ordered parents first, and that
    /// every number is usable.
    pub fn validate(&self) -> Result<()> {
        let n = self.links.len();
        let bad = |msg: String| {
            Err(OrigamiError::invalid(format!(
                "object {}: {msg}",
                self.name
            )))
        };
        if n == 0 {
            return bad("has no links".into());
        }
        if self.root >= n {
            return bad(format!("root {} out of {n} links", self.root));
        }
        for l in &self.links {
            if !(l.mass_kg.is_finite() && l.mass_kg > 0.0) {
                return bad(format!("link {}: mass {} kg", l.name, l.mass_kg));
            }
            if !(l.friction.is_finite() && l.friction >= 0.0) {
                return bad(format!("link {}: friction {}", l.name, l.friction));
            }
            if l.shapes.is_empty() {
                return bad(format!("link {} has no collision shape", l.name));
            }
            if let Some(p) = l.shapes.iter().find_map(ShapeSpec::problem) {
                return bad(format!("link {}: {p}", l.name));
            }
        }
        if self.joints.len() + 1 != n {
            return bad(format!(
                "{} joints for {n} links (a tree needs {})",
                self.joints.len(),
                n - 1
            ));
        }
        let mut posed = vec![false; n];
        posed[self.root] = true;
        for j in &self.joints {
            if j.parent >= n || j.child >= n {
                return bad(format!("joint {}: link index out of range", j.name));
            }
            if !posed[j.parent] {
                return bad(format!(
                    "joint {}: parent {} not reached before it",
                    j.name, j.parent
                ));
            }
            if posed[j.child] {
                return bad(format!(
                    "joint {}: child {} already has a parent",
                    j.name, j.child
                ));
            }
            posed[j.child] = true;
            if !pose_is_finite(&j.origin) {
                return bad(format!("joint {}: origin {} not finite", j.name, j.origin));
            }
            if let Some([lo, hi]) = j.limits
                && !(lo.is_finite() && hi.is_finite() && lo <= hi)
            {
                return bad(format!("joint {}: limits [{lo}, {hi}]", j.name));
            }
            if !(j.friction.is_finite()
                && j.friction >= 0.0
                && j.damping.is_finite()
                && j.damping >= 0.0)
            {
                return bad(format!(
                    "joint {}: friction {} / damping {}",
                    j.name, j.friction, j.damping
                ));
            }
        }
        Ok(())
    }

    /// Indices in `joints` of the moving joints: the order of q everywhere.
    pub fn moving_joints(&self) -> Vec<usize> {
        (0..self.joints.len())
            .filter(|&i| self.joints[i].kind != JointKind::Fixed)
            .collect()
    }

    /// Number of entries of q.
    pub fn dof(&self) -> usize {
        self.joints
            .iter()
            .filter(|j| j.kind != JointKind::Fixed)
            .count()
    }

    /// Limits of every entry of q; continuous joints get [-pi, pi].
    pub fn q_limits(&self) -> Vec<[f64; 2]> {
        self.joints
            .iter()
            .filter(|j| j.kind != JointKind::Fixed)
            .map(|j| {
                j.limits
                    .unwrap_or([-std::f64::consts::PI, std::f64::consts::PI])
            })
            .collect()
    }

    /// World poses of every link frame with the root at `root_pose` and joint positions `q`.
    pub fn link_poses(&self, root_pose: &Isometry3<f64>, q: &[f64]) -> Result<Vec<Isometry3<f64>>> {
        if q.len() != self.dof() {
            return Err(OrigamiError::invalid(format!(
                "object {}: q has {} entries, expected {}",
                self.name,
                q.len(),
                self.dof()
            )));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(OrigamiError::invalid(format!(
                "object {}: q[{i}] is not finite",
                self.name
            )));
        }
        if !pose_is_finite(root_pose) {
            return Err(OrigamiError::invalid(format!(
                "object {}: root pose {root_pose} is not finite",
                self.name
            )));
        }
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        poses[self.root] = *root_pose;
        let mut k = 0;
        for j in &self.joints {
            let qj = if j.kind == JointKind::Fixed {
                0.0
            } else {
                k += 1;
                q[k - 1]
            };
            poses[j.child] = poses[j.parent] * j.child_in_parent(qj);
        }
        Ok(poses)
    }

    /// Joint positions read back from link poses (inverse of [`link_poses`](Self::link_poses)).
    pub fn configuration_of(&self, poses: &[Isometry3<f64>]) -> Vec<f64> {
        self.joints
            .iter()
            .filter(|j| j.kind != JointKind::Fixed)
            .map(|j| j.position_of(&(poses[j.parent].inverse() * poses[j.child])))
            .collect()
    }

    /// A point on joint `j`'s axis (its frame origin) and its direction, in the world, with the
    /// parent link at `parent_pose`.
    pub fn joint_axis_world(
        &self,
        j: usize,
        parent_pose: &Isometry3<f64>,
    ) -> (Point3<f64>, Unit<Vector3<f64>>) {
        let frame = parent_pose * self.joints[j].origin;
        (
            Point3::from(frame.translation.vector),
            frame.rotation * self.joints[j].axis,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_links(kind: JointKind) -> ObjectSpec {
        let link = |name: &str| LinkSpec {
            name: name.into(),
            mass_kg: 0.1,
            friction: 0.5,
            shapes: vec![ShapeSpec::cuboid([0.05, 0.0, 0.0], [0.05, 0.01, 0.01])],
        };
        ObjectSpec {
            name: "pair".into(),
            links: vec![link("a"), link("b")],
            joints: vec![JointSpec {
                name: "j".into(),
                parent: 0,
                child: 1,
                kind,
                origin: Isometry3::from_parts(
                    Translation3::new(0.1, 0.0, 0.0),
                    UnitQuaternion::from_euler_angles(0.2, 0.0, 0.4),
                ),
                axis: Vector3::z_axis(),
                limits: Some([-1.0, 1.0]),
                friction: 0.0,
                damping: 0.0,
            }],
            root: 0,
        }
    }

    #[test]
    fn configuration_inverts_forward_kinematics() {
        for kind in [JointKind::Revolute, JointKind::Prismatic] {
            let obj = two_links(kind);
            obj.validate().unwrap();
            let root = Isometry3::from_parts(
                Translation3::new(0.2, 0.1, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 1.3),
            );
            for q in [-0.9, -0.2, 0.0, 0.35, 0.99] {
                let poses = obj.link_poses(&root, &[q]).unwrap();
                let back = obj.configuration_of(&poses);
                assert!((back[0] - q).abs() < 1e-12, "{kind:?}: {q} -> {}", back[0]);
            }
        }
    }

    #[test]
    fn validation_names_the_problem() {
        let mut obj = two_links(JointKind::Revolute);
        obj.joints[0].child = 0;
        let msg = obj.validate().unwrap_err().to_string();
        assert!(msg.contains("already has a parent"), "{msg}");
        let mut obj = two_links(JointKind::Revolute);
        obj.links[1].mass_kg = f64::NAN;
        assert!(obj.validate().unwrap_err().to_string().contains("link b"));
        let obj = two_links(JointKind::Revolute);
        assert!(obj.link_poses(&Isometry3::identity(), &[f64::NAN]).is_err());
    }
}
