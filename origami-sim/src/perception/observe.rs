//! The camera-based observation modes of the environment:
//!
//! - `origami`: the `gt` vector with Δq̂ = q̂_goal - q̂ from origami-core's online estimator on
//!   the keypoints the simulated camera sees this step (and, with `root_pose`, the root's planar
//!   displacement from a Kabsch fit of the root link's keypoints onto their goal positions;
//!   with `object_pose`, in every camera mode, the root's planar pose in the world).
//! - `keypoints` (an ablation): the raw displacements goal - current of the N keypoints (camera
//!   frame, m; 0 where a point is invisible now or in the goal view), then N visibility flags
//!   (1 where both views see the point).
//!
//! The model is discovered once per task, scene config and seed from the object's OWN recorded
//! demonstration ([`super::recorder`]), never from the simulator's truth, and cached on disk
//! with the keypoints it was discovered on ([`PerceptionModel`], [`cache_dir`]); the task
//! tracks the same surface points. The goal q̂ is estimated once per episode from the goal
//! view (the scene posed at the goal, as a goal image would show it). A joint that cannot be
//! estimated in a frame (its links hidden by the arm) keeps its last estimate.

use super::camera::SimCamera;
use super::recorder::{RecordConfig, goal_view, record};
use super::tracker::{Keypoint, Tracker, TrackerConfig};
use crate::env::observation::{GoalDisplacement, displacement_bounds, link_feature_bounds};
use crate::env::{EnvConfig, Episode, ObsMode, ObservationSource, SimEnv};
use crate::object::ObjectSpec;
use crate::scene::Scene;
use origami_core::env::EnvRng;
use origami_core::env::so101::{DeltaQ, ObjectPose, RootDisplacement, object_pose_bounds};
use origami_core::estimator::{DiscoveryConfig, discover};
use origami_core::{KinematicModel, OrigamiError, Result, fsutil};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

/// Format tag of cached models.
pub const CACHE_FORMAT: &str = "origami-sim-perception/1";

/// A discovered model with the keypoints it was discovered on, as cached.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PerceptionModel {
    /// [`CACHE_FORMAT`].
    pub format: String,
    /// Task name.
    pub task: String,
    /// Hash of everything the recording depends on (hex).
    pub key: String,
    /// Demo seed.
    pub seed: u64,
    /// The keypoints, in the model's keypoint order.
    pub keypoints: Vec<Keypoint>,
    /// The model discovered from the recorded demonstration.
    pub model: KinematicModel,
}

/// Where models are cached: `$ORIGAMI_CACHE` if set, else `<repo>/.cache/origami-models`.
pub fn cache_dir() -> PathBuf {
    match std::env::var_os("ORIGAMI_CACHE") {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../.cache/origami-models"
        )),
    }
}

/// FNV-1a, 64 bits: a hash that is the same in every build and on every machine.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The recording a model for `cfg`'s task and scene comes from.
fn record_config(cfg: &EnvConfig, seed: u64) -> RecordConfig {
    let mut rc = RecordConfig::new(cfg.task, seed);
    rc.scene = cfg.scene;
    rc
}

/// What a cached model depends on: the recording's settings, and discovery's revision and
/// settings (a cache made by older discovery code is not reused).
fn cache_key(rc: &RecordConfig) -> String {
    let text = format!(
        "{CACHE_FORMAT}|{:?}|{:?}|{:?}|{:?}|{}|{}|{}|{}|{}|{:?}",
        rc.task.object(),
        rc.scene.camera,
        TrackerConfig::from_randomisation(&rc.scene.randomisation),
        rc.sample,
        rc.num_frames,
        rc.num_test,
        rc.seed,
        rc.min_depth_noise_m,
        origami_core::estimator::DISCOVERY_REVISION,
        DiscoveryConfig::default(),
    );
    format!("{:016x}", fnv1a(text.as_bytes()))
}

fn memory() -> &'static Mutex<BTreeMap<PathBuf, Arc<PerceptionModel>>> {
    static M: OnceLock<Mutex<BTreeMap<PathBuf, Arc<PerceptionModel>>>> = OnceLock::new();
    M.get_or_init(|| Mutex::new(BTreeMap::new()))
}

