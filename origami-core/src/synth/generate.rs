//! One call from a kind and a seed to a demonstration, a test set and their ground truth.

use super::faults::{FaultConfig, FaultReport, TrackPlan, plan_faults};
use super::keypoints::{Keypoint, sample_keypoints};
use super::kinds::MechanismKind;
use super::mechanism::Mechanism;
use super::motion::{HandWobble, demo_trajectory, excitation_shortfall, test_configurations};
use super::observe::{BoxTable, Dropout, FrameGeometry, NoiseConfig, Observer};
use super::view::{MIN_DISTANCE, fit_camera, sample_elevation, sample_placement};
use crate::camera::Intrinsics;
use crate::error::{OrigamiError, Result};
use crate::tracks::Tracks;
use crate::truth::{Truth, TruthJoint, TruthLink};
use nalgebra::{Isometry3, Point3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Frame rate of the generated demos (timestamps t / 30 s).
pub const DEMO_FPS: f64 = 30.0;
/// Largest T x N (and M x N) accepted, about 240 MB of points.
const MAX_ENTRIES: usize = 10_000_000;
/// Trajectories tried before giving up on one seed.
const MAX_ATTEMPTS: usize = 20;

/// Independent random streams of one seed, so that changing e.g. the noise leaves the motion
/// and the keypoints as they were.
#[derive(Clone, Copy)]
enum Stream {
    Motion = 1,
    Keypoints = 2,
    Faults = 3,
    DemoNoise = 4,
    TestNoise = 5,
}

fn stream(seed: u64, s: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(s as u64);
    rng
}

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerateConfig {
    /// Which mechanism.
    pub kind: MechanismKind,
    /// Seed of everything random; equal configs give identical output.
    pub seed: u64,
    /// Number of keypoints N (>= 6).
    pub num_points: usize,
    /// Number of demo frames T (>= 10).
    pub num_frames: usize,
    /// Number of test configurations M (>= 1).
    pub num_test: usize,
    /// Sensor and tracker noise, demo and test alike.
    pub noise: NoiseConfig,
    /// Tracker faults of the demo.
    pub faults: FaultConfig,
}

impl GenerateConfig {
    /// N = 256, T = 250, M = 100, default noise, no faults.
    pub fn new(kind: MechanismKind, seed: u64) -> Self {
        Self {
            kind,
            seed,
            num_points: 256,
            num_frames: 250,
            num_test: 100,
            noise: NoiseConfig::default(),
            faults: FaultConfig::default(),
        }
    }

    /// Checks sizes, noise and faults.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(OrigamiError::invalid(m));
        if self.num_points < 6 {
            return bad(format!(
                "N = {} keypoints is too few: at least 6 are needed",
                self.num_points
            ));
        }
        if self.num_frames < 10 {
            return bad(format!(
                "T = {} demo frames is too few: at least 10 are needed",
                self.num_frames
            ));
        }
        if self.num_test == 0 {
            return bad("M = 0 test configurations: at least 1 is needed".into());
        }
        let too_big = |a: usize| {
            a.checked_mul(self.num_points)
                .is_none_or(|x| x > MAX_ENTRIES)
        };
        if too_big(self.num_frames) || too_big(self.num_test) {
            return bad(format!(
                "T x N and M x N must stay under {MAX_ENTRIES} (T = {}, M = {}, N = {})",
                self.num_frames, self.num_test, self.num_points
            ));
        }
        self.noise.validate()?;
        self.faults.validate()
    }
}

/// A generated demonstration with its test set and ground truth.
#[derive(Clone, Debug)]
pub struct Generated {
    /// The demonstration, T frames, timestamps at [`DEMO_FPS`].
    pub demo: Tracks,
    /// The test set: M independent configurations of the same keypoints, same order.
    pub test: Tracks,
    /// Ground truth (FORMATS.md §4).
    pub truth: Truth,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// The mechanism observed.
    pub mechanism: Mechanism,
    /// The keypoints, in track order.
    pub keypoints: Vec<Keypoint>,
    /// World (table, z up) -> camera.
    pub camera_from_world: Isometry3<f64>,
    /// Link poses (link -> camera) of every test configuration, M x L.
    pub link_poses_test: Vec<Vec<Isometry3<f64>>>,
    /// Which tracks the faults hit (empty without faults).
    pub faults: FaultReport,
}

/// Joint values and link poses (world frame) of the demo and the test set.
struct Kinematics {
    q_demo: Vec<Vec<f64>>,
    q_test: Vec<Vec<f64>>,
    demo: Vec<Vec<Isometry3<f64>>>,
    test: Vec<Vec<Isometry3<f64>>>,
}

