//! origami-sim: the folding-ruler and utility-knife tasks of ORIGAMI §IV-A in Rapier, with the
//! LeRobot SO-101 arm of `origami_core::arm`.
//!
//! - [`scene`]: the world (table, arm, object), its queries and its physics step.
//! - [`object`]: articulated objects as data; [`objects`]: the ruler and the knives.
//! - [`perception`]: the simulated depth camera and point tracker, the demonstration
//!   recorder and the camera-based observation modes.
//! - [`config`]: physics, table, camera and domain-randomisation settings.
//! - [`convert`]: the one place where nalgebra (origami) meets glam (Rapier).

pub mod config;
pub mod convert;
pub mod object;
pub mod objects;
pub mod perception;
pub mod scene;

pub use config::{CONTROL_DT_S, CameraConfig, PhysicsConfig, Randomisation, SceneConfig};
pub use object::{JointKind, JointSpec, LinkSpec, ObjectSpec, ShapeSpec};
pub use objects::Task;
pub use scene::{BlowUp, Scene, SceneBody};
