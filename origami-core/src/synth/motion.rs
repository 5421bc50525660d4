//! Demonstration motion (paper §IV-A-d): random waypoints, all joints moving at once, smooth
//! minimum-jerk segments, a check of the excitation rule; the hand-held wobble of the root; and
//! the independent test configurations.

use super::mechanism::{JointSpec, Mechanism};
use crate::error::{OrigamiError, Result};
use crate::model::JointType;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

/// Least travel (max - min of q) of every revolute joint over the demo: the paper's 30 degrees.
pub const MIN_REVOLUTE_TRAVEL: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// Least share of its range every prismatic joint must travel over the demo.
pub const MIN_PRISMATIC_SHARE: f64 = 0.7;
/// Waypoints keep this share of the range away from each limit, so the demo never rests on a stop.
const LIMIT_MARGIN: f64 = 0.02;
/// Consecutive waypoints of a joint differ by at least this share of its range, so that every
/// joint moves in every segment (simultaneous motion, not one joint at a time).
const MIN_STEP_SHARE: f64 = 0.15;
/// The start waypoint lies within this share of the range of the kind's rest configuration.
const START_SPREAD: f64 = 0.15;
/// Amplitude of the root's hand-held translation per axis (m).
pub const WOBBLE_TRANSLATION: f64 = 0.003;
/// Amplitude of the root's hand-held rotation per axis (rad): 1.5 degrees.
pub const WOBBLE_ROTATION: f64 = 1.5 * std::f64::consts::PI / 180.0;

/// The travel the excitation rule asks of a joint (rad or m).
pub fn required_travel(joint: &JointSpec) -> f64 {
    match joint.joint_type {
        JointType::Revolute => MIN_REVOLUTE_TRAVEL,
        JointType::Prismatic => MIN_PRISMATIC_SHARE * joint.range(),
    }
}

/// The first joint of a T x J trajectory that travels less than the excitation rule asks:
/// `(joint, travel, required)`; None when every joint is excited enough.
pub fn excitation_shortfall(mech: &Mechanism, q: &[Vec<f64>]) -> Option<(usize, f64, f64)> {
    mech.joints.iter().enumerate().find_map(|(j, spec)| {
        let (lo, hi) = q
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), row| {
                (lo.min(row[j]), hi.max(row[j]))
            });
        let travel = hi - lo;
        (travel < required_travel(spec)).then_some((j, travel, required_travel(spec)))
    })
}

/// Number of waypoints of a demo of `num_frames` frames: one about every 50 frames (~1.7 s at 30
/// fps), between 3 and 8.
fn waypoint_count(num_frames: usize) -> usize {
    (num_frames / 50 + 1).clamp(3, 8)
}

/// Frames at which the waypoints are reached: 0 and T - 1 at the ends, inner ones jittered by up
/// to a fifth of a segment so that segments differ in duration.
fn waypoint_frames(num_frames: usize, count: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let seg = (num_frames - 1) as f64 / (count - 1) as f64;
    let mut frames: Vec<usize> = (0..count)
        .map(|k| {
            let jitter = if k == 0 || k + 1 == count {
                0.0
            } else {
                rng.random_range(-0.2..0.2) * seg
            };
            ((k as f64 * seg + jitter).round() as usize).min(num_frames - 1)
        })
        .collect();
    // Rounding may collapse neighbours on very short demos; keep them strictly increasing.
    for k in 1..count {
        frames[k] = frames[k].max(frames[k - 1] + 1);
    }
    frames
}

