//! Renderer figures: `"render_fps"`, RGB-D frames per second rendered and read back, one
//! frame per submission ("84", "256") and 16 frames per submission ("84_batch16",
//! "256_batch16"), on the adapter that `machine.adapter` names.
//!
//! The scene is origami-sim's ruler scene (table, SO-101 arm, folding ruler), every collider
//! drawn through `ColliderDrawer`; each frame of a batch has its own camera.

use super::{PerfOptions, Report, Section};
use origami_core::camera::Intrinsics;
use origami_core::env::Env;
use origami_sim::render::{
    Camera, ColliderDrawer, FrameSpec, Instance, Pose, RenderConfig, Renderer, RgbdFrame,
};
use origami_sim::{EnvConfig, ObsMode, Scene, SimEnv, Task};
use rapier3d::glamx::{Mat3, Quat, Vec3};
use serde_json::{Map, json};
use std::time::Instant;

/// Rendering throughput.
pub struct Render;

/// The real ruler scene of origami-sim (table, SO-101 arm at home, the folding ruler at an
/// episode's start), seed 0.
fn ruler_scene() -> Result<SimEnv, String> {
    let mut env =
        SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt).map_err(|e| e.to_string())?;
    env.reset(Some(0)).map_err(|e| e.to_string())?;
    Ok(env)
}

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

/// Frames per second at one size and batch size, median-free: total frames over total time
/// after a warm-up (the figure a training loop sees).
fn fps(size: u32, batch: usize, frames: usize) -> Result<(f64, String, usize), String> {
    let mut cfg = RenderConfig::new(size, size);
    cfg.max_batch = batch as u32;
    let mut r = Renderer::new(cfg).map_err(|e| e.to_string())?;
    let env = ruler_scene()?;
    let scene: &Scene = env.scene().ok_or("ruler env has no scene after reset")?;
    let mut inst: Vec<Instance> = Vec::new();
    ColliderDrawer::new()
        .instances(
            &mut r,
            &scene.world().colliders,
            |h, _| scene.body_of_collider(h).map(|_| [0.7, 0.6, 0.4]),
            &mut inst,
        )
        .map_err(|e| e.to_string())?;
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
        r.render_batch_into(&specs, &mut out)
            .map_err(|e| e.to_string())?;
    }
    let rounds = frames.div_ceil(batch).max(1);
    let t0 = Instant::now();
    for _ in 0..rounds {
        r.render_batch_into(std::hint::black_box(&specs), &mut out)
            .map_err(|e| e.to_string())?;
    }
    let dt = t0.elapsed().as_secs_f64();
    Ok((
        (rounds * batch) as f64 / dt,
        r.adapter().name.clone(),
        inst.len(),
    ))
}

impl Section for Render {
    fn name(&self) -> &'static str {
        "render"
    }

    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let frames = if opts.quick { 64 } else { 4000 };
        let mut map = Map::new();
        let mut adapter = String::new();
        for (key, size, batch) in [
            ("84", 84, 1),
            ("256", 256, 1),
            ("84_batch16", 84, 16),
            ("256_batch16", 256, 16),
        ] {
            let n = if size == 256 { frames / 2 } else { frames };
            let (f, name, objects) = fps(size, batch, n)?;
            adapter = name;
            map.insert(key.to_owned(), json!(f));
            report.row(
                "render",
                format!("RGB-D {size}x{size}, {batch} per submission ({objects} objects)"),
                format!("{f:.0} frames/s"),
            );
        }
        report.set("render_fps", serde_json::Value::Object(map));
        report.row("render", "adapter", adapter);
        Ok(())
    }
}
