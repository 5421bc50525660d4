//! Tests of the whole generator against independent expectations: the truth's poses reproduce
//! the exact points, rigidity, the excitation rule, determinism, noise statistics, faults.

use super::*;
use crate::model::JointType;
use crate::truth::Truth;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

fn gen_with(kind: MechanismKind, seed: u64, noise: NoiseConfig) -> Generated {
    generate(&GenerateConfig {
        noise,
        ..GenerateConfig::new(kind, seed)
    })
    .unwrap()
}

/// The truth's 3x4 pose of link `l` at demo frame `t`, as an isometry.
fn truth_pose(truth: &Truth, t: usize, l: usize) -> Isometry3<f64> {
    let m = truth.link_poses_demo[t][l];
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::new(m[0][3], m[1][3], m[2][3]), rot)
}

fn dist(a: [f64; 3], b: Point3<f64>) -> f64 {
    (Point3::from(a) - b).norm()
}

#[test]
fn exact_points_match_truth_poses_and_links_are_rigid() {
    for kind in MechanismKind::ALL {
        let g = gen_with(kind, 1, NoiseConfig::none());
        let (tr, n) = (&g.truth, g.demo.num_points());
        assert_eq!(
            tr.labels,
            g.keypoints.iter().map(|k| k.link).collect::<Vec<_>>()
        );
        for t in 0..g.demo.num_frames() {
            for i in (0..n).filter(|&i| g.demo.is_visible(t, i)) {
                let want = truth_pose(tr, t, tr.labels[i]) * g.keypoints[i].local;
                assert!(dist(g.demo.point(t, i), want) < 1e-9, "{kind} t {t} i {i}");
            }
        }
        for m in 0..g.test.num_frames() {
            for i in (0..n).filter(|&i| g.test.is_visible(m, i)) {
                let want = g.link_poses_test[m][tr.labels[i]] * g.keypoints[i].local;
                assert!(dist(g.test.point(m, i), want) < 1e-9);
            }
        }
        // Rigidity: distances between points of one link never change.
        for i in 0..n {
            for j in (i + 1..n).filter(|&j| tr.labels[j] == tr.labels[i]).take(5) {
                let d0 = (g.demo.point3(0, i) - g.demo.point3(0, j)).norm();
                for t in (0..g.demo.num_frames())
                    .filter(|&t| g.demo.is_visible(t, i) && g.demo.is_visible(t, j))
                {
                    assert!(((g.demo.point3(t, i) - g.demo.point3(t, j)).norm() - d0).abs() < 1e-9);
                }
            }
        }
    }
}

#[test]
fn truth_is_consistent_with_forward_kinematics() {
    for kind in MechanismKind::ALL {
        let g = gen_with(kind, 2, NoiseConfig::default());
        let tr = &g.truth;
        tr.validate().unwrap();
        // serde_json's default float parsing may differ in the last bit: compare shapes and values.
        let back: Truth = serde_json::from_str(&serde_json::to_string(tr).unwrap()).unwrap();
        back.validate().unwrap();
        assert_eq!(
            (&back.labels, back.kind.as_str(), back.joints.len()),
            (&tr.labels, kind.name(), tr.joints.len())
        );
        assert!((back.joints[0].q_demo[7] - tr.joints[0].q_demo[7]).abs() < 1e-15);
        for (j, tj) in tr.joints.iter().enumerate() {
            let spec = &g.mechanism.joints[j];
            for t in [0, tr.t / 2, tr.t - 1] {
                let want = truth_pose(tr, t, tj.parent) * spec.motion(tj.q_demo[t]);
                let got = truth_pose(tr, t, tj.child);
                assert!((want.to_homogeneous() - got.to_homogeneous()).norm() < 1e-9);
            }
            // Camera-frame axis and origin at frame 0 are the local ones carried by the parent.
            let p0 = truth_pose(tr, 0, tj.parent);
            let axis = p0.rotation * Vector3::from(tj.axis_local);
            assert!((axis - Vector3::from(tj.axis)).norm() < 1e-9);
            assert!(dist(tj.origin, p0 * Point3::from(tj.origin_local)) < 1e-9);
            assert!(
                tj.q_test
                    .iter()
                    .all(|&q| q >= tj.limits[0] && q <= tj.limits[1])
            );
        }
        // Centroids are those of the labelled keypoints.
        for link in &tr.links {
            let pts: Vec<_> = g.keypoints.iter().filter(|k| k.link == link.id).collect();
            let c = pts.iter().fold(Vector3::zeros(), |s, k| s + k.local.coords) / pts.len() as f64;
            assert!(dist(link.centroid_local, Point3::from(c)) < 1e-12);
        }
    }
}

