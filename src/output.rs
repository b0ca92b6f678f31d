//! Atomic file output: write to a temporary file beside the target, then rename, so that a
//! failure never leaves a half-written file and never clobbers what was there.
//!
//! Temporaries are named `.NAME.tmpPID[EXT]` (files) and `.NAME.tmpPID` (staged directories,
//! [`StagedDir`]). Every temporary in progress is held in a process-wide registry; the
//! command line's signal handler ([`install_signal_cleanup`]) removes them on SIGINT or
//! SIGTERM before exiting with 130 or 143. Each write also removes stale temporaries of the
//! same target left by a process that no longer runs (checked in `/proc`).

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Temporaries in progress (files and staged directories). Held locked while a temporary
/// is renamed into place, so that the signal handler never removes half of a commit.
static TEMPS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn temps() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    TEMPS.lock().unwrap_or_else(|e| e.into_inner())
}

fn register(p: &Path) {
    temps().push(p.to_path_buf());
}

fn unregister_locked(list: &mut Vec<PathBuf>, p: &Path) {
    list.retain(|q| q != p);
}

/// The temporaries in progress now (for tests and diagnostics).
pub fn pending_temporaries() -> Vec<PathBuf> {
    temps().clone()
}

/// Remove every registered temporary (file or directory); returns how many were removed.
/// The registry stays locked afterwards only for the duration of the call.
pub fn remove_pending_temporaries() -> usize {
    let mut list = temps();
    let mut n = 0;
    for p in list.drain(..) {
        let ok = if p.is_dir() {
            std::fs::remove_dir_all(&p).is_ok()
        } else {
            std::fs::remove_file(&p).is_ok()
        };
        n += ok as usize;
    }
    n
}

/// Handle SIGINT and SIGTERM for the command line: remove the temporaries in progress, say
/// so on stderr, and exit with 128 + the signal (130, 143). Call once, from `main`.
pub fn install_signal_cleanup() {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
        eprintln!("sinfonia: warning: cannot install the SIGINT/SIGTERM handler; an interrupt may leave temporary files");
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            let n = remove_pending_temporaries();
            let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
            let what = if n == 0 {
                String::new()
            } else {
                format!("; removed {n} temporary output(s)")
            };
            eprintln!("sinfonia: interrupted by {name}{what}");
            std::process::exit(128 + sig);
        }
    });
}

/// The directory that holds `path` (`.` for a bare name).
fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Whether process `pid` is alive, where `/proc` can tell (`None` where it cannot).
fn pid_alive(pid: u32) -> Option<bool> {
    if !Path::new("/proc/self").exists() {
        return None;
    }
    Some(Path::new(&format!("/proc/{pid}")).exists())
}

/// Remove temporaries `.NAME.tmpPID*` beside `path` whose process no longer runs (files and
/// staged directories of our own naming only; a live PID's, ours included, are kept).
pub fn remove_stale_temporaries(path: &Path) {
    let Some(name) = path.file_name() else { return };
    let prefix = format!(".{}.tmp", name.to_string_lossy());
    let Ok(rd) = std::fs::read_dir(parent_dir(path)) else {
        return;
    };
    for e in rd.flatten() {
        let f = e.file_name();
        let f = f.to_string_lossy();
        let Some(rest) = f.strip_prefix(&prefix) else {
            continue;
        };
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        let Ok(pid) = digits.parse::<u32>() else {
            continue;
        };
        // what follows the PID may only be an extension (`.png`), nothing else of ours
        let tail = &rest[digits.len()..];
        if !(tail.is_empty() || (tail.starts_with('.') && !tail[1..].contains('.'))) {
            continue;
        }
        if pid == std::process::id() || pid_alive(pid) != Some(false) {
            continue;
        }
        let p = e.path();
        let _ = if p.is_dir() {
            std::fs::remove_dir_all(&p)
        } else {
            std::fs::remove_file(&p)
        };
    }
}

/// Refuse a target that exists read-only (a rename would silently replace it).
fn refuse_read_only(path: &Path) -> Result<()> {
    if let Ok(m) = std::fs::metadata(path) {
        if m.is_file() && m.permissions().readonly() {
            return Err(Error::msg(format!(
                "cannot write {}: it exists and is read-only (make it writable or remove it first)",
                path.display()
            )));
        }
    }
    Ok(())
}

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
/// failure the temporary file is removed and `path` is left as it was. A read-only `path`
/// is refused.
pub fn atomic_write_with(
    path: &Path,
    ext: &str,
    produce: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let dir = parent_dir(path);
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
    refuse_read_only(path)?;
    remove_stale_temporaries(path);
    let tmp = dir.join(format!(
        ".{}.tmp{}{ext}",
        name.to_string_lossy(),
        std::process::id()
    ));
    register(&tmp);
    let res = produce(&tmp);
    let mut list = temps();
    let res = res.and_then(|_| {
        std::fs::rename(&tmp, path)
            .map_err(|e| Error::msg(format!("cannot write {}: {e}", path.display())))
    });
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    unregister_locked(&mut list, &tmp);
    res
}

