//! The single-frame online estimate allocates nothing (counted by a wrapping global allocator;
//! this test binary holds only this test so nothing else allocates meanwhile).

mod common;
use common::{model, pose_points};
use origami_core::estimator::OnlineEstimator;
mod counting;

#[test]
fn single_frame_estimate_does_not_allocate() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    let frames: Vec<Vec<[f64; 3]>> = (0..20)
        .map(|k| pose_points(0.1 * k as f64, 0.001 * k as f64, 0.05 * k as f64))
        .collect();
    let mut vis = vec![true; frames[0].len()];
    vis[3] = false;
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    // Warm-up call, then count.
    est.estimate(&frames[0], &vis, &mut q, &mut v).unwrap();
    let before = counting::allocations();
    for f in &frames {
        est.estimate(f, &vis, &mut q, &mut v).unwrap();
    }
    let after = counting::allocations();
    assert_eq!(
        after - before,
        0,
        "the online estimate allocated {} times",
        after - before
    );
    assert!((q[0] - 1.9).abs() < 1e-9);
}
