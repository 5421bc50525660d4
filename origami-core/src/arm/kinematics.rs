//! Forward kinematics of every link frame and the tool point, and the tool point's geometric
//! Jacobian. Everything is expressed in the base frame; nothing allocates.

use super::chain::{ARM_DOF, NUM_JOINTS, NUM_LINKS, So101};
use crate::error::{OrigamiError, Result};
use nalgebra::{Isometry3, Point3, SMatrix, Translation3, Unit, UnitQuaternion, Vector3};

/// Geometric Jacobian of the tool point over the arm joints: rows 0..3 map joint rates (rad/s)
/// to the tool point's linear velocity (m/s), rows 3..6 to its angular velocity (rad/s), both
/// in the base frame.
pub type ToolJacobian = SMatrix<f64, 6, ARM_DOF>;

/// Poses of every link frame and of the tool point, in the base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmFrames {
    /// Link frames, base first: `links[j + 1]` is joint `j`'s frame turned by `q[j]`.
    pub links: [Isometry3<f64>; NUM_LINKS],
    /// The tool-point frame.
    pub tool: Isometry3<f64>,
}

impl ArmFrames {
    /// Position of joint `j`'s axis point (its frame origin), metres.
    pub fn joint_position_m(&self, j: usize) -> Point3<f64> {
        Point3::from(self.links[j + 1].translation.vector)
    }

    /// Direction of joint `j`'s axis (its frame's z), unit vector.
    pub fn joint_axis(&self, j: usize) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(self.links[j + 1].rotation * Vector3::z())
    }

    /// Position of the tool point, metres.
    pub fn tool_position_m(&self) -> Point3<f64> {
        Point3::from(self.tool.translation.vector)
    }
}

/// Checks that `q` holds one finite angle per joint.
pub(crate) fn check_q(q_rad: &[f64]) -> Result<()> {
    if q_rad.len() != NUM_JOINTS {
        return Err(OrigamiError::invalid(format!(
            "SO-101 joint vector has {} entries, expected {NUM_JOINTS}",
            q_rad.len()
        )));
    }
    if let Some(i) = q_rad.iter().position(|v| !v.is_finite()) {
        return Err(OrigamiError::invalid(format!(
            "SO-101 joint {i} angle is not finite ({})",
            q_rad[i]
        )));
    }
    Ok(())
}

impl So101 {
    /// Poses of all links and the tool point at joint angles `q_rad` (six, radians).
    pub fn forward(&self, q_rad: &[f64]) -> Result<ArmFrames> {
        check_q(q_rad)?;
        Ok(self.forward_unchecked(q_rad))
    }

    /// Pose of the tool point at `q_rad`.
    pub fn tool_pose(&self, q_rad: &[f64]) -> Result<Isometry3<f64>> {
        Ok(self.forward(q_rad)?.tool)
    }

    /// Geometric Jacobian of the tool point at `q_rad` (the gripper does not move it).
    pub fn tool_jacobian(&self, q_rad: &[f64]) -> Result<ToolJacobian> {
        check_q(q_rad)?;
        Ok(jacobian_of(&self.forward_unchecked(q_rad)))
    }

    /// Forward kinematics of a vector already checked by [`check_q`].
    pub(crate) fn forward_unchecked(&self, q_rad: &[f64]) -> ArmFrames {
        let mut links = [Isometry3::identity(); NUM_LINKS];
        for (j, origin) in self.origins.iter().enumerate() {
            // Every joint turns about its own z axis, after its fixed origin.
            let turn = Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q_rad[j]),
            );
            links[j + 1] = links[j] * origin * turn;
        }
        let tool = links[super::chain::TOOL.parent] * self.tool;
        ArmFrames { links, tool }
    }
}

