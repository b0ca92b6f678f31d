//! File output that appears whole or not at all.
//!
//! - One file ([`atomic_write`], [`atomic_write_with`]): written to a temporary beside the
//!   target, then renamed onto it, so that a failure never leaves a half-written file and never
//!   clobbers what was there.
//! - A set of files ([`FileSet`]): every file staged beside its target first, then all renamed
//!   together at [`FileSet::commit`]; an error or a signal before the commit leaves every
//!   target as it was.
//! - A directory of files ([`StagedDir`]): staged in a hidden directory, committed together.
//!   An existing directory is written into (never replaced: its mode, owner and other files
//!   stay); a new one appears in one rename.
//! - Character devices and FIFOs (`--json /dev/null`, `--out fifo`) are written through (opened
//!   and written, never renamed over or replaced by a regular file), as Unix tools do; a FIFO's
//!   write waits for its reader. As a directory output they are refused, and so are block
//!   devices and sockets everywhere.
//!
//! Temporaries are named `.NAME.tmpPID[EXT]` (files), `.NAME.tmpPID` (a new directory's stage)
//! and `DIR/.sinfonia-stage.tmpPID` (an existing directory's stage). Every temporary in progress
//! is held in a process-wide registry; the command line's signal handler
//! ([`install_signal_cleanup`]) removes them on SIGINT or SIGTERM before exiting with 130 or 143.
//! Each write also removes stale temporaries of the same target left by a process that no
//! longer runs (checked in `/proc`).
//!
//! Signals and writes: every creation, write and commit of a temporary runs inside the *write
//! gate*. The signal handler closes the gate (no write starts any more), waits for the writes in
//! flight to finish (at most 5 s), and only then removes the temporaries, so that it never races
//! a thread that is creating one (which used to leave an empty staged directory behind) and
//! never interrupts a commit half-way: a set is either committed whole before the exit or not at
//! all. A write through to a FIFO is outside the gate (its reader may never come).
//!
//! What is not atomic: committing a set of several files is one rename per file, done in a row
//! with the previous versions kept as hard links (`.NAME.bakPID` beside each replaced file) and
//! restored if a rename fails. Only a crash of the machine or a SIGKILL in the microseconds
//! between those renames can leave a mixed set; the previous versions are then still in the
//! `.NAME.bakPID` files, which are not removed automatically.

/// `eprintln!` that never panics: a closed or full stderr loses the message, not the run
/// (`eprintln!` panics there, and a run whose stdout and stderr were both closed pipes
/// exited 101 instead of 1).
#[macro_export]
macro_rules! errln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// `eprint!` that never panics (see `errln!`).
#[macro_export]
macro_rules! errp {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr(), $($arg)*);
    }};
}

use crate::error::{Error, Result};
use std::cell::Cell;
use std::io::Write;
use std::path::{Component, Path, PathBuf};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// Temporaries in progress (files and staged directories).
static TEMPS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn temps() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    TEMPS.lock().unwrap_or_else(|e| e.into_inner())
}

fn register(p: &Path) {
    temps().push(p.to_path_buf());
}

fn unregister(p: &Path) {
    temps().retain(|q| q != p);
}

/// The temporaries in progress now (for tests and diagnostics).
pub fn pending_temporaries() -> Vec<PathBuf> {
    temps().clone()
}

/// Remove every registered temporary (file or directory); returns how many were removed.
/// The signal handler calls it with the write gate closed (see the module's notes).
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

// ---- the write gate -------------------------------------------------------------------

struct GateState {
    writers: usize,
    closed: bool,
}

/// Writes in flight, and whether new ones may start (see the module's notes).
struct Gate {
    state: Mutex<GateState>,
    cv: Condvar,
}

