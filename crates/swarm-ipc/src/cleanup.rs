//! Where a run's files live, who may touch them, and removing what a run leaves behind.
//!
//! * **The root** of every run of a user is `/dev/shm/swarm-<uid>/` ([`root_path`]): a
//!   directory of that user, mode 0700, checked for owner, type and mode before every use
//!   ([`ensure_root`]) and refused with a message otherwise. iceoryx2's own files (service
//!   and node descriptions, event sockets) go there; its shared-memory segments are
//!   `/dev/shm/<prefix>…`, mode 0600, except the `…global_mgmt` node counter that
//!   iceoryx2 0.10 makes 0666 (an `fchmod` after creating it, which no umask narrows):
//!   right after the world's node made it, [`restrict_modes`] replaces it by a private
//!   copy, a new file of mode 0600 renamed over it, so a descriptor another user opened
//!   in that moment holds an orphaned file that no process of the run opens again (the
//!   counter is read only when a node is created). The prefix holds 64 random bits, so
//!   no other user can create a run's files before it does.
//! * **Liveness** of a run is a lock ([`RunLock`]: `flock` on `<root>/<prefix>.lock`) that
//!   its supervisor holds while it lives. A supervisor that dies releases it with its last
//!   file descriptor, whatever PID namespace it ran in and whatever pid comes next, so the
//!   clean-up of orphans ([`remove_orphaned_runs`]) never touches a live run and always
//!   finds a dead one.
//! * **The root itself** goes when its last user does: every process that uses it holds a
//!   shared `flock` on `<root>/.in-use` for its life ([`hold_root`]), and at its exit
//!   ([`release_root`], also run by `atexit`) the one that can take that lock exclusively —
//!   nobody else holds it — removes the root if nothing but the empty `nodes/` and
//!   `services/` is left in it. A process arriving meanwhile waits for the lock, finds the
//!   file unlinked and makes the root again.
//! * **The scans** look at `/dev/shm` itself (no descent) and below the root (no symlink
//!   followed, at most [`SCAN_DEPTH`] levels and [`SCAN_ENTRIES`] entries, at most
//!   [`SCAN_TIME`]), and take only names that start with the exact prefix: nothing another
//!   user plants there can make them loop, block or reach elsewhere.

use crate::IpcError;
use iceoryx2::prelude::*;
use std::fs::File;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where the shared-memory segments of every run are (iceoryx2's fixed place for them).
pub const SHM: &str = "/dev/shm";
/// How deep a scan of the root descends.
pub const SCAN_DEPTH: usize = 4;
/// How many directory entries a scan reads at most.
pub const SCAN_ENTRIES: usize = 200_000;
/// How long a scan may take at most.
pub const SCAN_TIME: Duration = Duration::from_secs(1);

fn uid() -> u32 {
    // SAFETY: getuid has no preconditions and cannot fail.
    unsafe { libc::getuid() }
}

/// This user's root of every run: `/dev/shm/swarm-<uid>/`.
pub fn root_path() -> PathBuf {
    PathBuf::from(SHM).join(format!("swarm-{}", uid()))
}

/// Why the root cannot be used.
fn unsafe_root(path: &Path, why: String) -> IpcError {
    IpcError::UnsafeRoot {
        path: path.to_path_buf(),
        why,
    }
}

/// Creates the root (mode 0700) if it is not there, and checks that it is a directory
/// (not a link) of this user that nobody else may enter. Returns it.
pub fn ensure_root() -> Result<PathBuf, IpcError> {
    let root = root_path();
    match std::fs::symlink_metadata(&root) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            use std::os::unix::fs::DirBuilderExt;
            match std::fs::DirBuilder::new().mode(0o700).create(&root) {
                Ok(()) => {}
                // created by someone else meanwhile: checked below
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(unsafe_root(&root, format!("cannot create it: {e}"))),
            }
        }
        Err(e) => return Err(unsafe_root(&root, format!("cannot look at it: {e}"))),
        Ok(_) => {}
    }
    let m = std::fs::symlink_metadata(&root).map_err(|e| unsafe_root(&root, format!("cannot look at it: {e}")))?;
    if !m.file_type().is_dir() {
        return Err(unsafe_root(
            &root,
            "it is not a directory (a link or a file someone else put there); remove it".into(),
        ));
    }
    if m.uid() != uid() {
        return Err(unsafe_root(
            &root,
            format!(
                "it belongs to uid {}, not to you (uid {}); someone else created it first: remove it",
                m.uid(),
                uid()
            ),
        ));
    }
    if m.mode() & 0o077 != 0 {
        // ours, but open to others: close it (nothing of a run may be reachable by them)
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).map_err(|e| {
            unsafe_root(
                &root,
                format!("mode {:o} and cannot be set to 0700: {e}", m.mode() & 0o777),
            )
        })?;
    }
    Ok(root)
}

