//! The `pixels` observation mode: the scene's colliders rendered from the scene camera as u8
//! or f32 RGB-D images, the current view stacked over the last frames and the goal view taken
//! once per episode, for pixel baselines (DrQ-v2 style encoders), plus the drawing of whole
//! episodes with the target configuration as a ghost.
//!
//! Observation of [`PixelEnv`] (a [`Space::Dict`], parts in name order):
//! - `goal`: one RGB-D frame of the scene posed at the goal configuration with the arm parked
//!   out of view, as the camera modes and the demonstration see the object (taken at reset,
//!   constant over the episode), 4 x size x size;
//! - `pixels`: the last `frame_stack` frames of the current scene, oldest first, each 4 channels
//!   (R, G, B, D), `4 * frame_stack` x size x size;
//! - `proprio`: arm joint positions (6, rad), velocities (6, rad/s), tool point (3, m): the
//!   proprioception of `gt` without the privileged Δq.
//!
//! Depth channel D (u8): 0 where no surface is seen; else
//! `1 + round(254 * clamp((z - near) / (far - near), 0, 1))` with z the depth along the optical
//! axis in metres and [`PixelConfig::depth_near_m`], [`PixelConfig::depth_far_m`] the range
//! (0.3 .. 1.3 m by default: 3.9 mm per level; the default camera sees the objects at about
//! 0.6 m and the table from 0.36 m at the image's bottom edge to 1.55 m at its top, clamped).
//!
//! With [`PixelConfig::dtype`] = [`PixelDtype::F32`] the `goal` and `pixels` parts are f32
//! tensors instead ([`Space::Box`] of shape `[channels, size, size]`, [`Observation::Vector`]
//! of its values row-major): the same CHW layout, channel order and frame stacking as the u8
//! images, R, G, B = the u8 value / 255 (in 0..=1) and D = the renderer's metric depth
//! ([`RgbdFrame::depth_m`]: metres along the optical axis, not the 8-bit code, no range
//! clamp), 0 where no surface is seen as in the renderer's depth outputs.

use crate::config::CameraConfig;
use crate::convert::pose_to_rapier;
use crate::env::{EnvConfig, Episode, ObservationSource, SimEnv};
use crate::object::ObjectSpec;
use crate::render::{
    Camera, ColliderDrawer, FrameSpec, Instance, RenderConfig, Renderer, RgbdFrame, tint,
};
use crate::scene::{Scene, SceneBody};
use nalgebra::Isometry3;
use origami_core::camera::Intrinsics;
use origami_core::env::{
    BoxSpace, Env, EnvRng, EnvStep, EpisodeTally, FrameStacker, ImageObs, ImageSpace, Info,
    Observation, Recorded, Space, Step, VecEnv, VecReset, VecStep, check_batch_actions,
};
use origami_core::{OrigamiError, Result};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// Channels of one frame: R, G, B, D.
pub const FRAME_CHANNELS: usize = 4;

/// Colour of the table, linear RGB.
pub const TABLE_COLOUR: [f32; 3] = [0.55, 0.45, 0.35];
/// Colour of the arm's links.
pub const ARM_COLOUR: [f32; 3] = [0.9, 0.9, 0.92];
/// Colours of the object's links, by link index modulo their count (alternating so that
/// neighbouring ruler segments are told apart).
pub const LINK_COLOURS: [[f32; 3]; 2] = [[0.95, 0.75, 0.1], [0.15, 0.45, 0.9]];
/// Colour the goal ghost is tinted towards.
pub const GHOST_COLOUR: [f32; 3] = [0.1, 0.95, 0.2];

/// Element type of the `goal` and `pixels` observation parts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PixelDtype {
    /// [`ImageObs`] bytes: RGB as rendered, depth as the 8-bit code of [`PixelConfig::depth_code`].
    #[default]
    U8,
    /// f32 tensors: RGB in 0..=1, depth in metres (0: no surface); see the module docs.
    F32,
}

