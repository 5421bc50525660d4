//! Discovery end to end on synthetic mechanisms with known ground truth, and its handling of
//! bad input, degenerate data and determinism.

// The hand-built mechanism of the online tests; only its posing is used here.
#[allow(dead_code)]
mod common;

use nalgebra::{Rotation3, Vector3};
use origami_core::estimator::{DiscoveryConfig, OnlineEstimator, discover};
use origami_core::metrics::{ScoreConfig, Scores, score};
use origami_core::synth::{GenerateConfig, MechanismKind, NoiseConfig, generate};
use origami_core::{JointType, Tracks};

fn run(kind: MechanismKind, seed: u64, noise: NoiseConfig, cfg: &DiscoveryConfig) -> Scores {
    let mut g = GenerateConfig::new(kind, seed);
    g.noise = noise;
    let data = generate(&g).unwrap();
    let d = discover(&data.demo, cfg).unwrap();
    let (q, v) = OnlineEstimator::new(&d.model)
        .unwrap()
        .estimate_tracks(&data.test)
        .unwrap();
    score(&d.model, &data.truth, &q, &v, &ScoreConfig::default()).unwrap()
}

fn assert_good(kind: MechanismKind, s: &Scores, max_axis_deg: f64) {
    assert!(
        s.links_right && s.topology_right,
        "{kind}: links {} of {}, topology {}",
        s.links_est,
        s.links_true,
        s.topology_right
    );
    assert!(s.ari >= 0.95, "{kind}: ARI {}", s.ari);
    for j in &s.joints {
        assert!(j.type_correct, "{kind}: joint {} type", j.true_joint);
        let err = j.axis_dir_err_deg.unwrap();
        assert!(
            err <= max_axis_deg,
            "{kind}: joint {} axis off by {err} deg",
            j.true_joint
        );
        if j.joint_type == JointType::Revolute {
            assert!(
                j.axis_pos_err_mm.unwrap() <= 2.0,
                "{kind}: joint {} pivot",
                j.true_joint
            );
        }
        let rmse = j.q.as_ref().and_then(|q| q.disp_rmse).unwrap();
        assert!(
            rmse <= 3.0,
            "{kind}: joint {} displacement RMSE {rmse}",
            j.true_joint
        );
    }
}

#[test]
fn every_kind_is_recovered_at_default_noise() {
    for kind in MechanismKind::ALL {
        for seed in [1, 2] {
            let s = run(
                kind,
                seed,
                NoiseConfig::default(),
                &DiscoveryConfig::default(),
            );
            assert_good(kind, &s, 1.5);
        }
    }
}

#[test]
fn exact_tracks_give_exact_axes() {
    for kind in [
        MechanismKind::Ruler,
        MechanismKind::Knife,
        MechanismKind::Lamp,
    ] {
        let s = run(kind, 0, NoiseConfig::none(), &DiscoveryConfig::default());
        // Smoothing a curved trajectory with a quadratic leaves a small bias even on exact data.
        assert_good(kind, &s, 0.25);
        assert!(s.ari > 0.99, "{kind}: ARI {}", s.ari);
    }
}

#[test]
fn hard_noise_still_finds_the_ruler_and_the_knife() {
    for kind in [MechanismKind::Ruler, MechanismKind::Knife] {
        let s = run(kind, 3, NoiseConfig::hard(), &DiscoveryConfig::default());
        assert!(s.topology_right && s.ari >= 0.9, "{kind}: ARI {}", s.ari);
    }
}

#[test]
fn the_papers_gamma_undercounts_the_lamp_where_the_robust_rules_do_not() {
    // §III-C's gamma (median of all MADs) is a between-link value for 4 links.
    let paper = run(
        MechanismKind::Lamp,
        1,
        NoiseConfig::default(),
        &DiscoveryConfig::paper(),
    );
    let robust = run(
        MechanismKind::Lamp,
        1,
        NoiseConfig::default(),
        &DiscoveryConfig::default(),
    );
    assert!(
        paper.links_est < 4,
        "paper rules found {} links",
        paper.links_est
    );
    assert_eq!(robust.links_est, 4);
}

