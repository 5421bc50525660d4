//! The demonstration recorder (paper §IV-A-d): the simulator commands the object's joints
//! directly (kinematically, no arm) through random waypoints, all joints moving at once, each
//! revolute joint over at least 30 degrees and each prismatic one over at least 70% of its
//! travel (origami-core's synthetic demo motion, reused), seen by the task's camera with the
//! arm parked out of view. The simulated tracker lifts N keypoints sampled on the first
//! frame; an independent test set of M random configurations uses the same keypoints; the
//! ground truth follows `truth.json` (FORMATS.md §4).
//!
//! With `raw`, the recorder also renders one depth image per demo frame (a ray per pixel,
//! millimetres, with the demo camera's depth noise on every pixel) and keeps the 2D tracks,
//! so that `origami lift` can redo the lifting.

use super::camera::SimCamera;
use super::tracker::{
    Keypoint, SampleConfig, TrackRecorder, Tracker, TrackerConfig, sample_keypoints,
};
use crate::config::SceneConfig;
use crate::object::{JointKind, ObjectSpec};
use crate::objects::Task;
use crate::scene::{Scene, SceneBody};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use origami_core::arm::NUM_JOINTS;
use origami_core::depth::DepthImage;
use origami_core::synth::{JointSpec as MotionJoint, LinkGeometry, Mechanism, motion};
use origami_core::tracks2d::Tracks2d;
use origami_core::truth::{Truth, TruthJoint, TruthLink};
use origami_core::{Intrinsics, OrigamiError, Result, Tracks, fsutil};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::path::Path;

/// Where the arm waits during a recording: turned a quarter turn to the side and folded up
/// above its base, out of the camera's view of the table's middle.
pub const PARKED_ARM_Q: [f64; NUM_JOINTS] = [1.9, -1.7, 1.6, 0.0, 0.0, 0.0];

/// The scene as a goal picture shows it: `scene`'s object and config (its episode's randomised
/// camera included) posed at `episode`'s goal, the arm parked out of view as in the
/// demonstration. The arm at home stands over the table's middle and can hide a whole link (a
/// knife's blade in 3 of 100 knife-a goal views), which would leave that joint's goal unseen
/// all episode. A scene of its own, so that the episode's physics (whose broad phase keeps a
/// history) is the same in every observation mode.
pub fn goal_view(scene: &Scene, episode: &crate::env::Episode) -> Result<Scene> {
    Scene::new(
        scene.object(),
        scene.config(),
        &episode.root_pose,
        &episode.goal_q,
        &PARKED_ARM_Q,
    )
}

/// Frames per second of recorded demonstrations (timestamps).
pub const RECORD_FPS: f64 = 30.0;

/// What to record.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordConfig {
    /// The task whose object is shown.
    pub task: Task,
    /// Seed of placement, motion, test set and sensor noise.
    pub seed: u64,
    /// Demo frames T (the paper: 250).
    pub num_frames: usize,
    /// Test configurations M.
    pub num_test: usize,
    /// Keypoint sampling (N, minimum per link).
    pub sample: SampleConfig,
    /// The scene: camera, and the sensor noise of its randomisation.
    pub scene: SceneConfig,
    /// Also render depth images and keep the 2D tracks.
    pub raw: bool,
    /// Least depth noise of the demo's camera, m (standard deviation). A real depth camera is
    /// never exact (about 1 mm at 0.6 m for a RealSense D435); without any noise the static
    /// root's keypoints repeat bit for bit, the estimator's noise floor comes out zero and a
    /// small link (a knife's slider) splits over 1 mm quantisation steps.
    pub min_depth_noise_m: f64,
}

impl RecordConfig {
    /// The defaults of §IV-A-d for `task`: T = 250, M = 100, N = 256, the default scene.
    pub fn new(task: Task, seed: u64) -> Self {
        Self {
            task,
            seed,
            num_frames: 250,
            num_test: 100,
            sample: SampleConfig::default(),
            scene: SceneConfig::default(),
            raw: false,
            min_depth_noise_m: 0.001,
        }
    }
}

/// The raw sensor side of a recording: 2D tracks and one depth image per demo frame.
#[derive(Clone, Debug)]
pub struct RawRecording {
    /// Tracked pixels and tracker visibility, T x N.
    pub tracks2d: Tracks2d,
    /// Depth images in the intrinsics' depth unit (mm), T of them, with the demo camera's
    /// depth noise per pixel.
    pub depth: Vec<DepthImage>,
}

