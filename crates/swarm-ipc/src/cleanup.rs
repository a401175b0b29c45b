//! Removing what a run leaves in shared memory and in the iceoryx2 root: the resources
//! of dead nodes, and the per-prefix `global_mgmt` file iceoryx2 never removes. Also the
//! leftovers of earlier runs whose supervisor died without cleaning up.

use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};

/// Where swarm's runs keep iceoryx2's non-shm files (`global.root_path` of
/// [`crate::config`]; iceoryx2's default is /tmp/iceoryx2/).
pub const ROOT_PATH: &str = "/dev/shm/iceoryx2/";

/// [`ROOT_PATH`] as a path.
pub fn root_path() -> PathBuf {
    PathBuf::from(ROOT_PATH)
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

/// Every file of `prefix` still in /dev/shm or under the iceoryx2 root.
pub fn leftovers(prefix: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let scan = |dir: &Path, out: &mut Vec<PathBuf>| {
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            let Ok(rd) = std::fs::read_dir(&d) else {
                continue;
            };
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else if e.file_name().to_string_lossy().starts_with(prefix) {
                    out.push(p);
                }
            }
        }
    };
    scan(Path::new("/dev/shm"), &mut out);
    scan(&root_path(), &mut out);
    out.sort();
    out.dedup();
    out
}

/// Cleans up everything of `prefix`: dead nodes first (iceoryx2's own way), then the files
/// that remain (the `global_mgmt` counter, and whatever a SIGKILLed process left). Call
/// only when no process of the prefix is alive.
pub fn remove_prefix(prefix: &str) -> Vec<PathBuf> {
    cleanup_dead_nodes(prefix);
    let files = leftovers(prefix);
    for f in &files {
        let _ = std::fs::remove_file(f);
    }
    // (iceoryx2's own per-node directories are shared by every prefix and removed by
    // iceoryx2; touching them could race another run's node creation.)
    files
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

fn pid_alive(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 || *libc::__errno_location() == libc::EPERM }
}

/// Finds swarm prefixes in /dev/shm whose supervisor pid is gone and removes them: the
/// dead-node clean-up a run does before it starts. Returns the prefixes removed.
pub fn remove_orphaned_runs() -> Vec<String> {
    let mut prefixes = std::collections::BTreeSet::new();
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(rest) = name.strip_prefix("swarm_") else {
                continue;
            };
            let mut parts = rest.splitn(3, '_');
            let (Some(pid), Some(nonce)) = (parts.next(), parts.next()) else {
                continue;
            };
            let Ok(pid) = pid.parse::<i32>() else {
                continue;
            };
            if !pid_alive(pid) {
                prefixes.insert(format!("swarm_{pid}_{nonce}_"));
            }
        }
    }
    for p in &prefixes {
        remove_prefix(p);
    }
    prefixes.into_iter().collect()
}