impl Gate {
    const fn new() -> Self {
        Gate {
            state: Mutex::new(GateState {
                writers: 0,
                closed: false,
            }),
            cv: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, GateState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A write starts; once the gate is closed this waits for good (the process is exiting).
    fn enter(&self) {
        let mut g = self.lock();
        while g.closed {
            g = self.cv.wait(g).unwrap_or_else(|e| e.into_inner());
        }
        g.writers += 1;
    }

    fn leave(&self) {
        let mut g = self.lock();
        g.writers -= 1;
        self.cv.notify_all();
    }

    /// Let no write start any more, and wait (at most `max`) for those in flight; returns
    /// whether they all finished.
    fn close(&self, max: Duration) -> bool {
        let mut g = self.lock();
        g.closed = true;
        let t0 = Instant::now();
        while g.writers > 0 {
            let left = max.saturating_sub(t0.elapsed());
            if left.is_zero() {
                return false;
            }
            g = self
                .cv
                .wait_timeout(g, left)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        true
    }
}

static GATE: Gate = Gate::new();

thread_local! {
    /// How many nested writes this thread is inside (a figure drawn into a staged file
    /// writes atomically itself): only the outermost enters the gate.
    static DEPTH: Cell<usize> = const { Cell::new(0) };
}

/// Held while a temporary is created, written or committed (see the module's notes). Once the
/// signal handler has closed the gate, a new write waits here until the process exits.
struct Writing(std::marker::PhantomData<*const ()>);

fn writing() -> Writing {
    DEPTH.with(|d| {
        if d.get() == 0 {
            GATE.enter();
        }
        d.set(d.get() + 1);
    });
    Writing(std::marker::PhantomData)
}

impl Drop for Writing {
    fn drop(&mut self) {
        DEPTH.with(|d| {
            d.set(d.get() - 1);
            if d.get() == 0 {
                GATE.leave();
            }
        });
    }
}

/// Handle SIGINT and SIGTERM for the command line: let the writes in flight finish (a commit
/// completes, a staged file is closed), remove the temporaries in progress, say so on stderr,
/// and exit with 128 + the signal (130, 143). Call once, from `main`.
pub fn install_signal_cleanup() {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
        errln!("sinfonia: warning: cannot install the SIGINT/SIGTERM handler; an interrupt may leave temporary files");
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            GATE.close(Duration::from_secs(5));
            let n = remove_pending_temporaries();
            let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
            let what = if n == 0 {
                String::new()
            } else {
                format!("; removed {n} temporary output(s)")
            };
            let _ = writeln!(std::io::stderr(), "sinfonia: interrupted by {name}{what}");
            std::process::exit(128 + sig);
        }
    });
}

// ---- what is at a path ----------------------------------------------------------------

/// What an output path names now (symbolic links followed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// Nothing (or a dangling link).
    Absent,
    File,
    Dir,
    /// A character device or a FIFO: written through, never replaced.
    Through(&'static str),
    /// A block device, a socket, anything else: never written.
    Refused(&'static str),
}

fn kind(path: &Path) -> Kind {
    let Ok(m) = std::fs::metadata(path) else {
        return Kind::Absent;
    };
    let t = m.file_type();
    if t.is_file() {
        return Kind::File;
    }
    if t.is_dir() {
        return Kind::Dir;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return Kind::Through("a character device");
        }
        if t.is_fifo() {
            return Kind::Through("a FIFO");
        }
        if t.is_block_device() {
            return Kind::Refused("a block device");
        }
        if t.is_socket() {
            return Kind::Refused("a socket");
        }
    }
    Kind::Refused("not a regular file")
}