#[test]
fn discovery_is_deterministic_and_independent_of_the_thread_count() {
    let data = generate(&GenerateConfig::new(MechanismKind::Tree, 5)).unwrap();
    let one = discover(&data.demo, &DiscoveryConfig::default())
        .unwrap()
        .model;
    let again = discover(&data.demo, &DiscoveryConfig::default())
        .unwrap()
        .model;
    let two = discover(
        &data.demo,
        &DiscoveryConfig {
            threads: 2,
            ..DiscoveryConfig::default()
        },
    )
    .unwrap()
    .model;
    assert_eq!(one.labels, again.labels);
    assert_eq!(one.joints, again.joints);
    assert_eq!(one.labels, two.labels);
    assert_eq!(one.joints, two.joints);
}

/// Two boxes of keypoints; the second turns about the z axis through (0.1, 0, 0.6) by
/// `amplitude_rad` x sin over the frames. `collinear` puts the second link's points on a line.
fn hinge(amplitude_rad: f64, collinear: bool) -> Tracks {
    let child = |k: usize| {
        if collinear {
            Vector3::new(0.11 + 0.002 * k as f64, 0.0, 0.6)
        } else {
            let (u, v, w) = ((k % 5) as f64, ((k / 5) % 4) as f64, (k / 20) as f64);
            Vector3::new(0.11 + 0.02 * u, 0.012 * v, 0.6 + 0.01 * w)
        }
    };
    hinge_tracks(amplitude_rad, child, 0.0)
}

/// 60 frames of a box of 40 keypoints at rest and a child of 40 keypoints (the k-th at
/// `child(k)`) turning about the z axis through (0.1, 0, 0.6) by `amplitude_rad` x sin, with
/// Gaussian noise of `sigma_m` on every coordinate.
fn hinge_tracks(amplitude_rad: f64, child: impl Fn(usize) -> Vector3<f64>, sigma_m: f64) -> Tracks {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let nt = 60;
    let mut local = Vec::new();
    for k in 0..40 {
        let (u, v, w) = ((k % 5) as f64, ((k / 5) % 4) as f64, (k / 20) as f64);
        local.push((0, Vector3::new(0.02 * u, 0.012 * v, 0.6 + 0.01 * w)));
        local.push((1, child(k)));
    }
    let pivot = Vector3::new(0.1, 0.0, 0.6);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let noise = Normal::new(0.0, sigma_m).unwrap();
    let mut pts = Vec::new();
    for t in 0..nt {
        let r =
            Rotation3::from_axis_angle(&Vector3::z_axis(), amplitude_rad * (t as f64 * 0.15).sin());
        for (l, x) in &local {
            let y = if *l == 0 { *x } else { r * (x - pivot) + pivot };
            pts.push([0, 1, 2].map(|a| {
                if sigma_m > 0.0 {
                    y[a] + noise.sample(&mut rng)
                } else {
                    y[a]
                }
            }));
        }
    }
    Tracks::new(nt, local.len(), pts, vec![true; nt * local.len()]).unwrap()
}

#[test]
fn under_excited_joints_are_flagged() {
    let weak = discover(
        &hinge(4f64.to_radians(), false),
        &DiscoveryConfig::default(),
    )
    .unwrap()
    .model;
    assert_eq!(weak.joints.len(), 1);
    assert!(weak.joints[0].warning.is_some() && !weak.warnings.is_empty());
    let strong = discover(
        &hinge(40f64.to_radians(), false),
        &DiscoveryConfig::default(),
    )
    .unwrap()
    .model;
    assert_eq!(strong.joints.len(), 1);
    assert!(strong.joints[0].warning.is_none() && strong.warnings.is_empty());
    // The axis and pivot of the exact hinge.
    let j = &strong.joints[0];
    assert!(j.axis[2].abs() > 1.0 - 1e-6, "{:?}", j.axis);
    let o = j.origin.unwrap();
    assert!(((o[0] - 0.1).powi(2) + o[1].powi(2)).sqrt() < 1e-4, "{o:?}");
}

