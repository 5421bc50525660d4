//! What the command-line tests share.

use std::process::{Command, Output};

/// Runs `bin` with `args`, killed and failed after `limit_s` seconds: for refusals that must
/// come before the work, which would take far longer.
pub fn run_within(bin: &str, args: &[&str], limit_s: u64) -> Output {
    let mut child = Command::new(bin)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start binary");
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed().as_secs() >= limit_s {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{bin} {args:?} still ran after {limit_s} s: it did the work before refusing");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}
