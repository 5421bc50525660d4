//! origami-core: kinematic structure discovery from keypoint tracks (the ORIGAMI estimator),
//! online joint-position estimation, and the vocabulary the other origami-rs crates share.
//!
//! Data flows one way: [`Tracks`] -> [`estimator::discover`] -> [`KinematicModel`] ->
//! [`estimator::OnlineEstimator`] -> q.

#![warn(missing_docs)]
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

/// An angle wrapped into (-π, π], rad: the one convention for headings and angle differences
/// across the crates (relabelled goals, root displacements, q metrics).
pub fn wrap_angle<T: nalgebra::RealField + Copy>(x: T) -> T {
    let tau = T::two_pi();
    let y = x - tau * (x / tau).round();
    if y <= -T::pi() { y + tau } else { y }
}

#[cfg(test)]
mod wrap_tests {
    use super::wrap_angle;
    use std::f64::consts::PI;

    #[test]
    fn angles_wrap_into_the_half_open_circle() {
        for (x, want) in [
            (0.0, 0.0),
            (3.0, 3.0),
            (-3.0, -3.0),
            (6.0, 6.0 - 2.0 * PI),
            (-6.0, 2.0 * PI - 6.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (7.0 + 4.0 * PI, 7.0 - 2.0 * PI),
        ] {
            let got = wrap_angle(x);
            assert!((got - want).abs() < 1e-12, "{x}: {got} vs {want}");
            assert!(got > -PI && got <= PI, "{x}: {got}");
        }
        let got = wrap_angle(-6.0f32);
        assert!(
            (got - (2.0 * std::f32::consts::PI - 6.0)).abs() < 1e-6,
            "{got}"
        );
        assert_eq!(wrap_angle(-std::f32::consts::PI), std::f32::consts::PI);
    }
}
