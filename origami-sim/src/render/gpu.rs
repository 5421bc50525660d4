//! The wgpu side: adapter choice, pipelines, the layered targets and their readback.
//!
//! A batch of K frames is drawn into K layers of array textures, one render pass per layer
//! with the same full-image viewport as a single frame (so a frame of a batch is bit for bit
//! its single render) and its own dynamically offset uniform; the colour and depth arrays are
//! each copied into one reused staging buffer by one copy, and the CPU waits once per
//! submission.

use super::{AdapterSummary, FrameSpec, MeshData, MeshId, NO_ADAPTER, RenderConfig, RgbdFrame};
use origami_core::camera::Intrinsics;
use origami_core::error::{OrigamiError, Result};
use rapier3d::glamx::{Mat4, Vec3};
use std::future::Future;
use std::sync::{Arc, Mutex, mpsc};
use std::task::{Context, Poll, Wake, Waker};

const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_BITS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const ZBUFFER_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Runs a future to completion on this thread (wgpu's native futures are ready at once or
/// after a device poll; no executor is needed).
pub(crate) fn block_on<F: Future>(f: F) -> F::Output {
    struct Unpark(std::thread::Thread);
    impl Wake for Unpark {
        fn wake(self: Arc<Self>) {
            self.0.unpark();
        }
    }
    let waker = Waker::from(Arc::new(Unpark(std::thread::current())));
    let mut cx = Context::from_waker(&waker);
    let mut f = std::pin::pin!(f);
    loop {
        if let Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::park();
    }
}

/// GPUs before software rasterisers, then Vulkan before GL.
fn rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let ty = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 4,
        wgpu::DeviceType::IntegratedGpu => 3,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 1,
        wgpu::DeviceType::Other => 0,
    };
    let backend = match info.backend {
        wgpu::Backend::Vulkan => 3,
        wgpu::Backend::Metal | wgpu::Backend::Dx12 => 2,
        wgpu::Backend::Gl => 1,
        _ => 0,
    };
    (ty, backend)
}

pub(crate) fn summary(info: &wgpu::AdapterInfo) -> AdapterSummary {
    AdapterSummary {
        name: info.name.clone(),
        backend: info.backend.to_string(),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info)
            .trim()
            .to_owned(),
    }
}

/// The instance (honouring `WGPU_BACKEND`) and its best adapter. Without `WGPU_BACKEND`,
/// Vulkan alone is tried first: probing GL (EGL) is slow and noisy where Vulkan works.
pub(crate) fn choose_adapter() -> Result<(wgpu::Instance, wgpu::Adapter)> {
    let from_env = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    let tries = if std::env::var_os("WGPU_BACKEND").is_some() {
        vec![from_env]
    } else {
        let mut vulkan = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        vulkan.backends = wgpu::Backends::VULKAN;
        vec![vulkan, from_env]
    };
    let mut found = None;
    for desc in tries {
        let instance = wgpu::Instance::new(desc);
        let adapters = block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        if let Some(best) = adapters.into_iter().max_by_key(|a| rank(&a.get_info())) {
            found = Some((instance, best));
            break;
        }
    }
    found.ok_or_else(|| {
        let backend = std::env::var("WGPU_BACKEND")
            .map(|b| format!(" (WGPU_BACKEND={b})"))
            .unwrap_or_default();
        OrigamiError::Env(format!(
            "{NO_ADAPTER}{backend}: install a Vulkan driver, e.g. Debian's software \
                 Vulkan `apt-get install mesa-vulkan-drivers` (lavapipe), or your GPU's driver"
        ))
    })
}

/// Per-frame uniform: the projection, the light and the shading weights.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FrameUniform {
    proj: [[f32; 4]; 4],
    light: [f32; 4],
    params: [f32; 4],
}

/// Per-vertex data.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
}

/// Per-instance data: camera_from_mesh (scale folded in), colour with alpha, 1/scale^2.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct InstanceRaw {
    camera_from_mesh: [[f32; 4]; 4],
    colour: [f32; 4],
    normal_scale: [f32; 4],
    /// Analytic shapes: kind and the capsule's half-height over radius (shader.wgsl).
    shape: [f32; 4],
}

/// How a mesh's instances are drawn: the pipeline class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Class {
    /// Closed triangle mesh, back faces culled.
    Solid = 0,
    /// Triangle soup, both sides lit.
    TwoSided = 1,
    /// A shape intersected per pixel inside its bounding box.
    Analytic = 2,
}

/// The analytic shapes of shader.wgsl's `fs_shape`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Analytic {
    /// The unit sphere (an ellipsoid once scaled).
    Sphere,
    /// The cylinder of unit radius about y, |y| <= 1.
    Cylinder,
    /// The capsule of unit radius about y with this half-height (over its radius).
    Capsule(f32),
}

impl Analytic {
    fn shape(self) -> [f32; 4] {
        match self {
            Analytic::Sphere => [0.0; 4],
            Analytic::Cylinder => [1.0, 0.0, 0.0, 0.0],
            Analytic::Capsule(h) => [2.0, h, 0.0, 0.0],
        }
    }
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    num_indices: u32,
    class: Class,
    /// Index of the mesh whose buffers are drawn (itself, or the unit cube of a shape).
    geometry: u32,
    shape: [f32; 4],
}

