//! Control steps per second of the `pixels` mode (ruler, 84 x 84, random actions) with K
//! copies: K `PixelEnv`s in a `SyncVecEnv` (one render per copy and step) against one
//! `PixelVecEnv` (one batched render per step), measured alternately in the same run.
//!
//! `cargo run --release -p origami-sim --example pixel_vec_bench -- [K] [STEPS]`

use origami_core::env::{SyncVecEnv, VecEnv, random_steps_per_s};
use origami_sim::pixels::{PixelConfig, PixelEnv, PixelVecEnv};
use origami_sim::{EnvConfig, Task};

fn steps_per_s(v: &mut dyn VecEnv, steps: usize) -> f64 {
    random_steps_per_s(v, steps, 0).expect("rollout")
}

fn main() {
    // SAFETY: first thing in main, no other thread yet.
    unsafe { origami_sim::render::prefer_inline_software_rasterizer() };
    let arg = |i: usize, default: usize| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    };
    let (k, steps) = (arg(1, 16), arg(2, 100));
    let cfg = EnvConfig::new(Task::Ruler);
    let px = PixelConfig::default();
    let mut single = SyncVecEnv::new(
        (0..k)
            .map(|_| PixelEnv::new(cfg.clone(), px).expect("pixel env"))
            .collect(),
    )
    .expect("vector env");
    let mut batched = PixelVecEnv::new(cfg, px, k).expect("pixel vector env");
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        a.push(steps_per_s(&mut single, steps));
        b.push(steps_per_s(&mut batched, steps));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, b) = (median(&mut a), median(&mut b));
    println!(
        "{{\"copies\": {k}, \"size\": {}, \"sync_pixel_envs_steps_per_s\": {a:.0}, \"pixel_vec_env_steps_per_s\": {b:.0}, \"ratio\": {:.2}}}",
        px.size,
        b / a
    );
}