#[test]
fn demo_meets_excitation_rule_and_root_moves_least() {
    for kind in MechanismKind::ALL {
        for seed in 0..10 {
            let g = gen_with(kind, seed, NoiseConfig::default());
            let tr = &g.truth;
            for j in &tr.joints {
                let lo = j.q_demo.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = j.q_demo.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                assert!(lo >= j.limits[0] && hi <= j.limits[1]);
                let need = match j.joint_type {
                    JointType::Revolute => 30f64.to_radians(),
                    JointType::Prismatic => 0.7 * (j.limits[1] - j.limits[0]),
                };
                assert!(
                    hi - lo >= need,
                    "{kind} seed {seed}: joint {}->{} travels {}",
                    j.parent,
                    j.child,
                    hi - lo
                );
            }
            // The root's keypoint centroid travels least (paper §III-E's root rule) but moves.
            let travel: Vec<f64> = tr
                .links
                .iter()
                .map(|l| {
                    let c = Point3::from(l.centroid_local);
                    (0..tr.t)
                        .map(|t| (truth_pose(tr, t, l.id) * c - truth_pose(tr, 0, l.id) * c).norm())
                        .sum()
                })
                .collect();
            let root = travel[tr.root];
            assert!(
                root > 0.0
                    && travel
                        .iter()
                        .enumerate()
                        .all(|(l, &x)| l == tr.root || x > root),
                "{kind} {seed} {travel:?}"
            );
            // A few millimetres: the root's centroid stays within 1 cm of where it started.
            let c = Point3::from(tr.links[tr.root].centroid_local);
            let max = (0..tr.t)
                .map(|t| (truth_pose(tr, t, tr.root) * c - truth_pose(tr, 0, tr.root) * c).norm())
                .fold(0.0, f64::max);
            assert!(max < 0.01, "{kind} root wanders {max}");
        }
    }
}

/// Equal visibility and bit-equal visible points (invisible entries are NaN, never equal).
fn same_tracks(a: &crate::Tracks, b: &crate::Tracks) -> bool {
    a.visible() == b.visible()
        && a.points()
            .iter()
            .zip(b.points())
            .zip(a.visible())
            .all(|((p, q), &v)| !v || p == q)
}

#[test]
fn same_seed_same_output_other_seed_differs() {
    let a = gen_with(MechanismKind::Tree, 5, NoiseConfig::default());
    let b = gen_with(MechanismKind::Tree, 5, NoiseConfig::default());
    assert!(same_tracks(&a.demo, &b.demo) && same_tracks(&a.test, &b.test));
    assert_eq!(a.truth, b.truth);
    let c = gen_with(MechanismKind::Tree, 6, NoiseConfig::default());
    assert_ne!(a.truth.labels, c.truth.labels);
    assert_ne!(a.truth.joints[0].q_demo, c.truth.joints[0].q_demo);
    // Noise has its own random stream: the same seed without noise has the same motion.
    let d = gen_with(MechanismKind::Tree, 5, NoiseConfig::none());
    assert_eq!(a.truth, d.truth);
}

#[test]
fn keypoints_cover_every_link_and_start_visible_in_the_image() {
    for kind in MechanismKind::ALL {
        for (seed, n) in [(0, 256), (1, 1024), (2, 64), (3, 6)] {
            let g = generate(&GenerateConfig {
                num_points: n,
                ..GenerateConfig::new(kind, seed)
            })
            .unwrap();
            let l = g.mechanism.num_links();
            let min = MIN_POINTS_PER_LINK.min(n / l);
            for link in 0..l {
                let c = g.truth.labels.iter().filter(|&&x| x == link).count();
                assert!(c >= min, "{kind} N {n}: link {link} has {c} < {min} points");
            }
            for i in 0..n {
                assert!(
                    g.demo.is_visible(0, i),
                    "{kind}: point {i} not visible at frame 0"
                );
                let p = g.truth_point(0, i);
                let uv = g.intrinsics.project(p.coords.into()).unwrap();
                assert!(g.intrinsics.contains(uv));
            }
        }
    }
}