#[test]
fn no_motion_is_refused_and_a_rigid_motion_is_one_link_without_joints() {
    // Nothing moves at all: nothing to discover, a bad demonstration.
    let err = discover(&hinge(0.0, false), &DiscoveryConfig::default()).unwrap_err();
    assert!(
        err.is_bad_input() && err.to_string().contains("no motion"),
        "{err}"
    );
    // The whole object carried along 5 cm as one piece: one link, and a warning.
    let still = hinge(0.0, false);
    let (nt, n) = (still.num_frames(), still.num_points());
    let pts: Vec<[f64; 3]> = (0..nt)
        .flat_map(|t| {
            still
                .frame_points(t)
                .iter()
                .map(move |p| [p[0] + 0.05 * t as f64 / nt as f64, p[1], p[2]])
        })
        .collect();
    let carried = Tracks::new(nt, n, pts, still.visible().to_vec()).unwrap();
    let m = discover(&carried, &DiscoveryConfig::default())
        .unwrap()
        .model;
    assert_eq!(m.num_links(), 1);
    assert!(m.joints.is_empty());
    assert!(
        m.warnings.len() == 1 && m.warnings[0].starts_with("no joint found"),
        "{:?}",
        m.warnings
    );
}

#[test]
fn a_collinear_link_is_a_clear_error() {
    match discover(&hinge(0.5, true), &DiscoveryConfig::default()) {
        Ok(d) => panic!(
            "a collinear link was accepted: {} links",
            d.model.num_links()
        ),
        Err(err) => assert!(
            err.is_bad_input() && err.to_string().contains("collinear"),
            "{err}"
        ),
    }
}

#[test]
fn bad_input_gets_typed_errors() {
    let small = Tracks::new(5, 10, vec![[0.0, 0.0, 1.0]; 50], vec![true; 50]).unwrap();
    assert!(
        discover(&small, &DiscoveryConfig::default())
            .unwrap_err()
            .to_string()
            .contains("10")
    );
    let few = Tracks::new(20, 4, vec![[0.0, 0.0, 1.0]; 80], vec![true; 80]).unwrap();
    assert!(
        discover(&few, &DiscoveryConfig::default())
            .unwrap_err()
            .to_string()
            .contains("6")
    );
    // More keypoints than the pairwise matrices can hold: refused before any is allocated.
    let n = origami_core::estimator::MAX_KEYPOINTS + 1;
    let many = Tracks::new(10, n, vec![[0.0, 0.0, 1.0]; 10 * n], vec![true; 10 * n]).unwrap();
    let err = discover(&many, &DiscoveryConfig::default()).unwrap_err();
    assert!(
        err.is_bad_input() && err.to_string().contains("at most 8192"),
        "{err}"
    );
    let none = Tracks::new(20, 10, vec![[f64::NAN; 3]; 200], vec![false; 200]).unwrap();
    assert!(
        discover(&none, &DiscoveryConfig::default())
            .unwrap_err()
            .is_bad_input()
    );
    // Every point seen in 1 frame of its own: no pair is ever seen together.
    let (nt, n) = (40, 20);
    let pts: Vec<[f64; 3]> = (0..nt * n).map(|k| [k as f64 * 1e-3, 0.0, 1.0]).collect();
    let vis: Vec<bool> = (0..nt * n).map(|k| k / n == k % n).collect();
    let sparse = Tracks::new(nt, n, pts, vis).unwrap();
    let err = discover(&sparse, &DiscoveryConfig::default()).unwrap_err();
    assert!(
        err.is_bad_input() && err.to_string().contains("together"),
        "{err}"
    );
}

#[test]
fn settings_out_of_range_are_named() {
    let tracks = hinge(0.5, false);
    type Set = fn(&mut DiscoveryConfig);
    let cases: [(&str, Set); 7] = [
        // A zero rank underflowed into a panic inside the noise floor.
        ("noise_floor_rank", |c| c.noise_floor_rank = 0),
        ("kmeans_restarts", |c| c.kmeans_restarts = 0),
        ("gamma_scale", |c| c.gamma_scale = f64::NAN),
        ("min_covisible_fraction", |c| c.min_covisible_fraction = 1.5),
        ("outlier_factor", |c| c.outlier_factor = Some(-1.0)),
        ("fit.rho", |c| c.fit.rho = 0.0),
        // 1-3 silently did nothing: the local fit needs 9 frames.
        ("anchor_half_window", |c| c.anchor_half_window = 2),
    ];
    for (field, set) in cases {
        let mut cfg = DiscoveryConfig::default();
        set(&mut cfg);
        let err = discover(&tracks, &cfg).unwrap_err();
        assert!(
            err.is_bad_input() && err.to_string().contains(field),
            "{field}: {err}"
        );
    }
    assert!(DiscoveryConfig::default().validate().is_ok());
    assert!(DiscoveryConfig::paper().validate().is_ok());
}