/// A place for one mesh. A freed place is reused under the next generation, so that the id
/// of a removed mesh is refused instead of naming the next mesh put there.
struct Slot {
    generation: u32,
    mesh: Option<GpuMesh>,
}

/// A run of instances of one mesh in one frame.
#[derive(Clone, Copy)]
struct Draw {
    class: Class,
    /// Mesh whose buffers are drawn.
    geometry: u32,
    first: u32,
    count: u32,
}

/// The layered targets and staging buffer for up to `frames` frames.
struct Targets {
    frames: u32,
    colour: wgpu::Texture,
    /// One view per layer (frame).
    colour_layers: Vec<wgpu::TextureView>,
    depth_bits: wgpu::Texture,
    depth_bits_layers: Vec<wgpu::TextureView>,
    /// One z-buffer, cleared by each frame's pass.
    zbuffer_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    /// Bytes per padded row (both targets have 4 bytes per texel).
    row_bytes: u32,
    /// Offset of the depth part in `readback`.
    depth_offset: u64,
}

/// The device and everything reused between batches.
pub(crate) struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pub(crate) summary: AdapterSummary,
    pub(crate) capacity: u32,
    /// [solid, two-sided, analytic] x [opaque, ghost].
    pipelines: [[wgpu::RenderPipeline; 2]; 3],
    uniforms: wgpu::Buffer,
    uniform_stride: u64,
    bind_group: wgpu::BindGroup,
    instances: wgpu::Buffer,
    meshes: Vec<Slot>,
    /// Slots of removed meshes, reused first.
    free_slots: Vec<u32>,
    targets: Option<Targets>,
    errors: Arc<Mutex<Vec<String>>>,
    // Scratch reused across batches.
    uniform_bytes: Vec<u8>,
    instance_data: Vec<InstanceRaw>,
    draws: Vec<Draw>,
    /// Per frame: (start, ghost start, end) in `draws`.
    frame_draws: Vec<(usize, usize, usize)>,
    order: Vec<(Class, u32, u32)>,
    /// Resource creations made to fail (unit tests only; all false otherwise).
    faults: Faults,
}

/// Which resource creations produce an invalid resource: the unit tests' way to inject the
/// device errors (out of memory, lost allocations) that cannot be provoked on purpose.
#[derive(Clone, Copy, Debug, Default)]
struct Faults {
    targets: bool,
    instances: bool,
}

/// Unmaps the readback buffer when dropped: every exit of a batch after `map_async` (a failed
/// poll, an error logged by the submission, a failed mapping) leaves the buffer unmapped, so
/// the next batch can copy into it again.
struct Unmap<'a> {
    device: &'a wgpu::Device,
    buffer: &'a wgpu::Buffer,
}

impl Drop for Unmap<'_> {
    fn drop(&mut self) {
        // A map that failed leaves the buffer unmapped, and unmapping it again is a
        // validation error: caught here, so it is not reported against the next batch.
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.buffer.unmap();
        drop(scope.pop());
    }
}

/// The error of an instance whose mesh is not on the device (never added, or removed).
pub(crate) fn unknown_mesh(id: MeshId) -> OrigamiError {
    OrigamiError::invalid(format!("unknown mesh {id:?} (never added, or removed)"))
}

fn device_error(what: &str, e: impl std::fmt::Display) -> OrigamiError {
    OrigamiError::Env(format!("render device: {what}: {e}"))
}

