//! Helpers shared by the workspace's tests (a dev-dependency only; nothing in
//! it ships).
//!
//! # Python
//! Some tests check lasesom against numpy, scikit-learn or the safetensors
//! script. They find their interpreter with [`python_with`]:
//! * `$LASESOM_PYTHON` when it is set (`scripts/test` sets it to the venv it
//!   makes), otherwise
//! * `.venv/bin/python` in the repository (what `scripts/test` makes).
//!
//! When that interpreter is missing or lacks a module:
//! * with the environment variable `CI` set (to anything but `""`, `0` or
//!   `false`), the test **fails** with a message that says how to make the venv;
//! * otherwise it prints a `skipped: …` line on stderr and the test returns
//!   early, so that a bare `cargo test` works on a machine without Python.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root (two levels above this crate).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The interpreter the tests use: `$LASESOM_PYTHON`, else `.venv/bin/python`
/// in the repository (which need not exist).
pub fn python_path() -> PathBuf {
    match std::env::var_os("LASESOM_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => repo_root().join(".venv/bin/python"),
    }
}

/// Whether the environment variable `CI` is set to a true value.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !matches!(v.trim(), "" | "0" | "false" | "FALSE" | "False"))
}

/// Why `python` cannot run a test that imports `modules`, or `None` when it can.
fn missing(python: &Path, modules: &[&str]) -> Option<String> {
    let import = format!("import {}", modules.join(", "));
    match Command::new(python).args(["-c", &import]).output() {
        Err(e) => Some(format!("cannot run {}: {e}", python.display())),
        Ok(o) if !o.status.success() => Some(format!(
            "{} fails on `{import}`: {}",
            python.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    }
}

/// The Python interpreter for the test `test`, which imports `modules`, or
/// `None` (after a `skipped:` line on stderr) when there is none outside CI.
///
/// # Panics
/// When the interpreter is missing or lacks a module and [`in_ci`] holds: in CI
/// a test that needs Python fails instead of skipping.
pub fn python_with(test: &str, modules: &[&str]) -> Option<PathBuf> {
    let python = python_path();
    let why = missing(&python, modules)?;
    let fix = "run `bash scripts/test` (it makes .venv with numpy, scikit-learn and \
               safetensors) or set LASESOM_PYTHON";
    if in_ci() {
        panic!("{test}: needs Python with {modules:?}, but {why}; CI is set, so this fails instead of skipping; {fix}");
    }
    eprintln!("skipped: {test}: {why} ({fix})");
    None
}

/// Runs `python` with `args` and returns its stdout.
///
/// # Panics
/// When it cannot start or exits with an error (the message carries its
/// stderr).
pub fn run_python<I, S>(python: &Path, args: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let out = Command::new(python)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    assert!(
        out.status.success(),
        "{} failed: {}\n{}",
        python.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_interpreter_is_reported() {
        let why = missing(Path::new("/nonexistent/python"), &["numpy"]).unwrap();
        assert!(why.contains("/nonexistent/python"), "{why}");
    }
}