fn sample_kinematics(
    cfg: &GenerateConfig,
    mech: &Mechanism,
    rng: &mut ChaCha8Rng,
) -> Result<Kinematics> {
    let placement = sample_placement(cfg.kind, rng);
    let q_demo = demo_trajectory(mech, &cfg.kind.rest_configuration(), cfg.num_frames, rng)?;
    // The hand holds the root about its (first) box's centre.
    let wobble = HandWobble::sample(mech.links[mech.root].boxes[0].pose.translation.vector, rng);
    let last = (cfg.num_frames - 1) as f64;
    let demo = q_demo
        .iter()
        .enumerate()
        .map(|(t, q)| mech.forward(&(placement * wobble.at(t as f64 / last)), q))
        .collect();
    let q_test = test_configurations(mech, cfg.num_test, rng);
    // Test roots: held as during the demo, at a random moment of it.
    let test = q_test
        .iter()
        .map(|q| mech.forward(&(placement * wobble.at(rng.random_range(0.0..1.0))), q))
        .collect();
    Ok(Kinematics {
        q_demo,
        q_test,
        demo,
        test,
    })
}

/// Every box corner at every demo and test pose, world frame.
fn all_corners(mech: &Mechanism, kin: &Kinematics) -> Vec<Point3<f64>> {
    let corners: Vec<(usize, Point3<f64>)> = mech
        .links
        .iter()
        .enumerate()
        .flat_map(|(l, link)| {
            link.boxes
                .iter()
                .flat_map(move |b| b.corners().map(|c| (l, c)))
        })
        .collect();
    kin.demo
        .iter()
        .chain(&kin.test)
        .flat_map(|poses| corners.iter().map(|(l, c)| poses[*l] * c))
        .collect()
}

/// Whether the root's keypoint centroid travels less over the demo than every other link's, as
/// the estimator's root rule (paper §III-E) assumes of a hand-held object.
fn root_moves_least(
    mech: &Mechanism,
    keypoints: &[Keypoint],
    poses: &[Vec<Isometry3<f64>>],
) -> bool {
    let centroids = centroids(mech.num_links(), keypoints);
    let travel: Vec<f64> = (0..mech.num_links())
        .map(|l| {
            poses
                .iter()
                .map(|p| (p[l] * centroids[l] - poses[0][l] * centroids[l]).norm())
                .sum()
        })
        .collect();
    (0..mech.num_links()).all(|l| l == mech.root || travel[l] > travel[mech.root])
}

/// Centroid of each link's keypoints in its local frame.
fn centroids(num_links: usize, keypoints: &[Keypoint]) -> Vec<Point3<f64>> {
    let mut sum = vec![nalgebra::Vector3::zeros(); num_links];
    let mut count = vec![0usize; num_links];
    for k in keypoints {
        sum[k.link] += k.local.coords;
        count[k.link] += 1;
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &c)| Point3::from(s / c.max(1) as f64))
        .collect()
}

