//! The plain-text records of a run: CSV tables that a resumed run continues, the git revision.

use origami_core::error::{OrigamiError, Result};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What a log (a CSV table, an event file) starts with when a run opens it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Keep {
    /// Nothing: the log is written afresh.
    Nothing,
    /// The entries logged at or before this environment step (the resume of a checkpoint
    /// from before [`crate::checkpoint::Progress::log_lengths`]).
    UpToStep(u64),
    /// The first this many entries (data rows, event records): what the log held when the
    /// checkpoint was saved. A final evaluation logged at the checkpoint's own step after it
    /// is dropped with the rest, so a resume never logs one twice.
    First(u64),
}

impl Keep {
    /// Whether the `index`-th entry (from 0), logged at `step` (None: no step), is kept.
    pub(crate) fn keeps(self, index: u64, step: Option<u64>) -> bool {
        match self {
            Self::Nothing => false,
            Self::UpToStep(s) => step.is_some_and(|t| t <= s),
            Self::First(n) => index < n,
        }
    }
}

/// A CSV file appended row by row (first column: the environment step).
pub struct Csv {
    path: PathBuf,
    file: std::fs::File,
    rows: u64,
}

impl Csv {
    /// Creates `path` with `header`, or keeps the existing header and the rows `keep` names
    /// (dropping what a stopped run wrote after its last checkpoint) and appends from there.
    pub fn open(path: &Path, header: &str, keep: Keep) -> Result<Self> {
        Self::create(path, &Self::start_text(path, header, keep)?)
    }

    /// What [`open`](Self::open) starts the file with, read and checked without writing
    /// anything, so that a resume can check every log before it changes one.
    pub fn start_text(path: &Path, header: &str, keep: Keep) -> Result<String> {
        if keep == Keep::Nothing || !path.exists() {
            return Ok(format!("{header}\n"));
        }
        let old = origami_core::fsutil::read_input_text(path)?;
        let mut lines = old.lines();
        let first = lines.next().unwrap_or_default();
        if first != header {
            return Err(OrigamiError::bad_file(
                path,
                None,
                format!("header {first:?}, expected {header:?}"),
            ));
        }
        let mut kept = format!("{header}\n");
        for (i, line) in lines.enumerate() {
            let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
            if keep.keeps(i as u64, step) {
                kept.push_str(line);
                kept.push('\n');
            }
        }
        Ok(kept)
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
            rows: text.lines().count().saturating_sub(1) as u64,
        })
    }

    /// Appends one row (values already formatted) and flushes it to the OS.
    pub fn row(&mut self, values: &[String]) -> Result<()> {
        writeln!(self.file, "{}", values.join(",")).map_err(|e| OrigamiError::io(&self.path, e))?;
        self.rows += 1;
        Ok(())
    }

    /// Data rows the file holds (the header not counted).
    pub fn rows(&self) -> u64 {
        self.rows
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
        let mut c = Csv::open(&p, "step,x", Keep::Nothing).unwrap();
        for s in [10, 20, 30] {
            c.row(&[s.to_string(), cell(Some(0.5))]).unwrap();
        }
        assert_eq!(c.rows(), 3);
        drop(c);
        let mut c = Csv::open(&p, "step,x", Keep::UpToStep(20)).unwrap();
        assert_eq!(c.rows(), 2);
        c.row(&["25".into(), cell(None)]).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text, "step,x\n10,0.5\n20,0.5\n25,\n");
        assert!(Csv::open(&p, "step,y", Keep::UpToStep(20)).is_err());
    }

    #[test]
    fn resume_by_count_drops_a_row_logged_at_the_checkpoint_step_after_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.csv");
        let mut c = Csv::open(&p, "step,final", Keep::Nothing).unwrap();
        c.row(&["10".into(), "0".into()]).unwrap();
        c.row(&["20".into(), "0".into()]).unwrap();
        let saved = c.rows();
        // The final evaluation, logged at the checkpoint's step after the checkpoint.
        c.row(&["20".into(), "1".into()]).unwrap();
        drop(c);
        let c = Csv::open(&p, "step,final", Keep::First(saved)).unwrap();
        assert_eq!(c.rows(), 2);
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text, "step,final\n10,0\n20,0\n");
        // Fresh: the header alone, whatever the file held.
        drop(c);
        Csv::open(&p, "step,final", Keep::Nothing).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "step,final\n");
    }
}
