//! Headless RGB-D rendering with wgpu: any scene of meshes seen through an OpenCV pinhole
//! camera, as RGB (Lambert + ambient), metric depth (f32 metres along the optical axis) and
//! 16-bit depth in millimetres (0 = no surface), many frames per GPU submission.
//!
//! Conventions: world poses are Rapier's [`Pose`] (metres); the camera frame is OpenCV's
//! (x right, y down, z forward); pixel (u, v) = (column, row) has its centre at integer
//! coordinates, as in [`Intrinsics::project`], so a rendered depth at pixel (i, j) is the
//! depth of the surface hit by the ray through `backproject([i, j], 1)`.
//! Design notes and measured figures: origami-sim/RENDER.md.

pub mod bench;
mod gpu;
mod mesh;
mod output;
mod rapier;

pub use mesh::MeshData;
pub use output::{save_rgbd_pngs, write_gif};
pub use rapier::{ColliderDrawer, tint};

use gpu::{Analytic, Gpu};
use origami_core::camera::Intrinsics;
use origami_core::depth::DepthImage;
use origami_core::error::{OrigamiError, Result};
use origami_core::image::RgbImage;
pub use rapier3d::math::Pose;
use std::collections::HashMap;

/// Start of the message of the error returned when no graphics adapter exists at all.
pub const NO_ADAPTER: &str = "no graphics adapter found";

/// Environment variable that sets Mesa llvmpipe's (lavapipe's) rasterizer threads.
pub const LLVMPIPE_THREADS_VAR: &str = "LP_NUM_THREADS";

/// Makes Mesa's software rasterizer (lavapipe, llvmpipe) draw on the submitting thread
/// instead of its worker threads, unless `LP_NUM_THREADS` is set already; no effect on other
/// drivers. Why: every render pass hands its tiles to the workers and waits for them, and on
/// the project's 2-core VMs those thread wake-ups cost more than drawing a small frame:
/// `render_bench` on a quiet machine, default against inline, 84_batch16 3,391 -> 5,664 frames/s,
/// 84 2,531 -> 3,069, 256_batch16 1,121 -> 1,073, 256 1,113 -> 1,043.
///
/// # Safety
/// Sets a process environment variable: call it before any other thread exists (first thing
/// in `main`) and before the first renderer is made, since the driver reads it once.
pub unsafe fn prefer_inline_software_rasterizer() {
    if std::env::var_os(LLVMPIPE_THREADS_VAR).is_none() {
        // SAFETY: the caller guarantees no other thread runs (see above).
        unsafe { std::env::set_var(LLVMPIPE_THREADS_VAR, "0") };
    }
}

/// Whether an error is the "no graphics adapter" error of [`Renderer::new`] (tests use it to
/// skip on machines without any Vulkan or GL driver).
pub fn is_no_adapter(e: &OrigamiError) -> bool {
    matches!(e, OrigamiError::Env(m) if m.starts_with(NO_ADAPTER))
}

/// What the renderer runs on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterSummary {
    /// Adapter name as the driver reports it (lavapipe: "llvmpipe (LLVM ..)").
    pub name: String,
    /// Backend: "vulkan" or "gl".
    pub backend: String,
    /// "Cpu" for software rasterisers, "DiscreteGpu", "IntegratedGpu", ...
    pub device_type: String,
    /// Driver name and version where the backend reports them.
    pub driver: String,
}

/// Finds the adapter [`Renderer::new`] would use, without creating a device.
pub fn probe_adapter() -> Result<AdapterSummary> {
    gpu::choose_adapter().map(|(_, a)| gpu::summary(&a.get_info()))
}

