//! The throughput figure of the perf report: full SAC updates per second at the size
//! (batch 256, observation dim 20, action dim 3, 3 x 256 networks).

use crate::config::SacConfig;
use crate::sac::{Batch, Sac};
use burn::tensor::Device;
use origami_core::env::BoxSpace;
use origami_core::error::Result;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use std::time::Instant;

/// Observation width of the benchmark.
pub const OBS_DIM: usize = 20;
/// Action width of the benchmark.
pub const ACT_DIM: usize = 3;
/// Batch size of the benchmark.
pub const BATCH: usize = 256;

/// A random batch of the benchmark's shapes and the noise of one update.
pub fn random_batch(seed: u64) -> (Batch, Vec<f32>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut normal =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.sample(StandardNormal)).collect() };
    let obs = normal(BATCH * OBS_DIM);
    let next_obs = normal(BATCH * OBS_DIM);
    let actions = normal(BATCH * ACT_DIM)
        .iter()
        .map(|v: &f32| v.tanh())
        .collect();
    let rewards = normal(BATCH);
    let noise = normal(2 * BATCH * ACT_DIM);
    let terminated = (0..BATCH)
        .map(|i| if i % 50 == 0 { 1.0 } else { 0.0 })
        .collect();
    (
        Batch {
            len: BATCH,
            obs,
            actions,
            rewards,
            next_obs,
            terminated,
            demo_rows: 0,
            labels: Vec::new(),
            guided: Vec::new(),
            horizons: Vec::new(),
        },
        noise,
    )
}

/// Median-free plain rate: `updates` timed updates after `warmup` untimed ones, on the calling
/// thread's rayon pool (run it inside a one-thread pool for the single-thread figure), in the
/// device's default form of the update (host kernels on flex).
pub fn updates_per_s(device: &Device, warmup: usize, updates: usize) -> Result<f64> {
    rate(device, warmup, updates, None)
}

/// [`updates_per_s`] with the update's form forced (`Some(true)`: host kernels, flex only;
/// `Some(false)`: Burn's autodiff form).
fn rate(device: &Device, warmup: usize, updates: usize, host: Option<bool>) -> Result<f64> {
    let cfg = SacConfig::default();
    let space = BoxSpace::cube(ACT_DIM, -1.0, 1.0)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut sac = Sac::new(&cfg, OBS_DIM, &space, device, &mut rng)?;
    if let Some(on) = host {
        sac.set_host_update(on)?;
    }
    let (batch, noise) = random_batch(1);
    for _ in 0..warmup {
        sac.update(&batch, &noise)?;
    }
    let t0 = Instant::now();
    for _ in 0..updates {
        sac.update(&batch, &noise)?;
    }
    Ok(updates as f64 / t0.elapsed().as_secs_f64())
}

/// [`updates_per_s`] on the flex CPU device, on `threads` threads (None: the global pool, all
/// cores).
pub fn flex_updates_per_s(threads: Option<usize>, warmup: usize, updates: usize) -> Result<f64> {
    flex_rate(threads, warmup, updates, None)
}

/// [`flex_updates_per_s`] for Burn's autodiff form of the update, which flex ran before the
/// host kernels: the baseline of the perf report's ratio, measured in the same run.
pub fn flex_burn_updates_per_s(
    threads: Option<usize>,
    warmup: usize,
    updates: usize,
) -> Result<f64> {
    flex_rate(threads, warmup, updates, Some(false))
}

fn flex_rate(
    threads: Option<usize>,
    warmup: usize,
    updates: usize,
    host: Option<bool>,
) -> Result<f64> {
    let device = Device::flex();
    match threads {
        None => rate(&device, warmup, updates, host),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|e| origami_core::error::OrigamiError::Numerical(format!("thread pool: {e}")))?
            .install(|| rate(&device, warmup, updates, host)),
    }
}

/// FLOPs of one update at the benchmark's size (a multiply-add counts 2): target actor and twin
/// target critics forward; twin critics forward and backward (weight and input gradients, no
/// input gradient for the first layer); actor forward and backward through the critics as
/// constants (input gradients only through them).
pub fn flops_per_update(hidden: usize) -> f64 {
    let h = hidden as f64;
    let (o, a) = (OBS_DIM as f64, ACT_DIM as f64);
    let actor = o * h + 2.0 * h * h + h * 2.0 * a;
    let critic = (o + a) * h + 2.0 * h * h + h;
    let target = actor + 2.0 * critic;
    let critic_step = 2.0 * critic + 2.0 * (2.0 * critic) - 2.0 * (o + a) * h;
    let actor_step = actor + 2.0 * critic + 2.0 * critic + 2.0 * actor - o * h;
    2.0 * (target + critic_step + actor_step) * BATCH as f64
}