/// Whether `path` is a character device or a FIFO, which outputs write through.
pub fn writes_through(path: &Path) -> bool {
    matches!(kind(path), Kind::Through(_))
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

/// Refuse a target that exists read-only (a rename would silently replace it; a device or a
/// FIFO without any write permission bit is refused alike).
fn refuse_read_only(path: &Path) -> Result<()> {
    if let Ok(m) = std::fs::metadata(path) {
        if !m.is_dir() && m.permissions().readonly() {
            return Err(Error::msg(format!(
                "cannot write {}: it exists and is read-only (make it writable or remove it first)",
                path.display()
            )));
        }
    }
    Ok(())
}

/// The checks every single-file output passes before anything is written: not a directory,
/// not a block device or socket, not read-only, its directory there. Returns what it names.
fn check_target(path: &Path) -> Result<Kind> {
    let k = kind(path);
    match k {
        Kind::Dir => {
            return Err(Error::msg(format!(
                "cannot write {}: it is a directory",
                path.display()
            )))
        }
        Kind::Refused(what) => {
            return Err(Error::msg(format!(
                "cannot write {}: it is {what} (outputs go to regular files, character devices such as /dev/null, or FIFOs)",
                path.display()
            )))
        }
        _ => {}
    }
    refuse_read_only(path)?;
    if matches!(k, Kind::Absent | Kind::File) {
        if path.file_name().is_none() {
            return Err(Error::msg(format!(
                "cannot write {}: not a file path",
                path.display()
            )));
        }
        let dir = parent_dir(path);
        if !dir.is_dir() {
            return Err(Error::msg(format!(
                "cannot write {}: directory {} does not exist",
                path.display(),
                dir.display()
            )));
        }
    }
    Ok(k)
}

/// Open an existing character device or FIFO and write `bytes` to it (no temporary, no
/// rename; a FIFO's open waits for its reader).
fn write_through(path: &Path, bytes: &[u8]) -> Result<()> {
    let err = |e: std::io::Error| Error::msg(format!("cannot write {}: {e}", path.display()));
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(err)?;
    f.write_all(bytes).map_err(err)?;
    f.flush().map_err(err)
}

/// `bytes` into a new file at `tmp`, synced.
fn write_file(tmp: &Path, bytes: &[u8], shown: &Path) -> Result<()> {
    (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })()
    .map_err(|e| Error::msg(format!("cannot write {}: {e}", shown.display())))
}

/// Write `bytes` to `path` atomically (temporary file in the same directory, then rename); a
/// character device or FIFO is written through.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut set = FileSet::new();
    set.write(path, bytes)?;
    set.commit()
}

/// Let `produce` write a temporary file beside `path` (its name ends in `ext`, e.g. `.png`
/// for an encoder that picks the format by extension), then rename it onto `path`; on any
/// failure the temporary file is removed and `path` is left as it was. A read-only `path`
/// is refused; a character device or FIFO gets the produced bytes written through.
pub fn atomic_write_with(
    path: &Path,
    ext: &str,
    produce: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let mut set = FileSet::new();
    set.write_with(path, ext, produce)?;
    set.commit()
}