/// Settings of the pixel observations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelConfig {
    /// Image width and height, pixels (84 by default; 256 for the camera's native size).
    pub size: u32,
    /// Frames stacked in `pixels` (3 by default, as DrQ-v2).
    pub frame_stack: usize,
    /// Depth mapped to D = 1, m.
    pub depth_near_m: f32,
    /// Depth mapped to D = 255 (and beyond, saturated), m.
    pub depth_far_m: f32,
    /// u8 images (the default) or f32 tensors with metric depth.
    pub dtype: PixelDtype,
}

impl Default for PixelConfig {
    fn default() -> Self {
        Self {
            size: 84,
            frame_stack: 3,
            depth_near_m: 0.3,
            depth_far_m: 1.3,
            dtype: PixelDtype::U8,
        }
    }
}

impl PixelConfig {
    fn validate(&self) -> Result<()> {
        if !(8..=1024).contains(&self.size) {
            return Err(OrigamiError::invalid(format!(
                "pixels: image size must be 8..=1024 pixels, got {}",
                self.size
            )));
        }
        if self.frame_stack == 0 {
            return Err(OrigamiError::invalid(
                "pixels: frame_stack must be at least 1",
            ));
        }
        let (n, f) = (self.depth_near_m, self.depth_far_m);
        if !(n.is_finite() && f.is_finite() && n >= 0.0 && f > n) {
            return Err(OrigamiError::invalid(format!(
                "pixels: depth range must satisfy 0 <= near < far, got {n} .. {f} m"
            )));
        }
        Ok(())
    }

    /// The u8 depth code of a metric depth (0: no surface).
    pub fn depth_code(&self, depth_m: f32) -> u8 {
        if depth_m <= 0.0 || !depth_m.is_finite() {
            return 0;
        }
        let t = ((depth_m - self.depth_near_m) / (self.depth_far_m - self.depth_near_m))
            .clamp(0.0, 1.0);
        1 + (254.0 * t).round() as u8
    }
}

/// `k` resized to `size` x `size` pixels, keeping the field of view and the convention that
/// pixel centres lie at integer coordinates.
pub fn scaled_intrinsics(k: &Intrinsics, size: u32) -> Intrinsics {
    let (sx, sy) = (size as f64 / k.width as f64, size as f64 / k.height as f64);
    Intrinsics {
        width: size,
        height: size,
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
        depth_scale: k.depth_scale,
    }
}

/// Draws scenes through the scene camera: one renderer, its collider meshes cached.
pub struct SceneRenderer {
    renderer: Renderer,
    drawer: ColliderDrawer,
    size: u32,
    /// Per frame of a batch.
    instances: Vec<Vec<Instance>>,
    ghosts: Vec<Vec<Instance>>,
    scratch: Vec<Instance>,
}

impl SceneRenderer {
    /// A renderer of `size` x `size` frames (fails with the renderer's "no graphics adapter"
    /// error where there is none; see [`crate::render::is_no_adapter`]).
    pub fn new(size: u32) -> Result<Self> {
        Ok(Self {
            renderer: Renderer::new(RenderConfig::new(size, size))?,
            drawer: ColliderDrawer::new(),
            size,
            instances: Vec::new(),
            ghosts: Vec::new(),
            scratch: Vec::new(),
        })
    }

    /// The underlying renderer.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The scene camera at this renderer's size.
    pub fn camera(&self, cam: &CameraConfig, world_from_camera: &Isometry3<f64>) -> Camera {
        Camera {
            intrinsics: scaled_intrinsics(&cam.intrinsics, self.size),
            world_from_camera: pose_to_rapier(world_from_camera),
        }
    }

    /// Renders `scene` from its camera. `object_link_poses` (one per object link) draws the
    /// object's links there instead of where they are; `ghost_link_poses` adds the object's
    /// links there as translucent, green-tinted ghosts (colour only, not depth).
    pub fn render(
        &mut self,
        scene: &Scene,
        object_link_poses: Option<&[Isometry3<f64>]>,
        ghost_link_poses: Option<&[Isometry3<f64>]>,
    ) -> Result<RgbdFrame> {
        let mut out = self.render_batch(&[SceneView {
            scene,
            object_link_poses,
            ghost_link_poses,
        }])?;
        Ok(out.pop().expect("one frame was rendered"))
    }