/// The file whose shared lock each process that uses the root holds (see the module doc).
pub const ROOT_IN_USE: &str = ".in-use";

/// This process's shared lock on the root's [`ROOT_IN_USE`] (taken once, held until exit).
static ROOT_HELD: std::sync::Mutex<Option<File>> = std::sync::Mutex::new(None);

/// [`ensure_root`], and a shared lock on the root held for the rest of this process's life
/// (the root is not removed while it lives). Returns the root.
pub fn hold_root() -> Result<PathBuf, IpcError> {
    let mut held = ROOT_HELD.lock().unwrap_or_else(|e| e.into_inner());
    loop {
        let root = ensure_root()?;
        if let Some(f) = held.as_ref() {
            if f.metadata().is_ok_and(|m| m.nlink() > 0) {
                return Ok(root);
            }
        }
        let file = match open_lock(&root.join(ROOT_IN_USE)) {
            Ok(f) => f,
            // (the root went between the look and the open: make it again)
            Err(IpcError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        // SAFETY: flock on a descriptor we own; it waits only while a last user removes
        // the root (a few rmdir calls).
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_SH) } != 0 {
            return Err(IpcError::Io(std::io::Error::last_os_error()));
        }
        // unlinked by the last user meanwhile: this root is gone, make a new one
        if file.metadata().map_err(IpcError::Io)?.nlink() == 0 {
            continue;
        }
        if held.is_none() {
            extern "C" fn at_exit() {
                release_root();
            }
            // SAFETY: registers a function without arguments that only takes a lock of
            // ours and makes file-system calls; run once at the process's normal exit.
            unsafe {
                libc::atexit(at_exit);
            }
        }
        *held = Some(file);
        return Ok(root);
    }
}

/// Gives up this process's hold on the root; when no other process holds it, removes the
/// root if nothing of any run is left in it (only empty `nodes/` and `services/`). Every
/// removal is an `rmdir` or the in-use file's unlink: nothing with content is touched.
pub fn release_root() {
    let mut held = ROOT_HELD.lock().unwrap_or_else(|e| e.into_inner());
    let Some(file) = held.take() else {
        return;
    };
    // SAFETY: flock on a descriptor we own (the conversion fails while another holds it).
    let exclusive = || unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0;
    if !exclusive() {
        // Let go of the shared lock and look again a few times: of several processes
        // that end together, each may find another's lock still held on its first try,
        // and the root would outlive them all (regression: two runs ending at once left
        // it). Whichever looks last finds none held.
        // SAFETY: flock on a descriptor we own.
        unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_UN) };
        let got = [2, 5, 10, 20].into_iter().any(|ms| {
            std::thread::sleep(Duration::from_millis(ms));
            exclusive()
        });
        if !got {
            return;
        }
    }
    let root = root_path();
    // (a few looks: the last files of a run may still be on their way out)
    for wait_ms in [0, 10, 20, 40] {
        std::thread::sleep(Duration::from_millis(wait_ms));
        for d in ["nodes", "services"] {
            let _ = std::fs::remove_dir(root.join(d));
        }
        let only_ours = std::fs::read_dir(&root)
            .map(|rd| rd.flatten().all(|e| e.file_name() == ROOT_IN_USE))
            .unwrap_or(false);
        if only_ours {
            if std::fs::remove_file(root.join(ROOT_IN_USE)).is_ok() {
                let _ = std::fs::remove_dir(&root);
            }
            break;
        }
    }
    drop(file);
}

/// The lock a run's supervisor holds while it lives (`<root>/<prefix>.lock`).
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Creates and locks the lock file of `prefix`.
    pub fn acquire(prefix: &str) -> Result<Self, IpcError> {
        let root = hold_root()?;
        let path = root.join(format!("{prefix}.lock"));
        let file = open_lock(&path)?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(IpcError::Io(std::io::Error::other(format!(
                "{} is locked by another run",
                path.display()
            ))));
        }
        Ok(Self { _file: file, path })
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn open_lock(path: &Path) -> Result<File, IpcError> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(IpcError::Io)
}

