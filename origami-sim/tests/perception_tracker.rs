//! The simulated camera and tracker against independent expectations: noise-free lifted points
//! are the keypoints' true camera-frame positions (up to the 1 mm depth step), hidden points
//! are invisible, the depth image agrees with the tracker, runs repeat per seed.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use origami_core::env::Env;
use origami_sim::perception::{
    PARKED_ARM_Q, RecordConfig, SampleConfig, SimCamera, Tracker, TrackerConfig, record,
    sample_keypoints,
};
use origami_sim::{EnvConfig, ObsMode, Scene, SceneConfig, SimEnv, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn knife_scene(q: f64) -> Scene {
    let root = Isometry3::from_parts(
        Translation3::new(0.16, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4),
    );
    Scene::new(
        &Task::KnifeA.object(),
        &SceneConfig::default(),
        &root,
        &[q],
        &PARKED_ARM_Q,
    )
    .unwrap()
}

/// The arm's joints with the gripper pointing down and its tool point at `tool_m` (over the
/// knife of [`knife_scene`], where it hides part of the handle from the camera).
fn arm_over(tool_m: [f64; 3]) -> [f64; 6] {
    use origami_core::arm::{IkConfig, IkSolver, So101};
    let seed = origami_sim::env::home_q();
    let mut q = seed;
    let mut ik = IkSolver::new(So101::new(), IkConfig::default()).unwrap();
    ik.reach(&seed, &tool_m.into(), 1e-5, 200, &mut q).unwrap();
    q
}

/// Tool point over the middle of [`knife_scene`]'s handle, 3 cm above the table, m.
const OVER_KNIFE_M: [f64; 3] = [0.23, 0.03, 0.03];

#[test]
fn noise_free_points_are_the_true_points_within_the_depth_step() {
    let mut scene = knife_scene(0.04);
    let cam = SimCamera::of_scene(&scene).unwrap();
    let kps = sample_keypoints(&scene, &cam, &SampleConfig::default()).unwrap();
    assert_eq!(kps.len(), 256);
    assert!(kps.iter().filter(|k| k.link == 1).count() >= 24);
    let mut tr = Tracker::new(kps.clone(), TrackerConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let before: u64 = rng.clone().random();
    let root = scene.object_link_pose(0);
    for q in [0.04, 0.03, 0.01] {
        scene.set_object_state(&root, &[q]).unwrap();
        tr.observe(&scene, &cam, &mut rng).unwrap();
        let mut seen = 0;
        for (i, kp) in kps.iter().enumerate() {
            let world = scene.object_link_pose(kp.link) * Point3::from(kp.local_m);
            let truth = cam.camera_from_world() * world;
            if tr.visible()[i] {
                seen += 1;
                let p = Point3::from(tr.points()[i]);
                // z rounded to 1 mm; x, y scale with it along the pixel's ray.
                assert!(
                    (p.z - truth.z).abs() <= 0.0005 + 1e-9,
                    "{i}: {p} vs {truth}"
                );
                assert!((p - truth).norm() <= 0.0006, "{i}: {p} vs {truth}");
            }
        }
        assert!(seen > 200, "q {q}: {seen} visible");
    }
    // The blade's tip sampled when out is hidden inside the handle when pulled in.
    let out_pts: Vec<usize> = (0..kps.len())
        .filter(|&i| {
            let p = kps[i].local_m;
            // Out of the handle's front (x = 0.15) at q = 0.04, inside it at q = 0.01.
            kps[i].link == 1 && p[0] > 0.115 && p[0] < 0.135 && p[2] < 0.0136
        })
        .collect();
    assert!(!out_pts.is_empty());
    assert!(out_pts.iter().all(|&i| !tr.visible()[i]));
    // Noise off: the caller's generator is untouched.
    assert_eq!(rng.random::<u64>(), before);
}

#[test]
fn the_arm_hides_what_is_under_it_and_depth_images_agree() {
    let mut scene = knife_scene(0.02);
    let cam = SimCamera::of_scene(&scene).unwrap();
    let kps = sample_keypoints(&scene, &cam, &SampleConfig::default()).unwrap();
    let mut tr = Tracker::new(kps.clone(), TrackerConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    tr.observe(&scene, &cam, &mut rng).unwrap();
    let free: Vec<bool> = tr.visible().to_vec();
    // Depth image pixel of a visible point: its z within the depth step and pixel rounding.
    let img = cam.depth_image(&scene).unwrap();
    let (mut agree, mut total) = (0, 0);
    for i in (0..kps.len()).filter(|&i| free[i]) {
        let [u, v] = tr.uv()[i];
        let d = img.get(u.round() as u32, v.round() as u32) as f64 * 0.001;
        total += 1;
        // The rounded pixel may fall off an edge onto the table: most agree, not all.
        if (d - tr.points()[i][2]).abs() < 0.003 {
            agree += 1;
        }
    }
    assert!(agree as f64 >= 0.8 * total as f64, "{agree} of {total}");
    // The arm's gripper brought down over the handle hides some points, never shows new ones.
    scene.set_arm_q(&arm_over(OVER_KNIFE_M)).unwrap();
    tr.observe(&scene, &cam, &mut rng).unwrap();
    let hidden = (0..kps.len())
        .filter(|&i| free[i] && !tr.visible()[i])
        .count();
    assert!((0..kps.len()).all(|i| free[i] || !tr.visible()[i]));
    let qp = cam.frame_rays(&scene);
    let by_arm = (0..kps.len())
        .filter(|&i| {
            let w = scene.object_link_pose(kps[i].link) * Point3::from(kps[i].local_m);
            let uv = cam.project_world(&w).unwrap();
            matches!(
                cam.cast(&qp, uv).map(|h| h.body),
                Some(origami_sim::SceneBody::Arm(_))
            )
        })
        .count();
    assert_eq!(hidden, by_arm);
    assert!(
        hidden > 0,
        "the gripper over the handle hides nothing of the knife"
    );
}

#[test]
fn noise_follows_the_config_and_repeats_per_seed() {
    let mut cfg = RecordConfig::new(Task::Ruler, 5);
    cfg.num_frames = 20;
    cfg.num_test = 5;
    cfg.scene.randomisation.pixel_noise_px = 0.5;
    cfg.scene.randomisation.depth_noise_m = 0.002;
    cfg.scene.randomisation.tracker_dropout = 0.1;
    let a = record(&cfg).unwrap();
    let b = record(&cfg).unwrap();
    // Bit for bit (NaN != NaN, so compare bits).
    let bits = |t: &origami_core::Tracks| -> Vec<u64> {
        t.points().iter().flatten().map(|v| v.to_bits()).collect()
    };
    assert_eq!(a.demo.visible(), b.demo.visible());
    assert_eq!(bits(&a.demo), bits(&b.demo));
    assert_eq!(bits(&a.test), bits(&b.test));
    let with = |f: &dyn Fn(&mut RecordConfig)| {
        let mut c = cfg.clone();
        f(&mut c);
        record(&c).unwrap()
    };
    let clean = with(&|c| c.scene.randomisation = Default::default());
    let both_visible = |a: &origami_core::Tracks, b: &origami_core::Tracks| -> Vec<usize> {
        (0..a.visible().len())
            .filter(|&i| a.visible()[i] && b.visible()[i])
            .collect()
    };
    // Dropout: 10% of the points the same noise without dropout sees (binomial: 0.9 within
    // about 0.005 for these ~4500 points).
    let no_dropout = with(&|c| c.scene.randomisation.tracker_dropout = 0.0);
    let count = |t: &origami_core::Tracks| t.visible().iter().filter(|v| **v).count() as f64;
    let ratio = count(&a.demo) / count(&no_dropout.demo);
    assert!((0.88..0.92).contains(&ratio), "visible ratio {ratio}");
    // Depth noise alone: 2 mm against the clean recording's 1 mm (the recorder's floor,
    // min_depth_noise_m). With one seed and neither drawing jitter or dropout, both draw the
    // same normal deviates, so z differs by (2 - 1) mm times one deviate, plus two 1 mm
    // roundings (1/12 mm^2 each).
    let depth_only = with(&|c| {
        c.scene.randomisation.pixel_noise_px = 0.0;
        c.scene.randomisation.tracker_dropout = 0.0;
    });
    let both = both_visible(&depth_only.demo, &clean.demo);
    let sq: f64 = both
        .iter()
        .map(|&i| (depth_only.demo.points()[i][2] - clean.demo.points()[i][2]).powi(2))
        .sum();
    let rms = (sq / both.len() as f64).sqrt();
    let want = ((0.002f64 - 0.001).powi(2) + 2.0 * 0.001f64.powi(2) / 12.0).sqrt();
    assert!(
        (rms / want - 1.0).abs() < 0.05,
        "z rms {rms}, {want} expected"
    );
    // Pixel noise: the noisy points project 0.5 px per axis from the clean ones (a little
    // less: a point pushed far off its link's face fails the visibility test and is lost).
    let k = a.intrinsics;
    let both = both_visible(&a.demo, &clean.demo);
    let sq_px: f64 = both
        .iter()
        .map(|&i| {
            let (p, c) = (a.demo.points()[i], clean.demo.points()[i]);
            let du = k.fx * (p[0] / p[2] - c[0] / c[2]);
            let dv = k.fy * (p[1] / p[2] - c[1] / c[2]);
            du * du + dv * dv
        })
        .sum();
    let rms_px = (sq_px / (2.0 * both.len() as f64)).sqrt();
    assert!((0.45..0.51).contains(&rms_px), "pixel jitter {rms_px} px");
}

#[test]
fn frame_rays_answer_what_rapiers_query_pipeline_answers() {
    // The culled casts against Rapier's own BVH walk, on every second pixel of a knife scene
    // with the arm parked and with the arm brought down over the object, and of a ruler scene.
    let ruler_root = Isometry3::from_parts(
        Translation3::new(0.22, -0.05, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.7),
    );
    let ruler = Scene::new(
        &Task::Ruler.object(),
        &SceneConfig::default(),
        &ruler_root,
        &[0.6, -0.9],
        &origami_sim::env::home_q(),
    )
    .unwrap();
    let mut over = knife_scene(0.02);
    over.set_arm_q(&arm_over(OVER_KNIFE_M)).unwrap();
    for (name, scene) in [
        ("knife", knife_scene(0.03)),
        ("knife, arm over it", over),
        ("ruler", ruler),
    ] {
        let cam = SimCamera::of_scene(&scene).unwrap();
        let rays = cam.frame_rays(&scene);
        let qp = scene.world().query_pipeline();
        let eye = Point3::from(cam.world_from_camera().translation.vector);
        let k = *cam.intrinsics();
        let (mut hits, mut arm, mut onto_hits) = (0, 0, 0);
        let bodies: Vec<origami_sim::SceneBody> = std::iter::once(origami_sim::SceneBody::Table)
            .chain((0..scene.object().links.len()).map(origami_sim::SceneBody::Object))
            .collect();
        for v in (0..k.height).step_by(2) {
            for u in (0..k.width).step_by(2) {
                let uv = [u as f64, v as f64];
                let ours = cam.cast(&rays, uv);
                let dir = cam.ray_dir_world(uv);
                let ray = rapier3d::prelude::Ray::new(
                    origami_sim::convert::point_to_rapier(&eye),
                    origami_sim::convert::vec_to_rapier(&dir),
                );
                let theirs = qp.cast_ray_and_get_normal(&ray, 5.0, true);
                match (ours, theirs) {
                    (None, None) => {}
                    (Some(a), Some((c, h))) => {
                        hits += 1;
                        arm += usize::from(matches!(a.body, origami_sim::SceneBody::Arm(_)));
                        let p = eye + dir * f64::from(h.time_of_impact);
                        assert!((a.point_world - p).norm() < 1e-6, "{name} {uv:?}");
                        // Where two overlapping arm shapes, or two ruler segments lying on
                        // each other, meet the ray at one point (the point is checked above),
                        // either may be named first.
                        let same = Some(a.body) == scene.body_of_collider(c);
                        let touching = matches!(
                            (Some(a.body), scene.body_of_collider(c)),
                            (
                                Some(origami_sim::SceneBody::Arm(_)),
                                Some(origami_sim::SceneBody::Arm(_))
                            ) | (
                                Some(origami_sim::SceneBody::Object(_)),
                                Some(origami_sim::SceneBody::Object(_))
                            )
                        );
                        assert!(same || touching, "{name} {uv:?}: {a:?} vs {c:?}");
                    }
                    (a, b) => panic!("{name} {uv:?}: ours {a:?}, Rapier's {b:?}"),
                }
                // The tracker's test (is this body the first thing seen?) agrees with the
                // full first-hit search, hidden and missed points included.
                for body in bodies.iter().copied() {
                    let onto = cam.cast_onto(&rays, uv, body);
                    let first = ours.filter(|h| h.body == body);
                    // A body whose surface meets the first hit's body at the hit point (two
                    // ruler segments lying on each other, seen at their shared edge) is as
                    // much the first thing seen.
                    let tie = matches!((onto, ours), (Some(o), Some(f))
                        if o.body == body && (o.point_world - f.point_world).norm() < 1e-9);
                    assert!(
                        onto == first || tie,
                        "{name} {uv:?} onto {body:?}: {onto:?}, first hit {ours:?}"
                    );
                    onto_hits += usize::from(onto.is_some());
                }
            }
        }
        assert!(hits > 10_000, "{name}: {hits} hits");
        assert!(
            onto_hits > 10_000,
            "{name}: {onto_hits} hits onto the table and object"
        );
        if name.contains("over") {
            assert!(arm > 100, "{name}: the arm is hit by {arm} rays");
        }
    }
}

#[test]
fn a_tracker_reusing_its_last_frame_sees_what_a_fresh_one_sees() {
    // Random actions swing the arm over the ruler, hiding and uncovering points of links that
    // lie still, and now and then push a link: every frame, the tracker that reuses the hits
    // (and, away from anything that moved, the answers) of unmoved links must report bit for
    // bit what a tracker with no past reports.
    let mut env = SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt).unwrap();
    let mut actions = ChaCha8Rng::seed_from_u64(7);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut still, mut moved, mut hidden_while_still, mut shown_while_still) = (0, 0, 0, 0);
    for seed in 0..3 {
        env.reset(Some(seed)).unwrap();
        let scene = env.scene().unwrap();
        let cam = SimCamera::of_scene(scene).unwrap();
        let kps = sample_keypoints(scene, &cam, &SampleConfig::default()).unwrap();
        let mut kept = Tracker::new(kps.clone(), TrackerConfig::default()).unwrap();
        let mut last_visible = vec![false; kps.len()];
        for _ in 0..150 {
            let a: Vec<f32> = (0..3).map(|_| actions.random_range(-1.0..1.0)).collect();
            if env.step(&a).unwrap().done() {
                break;
            }
            let scene = env.scene().unwrap();
            kept.observe(scene, &cam, &mut rng).unwrap();
            let mut fresh = Tracker::new(kps.clone(), TrackerConfig::default()).unwrap();
            fresh.observe(scene, &cam, &mut rng).unwrap();
            assert_eq!(kept.visible(), fresh.visible());
            let bits = |t: &Tracker| -> Vec<u64> {
                t.points().iter().flatten().map(|v| v.to_bits()).collect()
            };
            assert_eq!(bits(&kept), bits(&fresh));
            let uv_bits = |t: &Tracker| -> Vec<u64> {
                t.uv().iter().flatten().map(|v| v.to_bits()).collect()
            };
            assert_eq!(uv_bits(&kept), uv_bits(&fresh));
            let unchanged = kept.links_unchanged();
            still += unchanged.iter().filter(|&&u| u).count();
            moved += unchanged.iter().filter(|&&u| !u).count();
            hidden_while_still += kps
                .iter()
                .enumerate()
                .filter(|(i, k)| unchanged[k.link] && last_visible[*i] && !kept.visible()[*i])
                .count();
            shown_while_still += kps
                .iter()
                .enumerate()
                .filter(|(i, k)| unchanged[k.link] && !last_visible[*i] && kept.visible()[*i])
                .count();
            last_visible.copy_from_slice(kept.visible());
        }
    }
    assert!(
        still > 50 && moved > 50,
        "{still} still, {moved} moved link-frames"
    );
    assert!(
        hidden_while_still > 0 && shown_while_still > 0,
        "the arm hid {hidden_while_still} and uncovered {shown_while_still} points of links lying still"
    );
}