#[test]
fn identity_swaps_of_a_tenth_of_the_tracks_do_not_break_the_topology() {
    for kind in [MechanismKind::Ruler, MechanismKind::Knife] {
        let mut g = GenerateConfig::new(kind, 1);
        g.faults.swap_fraction = 0.1;
        let data = generate(&g).unwrap();
        let d = discover(&data.demo, &DiscoveryConfig::default()).unwrap();
        let (q, v) = OnlineEstimator::new(&d.model)
            .unwrap()
            .estimate_tracks(&data.test)
            .unwrap();
        let s = score(&d.model, &data.truth, &q, &v, &ScoreConfig::default()).unwrap();
        assert!(s.topology_right, "{kind}: {} links", s.links_est);
    }
}

/// A handle lying still and a blade sliding 4 cm along x, in the camera frame 0.6 m away, with
/// 0.3 mm noise; `jumps` handle points along its edge take, together in 40% of the frames, the
/// depth of a surface 4 mm behind (pushed along their viewing rays), as lifting with depth does
/// at outlines.
fn handle_and_blade_with_depth_jumps(jumps: usize) -> Tracks {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let nt = 200;
    let mut local = Vec::new();
    for k in 0..120 {
        let (u, v) = ((k % 20) as f64, (k / 20) as f64);
        local.push((
            0,
            Vector3::new(-0.05 + 0.006 * u, 0.004 * v, 0.6 + 0.0005 * v),
        ));
    }
    for k in 0..30 {
        let (u, v) = ((k % 10) as f64, (k / 10) as f64);
        local.push((1, Vector3::new(0.08 + 0.005 * u, 0.01 + 0.004 * v, 0.59)));
    }
    let n = local.len();
    let mut pts = Vec::with_capacity(nt * n);
    for t in 0..nt {
        let slide = 0.02 * (1.0 - (t as f64 * 0.07).cos());
        // The edge's points flip together (one sub-pixel shift of the outline moves them all).
        let behind = rng.random::<f64>() < 0.4;
        for (i, (l, x)) in local.iter().enumerate() {
            let mut y = if *l == 0 {
                *x
            } else {
                x + Vector3::new(slide, 0.0, 0.0)
            };
            y += Vector3::from_fn(|_, _| 0.0003 * (rng.random::<f64>() * 2.0 - 1.0) * 1.7);
            // The handle's last row (its edge) for the first `jumps` of its points.
            if *l == 0 && i >= 120 - jumps && behind {
                y += y.normalize() * 0.004;
            }
            pts.push([y.x, y.y, y.z]);
        }
    }
    Tracks::new(nt, n, pts, vec![true; nt * n]).unwrap()
}

#[test]
fn depth_jumps_at_an_outline_are_not_a_joint() {
    let d = discover(
        &handle_and_blade_with_depth_jumps(10),
        &DiscoveryConfig::default(),
    )
    .unwrap()
    .model;
    assert_eq!(d.joints.len(), 1, "{:?}", d.joints);
    assert_eq!(d.joints[0].joint_type, JointType::Prismatic);
    // The jumping points stay with the handle (or are left out), never with the blade.
    let handle = d.labels[0];
    for i in 110..120 {
        assert!(
            d.labels[i] == handle || d.labels[i] < 0,
            "point {i}: {}",
            d.labels[i]
        );
    }
    assert!((120..150).all(|i| d.labels[i] == d.labels[120] && d.labels[120] != handle));
}