/// Whether the run of `prefix` (of this user) is live: its lock file exists and its
/// supervisor holds it.
pub fn run_is_live(prefix: &str) -> bool {
    let path = root_path().join(format!("{prefix}.lock"));
    std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file()) && !lock_is_free(&path)
}

/// Whether the run of `prefix` is dead: its lock file exists and nobody holds it.
fn lock_is_free(path: &Path) -> bool {
    use std::os::unix::fs::OpenOptionsExt;
    let Ok(file) = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
    else {
        return false;
    };
    // SAFETY: flock on a descriptor we own; it is released when `file` closes.
    unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) == 0 }
}

/// Makes every shared-memory file of `prefix` that this user owns and that others could
/// read or write private: the `…global_mgmt` node counter (iceoryx2 makes it 0666) is
/// replaced by a private copy ([`replace_by_private_copy`]); any other file is set to
/// mode 0600. Called by the process whose node created the counter, before any other
/// process of the run creates a node.
pub fn restrict_modes(prefix: &str) {
    let Ok(rd) = std::fs::read_dir(SHM) else {
        return;
    };
    for e in rd.flatten().take(SCAN_ENTRIES) {
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.starts_with(prefix) {
            continue;
        }
        if let Ok(m) = e.metadata() {
            if m.file_type().is_file() && m.uid() == uid() && m.mode() & 0o077 != 0 {
                if name.ends_with(GLOBAL_MGMT_SUFFIX) {
                    if let Err(err) = replace_by_private_copy(&e.path()) {
                        eprintln!("swarm: {}: {err}; setting its mode to 0600 instead", e.path().display());
                    } else {
                        continue;
                    }
                }
                let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600));
            }
        }
    }
}

/// How the name of iceoryx2's node counter of a prefix ends.
pub const GLOBAL_MGMT_SUFFIX: &str = ".global_mgmt";

/// The bytes of iceoryx2 0.10's node counter `name` (`<prefix>node.<major>_<minor>_<patch>.global_mgmt`)
/// holding `counter`: its storage's layout, the package version as a u64 (`major << 32 |
/// minor << 16 | patch`, the one in the name) then the counter (u32) and padding to 16
/// bytes. None for a name that is not one.
pub fn node_counter_bytes(name: &str, counter: u32) -> Option<[u8; 16]> {
    let stem = name.strip_suffix(GLOBAL_MGMT_SUFFIX)?;
    let version = stem.rsplit_once("node.")?.1;
    let mut parts = version.split('_').map(|p| p.parse::<u16>().ok());
    let (Some(Some(major)), Some(Some(minor)), Some(Some(patch)), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return None;
    };
    let v = (u64::from(major) << 32) | (u64::from(minor) << 16) | u64::from(patch);
    let mut b = [0u8; 16];
    b[..8].copy_from_slice(&v.to_le_bytes());
    b[8..12].copy_from_slice(&counter.to_le_bytes());
    Some(b)
}

/// Replaces iceoryx2's node counter at `path` (this user's, a small regular file) by a
/// new file of mode 0600, renamed over it, that holds the counter as iceoryx2 wrote it
/// ([`node_counter_bytes`]: the version from the name, not from the old bytes, which
/// another user may have written over meanwhile): whoever opened the old one keeps an
/// orphan, and the name is never accessible to another user again.
pub fn replace_by_private_copy(path: &Path) -> std::io::Result<()> {
    use std::io::{Read, Write};
    use std::os::unix::fs::OpenOptionsExt;
    let flags = libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let old = std::fs::OpenOptions::new().read(true).custom_flags(flags).open(path)?;
    let m = old.metadata()?;
    if !m.file_type().is_file() || m.uid() != uid() || m.len() > 4096 {
        return Err(std::io::Error::other(format!(
            "not a small regular file of uid {} ({} bytes, uid {})",
            uid(),
            m.len(),
            m.uid()
        )));
    }
    let mut was = [0u8; 12];
    let counter = match old.take(12).read_exact(&mut was) {
        Ok(()) => u32::from_le_bytes([was[8], was[9], was[10], was[11]]),
        Err(_) => 0,
    };
    let bytes = node_counter_bytes(&name, counter)
        .ok_or_else(|| std::io::Error::other("not the name of iceoryx2 0.10's node counter"))?;
    let mut r = [0u8; 8];
    // SAFETY: getrandom writes at most r.len() bytes into the buffer we own.
    let _ = unsafe { libc::getrandom(r.as_mut_ptr().cast(), r.len(), 0) };
    let tmp = path.with_file_name(format!("{name}.private-{:016x}", u64::from_le_bytes(r)));
    let made = (|| {
        let mut new = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(flags)
            .open(&tmp)?;
        new.write_all(&bytes)?;
        std::fs::rename(&tmp, path)
    })();
    if made.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    made
}

