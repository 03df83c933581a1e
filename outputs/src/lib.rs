//! # pendulum-outputs
//!
//! Output files that appear under their final name only when complete:
//! [`AtomicFile`] for one file, [`OutputSet`] for a command's outputs
//! committed all or nothing, and [`remove_temporaries`] for an interrupted
//! run. Every crate that writes a file uses it; it depends on none of them.
#![deny(missing_docs)]

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file that could not be created, written or renamed into place.
#[derive(Debug, thiserror::Error)]
#[error("{}: {error}", path.display())]
pub struct OutputError {
    /// The destination.
    pub path: PathBuf,
    /// The OS error; part of the message, not a separate `source()`, so
    /// that an error chain names it once.
    pub error: std::io::Error,
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, OutputError>;

/// A file written to a hidden temporary beside its destination and renamed
/// into place by [`AtomicFile::commit`]. Dropped without commit, the
/// temporary is deleted, so a failed run never leaves a partial file under
/// the final name.
#[derive(Debug)]
pub struct AtomicFile {
    tmp: tempfile::NamedTempFile,
    dest: PathBuf,
}

impl AtomicFile {
    /// Creates the temporary in the destination's folder (which must exist).
    pub fn create(dest: &Path) -> Result<Self> {
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !dir.is_dir() {
            return Err(OutputError { path: dest.to_path_buf(), error: std::io::Error::new(std::io::ErrorKind::NotFound, format!("folder {} does not exist", dir.display())) });
        }
        let tmp = tempfile::Builder::new()
            .prefix(".pendulum-")
            .suffix(".part")
            .tempfile_in(&dir)
            .map_err(|error| OutputError { path: dest.to_path_buf(), error })?;
        track_temporary(tmp.path());
        Ok(Self { tmp, dest: dest.to_path_buf() })
    }

    /// The open temporary file.
    pub fn file(&mut self) -> &mut File {
        self.tmp.as_file_mut()
    }

    /// A second handle on the temporary (for writers that take ownership).
    pub fn reopen(&self) -> Result<File> {
        self.tmp.reopen().map_err(|error| OutputError { path: self.dest.clone(), error })
    }

    /// The final path.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Flushes to disk, makes the file world-readable (0644, like any file a
    /// tool writes; temporaries start private) and renames into place.
    pub fn commit(self) -> Result<()> {
        let dest = self.dest.clone();
        self.tmp.as_file().sync_all().map_err(|error| OutputError { path: dest.clone(), error })?;
        set_public(self.tmp.path()).map_err(|error| OutputError { path: dest.clone(), error })?;
        self.tmp.persist(&dest).map_err(|e| OutputError { path: dest, error: e.error })?;
        Ok(())
    }
}

/// Every temporary this process made, for [`remove_temporaries`].
static TEMPORARIES: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Remembers a temporary file or folder so that [`remove_temporaries`] can
/// delete it if the process is interrupted before it is renamed into place.
pub fn track_temporary(path: &Path) {
    TEMPORARIES.lock().unwrap_or_else(|p| p.into_inner()).push(path.to_path_buf());
}

/// Deletes every temporary still there (on Ctrl-C or SIGTERM, before the
/// process exits). Those already renamed into place are gone from their
/// temporary names, so only unfinished work is removed. Returns how many.
pub fn remove_temporaries() -> usize {
    let paths = std::mem::take(&mut *TEMPORARIES.lock().unwrap_or_else(|p| p.into_inner()));
    paths.iter().filter(|p| if p.is_dir() { std::fs::remove_dir_all(p).is_ok() } else { std::fs::remove_file(p).is_ok() }).count()
}

/// Writes a whole buffer atomically.
pub fn write_atomic(dest: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(dest)?;
    let path = dest.to_path_buf();
    {
        let mut w = BufWriter::new(f.file());
        w.write_all(bytes).and_then(|_| w.flush()).map_err(|error| OutputError { path, error })?;
    }
    f.commit()
}

/// Gives a finished output the usual permissions: 0644 for files, 0755 for folders.
pub fn set_public(path: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let mode = if path.is_dir() { 0o755 } else { 0o644 };
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
}

/// Several outputs of one command, committed all or nothing: each is written
/// to a hidden temporary in its destination's folder
/// ([`OutputSet::stage`]), and only when every one is complete does
/// [`OutputSet::commit`] rename them all into place. Dropped without commit
/// (an error on a later output, a panic), every temporary is deleted; on
/// Ctrl-C or SIGTERM, [`remove_temporaries`] deletes them.
#[derive(Debug, Default)]
pub struct OutputSet {
    staged: Vec<(tempfile::TempPath, PathBuf)>,
}

impl OutputSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves a temporary for `dest` and returns its path, which keeps
    /// `dest`'s extension (video and image writers choose their format by
    /// it). Write the output there by any means; the folder must exist.
    pub fn stage(&mut self, dest: &Path) -> Result<PathBuf> {
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let io = |error| OutputError { path: dest.to_path_buf(), error };
        if !dir.is_dir() {
            return Err(io(std::io::Error::new(std::io::ErrorKind::NotFound, format!("folder {} does not exist", dir.display()))));
        }
        let ext = dest.extension().and_then(|e| e.to_str()).map(|e| format!(".{e}")).unwrap_or_default();
        let tmp = tempfile::Builder::new().prefix(".pendulum-").suffix(&format!(".part{ext}")).tempfile_in(&dir).map_err(io)?;
        let path = tmp.into_temp_path();
        track_temporary(&path);
        let p = path.to_path_buf();
        self.staged.push((path, dest.to_path_buf()));
        Ok(p)
    }