    /// Renders several scenes (e.g. one per environment of a vector env), each from its own
    /// camera, in one submission of the renderer; frame `i` equals `render` of view `i` bit
    /// for bit.
    pub fn render_batch(&mut self, views: &[SceneView<'_>]) -> Result<Vec<RgbdFrame>> {
        self.instances.resize_with(views.len(), Vec::new);
        self.ghosts.resize_with(views.len(), Vec::new);
        let mut cameras = Vec::with_capacity(views.len());
        for (i, v) in views.iter().enumerate() {
            self.collect(i, v).map_err(|e| match e {
                OrigamiError::InvalidInput(m) if views.len() > 1 => {
                    OrigamiError::invalid(format!("view {i}: {m}"))
                }
                other => other,
            })?;
            cameras.push(self.camera(v.scene.camera(), &v.scene.world_from_camera()));
        }
        let specs: Vec<FrameSpec> = cameras
            .into_iter()
            .enumerate()
            .map(|(i, camera)| FrameSpec {
                camera,
                instances: &self.instances[i],
                ghosts: &self.ghosts[i],
            })
            .collect();
        let frames = self.renderer.render_batch(&specs)?;
        // The views' shapes are alive until this returns: only meshes of shapes dropped
        // since (earlier episodes' objects) can go.
        self.drawer.release_unused(&mut self.renderer)?;
        Ok(frames)
    }

    /// Fills the instances and ghosts of frame `i` from a view.
    fn collect(&mut self, i: usize, view: &SceneView<'_>) -> Result<()> {
        let SceneView {
            scene,
            object_link_poses,
            ghost_link_poses,
        } = *view;
        let n_links = scene.object().links.len();
        for poses in [object_link_poses, ghost_link_poses].into_iter().flatten() {
            if poses.len() != n_links {
                return Err(OrigamiError::invalid(format!(
                    "render: {} link poses for an object of {n_links} links",
                    poses.len()
                )));
            }
        }
        let (instances, ghosts) = (&mut self.instances[i], &mut self.ghosts[i]);
        instances.clear();
        ghosts.clear();
        let colliders = &scene.world().colliders;
        // Table and arm in one pass; the object link by link, so its instances can be moved.
        self.drawer.instances(
            &mut self.renderer,
            colliders,
            |h, _| match scene.body_of_collider(h) {
                Some(SceneBody::Table) => Some(TABLE_COLOUR),
                Some(SceneBody::Arm(_)) => Some(ARM_COLOUR),
                _ => None,
            },
            instances,
        )?;
        for l in 0..n_links {
            self.scratch.clear();
            self.drawer.instances(
                &mut self.renderer,
                colliders,
                |h, _| {
                    (scene.body_of_collider(h) == Some(SceneBody::Object(l)))
                        .then_some(LINK_COLOURS[l % LINK_COLOURS.len()])
                },
                &mut self.scratch,
            )?;
            let now = scene.object_link_pose(l);
            let moved = |target: &Isometry3<f64>, from: &[Instance]| -> Vec<Instance> {
                let shift = pose_to_rapier(&(target * now.inverse()));
                from.iter()
                    .map(|i| Instance {
                        world_from_mesh: shift * i.world_from_mesh,
                        ..*i
                    })
                    .collect()
            };
            if let Some(g) = ghost_link_poses {
                let g = moved(&g[l], &self.scratch);
                ghosts.extend(tint(&g, GHOST_COLOUR, 0.7));
            }
            match object_link_poses {
                Some(p) => {
                    let m = moved(&p[l], &self.scratch);
                    instances.extend(m);
                }
                None => instances.extend_from_slice(&self.scratch),
            }
        }
        Ok(())
    }
}

/// One scene to draw with [`SceneRenderer::render_batch`] (the arguments of
/// [`SceneRenderer::render`]).
#[derive(Clone, Copy)]
pub struct SceneView<'a> {
    /// The scene, seen from its camera.
    pub scene: &'a Scene,
    /// Poses of the object's links to draw instead of theirs (one per link).
    pub object_link_poses: Option<&'a [Isometry3<f64>]>,
    /// Poses of the object's links to add as green-tinted ghosts.
    pub ghost_link_poses: Option<&'a [Isometry3<f64>]>,
}