/// Bytes of shared memory a run of `n_vehicles` touches, with a margin: about 40 KiB,
/// 66 KiB per vehicle, and each vehicle's connection to the radio frame, which iceoryx2
/// sizes for the frame's every sample in each of the 255 segments a growing publisher
/// may have: 255 × (n × ([`crate::FRAME_BUFFER`] + 1) + 1) bytes, written when the
/// vehicle subscribes (86 MB of the 99 MB a run of 256 vehicles touched, `du` of
/// /dev/shm; the figures measured are in the test below). Twice that is asked for.
pub fn shm_need_bytes(n_vehicles: usize) -> u64 {
    let n = n_vehicles as u64;
    let frame_connection = 255 * (n * (crate::FRAME_BUFFER as u64 + 1) + 1);
    2 * (40 * 1024 + n * (66 * 1024 + frame_connection))
}

/// Free and total bytes of the file system under /dev/shm.
pub fn shm_free_bytes() -> Option<(u64, u64)> {
    let c = std::ffi::CString::new(SHM).ok()?;
    // SAFETY: statvfs writes into the zeroed struct we own; `c` is NUL-terminated.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    let f = st.f_frsize as u64;
    Some((st.f_bavail as u64 * f, st.f_blocks as u64 * f))
}

/// Refuses a run of `n_vehicles` that /dev/shm has no room for (a vehicle would die of
/// SIGBUS at start-up), naming both figures.
pub fn check_shm_room(n_vehicles: usize) -> Result<(), IpcError> {
    let need = shm_need_bytes(n_vehicles);
    match shm_free_bytes() {
        Some((free, total)) if free < need => Err(IpcError::NoRoom {
            need_kib: need / 1024,
            free_kib: free / 1024,
            total_kib: total / 1024,
        }),
        _ => Ok(()),
    }
}

/// Removes the stale resources of every dead node of `prefix`. Returns how many.
pub fn cleanup_dead_nodes(prefix: &str) -> usize {
    let Ok(cfg) = crate::config(prefix) else {
        return 0;
    };
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(&cfg, |s| {
        if let NodeState::Dead(v) = s {
            dead.push(v);
        }
        CallbackProgression::Continue
    });
    let mut n = 0;
    for d in dead {
        if d.try_remove_stale_resources().is_ok() {
            n += 1;
        }
    }
    n
}

/// Files (not directories, not followed links) below `dir` whose name starts with
/// `prefix`, at most `depth` levels down, within the scan's budget.
fn scan(dir: &Path, prefix: &str, depth: usize, budget: &mut (usize, Instant), out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        budget.0 += 1;
        if budget.0 > SCAN_ENTRIES || budget.1.elapsed() > SCAN_TIME {
            return;
        }
        // (DirEntry::file_type does not follow links)
        let Ok(t) = e.file_type() else { continue };
        if t.is_dir() {
            if depth > 0 {
                scan(&e.path(), prefix, depth - 1, budget, out);
            }
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(e.path());
        }
    }
}

/// Every file of `prefix` still in /dev/shm (itself, no descent) or below the root.
pub fn leftovers(prefix: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut budget = (0usize, Instant::now());
    scan(Path::new(SHM), prefix, 0, &mut budget, &mut out);
    let root = root_path();
    // (only a root that is ours is looked into)
    if std::fs::symlink_metadata(&root).is_ok_and(|m| m.file_type().is_dir() && m.uid() == uid()) {
        scan(&root, prefix, SCAN_DEPTH, &mut budget, &mut out);
    }
    out.sort();
    out.dedup();
    out
}

