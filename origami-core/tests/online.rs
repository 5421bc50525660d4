//! Online estimation (Eq. 9-10) against a mechanism posed at known joint positions.

mod common;
use common::{PIVOT, model, pose_points};
use origami_core::estimator::{OnlineEstimator, OnlineMethod};

#[test]
fn recovers_known_joint_positions_under_any_root_pose() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    for (qr, qp, root) in [
        (0.0, 0.0, 0.0),
        (0.7, 0.02, 0.3),
        (-1.2, -0.01, -0.5),
        (2.5, 0.04, 1.0),
    ] {
        let pts = pose_points(qr, qp, root);
        est.estimate(&pts, &vec![true; pts.len()], &mut q, &mut v)
            .unwrap();
        assert!(v[0] && v[1]);
        assert!((q[0] - qr).abs() < 1e-9, "revolute {} vs {qr}", q[0]);
        assert!((q[1] - qp).abs() < 1e-9, "prismatic {} vs {qp}", q[1]);
    }
}

#[test]
fn too_few_visible_points_make_only_that_joint_invalid() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    let pts = pose_points(0.4, 0.01, 0.2);
    let mut vis = vec![true; pts.len()];
    // Link 2 (keypoints 40..60) keeps 3 points: below the default minimum of 4.
    for v in vis.iter_mut().skip(43).take(17) {
        *v = false;
    }
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    est.estimate(&pts, &vis, &mut q, &mut v).unwrap();
    assert!(v[0] && !v[1]);
    assert!((q[0] - 0.4).abs() < 1e-9 && q[1].is_nan());
}

#[test]
fn a_child_seen_only_on_its_axis_line_has_no_angle() {
    // Link 1's keypoints all on the hinge's axis line: a turn about it moves none of them, so
    // no angle can be read from them (the sums of the fit are rounding noise).
    let mut m = model();
    let on_axis = |k: usize| [PIVOT[0], PIVOT[1], PIVOT[2] + 0.002 * k as f64];
    for k in 0..20 {
        m.reference_points[20 + k] = Some(on_axis(k));
    }
    let mut est = OnlineEstimator::new(&m).unwrap();
    let mut pts = pose_points(0.0, 0.01, 0.0);
    for k in 0..20 {
        pts[20 + k] = on_axis(k);
    }
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    est.estimate(&pts, &vec![true; pts.len()], &mut q, &mut v)
        .unwrap();
    assert!(!v[0] && q[0].is_nan(), "{q:?}");
    assert!(v[1] && (q[1] - 0.01).abs() < 1e-9, "{q:?}");
}

#[test]
fn mistracked_points_are_trimmed() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    let mut pts = pose_points(0.9, 0.02, 0.1);
    for p in pts.iter_mut().skip(20).take(2) {
        p[0] += 0.03;
    }
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    est.estimate(&pts, &vec![true; pts.len()], &mut q, &mut v)
        .unwrap();
    assert!((q[0] - 0.9).abs() < 1e-9, "{}", q[0]);
}

#[test]
fn wrong_frame_sizes_are_errors() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    let pts = pose_points(0.0, 0.0, 0.0);
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    assert!(
        est.estimate(&pts[1..], &vec![true; pts.len() - 1], &mut q, &mut v)
            .is_err()
    );
    let mut q1 = [0.0; 1];
    assert!(
        est.estimate(&pts, &vec![true; pts.len()], &mut q1, &mut v)
            .is_err()
    );
}

#[test]
fn the_papers_eq9_gives_the_same_q_on_exact_data() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    est.set_method(OnlineMethod::Eq9);
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    let pts = pose_points(-0.8, 0.015, 0.4);
    est.estimate(&pts, &vec![true; pts.len()], &mut q, &mut v)
        .unwrap();
    assert!(
        (q[0] + 0.8).abs() < 1e-9 && (q[1] - 0.015).abs() < 1e-9,
        "{q:?}"
    );
}

#[test]
fn a_frame_after_frames_gives_what_a_fresh_estimator_gives() {
    // Frames in which one link moves at a time, links lie still, points hide and reappear: the
    // estimator that saw the frames before (and reuses what did not change) answers bit for
    // bit what one that sees the frame alone does.
    let n = pose_points(0.0, 0.0, 0.0).len();
    let all = vec![true; n];
    let mut hidden = all.clone();
    for v in hidden.iter_mut().skip(42).take(16) {
        *v = false;
    }
    let frames = [
        (pose_points(0.4, 0.01, 0.2), &all),
        (pose_points(0.4, 0.01, 0.2), &all),
        (pose_points(0.6, 0.01, 0.2), &all),
        (pose_points(0.6, 0.02, 0.2), &all),
        (pose_points(0.6, 0.02, 0.2), &hidden),
        (pose_points(0.6, 0.02, 0.2), &all),
        (pose_points(0.6, 0.02, 0.5), &all),
        (pose_points(0.6, 0.02, 0.5), &all),
    ];
    for method in [OnlineMethod::FixedAxis, OnlineMethod::Eq9] {
        let mut seen = OnlineEstimator::new(&model()).unwrap();
        seen.set_method(method);
        for (t, (pts, vis)) in frames.iter().enumerate() {
            let (mut q, mut v) = ([0.0; 2], [false; 2]);
            seen.estimate(pts, vis, &mut q, &mut v).unwrap();
            let mut fresh = OnlineEstimator::new(&model()).unwrap();
            fresh.set_method(method);
            let (mut qf, mut vf) = ([0.0; 2], [false; 2]);
            fresh.estimate(pts, vis, &mut qf, &mut vf).unwrap();
            assert_eq!(v, vf, "{method:?} frame {t}");
            assert_eq!(
                q.map(f64::to_bits),
                qf.map(f64::to_bits),
                "{method:?} frame {t}: {q:?} vs {qf:?}"
            );
        }
    }
}