/// The model of `cfg`'s task and scene from its demo of `seed`: from memory, from the disk
/// cache, or recorded, discovered and cached (written atomically). Errors when discovery
/// does not find as many joints as the object has.
pub fn model_for(cfg: &EnvConfig, seed: u64) -> Result<Arc<PerceptionModel>> {
    let rc = record_config(cfg, seed);
    let key = cache_key(&rc);
    let path = cache_dir().join(format!("{}-{key}.json", cfg.task.name()));
    let mut mem = memory()
        .lock()
        .map_err(|_| OrigamiError::Env("model cache poisoned".into()))?;
    if let Some(m) = mem.get(&path) {
        return Ok(m.clone());
    }
    let cached: Option<PerceptionModel> = fsutil::read_json(&path)
        .ok()
        // A cache file that is not this model's, or no longer a valid one, is discovered anew.
        .filter(|m: &PerceptionModel| {
            m.format == CACHE_FORMAT && m.key == key && m.model.validate().is_ok()
        });
    let m = match cached {
        Some(m) => m,
        None => {
            let rec = record(&rc)?;
            let d = discover(&rec.demo, &DiscoveryConfig::default())?;
            let dof = cfg.task.object().dof();
            if d.model.joints.len() != dof {
                return Err(OrigamiError::Numerical(format!(
                    "{}: discovery on the demo of seed {seed} found {} joints, the object has {dof}",
                    cfg.task.name(),
                    d.model.joints.len()
                )));
            }
            let m = PerceptionModel {
                format: CACHE_FORMAT.into(),
                task: cfg.task.name().into(),
                key,
                seed,
                keypoints: rec.keypoints,
                model: d.model,
            };
            std::fs::create_dir_all(cache_dir()).map_err(|e| OrigamiError::io(cache_dir(), e))?;
            fsutil::write_json_atomic(&path, &m)?;
            m
        }
    };
    let m = Arc::new(m);
    mem.insert(path, m.clone());
    Ok(m)
}

/// Which camera-based observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraObs {
    /// Δq̂ from the estimator (`origami`).
    Origami,
    /// Raw keypoint displacements and visibility (`keypoints`).
    Keypoints,
}

/// Bound on a keypoint displacement component, m.
pub const KEYPOINT_DISPLACEMENT_BOUND_M: f32 = 1.0;

/// The `origami` and `keypoints` observation sources.
pub struct CameraSource {
    kind: CameraObs,
    root_pose: bool,
    model: Arc<PerceptionModel>,
    delta_q: DeltaQ,
    root: RootDisplacement,
    object_pose: Option<ObjectPose>,
    /// Every discovered link's pose (`origami` with `link_obs`), in the model's link order.
    links: Vec<ObjectPose>,
    tracker: Tracker,
    camera: Option<SimCamera>,
    goal_points: Vec<[f64; 3]>,
    goal_visible: Vec<bool>,
}

impl std::fmt::Debug for CameraSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CameraSource")
            .field("kind", &self.kind)
            .field("task", &self.model.task)
            .finish_non_exhaustive()
    }
}

impl CameraSource {
    /// A source on `model` (see [`model_for`]); `root_pose` appends the root's planar
    /// displacement (`origami` only), `object_pose` where the object is (both modes: the root's
    /// planar pose in the world from its keypoints, origami-core's
    /// [`ObjectPose`]), `links` every discovered link relative to the fingertip (`origami`
    /// only: the gt mode's [`link_features`](crate::env::observation::link_features) from
    /// each link's keypoints).
    pub fn new(
        kind: CameraObs,
        model: Arc<PerceptionModel>,
        root_pose: bool,
        object_pose: bool,
        links: bool,
    ) -> Result<Self> {
        if links && kind != CameraObs::Origami {
            return Err(OrigamiError::invalid(
                "link_obs (--link-obs) needs the gt or origami observation, not keypoints",
            ));
        }
        let delta_q = DeltaQ::new(&model.model)?;
        if model.keypoints.len() != model.model.num_keypoints {
            return Err(OrigamiError::invalid(format!(
                "cached model of {}: {} keypoints but the model has {}",
                model.task,
                model.keypoints.len(),
                model.model.num_keypoints
            )));
        }
        let tracker = Tracker::new(model.keypoints.clone(), TrackerConfig::default())?;
        let n = model.keypoints.len();
        Ok(Self {
            kind,
            root_pose,
            delta_q,
            root: RootDisplacement::new(&model.model),
            object_pose: object_pose
                .then(|| ObjectPose::new(&model.model))
                .transpose()?,
            links: if links {
                (0..model.model.num_links())
                    .map(|l| ObjectPose::for_link(&model.model, l))
                    .collect::<Result<_>>()?
            } else {
                Vec::new()
            },
            tracker,
            camera: None,
            goal_points: vec![[f64::NAN; 3]; n],
            goal_visible: vec![false; n],
            model,
        })
    }