/// Renderer settings fixed at creation: image size and the look of every frame.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderConfig {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Colour where no surface is seen, linear RGB in 0..=1.
    pub background: [f32; 3],
    /// Direction from a surface towards the light, camera frame (normalised when used); a
    /// light fixed to the camera keeps shading independent of the scene's up axis.
    pub light_dir_camera: [f32; 3],
    /// Ambient term of the shading (fraction of the albedo seen in full shadow).
    pub ambient: f32,
    /// Lambert term weight: colour = albedo * (ambient + diffuse * max(0, n.l)).
    pub diffuse: f32,
    /// Near clipping distance along the optical axis, metres (no far plane).
    pub near_m: f32,
    /// Most frames drawn in one submission (also bounded by the adapter's texture size).
    pub max_batch: u32,
    /// Most facets around the circumference of cones (balls, cylinders and capsules are exact).
    pub segments: u32,
    /// Largest distance allowed between a cone's facets and its true surface,
    /// metres: sets the facets per radius (fewer triangles for small radii), from 8 up to
    /// `segments`.
    pub max_chord_error_m: f32,
    /// Opacity of ghost instances.
    pub ghost_alpha: f32,
}

impl RenderConfig {
    /// Defaults for an image of the given size.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            background: [0.08, 0.08, 0.1],
            light_dir_camera: [-0.3, -0.5, -1.0],
            ambient: 0.3,
            diffuse: 0.7,
            near_m: 0.01,
            max_batch: 64,
            segments: 32,
            max_chord_error_m: 5e-4,
            ghost_alpha: 0.35,
        }
    }

    fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(OrigamiError::invalid(format!(
                "render size must be positive, got {} x {}",
                self.width, self.height
            )));
        }
        let l = self.light_dir_camera;
        let finite = self
            .background
            .iter()
            .chain(l.iter())
            .all(|v| v.is_finite())
            && [
                self.ambient,
                self.diffuse,
                self.near_m,
                self.ghost_alpha,
                self.max_chord_error_m,
            ]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(OrigamiError::invalid(format!(
                "render config has a non-finite value: {self:?}"
            )));
        }
        if l.iter().map(|v| v * v).sum::<f32>() == 0.0 {
            return Err(OrigamiError::invalid("light direction must not be zero"));
        }
        if self.near_m <= 0.0 {
            return Err(OrigamiError::invalid(format!(
                "near_m must be positive, got {}",
                self.near_m
            )));
        }
        if !(MIN_SEGMENTS..=1024).contains(&self.segments) || self.max_chord_error_m <= 0.0 {
            return Err(OrigamiError::invalid(format!(
                "segments must be in {MIN_SEGMENTS}..=1024 and max_chord_error_m positive, got {} and {}",
                self.segments, self.max_chord_error_m
            )));
        }
        if self.max_batch == 0 {
            return Err(OrigamiError::invalid("max_batch must be at least 1"));
        }
        Ok(())
    }
}

/// Handle of a mesh uploaded to the renderer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MeshId {
    /// Where the mesh lies on the device.
    pub(crate) slot: u32,
    /// Which of the meshes put into that slot (slots of removed meshes are reused).
    pub(crate) generation: u32,
}

/// One drawn object: a mesh, its world pose, a per-axis scale applied in the mesh frame
/// before the pose, and a linear RGB colour in 0..=1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instance {
    /// The mesh drawn.
    pub mesh: MeshId,
    /// World pose of the mesh frame (metres).
    pub world_from_mesh: Pose,
    /// Scale along the mesh frame's axes (positive; 1 = as uploaded).
    pub scale: [f32; 3],
    /// Albedo, linear RGB in 0..=1.
    pub colour: [f32; 3],
}

/// A camera: intrinsics and its pose in the world (OpenCV camera frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Pinhole intrinsics; their size must be the renderer's.
    pub intrinsics: Intrinsics,
    /// Pose of the camera frame (x right, y down, z forward) in the world.
    pub world_from_camera: Pose,
}

/// What one frame shows.
#[derive(Clone, Copy, Debug)]
pub struct FrameSpec<'a> {
    /// The camera.
    pub camera: Camera,
    /// Opaque objects: they make the RGB and both depth images.
    pub instances: &'a [Instance],
    /// Translucent objects (e.g. the target configuration) blended over the colour image
    /// with `ghost_alpha`; they do not change depth.
    pub ghosts: &'a [Instance],
}

