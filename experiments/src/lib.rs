//! Shared pieces of the experiments binaries: the `origami` command line and the perf report's
//! registry of sections.

pub mod cli;
pub mod figures;
pub mod perf;
