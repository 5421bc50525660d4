//! The LeRobot SO-101 arm model shared by the simulator and the hardware: the kinematic chain
//! ([`chain`]), forward kinematics and the tool Jacobian ([`kinematics`]), differential IK as a
//! clarabel QP ([`ik`]) and the mapping between STS3215 counts and joint radians
//! ([`calibration`]).

pub mod calibration;
pub mod chain;
pub mod ik;
pub mod kinematics;

pub use calibration::{
    ArmCalibration, COUNTS_PER_REV, JOINT_CONVENTIONS, JointConvention, JointMapping,
    MotorCalibration, RawMapping,
};
pub use chain::{
    ARM_DOF, CollisionShape, FixedFrame, GRIPPER, JOINTS, JointSpec, LINKS, LinkSpec, NUM_JOINTS,
    NUM_LINKS, So101, TOOL,
};
pub use ik::{IkConfig, IkReach, IkSolver, IkStatus, IkStep, ReachStatus};
pub use kinematics::{ArmFrames, ToolJacobian};
