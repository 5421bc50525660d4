//! Online estimation (Eq. 9-10) against a mechanism posed at known joint positions.

mod common;
use common::{PIVOT, model, pose_points};
use nalgebra::{Rotation3, Unit, Vector3};
use origami_core::estimator::{OnlineEstimator, OnlineMethod};
use origami_core::{Joint, JointType, KinematicModel, Link};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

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
    // No frame at all: an error, not an empty answer.
    let empty = origami_core::Tracks::new(0, pts.len(), vec![], vec![]).unwrap();
    let e = est.estimate_tracks(&empty).unwrap_err();
    assert!(e.is_bad_input() && e.to_string().contains("T = 0"), "{e}");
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

/// A hinge whose parent shows, when its `wide` keypoints are hidden, only four points within
/// `width_m` of a line along x: the rod's roll about x is then known to σ / (2 width) rad.
/// The child is a ring of 40 points 0.1 m about the axis `axis` through (0.2, 0, 0.6).
fn rod_hinge(width_m: f64, axis: [f64; 3]) -> KinematicModel {
    let a = Vector3::from(axis).normalize();
    let o = Vector3::new(0.2, 0.0, 0.6);
    let u = a.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize();
    let v = a.cross(&u);
    // Signs + - - + keep the line points' x y product sum at zero, so J is diagonal.
    let mut pts: Vec<[f64; 3]> = [1.0, -1.0, -1.0, 1.0]
        .iter()
        .enumerate()
        .map(|(k, s)| [k as f64 * 0.1 / 3.0, s * width_m, 0.6])
        .collect();
    for k in 0..6 {
        pts.push([
            0.02 * k as f64,
            0.03 + 0.01 * k as f64,
            0.58 + 0.008 * k as f64,
        ]);
    }
    for k in 0..40 {
        let phi = k as f64 * 0.61;
        let p = o + (u * phi.cos() + v * phi.sin()) * 0.1 + a * (0.002 * k as f64);
        pts.push(p.into());
    }
    let labels: Vec<i64> = (0..pts.len()).map(|i| i64::from(i >= 10)).collect();
    KinematicModel {
        format: "origami-model/1".into(),
        num_keypoints: pts.len(),
        labels,
        root: 0,
        links: vec![
            Link {
                id: 0,
                num_keypoints: 10,
            },
            Link {
                id: 1,
                num_keypoints: 40,
            },
        ],
        joints: vec![Joint {
            parent: 0,
            child: 1,
            joint_type: JointType::Revolute,
            axis: a.into(),
            origin: Some(o.into()),
            reference_vector: Some(u.into()),
            residual: 0.0,
            q_range: [-1.0, 1.0],
            warning: None,
        }],
        reference_frame: 0,
        reference_points: pts.into_iter().map(Some).collect(),
        warnings: Vec::new(),
        diagnostics: Some(serde_json::json!({"point_rms_m": 0.001 * 3f64.sqrt()})),
    }
}

/// The rod hinge's keypoints with the child turned by `q` about the joint axis.
fn rod_frame(m: &KinematicModel, q: f64) -> Vec<[f64; 3]> {
    let j = &m.joints[0];
    let turn = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(j.axis)), q);
    let o = Vector3::from(j.origin.unwrap());
    (0..m.num_keypoints)
        .map(|i| {
            let p = Vector3::from(m.reference_points[i].unwrap());
            if i < 10 { p } else { o + turn * (p - o) }
        })
        .map(Into::into)
        .collect()
}

/// The rod's four line points visible, its six wide ones hidden, the child visible.
fn rod_visible() -> Vec<bool> {
    (0..50).map(|i| !(4..10).contains(&i)).collect()
}

#[test]
fn q_std_matches_the_spread_of_q_under_noise() {
    // 1 mm noise per axis, line points 5 mm off the line: the rod's roll, and with the axis
    // along the rod q, has standard deviation 0.001 / (2 * 0.005) = 0.1 rad; the child's
    // 40 points 0.1 m out add about 0.002 rad.
    let m = rod_hinge(0.005, [1.0, 0.0, 0.0]);
    let mut est = OnlineEstimator::new(&m).unwrap();
    assert!(est.warnings().is_empty(), "{:?}", est.warnings());
    let clean = rod_frame(&m, 0.3);
    let vis = rod_visible();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut q, mut v) = ([0.0; 1], [false; 1]);
    let mut errs = Vec::new();
    for _ in 0..2000 {
        let noisy: Vec<[f64; 3]> = clean
            .iter()
            .map(|p| p.map(|c| c + 0.001 * rng.sample::<f64, _>(StandardNormal)))
            .collect();
        est.estimate(&noisy, &vis, &mut q, &mut v).unwrap();
        assert!(
            v[0],
            "the frame's q std {} is under the limit",
            est.last_q_std()[0]
        );
        assert!(
            (est.last_q_std()[0] - 0.1).abs() < 1e-9,
            "{}",
            est.last_q_std()[0]
        );
        errs.push(q[0] - 0.3);
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let sd = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errs.len() as f64).sqrt();
    assert!(
        (sd / 0.1 - 1.0).abs() < 0.1,
        "empirical q std {sd} rad, predicted 0.1"
    );
}