impl Gpu {
    pub(crate) fn new(cfg: &RenderConfig) -> Result<Self> {
        let (_instance, adapter) = choose_adapter()?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("origami-render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| device_error(&format!("cannot open {}", info.name), e))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        {
            let log = errors.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut v) = log.lock() {
                    v.push(e.to_string());
                }
            }));
            let errors = Arc::downgrade(&errors);
            device.set_device_lost_callback(move |reason, msg| {
                if let Some(errors) = errors.upgrade()
                    && let Ok(mut v) = errors.lock()
                {
                    v.push(format!("device lost ({reason:?}): {msg}"));
                }
            });
        }
        let max_dim = limits.max_texture_dimension_2d;
        if cfg.width > max_dim || cfg.height > max_dim {
            return Err(OrigamiError::invalid(format!(
                "render size {} x {} exceeds the adapter's texture limit {max_dim}",
                cfg.width, cfg.height
            )));
        }
        // Colour and depth of every frame share one staging buffer.
        let frame_bytes = 2
            * (4 * cfg.width as u64).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64
            * cfg.height as u64;
        let by_buffer = (limits.max_buffer_size / frame_bytes).min(u32::MAX as u64) as u32;
        let capacity = cfg
            .max_batch
            .min(limits.max_texture_array_layers)
            .min(by_buffer)
            .max(1);
        if info.device_type == wgpu::DeviceType::Cpu {
            keep_freed_memory();
        }

        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("origami-render shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let uniform_size = std::mem::size_of::<FrameUniform>() as u64;
        let align = limits.min_uniform_buffer_offset_alignment.max(1) as u64;
        let uniform_stride = uniform_size.div_ceil(align) * align;
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(uniform_size),
                },
                count: None,
            }],
        });
        let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame uniforms"),
            size: uniform_stride * capacity as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniforms,
                    offset: 0,
                    size: wgpu::BufferSize::new(uniform_size),
                }),
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("origami-render"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let make =
            |class: Class, ghost: bool| make_pipeline(&device, &layout, &shader, class, ghost);
        let pipelines = [Class::Solid, Class::TwoSided, Class::Analytic]
            .map(|c| [make(c, false), make(c, true)]);
        let instances = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("instances"),
            size: 64 * std::mem::size_of::<InstanceRaw>() as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let gpu = Self {
            device,
            queue,
            summary: summary(&info),
            capacity,
            pipelines,
            uniforms,
            uniform_stride,
            bind_group,
            instances,
            meshes: Vec::new(),
            free_slots: Vec::new(),
            targets: None,
            errors,
            uniform_bytes: Vec::new(),
            instance_data: Vec::new(),
            draws: Vec::new(),
            frame_draws: Vec::new(),
            order: Vec::new(),
            faults: Faults::default(),
        };
        gpu.check_errors("creating pipelines")?;
        Ok(gpu)
    }

    pub(crate) fn num_meshes(&self) -> usize {
        self.meshes.len() - self.free_slots.len()
    }

    /// Whether `id` names a mesh on the device (not one never added or removed).
    pub(crate) fn has_mesh(&self, id: MeshId) -> bool {
        self.mesh(id).is_some()
    }

    /// The mesh of `id`, None when it was never added or has been removed.
    fn mesh(&self, id: MeshId) -> Option<&GpuMesh> {
        self.meshes
            .get(id.slot as usize)
            .filter(|s| s.generation == id.generation)
            .and_then(|s| s.mesh.as_ref())
    }

    /// The slot the next mesh goes into.
    fn next_slot(&self) -> Result<u32> {
        match self.free_slots.last() {
            Some(&slot) => Ok(slot),
            None => u32::try_from(self.meshes.len())
                .map_err(|_| OrigamiError::invalid("too many meshes")),
        }
    }

    /// Puts `mesh` into [`Self::next_slot`].
    fn insert(&mut self, mesh: GpuMesh) -> MeshId {
        match self.free_slots.pop() {
            Some(slot) => {
                let s = &mut self.meshes[slot as usize];
                s.generation = s.generation.wrapping_add(1);
                s.mesh = Some(mesh);
                MeshId {
                    slot,
                    generation: s.generation,
                }
            }
            None => {
                self.meshes.push(Slot {
                    generation: 0,
                    mesh: Some(mesh),
                });
                MeshId {
                    slot: (self.meshes.len() - 1) as u32,
                    generation: 0,
                }
            }
        }
    }

    /// Frees a mesh's device buffers (wgpu keeps them until no submitted batch uses them).
    /// The caller keeps meshes whose buffers others draw (the analytic shapes' unit cube).
    pub(crate) fn remove_mesh(&mut self, id: MeshId) -> Result<()> {
        if self.mesh(id).is_none() {
            return Err(unknown_mesh(id));
        }
        self.meshes[id.slot as usize].mesh = None;
        self.free_slots.push(id.slot);
        Ok(())
    }

    /// Runs `make` (resource creation) inside error scopes and fails with the first error it
    /// caused: a resource that failed to be created is invalid, and a caller must not keep it
    /// (the uncaptured-error log would report it only after the resource was in use).
    fn scoped<T>(&self, what: &str, make: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let value = make();
        // Scopes pop in reverse order of their pushes; native futures are ready at once.
        let validation = block_on(validation.pop());
        let internal = block_on(internal.pop());
        let oom = block_on(oom.pop());
        match validation.or(internal).or(oom) {
            Some(e) => Err(device_error(what, e)),
            None => Ok(value),
        }
    }

    fn check_errors(&self, what: &str) -> Result<()> {
        let mut v = self
            .errors
            .lock()
            .map_err(|_| device_error(what, "error log poisoned"))?;
        if v.is_empty() {
            Ok(())
        } else {
            let msg = v.join("; ");
            v.clear();
            Err(device_error(what, msg))
        }
    }

    pub(crate) fn add_mesh(&mut self, mesh: &MeshData) -> Result<MeshId> {
        mesh.validate()?;
        let slot = self.next_slot()?;
        let vertices: Vec<Vertex> = mesh
            .positions
            .iter()
            .zip(&mesh.normals)
            .map(|(p, n)| Vertex {
                position: *p,
                normal: *n,
            })
            .collect();
        // Only a mesh whose buffers were created is kept: an invalid one would fail every
        // batch that draws it.
        let (vb, ib) = self.scoped("uploading a mesh", || {
            let vb = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("mesh vertices"),
                size: std::mem::size_of_val(vertices.as_slice()) as u64,
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.queue
                .write_buffer(&vb, 0, bytemuck::cast_slice(&vertices));
            // Index buffers must be a multiple of 4 bytes long: u32 indices always are.
            let ib = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("mesh indices"),
                size: 4 * mesh.indices.len() as u64,
                usage: wgpu::BufferUsages::INDEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.queue
                .write_buffer(&ib, 0, bytemuck::cast_slice(&mesh.indices));
            (vb, ib)
        })?;
        Ok(self.insert(GpuMesh {
            vertices: vb,
            indices: ib,
            num_indices: mesh.indices.len() as u32,
            class: if mesh.two_sided {
                Class::TwoSided
            } else {
                Class::Solid
            },
            geometry: slot,
            shape: [0.0; 4],
        }))
    }

    /// An analytic shape drawn through the bounding box `unit_cube` (a mesh of the cube
    /// [-1, 1]^3).
    pub(crate) fn add_shape(&mut self, unit_cube: MeshId, shape: Analytic) -> Result<MeshId> {
        self.next_slot()?;
        let cube = self
            .mesh(unit_cube)
            .ok_or_else(|| OrigamiError::invalid(format!("unknown unit cube {unit_cube:?}")))?;
        let m = GpuMesh {
            vertices: cube.vertices.clone(),
            indices: cube.indices.clone(),
            num_indices: cube.num_indices,
            class: Class::Analytic,
            geometry: unit_cube.slot,
            shape: shape.shape(),
        };
        Ok(self.insert(m))
    }

    /// Makes the targets hold `frames` frames. On failure no targets are kept (the old ones
    /// were too small and their memory may be what the new ones lacked), so the next batch
    /// tries afresh instead of drawing into invalid textures.
    fn ensure_targets(&mut self, cfg: &RenderConfig, frames: u32) -> Result<()> {
        if self.targets.as_ref().is_some_and(|t| t.frames >= frames) {
            return Ok(());
        }
        self.targets = None;
        let targets = self.scoped("creating the render targets", || {
            self.make_targets(cfg, frames)
        })?;
        self.targets = Some(targets);
        Ok(())
    }

    fn make_targets(&self, cfg: &RenderConfig, frames: u32) -> Targets {
        // Grow to the full capacity at once so that a second size never reallocates.
        let frames = self.capacity.max(frames);
        let size = wgpu::Extent3d {
            width: cfg.width,
            height: cfg.height,
            depth_or_array_layers: frames,
        };
        let texture = |label, format, usage, size| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let attach_copy = if self.faults.targets {
            // No usage at all: creation fails validation.
            wgpu::TextureUsages::empty()
        } else {
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC
        };
        let colour = texture("colour layers", COLOUR_FORMAT, attach_copy, size);
        let depth_bits = texture("depth layers", DEPTH_BITS_FORMAT, attach_copy, size);
        let zbuffer = texture(
            "z-buffer",
            ZBUFFER_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            wgpu::Extent3d {
                depth_or_array_layers: 1,
                ..size
            },
        );
        let layers = |t: &wgpu::Texture| -> Vec<wgpu::TextureView> {
            (0..frames)
                .map(|k| {
                    t.create_view(&wgpu::TextureViewDescriptor {
                        dimension: Some(wgpu::TextureViewDimension::D2),
                        base_array_layer: k,
                        array_layer_count: Some(1),
                        ..Default::default()
                    })
                })
                .collect()
        };
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let row_bytes = (4 * cfg.width).div_ceil(align) * align;
        let part = row_bytes as u64 * cfg.height as u64 * frames as u64;
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: 2 * part,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Targets {
            frames,
            colour_layers: layers(&colour),
            colour,
            depth_bits_layers: layers(&depth_bits),
            depth_bits,
            zbuffer_view: zbuffer.create_view(&Default::default()),
            readback,
            row_bytes,
            depth_offset: part,
        }
    }

    /// Fills the uniform bytes, the instance data and the draw list of a chunk.
    fn prepare(&mut self, cfg: &RenderConfig, specs: &[FrameSpec<'_>]) -> Result<()> {
        self.uniform_bytes.clear();
        self.uniform_bytes
            .resize(self.uniform_stride as usize * specs.len(), 0);
        self.instance_data.clear();
        self.draws.clear();
        self.frame_draws.clear();
        let l = Vec3::from(cfg.light_dir_camera).normalize();
        for (k, spec) in specs.iter().enumerate() {
            let u = FrameUniform {
                proj: projection(&spec.camera.intrinsics, cfg.near_m).to_cols_array_2d(),
                light: [l.x, l.y, l.z, 0.0],
                params: [cfg.ambient, cfg.diffuse, cfg.near_m, 0.0],
            };
            let at = k * self.uniform_stride as usize;
            self.uniform_bytes[at..at + std::mem::size_of::<FrameUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
            let camera_from_world = spec.camera.world_from_camera.inverse();
            let start = self.draws.len();
            let mut ghost_start = start;
            for (ghost, list) in [(false, spec.instances), (true, spec.ghosts)] {
                if ghost {
                    ghost_start = self.draws.len();
                }
                let alpha = if ghost { cfg.ghost_alpha } else { 1.0 };
                // Sorted by pipeline and drawn buffers (then input order) so that each mesh,
                // and all analytic shapes together, are one instanced draw.
                self.order.clear();
                for (i, inst) in list.iter().enumerate() {
                    let m = self
                        .mesh(inst.mesh)
                        .ok_or_else(|| unknown_mesh(inst.mesh))?;
                    self.order.push((m.class, m.geometry, i as u32));
                }
                self.order.sort_unstable();
                for &(class, geometry, i) in &self.order {
                    let inst = &list[i as usize];
                    let shape = self
                        .mesh(inst.mesh)
                        .ok_or_else(|| unknown_mesh(inst.mesh))?
                        .shape;
                    let s = Vec3::from(inst.scale);
                    let m =
                        (camera_from_world * inst.world_from_mesh).to_mat4() * Mat4::from_scale(s);
                    let ns = Vec3::ONE / (s * s);
                    let c = inst.colour.map(|v| v.clamp(0.0, 1.0));
                    let first = self.instance_data.len() as u32;
                    self.instance_data.push(InstanceRaw {
                        camera_from_mesh: m.to_cols_array_2d(),
                        colour: [c[0], c[1], c[2], alpha],
                        normal_scale: [ns.x, ns.y, ns.z, 0.0],
                        shape,
                    });
                    // Only a draw of this frame's current section (opaque or ghost) can grow.
                    let section_open = self.draws.len() > ghost_start;
                    match self.draws.last_mut() {
                        Some(d)
                            if section_open
                                && (d.class, d.geometry) == (class, geometry)
                                && d.first + d.count == first =>
                        {
                            d.count += 1
                        }
                        _ => self.draws.push(Draw {
                            class,
                            geometry,
                            first,
                            count: 1,
                        }),
                    }
                }
            }
            self.frame_draws
                .push((start, ghost_start, self.draws.len()));
        }
        Ok(())
    }

    pub(crate) fn render_chunk(
        &mut self,
        cfg: &RenderConfig,
        specs: &[FrameSpec<'_>],
        out: &mut [RgbdFrame],
    ) -> Result<()> {
        let n = specs.len() as u32;
        self.ensure_targets(cfg, n)?;
        self.prepare(cfg, specs)?;
        self.queue
            .write_buffer(&self.uniforms, 0, &self.uniform_bytes);
        let inst_bytes: &[u8] = bytemuck::cast_slice(&self.instance_data);
        if inst_bytes.len() as u64 > self.instances.size() {
            let usage = if self.faults.instances {
                // Vertex use of a mappable buffer needs a feature the device lacks: invalid.
                wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::MAP_READ
            } else {
                wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST
            };
            // Swapped in only once created: on failure the old (valid, smaller) buffer stays
            // and the next batch tries to grow it again.
            self.instances = self.scoped("growing the instance buffer", || {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("instances"),
                    size: (inst_bytes.len() as u64).next_power_of_two(),
                    usage,
                    mapped_at_creation: false,
                })
            })?;
        }
        if !inst_bytes.is_empty() {
            self.queue.write_buffer(&self.instances, 0, inst_bytes);
        }
        let Some(t) = self.targets.as_ref() else {
            return Err(device_error("rendering", "no render targets"));
        };
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("origami-render batch"),
            });
        let bg = cfg.background;
        let clear = wgpu::Color {
            r: bg[0] as f64,
            g: bg[1] as f64,
            b: bg[2] as f64,
            a: 1.0,
        };
        for (k, &(start, ghost_start, end)) in self.frame_draws.iter().enumerate() {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("frame"),
                color_attachments: &[
                    Some(wgpu::RenderPassColorAttachment {
                        view: &t.colour_layers[k],
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(clear),
                            store: wgpu::StoreOp::Store,
                        },
                    }),
                    Some(wgpu::RenderPassColorAttachment {
                        view: &t.depth_bits_layers[k],
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                            store: wgpu::StoreOp::Store,
                        },
                    }),
                ],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &t.zbuffer_view,
                    // Reverse-Z: 0 is infinitely far.
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(0.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_vertex_buffer(1, self.instances.slice(..));
            pass.set_bind_group(
                0,
                &self.bind_group,
                &[(k as u64 * self.uniform_stride) as u32],
            );
            let mut current: Option<(Class, bool)> = None;
            for (di, d) in self.draws[start..end].iter().enumerate() {
                let Some(mesh) = self.meshes[d.geometry as usize].mesh.as_ref() else {
                    return Err(device_error("rendering", "a drawn mesh was removed"));
                };
                let ghost = start + di >= ghost_start;
                let key = (d.class, ghost);
                if current != Some(key) {
                    pass.set_pipeline(&self.pipelines[d.class as usize][ghost as usize]);
                    current = Some(key);
                }
                pass.set_vertex_buffer(0, mesh.vertices.slice(..));
                pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..mesh.num_indices, 0, d.first..d.first + d.count);
            }
        }
        let rows = cfg.height * n;
        let extent = wgpu::Extent3d {
            width: cfg.width,
            height: cfg.height,
            depth_or_array_layers: n,
        };
        for (texture, offset) in [(&t.colour, 0), (&t.depth_bits, t.depth_offset)] {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &t.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset,
                        bytes_per_row: Some(t.row_bytes),
                        rows_per_image: Some(cfg.height),
                    },
                },
                extent,
            );
        }
        self.queue.submit(Some(encoder.finish()));
        let part = t.row_bytes as u64 * rows as u64;
        let colour_range = 0..part;
        let depth_range = t.depth_offset..t.depth_offset + part;
        let (tx, rx) = mpsc::channel();
        let slice = t.readback.slice(..t.depth_offset + part);
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        let _unmap = Unmap {
            device: &self.device,
            buffer: &t.readback,
        };
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| device_error("waiting for the frames", e))?;
        self.check_errors("rendering")?;
        rx.try_recv()
            .map_err(|_| device_error("reading back", "the map callback never ran"))?
            .map_err(|e| device_error("reading back", e))?;
        {
            let colour = t
                .readback
                .get_mapped_range(colour_range)
                .map_err(|e| device_error("mapping colour", e))?;
            let depth = t
                .readback
                .get_mapped_range(depth_range)
                .map_err(|e| device_error("mapping depth", e))?;
            let (colour, depth): (&[u8], &[u8]) = (&colour, &depth);
            let part = t.row_bytes as usize * cfg.height as usize;
            let unpack = |(k, f): (usize, &mut RgbdFrame)| {
                let at = k * part..(k + 1) * part;
                unpack_frame(
                    cfg,
                    t.row_bytes as usize,
                    &colour[at.clone()],
                    &depth[at],
                    f,
                )
            };
            // Frames unpack independently; the driver's threads are idle meanwhile.
            if out.len() > 1 {
                use rayon::prelude::*;
                out.par_iter_mut().enumerate().for_each(unpack);
            } else {
                out.iter_mut().enumerate().for_each(unpack);
            }
        }
        // `_unmap` unmaps here, after the mapped views above were dropped.
        Ok(())
    }
}

