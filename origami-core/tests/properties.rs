//! Property tests over random two-link mechanisms: whatever the joint's type, axis, pivot,
//! range and the links' shapes, discovery recovers the type, axis and pivot, and the online
//! estimate follows the true q up to a constant.

use nalgebra::{Rotation3, Unit, Vector3};
use origami_core::estimator::{DiscoveryConfig, OnlineEstimator, discover};
use origami_core::{JointType, Tracks};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

#[derive(Debug, Clone)]
struct Mechanism {
    revolute: bool,
    axis: Vector3<f64>,
    pivot: Vector3<f64>,
    amplitude: f64,
    parent_size: Vector3<f64>,
    child_size: Vector3<f64>,
    seed: u64,
}

fn mechanism() -> impl Strategy<Value = Mechanism> {
    (
        any::<bool>(),
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
        (0.5..1.5f64),
        (0.03..0.08f64, 0.02..0.06f64, 0.01..0.04f64),
        (0.03..0.08f64, 0.02..0.06f64, 0.01..0.04f64),
        any::<u64>(),
    )
        .prop_filter("axis must not vanish", |(_, a, ..)| {
            (a.0 * a.0 + a.1 * a.1 + a.2 * a.2) > 0.05
        })
        .prop_map(|(revolute, a, amp, p, c, seed)| Mechanism {
            revolute,
            axis: Vector3::new(a.0, a.1, a.2).normalize(),
            pivot: Vector3::new(p.0 * 0.5 + 0.01, 0.0, 0.5),
            // Revolute: 0.5-1.5 rad peak to peak; prismatic: 25-75 mm.
            amplitude: if revolute { amp } else { amp * 0.05 },
            parent_size: Vector3::new(p.0, p.1, p.2),
            child_size: Vector3::new(c.0, c.1, c.2),
            seed,
        })
}

/// Tracks of the mechanism over 80 frames, 0.3 mm noise; returns them with the true q.
fn observe(m: &Mechanism) -> (Tracks, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(m.seed);
    let noise = Normal::new(0.0, 0.0003).unwrap();
    let grid = |size: &Vector3<f64>, centre: Vector3<f64>| -> Vec<Vector3<f64>> {
        (0..36)
            .map(|k| {
                let (u, v, w) = (
                    (k % 4) as f64 / 3.0 - 0.5,
                    ((k / 4) % 3) as f64 / 2.0 - 0.5,
                    (k / 12) as f64 / 2.0 - 0.5,
                );
                centre + Vector3::new(u * size.x, v * size.y, w * size.z)
            })
            .collect()
    };
    let parent = grid(&m.parent_size, Vector3::new(0.0, 0.0, 0.5));
    let child = grid(
        &m.child_size,
        m.pivot + Vector3::new(m.child_size.x * 0.5 + 0.005, 0.0, 0.0),
    );
    let nt = 80;
    let mut pts = Vec::with_capacity(nt * 72);
    let mut q = Vec::with_capacity(nt);
    for t in 0..nt {
        let qt = 0.5 * m.amplitude * (t as f64 * 0.11).sin();
        q.push(qt);
        let joint = |x: &Vector3<f64>| {
            if m.revolute {
                Rotation3::from_axis_angle(&Unit::new_normalize(m.axis), qt) * (x - m.pivot)
                    + m.pivot
            } else {
                x + m.axis * qt
            }
        };
        // The whole object wobbles a little, as when held.
        let root = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.02 * (t as f64 * 0.07).sin());
        let centre = Vector3::new(0.0, 0.0, 0.5);
        for x in parent.iter().cloned().chain(child.iter().map(joint)) {
            let y = root * (x - centre) + centre;
            pts.push([
                y.x + noise.sample(&mut rng),
                y.y + noise.sample(&mut rng),
                y.z + noise.sample(&mut rng),
            ]);
        }
    }
    (Tracks::new(nt, 72, pts, vec![true; nt * 72]).unwrap(), q)
}

proptest! {
    // A fixed seed: the same mechanisms on every run, as the project's determinism rule asks.
    #![proptest_config(ProptestConfig {
        cases: 48,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261213),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_two_link_mechanisms_are_recovered(m in mechanism()) {
        let (tracks, q_true) = observe(&m);
        let model = discover(&tracks, &DiscoveryConfig::default()).unwrap().model;
        prop_assert_eq!(model.num_links(), 2);
        let j = &model.joints[0];
        let want = if m.revolute { JointType::Revolute } else { JointType::Prismatic };
        prop_assert_eq!(j.joint_type, want);
        // Axes are compared in the camera frame at the reference frame, where the root has
        // wobbled by a known rotation.
        let t0 = model.reference_frame as f64;
        let root = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.02 * (t0 * 0.07).sin());
        let axis_true = root * m.axis;
        let cos = Vector3::from(j.axis).dot(&axis_true).abs().min(1.0);
        prop_assert!(cos.acos().to_degrees() < 1.0, "axis off by {} deg", cos.acos().to_degrees());
        if m.revolute {
            let centre = Vector3::new(0.0, 0.0, 0.5);
            let pivot_true = root * (m.pivot - centre) + centre;
            let d = Vector3::from(j.origin.unwrap()) - pivot_true;
            let off_axis = (d - axis_true * d.dot(&axis_true)).norm();
            prop_assert!(off_axis < 0.002, "pivot off by {} mm", off_axis * 1e3);
        }
        let (q, valid) = OnlineEstimator::new(&model).unwrap().estimate_tracks(&tracks).unwrap();
        let est: Vec<f64> = q.iter().map(|r| r[0]).collect();
        prop_assert!(valid.iter().all(|v| v[0]));
        // Up to sign and offset, q-hat follows q.
        let sign = if est.iter().zip(&q_true).map(|(a, b)| a * b).sum::<f64>() >= 0.0 { 1.0 } else { -1.0 };
        let offset = est.iter().zip(&q_true).map(|(a, b)| a - sign * b).sum::<f64>() / est.len() as f64;
        let worst = est.iter().zip(&q_true).map(|(a, b)| (a - sign * b - offset).abs()).fold(0.0, f64::max);
        let tol = if m.revolute { 1.5f64.to_radians() } else { 0.0015 };
        prop_assert!(worst < tol, "q error up to {worst}");
    }
}