/// Waypoint values of one joint that satisfy the excitation rule, starting near `rest`.
fn joint_waypoints(
    spec: &JointSpec,
    rest: f64,
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f64>> {
    let range = spec.range();
    let (lo, hi) = (
        spec.limits[0] + LIMIT_MARGIN * range,
        spec.limits[1] - LIMIT_MARGIN * range,
    );
    // A little more than the rule asks, so the check never hinges on rounding.
    let need = required_travel(spec) * 1.05;
    if need > hi - lo {
        return Err(OrigamiError::invalid(format!(
            "joint {} -> {} has range {range:.3}, too small to travel the required {need:.3}",
            spec.parent, spec.child
        )));
    }
    let min_step = MIN_STEP_SHARE * range;
    for _ in 0..1000 {
        let mut w =
            vec![(rest + rng.random_range(-START_SPREAD..START_SPREAD) * range).clamp(lo, hi)];
        while w.len() < count {
            let prev = w[w.len() - 1];
            let next = rng.random_range(lo..hi);
            if (next - prev).abs() >= min_step {
                w.push(next);
            }
        }
        let (a, b) = w
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        if b - a >= need {
            return Ok(w);
        }
    }
    Err(OrigamiError::Numerical(format!(
        "no excited waypoints found for joint {} -> {}",
        spec.parent, spec.child
    )))
}

/// Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5: zero velocity and acceleration at both ends, so
/// the motion is smooth across waypoints and never overshoots them (so never leaves the limits).
fn min_jerk(s: f64) -> f64 {
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// A demo of `num_frames` frames (T x J, frame-major) through random waypoints that start near
/// `rest`; every joint moves in every segment and meets the excitation rule.
pub fn demo_trajectory(
    mech: &Mechanism,
    rest: &[f64],
    num_frames: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Vec<f64>>> {
    if rest.len() != mech.num_joints() || num_frames < 3 {
        return Err(OrigamiError::invalid(
            "demo_trajectory needs one rest value per joint and T >= 3",
        ));
    }
    let count = waypoint_count(num_frames);
    let frames = waypoint_frames(num_frames, count, rng);
    let waypoints: Vec<Vec<f64>> = mech
        .joints
        .iter()
        .zip(rest)
        .map(|(spec, &r)| joint_waypoints(spec, r, count, rng))
        .collect::<Result<_>>()?;
    let mut q = vec![vec![0.0; mech.num_joints()]; num_frames];
    for k in 0..count - 1 {
        let (t0, t1) = (frames[k], frames[k + 1]);
        for (t, row) in q.iter_mut().enumerate().take(t1 + 1).skip(t0) {
            let s = min_jerk((t - t0) as f64 / (t1 - t0) as f64);
            for (j, w) in waypoints.iter().enumerate() {
                row[j] = w[k] + (w[k + 1] - w[k]) * s;
            }
        }
    }
    Ok(q)
}

/// Joint values drawn uniformly within the limits, `count` x J.
pub fn test_configurations(mech: &Mechanism, count: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    (0..count)
        .map(|_| {
            mech.joints
                .iter()
                .map(|j| rng.random_range(j.limits[0]..j.limits[1]))
                .collect()
        })
        .collect()
}

/// A smooth random signal of the demo's progress s in [0, 1]: three sinusoids of 0.5 to 2
/// cycles per demo, bounded by the amplitude.
#[derive(Clone, Debug)]
struct Signal {
    terms: [(f64, f64, f64); 3],
}

impl Signal {
    fn sample(amplitude: f64, rng: &mut ChaCha8Rng) -> Self {
        let w: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.2..1.0));
        let sum: f64 = w.iter().sum();
        let terms = w.map(|wk| {
            (
                amplitude * wk / sum,
                rng.random_range(0.5..2.0),
                rng.random_range(0.0..TAU),
            )
        });
        Self { terms }
    }

    fn at(&self, s: f64) -> f64 {
        self.terms
            .iter()
            .map(|&(a, f, phi)| a * (TAU * f * s + phi).sin())
            .sum()
    }
}

/// The slow, small motion of the root while a person holds it: a few millimetres and about a
/// degree or two, about a pivot in the root link (where the hand is).
#[derive(Clone, Debug)]
pub struct HandWobble {
    pivot: Vector3<f64>,
    translation: [Signal; 3],
    rotation: [Signal; 3],
}

impl HandWobble {
    /// A random wobble about `pivot` (root link frame) with the module's amplitudes.
    pub fn sample(pivot: Vector3<f64>, rng: &mut ChaCha8Rng) -> Self {
        let translation = std::array::from_fn(|_| Signal::sample(WOBBLE_TRANSLATION, rng));
        let rotation = std::array::from_fn(|_| Signal::sample(WOBBLE_ROTATION, rng));
        Self {
            pivot,
            translation,
            rotation,
        }
    }

    /// The root's displacement (root frame at rest -> root frame now) at demo progress `s` in [0, 1].
    pub fn at(&self, s: f64) -> Isometry3<f64> {
        let d = Vector3::from(std::array::from_fn(|k| self.translation[k].at(s)));
        let r = UnitQuaternion::from_scaled_axis(Vector3::from(std::array::from_fn(|k| {
            self.rotation[k].at(s)
        })));
        let to_pivot = Translation3::from(self.pivot);
        Translation3::from(d)
            * to_pivot
            * Isometry3::from_parts(Translation3::identity(), r)
            * to_pivot.inverse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::MechanismKind;
    use rand::SeedableRng;

    #[test]
    fn demo_is_excited_smooth_and_within_limits() {
        for kind in MechanismKind::ALL {
            let m = kind.mechanism();
            for seed in 0..20 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let q = demo_trajectory(&m, &kind.rest_configuration(), 250, &mut rng).unwrap();
                assert_eq!(q.len(), 250);
                assert_eq!(excitation_shortfall(&m, &q), None, "{kind} seed {seed}");
                for (j, spec) in m.joints.iter().enumerate() {
                    assert!(
                        q.iter()
                            .all(|r| r[j] >= spec.limits[0] && r[j] <= spec.limits[1])
                    );
                    // Smooth: no frame-to-frame jump beyond a small share of the range.
                    let max_step = q
                        .windows(2)
                        .map(|w| (w[1][j] - w[0][j]).abs())
                        .fold(0.0, f64::max);
                    assert!(
                        max_step < 0.1 * spec.range(),
                        "{kind} joint {j} jumps by {max_step}"
                    );
                }
            }
        }
    }

    #[test]
    fn shortfall_names_the_lazy_joint() {
        let m = MechanismKind::Knife.mechanism();
        let q: Vec<Vec<f64>> = (0..10).map(|t| vec![0.001 * t as f64]).collect();
        let (j, travel, need) = excitation_shortfall(&m, &q).unwrap();
        assert_eq!(j, 0);
        assert!((travel - 0.009).abs() < 1e-12 && (need - 0.028).abs() < 1e-12);
    }

    #[test]
    fn min_jerk_is_monotone_with_flat_ends() {
        assert_eq!((min_jerk(0.0), min_jerk(1.0)), (0.0, 1.0));
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-12);
        let d = 1e-6;
        assert!(min_jerk(d) < 1e-15 && (1.0 - min_jerk(1.0 - d)) < 1e-15);
        // Flash and Hogan's minimum-jerk profile, 10 s^3 - 15 s^4 + 6 s^5, rising throughout.
        let mut last = -1.0;
        for k in 0..=1000 {
            let s = f64::from(k) / 1000.0;
            let closed = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            let v = min_jerk(s);
            assert!((v - closed).abs() < 1e-12, "s = {s}: {v} vs {closed}");
            assert!(v > last, "s = {s}: {v} after {last}");
            last = v;
        }
    }

    #[test]
    fn wobble_is_small() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let w = HandWobble::sample(Vector3::new(0.1, 0.0, 0.0), &mut rng);
        for k in 0..=100 {
            let p = w.at(k as f64 / 100.0);
            assert!(p.rotation.angle() <= 3f64.sqrt() * WOBBLE_ROTATION + 1e-12);
            let moved = (p * nalgebra::Point3::new(0.1, 0.0, 0.0)
                - nalgebra::Point3::new(0.1, 0.0, 0.0))
            .norm();
            assert!(moved <= 3f64.sqrt() * WOBBLE_TRANSLATION + 1e-12);
        }
    }

    #[test]
    fn test_configurations_are_within_limits() {
        let m = MechanismKind::Tree.mechanism();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let qs = test_configurations(&m, 50, &mut rng);
        assert_eq!(qs.len(), 50);
        assert!(qs.iter().all(|q| {
            q.iter()
                .zip(&m.joints)
                .all(|(&v, j)| v >= j.limits[0] && v < j.limits[1])
        }));
    }
}