#[test]
fn a_hinge_turned_past_half_a_turn_has_the_range_it_swept() {
    // The hand-built mechanism of the online tests: its hinge turns from 0 to 3.5 rad and
    // back (past ±π from wherever the reference frame is) while the slide moves 3 cm. The
    // online q wraps at ±π; the demonstration's range must be the 3.5 rad arc, not the circle.
    let n_frames = 120;
    let pts: Vec<[f64; 3]> = (0..n_frames)
        .flat_map(|t| {
            let s = (std::f64::consts::PI * t as f64 / (n_frames - 1) as f64).sin();
            common::pose_points(3.5 * s, 0.03 * (1.0 - s), 0.0)
        })
        .collect();
    let n = pts.len() / n_frames;
    let tracks = Tracks::new(n_frames, n, pts, vec![true; n_frames * n]).unwrap();
    let d = discover(&tracks, &DiscoveryConfig::default()).unwrap();
    let hinge = d
        .model
        .joints
        .iter()
        .find(|j| j.joint_type == JointType::Revolute)
        .unwrap();
    let [lo, hi] = hinge.q_range;
    assert!((hi - lo - 3.5).abs() < 0.02, "range {lo}..{hi}");
}

#[test]
fn keypoints_no_link_explains_are_named_in_a_warning() {
    // The hand-built mechanism (60 keypoints) plus 12 tracks that wander on their own, as a
    // tracker's drifting points do: no rigid motion explains them.
    let (n_frames, extra) = (120, 12);
    let mut pts = Vec::new();
    for t in 0..n_frames {
        let s = (std::f64::consts::PI * t as f64 / (n_frames - 1) as f64).sin();
        pts.extend(common::pose_points(1.2 * s, 0.03 * s, 0.0));
        let tf = t as f64;
        pts.extend((0..extra).map(|k| {
            let k = k as f64;
            [
                0.05 + 0.03 * (0.11 * tf * (k + 1.0)).sin(),
                0.02 * (0.07 * tf * (k + 2.0)).cos(),
                0.6 + 0.02 * (0.13 * tf * (k + 3.0)).sin(),
            ]
        }));
    }
    let n = pts.len() / n_frames;
    let tracks = Tracks::new(n_frames, n, pts, vec![true; n_frames * n]).unwrap();
    let d = discover(&tracks, &DiscoveryConfig::default()).unwrap();
    let unassigned = d.model.labels.iter().filter(|&&l| l < 0).count();
    assert!(unassigned >= extra, "{unassigned} unassigned");
    assert!(
        d.model.warnings.iter().any(|w| w.starts_with(&format!(
            "{unassigned} of the {n} keypoints belong to no link"
        ))),
        "{:?}",
        d.model.warnings
    );
    assert_eq!(d.model.joints.len(), 2, "{:?}", d.model.joints);
    // Without them, no such warning.
    let clean: Vec<[f64; 3]> = (0..n_frames)
        .flat_map(|t| {
            let s = (std::f64::consts::PI * t as f64 / (n_frames - 1) as f64).sin();
            common::pose_points(1.2 * s, 0.03 * s, 0.0)
        })
        .collect();
    let tracks = Tracks::new(n_frames, 60, clean, vec![true; n_frames * 60]).unwrap();
    let d = discover(&tracks, &DiscoveryConfig::default()).unwrap();
    assert!(d.model.warnings.is_empty(), "{:?}", d.model.warnings);
}

#[test]
fn the_tree_does_not_depend_on_the_order_of_the_keypoints() {
    // The same demonstration with its keypoints in reverse order numbers the clusters
    // differently; the discovered joints, as pairs of keypoint sets, must be the same.
    let data = generate(&GenerateConfig::new(MechanismKind::Tree, 1)).unwrap();
    let demo = &data.demo;
    let (nt, n) = (demo.num_frames(), demo.num_points());
    let mut pts = Vec::with_capacity(nt * n);
    let mut vis = Vec::with_capacity(nt * n);
    for t in 0..nt {
        for i in (0..n).rev() {
            pts.push(demo.point(t, i));
            vis.push(demo.is_visible(t, i));
        }
    }
    let reversed = Tracks::new(nt, n, pts, vis).unwrap();
    let cfg = DiscoveryConfig::default();
    let joints_as_sets = |m: &origami_core::KinematicModel, flip: bool| {
        let members = |link: usize| -> Vec<usize> {
            let mut v: Vec<usize> = (0..n)
                .filter(|&i| m.labels[i] == link as i64)
                .map(|i| if flip { n - 1 - i } else { i })
                .collect();
            v.sort_unstable();
            v
        };
        let mut js: Vec<_> = m
            .joints
            .iter()
            .map(|j| (members(j.parent), members(j.child), j.joint_type))
            .collect();
        js.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)));
        js
    };
    let a = discover(demo, &cfg).unwrap().model;
    let b = discover(&reversed, &cfg).unwrap().model;
    assert_eq!(a.joints.len(), 4);
    assert_eq!(joints_as_sets(&a, false), joints_as_sets(&b, true));
}