    /// Joint estimates that could not be made (and were held) since construction.
    pub fn invalid_joint_frames(&self) -> usize {
        self.delta_q.invalid_joint_frames()
    }
}

impl ObservationSource for CameraSource {
    fn name(&self) -> &str {
        match self.kind {
            CameraObs::Origami => "origami",
            CameraObs::Keypoints => "keypoints",
        }
    }

    fn bounds(&self, object: &ObjectSpec) -> (Vec<f32>, Vec<f32>) {
        match self.kind {
            CameraObs::Origami => {
                let (mut lo, mut hi) =
                    displacement_bounds(object, self.root_pose, self.object_pose.is_some());
                let (l, h) = link_feature_bounds(self.links.len());
                lo.extend(l);
                hi.extend(h);
                (lo, hi)
            }
            CameraObs::Keypoints => {
                let n = self.model.keypoints.len();
                let b = KEYPOINT_DISPLACEMENT_BOUND_M;
                let mut lo = vec![-b; 3 * n];
                let mut hi = vec![b; 3 * n];
                lo.extend(std::iter::repeat_n(0.0, n));
                hi.extend(std::iter::repeat_n(1.0, n));
                if self.object_pose.is_some() {
                    let (l, h) = object_pose_bounds();
                    lo.extend(l);
                    hi.extend(h);
                }
                (lo, hi)
            }
        }
    }

    fn goal_displacement(&self, _object: &ObjectSpec) -> Option<GoalDisplacement> {
        // Δq̂ = q̂_goal - q̂ held; the keypoints mode's goal is in every keypoint. The root's
        // displacement is the goal keypoints' centroid minus today's and the heading's
        // change, for the root keypoints seen in both: a difference of states too while the
        // same ones stay in view.
        (self.kind == CameraObs::Origami)
            .then(|| GoalDisplacement::new(self.delta_q.num_joints(), self.root_pose))
    }

    fn reset(&mut self, scene: &mut Scene, episode: &Episode, rng: &mut EnvRng) -> Result<()> {
        let camera = SimCamera::of_scene(scene)?;
        self.tracker.set_config(TrackerConfig::from_randomisation(
            &scene.config().randomisation,
        ))?;
        // The goal image (its own scene, the arm parked: `goal_view`): its own tracker start,
        // then the episode's video starts afresh.
        let goal_view = goal_view(scene, episode)?;
        self.tracker.reset();
        self.tracker.observe(&goal_view, &camera, rng)?;
        self.goal_points.copy_from_slice(self.tracker.points());
        self.goal_visible.copy_from_slice(self.tracker.visible());
        self.delta_q
            .set_goal(&self.goal_points, &self.goal_visible)?;
        // The goal view shows the root where the episode starts it (its target is its start):
        // the pose to hold until the first frame locates it.
        if let Some(p) = &mut self.object_pose {
            p.reset();
            p.compute(
                &self.goal_points,
                &self.goal_visible,
                camera.world_from_camera(),
            );
        }
        // The root lies at its target in the goal view, as for `object_pose`; the other
        // links lie elsewhere there, so they have nothing to hold until they are seen.
        let root = self.model.model.root;
        for (l, p) in self.links.iter_mut().enumerate() {
            p.reset();
            if l == root {
                p.compute(
                    &self.goal_points,
                    &self.goal_visible,
                    camera.world_from_camera(),
                );
            }
        }
        self.tracker.reset();
        self.camera = Some(camera);
        Ok(())
    }

