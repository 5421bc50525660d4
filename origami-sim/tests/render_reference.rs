//! The ruler scene with the arm, 128 x 128 from the scene camera, against a reference frame
//! rendered by lavapipe and shipped in `tests/data/`: whatever adapter runs the test (a GPU
//! or lavapipe) must give the stated tolerance, colours off by at most 2/255 on
//! average and depth by at most 1 mm at pixels away from edges. On a GPU machine
//! `ORIGAMI_REQUIRE_GPU=1 cargo test --release -p origami-sim --test render_reference` is the
//! lavapipe-vs-GPU check.
//!
//! The reference was written on lavapipe ("llvmpipe (LLVM 15.0.6, 256 bits)", Debian's
//! `mesa-vulkan-drivers`) with `ORIGAMI_WRITE_RENDER_REFERENCE=1` and the same command; a
//! change to the scene (the ruler, the arm, the camera) or to the shading rewrites it that
//! way, on lavapipe, and says so in its commit.
//!
//! Without any graphics adapter the test prints why and returns, unless ORIGAMI_REQUIRE_GPU
//! is set (scripts/test.sh sets it where lavapipe is installed).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use origami_core::image::RgbImage;
use origami_sim::env::home_q;
use origami_sim::env::task::fixed_root_pose;
use origami_sim::pixels::SceneRenderer;
use origami_sim::render::is_no_adapter;
use origami_sim::{EnvConfig, Scene, Task};
use std::path::{Path, PathBuf};

const SIZE: u32 = 128;

/// Appended to every failure: the other reason than the adapter that a frame can differ.
const CHANGED: &str = "; if the scene or the shading changed on purpose, rewrite the \
    reference on lavapipe with ORIGAMI_WRITE_RENDER_REFERENCE=1 (see tests/render_reference.rs)";

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The ruler at its fixed root pose with both hinges bent, the arm at home: every kind of
/// surface of the task scene in view (table, links, the arm's meshes).
fn scene() -> Scene {
    let task = Task::Ruler;
    let [x, y, yaw] = fixed_root_pose(task);
    let root = Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    let cfg = EnvConfig::new(task);
    Scene::new(&task.object(), &cfg.scene, &root, &[0.7, -1.1], &home_q()).unwrap()
}

fn read_f32(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn the_ruler_scene_renders_as_the_lavapipe_reference_within_the_stated_tolerance() {
    let mut view = match SceneRenderer::new(SIZE) {
        Ok(v) => v,
        Err(e) if is_no_adapter(&e) && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none() => {
            eprintln!("skipping: {e} (set ORIGAMI_REQUIRE_GPU=1 to fail instead)");
            return;
        }
        Err(e) => panic!("cannot create the renderer: {e}"),
    };
    let adapter = view.renderer().adapter().name.clone();
    let f = view.render(&scene(), None, None).unwrap();
    let (rgb_path, depth_path) = (data("ruler_128_rgb.png"), data("ruler_128_depth_m.f32"));
    if std::env::var_os("ORIGAMI_WRITE_RENDER_REFERENCE").is_some() {
        std::fs::create_dir_all(data("")).unwrap();
        f.to_rgb_image().unwrap().write_png(&rgb_path).unwrap();
        let bytes: Vec<u8> = f.depth_m.iter().flat_map(|d| d.to_le_bytes()).collect();
        std::fs::write(&depth_path, bytes).unwrap();
        eprintln!("wrote the reference on {adapter}");
        return;
    }
    let want_rgb = RgbImage::read_png(&rgb_path).unwrap();
    let want_depth = read_f32(&depth_path);
    let n = (SIZE * SIZE) as usize;
    assert_eq!((want_rgb.width, want_rgb.height), (SIZE, SIZE));
    assert_eq!(want_depth.len(), n);
    let colour_err = f
        .rgb
        .iter()
        .zip(&want_rgb.data)
        .map(|(&a, &b)| f64::from(a.abs_diff(b)))
        .sum::<f64>()
        / f.rgb.len() as f64;
    assert!(
        colour_err <= 2.0,
        "{adapter}: colours off by {colour_err:.2}/255 on average (at most 2){CHANGED}"
    );
    // Away from edges: the reference's 3 x 3 neighbourhood all surface and locally planar
    // (no silhouette or crease a rasterisation rule could move).
    let s = SIZE as i64;
    let at = |u: i64, v: i64| want_depth[(v * s + u) as usize];
    let (mut interior, mut worst_m, mut coverage_flips) = (0usize, 0f32, 0usize);
    let mut worst_colour = 0u8;
    for v in 0..s {
        for u in 0..s {
            let (got, want) = (f.depth_m[(v * s + u) as usize], at(u, v));
            coverage_flips += usize::from((got > 0.0) != (want > 0.0));
            if u == 0 || v == 0 || u == s - 1 || v == s - 1 {
                continue;
            }
            let around: Vec<f32> = (-1..=1)
                .flat_map(|dv| (-1..=1).map(move |du| (u + du, v + dv)))
                .map(|(x, y)| at(x, y))
                .collect();
            // Locally planar: no second difference above 2 mm either way (a slanted table
            // steps by more than that from pixel to pixel, an edge bends it).
            let bend_u = (at(u - 1, v) + at(u + 1, v) - 2.0 * want).abs();
            let bend_v = (at(u, v - 1) + at(u, v + 1) - 2.0 * want).abs();
            if around.iter().any(|&d| d <= 0.0) || bend_u > 0.002 || bend_v > 0.002 {
                continue;
            }
            interior += 1;
            worst_m = worst_m.max((got - want).abs());
            let i = 3 * (v * s + u) as usize;
            for c in i..i + 3 {
                worst_colour = worst_colour.max(f.rgb[c].abs_diff(want_rgb.data[c]));
            }
        }
    }
    // The frame is mostly surface (table, ruler, arm), so the check covers most of it.
    assert!(
        interior > n / 2,
        "only {interior} of {n} pixels away from edges"
    );
    assert!(
        worst_m <= 0.001,
        "{adapter}: depth off by {:.2} mm away from edges (at most 1){CHANGED}",
        worst_m * 1000.0
    );
    // The average allows a few pixels far off (silhouettes); inside a surface every pixel
    // is shaded alike: each channel within 8/255.
    assert!(
        worst_colour <= 8,
        "{adapter}: a colour {worst_colour}/255 off away from edges (at most 8){CHANGED}"
    );
    // Where a surface is at all may differ only at silhouettes: a few pixels.
    assert!(
        coverage_flips <= n / 100,
        "{adapter}: {coverage_flips} pixels show a surface in one image only{CHANGED}"
    );
}
