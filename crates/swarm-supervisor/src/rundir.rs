//! Where a run's results go: `--out DIR`, or `runs/<scenario>-<time>/`. Every reason a
//! directory cannot take a run is found by [`choose`] before anything is written, so a
//! refused start leaves nothing behind.

use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

/// The longest file name most file systems take (bytes).
const NAME_MAX: usize = 255;

/// Why a directory cannot take a run's results (invalid input: exit 2).
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("output directory {}: {} is a file, not a directory", .path.display(), .file.display())]
    NotADirectory { path: PathBuf, file: PathBuf },
    #[error("output directory {}: {} is a {fs} file system, which takes no results", .path.display(), .at.display())]
    SpecialFileSystem {
        path: PathBuf,
        at: PathBuf,
        fs: &'static str,
    },
    #[error("output directory {}: cannot write in {}: {err}", .path.display(), .at.display())]
    NotWritable {
        path: PathBuf,
        at: PathBuf,
        err: std::io::Error,
    },
    #[error("output directory {}: a name component of {len} bytes is longer than the file system takes ({NAME_MAX})", .path.display())]
    NameTooLong { path: PathBuf, len: usize },
    #[error("output directory {}: {err}", .path.display())]
    Io { path: PathBuf, err: std::io::Error },
}

/// The run directory for a scenario named `name`: `out` when given, else a new
/// `runs/<name>-<time>[-k]`. Checked as [`check`] does; nothing is created.
pub fn choose(out: Option<&Path>, name: &str) -> Result<PathBuf, RunDirError> {
    let dir = match out {
        Some(o) => o.to_path_buf(),
        None => {
            let stamp = chrono::Local::now().format("%Y%m%d-%H%M%S");
            let base =
                PathBuf::from("runs").join(format!("{}-{stamp}", sanitise(name, swarm_scenario::MAX_NAME_BYTES)));
            let mut p = base.clone();
            let mut k = 1;
            while p.exists() {
                k += 1;
                p = PathBuf::from(format!("{}-{k}", base.display()));
            }
            p
        }
    };
    check(&dir)?;
    Ok(dir)
}

/// A name as (part of) a file name of at most `max` characters: ASCII letters, digits,
/// `.`, `-`, `+` and `_`; anything else, and a leading `.`, becomes `_` (so that no name
/// is hidden, `.` or `..`).
pub fn sanitise(name: &str, max: usize) -> String {
    name.chars()
        .enumerate()
        .map(|(i, c)| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '+' | '_') || (c == '.' && i > 0) {
                c
            } else {
                '_'
            }
        })
        .take(max)
        .collect()
}

/// Whether `dir` can be created (or is a directory already) and written to: no component
/// too long, no file on the way, not on /proc or /sys, the nearest existing directory
/// writable by this user.
pub fn check(dir: &Path) -> Result<(), RunDirError> {
    let path = dir.to_path_buf();
    if let Some(len) = dir.components().map(|c| c.as_os_str().len()).max() {
        if len > NAME_MAX {
            return Err(RunDirError::NameTooLong { path, len });
        }
    }
    // the nearest part of the path that exists
    let mut at = dir.to_path_buf();
    loop {
        match std::fs::metadata(&at) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => return Err(RunDirError::NotADirectory { path, file: at }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) if e.raw_os_error() == Some(libc::ENOTDIR) => {}
            Err(err) => return Err(RunDirError::Io { path, err }),
        }
        at = match at.parent() {
            Some(p) if p.as_os_str().is_empty() => PathBuf::from("."),
            Some(p) => p.to_path_buf(),
            None => break,
        };
    }
    if let Some(fs) = special_fs(&at) {
        return Err(RunDirError::SpecialFileSystem { path, at, fs });
    }
    let c = std::ffi::CString::new(at.as_os_str().as_bytes()).map_err(|_| RunDirError::Io {
        path: path.clone(),
        err: std::io::Error::other("the path holds a NUL byte"),
    })?;
    // SAFETY: `c` is a NUL-terminated path; access only reads it.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } != 0 {
        return Err(RunDirError::NotWritable {
            path,
            at,
            err: std::io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// The name of a kernel file system that holds no user files (/proc, /sys, …), if `p` is
/// on one.
fn special_fs(p: &Path) -> Option<&'static str> {
    let c = std::ffi::CString::new(p.as_os_str().as_bytes()).ok()?;
    // SAFETY: statfs writes into the zeroed struct we own; `c` is NUL-terminated.
    let mut st: libc::statfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    #[allow(clippy::unnecessary_cast)]
    match st.f_type as i64 {
        0x9fa0 => Some("proc"),
        0x6265_6572 => Some("sysfs"),
        0x1cd1 => Some("devpts"),
        0x6462_6720 => Some("debugfs"),
        0x2756_2ff4 | 0x7363_6673 => Some("securityfs"),
        0x2756_2ff3 | 0x6367_7270 => Some("cgroup"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("swarm-rundir-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_file_on_the_way_is_refused_naming_it() {
        let d = tmp("file");
        let f = d.join("a-file");
        std::fs::write(&f, "x").unwrap();
        for out in [f.clone(), f.join("under"), f.join("under/deeper")] {
            match check(&out) {
                Err(RunDirError::NotADirectory { file, .. }) => assert_eq!(file, f),
                other => panic!("{}: {other:?}", out.display()),
            }
        }
        assert!(check(&d.join("new/run")).is_ok());
        assert!(!d.join("new").exists(), "check creates nothing");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn names_become_safe_file_names() {
        assert_eq!(sanitise("kinematic-5", 80), "kinematic-5");
        assert_eq!(sanitise("a/b c", 80), "a_b_c");
        assert_eq!(sanitise("..", 80), "_.", "never `..`");
        assert_eq!(sanitise(".hidden", 3), "_hi");
    }

    #[test]
    fn proc_and_sys_are_refused() {
        for p in ["/proc/swarm-run", "/sys/swarm-run/x"] {
            let e = check(Path::new(p)).unwrap_err();
            assert!(matches!(e, RunDirError::SpecialFileSystem { .. }), "{p}: {e}");
            assert!(e.to_string().contains(p), "{e}");
        }
    }

    #[test]
    fn a_name_longer_than_the_file_system_takes_is_refused() {
        let long = "x".repeat(300);
        let e = check(&std::env::temp_dir().join(&long)).unwrap_err();
        assert!(matches!(e, RunDirError::NameTooLong { len: 300, .. }), "{e}");
    }
}
