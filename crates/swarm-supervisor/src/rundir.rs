//! Where a run's results go: `--out DIR`, or `runs/<scenario>-<time>/`.

use std::path::{Path, PathBuf};

/// The run directory for a scenario named `name`.
pub fn choose(out: Option<&Path>, name: &str) -> PathBuf {
    if let Some(o) = out {
        return o.to_path_buf();
    }
    let stamp = chrono::Local::now().format("%Y%m%d-%H%M%S");
    let safe: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let base = PathBuf::from("runs").join(format!("{safe}-{stamp}"));
    let mut p = base.clone();
    let mut k = 1;
    while p.exists() {
        k += 1;
        p = PathBuf::from(format!("{}-{k}", base.display()));
    }
    p
}
