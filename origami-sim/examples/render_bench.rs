//! Render throughput on the ruler scene (table, SO-101 at home, folding ruler), as `perf`'s
//! render section measures it, for comparing renderer builds side by side on a busy machine:
//! `cargo run --release -p origami-sim --example render_bench -- [ROUNDS_SCALE]`.
//! `RENDER_BENCH_PNG=DIR` also saves each configuration's first frame there.
//! Prints one JSON line: [frames/s, CPU microseconds per frame (all threads)] for "84", "256", "84_batch16", "256_batch16".

use origami_core::camera::Intrinsics;
use origami_core::env::Env;
use origami_sim::render::{
    Camera, ColliderDrawer, FrameSpec, Instance, Pose, RenderConfig, Renderer, RgbdFrame,
};
use origami_sim::{EnvConfig, ObsMode, SimEnv, Task};
use rapier3d::glamx::{Mat3, Quat, Vec3};
use std::time::Instant;

fn look_at(eye: Vec3, target: Vec3) -> Pose {
    let z = (target - eye).normalize();
    let x = z.cross(Vec3::Z).normalize();
    Pose::from_parts(eye, Quat::from_mat3(&Mat3::from_cols(x, z.cross(x), z)))
}

fn intrinsics(size: u32) -> Intrinsics {
    let mut k = Intrinsics::default_256();
    let s = size as f64 / 256.0;
    k.width = size;
    k.height = size;
    k.fx *= s;
    k.fy *= s;
    k.cx = (size as f64 - 1.0) / 2.0;
    k.cy = k.cx;
    k
}

/// CPU time of the whole process (all threads, the driver's included), seconds.
fn cpu_s() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + 1e-6 * v.tv_usec as f64;
    t(u.ru_utime) + t(u.ru_stime)
}

/// Frames per second and CPU microseconds per frame.
fn fps(size: u32, batch: usize, frames: usize) -> (f64, f64) {
    let mut cfg = RenderConfig::new(size, size);
    cfg.max_batch = batch as u32;
    let mut r = Renderer::new(cfg).expect("renderer");
    let mut env = SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt).expect("env");
    env.reset(Some(0)).expect("reset");
    let scene = env.scene().expect("scene");
    let mut inst: Vec<Instance> = Vec::new();
    ColliderDrawer::new()
        .instances(
            &mut r,
            &scene.world().colliders,
            |h, _| scene.body_of_collider(h).map(|_| [0.7, 0.6, 0.4]),
            &mut inst,
        )
        .expect("instances");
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
        r.render_batch_into(&specs, &mut out).expect("render");
    }
    if let Some(dir) = std::env::var_os("RENDER_BENCH_PNG") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).expect("png dir");
        origami_sim::render::save_rgbd_pngs(&out[0], &dir, &format!("{size}_{batch}"))
            .expect("png");
    }
    let rounds = frames.div_ceil(batch).max(1);
    let t0 = Instant::now();
    let c0 = cpu_s();
    for _ in 0..rounds {
        r.render_batch_into(std::hint::black_box(&specs), &mut out)
            .expect("render");
    }
    let n = (rounds * batch) as f64;
    (n / t0.elapsed().as_secs_f64(), 1e6 * (cpu_s() - c0) / n)
}

fn main() {
    let scale: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let only = std::env::args().nth(2);
    let mut parts = Vec::new();
    for (key, size, batch, frames) in [
        ("84", 84, 1, 2000),
        ("256", 256, 1, 1000),
        ("84_batch16", 84, 16, 4000),
        ("256_batch16", 256, 16, 1000),
    ] {
        if only.as_deref().is_some_and(|o| o != key) {
            continue;
        }
        let (f, cpu) = fps(size, batch, (frames as f64 * scale) as usize);
        parts.push(format!("\"{key}\": [{f:.0}, {cpu:.0}]"));
    }
    println!("{{{}}}", parts.join(", "));
}