fn pose_3x4(p: &Isometry3<f64>) -> [[f64; 4]; 3] {
    let m = p.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn build_truth(
    cfg: &GenerateConfig,
    mech: &Mechanism,
    keypoints: &[Keypoint],
    kin: &Kinematics,
    demo_cam: &[Vec<Isometry3<f64>>],
) -> Truth {
    let cents = centroids(mech.num_links(), keypoints);
    let joints = mech
        .joints
        .iter()
        .enumerate()
        .map(|(j, spec)| {
            let parent0 = &demo_cam[0][spec.parent];
            TruthJoint {
                parent: spec.parent,
                child: spec.child,
                joint_type: spec.joint_type,
                axis_local: spec.axis_local.into_inner().into(),
                origin_local: spec.origin_local.coords.into(),
                axis: (parent0.rotation * spec.axis_local.into_inner()).into(),
                origin: (parent0 * spec.origin_local).coords.into(),
                limits: spec.limits,
                q_demo: kin.q_demo.iter().map(|q| q[j]).collect(),
                q_test: kin.q_test.iter().map(|q| q[j]).collect(),
            }
        })
        .collect();
    Truth {
        n: cfg.num_points,
        t: cfg.num_frames,
        m: cfg.num_test,
        kind: cfg.kind.name().to_owned(),
        labels: keypoints.iter().map(|k| k.link).collect(),
        root: mech.root,
        links: cents
            .iter()
            .enumerate()
            .map(|(id, c)| TruthLink {
                id,
                centroid_local: c.coords.into(),
            })
            .collect(),
        joints,
        link_poses_demo: demo_cam
            .iter()
            .map(|poses| poses.iter().map(pose_3x4).collect())
            .collect(),
    }
}

/// The geometry of one accepted attempt: kinematics, camera and keypoints.
struct Scene {
    kin: Kinematics,
    camera: Isometry3<f64>,
    demo_cam: Vec<Vec<Isometry3<f64>>>,
    test_cam: Vec<Vec<Isometry3<f64>>>,
    keypoints: Vec<Keypoint>,
}

/// Draws motion, camera and keypoints until every link shows enough surface in frame 0 and the
/// root moves least; errs after [`MAX_ATTEMPTS`].
fn build_scene(
    cfg: &GenerateConfig,
    mech: &Mechanism,
    table: &BoxTable,
    k: &Intrinsics,
) -> Result<Scene> {
    let mut motion_rng = stream(cfg.seed, Stream::Motion);
    let mut kp_rng = stream(cfg.seed, Stream::Keypoints);
    let mut last_problem = String::new();
    for _ in 0..MAX_ATTEMPTS {
        let kin = sample_kinematics(cfg, mech, &mut motion_rng)?;
        if let Some((j, travel, need)) = excitation_shortfall(mech, &kin.q_demo) {
            return Err(OrigamiError::Numerical(format!(
                "joint {j} travels {travel:.4} < {need:.4}"
            )));
        }
        let elevation = sample_elevation(&mut motion_rng);
        let camera = fit_camera(&all_corners(mech, &kin), elevation, k, MIN_DISTANCE);
        let to_cam = |poses: &Vec<Vec<Isometry3<f64>>>| -> Vec<Vec<Isometry3<f64>>> {
            poses
                .iter()
                .map(|p| p.iter().map(|x| camera * x).collect())
                .collect()
        };
        let (demo_cam, test_cam) = (to_cam(&kin.demo), to_cam(&kin.test));
        let geom = FrameGeometry::new(table, &demo_cam[0]);
        match sample_keypoints(
            &geom,
            table,
            mech.num_links(),
            cfg.num_points,
            k,
            &mut kp_rng,
        ) {
            Ok(keypoints) if root_moves_least(mech, &keypoints, &demo_cam) => {
                return Ok(Scene {
                    kin,
                    camera,
                    demo_cam,
                    test_cam,
                    keypoints,
                });
            }
            Ok(_) => last_problem = "the root moved more than another link".into(),
            Err(e) => last_problem = e,
        }
    }
    Err(OrigamiError::Numerical(format!(
        "{} seed {}: no usable demo in {MAX_ATTEMPTS} attempts (last: {last_problem})",
        cfg.kind, cfg.seed
    )))
}

/// Generates the demo, the test set and the truth of `cfg`; deterministic in `cfg`.
///
/// Errors: [`OrigamiError::InvalidInput`] for an unusable config (N < 6, T < 10, M = 0, bad
/// noise or fault numbers).
pub fn generate(cfg: &GenerateConfig) -> Result<Generated> {
    cfg.validate()?;
    let mech = cfg.kind.mechanism();
    mech.validate()?;
    let k = Intrinsics::default_256();
    let table = BoxTable::new(&mech);
    let scene = build_scene(cfg, &mech, &table, &k)?;
    let observer = Observer {
        table: &table,
        keypoints: &scene.keypoints,
        noise: &cfg.noise,
        intrinsics: &k,
    };
    let (plan, faults) = plan_faults(
        &cfg.faults,
        &scene.keypoints,
        &table,
        &scene.demo_cam,
        &k,
        &mut stream(cfg.seed, Stream::Faults),
    );
    let mut demo = observer.sequence(
        &scene.demo_cam,
        &plan,
        Dropout::Bursts,
        &mut stream(cfg.seed, Stream::DemoNoise),
    )?;
    demo.timestamps = Some((0..cfg.num_frames).map(|t| t as f64 / DEMO_FPS).collect());
    let clean = TrackPlan::clean(cfg.num_points);
    let test = observer.sequence(
        &scene.test_cam,
        &clean,
        Dropout::Independent,
        &mut stream(cfg.seed, Stream::TestNoise),
    )?;
    let truth = build_truth(cfg, &mech, &scene.keypoints, &scene.kin, &scene.demo_cam);
    truth.validate()?;
    Ok(Generated {
        demo,
        test,
        truth,
        intrinsics: k,
        mechanism: mech,
        keypoints: scene.keypoints,
        camera_from_world: scene.camera,
        link_poses_test: scene.test_cam,
        faults,
    })
}
