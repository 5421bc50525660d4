//! Shared pieces of the experiments binaries: the `origami` command line, the perf report's
//! registry of sections, what the SAC binaries share (`train_cli`), and the `deploy` loop.

#![warn(missing_docs)]
pub mod cli;
pub mod deploy;
pub mod figures;
pub mod perf;
pub mod tasks;
pub mod train_cli;

/// The process settings every binary starts with (call first thing in `main`, before any
/// thread starts). A binary whose output goes into a closed pipe (`rollout --json | head`)
/// ends quietly, as Unix tools do, instead of panicking in `println!` (Rust ignores SIGPIPE by
/// default, so every write to the closed pipe fails with an error that `println!` turns into
/// a panic); and Mesa's software rasterizer draws on the submitting thread
/// (`origami_sim::render::prefer_inline_software_rasterizer`, faster for the small frames
/// rendered here).
pub fn process_setup() {
    // SAFETY: resetting one signal's disposition and setting one environment variable, both
    // before any thread starts (this function's contract).
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        origami_sim::render::prefer_inline_software_rasterizer();
    }
}
