//! The SO-101 kinematic chain: joints, origins, limits, masses and collision envelopes.
//!
//! Numbers are those of `so101_new_calib.urdf` (TheRobotStudio/SO-ARM100, see
//! `../shared/ROBOT.md`): every joint turns about its own z axis, and each joint's zero is the
//! middle of its range.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Number of joints, gripper included (the order of [`JOINTS`]).
pub const NUM_JOINTS: usize = 6;
/// Number of joints that move the tool point (all but the gripper).
pub const ARM_DOF: usize = 5;
/// Number of links: the base and the child of each joint (the order of [`LINKS`]).
pub const NUM_LINKS: usize = 7;
/// Index of the gripper joint in [`JOINTS`].
pub const GRIPPER: usize = 5;

/// No-load speed of an STS3215 at 12 V, about 45 rpm (ROBOT.md), in rad/s.
pub const STS3215_MAX_SPEED_RAD_S: f64 = 45.0 * std::f64::consts::TAU / 60.0;

/// One revolute joint of the chain, as written in the URDF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSpec {
    /// URDF and LeRobot name of the joint (and of its motor).
    pub name: &'static str,
    /// Feetech bus id of the joint's STS3215.
    pub motor_id: u8,
    /// Index in [`LINKS`] of the parent link.
    pub parent: usize,
    /// Index in [`LINKS`] of the child link.
    pub child: usize,
    /// Position of the joint frame in the parent link frame, metres.
    pub origin_xyz_m: [f64; 3],
    /// Orientation of the joint frame in the parent frame, URDF fixed-axis roll, pitch, yaw.
    pub origin_rpy_rad: [f64; 3],
    /// Lower position limit, radians.
    pub lower_rad: f64,
    /// Upper position limit, radians.
    pub upper_rad: f64,
    /// Speed limit used by the IK, rad/s.
    pub max_velocity_rad_s: f64,
}

/// A collision envelope in its link's frame, sized to the real part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CollisionShape {
    /// A capsule: the segment from `a_m` to `b_m` swept by a sphere of `radius_m`.
    Capsule {
        /// First end of the segment, metres, link frame.
        a_m: [f64; 3],
        /// Second end of the segment, metres, link frame.
        b_m: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
    /// An axis-aligned box in the link frame.
    Cuboid {
        /// Centre, metres, link frame.
        center_m: [f64; 3],
        /// Half extents along x, y, z, metres.
        half_extents_m: [f64; 3],
    },
}

/// One rigid link: its name, mass and collision envelope.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkSpec {
    /// URDF name of the link.
    pub name: &'static str,
    /// Mass, kilograms (ROBOT.md).
    pub mass_kg: f64,
    /// Collision envelope in the link frame.
    pub shape: CollisionShape,
}

/// The fixed tool-point frame (`gripper_frame_joint`) on the gripper link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedFrame {
    /// Index in [`LINKS`] of the link carrying the frame.
    pub parent: usize,
    /// Position in the parent link frame, metres.
    pub origin_xyz_m: [f64; 3],
    /// Orientation in the parent frame, URDF roll, pitch, yaw.
    pub origin_rpy_rad: [f64; 3],
}

