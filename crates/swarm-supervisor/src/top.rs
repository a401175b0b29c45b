//! `swarm top`: the live table of a running run's processes (rate, lag, CPU, phase), read
//! from the live status files every process of a `--live` or `--profile` run rewrites.

use crate::SwarmError;
use std::path::{Path, PathBuf};

/// `swarm top`: redraws the live status of the run in `dir` (default: the newest run
/// directory under `runs/` with live files) every `interval` until the run ends (its live
/// files are gone or every process has exited), or once.
pub fn top(dir: Option<&Path>, once: bool, interval: std::time::Duration) -> Result<(), SwarmError> {
    use std::io::{IsTerminal, Write};
    let dir = match dir {
        Some(d) => d.to_path_buf(),
        None => newest_live_run(Path::new("runs")).ok_or_else(|| {
            SwarmError::invalid(anyhow::anyhow!(
                "no run directory under runs/ has live status (start the run with --live or --profile, or name its directory)"
            ))
        })?,
    };
    let tty = std::io::stdout().is_terminal();
    let started = std::time::Instant::now();
    let mut seen = false;
    loop {
        let st = swarm_profile::live::read_all(&dir);
        if st.is_empty() {
            if seen {
                println!("the run has ended; its results are in {}", dir.display());
                return Ok(());
            }
            if once || started.elapsed() > crate::timeouts::TOP_APPEAR {
                return Err(SwarmError::invalid(anyhow::anyhow!(
                    "no live status in {} (is the run going, started with --live or --profile?)",
                    dir.display()
                )));
            }
        } else {
            seen = true;
            let table = swarm_profile::live::render(&dir, &st);
            if tty && !once {
                print!("\x1b[2J\x1b[H");
            }
            print!("{table}");
            let _ = std::io::stdout().flush();
            if once || st.iter().all(|x| x.state == "exited") {
                return Ok(());
            }
        }
        std::thread::sleep(interval);
    }
}

/// The most recently modified directory directly under `runs` that holds a live status file.
fn newest_live_run(runs: &Path) -> Option<PathBuf> {
    let has_live = |d: &Path| {
        std::fs::read_dir(d)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| e.file_name().to_string_lossy().starts_with("live-"))
    };
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    for e in std::fs::read_dir(runs).into_iter().flatten().flatten() {
        let p = e.path();
        if !p.is_dir() || !has_live(&p) {
            continue;
        }
        let t = e.metadata().and_then(|m| m.modified()).unwrap_or(std::time::UNIX_EPOCH);
        if best.as_ref().is_none_or(|(bt, _)| t > *bt) {
            best = Some((t, p));
        }
    }
    best.map(|(_, p)| p)
}
