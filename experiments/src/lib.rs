//! Shared pieces of the experiments binaries.