/// A recorded demonstration with its test set and ground truth.
#[derive(Clone, Debug)]
pub struct Recording {
    /// Demo tracks, T x N, camera frame, timestamps at [`RECORD_FPS`].
    pub demo: Tracks,
    /// Test tracks, M x N, the same keypoints.
    pub test: Tracks,
    /// Ground truth (FORMATS.md §4).
    pub truth: Truth,
    /// The camera's intrinsics.
    pub intrinsics: Intrinsics,
    /// The keypoints, in track order.
    pub keypoints: Vec<Keypoint>,
    /// The object's root pose (world) throughout.
    pub root_pose: Isometry3<f64>,
    /// Depth images and 2D tracks, when asked for.
    pub raw: Option<RawRecording>,
}

/// Adds the demo camera's depth noise to every pixel with depth (Gaussian, `sigma_m`
/// standard deviation, rounded to the depth unit, never turned into a hole): the raw images
/// are as noisy as the depths of the recorded tracks, for the reason given at
/// [`RecordConfig::min_depth_noise_m`].
fn add_depth_noise(img: &mut DepthImage, sigma_m: f64, depth_scale: f64, rng: &mut ChaCha8Rng) {
    if sigma_m <= 0.0 {
        return;
    }
    let sigma = sigma_m / depth_scale;
    for d in img.data.iter_mut().filter(|d| **d > 0) {
        let noisy = f64::from(*d) + sigma * rng.sample::<f64, _>(StandardNormal);
        *d = noisy.round().clamp(1.0, f64::from(u16::MAX)) as u16;
    }
}

/// A random-number stream of the recording, independent of the others for one seed.
fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ id.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}

/// The object's joints as origami-core's synthetic mechanism, for its demo motion generator
/// (which reads the joints' types and limits only).
fn motion_mechanism(obj: &ObjectSpec) -> Result<Mechanism> {
    if obj.joints.iter().any(|j| j.kind == JointKind::Fixed) {
        return Err(OrigamiError::invalid(format!(
            "object {}: the recorder does not support fixed joints (merge the links first)",
            obj.name
        )));
    }
    let joints = obj
        .joints
        .iter()
        .zip(obj.q_limits())
        .map(|(j, limits)| {
            let origin: [f64; 3] = j.origin.translation.vector.into();
            let axis: [f64; 3] = (j.origin.rotation * j.axis.into_inner()).into();
            match j.kind {
                JointKind::Prismatic => {
                    MotionJoint::prismatic(j.parent, j.child, origin, axis, limits)
                }
                _ => MotionJoint::revolute(j.parent, j.child, origin, axis, limits),
            }
        })
        .collect();
    Ok(Mechanism {
        links: obj
            .links
            .iter()
            .map(|l| LinkGeometry::new(&l.name, Vec::new()))
            .collect(),
        joints,
        root: obj.root,
    })
}