impl Generated {
    /// Exact position of keypoint `i` at demo frame `t` from the truth.
    fn truth_point(&self, t: usize, i: usize) -> Point3<f64> {
        truth_pose(&self.truth, t, self.truth.labels[i]) * self.keypoints[i].local
    }
}

#[test]
fn whole_mechanism_stays_in_the_image() {
    for kind in MechanismKind::ALL {
        for seed in 0..4 {
            let g = gen_with(kind, seed, NoiseConfig::none());
            // Mean depth of the keypoints in frame 0: how far back the camera stands.
            let depth =
                (0..g.truth.n).map(|i| g.truth_point(0, i).z).sum::<f64>() / g.truth.n as f64;
            assert!(
                (0.4..1.0).contains(&depth),
                "{kind}: keypoints {depth} m away"
            );
            let poses = (0..g.truth.t).map(|t| {
                (0..g.mechanism.num_links())
                    .map(|l| truth_pose(&g.truth, t, l))
                    .collect()
            });
            for frame in poses
                .chain(g.link_poses_test.iter().cloned())
                .collect::<Vec<Vec<_>>>()
            {
                for (l, link) in g.mechanism.links.iter().enumerate() {
                    for c in link.boxes.iter().flat_map(|b| b.corners()) {
                        let uv = g.intrinsics.project((frame[l] * c).coords.into()).unwrap();
                        assert!(
                            g.intrinsics.contains(uv),
                            "{kind} seed {seed}: corner at {uv:?}"
                        );
                    }
                }
            }
        }
    }
}

/// Share of visible entries over frames 1.. (frame 0 is the tracker's query frame).
fn visible_share(tr: &crate::Tracks) -> f64 {
    let from = tr.num_points();
    tr.visible()[from..].iter().filter(|&&v| v).count() as f64 / (tr.visible().len() - from) as f64
}

#[test]
fn dropout_removes_its_share_in_bursts() {
    for (noise, p) in [(NoiseConfig::default(), 0.05), (NoiseConfig::hard(), 0.15)] {
        let cfg = GenerateConfig {
            noise,
            num_points: 512,
            ..GenerateConfig::new(MechanismKind::Lamp, 3)
        };
        let g = generate(&cfg).unwrap();
        let exact = generate(&GenerateConfig {
            noise: NoiseConfig::none(),
            ..cfg
        })
        .unwrap();
        // Geometry alone already hides some points (back-facing, occluded).
        let geometric = visible_share(&exact.demo);
        assert!(geometric < 1.0 && geometric > 0.5, "{geometric}");
        let ratio = visible_share(&g.demo) / geometric;
        assert!(
            (ratio - (1.0 - p)).abs() < 0.015,
            "visible ratio {ratio}, dropout {p}"
        );
        // Noise only ever removes points.
        assert!(
            g.demo
                .visible()
                .iter()
                .zip(exact.demo.visible())
                .all(|(&a, &b)| !a || b)
        );
        // Mean burst length ~ 4 frames: runs of dropped frames where the geometry shows the point.
        let (mut runs, mut dropped) = (0usize, 0usize);
        for i in 0..g.demo.num_points() {
            let mut inside = false;
            for t in 1..g.demo.num_frames() {
                let gone = exact.demo.is_visible(t, i) && !g.demo.is_visible(t, i);
                dropped += gone as usize;
                runs += (gone && !inside) as usize;
                inside = gone;
            }
        }
        let mean = dropped as f64 / runs as f64;
        assert!((2.8..4.5).contains(&mean), "mean burst {mean}");
        let test_ratio = visible_share(&g.test) / visible_share(&exact.test);
        assert!(
            (test_ratio - (1.0 - p)).abs() < 0.03,
            "test visible ratio {test_ratio}"
        );
    }
}