#[test]
fn a_frame_whose_parent_shows_only_a_line_along_the_axis_is_invalid() {
    // Line points 1 mm off their line: roll std 0.5 rad, over the 0.3 rad limit, whatever the
    // frame's own noise (none here: the frame is exact, and q would be too).
    let m = rod_hinge(0.001, [1.0, 0.0, 0.0]);
    let pts = rod_frame(&m, 0.3);
    let (mut q, mut v) = ([0.0; 1], [false; 1]);
    let mut est = OnlineEstimator::new(&m).unwrap();
    est.estimate(&pts, &rod_visible(), &mut q, &mut v).unwrap();
    assert!(
        !v[0] && q[0].is_nan() && est.last_q_std()[0].is_nan(),
        "{q:?}"
    );
    // The whole rod visible: its wide points pin the roll.
    est.estimate(&pts, &[true; 50], &mut q, &mut v).unwrap();
    assert!(v[0] && (q[0] - 0.3).abs() < 1e-9, "{q:?}");
    assert!(est.last_q_std()[0] < 0.05, "{}", est.last_q_std()[0]);
    // The rod's pose lost (3 visible keypoints, under the 4 needed): its q and std are gone.
    let few: Vec<bool> = (0..50).map(|i| i >= 7).collect();
    est.estimate(&pts, &few, &mut q, &mut v).unwrap();
    assert!(
        !v[0] && est.last_q_std()[0].is_nan(),
        "{:?}",
        est.last_q_std()
    );
    // Without a noise level the check is off.
    est.set_point_noise(None).unwrap();
    est.estimate(&pts, &rod_visible(), &mut q, &mut v).unwrap();
    assert!(v[0] && (q[0] - 0.3).abs() < 1e-9, "{q:?}");
    assert!(est.set_point_noise(Some(f64::NAN)).is_err());
    assert!(est.set_point_noise(Some(0.0)).is_err());
}

#[test]
fn a_line_across_the_axis_leaves_q_certain() {
    // The same rod and visibility, the hinge turning about z, across the rod: the rod's roll
    // about its own line does not move q, and its spread along the line pins the turn about
    // z: std = 0.001 / sqrt(Σ x²) = 0.001 / sqrt(2 (0.05² + 0.0167²)).
    let m = rod_hinge(0.001, [0.0, 0.0, 1.0]);
    let pts = rod_frame(&m, 0.3);
    let (mut q, mut v) = ([0.0; 1], [false; 1]);
    let mut est = OnlineEstimator::new(&m).unwrap();
    assert!(est.warnings().is_empty(), "{:?}", est.warnings());
    est.estimate(&pts, &rod_visible(), &mut q, &mut v).unwrap();
    assert!(v[0] && (q[0] - 0.3).abs() < 1e-9, "{q:?}");
    let xs = [-0.05, -0.05 / 3.0, 0.05 / 3.0, 0.05];
    let j_zz: f64 = xs.iter().map(|x| x * x + 1e-6).sum();
    assert!(
        (est.last_q_std()[0] - 0.001 / j_zz.sqrt()).abs() < 1e-9,
        "{}",
        est.last_q_std()[0]
    );
}

#[test]
fn a_joint_never_certain_even_fully_seen_is_named() {
    // Only the rod's four line points: 4 mm off the line gives 0.125 rad (noisy, estimated),
    // 1 mm 0.5 rad (never estimated); the ring child alone cannot help a parent's pose.
    for (width, noisy) in [(0.004, true), (0.001, false)] {
        let mut m = rod_hinge(width, [1.0, 0.0, 0.0]);
        for i in 4..10 {
            m.labels[i] = -1;
        }
        m.links[0].num_keypoints = 4;
        let est = OnlineEstimator::new(&m).unwrap();
        let w = est.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        let said = if noisy {
            "estimated, noisily"
        } else {
            "never estimated"
        };
        assert!(w[0].contains("joint 0") && w[0].contains(said), "{w:?}");
    }
    let wide = OnlineEstimator::new(&rod_hinge(0.001, [1.0, 0.0, 0.0])).unwrap();
    assert!(wide.warnings().is_empty(), "{:?}", wide.warnings());
}
