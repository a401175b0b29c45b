//! Lockstep scaling: the real world loop (`swarm_ipc_world::run` over
//! `WorldPorts`, in this process) against N real `swarm vehicle` processes, trivial or
//! real controllers, timed per tick through the loop's `Observer::tick` hook (called once
//! after every tick, so the interval between two calls is one whole tick: publish to every
//! vehicle, wait for every reply, apply, advance). Plus the in-process cost of the world
//! alone and of the agents, to split a tick into IPC and compute.

use crate::common::{sibling_exe, spawn, Hist, Pcts, Procs};
use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use swarm_controller::Mode;
use swarm_controller::{Command, OwnState, Vehicle, VehicleOutput};
use swarm_ipc_world::{WorldOptions, WorldPorts};
use swarm_model::agent::ModelKind;
use swarm_model::VehicleId;
use swarm_scenario::{Scenario, UgvStart};
use swarm_world::stepper::Observer;
use swarm_world::TrajectoryRow;
use swarm_world::World;

/// A lockstep scenario with `n` vehicle processes (the UAV and n − 1 UGVs) that runs
/// exactly `ticks` ticks: `random_starts(Kinematic, n − 1, seed)`, topped up when its
/// 1.2 rad sector cannot hold that many UGVs 1 m apart (it gives up after 100 000 tries;
/// at n − 1 = 255 it places fewer), with more UGVs on arcs beyond 14 m, 1.2 m apart.
pub fn scenario(n: usize, ticks: u64, seed: u64) -> Scenario {
    let want = n.saturating_sub(1).max(1);
    let mut s = swarm_scenario::random_starts(ModelKind::Kinematic, want, seed);
    let mut ring = 0;
    while s.ugvs.len() < want {
        let r = 15.0 + 1.2 * ring as f64;
        let per = (2.0 * std::f64::consts::PI * r / 1.2).floor() as usize;
        for k in 0..per {
            if s.ugvs.len() >= want {
                break;
            }
            let a = 2.0 * std::f64::consts::PI * k as f64 / per as f64;
            s.ugvs.push(UgvStart {
                x_m: r * a.cos(),
                y_m: r * a.sin(),
                heading_deg: (a.to_degrees() + 180.0) % 360.0 - 180.0,
            });
        }
        ring += 1;
    }
    s.name = format!("bench-{n}");
    s.time.time_limit_s = ticks as f64 * s.time.dt_s();
    s.time.stop_on_formation = false;
    s.time.hold_s = s.time.hold_s.min(s.time.time_limit_s / 2.0);
    // (a restart's back-off must fall within the time limit, however short the run)
    s.restart.backoff_s = s.restart.backoff_s.min(s.time.time_limit_s);
    s
}

/// Writes `s` where a vehicle process can load it.
pub fn write_scenario(s: &Scenario, dir: &Path) -> Result<std::path::PathBuf> {
    std::fs::create_dir_all(dir)?;
    let p = dir.join(format!("{}.toml", s.name));
    std::fs::write(&p, s.to_toml()).with_context(|| format!("writing {}", p.display()))?;
    // It must load back as what we run.
    swarm_scenario::load(&p).with_context(|| format!("{} does not load", p.display()))?;
    Ok(p)
}

struct TickTimer {
    last: Option<Instant>,
    count: u64,
    warmup: u64,
    hist: Hist,
    first_recorded: Option<Instant>,
    /// The vehicle processes, and the on-CPU time of all of them and of this thread (the
    /// world's loop) when the recorded ticks began.
    pids: Vec<u32>,
    cpu_at_start: Option<(u64, u64)>,
}

/// The time all threads of a process have run on a CPU, ns (`/proc/<pid>/task/*/schedstat`:
/// exact, unlike the clock ticks of `stat`, whose truncation summed over 256 processes
/// would be seconds; the process's own `schedstat` is its main thread's alone).
fn on_cpu_ns(pid: u32) -> Option<u64> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    let mut sum = 0u64;
    for t in tasks.flatten() {
        let text = std::fs::read_to_string(t.path().join("schedstat")).unwrap_or_default();
        sum += text
            .split_whitespace()
            .next()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0);
    }
    Some(sum)
}

/// The on-CPU time of every process in `pids`, summed (ns; one that is gone counts 0).
fn vehicles_on_cpu_ns(pids: &[u32]) -> u64 {
    pids.iter().filter_map(|&p| on_cpu_ns(p)).sum()
}