/// A rendered frame as a 4-channel CHW u8 image (R, G, B, D coded by `cfg`).
pub fn frame_to_image(frame: &RgbdFrame, cfg: &PixelConfig) -> Result<ImageObs> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let n = check_frame(frame)?;
    let mut data = vec![0u8; FRAME_CHANNELS * n];
    let (rgb, depth) = data.split_at_mut(3 * n);
    for i in 0..n {
        for c in 0..3 {
            rgb[c * n + i] = frame.rgb[3 * i + c];
        }
        depth[i] = cfg.depth_code(frame.depth_m[i]);
    }
    ImageObs::new(FRAME_CHANNELS, h, w, data)
}

/// A rendered frame as a 4-channel CHW f32 tensor in the layout of [`frame_to_image`]: R, G, B
/// as the u8 value / 255, D the metric depth in metres (0 where no surface; a non-finite or
/// negative depth, which the renderer does not produce, is 0 too, as in `depth_code`).
pub fn frame_to_f32(frame: &RgbdFrame) -> Result<Vec<f32>> {
    let n = check_frame(frame)?;
    let mut data = vec![0f32; FRAME_CHANNELS * n];
    let (rgb, depth) = data.split_at_mut(3 * n);
    for i in 0..n {
        for c in 0..3 {
            rgb[c * n + i] = frame.rgb[3 * i + c] as f32 / 255.0;
        }
        let z = frame.depth_m[i];
        depth[i] = if z.is_finite() && z > 0.0 { z } else { 0.0 };
    }
    Ok(data)
}

/// Pixels of a frame whose buffers match its size.
fn check_frame(frame: &RgbdFrame) -> Result<usize> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let n = w * h;
    if frame.rgb.len() != 3 * n || frame.depth_m.len() != n {
        return Err(OrigamiError::invalid(format!(
            "frame of {w} x {h} has {} RGB bytes and {} depths",
            frame.rgb.len(),
            frame.depth_m.len()
        )));
    }
    Ok(n)
}

/// The f32 space of `frames` stacked frames of `size` x `size`: RGB in 0..=1, depth in
/// 0..inf metres.
fn f32_space(size: usize, frames: usize) -> Result<BoxSpace> {
    let n = size * size;
    let mut high = Vec::with_capacity(FRAME_CHANNELS * n * frames);
    for _ in 0..frames {
        high.extend(std::iter::repeat_n(1.0, 3 * n));
        high.extend(std::iter::repeat_n(f32::INFINITY, n));
    }
    BoxSpace::with_shape(
        vec![0.0; high.len()],
        high,
        vec![FRAME_CHANNELS * frames, size, size],
    )
}

/// The last frames of an episode, stacked oldest first, in the configured element type.
enum Stack {
    U8(FrameStacker),
    F32 {
        frames: VecDeque<Vec<f32>>,
        len: usize,
    },
}

impl Stack {
    /// Starts an episode with `frame` in every slot.
    fn reset(&mut self, frame: &RgbdFrame, cfg: &PixelConfig) -> Result<Observation> {
        match self {
            Stack::U8(s) => Ok(Observation::Image(s.reset(frame_to_image(frame, cfg)?)?)),
            Stack::F32 { frames, len } => {
                let f = frame_to_f32(frame)?;
                frames.clear();
                frames.extend(std::iter::repeat_n(f, *len));
                Ok(Self::joined(frames))
            }
        }
    }

    /// Adds the newest frame and drops the oldest.
    fn push(&mut self, frame: &RgbdFrame, cfg: &PixelConfig) -> Result<Observation> {
        match self {
            Stack::U8(s) => Ok(Observation::Image(s.push(frame_to_image(frame, cfg)?)?)),
            Stack::F32 { frames, .. } => {
                if frames.is_empty() {
                    return Err(OrigamiError::Env("frame stacker: push before reset".into()));
                }
                let f = frame_to_f32(frame)?;
                if f.len() != frames[0].len() {
                    return Err(OrigamiError::invalid(format!(
                        "frame stacker: frame of {} values, expected {}",
                        f.len(),
                        frames[0].len()
                    )));
                }
                frames.pop_front();
                frames.push_back(f);
                Ok(Self::joined(frames))
            }
        }
    }

