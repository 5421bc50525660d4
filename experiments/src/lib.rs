//! Shared pieces of the experiments binaries: the `origami` command line, the perf report's
//! registry of sections, what the SAC binaries share (`train_cli`), and the `deploy` loop.

pub mod cli;
pub mod deploy;
pub mod figures;
pub mod perf;
pub mod tasks;
pub mod train_cli;

/// Lets a binary whose output goes into a closed pipe (`rollout --json | head`) end quietly,
/// as Unix tools do, instead of panicking in `println!`: Rust ignores SIGPIPE by default, so
/// every write to the closed pipe would fail with an error that `println!` turns into a panic.
pub fn restore_sigpipe() {
    // SAFETY: resetting one signal's disposition to the default before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
