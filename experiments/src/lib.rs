//! Shared pieces of the experiments binaries: the `origami` command line, the perf report's
//! registry of sections, what the SAC binaries share (`train_cli`), and the `deploy` loop.

pub mod cli;
pub mod deploy;
pub mod figures;
pub mod perf;
pub mod tasks;
pub mod train_cli;