/// Check early that `path` could be written (its directory exists and is writable, and it
/// is not a directory or a read-only file), so that a long computation does not end in an
/// unwritable path.
pub fn check_writable(path: &Path) -> Result<()> {
    let dir = parent_dir(path);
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
    refuse_read_only(path)?;
    let probe = dir.join(format!(".sinfonia-probe{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(Error::msg(format!("cannot write {}: {e}", path.display()))),
    }
}

/// A path as compared for identity: canonical where it (or its directory) exists.
fn identity(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    match (parent_dir(p).canonicalize(), p.file_name()) {
        (Ok(d), Some(n)) => d.join(n),
        _ => p.to_path_buf(),
    }
}

/// Refuse outputs that would overwrite an input, and two outputs that name the same file
/// (paths compared canonicalised where they exist, so `./x` and `x` and links agree).
pub fn refuse_overwrite_inputs(outputs: &[&Path], inputs: &[&Path]) -> Result<()> {
    let ins: Vec<PathBuf> = inputs.iter().map(|p| identity(p)).collect();
    let mut seen: Vec<(PathBuf, &Path)> = Vec::new();
    for o in outputs {
        let id = identity(o);
        if let Some(i) = ins.iter().position(|i| *i == id) {
            return Err(Error::msg(format!(
                "refusing to write {}: it is the input {}",
                o.display(),
                inputs[i].display()
            )));
        }
        if let Some((_, first)) = seen.iter().find(|(s, _)| *s == id) {
            return Err(Error::msg(format!(
                "refusing to write {} twice: {} and {} name the same file",
                id.display(),
                first.display(),
                o.display()
            )));
        }
        seen.push((id, o));
    }
    Ok(())
}

/// A set of output files that appears whole or not at all: the files are written into a
/// temporary sibling directory `.DIR.tmpPID` ([`StagedDir::path`]), which
/// [`StagedDir::commit`] renames onto `DIR`. Dropped uncommitted (an error, a panic) or
/// interrupted by a signal, the staged directory is removed and `DIR` is left as it was.
///
/// Where `DIR` exists already, it is replaced only at the commit: the staged files replace
/// those of the same names, and every other entry of the old `DIR` (files the run did not
/// write) is kept, moved into the new one.
pub struct StagedDir {
    target: PathBuf,
    tmp: PathBuf,
    done: bool,
}

impl StagedDir {
    /// Stage the directory `target` (its parent must exist; `target` itself may not exist
    /// or must be a directory).
    pub fn new(target: &Path) -> Result<Self> {
        let dir = parent_dir(target);
        let name = target.file_name().ok_or_else(|| {
            Error::msg(format!(
                "cannot write {}: not a directory name",
                target.display()
            ))
        })?;
        if !dir.is_dir() {
            return Err(Error::msg(format!(
                "cannot write {}: directory {} does not exist",
                target.display(),
                dir.display()
            )));
        }
        if target.exists() && !target.is_dir() {
            return Err(Error::msg(format!(
                "cannot write {}: it exists and is not a directory",
                target.display()
            )));
        }
        remove_stale_temporaries(target);
        let tmp = dir.join(format!(
            ".{}.tmp{}",
            name.to_string_lossy(),
            std::process::id()
        ));
        if tmp.exists() {
            let _ = std::fs::remove_dir_all(&tmp);
        }
        register(&tmp);
        if let Err(e) = std::fs::create_dir(&tmp) {
            unregister_locked(&mut temps(), &tmp);
            return Err(Error::msg(format!(
                "cannot write {}: {e}",
                target.display()
            )));
        }
        Ok(StagedDir {
            target: target.to_path_buf(),
            tmp,
            done: false,
        })
    }

    /// Where the files go until the commit.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The staged path of file `name`.
    pub fn file(&self, name: &str) -> PathBuf {
        self.tmp.join(name)
    }

    /// The final directory.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Put the staged set in place (see the type's notes on a pre-existing `DIR`). On an
    /// error `DIR` is left as it was and the staged directory is removed.
    pub fn commit(mut self) -> Result<()> {
        let mut list = temps();
        let res = self.swap();
        if res.is_err() {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
        unregister_locked(&mut list, &self.tmp);
        self.done = true;
        res
    }

    fn swap(&self) -> Result<()> {
        let err =
            |e: std::io::Error| Error::msg(format!("cannot write {}: {e}", self.target.display()));
        if !self.target.exists() {
            return std::fs::rename(&self.tmp, &self.target).map_err(err);
        }
        // keep the old entries that the run did not write: move them into the staged set
        let mut moved: Vec<PathBuf> = Vec::new();
        let undo = |moved: &[PathBuf]| {
            for n in moved {
                let _ = std::fs::rename(self.tmp.join(n), self.target.join(n));
            }
        };
        for e in std::fs::read_dir(&self.target).map_err(err)?.flatten() {
            let n = PathBuf::from(e.file_name());
            if self.tmp.join(&n).exists() {
                continue;
            }
            if let Err(e) = std::fs::rename(e.path(), self.tmp.join(&n)) {
                undo(&moved);
                return Err(err(e));
            }
            moved.push(n);
        }
        let name = self.target.file_name().unwrap_or_default();
        let old = parent_dir(&self.target).join(format!(
            ".{}.old{}",
            name.to_string_lossy(),
            std::process::id()
        ));
        if let Err(e) = std::fs::rename(&self.target, &old) {
            undo(&moved);
            return Err(err(e));
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.target) {
            let _ = std::fs::rename(&old, &self.target);
            undo(&moved);
            return Err(err(e));
        }
        // what is left in the old directory: the previous versions of the replaced files
        let _ = std::fs::remove_dir_all(&old);
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.done {
            let mut list = temps();
            let _ = std::fs::remove_dir_all(&self.tmp);
            unregister_locked(&mut list, &self.tmp);
        }
    }
}

/// A keyed binary blob of f64 values: `MAGIC(8) | key length (u64 LE) | key | n (u64 LE) |
/// n f64 LE | FNV-1a 64 of everything before`. Used by the J2K cache and the learned arms'
/// weight files; a blob written under another key, truncated or corrupted does not read.
pub mod blob {
    use crate::error::{Error, Result};
    use std::path::Path;

    /// FNV-1a, 64 bit.
    pub fn fnv1a(bytes: &[u8]) -> u64 {
        let mut h: u64 = 0xcbf29ce484222325;
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
        h
    }

    /// The bytes of a blob.
    pub fn bytes(magic: &[u8; 8], key: &str, data: &[f64]) -> Vec<u8> {
        let mut b = Vec::with_capacity(32 + key.len() + 8 * data.len());
        b.extend_from_slice(magic);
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

    /// Parse blob bytes into `(key, data)`; `what` names the source in errors.
    pub fn parse(b: &[u8], magic: &[u8; 8], what: &str) -> Result<(String, Vec<f64>)> {
        let bad = |why: &str| Error::msg(format!("{what}: {why}"));
        if b.len() < 32 || &b[..8] != magic {
            return Err(bad(&format!(
                "not a {} file (magic differs)",
                String::from_utf8_lossy(magic)
            )));
        }
        let (body, tail) = b.split_at(b.len() - 8);
        let ck = u64::from_le_bytes(tail.try_into().map_err(|_| bad("truncated"))?);
        if fnv1a(body) != ck {
            return Err(bad("checksum mismatch (truncated or corrupted)"));
        }
        let kl = u64::from_le_bytes(body[8..16].try_into().map_err(|_| bad("truncated"))?) as usize;
        if body.len() < 24 + kl {
            return Err(bad("truncated key"));
        }
        let key =
            String::from_utf8(body[16..16 + kl].to_vec()).map_err(|_| bad("key is not UTF-8"))?;
        let n = u64::from_le_bytes(
            body[16 + kl..24 + kl]
                .try_into()
                .map_err(|_| bad("truncated"))?,
        ) as usize;
        let rest = &body[24 + kl..];
        if rest.len() != 8 * n {
            return Err(bad(&format!(
                "length {} does not match its count {n}",
                rest.len() / 8
            )));
        }
        let data = rest
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        Ok((key, data))
    }

    /// Read the blob at `path` written under `key`.
    pub fn read(path: &Path, magic: &[u8; 8], key: &str) -> Result<Vec<f64>> {
        let what = path.display().to_string();
        let b = std::fs::read(path).map_err(|e| Error::msg(format!("cannot read {what}: {e}")))?;
        let (k, data) = parse(&b, magic, &what)?;
        if k != key {
            return Err(Error::msg(format!(
                "{what}: written for another configuration (key {k:?}, expected {key:?})"
            )));
        }
        Ok(data)
    }
}
