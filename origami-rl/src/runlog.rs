//! The plain-text records of a run: CSV tables that a resumed run continues, the git revision.

use origami_core::error::{OrigamiError, Result};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A CSV file appended row by row (first column: the environment step).
pub struct Csv {
    path: PathBuf,
    file: std::fs::File,
}

impl Csv {
    /// Creates `path` with `header`, or, with `keep_up_to = Some(step)`, keeps the existing
    /// header and the rows up to `step` (dropping what a stopped run wrote after its last
    /// checkpoint) and appends from there.
    pub fn open(path: &Path, header: &str, keep_up_to: Option<u64>) -> Result<Self> {
        Self::create(path, &Self::start_text(path, header, keep_up_to)?)
    }

    /// What [`open`](Self::open) starts the file with, read and checked without writing
    /// anything, so that a resume can check every log before it changes one.
    pub fn start_text(path: &Path, header: &str, keep_up_to: Option<u64>) -> Result<String> {
        Ok(match keep_up_to {
            Some(step) if path.exists() => {
                let old = origami_core::fsutil::read_input_text(path)?;
                let mut kept = String::new();
                for (i, line) in old.lines().enumerate() {
                    let row_step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
                    if i == 0 {
                        if line != header {
                            return Err(OrigamiError::bad_file(
                                path,
                                None,
                                format!("header {line:?}, expected {header:?}"),
                            ));
                        }
                    } else if row_step.is_none_or(|s| s > step) {
                        continue;
                    }
                    kept.push_str(line);
                    kept.push('\n');
                }
                kept
            }
            _ => format!("{header}\n"),
        })
    }

    /// Writes `text` (from [`start_text`](Self::start_text)) to `path` and appends from there.
    pub fn create(path: &Path, text: &str) -> Result<Self> {
        origami_core::fsutil::write_atomic(path, text.as_bytes())?;
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| OrigamiError::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends one row (values already formatted) and flushes it to the OS.
    pub fn row(&mut self, values: &[String]) -> Result<()> {
        writeln!(self.file, "{}", values.join(",")).map_err(|e| OrigamiError::io(&self.path, e))
    }
}

/// A number for a CSV cell: Rust's shortest round-trip form, empty for "no value".
pub fn cell(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_default()
}

/// The revision (`git rev-parse HEAD`) of the checkout the program runs in, else of the source
/// tree it was built from, or "unknown".
pub fn git_revision() -> String {
    // The working directory's repository first; else the one this crate was built from, so a
    // run started from elsewhere (a scratch folder) still names the code that made it.
    let source = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    [".", source]
        .iter()
        .find_map(|dir| {
            std::process::Command::new("git")
                .args(["-C", dir, "rev-parse", "HEAD"])
                .output()
                .ok()
                .filter(|o| o.status.success())
                .and_then(|o| String::from_utf8(o.stdout).ok())
                .map(|s| s.trim().to_owned())
                .filter(|s| !s.is_empty())
        })
        .unwrap_or_else(|| "unknown".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_keeps_rows_up_to_the_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.csv");
        let mut c = Csv::open(&p, "step,x", None).unwrap();
        for s in [10, 20, 30] {
            c.row(&[s.to_string(), cell(Some(0.5))]).unwrap();
        }
        drop(c);
        let mut c = Csv::open(&p, "step,x", Some(20)).unwrap();
        c.row(&["25".into(), cell(None)]).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text, "step,x\n10,0.5\n20,0.5\n25,\n");
        assert!(Csv::open(&p, "step,y", Some(20)).is_err());
    }
}
