//! Runs Python snippets with the interpreter that `scripts/test.sh` set up.
//!
//! `ORIGAMI_PYTHON` names the interpreter (the venv's `python`). Where it is unset the
//! cross-checks are skipped with a message, unless `ORIGAMI_REQUIRE_PYTHON=1` (set by the
//! README's test command and CI), which turns a missing interpreter into a failure, so that CI
//! can never pass by skipping them.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

/// The interpreter for cross-checks, or None (with a note on stderr) when not configured.
///
/// # Panics
/// When `ORIGAMI_REQUIRE_PYTHON=1` and no usable interpreter is configured.
pub fn python() -> Option<PathBuf> {
    let required = std::env::var("ORIGAMI_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    match std::env::var_os("ORIGAMI_PYTHON") {
        Some(p) if PathBuf::from(&p).exists() => Some(PathBuf::from(p)),
        other => {
            let msg = format!(
                "Python cross-check skipped: ORIGAMI_PYTHON is {:?}; run scripts/test.sh to set up the venv",
                other
            );
            assert!(!required, "{msg} (ORIGAMI_REQUIRE_PYTHON=1)");
            eprintln!("{msg}");
            None
        }
    }
}

/// Runs `script` with `input` as JSON on stdin and parses the JSON it prints on stdout.
///
/// Returns None when no interpreter is configured (see [`python`]).
///
/// # Panics
/// When the script fails or prints something that is not JSON: a cross-check that cannot run
/// must not pass.
pub fn run_json(script: &str, input: &serde_json::Value) -> Option<serde_json::Value> {
    let py = python()?;
    let mut child = Command::new(&py)
        .arg("-c")
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", py.display()));
    child
        .stdin
        .take()
        .expect("stdin is piped")
        .write_all(input.to_string().as_bytes())
        .expect("write to python");
    let out = child.wait_with_output().expect("python did not finish");
    Some(parse_output(out))
}

/// The JSON a successful script printed; a failed or silent script fails the test.
fn parse_output(out: std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "python cross-check failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "python printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Runs a script with arguments (e.g. file paths) and returns its stdout parsed as JSON.
pub fn run_json_args(script: &str, args: &[&str]) -> Option<serde_json::Value> {
    let py = python()?;
    let out = Command::new(&py)
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", py.display()));
    Some(parse_output(out))
}
