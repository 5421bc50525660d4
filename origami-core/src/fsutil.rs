//! File helpers: atomic writes so that a failed run never leaves a half-written file.

use crate::error::{OrigamiError, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so that
/// readers see either the old file or the whole new one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// The folder a file path is written into ("." for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Checks that `path` names a file that can be written: not a folder, in a folder that
/// exists. A command with several outputs checks them all before its first write (and
/// before slow work), so that a wrong path is bad input with nothing left half-done.
pub fn check_output_file(path: &Path) -> Result<()> {
    if path.file_name().is_none() || path.is_dir() {
        return Err(OrigamiError::bad_file(
            path,
            None,
            "cannot write: not a file path (a folder?)",
        ));
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(OrigamiError::bad_file(
            path,
            None,
            format!("cannot write: {} is not an existing folder", dir.display()),
        ));
    }
    Ok(())
}

/// Checks that `dir` is a folder or can be made one (`create_dir_all`): the nearest part of
/// it that exists is a folder.
pub fn check_output_dir(dir: &Path) -> Result<()> {
    let mut p = dir;
    loop {
        if p.exists() {
            if p.is_dir() {
                return Ok(());
            }
            return Err(OrigamiError::bad_file(
                dir,
                None,
                format!("cannot create this folder: {} is a file", p.display()),
            ));
        }
        match p.parent() {
            Some(q) if !q.as_os_str().is_empty() => p = q,
            _ => return Ok(()),
        }
    }
}

/// Like [`write_atomic`], with a closure that streams the content into the temporary file.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    check_output_file(path)?;
    let dir = parent_dir(path).to_path_buf();
    let name = path.file_name().expect("checked by check_output_file");
    // The process id alone would let two threads writing one path share a scratch file, and
    // one rename publish the other's half-written bytes.
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let tmp = dir.join(format!(
        ".{}.tmp{}.{}",
        name.to_string_lossy(),
        std::process::id(),
        NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        fill(&mut f)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        // The rename itself reaches the disk with the directory; best effort, since some
        // platforms cannot open a directory as a file.
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(OrigamiError::io(path, e));
    }
    Ok(())
}

/// Serialises `value` as pretty JSON and writes it atomically.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| OrigamiError::Numerical(format!("cannot serialise JSON: {e}")))?;
    write_atomic(path, text.as_bytes())
}

/// Reads an input file whole; a missing or unreadable one is the user's bad input (exit 2),
/// named with the reason, not an I/O failure of the program.
pub fn read_input(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| OrigamiError::bad_file(path, None, format!("cannot read: {e}")))
}

/// [`read_input`] for a text file (invalid UTF-8 is bad input too).
pub fn read_input_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .map_err(|e| OrigamiError::bad_file(path, None, format!("cannot read: {e}")))
}

/// Reads and parses a JSON file, naming the file on error.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = read_input_text(path)?;
    serde_json::from_str(&text)
        .map_err(|e| OrigamiError::bad_file(path, None, format!("invalid JSON: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_paths_that_cannot_be_written_are_bad_input_before_any_write() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join("f"), b"x").unwrap();
        let cases = [
            (d.join("missing").join("a.json"), "not an existing folder"),
            (d.to_path_buf(), "not a file path"),
            (d.join("f").join("a.json"), "not an existing folder"),
        ];
        for (p, why) in cases {
            let e = write_atomic(&p, b"new").unwrap_err();
            assert!(e.is_bad_input() && e.to_string().contains(why), "{e}");
        }
        assert!(check_output_dir(&d.join("new").join("deeper")).is_ok());
        assert!(check_output_dir(d).is_ok());
        let e = check_output_dir(&d.join("f").join("sub")).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("is a file"),
            "{e}"
        );
        assert_eq!(std::fs::read_dir(d).unwrap().count(), 1, "nothing written");
        assert!(read_input(&d.join("none")).unwrap_err().is_bad_input());
    }

    #[test]
    fn atomic_write_replaces_whole_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write_atomic(&p, b"old").unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // A failing writer keeps the old content.
        let r = write_atomic_with(&p, |_| Err(std::io::Error::other("boom")));
        assert!(r.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
