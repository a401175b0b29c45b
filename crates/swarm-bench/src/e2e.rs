//! End to end: `swarm run SCENARIO --out DIR -q` as a user runs it (supervisor, world
//! process, one process per vehicle), timed on the wall clock; the real-time factor is
//! the run's `sim_time_s` (metrics.json) over that wall time, start-up included. While a
//! run goes, the memory of its world and vehicle processes is sampled from
//! `/proc/<pid>/smaps_rollup`.

use crate::common::{children_of, comm, mem, sibling_exe, spawn, Mem};
use anyhow::{anyhow, Context, Result};
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Serialize)]
pub struct RunFigures {
    pub scenario: String,
    pub vehicles: usize,
    pub success: bool,
    pub sim_time_s: f64,
    pub ticks: u64,
    pub wall_s: f64,
    pub realtime_factor: f64,
    pub ticks_per_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct MemFigures {
    pub scenario: String,
    pub vehicles: usize,
    /// Samples taken while every process was up; the figures are from the middle one.
    pub samples: usize,
    pub world: Mem,
    pub vehicle_pss_mean_kib: f64,
    pub vehicle_pss_max_kib: u64,
    pub vehicle_rss_mean_kib: f64,
    pub vehicle_private_mean_kib: f64,
}

struct Sample {
    world: Mem,
    vehicles: Vec<Mem>,
}

/// Runs `swarm run file` to its end; with `sample_mem`, samples memory every 50 ms.
pub fn swarm_run(file: &Path, out: &Path, sample_mem: bool) -> Result<(RunFigures, Option<MemFigures>)> {
    let _ = std::fs::remove_dir_all(out);
    let s = swarm_scenario::load(file)?;
    let n = s.ugvs.len() + 1;
    let args = vec![
        "run".into(),
        file.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "-q".into(),
        // (the pictures are drawn after the run: their cost is the record section's)
        "--no-plot".into(),
    ];
    let t0 = Instant::now();
    let mut child = spawn(&sibling_exe("swarm")?, &args, &[])?;
    let pid = child.id();
    let mut samples: Vec<Sample> = Vec::new();
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if sample_mem {
            let kids = children_of(pid);
            if kids.len() == n + 1 {
                let mut world = None;
                let mut vehicles = Vec::with_capacity(n);
                for k in kids {
                    let Some(m) = mem(k) else { continue };
                    if comm(k) == "world" {
                        world = Some(m);
                    } else {
                        vehicles.push(m);
                    }
                }
                if let (Some(world), true) = (world, vehicles.len() == n) {
                    samples.push(Sample { world, vehicles });
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    let wall_s = t0.elapsed().as_secs_f64();
    if !status.success() {
        return Err(anyhow!("`swarm run {}` failed: {status}", file.display()));
    }
    let text = std::fs::read_to_string(out.join("metrics.json")).context("metrics.json")?;
    let m: swarm_world::Metrics = serde_json::from_str(&text).context("metrics.json")?;
    let figures = RunFigures {
        scenario: m.scenario.clone(),
        vehicles: n,
        success: m.success,
        sim_time_s: m.sim_time_s,
        ticks: m.ticks,
        wall_s,
        realtime_factor: m.sim_time_s / wall_s,
        ticks_per_s: m.ticks as f64 / wall_s,
    };
    let memf = if samples.is_empty() {
        None
    } else {
        let mid = &samples[samples.len() / 2];
        let nv = mid.vehicles.len() as f64;
        Some(MemFigures {
            scenario: m.scenario,
            vehicles: n,
            samples: samples.len(),
            world: mid.world,
            vehicle_pss_mean_kib: mid.vehicles.iter().map(|v| v.pss_kib as f64).sum::<f64>() / nv,
            vehicle_pss_max_kib: mid.vehicles.iter().map(|v| v.pss_kib).max().unwrap_or(0),
            vehicle_rss_mean_kib: mid.vehicles.iter().map(|v| v.rss_kib as f64).sum::<f64>() / nv,
            vehicle_private_mean_kib: mid.vehicles.iter().map(|v| v.private_kib as f64).sum::<f64>() / nv,
        })
    };
    Ok((figures, memf))
}

/// The cost of `swarm run --profile`: `pairs` runs of `file` without and with it,
/// alternating, medians of wall time and of the CPU (user + sys) of every process of the
/// run (getrusage of the reaped children).
#[derive(Debug, Clone, Serialize)]
pub struct ProfileCost {
    pub scenario: String,
    pub pairs: usize,
    pub ticks: u64,
    pub wall_plain_s: f64,
    pub wall_profiled_s: f64,
    pub cpu_plain_s: f64,
    pub cpu_profiled_s: f64,
}

impl ProfileCost {
    pub fn wall_overhead(&self) -> f64 {
        self.wall_profiled_s / self.wall_plain_s - 1.0
    }
    pub fn cpu_overhead(&self) -> f64 {
        self.cpu_profiled_s / self.cpu_plain_s - 1.0
    }
}

fn children_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we own.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe {
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru);
    }
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

fn median(v: Vec<f64>) -> f64 {
    swarm_profile::median(v).unwrap_or(f64::NAN)
}

/// One `swarm run file --out dir -q` with `flags`: its wall time, the CPU of all its
/// processes, its metrics.json.
fn timed_run(file: &Path, dir: &Path, flags: &[&str]) -> Result<(f64, f64, serde_json::Value)> {
    let _ = std::fs::remove_dir_all(dir);
    let mut args = vec![
        "run".to_string(),
        file.display().to_string(),
        "--out".into(),
        dir.display().to_string(),
        "-q".into(),
    ];
    args.extend(flags.iter().map(|f| f.to_string()));
    let c0 = children_cpu_s();
    let t0 = Instant::now();
    let status = spawn(&sibling_exe("swarm")?, &args, &[])?.wait()?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = children_cpu_s() - c0;
    if !status.success() {
        return Err(anyhow!("swarm run {} {flags:?} failed: {status}", file.display()));
    }
    let m = serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json"))?)?;
    Ok((wall, cpu, m))
}

pub fn profile_cost(file: &Path, out: &Path, pairs: usize) -> Result<ProfileCost> {
    let s = swarm_scenario::load(file)?;
    let (mut wp, mut wq, mut cp, mut cq) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut ticks = 0;
    for k in 0..pairs {
        for profiled in [false, true] {
            let dir = out.join(format!("profile-cost-{k}-{profiled}"));
            let flags: &[&str] = if profiled {
                &["--no-plot", "--profile"]
            } else {
                &["--no-plot"]
            };
            let (wall, cpu, m) = timed_run(file, &dir, flags)?;
            ticks = m["ticks"].as_u64().unwrap_or(0);
            let _ = std::fs::remove_dir_all(&dir);
            if profiled {
                wq.push(wall);
                cq.push(cpu);
            } else {
                wp.push(wall);
                cp.push(cpu);
            }
        }
    }
    Ok(ProfileCost {
        scenario: s.name,
        pairs,
        ticks,
        wall_plain_s: median(wp),
        wall_profiled_s: median(wq),
        cpu_plain_s: median(cp),
        cpu_profiled_s: median(cq),
    })
}

/// The cost of recording: `pairs` rounds of `file` with `--no-record`, the default
/// recording (the view) and `--record` (everything), in turn; medians of wall time and
/// of the CPU of every process of the run; the file sizes; and the time `swarm plot`
/// takes on the full recording.
#[derive(Debug, Clone, Serialize)]
pub struct RecordCost {
    pub scenario: String,
    pub pairs: usize,
    pub ticks: u64,
    pub sim_time_s: f64,
    /// Per variant (none, view, full): median wall s, median CPU s, run.mcap bytes.
    pub variants: Vec<(String, f64, f64, u64)>,
    pub plot_wall_s: f64,
}

impl RecordCost {
    fn get(&self, name: &str) -> Option<&(String, f64, f64, u64)> {
        self.variants.iter().find(|v| v.0 == name)
    }
    /// (wall, CPU) overhead of `variant` over no recording.
    pub fn overhead(&self, variant: &str) -> (f64, f64) {
        match (self.get("none"), self.get(variant)) {
            (Some(n), Some(v)) => (v.1 / n.1 - 1.0, v.2 / n.2 - 1.0),
            _ => (f64::NAN, f64::NAN),
        }
    }
    /// run.mcap bytes per simulated second of `variant`.
    pub fn bytes_per_sim_s(&self, variant: &str) -> f64 {
        self.get(variant).map_or(f64::NAN, |v| v.3 as f64 / self.sim_time_s)
    }
}

pub fn record_cost(file: &Path, out: &Path, pairs: usize) -> Result<RecordCost> {
    let s = swarm_scenario::load(file)?;
    let variants: [(&str, &[&str]); 3] = [("none", &["--no-record"]), ("view", &[]), ("full", &["--record"])];
    let mut walls = vec![Vec::new(); 3];
    let mut cpus = vec![Vec::new(); 3];
    let mut sizes = [0u64; 3];
    let (mut ticks, mut sim) = (0, 0.0);
    let mut plot = Vec::new();
    for k in 0..pairs {
        for (i, (name, flags)) in variants.iter().enumerate() {
            let dir = out.join(format!("record-cost-{k}-{name}"));
            let mut with: Vec<&str> = vec!["--no-plot"];
            with.extend(flags.iter());
            let (wall, cpu, m) = timed_run(file, &dir, &with)?;
            ticks = m["ticks"].as_u64().unwrap_or(0);
            sim = m["sim_time_s"].as_f64().unwrap_or(f64::NAN);
            sizes[i] = std::fs::metadata(dir.join("run.mcap")).map(|m| m.len()).unwrap_or(0);
            walls[i].push(wall);
            cpus[i].push(cpu);
            if *name == "full" {
                let t0 = Instant::now();
                let status = spawn(
                    &sibling_exe("swarm")?,
                    &["plot".to_string(), dir.display().to_string()],
                    &[],
                )?
                .wait()?;
                if !status.success() {
                    return Err(anyhow!("swarm plot {} failed: {status}", dir.display()));
                }
                plot.push(t0.elapsed().as_secs_f64());
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
    Ok(RecordCost {
        scenario: s.name,
        pairs,
        ticks,
        sim_time_s: sim,
        variants: variants
            .iter()
            .enumerate()
            .map(|(i, (n, _))| {
                (
                    n.to_string(),
                    median(walls[i].clone()),
                    median(cpus[i].clone()),
                    sizes[i],
                )
            })
            .collect(),
        plot_wall_s: median(plot),
    })
}

/// The tick lag of one realtime run (µs: how late each tick started after it was due, as
/// the profile's `lag` histogram has it).
#[derive(Debug, Clone, Serialize)]
pub struct RealtimeLag {
    pub scenario: String,
    pub run: usize,
    pub ticks: u64,
    pub world_p50_us: f64,
    pub world_p99_us: f64,
    pub world_max_us: f64,
    /// The worst vehicle's p50 and p99 (its own control timer's lag).
    pub vehicle_p50_us: f64,
    pub vehicle_p99_us: f64,
    pub worst_vehicle: String,
    /// Realtime events of the run: vehicles silent for 2 periods, world stalls.
    pub silences: usize,
    pub world_stalls: usize,
}

/// `runs` realtime runs of `file` with `--profile`, one after the other: each one's
/// tick lag, the world's and its vehicles'.
pub fn realtime_lag(file: &Path, out: &Path, runs: usize) -> Result<Vec<RealtimeLag>> {
    let s = swarm_scenario::load(file)?;
    let mut figures = Vec::new();
    for run in 0..runs {
        let dir = out.join(format!("realtime-{run}"));
        let _ = std::fs::remove_dir_all(&dir);
        let args: Vec<String> = [
            "run",
            &file.display().to_string(),
            "--mode",
            "realtime",
            "--profile",
            "--no-plot",
            "-q",
            "--out",
            &dir.display().to_string(),
        ]
        .iter()
        .map(|a| a.to_string())
        .collect();
        let status = spawn(&sibling_exe("swarm")?, &args, &[])?.wait()?;
        if !status.success() {
            return Err(anyhow!("swarm run --mode realtime {} failed: {status}", file.display()));
        }
        let read = |f: &str| -> Result<serde_json::Value> {
            let p = dir.join(f);
            let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
            Ok(serde_json::from_str(&text)?)
        };
        let (profile, metrics) = (read("profile.json")?, read("metrics.json")?);
        let lag = |p: &serde_json::Value, k: &str| p["hist"]["lag"][k].as_f64().unwrap_or(f64::NAN);
        let procs = profile["processes"].as_array().cloned().unwrap_or_default();
        let world = procs
            .iter()
            .find(|p| p["role"] == "world")
            .ok_or_else(|| anyhow!("no world in the profile"))?;
        let worst = procs
            .iter()
            .filter(|p| p["role"] != "world" && p["role"] != "supervisor")
            .max_by(|a, b| lag(a, "p99_us").total_cmp(&lag(b, "p99_us")))
            .ok_or_else(|| anyhow!("no vehicle in the profile"))?;
        let events = metrics["events"].as_array().cloned().unwrap_or_default();
        figures.push(RealtimeLag {
            scenario: s.name.clone(),
            run,
            ticks: metrics["ticks"].as_u64().unwrap_or(0),
            world_p50_us: lag(world, "p50_us"),
            world_p99_us: lag(world, "p99_us"),
            world_max_us: lag(world, "max_us"),
            vehicle_p50_us: lag(worst, "p50_us"),
            vehicle_p99_us: lag(worst, "p99_us"),
            worst_vehicle: worst["name"].as_str().unwrap_or("?").to_string(),
            silences: events.iter().filter(|e| e["event"] == "silent").count(),
            world_stalls: metrics["world_stalls"].as_array().map_or(0, Vec::len),
        });
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(figures)
}