/// Cleans up everything of `prefix`: dead nodes first (iceoryx2's own way), then the files
/// that remain (the `global_mgmt` counter, and whatever a SIGKILLed process left). Call
/// only when no process of the prefix is alive.
pub fn remove_prefix(prefix: &str) -> Vec<PathBuf> {
    // The directories of this prefix's nodes, looked at before iceoryx2 removes their
    // files (after, an emptied one could no longer be told from another run's).
    let nodes = root_path().join("nodes");
    let mut dirs: std::collections::BTreeSet<PathBuf> = leftovers(prefix)
        .iter()
        .filter_map(|f| f.parent().filter(|d| d.parent() == Some(nodes.as_path())))
        .map(Path::to_path_buf)
        .collect();
    // iceoryx2's own clean-up first, but bounded: it waits without a limit for a segment
    // that a process killed while creating it never finished (seen once in a full test
    // run, a supervisor asleep in it for 14 minutes); the files go below in any case.
    let (tx, rx) = std::sync::mpsc::channel();
    let p = prefix.to_string();
    let spawned = std::thread::Builder::new()
        .name("iox2-cleanup".into())
        .spawn(move || {
            cleanup_dead_nodes(&p);
            let _ = tx.send(());
        })
        .is_ok();
    if spawned && rx.recv_timeout(crate::timeouts::IOX_CLEANUP).is_err() {
        eprintln!("swarm: iceoryx2's clean-up of {prefix} did not finish; its files are removed directly");
    }
    let files = leftovers(prefix);
    for f in &files {
        let _ = std::fs::remove_file(f);
        if let Some(d) = f.parent().filter(|d| d.parent() == Some(nodes.as_path())) {
            dirs.insert(d.to_path_buf());
        }
    }
    // The directories of this prefix's nodes (`<root>/nodes/<node id>/`, one per node),
    // once empty; never the root, `nodes/` or `services/` themselves.
    for d in dirs {
        let _ = std::fs::remove_dir(&d);
    }
    files
}

