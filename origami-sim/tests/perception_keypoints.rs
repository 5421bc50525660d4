//! The `keypoints` observation mode: its layout (arm state, then 3N displacements goal - now
//! in the camera frame, then N visibility flags) and bounds, and that the displacements track
//! the simulator's true keypoint positions within the camera's noise: within the 1 mm depth
//! quantisation without noise, and with the RMS error that a given depth noise implies.

use nalgebra::Point3;
use origami_core::arm::NUM_JOINTS;
use origami_core::env::{Env, Space};
use origami_core::estimator::{DiscoveryConfig, discover};
use origami_sim::perception::observe::CACHE_FORMAT;
use origami_sim::perception::{
    CameraObs, CameraSource, PerceptionModel, RecordConfig, SimCamera, record,
};
use origami_sim::{EnvConfig, ScriptedPolicy, SimEnv, Task};
use std::sync::Arc;

/// The ruler's model from its own recorded demo (as `model_for` makes it, without the cache).
fn ruler_model() -> Arc<PerceptionModel> {
    let rec = record(&RecordConfig::new(Task::Ruler, 0)).unwrap();
    let d = discover(&rec.demo, &DiscoveryConfig::default()).unwrap();
    Arc::new(PerceptionModel {
        format: CACHE_FORMAT.into(),
        task: "ruler".into(),
        key: "test".into(),
        seed: 0,
        keypoints: rec.keypoints,
        model: d.model,
    })
}

/// The keypoints part alone (no object pose: tests/object_pose.rs covers that part).
fn keypoints_env(model: &Arc<PerceptionModel>, depth_noise_m: f64) -> SimEnv {
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.scene.randomisation.depth_noise_m = depth_noise_m;
    let src = CameraSource::new(CameraObs::Keypoints, model.clone(), false, false, false).unwrap();
    SimEnv::with_source(cfg, Box::new(src)).unwrap()
}

/// Per keypoint, the true displacement goal - now in the camera frame, from the episode's goal
/// link poses and the scene's link poses now.
fn true_displacements(env: &SimEnv, model: &PerceptionModel) -> Vec<[f64; 3]> {
    let scene = env.scene().unwrap();
    let goal = &env.episode().unwrap().goal_link_poses;
    let cam = *SimCamera::of_scene(scene).unwrap().camera_from_world();
    model
        .keypoints
        .iter()
        .map(|k| {
            let local = Point3::from(k.local_m);
            let g = cam * (goal[k.link] * local);
            let now = cam * (scene.object_link_pose(k.link) * local);
            [g.x - now.x, g.y - now.y, g.z - now.z]
        })
        .collect()
}

/// Errors (observed - true) of the visible displacement components over an episode of the
/// scripted policy, checking the layout on every step; also the fraction of visible points.
fn run_episode(
    env: &mut SimEnv,
    model: &PerceptionModel,
    seed: u64,
    steps: usize,
) -> (Vec<[f64; 3]>, f64) {
    let n = model.keypoints.len();
    let base = 2 * NUM_JOINTS + 3;
    let (obs, _) = env.reset(Some(seed)).unwrap();
    let mut obs = obs.as_vector().unwrap().to_vec();
    let mut policy = ScriptedPolicy::new();
    let (mut errors, mut seen, mut total) = (Vec::new(), 0usize, 0usize);
    for step in 0..=steps {
        assert_eq!(obs.len(), base + 4 * n);
        let truth = true_displacements(env, model);
        let (disp, flags) = obs[base..].split_at(3 * n);
        for i in 0..n {
            let f = flags[i];
            assert!(f == 0.0 || f == 1.0, "step {step} flag {i} = {f}");
            let d = &disp[3 * i..3 * i + 3];
            total += 1;
            if f == 1.0 {
                seen += 1;
                errors.push([0, 1, 2].map(|a| f64::from(d[a]) - truth[i][a]));
            } else {
                assert_eq!(d, [0.0; 3], "step {step}: hidden point {i} is not zero");
            }
        }
        if step < steps {
            let s = env.step(&policy.act(env)).unwrap();
            if s.terminated || s.truncated {
                break;
            }
            obs = s.obs.as_vector().unwrap().to_vec();
        }
    }
    (errors, seen as f64 / total as f64)
}

#[test]
fn keypoints_layout_bounds_and_tracking_of_the_truth() {
    let model = ruler_model();
    let n = model.keypoints.len();
    assert!(n >= 200, "{n} keypoints");
    let mut env = keypoints_env(&model, 0.0);
    let Space::Box(space) = env.observation_space() else {
        panic!("not a box space")
    };
    let base = 2 * NUM_JOINTS + 3;
    assert_eq!(space.low().len(), base + 4 * n);
    for i in 0..4 * n {
        let (lo, hi) = (space.low()[base + i], space.high()[base + i]);
        let expected = if i < 3 * n { (-1.0, 1.0) } else { (0.0, 1.0) };
        assert_eq!((lo, hi), expected, "bound {i}");
    }
    // No noise: the tracker's points are ray hits at exact pixels, rounded to 1 mm in depth,
    // so each view is off by at most 0.5 mm along the ray, which changes x and y by z's error
    // times x/z, y/z (under 0.6 here): goal - now is within 1.2 mm on every component.
    let (errors, seen) = run_episode(&mut env, &model, 3, 40);
    assert!(seen > 0.7, "only {seen} of the points seen in both views");
    let worst = errors.iter().flatten().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(worst <= 1.2e-3, "worst displacement error {worst} m");
    // The displacement is not trivially zero: the episode's goal is away from the start.
    assert!(
        true_displacements(&env, &model)
            .iter()
            .any(|d| d.iter().any(|v| v.abs() > 0.01)),
        "goal equals start"
    );
}

#[test]
fn keypoints_error_follows_the_depth_noise() {
    let model = ruler_model();
    let sigma = 0.003;
    let mut env = keypoints_env(&model, sigma);
    let (errors, _) = run_episode(&mut env, &model, 5, 20);
    // Goal and current views have independent depth noise: goal - now has sqrt(2) sigma along
    // z (plus the 1 mm rounding, 0.29 mm per view), nearly all of it on the z component.
    let rms =
        |a: usize| (errors.iter().map(|e| e[a] * e[a]).sum::<f64>() / errors.len() as f64).sqrt();
    let expected = (2.0 * (sigma * sigma + 1e-6 / 12.0)).sqrt();
    let z = rms(2);
    assert!(
        (0.85 * expected..=1.15 * expected).contains(&z),
        "z error RMS {z} m, expected about {expected}"
    );
    assert!(
        rms(0) < 0.7 * z && rms(1) < 0.7 * z,
        "x {} y {} z {z}",
        rms(0),
        rms(1)
    );
}