/// The on-CPU time of this thread (ns).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we own; this clock exists on Linux.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if r != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Observer for TickTimer {
    fn rows(&mut self, _rows: &[TrajectoryRow]) -> std::io::Result<()> {
        Ok(())
    }
    fn tick(&mut self, _world: &World) {
        let now = Instant::now();
        if let Some(last) = self.last {
            if self.count > self.warmup {
                self.hist.record(now - last);
            } else if self.count == self.warmup {
                self.first_recorded = Some(last);
                let vehicles = vehicles_on_cpu_ns(&self.pids);
                self.cpu_at_start = Some((thread_cpu_ns(), vehicles));
            }
        }
        self.last = Some(now);
        self.count += 1;
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct SwarmScaling {
    pub n: usize,
    pub controllers: String,
    pub ticks: u64,
    /// Ticks per wall second over the recorded ticks.
    pub ticks_per_s: f64,
    pub realtime_factor: f64,
    pub tick: Pcts,
    /// Spawn of N vehicle processes until all connected.
    pub startup_s: f64,
    /// Ticks the world started with one broadcast on the futex barrier.
    pub barrier_ticks: u64,
    /// On-CPU time per recorded tick (µs): the world's loop (this thread) …
    pub cpu_world_us: f64,
    /// … and all vehicle processes together.
    pub cpu_vehicles_us: f64,
}

impl SwarmScaling {
    /// How many cores the processes kept busy on average over the recorded ticks.
    pub fn cores_busy(&self) -> f64 {
        (self.cpu_world_us + self.cpu_vehicles_us) / self.tick_mean_us()
    }

    fn tick_mean_us(&self) -> f64 {
        1e6 / self.ticks_per_s
    }
}

impl Compute {
    /// The radio's cost per copy sent (ns): the world's compute with the real agents'
    /// traffic less that with trivial answers, over the copies sent.
    pub fn radio_ns_per_copy(&self) -> Option<f64> {
        (self.radio_sends_per_tick > 0.0)
            .then(|| (self.world_real_us - self.world_trivial_us) * 1e3 / self.radio_sends_per_tick)
    }
}

/// Runs the world loop for `s` against its vehicle processes (`events`: the vehicles
/// keep the per-vehicle events, `SWARM_BARRIER=0`, instead of the futex barrier).
pub fn swarm(s: &Scenario, file: &Path, trivial: bool, events: bool, warmup: u64) -> Result<SwarmScaling> {
    let n = s.ugvs.len() + 1;
    let mut procs = Procs::new();
    let mut ports = WorldPorts::create(&procs.prefix, n)?;
    let exe = sibling_exe("swarm")?;
    let mut env: Vec<(&str, &str)> = Vec::new();
    if trivial {
        env.push(("SWARM_TRIVIAL_CONTROLLER", "1"));
    }
    if events {
        env.push(("SWARM_BARRIER", "0"));
    }
    let t0 = Instant::now();
    for i in 0..n as u16 {
        let args = vec![
            "vehicle".into(),
            VehicleId::from_index(i).name(),
            "--prefix".into(),
            procs.prefix.clone(),
            "--scenario".into(),
            file.display().to_string(),
            "--mode".into(),
            "lockstep".into(),
            "--world-pid".into(),
            std::process::id().to_string(),
            "--connect-timeout-s".into(),
            "120".into(),
        ];
        procs.kids.push(spawn(&exe, &args, &env)?);
    }
    let pids: Vec<u32> = procs.kids.iter().map(|k| k.id()).collect();
    let shutdown = AtomicBool::new(false);
    ports.wait_for_vehicles(Duration::from_secs(180), &shutdown)?;
    let startup_s = t0.elapsed().as_secs_f64();
    let opts = WorldOptions {
        mode: Mode::Lockstep,
        startup_timeout: Duration::from_secs(180),
        reply_timeout: Duration::from_secs(60),
        ..WorldOptions::default()
    };
    let mut timer = TickTimer {
        last: None,
        count: 0,
        warmup,
        hist: Hist::new()?,
        first_recorded: None,
        pids,
        cpu_at_start: None,
    };
    let m = swarm_ipc_world::run(
        s,
        &mut ports,
        &opts,
        &shutdown,
        &mut timer,
        &mut swarm_profile::Probe::off(),
    )?;
    let end = timer.last.unwrap_or_else(Instant::now);
    let recorded = timer.hist.len();
    let world_cpu_end = thread_cpu_ns();
    let vehicles_cpu_end = vehicles_on_cpu_ns(&timer.pids);
    let (cpu_world_us, cpu_vehicles_us) = match timer.cpu_at_start {
        Some((w, v)) if recorded > 0 => (
            world_cpu_end.saturating_sub(w) as f64 / 1e3 / recorded as f64,
            vehicles_cpu_end.saturating_sub(v) as f64 / 1e3 / recorded as f64,
        ),
        _ => (f64::NAN, f64::NAN),
    };
    let wall = timer
        .first_recorded
        .map(|t| (end - t).as_secs_f64())
        .unwrap_or(f64::NAN);
    ports.stop_all();
    procs.finish(Duration::from_secs(10));
    let ticks_per_s = recorded as f64 / wall;
    Ok(SwarmScaling {
        n,
        controllers: match (trivial, events) {
            (true, false) => "trivial",
            (true, true) => "trivial, events",
            (false, false) => "real",
            (false, true) => "real, events",
        }
        .into(),
        barrier_ticks: m.wakeups.map(|w| w.barrier_ticks).unwrap_or(0),
        ticks: recorded,
        ticks_per_s,
        realtime_factor: ticks_per_s * s.time.dt_s(),
        tick: timer.hist.pcts(),
        startup_s,
        cpu_world_us,
        cpu_vehicles_us,
    })
}

/// What one tick costs in this process without any IPC: the world alone (inputs,
/// applying answers, advancing: physics, contacts, formation figures) with every vehicle
/// answering nothing new, and the real agents stepped in sequence.
#[derive(Debug, Clone, Serialize)]
pub struct Compute {
    pub n: usize,
    pub ticks: u64,
    /// World only, trivial answers: `input` + `apply` per vehicle, then `advance`.
    pub world_trivial_us: f64,
    /// Of which `advance` (physics substeps with contact checks, formation figures).
    pub advance_trivial_us: f64,
    /// World with the real agents' answers (radio traffic included), without the agents.
    pub world_real_us: f64,
    /// Of which `input` (the radio handing out due messages) …
    pub input_real_us: f64,
    /// … and `apply` (the radio taking every recipient's copy of what was sent).
    pub apply_real_us: f64,
    /// Radio copies sent per tick (all recipients).
    pub radio_sends_per_tick: f64,
    /// Copies handed to recipients per tick (references into a frame) …
    pub copies_per_tick: f64,
    /// … and messages written into the frames per tick (each once per frame).
    pub frame_messages_per_tick: f64,
    /// Every agent's `step`, summed.
    pub agents_real_us: f64,
}

pub fn compute(s: &Scenario, ticks: u64) -> Result<Compute> {
    let n = s.ugvs.len() + 1;
    // Trivial: the answers the trivial vehicle processes give (a command of the other
    // kind, which the world ignores; no radio).
    let mut w = World::new(s);
    let mut t_world = Duration::ZERO;
    let mut t_adv = Duration::ZERO;
    let mut k = 0;
    let mut answers: Vec<Option<VehicleOutput>> = vec![None; n];
    while k < ticks {
        let t0 = Instant::now();
        let tick = w.begin_tick();
        for (i, a) in answers.iter_mut().enumerate() {
            let id = VehicleId::from_index(i as u16);
            *a = tick.input(id).map(|input| VehicleOutput {
                command: match input.own {
                    OwnState::Uav(_) => Command::Ugv(swarm_model::unicycle::UgvCommand::STOP),
                    OwnState::Ugv(_) => Command::Uav([0.0; 4]),
                },
                outbox: Vec::new(),
            });
        }
        let applied = tick.apply(&answers);
        let t1 = Instant::now();
        let end = applied.advance();
        let t2 = Instant::now();
        t_world += t2 - t0;
        t_adv += t2 - t1;
        k += 1;
        if end.is_some() {
            break;
        }
    }
    let per = |d: Duration, k: u64| d.as_secs_f64() * 1e6 / k.max(1) as f64;
    let (world_trivial_us, advance_trivial_us) = (per(t_world, k), per(t_adv, k));
    // Real agents.
    let mut vehicles = (0..n as u16)
        .map(|i| Vehicle::build(s, VehicleId::from_index(i)))
        .collect::<Result<Vec<_>, _>>()?;
    let mut w = World::new(s);
    let dt = w.dt_s();
    let mut t_world = Duration::ZERO;
    let mut t_agents = Duration::ZERO;
    let mut t_input = Duration::ZERO;
    let mut t_apply = Duration::ZERO;
    let mut k = 0;
    while k < ticks {
        let t0 = Instant::now();
        let tick = w.begin_tick();
        t_input += t0.elapsed();
        let mut agents_this_tick = Duration::ZERO;
        for (i, (v, a)) in vehicles.iter_mut().zip(answers.iter_mut()).enumerate() {
            let id = VehicleId::from_index(i as u16);
            let t0 = Instant::now();
            let input = tick.input(id);
            let t1 = Instant::now();
            *a = input.map(|input| v.step(dt, &input));
            let t2 = Instant::now();
            t_input += t1 - t0;
            agents_this_tick += t2 - t1;
        }
        t_agents += agents_this_tick;
        let t2 = Instant::now();
        let applied = tick.apply(&answers);
        let t3 = Instant::now();
        t_apply += t3 - t2;
        let end = applied.advance();
        t_world += t0.elapsed() - agents_this_tick;
        k += 1;
        if end.is_some() {
            break;
        }
    }
    let m = w.metrics("bench", swarm_world::EndReason::TimeLimit);
    let per_tick = |x: u64| x as f64 / k.max(1) as f64;
    Ok(Compute {
        n,
        ticks: k,
        copies_per_tick: per_tick(m.radio_frames.copies),
        frame_messages_per_tick: per_tick(m.radio_frames.messages),
        world_trivial_us,
        advance_trivial_us,
        world_real_us: per(t_world, k),
        input_real_us: per(t_input, k),
        apply_real_us: per(t_apply, k),
        radio_sends_per_tick: per_tick(m.links.values().map(|l| l.sent).sum()),
        agents_real_us: per(t_agents, k),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CPU figures count what a process and this thread really ran: a busy child's
    /// time grows by about its busy time, an idle one's not, and a pid that is gone
    /// counts nothing.
    /// Regression: `swarm-bench scenario 256 --ticks 1` printed a scenario that `swarm run`
    /// refused (`restart.backoff_s` 0.5 s beyond a 0.02 s time limit). Every size and
    /// length the command takes gives a scenario that validates and loads back.
    #[test]
    fn the_bench_scenario_is_valid_however_short_the_run() {
        for n in [2, 3, 17, 256] {
            for ticks in [1, 2, 24, 25, 26, 500] {
                let s = scenario(n, ticks, 1);
                s.validate("bench")
                    .unwrap_or_else(|e| panic!("{n} vehicles, {ticks} ticks: {e}"));
                assert_eq!(s.ugvs.len() + 1, n);
                let back = swarm_scenario::parse(&s.to_toml(), "bench.toml")
                    .unwrap_or_else(|e| panic!("{n} vehicles, {ticks} ticks: {e}"));
                assert_eq!(back.to_toml(), s.to_toml());
            }
        }
    }

    #[test]
    fn on_cpu_time_follows_work() {
        let spin = |d: Duration| {
            let t = Instant::now();
            let mut x = 0u64;
            while t.elapsed() < d {
                x = std::hint::black_box(x.wrapping_add(1));
            }
        };
        let me = std::process::id();
        let (p0, t0) = (on_cpu_ns(me).expect("schedstat of this process"), thread_cpu_ns());
        spin(Duration::from_millis(60));
        let (p1, t1) = (on_cpu_ns(me).unwrap(), thread_cpu_ns());
        assert!(t1 - t0 >= 40_000_000, "thread ran {} ns", t1 - t0);
        assert!(p1 - p0 >= 40_000_000, "process ran {} ns", p1 - p0);
        let mut sleeper = std::process::Command::new("sleep").arg("5").spawn().unwrap();
        let pid = sleeper.id();
        let s0 = vehicles_on_cpu_ns(&[pid]);
        std::thread::sleep(Duration::from_millis(100));
        let s1 = vehicles_on_cpu_ns(&[pid]);
        assert!(s1 - s0 < 20_000_000, "an idle process ran {} ns", s1 - s0);
        sleeper.kill().unwrap();
        sleeper.wait().unwrap();
        assert_eq!(vehicles_on_cpu_ns(&[pid]), 0);
    }
}