/// Whether a node of `prefix` may be alive (alive, or in a state that cannot be told).
fn any_node_may_live(prefix: &str) -> bool {
    let Ok(cfg) = crate::config(prefix) else {
        return true;
    };
    let mut live = false;
    let listed = Node::<ipc::Service>::list(&cfg, |s| {
        if !matches!(s, NodeState::Dead(_)) {
            live = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    live || listed.is_err()
}

/// A process of `prefix` that found no world and gives up (a vehicle started by hand, or
/// one that outlived its run) removes what its node left — iceoryx2's `global_mgmt`
/// counter, which nothing else would remove — when nothing else of the run lives: no
/// supervisor holds the run's lock and no node of the prefix is alive. Call after the
/// process's own node is dropped. Returns the files removed.
pub fn remove_if_abandoned(prefix: &str) -> Vec<PathBuf> {
    let lock = root_path().join(format!("{prefix}.lock"));
    if std::fs::symlink_metadata(&lock).is_ok() && !lock_is_free(&lock) {
        // (the supervisor cleans up when its run ends)
        return Vec::new();
    }
    if any_node_may_live(prefix) {
        return Vec::new();
    }
    remove_prefix(prefix)
}

/// [`remove_prefix`] for the last process of a run whose supervisor died: again after a
/// while, since under load a file of the prefix (iceoryx2's global_mgmt counter) was seen
/// to reappear after the first pass, about one full test run in ten
/// (`sigkill_of_the_supervisor_takes_every_child_with_it`).
pub fn remove_prefix_settled(prefix: &str) {
    for wait in crate::timeouts::ORPHAN_CLEANUP_PASSES {
        std::thread::sleep(wait);
        remove_prefix(prefix);
    }
}

/// Finds this user's runs whose supervisor is gone (their lock is free) and removes what
/// they left: the clean-up a run does before it starts. Returns the prefixes removed.
pub fn remove_orphaned_runs() -> Vec<String> {
    let root = root_path();
    if !std::fs::symlink_metadata(&root).is_ok_and(|m| m.file_type().is_dir() && m.uid() == uid()) {
        return Vec::new();
    }
    let Ok(rd) = std::fs::read_dir(&root) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in rd.flatten().take(SCAN_ENTRIES) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(prefix) = name.strip_suffix(".lock") else {
            continue;
        };
        if !e.file_type().is_ok_and(|t| t.is_file()) || !lock_is_free(&e.path()) {
            continue;
        }
        remove_prefix(prefix);
        let _ = std::fs::remove_file(e.path());
        removed.push(prefix.to_string());
    }
    remove_stale_node_dirs(&root.join("nodes"));
    removed
}

/// Removes the empty node directories below `nodes` that nobody has touched for
/// [`crate::timeouts::STALE_NODE_DIR`]: what is left of a node whose files went while a
/// run was killed (iceoryx2 creates a node's directory and its files at once, so no live
/// node keeps an empty one that long).
fn remove_stale_node_dirs(nodes: &Path) {
    let Ok(rd) = std::fs::read_dir(nodes) else {
        return;
    };
    for e in rd.flatten().take(SCAN_ENTRIES) {
        let stale = e.metadata().is_ok_and(|m| {
            m.file_type().is_dir()
                && m.modified()
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > crate::timeouts::STALE_NODE_DIR)
        });
        if stale && e.file_type().is_ok_and(|t| t.is_dir()) {
            // (fails, as it should, on a directory that is not empty)
            let _ = std::fs::remove_dir(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_node_counter_is_written_as_iceoryx2_lays_it_out_with_the_version_of_its_name() {
        let b = node_counter_bytes("swarm_1_2_node.0_10_0.global_mgmt", 7).unwrap();
        assert_eq!(u64::from_le_bytes(b[..8].try_into().unwrap()), 10 << 16);
        assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()), 7);
        assert_eq!(&b[12..], &[0; 4]);
        let b = node_counter_bytes("p_node.1_2_3.global_mgmt", 0).unwrap();
        assert_eq!(
            u64::from_le_bytes(b[..8].try_into().unwrap()),
            (1 << 32) | (2 << 16) | 3
        );
        for bad in [
            "p_node.0_10.global_mgmt",
            "p_node.0_10_0_1.global_mgmt",
            "p_node.a_1_0.global_mgmt",
            "p_0_10_0.global_mgmt",
            "p_node.0_10_0",
        ] {
            assert_eq!(node_counter_bytes(bad, 0), None, "{bad}");
        }
    }

    /// Regression: the estimate grew linearly (52 KiB a vehicle, from runs of 3 and 6)
    /// while the vehicles' frame connections grow with the square of the run: at 256
    /// vehicles it asked for 27 MB of a run that touches 99 MB, so a /dev/shm with room
    /// for the one but not the other let the run start and its vehicles die of SIGBUS.
    #[test]
    fn the_shm_estimate_covers_what_runs_touched() {
        // (vehicles, KiB of /dev/shm in use during a `swarm run` of the bench's scenario,
        // `du -sk /dev/shm`, this 2-core guest)
        for (n, used_kib) in [
            (4, 352u64),
            (16, 1532),
            (32, 3532),
            (64, 9464),
            (128, 28444),
            (256, 98668),
        ] {
            let need = shm_need_bytes(n);
            assert!(
                need >= 3 * used_kib * 1024 / 2,
                "N = {n}: {need} B asked for, {used_kib} KiB used"
            );
            assert!(
                need <= 4 * used_kib * 1024,
                "N = {n}: {need} B asked for, {used_kib} KiB used"
            );
        }
    }

    #[test]
    fn only_old_empty_node_directories_are_removed() {
        let nodes = std::env::temp_dir().join(format!("swarm-nodes-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&nodes);
        for d in ["old-empty", "old-full", "new-empty"] {
            std::fs::create_dir_all(nodes.join(d)).unwrap();
        }
        std::fs::write(nodes.join("old-full/x"), "x").unwrap();
        let old = std::time::SystemTime::now() - Duration::from_secs(600);
        for d in ["old-empty", "old-full"] {
            std::fs::File::open(nodes.join(d)).unwrap().set_modified(old).unwrap();
        }
        remove_stale_node_dirs(&nodes);
        assert!(!nodes.join("old-empty").exists());
        assert!(nodes.join("old-full/x").exists(), "a directory with files stays");
        assert!(
            nodes.join("new-empty").exists(),
            "a node being created keeps its directory"
        );
        std::fs::remove_dir_all(&nodes).unwrap();
    }
}