/// The tool Jacobian from frames already computed: column j is (z_j x (p_tool - p_j), z_j).
pub(crate) fn jacobian_of(frames: &ArmFrames) -> ToolJacobian {
    let p = frames.tool.translation.vector;
    let mut jac = ToolJacobian::zeros();
    for j in 0..ARM_DOF {
        let z = frames.joint_axis(j).into_inner();
        let lin = z.cross(&(p - frames.links[j + 1].translation.vector));
        jac.fixed_view_mut::<3, 1>(0, j).copy_from(&lin);
        jac.fixed_view_mut::<3, 1>(3, j).copy_from(&z);
    }
    jac
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::chain::JOINTS;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_q(rng: &mut ChaCha8Rng) -> [f64; NUM_JOINTS] {
        JOINTS.map(|j| rng.random_range(j.lower_rad..j.upper_rad))
    }

    #[test]
    fn fk_at_zero_matches_robot_md() {
        // ROBOT.md "Check for forward kinematics at q = 0": joint positions (m) and axes.
        let expected: [([f64; 3], [f64; 3]); ARM_DOF] = [
            ([0.0388, 0.0, 0.0624], [0.0, 0.0, -1.0]),
            ([0.0692, -0.0183, 0.1166], [0.0, 1.0, 0.0]),
            ([0.0972, -0.0183, 0.2292], [0.0, 1.0, 0.0]),
            ([0.2321, -0.0183, 0.2344], [0.0, 1.0, 0.0]),
            ([0.2932, -0.0002, 0.2344], [-1.0, 0.0, 0.0]),
        ];
        let f = So101::new().forward(&[0.0; NUM_JOINTS]).unwrap();
        for (j, (p, a)) in expected.iter().enumerate() {
            let err_m = (f.joint_position_m(j) - Point3::from(*p)).norm();
            assert!(err_m < 1e-4, "joint {j}: position off by {err_m} m");
            let cos = f.joint_axis(j).dot(&Vector3::from(*a)).clamp(-1.0, 1.0);
            let err_deg = cos.acos().to_degrees();
            assert!(err_deg < 0.01, "joint {j}: axis off by {err_deg} deg");
        }
        let err_m = (f.tool_position_m() - Point3::new(0.3914, 0.0, 0.2265)).norm();
        assert!(err_m < 1e-4, "tool point off by {err_m} m");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = So101::new();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let h = 1e-6;
        for _ in 0..50 {
            let q = random_q(&mut rng);
            let jac = arm.tool_jacobian(&q).unwrap();
            let t0 = arm.tool_pose(&q).unwrap();
            for j in 0..ARM_DOF {
                let (mut qp, mut qm) = (q, q);
                qp[j] += h;
                qm[j] -= h;
                let (tp, tm) = (arm.tool_pose(&qp).unwrap(), arm.tool_pose(&qm).unwrap());
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                // Angular rate from the rotation between the two perturbed poses.
                let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let col = jac.column(j);
                assert!((col.fixed_rows::<3>(0) - v).norm() < 1e-7, "linear col {j}");
                assert!(
                    (col.fixed_rows::<3>(3) - w).norm() < 1e-7,
                    "angular col {j}"
                );
            }
            // The gripper does not move the tool point.
            let mut qg = q;
            qg[5] += 0.3;
            let tg = arm.tool_pose(&qg).unwrap();
            assert!((tg.translation.vector - t0.translation.vector).norm() < 1e-15);
        }
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let arm = So101::new();
        assert!(arm.forward(&[0.0; 5]).unwrap_err().is_bad_input());
        let mut q = [0.0; NUM_JOINTS];
        q[2] = f64::NAN;
        assert!(arm.tool_jacobian(&q).unwrap_err().is_bad_input());
        q[2] = f64::INFINITY;
        assert!(arm.tool_pose(&q).unwrap_err().is_bad_input());
    }

    #[test]
    fn jaw_follows_gripper_joint() {
        let arm = So101::new();
        let mut q = [0.0; NUM_JOINTS];
        q[5] = 1.0;
        let f = arm.forward(&q).unwrap();
        let rel = f.links[5].inverse() * f.links[6];
        // The jaw turns about the gripper joint's axis by exactly q[5].
        let base = arm.joint_origin(5).unwrap();
        let turn = base.inverse() * rel;
        assert!((turn.rotation.angle() - 1.0).abs() < 1e-12);
        assert!(turn.translation.vector.norm() < 1e-12);
    }
}
