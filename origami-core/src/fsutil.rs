//! File helpers: atomic writes so that a failed run never leaves a half-written file.

use crate::error::{OrigamiError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// Checks, before any work, that every file of `names` can be written into `dir`, which may
/// not exist yet ([`check_output_dir`]): where it does, no name is taken by a folder.
pub fn check_output_files_in<P: AsRef<Path>>(
    dir: &Path,
    names: impl IntoIterator<Item = P>,
) -> Result<()> {
    check_output_dir(dir)?;
    if dir.is_dir() {
        for name in names {
            check_output_file(&dir.join(name))?;
        }
    }
    Ok(())
}

/// A fresh hidden scratch name beside `path` (same folder, hence same file system: a rename
/// publishes it).
fn scratch_path(path: &Path) -> PathBuf {
    // The process id alone would let two threads writing one path share a scratch file, and
    // one rename publish the other's half-written bytes.
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let name = path.file_name().unwrap_or(path.as_os_str());
    parent_dir(path).join(format!(
        ".{}.tmp{}.{}",
        name.to_string_lossy(),
        std::process::id(),
        NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ))
}

/// Best effort to get renames in `dir` onto the disk; some platforms cannot open a directory
/// as a file.
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Like [`write_atomic`], with a closure that streams the content into the temporary file.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    check_output_file(path)?;
    let tmp = scratch_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        fill(&mut f)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(OrigamiError::io(path, e));
    }
    sync_dir(parent_dir(path));
    Ok(())
}

/// The output files of one command, written all or nothing: each is staged as a temporary
/// file beside its destination, and [`commit`](Self::commit) renames them all once every one
/// is written and synced. Dropped before that (an error, a panic), the set removes its
/// temporary files and the folders it made, and the files already there stay as they were.
#[derive(Debug, Default)]
pub struct OutputSet {
    /// (temporary file, destination), in the order added.
    staged: Vec<(PathBuf, PathBuf)>,
    /// Folders this set created, outermost first.
    made_dirs: Vec<PathBuf>,
}

impl OutputSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Creates `dir` and any missing parents; those made here are removed again (when still
    /// empty) if the set is dropped uncommitted, so a failed run leaves no new empty folder.
    pub fn create_dir_all(&mut self, dir: &Path) -> Result<()> {
        check_output_dir(dir)?;
        let mut missing = Vec::new();
        let mut p = dir;
        while !p.as_os_str().is_empty() && !p.exists() {
            missing.push(p.to_path_buf());
            match p.parent() {
                Some(q) => p = q,
                None => break,
            }
        }
        std::fs::create_dir_all(dir).map_err(|e| OrigamiError::io(dir, e))?;
        self.made_dirs.extend(missing.into_iter().rev());
        Ok(())
    }

    /// Stages `bytes` as the new content of `path`.
    pub fn add(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        self.add_with(path, |f| f.write_all(bytes))
    }

    /// Stages the new content of `path`, streamed into its temporary file by `fill`.
    pub fn add_with(
        &mut self,
        path: &Path,
        fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
    ) -> Result<()> {
        let tmp = self.reserve(path)?;
        let result = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            fill(&mut f)?;
            f.sync_all()
        })();
        if let Err(e) = result {
            let _ = std::fs::remove_file(&tmp);
            return Err(OrigamiError::io(path, e));
        }
        self.staged.push((tmp, path.to_path_buf()));
        Ok(())
    }

    /// Stages the file that `write` writes at the path it is given, for the writers that take
    /// a path (a model's `save`, `write_gif`, ...); an error naming that temporary path names
    /// `path` instead.
    pub fn add_written(
        &mut self,
        path: &Path,
        write: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        let tmp = self.reserve(path)?;
        // The writer may not have synced what it wrote; commit promises synced files.
        let result = write(&tmp).and_then(|()| {
            std::fs::File::open(&tmp)
                .and_then(|f| f.sync_all())
                .map_err(|e| OrigamiError::io(&tmp, e))
        });
        if let Err(e) = result {
            let _ = std::fs::remove_file(&tmp);
            return Err(name_destination(e, &tmp, path));
        }
        self.staged.push((tmp, path.to_path_buf()));
        Ok(())
    }

    /// The destinations staged so far, in the order added.
    pub fn paths(&self) -> impl Iterator<Item = &Path> {
        self.staged.iter().map(|(_, d)| d.as_path())
    }

    /// Renames every staged file onto its destination and returns the destinations. The
    /// renames are checked first (no destination turned into a folder meanwhile), but they are
    /// not one atomic step: one that still fails leaves the files renamed before it new.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        for (_, dest) in &self.staged {
            check_output_file(dest)?;
        }
        let mut done = Vec::with_capacity(self.staged.len());
        let mut rest = std::mem::take(&mut self.staged).into_iter();
        while let Some((tmp, dest)) = rest.next() {
            if let Err(e) = std::fs::rename(&tmp, &dest) {
                // Handed back so that drop removes the temporary files not yet renamed.
                self.staged = std::iter::once((tmp, dest.clone())).chain(rest).collect();
                self.made_dirs.clear();
                return Err(OrigamiError::io(dest, e));
            }
            done.push(dest);
        }
        self.made_dirs.clear();
        let mut dirs: Vec<&Path> = done.iter().map(|p| parent_dir(p)).collect();
        dirs.sort();
        dirs.dedup();
        for d in dirs {
            sync_dir(d);
        }
        Ok(done)
    }

    /// Checks `path` as an output not yet in the set and returns a scratch path beside it.
    fn reserve(&self, path: &Path) -> Result<PathBuf> {
        check_output_file(path)?;
        let key = dest_key(path);
        if self.staged.iter().any(|(_, d)| dest_key(d) == key) {
            return Err(OrigamiError::bad_file(
                path,
                None,
                "cannot write: named for two outputs of one command",
            ));
        }
        Ok(scratch_path(path))
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
        // Innermost first; remove_dir refuses a folder that is not empty, which keeps
        // anything else put there.
        for d in self.made_dirs.iter().rev() {
            let _ = std::fs::remove_dir(d);
        }
    }
}