/// One frame out of its padded rows of RGBA8 and f32-bit texels.
fn unpack_frame(cfg: &RenderConfig, row: usize, colour: &[u8], depth: &[u8], f: &mut RgbdFrame) {
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    f.width = cfg.width;
    f.height = cfg.height;
    f.rgb.resize(3 * w * h, 0);
    f.depth_m.resize(w * h, 0.0);
    f.depth_mm.resize(w * h, 0);
    for y in 0..h {
        let c = &colour[y * row..y * row + 4 * w];
        let rgb = &mut f.rgb[3 * w * y..3 * w * (y + 1)];
        // Four bytes per pixel written 3 apart, each overwriting the previous pixel's alpha
        // byte: one load and one store per pixel; the row's last pixel gets its 3 bytes.
        for x in 0..w - 1 {
            rgb[3 * x..3 * x + 4].copy_from_slice(&c[4 * x..4 * x + 4]);
        }
        rgb[3 * (w - 1)..].copy_from_slice(&c[4 * (w - 1)..4 * (w - 1) + 3]);
        let z = &depth[y * row..y * row + 4 * w];
        let zm = &mut f.depth_m[w * y..w * (y + 1)];
        for (m, s) in zm.iter_mut().zip(z.chunks_exact(4)) {
            *m = f32::from_bits(u32::from_le_bytes([s[0], s[1], s[2], s[3]]));
        }
    }
    for (mm, m) in f.depth_mm.iter_mut().zip(&f.depth_m) {
        *mm = depth_to_mm(*m);
    }
}