    /// CHW makes stacking along channels a concatenation of the frames.
    fn joined(frames: &VecDeque<Vec<f32>>) -> Observation {
        Observation::Vector(frames.iter().flatten().copied().collect())
    }
}

/// Object link poses of the goal configuration, written at every reset by [`GoalPoseSource`].
pub type GoalPoses = Arc<Mutex<Vec<Isometry3<f64>>>>;

/// An observation source that writes no values and records the object's link poses when the
/// environment shows it the goal at reset: how a wrapper learns the goal view.
pub struct GoalPoseSource {
    poses: GoalPoses,
}

impl GoalPoseSource {
    /// A source and the handle its goal poses are read through.
    pub fn new() -> (Self, GoalPoses) {
        let poses = GoalPoses::default();
        (
            Self {
                poses: poses.clone(),
            },
            poses,
        )
    }
}

impl ObservationSource for GoalPoseSource {
    fn name(&self) -> &str {
        "pixels"
    }

    fn bounds(&self, _object: &ObjectSpec) -> (Vec<f32>, Vec<f32>) {
        (Vec::new(), Vec::new())
    }

    fn reset(&mut self, scene: &mut Scene, _episode: &Episode, _rng: &mut EnvRng) -> Result<()> {
        let mut p = self
            .poses
            .lock()
            .map_err(|_| OrigamiError::Env("goal poses: lock poisoned".into()))?;
        *p = scene.object_link_poses();
        Ok(())
    }

    fn observe(
        &mut self,
        _scene: &Scene,
        _episode: &Episode,
        _rng: &mut EnvRng,
        _out: &mut Vec<f32>,
    ) -> Result<()> {
        Ok(())
    }
}

/// One copy of the `pixels` mode without its renderer: the wrapped [`SimEnv`], its frame stack,
/// goal frame and last observation. [`PixelEnv`] renders its frames one at a time,
/// [`PixelVecEnv`] those of all its copies in one batch; both assemble observations here.
struct PixelCopy {
    inner: SimEnv,
    cfg: PixelConfig,
    goal_poses: GoalPoses,
    stacker: Stack,
    /// The goal frame of the episode: an image (u8) or a vector (f32).
    goal: Option<Observation>,
    last: Option<Observation>,
}

impl PixelCopy {
    fn new(env: EnvConfig, cfg: PixelConfig) -> Result<(Self, Space, ImageSpace)> {
        cfg.validate()?;
        let (source, goal_poses) = GoalPoseSource::new();
        let inner = SimEnv::with_source(env, Box::new(source))?;
        let s = cfg.size as usize;
        let frame_space = ImageSpace::new(FRAME_CHANNELS, s, s)?;
        let stacked = frame_space.with_frame_stack(cfg.frame_stack)?;
        let (goal_space, pixels_space, stacker) = match cfg.dtype {
            PixelDtype::U8 => (
                Space::Image(frame_space),
                Space::Image(stacked),
                Stack::U8(FrameStacker::new(stacked)),
            ),
            PixelDtype::F32 => (
                Space::Box(f32_space(s, 1)?),
                Space::Box(f32_space(s, cfg.frame_stack)?),
                Stack::F32 {
                    frames: VecDeque::with_capacity(cfg.frame_stack),
                    len: cfg.frame_stack,
                },
            ),
        };
        let proprio = inner
            .observation_space()
            .as_box()
            .cloned()
            .ok_or_else(|| OrigamiError::Env("SimEnv space is not a box".into()))?;
        let space = Space::dict([
            ("goal", goal_space),
            ("pixels", pixels_space),
            ("proprio", Space::Box(proprio)),
        ]);
        let copy = Self {
            inner,
            cfg,
            goal_poses,
            stacker,
            goal: None,
            last: None,
        };
        Ok((copy, space, frame_space))
    }