    /// Stages a whole buffer.
    pub fn stage_bytes(&mut self, dest: &Path, bytes: &[u8]) -> Result<()> {
        let tmp = self.stage(dest)?;
        std::fs::write(&tmp, bytes).map_err(|error| OutputError { path: dest.to_path_buf(), error })
    }

    /// Flushes every temporary to disk, then renames each into place (0644).
    /// Nothing is renamed unless every temporary is complete and no
    /// destination is a folder.
    pub fn commit(self) -> Result<()> {
        for (tmp, dest) in &self.staged {
            let io = |error| OutputError { path: dest.clone(), error };
            if dest.is_dir() {
                return Err(io(std::io::Error::new(std::io::ErrorKind::IsADirectory, "is a folder")));
            }
            File::open(tmp).and_then(|f| f.sync_all()).map_err(io)?;
            set_public(tmp).map_err(io)?;
        }
        for (tmp, dest) in self.staged {
            tmp.persist(&dest).map_err(|e| OutputError { path: dest, error: e.error })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::OutputSet;

    #[test]
    fn a_set_commits_all_or_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let names = |d: &std::path::Path| std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect::<Vec<_>>();
        // the second output's destination is a folder: neither is written, no temporary is left
        std::fs::create_dir(dir.path().join("b.csv")).unwrap();
        let mut set = OutputSet::new();
        set.stage_bytes(&dir.path().join("a.csv"), b"1\n").unwrap();
        set.stage_bytes(&dir.path().join("b.csv"), b"2\n").unwrap();
        assert!(set.commit().is_err());
        assert_eq!(names(dir.path()), vec!["b.csv".to_string()]);
        // dropped before commit: nothing left
        let mut set = OutputSet::new();
        let tmp = set.stage(&dir.path().join("c.mkv")).unwrap();
        assert!(tmp.extension().unwrap() == "mkv" && tmp.exists());
        drop(set);
        assert_eq!(names(dir.path()), vec!["b.csv".to_string()]);
        // committed: both in place, readable, no temporary
        let mut set = OutputSet::new();
        set.stage_bytes(&dir.path().join("a.csv"), b"1\n").unwrap();
        set.stage_bytes(&dir.path().join("d.json"), b"{}").unwrap();
        set.commit().unwrap();
        let mut got = names(dir.path());
        got.sort();
        assert_eq!(got, vec!["a.csv", "b.csv", "d.json"]);
        assert_eq!(std::fs::read(dir.path().join("a.csv")).unwrap(), b"1\n");
    }
}