#[test]
fn noise_has_the_configured_statistics() {
    let noise = NoiseConfig::default();
    let g = gen_with(MechanismKind::Ruler, 4, noise);
    let k = g.intrinsics;
    let (mut dz, mut du) = (Vec::new(), Vec::new());
    for t in 0..g.demo.num_frames() {
        for i in (0..g.demo.num_points()).filter(|&i| g.demo.is_visible(t, i)) {
            let truth = g.truth_point(t, i);
            let obs = g.demo.point(t, i);
            dz.push(obs[2] - truth.z);
            let (a, b) = (
                k.project(obs).unwrap(),
                k.project(truth.coords.into()).unwrap(),
            );
            du.extend([a[0] - b[0], a[1] - b[1]]);
            // Depth comes in whole millimetres.
            assert!((obs[2] / k.depth_scale - (obs[2] / k.depth_scale).round()).abs() < 1e-6);
        }
    }
    let stats = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (
            m,
            (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt(),
        )
    };
    let (mz, sz) = stats(&dz);
    // Gaussian noise plus uniform rounding error of one depth unit: variance s^2 + q^2 / 12.
    let want = (noise.sigma_z.powi(2) + k.depth_scale.powi(2) / 12.0).sqrt();
    assert!(
        mz.abs() < 1e-4 && (sz / want - 1.0).abs() < 0.05,
        "depth error mean {mz}, std {sz} vs {want}"
    );
    let (mu, su) = stats(&du);
    assert!(
        mu.abs() < 0.02 && (su / noise.sigma_px - 1.0).abs() < 0.05,
        "pixel error mean {mu}, std {su}"
    );
}

#[test]
fn faults_do_what_they_say() {
    let faults = FaultConfig {
        swap_fraction: 0.2,
        drift_fraction: 0.1,
        drift_speed: 2e-4,
        long_occlusion_fraction: 0.1,
    };
    let cfg = GenerateConfig {
        noise: NoiseConfig::none(),
        faults,
        ..GenerateConfig::new(MechanismKind::Tree, 8)
    };
    let g = generate(&cfg).unwrap();
    let clean = generate(&GenerateConfig {
        faults: FaultConfig::default(),
        ..cfg
    })
    .unwrap();
    let (n, last) = (cfg.num_points, cfg.num_frames - 1);
    let r = &g.faults;
    assert_eq!(
        (r.swaps.len(), r.drifting.len(), r.long_occlusions.len()),
        (51, 26, 26)
    );
    for s in &r.swaps {
        assert_ne!(s.target_link, g.truth.labels[s.track]);
        // From the swap on, the track is the target's point on the other link.
        let target = truth_pose(&g.truth, last, s.target_link) * g.keypoints[s.target].local;
        if g.demo.is_visible(last, s.track) {
            assert!(dist(g.demo.point(last, s.track), target) < 1e-9);
        }
        let drifts = r.drifting.contains(&s.track);
        if !drifts && s.frame > 0 && g.demo.is_visible(s.frame - 1, s.track) {
            assert!(
                dist(
                    g.demo.point(s.frame - 1, s.track),
                    g.truth_point(s.frame - 1, s.track)
                ) < 1e-9
            );
        }
    }
    for &i in r
        .drifting
        .iter()
        .filter(|&&i| !r.swaps.iter().any(|s| s.track == i))
    {
        let drifted = (0..=last)
            .filter(|&t| g.demo.is_visible(t, i))
            .any(|t| dist(g.demo.point(t, i), g.truth_point(t, i)) > 0.005);
        assert!(drifted, "track {i} did not drift");
    }
    for o in &r.long_occlusions {
        assert!(o.len >= 3 * cfg.num_frames / 10 - 1 && o.len <= 6 * cfg.num_frames / 10 + 1);
        assert!((o.start..o.start + o.len).all(|t| !g.demo.is_visible(t, o.track)));
    }
    // Faults touch only the demo and only the tracks they name.
    assert!(same_tracks(&g.test, &clean.test));
    assert_eq!(g.truth, clean.truth);
    let named = |i: usize| {
        r.swaps.iter().any(|s| s.track == i)
            || r.drifting.contains(&i)
            || r.long_occlusions.iter().any(|o| o.track == i)
    };
    for i in (0..n).filter(|&i| !named(i)) {
        assert!((0..=last).all(|t| g.demo.is_visible(t, i) == clean.demo.is_visible(t, i)));
    }
}

