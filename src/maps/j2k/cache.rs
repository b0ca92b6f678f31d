//! The J2K disk cache: training data and fits stored under a key of all their inputs; a
//! corrupt or mismatched file (magic, key, length, checksum) reads as absent.

use super::train::{J2kConfig, CODE_VERSION, RCOND, TRUTH_ORDER, TRUTH_SUBSTEPS};
use crate::error::{Error, Result};
use crate::output::atomic_write;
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

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

const MAGIC: &[u8; 8] = b"SJ2KCAC1";

fn blob_bytes(key: &str, data: &[f64]) -> Vec<u8> {
    let mut b = Vec::with_capacity(32 + key.len() + 8 * data.len());
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&(key.len() as u64).to_le_bytes());
    b.extend_from_slice(key.as_bytes());
    b.extend_from_slice(&(data.len() as u64).to_le_bytes());
    for v in data {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let ck = fnv1a(&b);
    b.extend_from_slice(&ck.to_le_bytes());
    b
}

/// Read a cache blob; `None` when absent, corrupt, or written under another key.
pub(super) fn read_blob(path: &Path, key: &str) -> Option<Vec<f64>> {
    let b = std::fs::read(path).ok()?;
    if b.len() < 32 || &b[..8] != MAGIC {
        return None;
    }
    let (body, tail) = b.split_at(b.len() - 8);
    if fnv1a(body) != u64::from_le_bytes(tail.try_into().ok()?) {
        return None;
    }
    let kl = u64::from_le_bytes(body[8..16].try_into().ok()?) as usize;
    if body.len() < 24 + kl || &body[16..16 + kl] != key.as_bytes() {
        return None;
    }
    let n = u64::from_le_bytes(body[16 + kl..24 + kl].try_into().ok()?) as usize;
    let rest = &body[24 + kl..];
    if rest.len() != 8 * n {
        return None;
    }
    Some(
        rest.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect(),
    )
}

/// Write a cache blob. A failure is returned and, the first time in a process, also warned
/// of on stderr (the J2K map still works: it trains again next time).
pub(super) fn write_blob(dir: &Path, path: &Path, key: &str, data: &[f64]) -> Result<()> {
    let res = std::fs::create_dir_all(dir)
        .map_err(|e| Error::msg(format!("cannot create cache dir {}: {e}", dir.display())))
        .and_then(|_| atomic_write(path, &blob_bytes(key, data)));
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
        dir.join(format!("j2k-data-{:016x}.bin", fnv1a(dk.as_bytes()))),
        dir.join(format!("j2k-fit-{:016x}.bin", fnv1a(fk.as_bytes()))),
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
