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

/// Angles (rad) without 2π jumps, ordered as given: cut at the largest gap around the circle
/// (no truth or time order needed). Where the samples already span less than π they are
/// returned unchanged (the wrap-around gap is then necessarily the largest).
pub fn unwrap_circular(v: &[f64]) -> Vec<f64> {
    use std::f64::consts::{PI, TAU};
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if hi - lo <= PI {
        return v.to_vec();
    }
    let w: Vec<f64> = v.iter().map(|&x| wrap_angle(x)).collect();
    let mut s = w.clone();
    s.sort_by(f64::total_cmp);
    let (mut cut, mut widest) = (None, s[0] + TAU - s[s.len() - 1]);
    for (k, p) in s.windows(2).enumerate() {
        if p[1] - p[0] > widest {
            (cut, widest) = (Some(k), p[1] - p[0]);
        }
    }
    match cut {
        None => w,
        Some(k) => w
            .iter()
            .map(|&x| if x <= s[k] { x + TAU } else { x })
            .collect(),
    }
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