#[test]
fn invalid_configs_are_rejected_with_a_reason() {
    let base = GenerateConfig::new(MechanismKind::Ruler, 0);
    for (cfg, word) in [
        (
            GenerateConfig {
                num_points: 5,
                ..base
            },
            "N = 5",
        ),
        (
            GenerateConfig {
                num_frames: 9,
                ..base
            },
            "T = 9",
        ),
        (
            GenerateConfig {
                num_test: 0,
                ..base
            },
            "M = 0",
        ),
        (
            GenerateConfig {
                noise: NoiseConfig {
                    dropout: 1.0,
                    ..NoiseConfig::default()
                },
                ..base
            },
            "dropout",
        ),
        (
            GenerateConfig {
                faults: FaultConfig {
                    swap_fraction: -0.1,
                    ..FaultConfig::default()
                },
                ..base
            },
            "fault",
        ),
    ] {
        let err = generate(&cfg).unwrap_err();
        assert!(
            matches!(err, crate::OrigamiError::InvalidInput(_)) && err.to_string().contains(word),
            "{err}"
        );
    }
    // The smallest accepted sizes work.
    let g = generate(&GenerateConfig {
        num_points: 6,
        num_frames: 10,
        num_test: 1,
        ..base
    })
    .unwrap();
    assert_eq!(
        (
            g.demo.num_frames(),
            g.test.num_frames(),
            g.demo.num_points()
        ),
        (10, 1, 6)
    );
}

// Speed is the perf report's to measure (discovery at N = 1024), not a test's; here, the contents.
#[test]
fn a_large_demo_has_every_point_on_every_link() {
    let cfg = GenerateConfig {
        num_points: 1024,
        ..GenerateConfig::new(MechanismKind::Lamp, 0)
    };
    let g = generate(&cfg).unwrap();
    assert_eq!((g.demo.num_frames(), g.demo.num_points()), (250, 1024));
    assert_eq!(g.test.num_points(), 1024);
    assert_eq!(g.truth.labels.len(), 1024);
    let links = g.mechanism.links.len();
    for l in 0..links {
        let n = g.truth.labels.iter().filter(|&&x| x == l).count();
        assert!(n >= 1024 / (4 * links), "link {l}: {n} of 1024 points");
    }
}

/// Extents (m) of `pts` along their principal axes, largest first.
fn principal_extents(pts: &[Point3<f64>]) -> [f64; 3] {
    let n = pts.len().max(1) as f64;
    let mean = pts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let cov = pts.iter().fold(Matrix3::zeros(), |c, p| {
        let d = p.coords - mean;
        c + d * d.transpose()
    });
    let axes = cov.symmetric_eigen().eigenvectors;
    let mut ext: [f64; 3] = std::array::from_fn(|k| {
        let a = axes.column(k);
        let (lo, hi) = pts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let x = a.dot(&(p.coords - mean));
                (lo.min(x), hi.max(x))
            });
        (hi - lo).max(0.0)
    });
    ext.sort_by(|a, b| b.total_cmp(a));
    ext
}

/// Rigid motion y = R x + t minimising the weighted squared residuals of `xs` onto `ys`.
fn weighted_fit(
    xs: &[Vector3<f64>],
    ys: &[Vector3<f64>],
    w: &[f64],
) -> (Matrix3<f64>, Vector3<f64>) {
    let sw: f64 = w.iter().sum();
    let mx = xs.iter().zip(w).map(|(x, &w)| w * x).sum::<Vector3<f64>>() / sw;
    let my = ys.iter().zip(w).map(|(y, &w)| w * y).sum::<Vector3<f64>>() / sw;
    let h = xs
        .iter()
        .zip(ys)
        .zip(w)
        .fold(Matrix3::zeros(), |h, ((x, y), &w)| {
            h + w * (x - mx) * (y - my).transpose()
        });
    let r = crate::estimator::rigid::rotation_from_covariance(&h);
    (r, my - r * mx)
}

