//! The run directory: the resolved scenario, `trajectory.csv` (streamed, flushed as it
//! goes) and `metrics.json` (written atomically at the end: never half-written).

use crate::stepper::Observer;
use crate::world::{Metrics, TrajectoryRow, TRAJECTORY_HEADER};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use swarm_scenario::Scenario;

/// Writes `contents` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        let mut f = File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// An open run directory.
pub struct RunDir {
    pub path: PathBuf,
    trajectory: BufWriter<File>,
}

impl RunDir {
    /// Creates the directory and writes the resolved scenario.
    pub fn create(path: &Path, s: &Scenario) -> std::io::Result<Self> {
        std::fs::create_dir_all(path)?;
        write_atomic(&path.join("scenario.toml"), s.to_toml().as_bytes())?;
        let mut trajectory = BufWriter::new(File::create(path.join("trajectory.csv"))?);
        writeln!(trajectory, "{TRAJECTORY_HEADER}")?;
        Ok(Self {
            path: path.to_path_buf(),
            trajectory,
        })
    }

    /// Opens a run directory the supervisor created (scenario.toml already written):
    /// starts trajectory.csv.
    pub fn open_existing(path: &Path) -> std::io::Result<Self> {
        let mut trajectory = BufWriter::new(File::create(path.join("trajectory.csv"))?);
        writeln!(trajectory, "{TRAJECTORY_HEADER}")?;
        Ok(Self {
            path: path.to_path_buf(),
            trajectory,
        })
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.trajectory.flush()
    }

    pub fn write_metrics(&mut self, m: &Metrics) -> std::io::Result<()> {
        self.flush()?;
        let json = serde_json::to_string_pretty(m).map_err(std::io::Error::other)?;
        write_atomic(&self.path.join("metrics.json"), json.as_bytes())
    }

    pub fn write_json(&self, name: &str, v: &impl serde::Serialize) -> std::io::Result<()> {
        let json = serde_json::to_string_pretty(v).map_err(std::io::Error::other)?;
        write_atomic(&self.path.join(name), json.as_bytes())
    }
}

impl Observer for RunDir {
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()> {
        for r in rows {
            writeln!(self.trajectory, "{}", r.to_csv())?;
        }
        Ok(())
    }
}
