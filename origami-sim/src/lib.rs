//! origami-sim: the folding-ruler and utility-knife tasks of ORIGAMI §IV-A in Rapier, with the
//! LeRobot SO-101 arm of `origami_core::arm`.
//!
//! - [`scene`]: the world (table, arm, object), its queries and its physics step.
//! - [`object`]: articulated objects as data; [`objects`]: the ruler and the knives.
//! - [`mod@env`]: the Gymnasium-style [`SimEnv`] (origami-core's `Env`), its tasks and rewards, the
//!   observation extension point and the thread-pool vector env.
//! - [`perception`]: the simulated depth camera and point tracker, the demonstration
//!   recorder and the camera-based observation modes.
//! - [`config`]: physics, table, camera and domain-randomisation settings.
//! - [`urdf`]: PartNet-Mobility style `mobility.urdf` files with OBJ meshes as objects.
//! - [`render`]: the headless wgpu RGB-D renderer of scenes (offscreen, batched).
//! - [`convert`]: the one place where nalgebra (origami) meets glam (Rapier).

#![warn(missing_docs)]
pub mod config;
pub mod convert;
pub mod env;
pub mod object;
pub mod objects;
pub mod perception;
pub mod pixels;
pub mod randomise;
pub mod render;
pub mod scene;
pub mod scripted;
pub mod urdf;

pub use config::{CONTROL_DT_S, CameraConfig, PhysicsConfig, Randomisation, SceneConfig};
pub use env::{
    EnvConfig, ObsMode, ObservationSource, ParVecEnv, PlacementKind, SimEnv, TrainingReward,
};
pub use object::{JointKind, JointSpec, LinkSpec, ObjectSpec, ShapeSpec};
pub use objects::Task;
pub use scene::{BlowUp, Scene, SceneBody};
pub use scripted::ScriptedPolicy;
