//! origami-core: kinematic structure discovery from keypoint tracks (the ORIGAMI estimator),
//! online joint-position estimation, and the vocabulary the other origami-rs crates share.
//!
//! Data flows one way: [`Tracks`] -> [`estimator::discover`] -> [`KinematicModel`] ->
//! [`estimator::OnlineEstimator`] -> q.

pub mod camera;
pub mod error;
pub mod fsutil;
pub mod model;
pub mod synth;
pub mod tracks;
pub mod truth;

pub use camera::Intrinsics;
pub use error::{OrigamiError, Result};
pub use model::{Joint, JointType, KinematicModel, Link, QEstimates};
pub use tracks::Tracks;
pub use truth::Truth;
