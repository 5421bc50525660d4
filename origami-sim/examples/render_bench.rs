//! Render throughput on the ruler scene (table, SO-101 at home, folding ruler), as `perf`'s
//! render section measures it, for comparing renderer builds side by side on a busy machine:
//! `cargo run --release -p origami-sim --example render_bench -- [ROUNDS_SCALE]`.
//! `RENDER_BENCH_PNG=DIR` also saves each configuration's first frame there.
//! Prints one JSON line: [frames/s, CPU microseconds per frame (all threads)] for "84", "256", "84_batch16", "256_batch16".

use origami_sim::render::bench::ruler_scene_fps;

fn main() {
    // SAFETY: first thing in main, no other thread yet.
    unsafe { origami_sim::render::prefer_inline_software_rasterizer() };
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
        let png = std::env::var_os("RENDER_BENCH_PNG").map(std::path::PathBuf::from);
        let b = ruler_scene_fps(
            size,
            batch,
            (frames as f64 * scale) as usize,
            png.as_deref(),
        )
        .expect("render bench");
        let (f, cpu) = (b.fps, b.cpu_us_per_frame);
        parts.push(format!("\"{key}\": [{f:.0}, {cpu:.0}]"));
    }
    println!("{{{}}}", parts.join(", "));
}