/// How far the exact keypoints of links `a` and `b` are from moving as one rigid body over the
/// demo (m): the RMS residual of the best single rigid body (generalised Procrustes: one shape,
/// one pose per frame, the points visible in each frame), each link weighted equally so that the
/// bigger link cannot hide the smaller one's misfit.
fn rigid_misfit(g: &Generated, a: usize, b: usize) -> f64 {
    let tr = &g.truth;
    let ids: Vec<usize> = (0..tr.n)
        .filter(|&i| tr.labels[i] == a || tr.labels[i] == b)
        .collect();
    let count = |l: usize| ids.iter().filter(|&&i| tr.labels[i] == l).count() as f64;
    let (na, nb) = (count(a), count(b));
    let w: Vec<f64> = ids
        .iter()
        .map(|&i| 1.0 / if tr.labels[i] == a { na } else { nb })
        .collect();
    let frames: Vec<Vec<(usize, Vector3<f64>)>> = (0..tr.t)
        .map(|t| {
            (0..ids.len())
                .filter(|&k| g.demo.is_visible(t, ids[k]))
                .map(|k| (k, g.truth_point(t, ids[k]).coords))
                .collect()
        })
        .collect();
    // Every keypoint is visible at frame 0: start from that shape.
    let mut shape: Vec<Vector3<f64>> = ids.iter().map(|&i| g.truth_point(0, i).coords).collect();
    let mut misfit = f64::INFINITY;
    for _ in 0..50 {
        let mut sum = vec![Vector3::zeros(); ids.len()];
        let mut seen = vec![0.0; ids.len()];
        let (mut ss, mut ws) = (0.0, 0.0);
        for frame in &frames {
            let xs: Vec<Vector3<f64>> = frame.iter().map(|&(k, _)| shape[k]).collect();
            let ys: Vec<Vector3<f64>> = frame.iter().map(|&(_, y)| y).collect();
            let fw: Vec<f64> = frame.iter().map(|&(k, _)| w[k]).collect();
            let (r, t) = weighted_fit(&xs, &ys, &fw);
            for ((&(k, y), x), &wk) in frame.iter().zip(&xs).zip(&fw) {
                ss += wk * (r * x + t - y).norm_squared();
                ws += wk;
                sum[k] += r.transpose() * (y - t);
                seen[k] += 1.0;
            }
        }
        let rms = (ss / ws).sqrt();
        let done = misfit - rms < 1e-4 * rms;
        misfit = misfit.min(rms);
        if done {
            break;
        }
        for k in 0..ids.len() {
            shape[k] = sum[k] / seen[k];
        }
    }
    misfit
}

