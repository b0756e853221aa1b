//! Output folders: validated up front, files written atomically (temporary file in
//! the same folder, then rename), so an interrupted run never leaves a half-written
//! file behind; a command that fails removes what it created ([`with_out_dir`]).

use crate::error::bail;
use crate::error::{Context, Result};
use serde::Serialize;
use std::collections::BTreeSet;
use std::ffi::OsString;
use std::fs;
use std::path::{Path, PathBuf};

/// Makes sure `dir` can be used as an output folder: creates it (and its parents)
/// when missing; fails when it exists and is not a folder.
pub fn prepare_out_dir(dir: &Path) -> Result<PathBuf> {
    if dir.exists() && !dir.is_dir() {
        bail!("output path {} exists and is not a folder", dir.display());
    }
    fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output folder {}", dir.display()))?;
    Ok(dir.to_path_buf())
}

/// What an output folder held before a command ran, to undo the command's
/// outputs when it fails.
#[derive(Debug)]
pub struct OutDirGuard {
    dir: PathBuf,
    /// The topmost folder this command created (the folder itself or an ancestor).
    created: Option<PathBuf>,
    /// Entries of the folder before the command (when it existed).
    before: BTreeSet<OsString>,
}

impl OutDirGuard {
    /// Checks `dir` as [`prepare_out_dir`] does, creates it, and remembers what
    /// was there.
    ///
    /// # Errors
    /// `dir` is a file, or cannot be created or listed.
    pub fn new(dir: &Path) -> Result<Self> {
        if dir.exists() && !dir.is_dir() {
            bail!("output path {} exists and is not a folder", dir.display());
        }
        // the topmost missing ancestor (removed again on failure)
        let mut created = None;
        let mut p = Some(dir);
        while let Some(q) = p {
            if q.as_os_str().is_empty() || q.exists() {
                break;
            }
            created = Some(q.to_path_buf());
            p = q.parent();
        }
        let before = if created.is_none() {
            fs::read_dir(dir)
                .with_context(|| format!("cannot list output folder {}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.file_name()))
                .collect()
        } else {
            BTreeSet::new()
        };
        prepare_out_dir(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            created,
            before,
        })
    }

    /// The output folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Removes what the command created: the folder (and created parents) when it
    /// did not exist, else the entries that were not there before. Files that
    /// existed before and were overwritten stay overwritten.
    pub fn rollback(&self) {
        if let Some(top) = &self.created {
            let _ = fs::remove_dir_all(top);
            return;
        }
        if let Ok(rd) = fs::read_dir(&self.dir) {
            for e in rd.flatten() {
                if self.before.contains(&e.file_name()) {
                    continue;
                }
                let p = e.path();
                let _ = if p.is_dir() && !p.is_symlink() {
                    fs::remove_dir_all(&p)
                } else {
                    fs::remove_file(&p)
                };
            }
        }
    }
}

/// Runs `f` with the output folder `dir` created; when `f` fails, removes what it
/// created (see [`OutDirGuard::rollback`]), so a failed command leaves no partial
/// output behind.
///
/// # Errors
/// `dir` unusable (a file, not creatable), or the error of `f`.
pub fn with_out_dir<T>(dir: &Path, f: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let guard = OutDirGuard::new(dir)?;
    let r = f(guard.dir());
    if r.is_err() {
        guard.rollback();
    }
    r
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, fsync,
/// rename: [`lasesom_data::write_atomic`]).
///
/// # Errors
/// When the folder is missing or not writable; the message names the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(lasesom_data::write_atomic(path, bytes)?)
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let mut s = serde_json::to_string_pretty(value).context("serialising JSON")?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}
