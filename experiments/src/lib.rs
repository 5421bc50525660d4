//! Shared pieces of the experiments binaries: the `origami` command line, the perf report's
//! registry of sections, and what the SAC binaries share (`train_cli`).

pub mod cli;
pub mod figures;
pub mod perf;
pub mod tasks;
pub mod train_cli;