/// One rendered RGB-D frame, row-major from the top-left pixel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RgbdFrame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB bytes, 3 per pixel.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis (camera z), metres; 0 where no surface.
    pub depth_m: Vec<f32>,
    /// Depth in millimetres, rounded, saturating at 65535; 0 where no surface (RealSense).
    pub depth_mm: Vec<u16>,
}

impl RgbdFrame {
    /// The colour image.
    pub fn to_rgb_image(&self) -> Result<RgbImage> {
        RgbImage::new(self.width, self.height, self.rgb.clone())
    }

    /// The 16-bit millimetre depth image.
    pub fn to_depth_image(&self) -> Result<DepthImage> {
        DepthImage::new(self.width, self.height, self.depth_mm.clone())
    }

    /// RGB at pixel (x, y).
    pub fn rgb_at(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Metric depth at pixel (x, y), metres (0: no surface).
    pub fn depth_at(&self, x: u32, y: u32) -> f32 {
        self.depth_m[y as usize * self.width as usize + x as usize]
    }
}

/// Fewest facets around a round primitive.
const MIN_SEGMENTS: u32 = 8;

/// The built-in unit primitives, scaled per instance: the cube, the analytic sphere and
/// cylinder, and cones for every facet count.
#[derive(Clone, Debug)]
struct UnitMeshes {
    cuboid: MeshId,
    sphere: MeshId,
    cylinder: MeshId,
    /// Cones of `MIN_SEGMENTS + i` facets.
    cones: Vec<MeshId>,
}

/// An offscreen renderer on one wgpu device, with its meshes and reusable targets.
pub struct Renderer {
    cfg: RenderConfig,
    gpu: Gpu,
    unit: UnitMeshes,
    /// Analytic capsules by the bits of their half-height over radius.
    capsules: HashMap<u32, MeshId>,
}

impl Renderer {
    /// Opens the best adapter (honouring `WGPU_BACKEND`; GPUs before software, Vulkan
    /// before GL) and prepares pipelines and the built-in primitives.
    pub fn new(cfg: RenderConfig) -> Result<Self> {
        cfg.validate()?;
        let mut gpu = Gpu::new(&cfg)?;
        let mut cones = Vec::new();
        for s in MIN_SEGMENTS..=cfg.segments {
            cones.push(gpu.add_mesh(&MeshData::cone(1.0, 1.0, s)?)?);
        }
        let cuboid = gpu.add_mesh(&MeshData::cuboid([1.0; 3])?)?;
        let unit = UnitMeshes {
            cuboid,
            sphere: gpu.add_shape(cuboid, Analytic::Sphere)?,
            cylinder: gpu.add_shape(cuboid, Analytic::Cylinder)?,
            cones,
        };
        Ok(Self {
            cfg,
            gpu,
            unit,
            capsules: HashMap::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &AdapterSummary {
        &self.gpu.summary
    }

    /// Most frames one submission draws on this adapter (larger batches are split).
    pub fn batch_capacity(&self) -> u32 {
        self.gpu.capacity
    }

    /// Facets around a round primitive of this radius: enough for the chord error bound,
    /// within 8..=segments. A sphere's facet spans pi / n in both directions, so its centre
    /// lies r (1 - cos^2(pi / n)) inside the sphere.
    pub fn segments_for_radius(&self, radius_m: f32) -> u32 {
        let c = (1.0 - self.cfg.max_chord_error_m / radius_m)
            .clamp(0.0, 1.0)
            .sqrt();
        let n = (std::f32::consts::PI / c.acos()).ceil();
        if n.is_finite() {
            (n as u32).clamp(MIN_SEGMENTS, self.cfg.segments)
        } else {
            self.cfg.segments
        }
    }

    fn cone_mesh(&self, radius_m: f32) -> MeshId {
        let n = self.segments_for_radius(radius_m);
        self.unit.cones[(n - MIN_SEGMENTS) as usize]
    }

    /// Number of meshes on the device, the built-in primitives and analytic shapes included;
    /// each stays there until removed or the renderer is dropped.
    pub fn num_meshes(&self) -> usize {
        self.gpu.num_meshes()
    }

    /// Uploads a mesh once; instances refer to it by the returned id.
    pub fn add_mesh(&mut self, mesh: &MeshData) -> Result<MeshId> {
        self.gpu.add_mesh(mesh)
    }

    /// Frees a mesh added by [`Self::add_mesh`] (its device memory goes once no batch in
    /// flight draws it); instances naming its id are refused from then on, even after the
    /// slot holds another mesh. The renderer's own primitives cannot be removed.
    pub fn remove_mesh(&mut self, id: MeshId) -> Result<()> {
        if self.is_primitive(id) {
            return Err(OrigamiError::invalid(format!(
                "remove_mesh: {id:?} is one of the renderer's own primitives"
            )));
        }
        self.gpu.remove_mesh(id)
    }

    fn is_primitive(&self, id: MeshId) -> bool {
        let u = &self.unit;
        [u.cuboid, u.sphere, u.cylinder].contains(&id)
            || u.cones.contains(&id)
            || self.capsules.values().any(|&c| c == id)
    }

    /// A box of the given half-extents (metres) at a pose.
    pub fn cuboid(
        &self,
        world_from_mesh: Pose,
        half_extents: [f32; 3],
        colour: [f32; 3],
    ) -> Instance {
        Instance {
            mesh: self.unit.cuboid,
            world_from_mesh,
            scale: half_extents,
            colour,
        }
    }

    /// A sphere at a pose (exact: intersected per pixel, not tessellated).
    pub fn ball(&self, world_from_mesh: Pose, radius: f32, colour: [f32; 3]) -> Instance {
        Instance {
            mesh: self.unit.sphere,
            world_from_mesh,
            scale: [radius; 3],
            colour,
        }
    }

    /// A cylinder along the pose's y axis (Rapier's convention; exact, intersected per pixel).
    pub fn cylinder(
        &self,
        world_from_mesh: Pose,
        radius: f32,
        half_height: f32,
        colour: [f32; 3],
    ) -> Instance {
        Instance {
            mesh: self.unit.cylinder,
            world_from_mesh,
            scale: [radius, half_height, radius],
            colour,
        }
    }

    /// A cone along the pose's y axis, apex at +half_height (Rapier's convention).
    pub fn cone(
        &self,
        world_from_mesh: Pose,
        radius: f32,
        half_height: f32,
        colour: [f32; 3],
    ) -> Instance {
        Instance {
            mesh: self.cone_mesh(radius),
            world_from_mesh,
            scale: [radius, half_height, radius],
            colour,
        }
    }

    /// A capsule along the pose's y axis (exact, intersected per pixel): the unit-radius
    /// capsule of its half-height-to-radius ratio (one shape per ratio, cached) scaled by the
    /// radius, so its hemispheres stay round.
    pub fn capsule(
        &mut self,
        world_from_mesh: Pose,
        radius: f32,
        half_height: f32,
        colour: [f32; 3],
    ) -> Result<Instance> {
        for (what, v) in [("radius", radius), ("half-height", half_height)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(OrigamiError::invalid(format!(
                    "capsule {what} must be positive and finite, got {v}"
                )));
            }
        }
        let ratio = half_height / radius;
        let mesh = match self.capsules.get(&ratio.to_bits()) {
            Some(&m) => m,
            None => {
                let m = self
                    .gpu
                    .add_shape(self.unit.cuboid, Analytic::Capsule(ratio))?;
                self.capsules.insert(ratio.to_bits(), m);
                m
            }
        };
        Ok(Instance {
            mesh,
            world_from_mesh,
            scale: [radius; 3],
            colour,
        })
    }

    /// Renders one frame.
    pub fn render(&mut self, spec: &FrameSpec<'_>) -> Result<RgbdFrame> {
        let mut out = Vec::with_capacity(1);
        self.render_batch_into(std::slice::from_ref(spec), &mut out)?;
        Ok(out.pop().expect("one frame was rendered"))
    }

    /// Renders K frames (e.g. one per environment) in as few submissions as the batch
    /// capacity allows, one wait per submission.
    pub fn render_batch(&mut self, specs: &[FrameSpec<'_>]) -> Result<Vec<RgbdFrame>> {
        let mut out = Vec::with_capacity(specs.len());
        self.render_batch_into(specs, &mut out)?;
        Ok(out)
    }

    /// As [`Renderer::render_batch`], writing into `out` (resized to `specs.len()`), whose
    /// frames' buffers are reused: no allocation once they have the right size.
    pub fn render_batch_into(
        &mut self,
        specs: &[FrameSpec<'_>],
        out: &mut Vec<RgbdFrame>,
    ) -> Result<()> {
        for (k, s) in specs.iter().enumerate() {
            self.validate_spec(s)
                .map_err(|e| OrigamiError::invalid(format!("frame {k}: {}", strip_invalid(&e))))?;
        }
        out.resize_with(specs.len(), RgbdFrame::default);
        let cap = self.gpu.capacity as usize;
        for (chunk, frames) in specs.chunks(cap).zip(out.chunks_mut(cap)) {
            self.gpu.render_chunk(&self.cfg, chunk, frames)?;
        }
        Ok(())
    }

    fn validate_spec(&self, s: &FrameSpec<'_>) -> Result<()> {
        let k = &s.camera.intrinsics;
        k.validate()?;
        if (k.width, k.height) != (self.cfg.width, self.cfg.height) {
            return Err(OrigamiError::invalid(format!(
                "intrinsics are {} x {} but the renderer draws {} x {}",
                k.width, k.height, self.cfg.width, self.cfg.height
            )));
        }
        check_pose("camera pose", &s.camera.world_from_camera)?;
        for (kind, list) in [("instance", s.instances), ("ghost", s.ghosts)] {
            for (i, inst) in list.iter().enumerate() {
                if !self.gpu.has_mesh(inst.mesh) {
                    return Err(OrigamiError::invalid(format!(
                        "{kind} {i}: {}",
                        gpu::unknown_mesh(inst.mesh)
                    )));
                }
                check_pose(&format!("{kind} {i} pose"), &inst.world_from_mesh)?;
                if !inst.scale.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return Err(OrigamiError::invalid(format!(
                        "{kind} {i}: scale must be positive and finite, got {:?}",
                        inst.scale
                    )));
                }
                if !inst.colour.iter().all(|v| v.is_finite()) {
                    return Err(OrigamiError::invalid(format!(
                        "{kind} {i}: colour must be finite, got {:?}",
                        inst.colour
                    )));
                }
            }
        }
        Ok(())
    }
}

/// The message of an InvalidInput without its "invalid input: " prefix (for nesting).
fn strip_invalid(e: &OrigamiError) -> String {
    match e {
        OrigamiError::InvalidInput(m) => m.clone(),
        other => other.to_string(),
    }
}

fn check_pose(what: &str, p: &Pose) -> Result<()> {
    let q = p.rotation;
    let t = p.translation;
    let finite = [q.x, q.y, q.z, q.w, t.x, t.y, t.z]
        .iter()
        .all(|v| v.is_finite());
    if !finite {
        return Err(OrigamiError::invalid(format!(
            "{what} is not finite: {p:?}"
        )));
    }
    if (q.length() - 1.0).abs() > 1e-3 {
        return Err(OrigamiError::invalid(format!(
            "{what} has a rotation quaternion of norm {} (must be a unit quaternion)",
            q.length()
        )));
    }
    Ok(())
}