    fn goal_link_poses(&self) -> Vec<Isometry3<f64>> {
        self.goal_poses
            .lock()
            .map(|p| p.clone())
            .unwrap_or_default()
    }

    /// The scene the goal frame shows: posed at the goal, the arm parked out of view
    /// ([`crate::perception::goal_view`], as the camera modes see their goal).
    fn goal_scene(&self) -> Result<Scene> {
        let scene = self.scene()?;
        let episode = self
            .inner
            .episode()
            .ok_or_else(|| OrigamiError::Env("pixels: no episode after reset".into()))?;
        crate::perception::goal_view(scene, episode)
    }

    fn scene(&self) -> Result<&Scene> {
        self.inner
            .scene()
            .ok_or_else(|| OrigamiError::Env("render before reset".into()))
    }

    /// The observation after a reset whose goal and first frames are `goal` and `current`.
    fn finish_reset(
        &mut self,
        goal: &RgbdFrame,
        current: &RgbdFrame,
        proprio: Observation,
    ) -> Result<Observation> {
        self.goal = Some(match self.cfg.dtype {
            PixelDtype::U8 => Observation::Image(frame_to_image(goal, &self.cfg)?),
            PixelDtype::F32 => Observation::Vector(frame_to_f32(goal)?),
        });
        let stacked = self.stacker.reset(current, &self.cfg)?;
        let obs = self.observation(stacked, proprio)?;
        self.last = Some(obs.clone());
        Ok(obs)
    }

    /// `step` of the inner env with its observation made whole from the frame of the scene
    /// it led to (None after a blow-up, which keeps the last good observation, as SimEnv).
    fn finish_step(&mut self, mut step: Step, current: Option<&RgbdFrame>) -> Result<Step> {
        step.obs = match current {
            None => self
                .last
                .clone()
                .ok_or_else(|| OrigamiError::Env("step before reset".into()))?,
            Some(f) => {
                let stacked = self.stacker.push(f, &self.cfg)?;
                let obs = self.observation(stacked, step.obs)?;
                self.last = Some(obs.clone());
                obs
            }
        };
        Ok(step)
    }

    fn observation(&self, stacked: Observation, proprio: Observation) -> Result<Observation> {
        let goal = self
            .goal
            .clone()
            .ok_or_else(|| OrigamiError::Env("observation before reset".into()))?;
        Ok(Observation::dict([
            ("goal", goal),
            ("pixels", stacked),
            ("proprio", proprio),
        ]))
    }
}

/// [`SimEnv`] seen through the scene camera: the `pixels` observation mode (module docs).
pub struct PixelEnv {
    copy: PixelCopy,
    view: SceneRenderer,
    frame_space: ImageSpace,
    space: Space,
    /// Whether an episode's frames are complete: false before the first reset and after a
    /// reset or step that failed part-way (the inner episode may run on without its frames).
    running: bool,
}

impl std::fmt::Debug for PixelEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PixelEnv")
            .field("inner", &self.copy.inner)
            .field("cfg", &self.copy.cfg)
            .finish_non_exhaustive()
    }
}

impl PixelEnv {
    /// The environment of `env` with pixel observations of `pixels`.
    pub fn new(env: EnvConfig, pixels: PixelConfig) -> Result<Self> {
        let (copy, space, frame_space) = PixelCopy::new(env, pixels)?;
        Ok(Self {
            copy,
            view: SceneRenderer::new(pixels.size)?,
            frame_space,
            space,
            running: false,
        })
    }

    /// The wrapped environment (for the scripted policy, the scene, the episode).
    pub fn inner(&self) -> &SimEnv {
        &self.copy.inner
    }

    /// The pixel settings.
    pub fn pixel_config(&self) -> &PixelConfig {
        &self.copy.cfg
    }

    /// Shape of one unstacked frame.
    pub fn frame_space(&self) -> ImageSpace {
        self.frame_space
    }

    /// Object link poses of the current episode's goal (empty before the first reset).
    pub fn goal_link_poses(&self) -> Vec<Isometry3<f64>> {
        self.copy.goal_link_poses()
    }

