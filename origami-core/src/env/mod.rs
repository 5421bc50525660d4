//! The environment vocabulary shared by the simulator, the hardware arm and the RL code:
//! spaces, observations, infos, the Gymnasium-style [`Env`] trait and vectorised [`VecEnv`]s.
//!
//! - [`space`]: [`BoxSpace`] (f32 vectors, also every action space), [`ImageSpace`] (u8 CHW
//!   images with frame stacking), [`DictSpace`] (named parts), and the [`Space`] enum.
//! - [`observation`]: [`Observation`] values matching a [`Space`], [`ImageObs`],
//!   [`FrameStacker`], and flattening to `Vec<f32>` for MLP policies.
//! - [`info`]: the typed [`Info`] of every reset and step.
//! - [`goal`]: [`GoalState`] and [`GoalRelabel`], for hindsight goal relabelling.
//! - [`api`]: the [`Env`] trait, its [`Step`], [`EpisodeGuard`] and the seeded [`EnvRng`].
//! - [`time_limit`]: [`TimeLimit`], which truncates episodes after a number of steps.
//! - [`vector`]: the [`VecEnv`] trait with auto-reset and [`SyncVecEnv`].
//! - [`so101`]: the SO-101 tasks' observation layout and tool control, shared by the
//!   simulator and the real arm.

#![warn(missing_docs)]

pub mod api;
pub mod goal;
pub mod info;
pub mod observation;
pub mod so101;
pub mod space;
pub mod time_limit;
pub mod vector;

#[cfg(test)]
mod tests;

pub use api::{Env, EnvRng, EpisodeGuard, Step, env_rng};
pub use goal::{GoalRelabel, GoalState, relabel_observation};
pub use info::{Info, OFF_TABLE, SHAPING_NEXT, TASK_REWARD};
pub use observation::{FrameStacker, ImageObs, Observation};
pub use space::{BoxSpace, DictSpace, ImageSpace, Space};
pub use time_limit::TimeLimit;
pub use vector::{
    EnvStep, EpisodeStats, EpisodeTally, Recorded, SyncVecEnv, VecEnv, VecReset, VecStep,
    check_batch_actions, random_steps_per_s, vec_reset_seed,
};

use crate::error::OrigamiError;

/// The message of an InvalidInput error without its "invalid input: " prefix, for nesting.
fn strip_invalid(e: &OrigamiError) -> String {
    match e {
        OrigamiError::InvalidInput(msg) => msg.clone(),
        other => other.to_string(),
    }
}