/// The six joints, base to jaw (LeRobot motor order).
// 3.14159 and 1.5708 are the URDF's own rounded values, kept so FK matches the published model.
#[allow(clippy::approx_constant)]
pub const JOINTS: [JointSpec; NUM_JOINTS] = [
    JointSpec {
        name: "shoulder_pan",
        motor_id: 1,
        parent: 0,
        child: 1,
        origin_xyz_m: [0.0388353, -8.97657e-09, 0.0624],
        origin_rpy_rad: [3.14159, 4.18253e-17, -3.14159],
        lower_rad: -1.91986,
        upper_rad: 1.91986,
        max_velocity_rad_s: STS3215_MAX_SPEED_RAD_S,
    },
    JointSpec {
        name: "shoulder_lift",
        motor_id: 2,
        parent: 1,
        child: 2,
        origin_xyz_m: [-0.0303992, -0.0182778, -0.0542],
        origin_rpy_rad: [-1.5708, -1.5708, 0.0],
        lower_rad: -1.74533,
        upper_rad: 1.74533,
        max_velocity_rad_s: STS3215_MAX_SPEED_RAD_S,
    },
    JointSpec {
        name: "elbow_flex",
        motor_id: 3,
        parent: 2,
        child: 3,
        origin_xyz_m: [-0.11257, -0.028, 1.73763e-16],
        origin_rpy_rad: [-3.63608e-16, 8.74301e-16, 1.5708],
        lower_rad: -1.69,
        upper_rad: 1.69,
        max_velocity_rad_s: STS3215_MAX_SPEED_RAD_S,
    },
    JointSpec {
        name: "wrist_flex",
        motor_id: 4,
        parent: 3,
        child: 4,
        origin_xyz_m: [-0.1349, 0.0052, 3.62355e-17],
        origin_rpy_rad: [4.02456e-15, 8.67362e-16, -1.5708],
        lower_rad: -1.65806,
        upper_rad: 1.65806,
        max_velocity_rad_s: STS3215_MAX_SPEED_RAD_S,
    },
    JointSpec {
        name: "wrist_roll",
        motor_id: 5,
        parent: 4,
        child: 5,
        origin_xyz_m: [5.55112e-17, -0.0611, 0.0181],
        origin_rpy_rad: [1.5708, 0.0486795, 3.14159],
        lower_rad: -2.74385,
        upper_rad: 2.84121,
        max_velocity_rad_s: STS3215_MAX_SPEED_RAD_S,
    },
    JointSpec {
        name: "gripper",
        motor_id: 6,
        parent: 5,
        child: 6,
        origin_xyz_m: [0.0202, 0.0188, -0.0234],
        origin_rpy_rad: [1.5708, -5.24284e-08, -1.41553e-15],
        lower_rad: -0.174533,
        upper_rad: 1.74533,
        max_velocity_rad_s: STS3215_MAX_SPEED_RAD_S,
    },
];

/// The tool point: between the jaw tips, on the gripper link.
#[allow(clippy::approx_constant)]
pub const TOOL: FixedFrame = FixedFrame {
    parent: 5,
    origin_xyz_m: [-0.0079, -0.000218121, -0.0981274],
    origin_rpy_rad: [0.0, 3.14159, 0.0],
};

// Envelopes: each moving link's capsule runs from its own joint to the next joint origin (the
// offsets above), so its length is the real link's; radii follow the STS3215 body
// (45 x 24 x 32 mm) that every link carries or wraps. The base is the printed foot around the
// pan motor. They are convex envelopes for contact, not meshes.
/// The seven links, base first; link `i + 1` is the child of joint `i`.
pub const LINKS: [LinkSpec; NUM_LINKS] = [
    LinkSpec {
        name: "base_link",
        mass_kg: 0.147,
        shape: CollisionShape::Cuboid {
            center_m: [0.0388, 0.0, 0.031],
            half_extents_m: [0.045, 0.045, 0.031],
        },
    },
    LinkSpec {
        name: "shoulder_link",
        mass_kg: 0.100,
        shape: CollisionShape::Capsule {
            a_m: [0.0, 0.0, 0.0],
            b_m: [-0.0303992, -0.0182778, -0.0542],
            radius_m: 0.025,
        },
    },
    LinkSpec {
        name: "upper_arm_link",
        mass_kg: 0.103,
        shape: CollisionShape::Capsule {
            a_m: [0.0, 0.0, 0.0],
            b_m: [-0.11257, -0.028, 0.0],
            radius_m: 0.02,
        },
    },
    LinkSpec {
        name: "lower_arm_link",
        mass_kg: 0.104,
        shape: CollisionShape::Capsule {
            a_m: [0.0, 0.0, 0.0],
            b_m: [-0.1349, 0.0052, 0.0],
            radius_m: 0.018,
        },
    },
    LinkSpec {
        name: "wrist_link",
        mass_kg: 0.079,
        shape: CollisionShape::Capsule {
            a_m: [0.0, 0.0, 0.0],
            b_m: [0.0, -0.0611, 0.0181],
            radius_m: 0.018,
        },
    },
    LinkSpec {
        name: "gripper_link",
        mass_kg: 0.087,
        // Wrist-roll motor down to the fixed jaw's tip at the tool point.
        shape: CollisionShape::Capsule {
            a_m: [0.0, 0.0, 0.0],
            b_m: [-0.0079, -0.000218121, -0.0981274],
            radius_m: 0.016,
        },
    },
    LinkSpec {
        name: "moving_jaw_so101_v1_link",
        mass_kg: 0.012,
        // From the jaw pivot to the point next to the tool point at q = 0: the gripper-frame
        // vector (-0.0202, -0.019, -0.0746) expressed in the jaw frame (R = Rx(pi/2)).
        shape: CollisionShape::Capsule {
            a_m: [0.0, 0.0, 0.0],
            b_m: [-0.0202, -0.0746, 0.019],
            radius_m: 0.008,
        },
    },
];