/// RMS 3D error of the observed points against the exact ones (m).
fn observation_noise(g: &Generated) -> f64 {
    let (mut ss, mut n) = (0.0, 0usize);
    for t in 0..g.demo.num_frames() {
        for i in (0..g.demo.num_points()).filter(|&i| g.demo.is_visible(t, i)) {
            ss += (g.demo.point3(t, i) - g.truth_point(t, i)).norm_squared();
            n += 1;
        }
    }
    (ss / n as f64).sqrt()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median absolute deviation from its median of the distance between tracks `i` and `j` over
/// the frames that show both, exact (`exact`) or observed; None when fewer than 10 frames do.
fn distance_mad(g: &Generated, i: usize, j: usize, exact: bool) -> Option<f64> {
    let at = |t: usize, k: usize| {
        if exact {
            g.truth_point(t, k)
        } else {
            g.demo.point3(t, k)
        }
    };
    let mut d: Vec<f64> = (0..g.demo.num_frames())
        .filter(|&t| g.demo.is_visible(t, i) && g.demo.is_visible(t, j))
        .map(|t| (at(t, i) - at(t, j)).norm())
        .collect();
    if d.len() < 10 {
        return None;
    }
    let m = median(&mut d);
    let mut dev: Vec<f64> = d.iter().map(|x| (x - m).abs()).collect();
    Some(median(&mut dev))
}

/// The estimator's view of links `a` and `b` (paper Eq. 2): the median over pairs of a point of
/// `a` and a point of `b` of their exact distance MAD, and the median over pairs within one link
/// of their observed distance MAD (what noise alone gives).
fn cross_and_noise_mad(g: &Generated, a: usize, b: usize) -> (f64, f64) {
    let of =
        |l: usize| -> Vec<usize> { (0..g.truth.n).filter(|&i| g.truth.labels[i] == l).collect() };
    let (ia, ib) = (of(a), of(b));
    let mut cross: Vec<f64> = ia
        .iter()
        .flat_map(|&i| ib.iter().map(move |&j| (i, j)))
        .filter_map(|(i, j)| distance_mad(g, i, j, true))
        .collect();
    let mut within: Vec<f64> = [&ia, &ib]
        .into_iter()
        .flat_map(|ids| {
            ids.iter()
                .enumerate()
                .flat_map(move |(k, &i)| ids[k + 1..].iter().map(move |&j| (i, j)))
        })
        .filter_map(|(i, j)| distance_mad(g, i, j, false))
        .collect();
    (median(&mut cross), median(&mut within))
}

#[test]
fn tree_links_get_well_spread_keypoints_in_every_frame() {
    for seed in 0..10 {
        // Without noise, visibility is the geometry's alone (no dropouts).
        let g = gen_with(MechanismKind::Tree, seed, NoiseConfig::none());
        let tr = &g.truth;
        for l in 0..g.mechanism.num_links() {
            let ids: Vec<usize> = (0..tr.n).filter(|&i| tr.labels[i] == l).collect();
            // A share by area, not the floor that tops up links showing too little.
            assert!(
                ids.len() > MIN_POINTS_PER_LINK,
                "tree seed {seed}: link {l} has only {} points",
                ids.len()
            );
            let local = |i: &usize| g.keypoints[*i].local;
            let all: Vec<Point3<f64>> = ids.iter().map(local).collect();
            let e = principal_extents(&all);
            assert!(
                e[1] >= 0.015,
                "tree seed {seed}: link {l} keypoints span only {e:?} m"
            );
            for t in 0..tr.t {
                let shown: Vec<Point3<f64>> = ids
                    .iter()
                    .filter(|&&i| g.demo.is_visible(t, i))
                    .map(local)
                    .collect();
                let e = principal_extents(&shown);
                assert!(
                    e[1] >= 0.015,
                    "tree seed {seed} frame {t}: link {l} shows {} points spanning {e:?} m",
                    shown.len()
                );
            }
        }
    }
}

#[test]
fn tree_block_and_lid_move_distinguishably() {
    for seed in 0..10 {
        let g = gen_with(MechanismKind::Tree, seed, NoiseConfig::default());
        let noise = observation_noise(&g);
        let misfit = rigid_misfit(&g, 2, 4);
        assert!(
            misfit > 2.0 * noise,
            "tree seed {seed}: block and lid fit one rigid body to {misfit} m, noise {noise} m"
        );
        let (cross, within) = cross_and_noise_mad(&g, 2, 4);
        assert!(
            cross > 2.5 * within,
            "tree seed {seed}: block-lid distance MAD {cross} m, within a link {within} m"
        );
    }
}

#[test]
fn adjacent_links_never_move_as_one_rigid_body() {
    // A floor for every kind; the weakest pair is the lamp's base and lower arm (about 1.4 times
    // the noise at worst), the tree's block and lid give at least 2.6 times.
    for kind in MechanismKind::ALL {
        for seed in 0..10 {
            let g = gen_with(kind, seed, NoiseConfig::default());
            let noise = observation_noise(&g);
            for j in &g.truth.joints {
                let misfit = rigid_misfit(&g, j.parent, j.child);
                assert!(
                    misfit > 1.25 * noise,
                    "{kind} seed {seed}: links {} and {} fit one rigid body to {misfit} m, noise {noise} m",
                    j.parent,
                    j.child
                );
            }
        }
    }
}
