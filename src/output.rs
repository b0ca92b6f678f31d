//! Atomic file output: write to a temporary file beside the target, then rename, so that a
//! failure never leaves a half-written file and never clobbers what was there.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` atomically (temporary file in the same directory, then rename).
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic_write_with(path, "", |tmp| {
        (|| -> std::io::Result<()> {
            let mut f = std::fs::File::create(tmp)?;
            f.write_all(bytes)?;
            f.sync_all()
        })()
        .map_err(|e| Error::msg(format!("cannot write {}: {e}", path.display())))
    })
}

/// Let `produce` write a temporary file beside `path` (its name ends in `ext`, e.g. `.png`
/// for an encoder that picks the format by extension), then rename it onto `path`; on any
/// failure the temporary file is removed and `path` is left as it was.
pub fn atomic_write_with(
    path: &Path,
    ext: &str,
    produce: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(Error::msg(format!(
            "cannot write {}: directory {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    let name = path
        .file_name()
        .ok_or_else(|| Error::msg(format!("cannot write {}: not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}{ext}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let res = produce(&tmp).and_then(|_| {
        std::fs::rename(&tmp, path)
            .map_err(|e| Error::msg(format!("cannot write {}: {e}", path.display())))
    });
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    res
}

/// Check early that `path` could be written (its directory exists and is writable), so that
/// a long computation does not end in an unwritable path.
pub fn check_writable(path: &Path) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    if path.is_dir() {
        return Err(Error::msg(format!(
            "cannot write {}: it is a directory",
            path.display()
        )));
    }
    if !dir.is_dir() {
        return Err(Error::msg(format!(
            "cannot write {}: directory {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    let probe = dir.join(format!(".sinfonia-probe{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(Error::msg(format!("cannot write {}: {e}", path.display()))),
    }
}