/// RealSense-style 16-bit millimetres: rounded (half away from zero), saturating, 0 for no
/// surface (and NaN). For x >= 0.5, truncating x + 0.5 equals `x.round()` in f32 (the sum
/// rounds only where no integer lies within half an ulp), and below 0.5 both are 0; unlike
/// `f32::round` on x86-64's baseline it needs no libm call, so the loop vectorises.
#[inline]
fn depth_to_mm(z_m: f32) -> u16 {
    let x = z_m * 1000.0;
    if x >= 0.5 { (x + 0.5) as u16 } else { 0 }
}

/// lavapipe's command thread allocates and frees a few MB of vertex and bin memory per
/// submission in a malloc arena of its own, and glibc gave the arena's top back to the kernel
/// at each free and took the page faults again: a quarter of the CPU time at 84 x 84. A trim
/// threshold of 256 MiB (and a fixed mmap threshold, which setting it would otherwise reset
/// to 128 KiB) keeps that memory in the process. Process-wide, set once, only for software
/// adapters.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only changes allocator parameters; it is thread-safe in glibc.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
                libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
            }
        });
    }
}

/// clip_from_camera for an OpenCV pinhole camera, exact at pixel centres: pixel (u, v) =
/// (column, row) covers window coordinates [u, u+1) x [v, v+1), so its centre u + 0.5 must
/// map from fx x/z + cx + 0.5; NDC y points up while image rows go down. Depth is reverse-Z
/// with an infinite far plane (ndc z = near / z), kept only for the z-test.
pub(crate) fn projection(k: &Intrinsics, near_m: f32) -> Mat4 {
    let (w, h) = (k.width as f64, k.height as f64);
    let a = (2.0 * k.fx / w) as f32;
    let b = (2.0 * k.fy / h) as f32;
    let c = (2.0 * (k.cx + 0.5) / w - 1.0) as f32;
    let d = (1.0 - 2.0 * (k.cy + 0.5) / h) as f32;
    Mat4::from_cols(
        [a, 0.0, 0.0, 0.0].into(),
        [0.0, -b, 0.0, 0.0].into(),
        [c, d, 0.0, 1.0].into(),
        [0.0, 0.0, near_m, 0.0].into(),
    )
}