/// Check early that `path` could be written (its directory exists and is writable, and it
/// is not a directory or a read-only file; a character device or FIFO is written through),
/// so that a long computation does not end in an unwritable path.
pub fn check_writable(path: &Path) -> Result<()> {
    if let Kind::Through(_) = check_target(path)? {
        return Ok(());
    }
    let probe = parent_dir(path).join(format!(".sinfonia-probe{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(Error::msg(format!("cannot write {}: {e}", path.display()))),
    }
}

/// A directory refused as an output directory (`what` it is instead, or why not).
fn not_a_dir(dir: &Path, what: &str) -> Error {
    Error::msg(format!(
        "cannot write into {}: it is {what}, not a directory",
        dir.display()
    ))
}

/// Refuse an existing directory without any write permission bit (checked by its mode, so
/// also where the superuser could write into it).
fn refuse_read_only_dir(dir: &Path, m: &std::fs::Metadata) -> Result<()> {
    if m.permissions().readonly() {
        #[cfg(unix)]
        let mode = {
            use std::os::unix::fs::PermissionsExt;
            format!(" (mode {:o})", m.permissions().mode() & 0o7777)
        };
        #[cfg(not(unix))]
        let mode = String::new();
        return Err(Error::msg(format!(
            "cannot write into {}: the directory is read-only{mode}; make it writable or choose another output directory",
            dir.display()
        )));
    }
    Ok(())
}

/// Check early that `dir` can take output files: an existing, writable directory, or nothing
/// yet (it is created later). A file, a character device, a FIFO or anything else there is
/// refused, and so is a read-only directory (never written into, never replaced).
pub fn check_output_dir(dir: &Path) -> Result<()> {
    match kind(dir) {
        Kind::Absent => Ok(()),
        Kind::File => Err(not_a_dir(dir, "a file")),
        Kind::Through(what) | Kind::Refused(what) => Err(not_a_dir(dir, what)),
        Kind::Dir => {
            let m = std::fs::metadata(dir)
                .map_err(|e| Error::msg(format!("cannot write into {}: {e}", dir.display())))?;
            refuse_read_only_dir(dir, &m)?;
            let probe = dir.join(format!(".sinfonia-probe{}", std::process::id()));
            match std::fs::File::create(&probe) {
                Ok(_) => {
                    let _ = std::fs::remove_file(&probe);
                    Ok(())
                }
                Err(e) => Err(Error::msg(format!(
                    "cannot write into {}: {e}",
                    dir.display()
                ))),
            }
        }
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

/// `p` as compared for identity (canonical where it or its directory exists), for callers
/// with refusals of their own.
pub fn path_identity(p: &Path) -> PathBuf {
    identity(p)
}

/// Refuse outputs that would overwrite an input, and two outputs that name the same file
/// (paths compared canonicalised where they exist, so `./x` and `x` and links agree). Two
/// outputs onto one character device (`/dev/null`) are allowed: nothing there is replaced.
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
            if kind(o) == Kind::Through("a character device") {
                continue;
            }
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

/// Create `path` holding `bytes` only where nothing is there yet: the complete file appears
/// at once (a temporary, hard-linked onto the name, which fails where the name exists), so of
/// several processes racing for one name exactly one wins. Returns `false`, writing nothing,
/// where `path` exists. On a file system without hard links the file is created exclusively
/// and then written (a crash there can leave it partial).
pub fn write_new(path: &Path, bytes: &[u8]) -> Result<bool> {
    if std::fs::symlink_metadata(path).is_ok() {
        return Ok(false);
    }
    check_target(path)?;
    let err = |e: std::io::Error| Error::msg(format!("cannot write {}: {e}", path.display()));
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    remove_stale_temporaries(path);
    let tmp = parent_dir(path).join(format!(".{name}.tmp{}", std::process::id()));
    let _w = writing();
    register(&tmp);
    let res = write_file(&tmp, bytes, path).and_then(|_| match std::fs::hard_link(&tmp, path) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
        Err(_) => {
            // no hard links here: an exclusive create, then the bytes
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
            {
                Ok(mut f) => {
                    f.write_all(bytes).and_then(|_| f.sync_all()).map_err(err)?;
                    Ok(true)
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
                Err(e) => Err(err(e)),
            }
        }
    });
    let _ = std::fs::remove_file(&tmp);
    unregister(&tmp);
    res
}

// ---- sets of files --------------------------------------------------------------------

/// Rename each staged file onto its target, all or none: the targets that exist are first
/// kept as hard links `.NAME.bakPID` (copies where the file system has no hard links), and a
/// failed rename puts the previous versions back (and removes the new files that had no
/// previous version). Call inside the write gate. See the module's notes on a crash between
/// the renames.
fn commit_renames(pairs: &[(PathBuf, PathBuf)]) -> Result<()> {
    let err =
        |t: &Path, e: std::io::Error| Error::msg(format!("cannot write {}: {e}", t.display()));
    if let [(tmp, t)] = pairs {
        return std::fs::rename(tmp, t).map_err(|e| err(t, e));
    }
    let pid = std::process::id();
    let mut backups: Vec<Option<PathBuf>> = Vec::with_capacity(pairs.len());
    let drop_backups = |b: &[Option<PathBuf>]| {
        for p in b.iter().flatten() {
            let _ = std::fs::remove_file(p);
        }
    };
    for (_, t) in pairs {
        if std::fs::symlink_metadata(t).is_err() {
            backups.push(None);
            continue;
        }
        let name = t.file_name().unwrap_or_default().to_string_lossy();
        let b = parent_dir(t).join(format!(".{name}.bak{pid}"));
        let _ = std::fs::remove_file(&b);
        if std::fs::hard_link(t, &b).is_err() {
            if let Err(e) = std::fs::copy(t, &b) {
                drop_backups(&backups);
                let _ = std::fs::remove_file(&b);
                return Err(Error::msg(format!(
                    "cannot write {}: cannot keep its previous version for the commit: {e}",
                    t.display()
                )));
            }
        }
        backups.push(Some(b));
    }
    for (i, (tmp, t)) in pairs.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, t) {
            for (j, (_, done)) in pairs[..i].iter().enumerate() {
                let _ = match &backups[j] {
                    Some(b) => std::fs::rename(b, done),
                    None => std::fs::remove_file(done),
                };
            }
            drop_backups(&backups);
            return Err(err(t, e));
        }
    }
    drop_backups(&backups);
    Ok(())
}

/// A set of output files, possibly in different directories (a CSV and its PNG), that appears
/// whole or not at all: [`write`](FileSet::write) and [`write_with`](FileSet::write_with)
/// stage each file beside its target, [`commit`](FileSet::commit) renames them all in a row
/// (see `commit_renames`'s notes). Dropped uncommitted (an error, a panic) or interrupted
/// by a signal, the staged files are removed and every target is left as it was. A character
/// device or FIFO in the set is written through at the commit, before the renames (so that a
/// reader gone away fails the set before any file is replaced).
#[derive(Default)]
pub struct FileSet {
    /// (temporary, target) of the files to rename.
    staged: Vec<(PathBuf, PathBuf)>,
    /// (target, bytes) of the files written through.
    through: Vec<(PathBuf, Vec<u8>)>,
    /// The targets' identities (a target named twice is refused).
    ids: Vec<PathBuf>,
}

impl FileSet {
    pub fn new() -> Self {
        Self::default()
    }

    /// Stage `bytes` for `path`.
    pub fn write(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        if writes_through(path) {
            check_target(path)?;
            self.claim(path)?;
            self.through.push((path.to_path_buf(), bytes.to_vec()));
            return Ok(());
        }
        self.write_with(path, "", |tmp| write_file(tmp, bytes, path))
    }

    /// Stage the file that `produce` writes at the path it is given (a temporary whose name
    /// ends in `ext`) for `path`.
    pub fn write_with(
        &mut self,
        path: &Path,
        ext: &str,
        produce: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        let k = check_target(path)?;
        self.claim(path)?;
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        let pid = std::process::id();
        if let Kind::Through(_) = k {
            // render into a private temporary (a device's directory such as /dev is no place
            // for one), and hold the bytes until the commit
            let tmp = std::env::temp_dir().join(format!(".sinfonia-{name}.tmp{pid}{ext}"));
            remove_stale_temporaries(&std::env::temp_dir().join(format!("sinfonia-{name}")));
            let bytes = {
                let _w = writing();
                register(&tmp);
                let r = produce(&tmp).and_then(|_| {
                    std::fs::read(&tmp)
                        .map_err(|e| Error::msg(format!("cannot write {}: {e}", path.display())))
                });
                let _ = std::fs::remove_file(&tmp);
                unregister(&tmp);
                r?
            };
            self.through.push((path.to_path_buf(), bytes));
            return Ok(());
        }
        remove_stale_temporaries(path);
        let tmp = parent_dir(path).join(format!(".{name}.tmp{pid}{ext}"));
        let _w = writing();
        register(&tmp);
        if let Err(e) = produce(&tmp) {
            let _ = std::fs::remove_file(&tmp);
            unregister(&tmp);
            return Err(e);
        }
        self.staged.push((tmp, path.to_path_buf()));
        Ok(())
    }

    /// Refuse a target named twice in the set (a character device excepted).
    fn claim(&mut self, path: &Path) -> Result<()> {
        let id = identity(path);
        if self.ids.contains(&id) && kind(path) != Kind::Through("a character device") {
            return Err(Error::msg(format!(
                "refusing to write {} twice in one set of outputs",
                path.display()
            )));
        }
        self.ids.push(id);
        Ok(())
    }

    /// Put the set in place: the write-through targets first, then every staged file, renamed
    /// together. On an error no staged file is left and no target replaced.
    pub fn commit(mut self) -> Result<()> {
        for (path, bytes) in std::mem::take(&mut self.through) {
            write_through(&path, &bytes)?;
        }
        let staged = std::mem::take(&mut self.staged);
        let _w = writing();
        let res = commit_renames(&staged);
        for (tmp, _) in &staged {
            if res.is_err() {
                let _ = std::fs::remove_file(tmp);
            }
            unregister(tmp);
        }
        res
    }
}

impl Drop for FileSet {
    fn drop(&mut self) {
        if self.staged.is_empty() {
            return;
        }
        let _w = writing();
        for (tmp, _) in self.staged.drain(..) {
            let _ = std::fs::remove_file(&tmp);
            unregister(&tmp);
        }
    }
}

/// The name of an existing directory's stage inside it (`DIR/.sinfonia-stage.tmpPID`).
const STAGE: &str = "sinfonia-stage";

/// A set of output files in one directory that appears whole or not at all: the files are
/// written into a staged directory ([`StagedDir::path`]) and [`StagedDir::commit`] puts them
/// in place together. Dropped uncommitted (an error, a panic) or interrupted by a signal, the
/// staged directory is removed and `DIR` is left as it was.
///
/// - `DIR` does not exist: the stage is a sibling `.DIR.tmpPID`, renamed onto `DIR` in one
///   step (its parent must exist).
/// - `DIR` exists (`.` and `sub/.` included): it must be a writable directory (checked at
///   [`new`](StagedDir::new), before any work: a read-only one is refused by its mode); the
///   stage is `DIR/.sinfonia-stage.tmpPID`, and the commit renames the staged files into
///   `DIR` as a set (see [`FileSet`] on the renames). `DIR` itself is never replaced: its
///   mode, owner and every file the run did not write stay as they were.
///
/// A file, a device or a FIFO at `DIR` is refused.
pub struct StagedDir {
    /// As given (for messages).
    target: PathBuf,
    /// Where the files go: `target`, resolved where it exists.
    dest: PathBuf,
    tmp: PathBuf,
    /// The stage is inside `dest` (which existed at the start).
    inside: bool,
    done: bool,
}

/// `path` split into its directory and final name, `.` components dropped (`sub/.` is
/// `sub`); `None` where it ends in `..` or is a root.
fn split_dir_path(path: &Path) -> Option<(PathBuf, std::ffi::OsString)> {
    let comps: Vec<Component> = path
        .components()
        .filter(|c| !matches!(c, Component::CurDir))
        .collect();
    let (last, head) = comps.split_last()?;
    let Component::Normal(name) = last else {
        return None;
    };
    let parent: PathBuf = head.iter().collect();
    let parent = if parent.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        parent
    };
    Some((parent, name.to_os_string()))
}

