//! The J2K disk cache: blobs stored under a key of all their inputs (the key and the paths
//! are built by the trainer, `cache_paths` in the training module); a corrupt or mismatched file
//! (magic, key, length, checksum) reads as absent.

use crate::error::{Error, Result};
use crate::output::{atomic_write, blob};
use std::path::Path;

const MAGIC: &[u8; 8] = b"SJ2KCAC1";

/// Read a cache blob; `None` when absent, corrupt, or written under another key.
pub(super) fn read_blob(path: &Path, key: &str) -> Option<Vec<f64>> {
    blob::read(path, MAGIC, key).ok()
}

/// Write a cache blob. A failure is returned and, the first time in a process, also warned
/// of on stderr (the J2K map still works: it trains again next time).
pub(super) fn write_blob(dir: &Path, path: &Path, key: &str, data: &[f64]) -> Result<()> {
    let res = std::fs::create_dir_all(dir)
        .map_err(|e| Error::msg(format!("cannot create cache dir {}: {e}", dir.display())))
        .and_then(|_| atomic_write(path, &blob::bytes(MAGIC, key, data)));
    if let Err(e) = &res {
        warn_once(e);
    }
    res
}

/// One stderr warning per process for an unusable cache directory.
fn warn_once(e: &Error) {
    static WARNED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if !WARNED.swap(true, std::sync::atomic::Ordering::Relaxed) {
        errln!(
            "sinfonia: warning: the J2K cache is not usable ({e}); J2K trains without it (set SINFONIA_CACHE to a writable directory)"
        );
    }
}