fn make_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    shader: &wgpu::ShaderModule,
    class: Class,
    ghost: bool,
) -> wgpu::RenderPipeline {
    let vertex_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
    let instance_attrs = wgpu::vertex_attr_array![
        2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4,
        6 => Float32x4, 7 => Float32x4, 8 => Float32x4
    ];
    let buffers = [
        Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &vertex_attrs,
        }),
        Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<InstanceRaw>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &instance_attrs,
        }),
    ];
    let targets = [
        Some(wgpu::ColorTargetState {
            format: COLOUR_FORMAT,
            blend: ghost.then_some(wgpu::BlendState::ALPHA_BLENDING),
            write_mask: wgpu::ColorWrites::ALL,
        }),
        Some(wgpu::ColorTargetState {
            format: DEPTH_BITS_FORMAT,
            blend: None,
            // Ghosts are not seen by the depth camera.
            write_mask: if ghost {
                wgpu::ColorWrites::empty()
            } else {
                wgpu::ColorWrites::ALL
            },
        }),
    ];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("origami-render pipeline"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some(if class == Class::Analytic {
                "vs_shape"
            } else {
                "vs_main"
            }),
            compilation_options: Default::default(),
            buffers: &buffers,
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: match class {
                Class::Solid => Some(wgpu::Face::Back),
                Class::TwoSided => None,
                // The box's far faces: they cover the shape even with the camera inside the box.
                Class::Analytic => Some(wgpu::Face::Front),
            },
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: ZBUFFER_FORMAT,
            depth_write_enabled: Some(!ghost),
            depth_compare: Some(wgpu::CompareFunction::Greater),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some(if class == Class::Analytic {
                "fs_shape"
            } else {
                "fs_main"
            }),
            compilation_options: Default::default(),
            targets: &targets,
        }),
        multiview_mask: None,
        cache: None,
    })
}

