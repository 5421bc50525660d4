//! origami-rl: Soft Actor-Critic in Burn over origami-core's [`Env`](origami_core::env::Env)
//! trait, with the run management of a training job: TensorBoard scalars, periodic
//! deterministic evaluation, atomic checkpoints and exact resume.
//!
//! - [`config`]: [`SacConfig`], every hyperparameter, TOML in and out.
//! - [`device`]: [`Backend`] (flex, wgpu, cuda) to a Burn device.
//! - [`nets`]: ensembles of MLPs sharing one batched matmul per layer (the twin critics).
//! - [`adam`]: Adam over parameter tensors with an exportable state.
//! - [`sac`]: the agent and its update.
//! - [`replay`]: the preallocated f32 replay buffer.
//! - [`collector`]: lockstep environments with seeded, restorable auto-reset.
//! - [`mod@evaluate`]: the deterministic evaluation protocol.
//! - [`train`]: [`train::run`], the entry point binaries call; run directory layout.
//! - [`checkpoint`], [`arrays`], [`tboard`], [`runlog`]: what a run writes.
//! - [`point_mass`]: a 2-D point-mass reaching task with a known solution, for tests.
//! - [`mod@bench`]: the perf report's SAC update rate.

#![warn(missing_docs)]

pub mod adam;
pub mod arrays;
pub mod bench;
pub mod checkpoint;
pub mod collector;
pub mod config;
pub mod device;
pub mod evaluate;
mod hostmlp;
pub mod nets;
pub mod point_mass;
pub mod replay;
pub mod runlog;
pub mod sac;
mod simd;
pub mod tboard;
pub mod train;

pub use config::SacConfig;
pub use device::Backend;
pub use evaluate::{EvalResult, evaluate};
pub use sac::{Batch, Sac, UpdateStats};
pub use train::{
    Demonstrator, RunOptions, Summary, load_policy, run, run_with_demonstrator, run_with_envs,
};
