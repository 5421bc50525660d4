//! Synthetic articulated mechanisms and their keypoint tracks, with ground truth.
//!
//! [`generate()`] builds one of four box-shaped mechanisms ([`MechanismKind`]), moves it through a
//! demonstration as paper §IV-A-d describes (random waypoints, all joints at once, each revolute
//! joint over at least 30 degrees, each prismatic joint over at least 70% of its travel, the
//! root wobbling slightly in a hand), and observes it as a depth camera plus a point tracker
//! would: N keypoints on the surfaces visible in frame 0, invisible when back-facing, occluded,
//! outside the image or dropped out in bursts, with pixel jitter, depth noise and 1 mm depth
//! quantisation. An independent test set of M configurations uses the same keypoints. The
//! ground truth follows `truth.json` (FORMATS.md §4), so an estimator can be scored against it.
//!
//! - [`mechanism`]: boxes, joints, forward kinematics;
//! - [`kinds`]: the ruler, knife, lamp and tree, with their sizes and limits;
//! - [`motion`]: demo trajectories, the excitation rule, the hand-held wobble;
//! - [`view`]: placement on the table and the camera pose;
//! - [`keypoints`]: choosing the keypoints in frame 0;
//! - [`observe`]: visibility and noise; [`faults`]: tracker faults;
//! - [`generate`](mod@generate): the whole pipeline from a kind and a seed.
//!
//! Everything is deterministic in the seed.

pub mod faults;
pub mod generate;
pub mod keypoints;
pub mod kinds;
pub mod mechanism;
pub mod motion;
pub mod observe;
pub mod view;

#[cfg(test)]
mod tests;

pub use faults::{FaultConfig, FaultReport, LongOcclusion, TrackSwap};
pub use generate::{DEMO_FPS, GenerateConfig, Generated, generate};
pub use keypoints::{Keypoint, MIN_POINTS_PER_LINK};
pub use kinds::MechanismKind;
pub use mechanism::{Cuboid, JointSpec, LinkGeometry, Mechanism};
pub use motion::{MIN_PRISMATIC_SHARE, MIN_REVOLUTE_TRAVEL};
pub use observe::{NoiseConfig, NoiseLevel};
