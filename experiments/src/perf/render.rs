//! Renderer figures: `"render_fps"`, RGB-D frames per second rendered and read back, one
//! frame per submission ("84", "256") and 16 frames per submission ("84_batch16",
//! "256_batch16"), on the adapter that `machine.adapter` names.
//!
//! The scene is origami-sim's ruler scene (table, SO-101 arm, folding ruler), every collider
//! drawn through `ColliderDrawer`; each frame of a batch has its own camera.

use super::{PerfOptions, Report, Section};
use serde_json::{Map, json};

/// Rendering throughput.
pub struct Render;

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
            let b = origami_sim::render::bench::ruler_scene_fps(size, batch, n, None)
                .map_err(|e| e.to_string())?;
            let (f, objects) = (b.fps, b.instances);
            adapter = b.adapter;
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