/// URDF `rpy` as a rotation: fixed axes X, Y, Z, so R = Rz(yaw) Ry(pitch) Rx(roll).
pub fn rpy_rotation(rpy_rad: [f64; 3]) -> Rotation3<f64> {
    let [r, p, y] = rpy_rad;
    Rotation3::from_axis_angle(&Vector3::z_axis(), y)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), p)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), r)
}

/// A URDF `<origin xyz rpy>` as a rigid transform (child frame in the parent frame).
pub fn origin_isometry(xyz_m: [f64; 3], rpy_rad: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz_m[0], xyz_m[1], xyz_m[2]),
        UnitQuaternion::from_rotation_matrix(&rpy_rotation(rpy_rad)),
    )
}

/// The SO-101 model: the chain of [`JOINTS`] with its origins precomputed.
#[derive(Clone, Debug)]
pub struct So101 {
    pub(crate) origins: [Isometry3<f64>; NUM_JOINTS],
    pub(crate) tool: Isometry3<f64>,
}

impl Default for So101 {
    fn default() -> Self {
        Self::new()
    }
}

impl So101 {
    /// The arm of the URDF.
    pub fn new() -> Self {
        Self {
            origins: JOINTS.map(|j| origin_isometry(j.origin_xyz_m, j.origin_rpy_rad)),
            tool: origin_isometry(TOOL.origin_xyz_m, TOOL.origin_rpy_rad),
        }
    }

    /// The joint table.
    pub fn joints(&self) -> &'static [JointSpec; NUM_JOINTS] {
        &JOINTS
    }

    /// The link table.
    pub fn links(&self) -> &'static [LinkSpec; NUM_LINKS] {
        &LINKS
    }

    /// Joint `j`'s frame at q = 0 in its parent link frame.
    pub fn joint_origin(&self, j: usize) -> Option<&Isometry3<f64>> {
        self.origins.get(j)
    }

    /// The tool-point frame in the gripper link frame.
    pub fn tool_origin(&self) -> &Isometry3<f64> {
        &self.tool
    }

    /// Lower position limits, radians, [`JOINTS`] order.
    pub fn lower_rad(&self) -> [f64; NUM_JOINTS] {
        JOINTS.map(|j| j.lower_rad)
    }

    /// Upper position limits, radians, [`JOINTS`] order.
    pub fn upper_rad(&self) -> [f64; NUM_JOINTS] {
        JOINTS.map(|j| j.upper_rad)
    }

    /// Total mass of the links, kilograms.
    pub fn total_mass_kg(&self) -> f64 {
        LINKS.iter().map(|l| l.mass_kg).sum()
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        JOINTS.iter().position(|j| j.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_is_fixed_axis_xyz() {
        // Independent: roll pi/2 sends y to z; then yaw pi/2 sends x to y.
        let r = rpy_rotation([
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ]);
        let y = r * Vector3::y();
        assert!((y - Vector3::z()).norm() < 1e-12, "{y}");
        let x = r * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "{x}");
    }

    #[test]
    fn tables_are_consistent() {
        let arm = So101::new();
        assert!((arm.total_mass_kg() - 0.632).abs() < 1e-9);
        for (i, j) in JOINTS.iter().enumerate() {
            assert_eq!(j.child, i + 1);
            assert!(j.parent < j.child);
            assert!(j.lower_rad < j.upper_rad);
            assert_eq!(j.motor_id as usize, i + 1);
            assert_eq!(arm.joint_index(j.name), Some(i));
        }
        assert_eq!(JOINTS[GRIPPER].name, "gripper");
        assert!((STS3215_MAX_SPEED_RAD_S - 4.712_388_98).abs() < 1e-6);
    }
}
