//! The J2K disk cache: training data and fits stored under a key of all their inputs; a
//! corrupt or mismatched file (magic, key, length, checksum) reads as absent.

use super::train::{J2kConfig, CODE_VERSION, RCOND, TRUTH_ORDER, TRUTH_SUBSTEPS};
use crate::error::{Error, Result};
use crate::output::{atomic_write, blob};
use crate::physics::system::{ForceLaw, System};
use std::path::{Path, PathBuf};

impl J2kConfig {
    /// The cache directory: the `cache_dir` field, else the default described there.
    pub(super) fn cache_dir(&self) -> PathBuf {
        match &self.cache_dir {
            Some(d) => d.clone(),
            None => {
                let env = |k: &str| {
                    std::env::var_os(k)
                        .filter(|v| !v.is_empty())
                        .map(PathBuf::from)
                };
                env("SINFONIA_CACHE")
                    .or_else(|| env("XDG_CACHE_HOME").map(|d| d.join("sinfonia")))
                    .or_else(|| env("HOME").map(|d| d.join(".cache").join("sinfonia")))
                    .unwrap_or_else(|| std::env::temp_dir().join("sinfonia-cache"))
            }
        }
    }
}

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
        eprintln!(
            "sinfonia: warning: the J2K cache is not usable ({e}); J2K trains without it (set SINFONIA_CACHE to a writable directory)"
        );
    }
}

/// Cache file paths `(data, fit)` of a training configuration.
pub fn cache_paths(sys: &System, law: &ForceLaw<f64>, cfg: &J2kConfig) -> (PathBuf, PathBuf) {
    let (dk, fk) = keys(sys, law, cfg);
    let dir = cfg.cache_dir();
    (
        dir.join(format!("j2k-data-{:016x}.bin", blob::fnv1a(dk.as_bytes()))),
        dir.join(format!("j2k-fit-{:016x}.bin", blob::fnv1a(fk.as_bytes()))),
    )
}

pub(super) fn keys(sys: &System, law: &ForceLaw<f64>, cfg: &J2kConfig) -> (String, String) {
    let a = &cfg.annulus;
    let data = format!(
        "{CODE_VERSION};truth=taylor{TRUTH_ORDER}x{TRUTH_SUBSTEPS};sys={:?};law={:?};n={};seed={};h={:016x};ann={:016x},{:016x},{:016x},{:016x}",
        sys,
        law,
        cfg.n_train,
        cfg.seed,
        cfg.h.to_bits(),
        a.r_lo.to_bits(),
        a.r_hi.to_bits(),
        a.pr_half.to_bits(),
        a.pt_half.to_bits()
    );
    let fit = format!("{data};degree={};rcond={:e}", cfg.degree, RCOND);
    (data, fit)
}
