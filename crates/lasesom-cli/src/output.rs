//! Output folders: validated up front, files written atomically (temporary file in
//! the same folder, then rename), so an interrupted run never leaves a half-written
//! file behind.

use anyhow::{bail, Context, Result};
use serde::Serialize;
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