    /// The goal frame of the current episode with u8 storage (None before the first reset
    /// and with [`PixelDtype::F32`]; see [`PixelEnv::goal_frame_f32`]).
    pub fn goal_frame(&self) -> Option<&ImageObs> {
        self.copy.goal.as_ref().and_then(Observation::as_image)
    }

    /// The goal frame of the current episode with [`PixelDtype::F32`] storage, CHW (None
    /// before the first reset and with u8 storage).
    pub fn goal_frame_f32(&self) -> Option<&[f32]> {
        self.copy.goal.as_ref().and_then(Observation::as_vector)
    }
}

impl Env for PixelEnv {
    fn observation_space(&self) -> &Space {
        &self.space
    }

    fn action_space(&self) -> &BoxSpace {
        self.copy.inner.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)> {
        self.running = false;
        let (proprio, info) = self.copy.inner.reset(seed)?;
        let goal_scene = self.copy.goal_scene()?;
        let goal = self.view.render(&goal_scene, None, None)?;
        let current = self.view.render(self.copy.scene()?, None, None)?;
        let obs = self.copy.finish_reset(&goal, &current, proprio)?;
        self.running = true;
        Ok((obs, info))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        if !self.running {
            return Err(OrigamiError::Env(
                "step before reset, or after a reset or step that failed: reset first".into(),
            ));
        }
        // A refused action is the inner env's to judge (nothing moved); a failure after the
        // physics stepped leaves a gap in the frame stack, and the episode cannot go on.
        let step = self.copy.inner.step(action)?;
        let result = (|| {
            let current = if step.info.blow_up {
                None
            } else {
                Some(self.view.render(self.copy.scene()?, None, None)?)
            };
            self.copy.finish_step(step, current.as_ref())
        })();
        self.running = result.is_ok();
        result
    }
}

/// K copies of the `pixels` mode whose frames are rendered together: one batch for the
/// frames every step leads to, one more for the goal and first frames of the copies whose
/// episodes ended (Gymnasium's same-step auto-reset, as origami-core's `SyncVecEnv`, whose
/// bookkeeping it shares). Observations equal those of K [`PixelEnv`]s in a `SyncVecEnv`,
/// bit for bit (tested); the physics steps on the calling thread.
pub struct PixelVecEnv {
    copies: Vec<PixelCopy>,
    view: SceneRenderer,
    space: Space,
    tally: EpisodeTally,
    running: bool,
    /// Whether `reset` has been called (see `vec_reset_seed`).
    reset_before: bool,
}

impl PixelVecEnv {
    /// `n` copies of `env` seen with `pixels`, sharing one renderer.
    pub fn new(env: EnvConfig, pixels: PixelConfig, n: usize) -> Result<Self> {
        if n == 0 {
            return Err(OrigamiError::invalid("pixel vector env of no envs"));
        }
        let (first, space, _) = PixelCopy::new(env.clone(), pixels)?;
        let mut copies = Vec::with_capacity(n);
        copies.push(first);
        for _ in 1..n {
            copies.push(PixelCopy::new(env.clone(), pixels)?.0);
        }
        Ok(Self {
            copies,
            view: SceneRenderer::new(pixels.size)?,
            space,
            tally: EpisodeTally::new(n),
            running: false,
            reset_before: false,
        })
    }

    /// Copy `i`'s wrapped environment.
    pub fn inner(&self, i: usize) -> Option<&SimEnv> {
        self.copies.get(i).map(|c| &c.inner)
    }

    /// Renders the goal and first frames of copies `ids` (just reset) in one batch and makes
    /// their first observations.
    fn first_observations(
        &mut self,
        ids: &[usize],
        proprio: Vec<Observation>,
    ) -> Result<Vec<Observation>> {
        let goals = ids
            .iter()
            .map(|&i| self.copies[i].goal_scene())
            .collect::<Result<Vec<Scene>>>()?;
        let mut views = Vec::with_capacity(2 * ids.len());
        for (goal, &i) in goals.iter().zip(ids) {
            views.push(SceneView {
                scene: goal,
                object_link_poses: None,
                ghost_link_poses: None,
            });
            views.push(SceneView {
                scene: self.copies[i].scene()?,
                object_link_poses: None,
                ghost_link_poses: None,
            });
        }
        let frames = self.view.render_batch(&views)?;
        ids.iter()
            .zip(proprio)
            .zip(frames.chunks(2))
            .map(|((&i, p), f)| self.copies[i].finish_reset(&f[0], &f[1], p))
            .collect()
    }