impl StagedDir {
    /// Stage the directory `target` (see the type's notes: an existing `DIR` must be a
    /// writable directory, a new one's parent must exist). Checks everything a commit needs
    /// except the disk space, so call it before the work.
    pub fn new(target: &Path) -> Result<Self> {
        let pid = std::process::id();
        let cannot = |e: &dyn std::fmt::Display| {
            Error::msg(format!("cannot write into {}: {e}", target.display()))
        };
        let (dest, tmp, inside) = match kind(target) {
            Kind::File => return Err(not_a_dir(target, "a file")),
            Kind::Through(what) | Kind::Refused(what) => return Err(not_a_dir(target, what)),
            Kind::Dir => {
                let m = std::fs::metadata(target).map_err(|e| cannot(&e))?;
                refuse_read_only_dir(target, &m)?;
                let dest = target.canonicalize().map_err(|e| cannot(&e))?;
                remove_stale_temporaries(&dest.join(STAGE));
                let tmp = dest.join(format!(".{STAGE}.tmp{pid}"));
                (dest, tmp, true)
            }
            Kind::Absent => {
                let (dir, name) = split_dir_path(target).ok_or_else(|| {
                    Error::msg(format!(
                        "cannot write into {}: not a directory name",
                        target.display()
                    ))
                })?;
                if !dir.is_dir() {
                    return Err(Error::msg(format!(
                        "cannot write into {}: directory {} does not exist",
                        target.display(),
                        dir.display()
                    )));
                }
                let dest = dir.join(&name);
                remove_stale_temporaries(&dest);
                let tmp = dir.join(format!(".{}.tmp{pid}", name.to_string_lossy()));
                (dest, tmp, false)
            }
        };
        let _w = writing();
        if tmp.exists() {
            let _ = std::fs::remove_dir_all(&tmp);
        }
        register(&tmp);
        if let Err(e) = std::fs::create_dir(&tmp) {
            unregister(&tmp);
            return Err(cannot(&e));
        }
        Ok(StagedDir {
            target: target.to_path_buf(),
            dest,
            tmp,
            inside,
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

    /// The final directory, as given.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Put the staged set in place (see the type's notes). On an error `DIR` is left as it
    /// was and the staged directory is removed.
    pub fn commit(mut self) -> Result<()> {
        let _w = writing();
        let res = self.put_in_place();
        if self.tmp.exists() {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
        unregister(&self.tmp);
        self.done = true;
        res
    }

    fn put_in_place(&self) -> Result<()> {
        let err = |e: std::io::Error| {
            Error::msg(format!("cannot write into {}: {e}", self.target.display()))
        };
        if !self.inside && std::fs::symlink_metadata(&self.dest).is_err() {
            return std::fs::rename(&self.tmp, &self.dest).map_err(err);
        }
        // into the existing directory (or one made meanwhile): the staged files as a set
        let mut pairs: Vec<(PathBuf, PathBuf)> = std::fs::read_dir(&self.tmp)
            .map_err(err)?
            .flatten()
            .map(|e| (e.path(), self.dest.join(e.file_name())))
            .collect();
        pairs.sort();
        commit_renames(&pairs)
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.done {
            let _w = writing();
            let _ = std::fs::remove_dir_all(&self.tmp);
            unregister(&self.tmp);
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::Arc;

    /// A fresh directory under the temp dir, removed on drop.
    struct Tmp(PathBuf);
    impl Tmp {
        fn new(tag: &str) -> Tmp {
            static N: AtomicUsize = AtomicUsize::new(0);
            let d = std::env::temp_dir().join(format!(
                "sinfonia-output-{tag}-{}-{}",
                std::process::id(),
                N.fetch_add(1, Ordering::SeqCst)
            ));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Tmp(d)
        }
        fn p(&self, n: &str) -> PathBuf {
            self.0.join(n)
        }
        fn names(&self) -> Vec<String> {
            let mut v: Vec<String> = std::fs::read_dir(&self.0)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        }
    }
    impl Drop for Tmp {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn gate_waits_for_writes_in_flight_and_admits_no_new_one() {
        let gate = Arc::new(Gate::new());
        gate.enter();
        let closed = Arc::new(AtomicBool::new(false));
        let (g, c) = (gate.clone(), closed.clone());
        let closer = std::thread::spawn(move || {
            let all = g.close(Duration::from_secs(10));
            c.store(true, Ordering::SeqCst);
            all
        });
        std::thread::sleep(Duration::from_millis(100));
        assert!(
            !closed.load(Ordering::SeqCst),
            "closed while a write was in flight"
        );
        gate.leave();
        assert!(
            closer.join().unwrap(),
            "the write in flight was not waited for"
        );
        // a write that starts now waits for good
        let entered = Arc::new(AtomicBool::new(false));
        let (g, e) = (gate.clone(), entered.clone());
        std::thread::spawn(move || {
            g.enter();
            e.store(true, Ordering::SeqCst);
        });
        std::thread::sleep(Duration::from_millis(100));
        assert!(
            !entered.load(Ordering::SeqCst),
            "a write started after the close"
        );
        // and the wait is bounded
        let g2 = Gate::new();
        g2.enter();
        assert!(!g2.close(Duration::from_millis(20)));
    }

    #[test]
    fn file_set_appears_whole_or_not_at_all() {
        let t = Tmp::new("set");
        let (a, b) = (t.p("a.csv"), t.p("b.png"));
        std::fs::write(&a, "old a").unwrap();
        // dropped uncommitted: nothing changes, no temporary is left
        {
            let mut s = FileSet::new();
            s.write(&a, b"new a").unwrap();
            s.write_with(&b, ".png", |tmp| {
                std::fs::write(tmp, "new b").map_err(|e| Error::msg(e.to_string()))
            })
            .unwrap();
            assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
            assert!(!b.exists());
        }
        assert_eq!(t.names(), vec!["a.csv"]);
        // a rename that fails (b's target became a directory) puts a's old version back
        let mut s = FileSet::new();
        s.write(&a, b"new a").unwrap();
        s.write(&b, b"new b").unwrap();
        std::fs::create_dir(&b).unwrap();
        std::fs::write(b.join("x"), "x").unwrap();
        assert!(s.commit().is_err());
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
        assert_eq!(t.names(), vec!["a.csv", "b.png"]);
        std::fs::remove_dir_all(&b).unwrap();
        // committed: both, no temporaries or backups
        let mut s = FileSet::new();
        s.write(&a, b"new a").unwrap();
        s.write(&b, b"new b").unwrap();
        s.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "new a");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "new b");
        assert_eq!(t.names(), vec!["a.csv", "b.png"]);
        // one target twice is refused
        let mut s = FileSet::new();
        s.write(&a, b"1").unwrap();
        let e = s.write(&t.0.join(".").join("a.csv"), b"2").unwrap_err();
        assert!(e.to_string().contains("twice"), "{e}");
    }

    #[test]
    fn write_new_creates_once() {
        let t = Tmp::new("new");
        let m = t.p("campaign.json");
        assert!(write_new(&m, b"first").unwrap());
        assert!(!write_new(&m, b"second").unwrap());
        assert_eq!(std::fs::read_to_string(&m).unwrap(), "first");
        assert_eq!(t.names(), vec!["campaign.json"]);
        // racing threads: exactly one wins
        let r = t.p("race.json");
        let wins: usize = (0..8)
            .map(|i| {
                let r = r.clone();
                std::thread::spawn(move || write_new(&r, format!("{i}").as_bytes()).unwrap())
            })
            .collect::<Vec<_>>()
            .into_iter()
            .map(|h| h.join().unwrap() as usize)
            .sum();
        assert_eq!(wins, 1);
    }

    #[cfg(unix)]
    #[test]
    fn staged_dir_writes_into_an_existing_directory_and_keeps_its_mode() {
        use std::os::unix::fs::PermissionsExt;
        let t = Tmp::new("into");
        let d = t.p("out");
        std::fs::create_dir(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o750)).unwrap();
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        std::fs::write(d.join("a.json"), "old").unwrap();
        // `DIR/.` names the same directory
        let s = StagedDir::new(&d.join(".")).unwrap();
        std::fs::write(s.file("a.json"), "new").unwrap();
        std::fs::write(s.file("b.csv"), "b").unwrap();
        assert_eq!(std::fs::read_to_string(d.join("a.json")).unwrap(), "old");
        s.commit().unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, vec!["a.json", "b.csv", "notes.txt"]);
        assert_eq!(std::fs::read_to_string(d.join("a.json")).unwrap(), "new");
        let mode = std::fs::metadata(&d).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o750);
        // a read-only directory, empty or not, and a file are refused up front
        let ro = t.p("ro");
        std::fs::create_dir(&ro).unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        let e = StagedDir::new(&ro).err().unwrap();
        assert!(e.to_string().contains("read-only (mode 555)"), "{e}");
        assert!(check_output_dir(&ro).is_err());
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = StagedDir::new(&d.join("notes.txt")).err().unwrap();
        assert!(e.to_string().contains("a file, not a directory"), "{e}");
        assert_eq!(t.names(), vec!["out", "ro"]);
    }
}