#[cfg(test)]
mod tests {
    use super::super::{Camera, Instance, Pose, is_no_adapter};
    use super::*;

    /// A device, or None (the test returns) where there is no adapter and
    /// ORIGAMI_REQUIRE_GPU is unset.
    fn gpu(cfg: &RenderConfig) -> Option<Gpu> {
        match Gpu::new(cfg) {
            Ok(g) => Some(g),
            Err(e) if is_no_adapter(&e) && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none() => {
                eprintln!("skipping the device test: {e}");
                None
            }
            Err(e) => panic!("cannot open the render device: {e}"),
        }
    }

    #[test]
    fn a_removed_meshs_slot_is_reused_under_a_new_generation() {
        let cfg = RenderConfig::new(16, 16);
        let Some(mut g) = gpu(&cfg) else {
            return;
        };
        let cube = MeshData::cuboid([1.0; 3]).unwrap();
        let a = g.add_mesh(&cube).unwrap();
        let n = g.num_meshes();
        g.remove_mesh(a).unwrap();
        assert!(!g.has_mesh(a) && g.num_meshes() == n - 1);
        assert!(g.remove_mesh(a).is_err());
        let b = g.add_mesh(&cube).unwrap();
        assert_eq!((b.slot, b.generation), (a.slot, a.generation + 1));
        assert!(g.has_mesh(b) && !g.has_mesh(a));
        // An analytic shape takes the next free slot too.
        g.remove_mesh(b).unwrap();
        let s = g.add_shape(b, Analytic::Sphere);
        assert!(s.is_err(), "a shape through a removed cube");
        let c = g.add_mesh(&cube).unwrap();
        let s = g.add_shape(c, Analytic::Sphere).unwrap();
        assert_eq!(c.slot, a.slot);
        assert_eq!(s.slot as usize, g.meshes.len() - 1);
    }

    /// `n` cubes in a row in front of a camera at the origin looking along +z.
    fn scene(g: &mut Gpu, cfg: &RenderConfig, n: usize) -> (Camera, Vec<Instance>) {
        let cube = g.add_mesh(&MeshData::cuboid([1.0; 3]).unwrap()).unwrap();
        let k = Intrinsics {
            width: cfg.width,
            height: cfg.height,
            fx: 30.0,
            fy: 30.0,
            cx: (cfg.width as f64 - 1.0) / 2.0,
            cy: (cfg.height as f64 - 1.0) / 2.0,
            depth_scale: 0.001,
        };
        let instances = (0..n)
            .map(|i| Instance {
                mesh: cube,
                world_from_mesh: Pose::from_translation(Vec3::new(
                    (i as f32 / n as f32 - 0.5) * 0.8,
                    0.0,
                    0.6 + 0.001 * i as f32,
                )),
                // Side by side, touching: every cube covers pixels.
                scale: [0.4 / n as f32, 0.1, 0.01],
                colour: [0.8, 0.5, 0.2],
            })
            .collect();
        let camera = Camera {
            intrinsics: k,
            world_from_camera: Pose::IDENTITY,
        };
        (camera, instances)
    }

    fn draw(
        g: &mut Gpu,
        cfg: &RenderConfig,
        camera: Camera,
        inst: &[Instance],
    ) -> Result<RgbdFrame> {
        let spec = FrameSpec {
            camera,
            instances: inst,
            ghosts: &[],
        };
        let mut out = vec![RgbdFrame::default()];
        g.render_chunk(cfg, &[spec], &mut out)?;
        Ok(out.pop().unwrap())
    }

    /// An error reported by a submission after its readback was mapped fails that batch
    /// only: the buffer is unmapped again, so the next batch copies into it as before.
    #[test]
    fn a_batch_failing_after_its_readback_was_mapped_leaves_the_device_usable() {
        let cfg = RenderConfig::new(32, 24);
        let Some(mut g) = gpu(&cfg) else {
            return;
        };
        let (camera, inst) = scene(&mut g, &cfg, 4);
        let good = draw(&mut g, &cfg, camera, &inst).unwrap();
        assert!(good.depth_m.iter().filter(|&&z| z > 0.0).count() > 100);
        // What the uncaptured-error handler does when the device reports an error.
        g.errors
            .lock()
            .unwrap()
            .push("injected device error".into());
        let e = draw(&mut g, &cfg, camera, &inst).unwrap_err().to_string();
        assert!(e.contains("injected device error"), "{e}");
        for _ in 0..2 {
            assert_eq!(draw(&mut g, &cfg, camera, &inst).unwrap(), good);
        }
    }

