//! The renderer's throughput on the ruler scene (table, SO-101 at home, folding ruler), the
//! one measurement behind `perf`'s `render_fps` and the `render_bench` example.

use super::{Camera, ColliderDrawer, FrameSpec, Instance, Pose, RenderConfig, Renderer, RgbdFrame};
use crate::{EnvConfig, ObsMode, SimEnv, Task};
use origami_core::camera::Intrinsics;
use origami_core::env::Env;
use origami_core::{OrigamiError, Result};
use rapier3d::glamx::{Mat3, Quat, Vec3};
use std::path::Path;
use std::time::Instant;

/// What one configuration measured.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchFigures {
    /// RGB-D frames rendered and read back per second (after a warm-up).
    pub fps: f64,
    /// CPU time of the whole process (all threads, the driver's included) per frame, us.
    pub cpu_us_per_frame: f64,
    /// The adapter's name.
    pub adapter: String,
    /// Colliders drawn per frame.
    pub instances: usize,
}

fn look_at(eye: Vec3, target: Vec3) -> Pose {
    let z = (target - eye).normalize();
    let x = z.cross(Vec3::Z).normalize();
    Pose::from_parts(eye, Quat::from_mat3(&Mat3::from_cols(x, z.cross(x), z)))
}

/// The scene camera's 256 x 256 intrinsics scaled to `size` x `size`.
fn intrinsics(size: u32) -> Intrinsics {
    let mut k = Intrinsics::default_256();
    let s = f64::from(size) / 256.0;
    k.width = size;
    k.height = size;
    k.fx *= s;
    k.fy *= s;
    k.cx = (f64::from(size) - 1.0) / 2.0;
    k.cy = k.cx;
    k
}

/// CPU time of the whole process (all threads), s.
fn cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct it is given; all-zero is a valid rusage.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + 1e-6 * v.tv_usec as f64;
    t(u.ru_utime) + t(u.ru_stime)
}

/// Renders the ruler scene at `size` x `size`, `batch` frames per submission (each with its
/// own camera), about `frames` frames after 3 warm-up submissions; `png_dir` also receives the
/// first frame of the configuration as PNGs.
pub fn ruler_scene_fps(
    size: u32,
    batch: usize,
    frames: usize,
    png_dir: Option<&Path>,
) -> Result<BenchFigures> {
    let mut cfg = RenderConfig::new(size, size);
    cfg.max_batch = batch as u32;
    let mut r = Renderer::new(cfg)?;
    let mut env = SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt)?;
    env.reset(Some(0))?;
    let scene = env
        .scene()
        .ok_or_else(|| OrigamiError::Env("ruler env has no scene after reset".into()))?;
    let mut inst: Vec<Instance> = Vec::new();
    ColliderDrawer::new().instances(
        &mut r,
        &scene.world().colliders,
        |h, _| scene.body_of_collider(h).map(|_| [0.7, 0.6, 0.4]),
        &mut inst,
    )?;
    let specs: Vec<FrameSpec> = (0..batch)
        .map(|i| {
            let a = -1.2 + 0.05 * i as f32;
            FrameSpec {
                camera: Camera {
                    intrinsics: intrinsics(size),
                    world_from_camera: look_at(
                        Vec3::new(0.22 + 0.6 * a.cos(), 0.6 * a.sin(), 0.45),
                        Vec3::new(0.22, 0.0, 0.02),
                    ),
                },
                instances: &inst,
                ghosts: &[],
            }
        })
        .collect();
    let mut out: Vec<RgbdFrame> = Vec::new();
    for _ in 0..3 {
        r.render_batch_into(&specs, &mut out)?;
    }
    if let Some(dir) = png_dir {
        super::save_rgbd_pngs(&out[0], dir, &format!("{size}_{batch}"))?;
    }
    let rounds = frames.div_ceil(batch).max(1);
    let t0 = Instant::now();
    let c0 = cpu_s();
    for _ in 0..rounds {
        r.render_batch_into(std::hint::black_box(&specs), &mut out)?;
    }
    let n = (rounds * batch) as f64;
    Ok(BenchFigures {
        fps: n / t0.elapsed().as_secs_f64(),
        cpu_us_per_frame: 1e6 * (cpu_s() - c0) / n,
        adapter: r.adapter().name.clone(),
        instances: inst.len(),
    })
}