#[test]
fn a_small_part_far_from_its_hinge_is_still_revolute() {
    // A 4 cm part 20-40 cm from its hinge, turned through 69 degrees and back: its rotation
    // range times its size is small against the arc its centroid sweeps, yet it turns.
    let n_frames = 120;
    let pivot = Vector3::new(0.1, 0.0, 0.6);
    for far_m in [0.0, 0.2, 0.4] {
        let mut pts = Vec::new();
        for t in 0..n_frames {
            let s = (std::f64::consts::PI * t as f64 / (n_frames - 1) as f64).sin();
            let turn = Rotation3::from_axis_angle(&-Vector3::z_axis(), 1.2 * s);
            for link in 0..2 {
                for k in 0..20 {
                    let [u, v, w] = common::block_point(k, 0.01);
                    let p = if link == 0 {
                        Vector3::new(u, v, 0.6 + w)
                    } else {
                        turn * (Vector3::new(0.11 + far_m + u, v, 0.6 + w) - pivot) + pivot
                    };
                    pts.push([p.x, p.y, p.z]);
                }
            }
        }
        let tracks = Tracks::new(n_frames, 40, pts, vec![true; n_frames * 40]).unwrap();
        let m = discover(&tracks, &DiscoveryConfig::default())
            .unwrap()
            .model;
        assert_eq!(m.joints.len(), 1, "{far_m} m");
        let j = &m.joints[0];
        assert_eq!(j.joint_type, JointType::Revolute, "{far_m} m");
        assert!(
            Vector3::from(j.axis).cross(&Vector3::z()).norm() < 1e-3,
            "{:?}",
            j.axis
        );
        let o = Vector3::from(j.origin.unwrap());
        assert!(
            (o.xy() - pivot.xy()).norm() < 1e-3,
            "{far_m} m: origin {o:?}"
        );
        assert!(
            (j.q_range[1] - j.q_range[0] - 1.2).abs() < 0.01,
            "{:?}",
            j.q_range
        );
    }
}

/// The hinge of [`hinge`] with the child's 40 keypoints along a line, alternately
/// `width_m` / 2 either side of it, and Gaussian noise of `sigma_m` on every coordinate.
fn line_hinge(width_m: f64, sigma_m: f64) -> Tracks {
    let child = |k: usize| {
        let side = if k.is_multiple_of(2) { 0.5 } else { -0.5 };
        Vector3::new(0.11 + 0.002 * k as f64, side * width_m, 0.6)
    };
    hinge_tracks(0.5, child, sigma_m)
}

#[test]
fn a_link_thinner_than_the_noise_is_refused_and_a_thin_one_named() {
    let cfg = DiscoveryConfig::default();
    // On a line, 1 mm of noise: the child's roll is noise, and its axis came out along the
    // line (80 degrees off) without a word.
    for (width_m, sigma_m) in [(0.0, 0.001), (0.001, 0.002)] {
        match discover(&line_hinge(width_m, sigma_m), &cfg) {
            Ok(d) => panic!(
                "width {width_m} at noise {sigma_m} accepted: {:?}",
                d.model.joints
            ),
            Err(err) => assert!(
                err.is_bad_input() && err.to_string().contains("collinear"),
                "{err}"
            ),
        }
    }
    // As wide as the noise: the axis is found but poorly (15 degrees off), and said so.
    let m = discover(&line_hinge(0.001, 0.001), &cfg).unwrap().model;
    assert!(
        m.warnings.len() == 1 && m.warnings[0].contains("of a line"),
        "{:?}",
        m.warnings
    );
    // Sixteen times wider: the z axis within a degree, no warning.
    let m = discover(&line_hinge(0.016, 0.001), &cfg).unwrap().model;
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    assert_eq!(m.joints.len(), 1);
    assert!(m.joints[0].axis[2].abs() > 1f64.to_radians().cos());
}