/// The root pose of a recording: a random yaw, the object's middle near the camera's target.
fn demo_root_pose(
    obj: &ObjectSpec,
    cfg: &SceneConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Isometry3<f64>> {
    let mid: Vec<f64> = obj.q_limits().iter().map(|[a, b]| 0.5 * (a + b)).collect();
    let poses = obj.link_poses(&Isometry3::identity(), &mid)?;
    let centre = poses
        .iter()
        .map(|p| p.translation.vector)
        .sum::<Vector3<f64>>()
        / poses.len() as f64;
    let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let offset = Vector3::new(
        rng.random_range(-0.02..0.02),
        rng.random_range(-0.02..0.02),
        0.0,
    );
    let target = Vector3::new(cfg.camera.target_m[0], cfg.camera.target_m[1], 0.0);
    let mut c = rot * centre;
    c.z = 0.0;
    Ok(Isometry3::from_parts(
        Translation3::from(target + offset - c),
        rot,
    ))
}

/// Pixels of the smallest link in the camera's view of `scene`.
fn smallest_link_pixels(scene: &Scene, camera: &SimCamera) -> usize {
    let mut counts = vec![0usize; scene.object().links.len()];
    for l in camera.object_mask(scene).into_iter().flatten() {
        counts[l] += 1;
    }
    counts.into_iter().min().unwrap_or(0)
}

/// Records a demonstration, its test set and its ground truth.
pub fn record(cfg: &RecordConfig) -> Result<Recording> {
    if cfg.num_frames < 3 || cfg.num_test == 0 {
        return Err(OrigamiError::invalid(format!(
            "record: T = {} (at least 3) and M = {} (at least 1)",
            cfg.num_frames, cfg.num_test
        )));
    }
    cfg.scene.validate()?;
    let obj = cfg.task.object();
    let mech = motion_mechanism(&obj)?;
    let camera = SimCamera::new(&cfg.scene.camera)?;
    let mut place_rng = stream(cfg.seed, 1);
    let mut motion_rng = stream(cfg.seed, 2);
    let mut noise_rng = stream(cfg.seed, 3);
    // Its own stream, so that asking for the raw images leaves the tracks unchanged.
    let mut pixel_noise_rng = stream(cfg.seed, 4);
    let root_pose = demo_root_pose(&obj, &cfg.scene, &mut place_rng)?;
    let limits = obj.q_limits();
    let mid: Vec<f64> = limits.iter().map(|[a, b]| 0.5 * (a + b)).collect();
    let mut scene = Scene::new(&obj, &cfg.scene, &root_pose, &mid, &PARKED_ARM_Q)?;
    // The demo starts closed (prismatic joints at their lower limit: a knife's blade in, so
    // that its keypoints lie on the part that stays in view, the slider) with the revolute
    // joints where the camera sees the smallest link best.
    let closed = |q: Vec<f64>| -> Vec<f64> {
        q.into_iter()
            .zip(obj.moving_joints())
            .zip(&limits)
            .map(|((v, j), [lo, _])| {
                if obj.joints[j].kind == JointKind::Prismatic {
                    *lo
                } else {
                    v
                }
            })
            .collect()
    };
    let mut rest = closed(mid.clone());
    let mut best = 0;
    for c in 0..9 {
        let q: Vec<f64> = if c == 0 {
            closed(mid.clone())
        } else {
            closed(
                limits
                    .iter()
                    .map(|[a, b]| place_rng.random_range(*a..=*b))
                    .collect(),
            )
        };
        scene.set_object_state(&root_pose, &q)?;
        let px = smallest_link_pixels(&scene, &camera);
        if px > best {
            best = px;
            rest = q;
        }
    }
    let q_demo = motion::demo_trajectory(&mech, &rest, cfg.num_frames, &mut motion_rng)?;
    let q_test = motion::test_configurations(&mech, cfg.num_test, &mut motion_rng);
    scene.set_object_state(&root_pose, &q_demo[0])?;
    let keypoints = sample_keypoints(&scene, &camera, &cfg.sample)?;
    let n = keypoints.len();
    let mut tracker_cfg = TrackerConfig::from_randomisation(&cfg.scene.randomisation);
    tracker_cfg.depth_noise_m = tracker_cfg.depth_noise_m.max(cfg.min_depth_noise_m);
    let mut tracker = Tracker::new(keypoints.clone(), tracker_cfg)?;
    let mut demo_rec = TrackRecorder::new(n);
    let mut depth = Vec::new();
    let mut link_poses_demo = Vec::with_capacity(cfg.num_frames);
    let cam_from_world = *camera.camera_from_world();
    for q in &q_demo {
        scene.set_object_state(&root_pose, q)?;
        tracker.observe(&scene, &camera, &mut noise_rng)?;
        demo_rec.push(&tracker);
        link_poses_demo.push(
            scene
                .object_link_poses()
                .iter()
                .map(|p| cam_from_world * p)
                .collect::<Vec<_>>(),
        );
        if cfg.raw {
            let mut img = camera.depth_image(&scene)?;
            add_depth_noise(
                &mut img,
                tracker_cfg.depth_noise_m,
                camera.intrinsics().depth_scale,
                &mut pixel_noise_rng,
            );
            depth.push(img);
        }
    }
    check_arm_hides_nothing(&scene, &camera, &tracker)?;
    let mut test_rec = TrackRecorder::new(n);
    for q in &q_test {
        scene.set_object_state(&root_pose, q)?;
        // Each test configuration is an image of its own: no drift carried over.
        tracker.reset();
        tracker.observe(&scene, &camera, &mut noise_rng)?;
        test_rec.push(&tracker);
    }
    let mut demo = demo_rec.tracks()?;
    demo.timestamps = Some((0..cfg.num_frames).map(|t| t as f64 / RECORD_FPS).collect());
    let test = test_rec.tracks()?;
    let truth = build_truth(cfg, &obj, &keypoints, &q_demo, &q_test, &link_poses_demo);
    truth.validate()?;
    let raw = if cfg.raw {
        let mut t2 = demo_rec.tracks2d()?;
        t2.timestamps = demo.timestamps.clone();
        Some(RawRecording {
            tracks2d: t2,
            depth,
        })
    } else {
        None
    };
    Ok(Recording {
        demo,
        test,
        truth,
        intrinsics: *camera.intrinsics(),
        keypoints,
        root_pose,
        raw,
    })
}

/// Errs when a ray toward a keypoint of the last frame meets the arm first: the parked arm
/// must not hide the object.
fn check_arm_hides_nothing(scene: &Scene, camera: &SimCamera, tracker: &Tracker) -> Result<()> {
    let qp = camera.frame_rays(scene);
    for (i, kp) in tracker.keypoints().iter().enumerate() {
        let p = scene.object_link_pose(kp.link) * Point3::from(kp.local_m);
        if let Some(uv) = camera.project_world(&p)
            && let Some(hit) = camera.cast(&qp, uv)
            && matches!(hit.body, SceneBody::Arm(_))
        {
            return Err(OrigamiError::invalid(format!(
                "record: the parked arm hides keypoint {i}; move the camera or the object"
            )));
        }
    }
    Ok(())
}

fn pose_3x4(p: &Isometry3<f64>) -> [[f64; 4]; 3] {
    let m = p.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn build_truth(
    cfg: &RecordConfig,
    obj: &ObjectSpec,
    keypoints: &[Keypoint],
    q_demo: &[Vec<f64>],
    q_test: &[Vec<f64>],
    link_poses_demo: &[Vec<Isometry3<f64>>],
) -> Truth {
    let num_links = obj.links.len();
    let mut sum = vec![Vector3::zeros(); num_links];
    let mut count = vec![0usize; num_links];
    for kp in keypoints {
        sum[kp.link] += Vector3::from(kp.local_m);
        count[kp.link] += 1;
    }
    let limits = obj.q_limits();
    let joints = obj
        .joints
        .iter()
        .enumerate()
        .map(|(j, spec)| {
            let parent0 = &link_poses_demo[0][spec.parent];
            let axis_local = spec.origin.rotation * spec.axis.into_inner();
            let origin_local = Point3::from(spec.origin.translation.vector);
            TruthJoint {
                parent: spec.parent,
                child: spec.child,
                joint_type: spec
                    .kind
                    .joint_type()
                    .unwrap_or(origami_core::JointType::Revolute),
                axis_local: axis_local.into(),
                origin_local: origin_local.coords.into(),
                axis: (parent0.rotation * axis_local).into(),
                origin: (parent0 * origin_local).coords.into(),
                limits: limits[j],
                q_demo: q_demo.iter().map(|q| q[j]).collect(),
                q_test: q_test.iter().map(|q| q[j]).collect(),
            }
        })
        .collect();
    Truth {
        n: keypoints.len(),
        t: q_demo.len(),
        m: q_test.len(),
        kind: cfg.task.name().to_owned(),
        labels: keypoints.iter().map(|k| k.link).collect(),
        root: obj.root,
        links: (0..num_links)
            .map(|id| TruthLink {
                id,
                centroid_local: (sum[id] / count[id].max(1) as f64).into(),
            })
            .collect(),
        joints,
        link_poses_demo: link_poses_demo
            .iter()
            .map(|poses| poses.iter().map(pose_3x4).collect())
            .collect(),
    }
}

/// The name of depth frame `t` in `depth/` (lexical order = frame order).
pub fn depth_frame_name(t: usize) -> String {
    format!("{t:06}.png")
}

/// Stages the raw part of a recording into `outputs` for `dir`: `tracks2d.npz` (FORMATS.md
/// §1 2D tracks) and `depth/000000.png`, ... (16-bit millimetre PNGs). After the set is
/// committed, [`remove_stale_depth_frames`] removes the frames of a longer earlier recording.
pub fn stage_raw(outputs: &mut fsutil::OutputSet, dir: &Path, raw: &RawRecording) -> Result<()> {
    outputs.add_written(&dir.join("tracks2d.npz"), |p| {
        origami_core::npz::write_tracks2d(p, &raw.tracks2d)
    })?;
    let depth_dir = dir.join("depth");
    outputs.create_dir_all(&depth_dir)?;
    for (t, img) in raw.depth.iter().enumerate() {
        outputs.add_written(&depth_dir.join(depth_frame_name(t)), |p| img.write(p))?;
    }
    Ok(())
}

/// Removes the depth frames beyond the `frames` of a recording just written into `dir`:
/// `origami lift` reads every PNG of `depth/`, and would refuse the new tracks for their
/// frame count.
pub fn remove_stale_depth_frames(dir: &Path, frames: usize) -> Result<()> {
    remove_numbered_from(&dir.join("depth"), frames, depth_frame_name)
}

/// Removes the numbered files `name(from)`, `name(from + 1)`, ... of `dir` up to the first
/// that does not exist: what an earlier, longer run of a writer of `name(0)`, `name(1)`, ...
/// left beyond the `from` files a new one writes. Only those exact names are touched, never
/// another file of the folder.
pub fn remove_numbered_from(dir: &Path, from: usize, name: impl Fn(usize) -> String) -> Result<()> {
    for i in from.. {
        let path = dir.join(name(i));
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(OrigamiError::io(&path, e)),
        }
    }
    Ok(())
}