/// Refuses, before any work, one file named for two outputs of a command (as
/// [`OutputSet`] would once it stages the second).
pub fn check_distinct_outputs(paths: &[&Path]) -> Result<()> {
    let keys: Vec<PathBuf> = paths.iter().map(|p| dest_key(p)).collect();
    match (1..keys.len()).find(|&j| keys[..j].contains(&keys[j])) {
        Some(j) => Err(OrigamiError::bad_file(
            paths[j],
            None,
            "cannot write: named for two outputs of one command",
        )),
        None => Ok(()),
    }
}

/// `path` with its folder resolved, so that `a.json` and `./a.json` are one destination.
fn dest_key(path: &Path) -> PathBuf {
    let dir = parent_dir(path);
    let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    match path.file_name() {
        Some(name) => dir.join(name),
        None => dir,
    }
}

/// `e` with the scratch path `tmp` replaced by the destination the user named.
fn name_destination(e: OrigamiError, tmp: &Path, dest: &Path) -> OrigamiError {
    let text = |msg: String| msg.replace(&*tmp.to_string_lossy(), &dest.to_string_lossy());
    match e {
        OrigamiError::Io { path, source } if path == tmp => OrigamiError::io(dest, source),
        OrigamiError::BadFile { path, key, msg } => OrigamiError::BadFile {
            path: if path == tmp {
                dest.to_path_buf()
            } else {
                path
            },
            key,
            msg: text(msg),
        },
        OrigamiError::InvalidInput(msg) => OrigamiError::InvalidInput(text(msg)),
        OrigamiError::Numerical(msg) => OrigamiError::Numerical(text(msg)),
        OrigamiError::Env(msg) => OrigamiError::Env(text(msg)),
        other => other,
    }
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

    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn an_output_set_publishes_all_files_at_commit_and_none_before() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join("b.json"), b"old b").unwrap();
        let mut set = OutputSet::new();
        set.add(&d.join("a.npz"), b"new a").unwrap();
        set.add_with(&d.join("b.json"), |f| f.write_all(b"new b"))
            .unwrap();
        set.add_written(&d.join("c.png"), |p| write_atomic(p, b"new c"))
            .unwrap();
        // Staged, not published: the old file is untouched and the new ones are hidden.
        assert_eq!(std::fs::read(d.join("b.json")).unwrap(), b"old b");
        assert!(!d.join("a.npz").exists() && !d.join("c.png").exists());
        let paths: Vec<_> = set.paths().map(Path::to_path_buf).collect();
        assert_eq!(set.commit().unwrap(), paths);
        assert_eq!(names(d), ["a.npz", "b.json", "c.png"]);
        assert_eq!(std::fs::read(d.join("a.npz")).unwrap(), b"new a");
        assert_eq!(std::fs::read(d.join("b.json")).unwrap(), b"new b");
        assert_eq!(std::fs::read(d.join("c.png")).unwrap(), b"new c");
    }

    #[test]
    fn an_output_set_that_fails_part_way_keeps_the_old_files_and_leaves_nothing_new() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join("truth.json"), b"old").unwrap();
        std::fs::create_dir(d.join("taken.png")).unwrap();
        let sub = d.join("new").join("figs");
        // A write that fails, a destination that is a folder, a writer that fails on its
        // path (named by the destination, not the scratch file), and a panic: each leaves
        // the folder as it was, the folders the set made removed again.
        type Fail = fn(&mut OutputSet, &Path) -> Result<()>;
        let failures: [Fail; 4] = [
            |s, d| {
                s.add_with(&d.join("test.npz"), |_| {
                    Err(std::io::Error::other("disk full"))
                })
            },
            |s, d| s.add(&d.join("taken.png"), b"x"),
            |s, d| {
                s.add_written(&d.join("q.json"), |p| {
                    Err(OrigamiError::io(p, std::io::Error::other("boom")))
                })
            },
            |_, _| panic!("mid-way"),
        ];
        for fail in failures {
            let r = std::panic::catch_unwind(|| {
                let mut set = OutputSet::new();
                set.add(&d.join("demo.npz"), b"new").unwrap();
                set.add(&d.join("truth.json"), b"new").unwrap();
                set.create_dir_all(&sub).unwrap();
                set.add(&sub.join("mad.png"), b"new").unwrap();
                let e = fail(&mut set, d).unwrap_err();
                assert!(!e.to_string().contains(".tmp"), "{e}");
                e
            });
            if let Ok(e) = &r {
                let named = ["test.npz", "taken.png", "q.json"];
                assert!(named.iter().any(|n| e.to_string().contains(n)), "{e}");
            }
            assert_eq!(names(d), ["taken.png", "truth.json"], "{r:?}");
            assert_eq!(std::fs::read(d.join("truth.json")).unwrap(), b"old");
        }
        // One destination named twice is refused (the second would silently win).
        let mut set = OutputSet::new();
        set.add(&d.join("m.json"), b"1").unwrap();
        let e = set.add(&d.join(".").join("m.json"), b"2").unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("two outputs"),
            "{e}"
        );
        drop(set);
        assert_eq!(names(d), ["taken.png", "truth.json"]);
        let e = check_output_files_in(d, ["ok.png", "taken.png"]).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("taken.png"),
            "{e}"
        );
        assert!(check_output_files_in(&sub, ["taken.png"]).is_ok());
    }
}
