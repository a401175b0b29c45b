//! The bench's floor of swarm's design: the bare iceoryx2 loop woken by swarm's futex
//! barrier instead of an event per child per tick, run as a user runs it
//! (`swarm-bench --only bare`).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Every file under `dir` (recursively) whose name contains `needle`.
fn files_named(dir: &Path, needle: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for e in entries.flatten() {
        let p = e.path();
        if e.file_name().to_string_lossy().contains(needle) {
            found.push(p.clone());
        }
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            found.extend(files_named(&p, needle));
        }
    }
    found
}

/// Both bare loops answer every recorded tick; on the barrier every wake-up reaches its
/// child (no child waits out its timeout: with the world's release taken out, each tick
/// would wait 0.5 s and count); the results say which loop is which; nothing of the
/// bench's prefix stays in /dev/shm.
#[test]
fn the_bare_loop_on_the_barrier_answers_every_tick_and_every_wake_up_arrives() {
    let out = std::env::temp_dir().join(format!("swarm-bench-floor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let child = Command::new(env!("CARGO_BIN_EXE_swarm-bench"))
        .args(["--quick", "--only", "bare", "--ns", "3,4", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start swarm-bench");
    let pid = child.id();
    let done = child.wait_with_output().expect("wait for swarm-bench");
    assert!(
        done.status.success(),
        "swarm-bench failed: {:?}\n{}",
        done.status,
        String::from_utf8_lossy(&done.stderr)
    );
    let text = std::fs::read_to_string(out.join("results.json")).expect("results.json");
    let r: serde_json::Value = serde_json::from_str(&text).expect("results.json is JSON");
    for (list, wake) in [("bare_scaling", "events"), ("bare_barrier_scaling", "barrier")] {
        let runs = r[list].as_array().unwrap_or_else(|| panic!("{list} missing: {text}"));
        let ns: Vec<u64> = runs.iter().map(|b| b["n"].as_u64().unwrap()).collect();
        assert_eq!(ns, [3, 4], "{list}");
        for b in runs {
            assert_eq!(b["wake"], wake, "{list}: {b}");
            let ticks = b["ticks"].as_u64().unwrap();
            assert_eq!(ticks, 250, "{list}: {b}");
            assert_eq!(b["tick"]["n"].as_u64(), Some(ticks), "{list}: every tick recorded: {b}");
            assert_eq!(
                b["child_timeouts"].as_u64(),
                Some(0),
                "{list}: a wake-up did not arrive: {b}"
            );
            assert!(
                b["ticks_per_s"].as_f64().is_some_and(|x| x.is_finite() && x > 0.0),
                "{b}"
            );
        }
    }
    let md = std::fs::read_to_string(out.join("results.md")).expect("results.md");
    assert!(md.contains("The floor of swarm's design"), "{md}");
    let left = files_named(Path::new("/dev/shm"), &format!("swbench_{pid}_"));
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}
