//! origami-core: kinematic structure discovery from keypoint tracks (the ORIGAMI estimator),
//! online joint-position estimation, and the vocabulary the other origami-rs crates share.
//!
//! Data flows one way: [`Tracks`] -> [`estimator::discover`] -> [`KinematicModel`] ->
//! [`estimator::OnlineEstimator`] -> q.

pub mod arm;
pub mod camera;
pub mod depth;
pub mod env;
pub mod error;
pub mod estimator;
pub mod fsutil;
pub mod image;
pub mod lift;
pub mod metrics;
pub mod model;
pub mod npz;
pub mod synth;
pub mod tracks;
pub mod tracks2d;
pub mod truth;
pub mod urdf;

pub use camera::Intrinsics;
pub use error::{OrigamiError, Result};
pub use model::{Joint, JointType, KinematicModel, Link, QEstimates};
pub use tracks::Tracks;
pub use truth::Truth;
