//! Atomic writes and checked reads.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::DataError;

/// The folder a path lives in (`.` for a bare file name).
pub(crate) fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Writes `bytes` to `path` atomically: the bytes go to a temporary file in the
/// same folder, which is flushed to disk (`fsync`) and then renamed over `path`.
/// A reader sees either the old file or the complete new one, never a partial
/// write; on any error the temporary file is removed and `path` is untouched.
/// The file gets mode `0644` on Unix (the temporary file's is `0600`). This is
/// the workspace's one atomic write: the CLI, the figures (lasesom-viz) and
/// the checkpoints all call it.
///
/// # Errors
/// [`DataError::NotFound`] when the parent folder does not exist,
/// [`DataError::NotADirectory`] when it is a file, [`DataError::NotAFile`] when
/// `path` is an existing folder, [`DataError::Io`] for any other failure.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Like [`write_atomic`], but the content is streamed by `write` into a
/// buffered writer on the temporary file, so large outputs need not be built
/// in memory first. When `write` fails, the temporary file is deleted, `path`
/// is left as it was, and the error is returned as [`DataError::Io`].
///
/// # Errors
/// As [`write_atomic`], plus the error returned by `write`.
pub fn write_atomic_with<F>(path: &Path, write: F) -> Result<(), DataError>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    let dir = parent_dir(path);
    match fs::metadata(&dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(DataError::NotFound { path: dir })
        }
        Err(e) => return Err(DataError::io(dir, "inspect folder", e)),
        Ok(m) if !m.is_dir() => return Err(DataError::NotADirectory { path: dir }),
        Ok(_) => {}
    }
    if path.is_dir() {
        return Err(DataError::NotAFile {
            path: path.to_path_buf(),
        });
    }
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|e| DataError::io(path, "create a temporary file for", e))?;
    {
        let mut buf = std::io::BufWriter::new(tmp.as_file_mut());
        write(&mut buf).map_err(|e| DataError::io(path, "write", e))?;
        buf.flush().map_err(|e| DataError::io(path, "write", e))?;
    }
    tmp.as_file()
        .sync_all()
        .map_err(|e| DataError::io(path, "sync", e))?;
    // Temporary files are created private (0600); an output is an ordinary file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(fs::Permissions::from_mode(0o644))
            .map_err(|e| DataError::io(path, "set the permissions of", e))?;
    }
    // On failure `persist` hands the temporary file back; dropping it deletes it.
    tmp.persist(path)
        .map_err(|e| DataError::io(path, "rename the temporary file onto", e.error))?;
    sync_dir(&dir);
    Ok(())
}

/// Flushes a folder's entries to disk (best effort; a no-op where folders
/// cannot be opened, as on Windows).
pub(crate) fn sync_dir(dir: &Path) {
    if let Ok(f) = fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// Checks that `path` is a readable, non-empty file before it is opened,
/// mapping "missing", "is a folder" and "0 bytes" to their dedicated errors.
pub(crate) fn check_file(path: &Path) -> Result<(), DataError> {
    match fs::metadata(path) {
        Err(e) => Err(DataError::io(path, "read", e)),
        Ok(m) if m.is_dir() => Err(DataError::NotAFile {
            path: path.to_path_buf(),
        }),
        Ok(m) if m.len() == 0 => Err(DataError::EmptyFile {
            path: path.to_path_buf(),
        }),
        Ok(_) => Ok(()),
    }
}

/// Reads a whole file, mapping "missing", "is a folder" and "0 bytes" to their
/// dedicated errors.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, DataError> {
    check_file(path)?;
    let bytes = fs::read(path).map_err(|e| DataError::io(path, "read", e))?;
    if bytes.is_empty() {
        return Err(DataError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    Ok(bytes)
}
