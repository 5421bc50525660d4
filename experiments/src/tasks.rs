//! The simulated tasks as the training, evaluation and rendering binaries build them: one
//! place that turns a task name and an observation mode into an environment.

use origami_core::Result;
use origami_rl::SacConfig;
use origami_sim::{EnvConfig, SimEnv, Task};

/// Seed of the demonstration every camera-based model is discovered from: one recording per
/// object (cached on disk by origami-sim), whatever the run's seed, as a user would record
/// one demonstration of an object and reuse it.
pub const DEMO_SEED: u64 = 0;

/// The environment of `task` observed through `obs` (`gt`, `origami`, `keypoints`), with the
/// paper's reward.
pub fn make_env(task: Task, obs: &str) -> Result<SimEnv> {
    make_env_shaped(task, obs, 0.0)
}

/// [`make_env`] with the approach shaping of weight `shaping` per metre
/// (`EnvConfig::approach_shaping`; 0 is the paper's reward).
pub fn make_env_shaped(task: Task, obs: &str, shaping: f64) -> Result<SimEnv> {
    let mut cfg = EnvConfig::new(task);
    cfg.approach_shaping = shaping;
    origami_sim::perception::make_env(cfg, obs, DEMO_SEED)
}

/// The SAC defaults of `ruler_sac` and `knife_sac`: a budget that ends within 30 minutes on
/// a 2-core laptop. The update is the bottleneck (about 48 per second on one core): 500k
/// environment steps at one update per 8 steps are 62.5k updates, about 22 minutes, plus the
/// environment steps and the evaluations.
pub fn sac_defaults() -> SacConfig {
    SacConfig {
        total_steps: 500_000,
        env_steps_per_update: 8,
        ..SacConfig::default()
    }
}
