//! How the vector env scales: control steps per second of the ruler task (`gt`, random
//! actions) on one thread, as K copies in a `ParVecEnv` on all cores, and as one independent
//! env per core on plain threads with no synchronisation (the machine's ceiling).
//!
//! `cargo run --release -p origami-sim --example vec_bench [-- STEPS_PER_ENV]`

use origami_core::env::{SyncVecEnv, random_steps_per_s};
use origami_sim::{EnvConfig, ObsMode, ParVecEnv, SimEnv, Task};
use std::time::Instant;

fn env() -> SimEnv {
    SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt).expect("ruler env")
}

/// Steps per second of one env driven on the calling thread.
fn single(seed: u64, steps: usize) -> f64 {
    let mut v = SyncVecEnv::new(vec![env()]).expect("vector env of one");
    random_steps_per_s(&mut v, steps, seed).expect("rollout")
}

fn vector(k: usize, threads: usize, steps_per_env: usize) -> f64 {
    let mut v = ParVecEnv::new((0..k).map(|_| env()).collect(), threads).expect("vector env");
    random_steps_per_s(&mut v, steps_per_env, 0).expect("rollout")
}

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(4000);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let one = single(0, steps);
    println!("1 env, 1 thread: {one:.0} steps/s");
    let t0 = Instant::now();
    let handles: Vec<_> = (0..cores)
        .map(|i| std::thread::spawn(move || single(i as u64, steps)))
        .collect();
    for h in handles {
        h.join().expect("thread");
    }
    let ceiling = (cores * steps) as f64 / t0.elapsed().as_secs_f64();
    println!(
        "{cores} independent envs on {cores} threads: {ceiling:.0} steps/s ({:.2}x)",
        ceiling / one
    );
    for k in [cores, 2 * cores, 4 * cores, 8] {
        let s = vector(k, cores, steps / k.max(1) * cores.max(1) / 2);
        println!(
            "ParVecEnv {k} envs on {cores} threads: {s:.0} steps/s ({:.2}x)",
            s / one
        );
    }
}
