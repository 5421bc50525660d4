//! The deploy log: one JSON object per line, each line written and flushed as it happens, so
//! that a crash or a kill keeps every step logged before it.

use super::DeployError;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A JSON-lines log file.
pub struct StepLog {
    file: Option<File>,
    path: PathBuf,
    lines: u64,
}

impl StepLog {
    /// Creates (or truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, DeployError> {
        let file = File::create(path).map_err(|e| {
            DeployError::bad(format!("{}: cannot create the log: {e}", path.display()))
        })?;
        Ok(Self {
            file: Some(file),
            path: path.to_path_buf(),
            lines: 0,
        })
    }

    /// A log that keeps nothing (tests of the loop alone).
    pub fn discard() -> Self {
        Self {
            file: None,
            path: PathBuf::new(),
            lines: 0,
        }
    }

    /// Appends one line.
    pub fn write(&mut self, value: &serde_json::Value) -> Result<(), DeployError> {
        self.lines += 1;
        let Some(f) = &mut self.file else {
            return Ok(());
        };
        let mut line = value.to_string();
        line.push('\n');
        // One write per line: a reader (or a crash) sees whole lines only.
        f.write_all(line.as_bytes())
            .and_then(|()| f.flush())
            .map_err(|e| {
                DeployError::other(format!("{}: writing the log: {e}", self.path.display()))
            })
    }

    /// Lines written so far.
    pub fn lines(&self) -> u64 {
        self.lines
    }
}