    fn step_all(&mut self, actions: &[f32]) -> Result<VecStep> {
        let dim = self.action_space().dim();
        let mut steps = Vec::with_capacity(self.copies.len());
        for (i, c) in self.copies.iter_mut().enumerate() {
            steps.push(c.inner.step(&actions[i * dim..(i + 1) * dim])?);
        }
        // The frames the actions led to, in one batch (none for a blown-up copy).
        let drawn: Vec<usize> = (0..steps.len())
            .filter(|&i| !steps[i].info.blow_up)
            .collect();
        let views = drawn
            .iter()
            .map(|&i| {
                Ok(SceneView {
                    scene: self.copies[i].scene()?,
                    object_link_poses: None,
                    ghost_link_poses: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let frames = self.view.render_batch(&views)?;
        let mut frame_of = vec![None; steps.len()];
        for (k, &i) in drawn.iter().enumerate() {
            frame_of[i] = Some(&frames[k]);
        }
        let mut out: Vec<Option<EnvStep>> = Vec::with_capacity(steps.len());
        let mut ended = Vec::new();
        for (i, step) in steps.into_iter().enumerate() {
            let step = self.copies[i].finish_step(step, frame_of[i])?;
            match self.tally.record(i, step) {
                Recorded::Continues(s) => out.push(Some(*s)),
                Recorded::Ended(step, episode) => {
                    ended.push((i, step, episode));
                    out.push(None);
                }
            }
        }
        if !ended.is_empty() {
            let mut ids = Vec::with_capacity(ended.len());
            let mut proprio = Vec::with_capacity(ended.len());
            let mut infos = Vec::with_capacity(ended.len());
            for (i, _, _) in &ended {
                let (p, info) = self.copies[*i].inner.reset(None)?;
                ids.push(*i);
                proprio.push(p);
                infos.push(info);
            }
            let firsts = self.first_observations(&ids, proprio)?;
            for (((i, step, episode), obs), info) in ended.into_iter().zip(firsts).zip(infos) {
                out[i] = Some(EpisodeTally::ended(*step, episode, obs, info));
            }
        }
        Ok(VecStep {
            envs: out.into_iter().flatten().collect(),
        })
    }
}

impl VecEnv for PixelVecEnv {
    fn num_envs(&self) -> usize {
        self.copies.len()
    }

    fn observation_space(&self) -> &Space {
        &self.space
    }

    fn action_space(&self) -> &BoxSpace {
        self.copies[0].inner.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<VecReset> {
        self.running = false;
        let seed = origami_core::env::vec_reset_seed(seed, self.reset_before);
        let mut proprio = Vec::with_capacity(self.copies.len());
        let mut infos = Vec::with_capacity(self.copies.len());
        for (i, c) in self.copies.iter_mut().enumerate() {
            let (p, info) = c.inner.reset(seed.map(|s| s.wrapping_add(i as u64)))?;
            proprio.push(p);
            infos.push(info);
        }
        let ids: Vec<usize> = (0..self.copies.len()).collect();
        let obs = self.first_observations(&ids, proprio)?;
        self.tally.reset();
        self.reset_before = true;
        self.running = true;
        Ok(VecReset { obs, infos })
    }

    /// As `SyncVecEnv::step`: a bad batch leaves every copy as it was; a failure inside a
    /// copy or the renderer leaves the vector env refusing to step until `reset`.
    fn step(&mut self, actions: &[f32]) -> Result<VecStep> {
        check_batch_actions(
            self.running,
            self.copies[0].inner.action_space(),
            self.copies.len(),
            actions,
        )?;
        let r = self.step_all(actions);
        if r.is_err() {
            self.running = false;
        }
        r
    }
}