    /// Render targets whose creation failed are not kept: the next batch makes them afresh.
    #[test]
    fn failed_target_creation_is_retried_by_the_next_batch() {
        let cfg = RenderConfig::new(32, 24);
        let (Some(mut g), Some(mut reference)) = (gpu(&cfg), gpu(&cfg)) else {
            return;
        };
        let (camera, inst) = scene(&mut g, &cfg, 4);
        let _ = scene(&mut reference, &cfg, 4);
        let want = draw(&mut reference, &cfg, camera, &inst).unwrap();
        assert!(want.depth_m.iter().filter(|&&z| z > 0.0).count() > 100);
        g.faults.targets = true;
        let e = draw(&mut g, &cfg, camera, &inst).unwrap_err().to_string();
        assert!(e.contains("render targets"), "{e}");
        g.faults.targets = false;
        assert_eq!(draw(&mut g, &cfg, camera, &inst).unwrap(), want);
    }

    /// An instance buffer whose growth failed is not swapped in: the old one stays and the
    /// next batch grows it again.
    #[test]
    fn failed_instance_buffer_growth_is_retried_by_the_next_batch() {
        let cfg = RenderConfig::new(32, 24);
        let (Some(mut g), Some(mut reference)) = (gpu(&cfg), gpu(&cfg)) else {
            return;
        };
        // More instances than the first buffer holds (64).
        let (camera, inst) = scene(&mut g, &cfg, 100);
        let _ = scene(&mut reference, &cfg, 100);
        let want = draw(&mut reference, &cfg, camera, &inst).unwrap();
        assert!(want.depth_m.iter().filter(|&&z| z > 0.0).count() > 100);
        // A frame that fits the first buffer draws, with and without the fault.
        g.faults.instances = true;
        let few = draw(&mut g, &cfg, camera, &inst[..10]).unwrap();
        let e = draw(&mut g, &cfg, camera, &inst).unwrap_err().to_string();
        assert!(e.contains("instance buffer"), "{e}");
        g.faults.instances = false;
        assert_eq!(draw(&mut g, &cfg, camera, &inst).unwrap(), want);
        assert_eq!(draw(&mut g, &cfg, camera, &inst[..10]).unwrap(), few);
    }

    /// The projection sends a camera point to the window position of its pinhole pixel
    /// centre (independent check against `Intrinsics::project`).
    #[test]
    fn projection_matches_the_pinhole_model_at_pixel_centres() {
        let k = Intrinsics {
            width: 84,
            height: 60,
            fx: 70.0,
            fy: 65.0,
            cx: 40.2,
            cy: 31.7,
            depth_scale: 0.001,
        };
        let p = projection(&k, 0.05);
        for cam in [[0.1f64, -0.05, 0.7], [-0.2, 0.3, 1.9], [0.0, 0.0, 0.05]] {
            let clip =
                p * rapier3d::glamx::Vec4::new(cam[0] as f32, cam[1] as f32, cam[2] as f32, 1.0);
            let ndc = clip / clip.w;
            let xw = (ndc.x as f64 + 1.0) / 2.0 * k.width as f64;
            let yw = (1.0 - ndc.y as f64) / 2.0 * k.height as f64;
            let uv = k.project(cam).unwrap();
            assert!((xw - (uv[0] + 0.5)).abs() < 1e-4, "{xw} vs {uv:?}");
            assert!((yw - (uv[1] + 0.5)).abs() < 1e-4, "{yw} vs {uv:?}");
            assert!((ndc.z as f64 - 0.05 / cam[2]).abs() < 1e-6);
        }
    }

    #[test]
    fn millimetres_round_saturate_and_keep_zero_for_no_surface() {
        // Against f32::round on ties, near-ties either side of every binade, and a sweep.
        let mut xs: Vec<f32> = vec![0.49999997, 0.5, 0.50000006, 1.5, 2.5, 1023.5, 65534.5];
        for k in -2..17 {
            let p = 2f32.powi(k);
            for x in [p - 0.5, p + 0.5, p] {
                xs.extend([x.next_down(), x, x.next_up()]);
            }
        }
        xs.extend((0..200_000).map(|i| i as f32 * 0.3377));
        // As metres whose millimetre value lands on and beside each of those.
        for x in xs {
            let z0 = x / 1000.0;
            for z in [z0.next_down(), z0, z0.next_up()] {
                let want = if z > 0.0 {
                    (z * 1000.0).round().min(65535.0) as u16
                } else {
                    0
                };
                assert_eq!(depth_to_mm(z), want, "z = {z}");
            }
        }
        assert_eq!(depth_to_mm(f32::NAN), 0);
        assert_eq!(depth_to_mm(-0.2), 0);
        assert_eq!(depth_to_mm(0.0), 0);
        assert_eq!(depth_to_mm(0.6004), 600);
        assert_eq!(depth_to_mm(0.6006), 601);
        assert_eq!(depth_to_mm(100.0), 65535);
    }
}
