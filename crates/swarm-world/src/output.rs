//! The run directory: the resolved scenario, `trajectory.csv` (streamed, flushed as it
//! goes) and `metrics.json` (written atomically at the end: never half-written).

use crate::metrics::Metrics;
use crate::stepper::Observer;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use swarm_model::radio::Phase;
use swarm_model::{Vector3, VehicleId};
use swarm_scenario::Scenario;

/// Writes `contents` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let write = |tmp: &Path| {
        let mut f = File::create(tmp)?;
        f.write_all(contents)?;
        f.sync_all()
    };
    replace_whole(path, &path.with_extension("tmp"), write, |e| e).map_err(|e| named(path, e))
}

/// Makes `path` whole or not at all: `write` writes `tmp` (beside it), which then takes
/// the name in one rename (`moved` says why it could not). A failed write or rename
/// leaves no `tmp` and whatever `path` held before; one killed on the way leaves `tmp`,
/// never `path` cut short.
pub fn replace_whole<E>(
    path: &Path,
    tmp: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
    moved: impl FnOnce(std::io::Error) -> E,
) -> Result<(), E> {
    // nothing half-written is left
    let removed = |e: E| {
        let _ = std::fs::remove_file(tmp);
        e
    };
    write(tmp).map_err(removed)?;
    std::fs::rename(tmp, path).map_err(|e| removed(moved(e)))
}

/// `e`, saying which file it is about (`No space left on device` alone names nothing).
pub fn named(path: &Path, e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// An open run directory.
pub struct RunDir {
    pub path: PathBuf,
    trajectory: BufWriter<File>,
}

impl RunDir {
    /// Creates the directory and writes the resolved scenario.
    pub fn create(path: &Path, s: &Scenario) -> std::io::Result<Self> {
        std::fs::create_dir_all(path).map_err(|e| named(path, e))?;
        write_atomic(&path.join("scenario.toml"), s.to_toml().as_bytes())?;
        let traj = path.join("trajectory.csv");
        let mut trajectory = BufWriter::new(File::create(&traj).map_err(|e| named(&traj, e))?);
        writeln!(trajectory, "{TRAJECTORY_HEADER}").map_err(|e| named(&traj, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            trajectory,
        })
    }

    /// Opens a run directory the supervisor created (scenario.toml already written):
    /// starts trajectory.csv.
    pub fn open_existing(path: &Path) -> std::io::Result<Self> {
        let traj = path.join("trajectory.csv");
        let mut trajectory = BufWriter::new(File::create(&traj).map_err(|e| named(&traj, e))?);
        writeln!(trajectory, "{TRAJECTORY_HEADER}").map_err(|e| named(&traj, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            trajectory,
        })
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.trajectory
            .flush()
            .map_err(|e| named(&self.path.join("trajectory.csv"), e))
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
            if let Err(e) = writeln!(self.trajectory, "{}", r.to_csv()) {
                return Err(named(&self.path.join("trajectory.csv"), e));
            }
        }
        Ok(())
    }
}

/// What one vehicle looks like in trajectory.csv.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRow {
    pub t_s: f64,
    pub id: VehicleId,
    pub pos: Vector3<f64>,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub turn_radps: f64,
    pub phase: Option<Phase>,
    pub alive: bool,
}

pub const TRAJECTORY_HEADER: &str = "time_s,vehicle,x_m,y_m,z_m,heading_rad,speed_mps,turn_radps,phase,alive";

impl TrajectoryRow {
    pub fn to_csv(&self) -> String {
        let phase = self.phase.map(|p| p.name().to_string()).unwrap_or_else(|| "-".into());
        format!(
            "{:.3},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{}",
            self.t_s,
            self.id,
            self.pos.x,
            self.pos.y,
            self.pos.z,
            self.heading_rad,
            self.speed_mps,
            self.turn_radps,
            phase,
            u8::from(self.alive)
        )
    }
}
