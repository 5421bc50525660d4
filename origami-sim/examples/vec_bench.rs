//! How the vector env scales: control steps per second of the ruler task (`gt`, random
//! actions) on one thread, as K copies in a `ParVecEnv` on all cores, and as one independent
//! env per core on plain threads with no synchronisation (the machine's ceiling).
//!
//! `cargo run --release -p origami-sim --example vec_bench [-- STEPS_PER_ENV]`

use origami_core::env::{Env, VecEnv};
use origami_sim::{EnvConfig, ObsMode, ParVecEnv, SimEnv, Task};
use rand::{RngExt, SeedableRng};
use std::time::Instant;

fn env() -> SimEnv {
    SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt).expect("ruler env")
}

/// Steps per second of one env driven on the calling thread.
fn single(seed: u64, steps: usize) -> f64 {
    let mut e = env();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    e.reset(Some(seed)).expect("reset");
    let t0 = Instant::now();
    for _ in 0..steps {
        let a = [0; 3].map(|_| rng.random_range(-1.0f32..=1.0));
        if e.step(&a).expect("step").done() {
            e.reset(None).expect("reset");
        }
    }
    steps as f64 / t0.elapsed().as_secs_f64()
}

fn vector(k: usize, threads: usize, steps_per_env: usize) -> f64 {
    let mut v = ParVecEnv::new((0..k).map(|_| env()).collect(), threads).expect("vector env");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    v.reset(Some(0)).expect("reset");
    let t0 = Instant::now();
    for _ in 0..steps_per_env {
        let a: Vec<f32> = (0..3 * k)
            .map(|_| rng.random_range(-1.0f32..=1.0))
            .collect();
        v.step(&a).expect("step");
    }
    (steps_per_env * k) as f64 / t0.elapsed().as_secs_f64()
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