    fn observe(
        &mut self,
        scene: &Scene,
        _episode: &Episode,
        rng: &mut EnvRng,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        let camera = self
            .camera
            .ok_or_else(|| OrigamiError::Env("camera observation before reset".into()))?;
        self.tracker.observe(scene, &camera, rng)?;
        match self.kind {
            CameraObs::Origami => {
                self.delta_q
                    .push(self.tracker.points(), self.tracker.visible(), out)?;
                if self.root_pose {
                    let d = self.root.compute(
                        self.tracker.points(),
                        self.tracker.visible(),
                        &self.goal_points,
                        &self.goal_visible,
                        camera.world_from_camera(),
                    );
                    out.extend(d.map(|v| v as f32));
                }
            }
            CameraObs::Keypoints => {
                let (pts, vis) = (self.tracker.points(), self.tracker.visible());
                let b = f64::from(KEYPOINT_DISPLACEMENT_BOUND_M);
                for ((p, g), (&v, &gv)) in pts
                    .iter()
                    .zip(&self.goal_points)
                    .zip(vis.iter().zip(&self.goal_visible))
                {
                    for (pa, ga) in p.iter().zip(g) {
                        let d = if v && gv { ga - pa } else { 0.0 };
                        out.push(d.clamp(-b, b) as f32);
                    }
                }
                for (&v, &gv) in vis.iter().zip(&self.goal_visible) {
                    out.push(if v && gv { 1.0 } else { 0.0 });
                }
            }
        }
        // The root's fit, when `object_pose` made it, serves `links` too (the same link, the
        // same keypoints): one Kabsch fit a step, not two.
        let mut root_fit = None;
        if let Some(p) = &mut self.object_pose {
            let pose = p.compute(
                self.tracker.points(),
                self.tracker.visible(),
                camera.world_from_camera(),
            );
            root_fit = Some((pose, p.fitted()));
            out.extend(pose);
            // The keypoints mode has no estimator: its object pose is the root's alone.
            if self.kind == CameraObs::Origami {
                self.delta_q.push_q(out);
            }
        }
        if !self.links.is_empty() {
            // The fingertip from the arm's own kinematics, as the arm part has it.
            let tool = scene.tool_pose().translation.vector;
            let root = self.model.model.root;
            for (l, p) in self.links.iter_mut().enumerate() {
                let ([x, y, c, s], fitted) = match root_fit {
                    Some(fit) if l == root => fit,
                    _ => {
                        let pose = p.compute(
                            self.tracker.points(),
                            self.tracker.visible(),
                            camera.world_from_camera(),
                        );
                        (pose, p.fitted())
                    }
                };
                // A link not seen yet this episode reads all zeros (a heading of length 0,
                // which no seen link has), not the base's offset from the fingertip.
                out.extend(if fitted {
                    [x - tool.x as f32, y - tool.y as f32, c, s]
                } else {
                    [0.0; 4]
                });
            }
        }
        Ok(())
    }
}

/// An environment with the observation mode called `obs`: `gt`, `origami` or `keypoints`; the
/// camera modes use the model of `cfg`'s task from its demo of `demo_seed` ([`model_for`]).
pub fn make_env(cfg: EnvConfig, obs: &str, demo_seed: u64) -> Result<SimEnv> {
    let kind = match obs {
        "origami" => CameraObs::Origami,
        "keypoints" => CameraObs::Keypoints,
        other => return SimEnv::new(cfg, ObsMode::parse(other)?),
    };
    let model = model_for(&cfg, demo_seed)?;
    let root_pose = cfg.root_pose_obs && kind == CameraObs::Origami;
    let object_pose = cfg.object_pose_obs;
    let links = cfg.link_obs;
    SimEnv::with_source(
        cfg,
        Box::new(CameraSource::new(
            kind,
            model,
            root_pose,
            object_pose,
            links,
        )?),
    )
}
