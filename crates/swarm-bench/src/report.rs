//! The results of one bench run: a serde struct (results.json) and its markdown tables
//! (results.md, printed too), with the targets they are read against.

use crate::bare::BareResult;
use crate::common::Pcts;
use crate::e2e::{MemFigures, RunFigures};
use crate::scaling::{Compute, SwarmScaling};
use crate::swarm_lat::SwarmLatency;
use serde::Serialize;
use std::fmt::Write;

#[derive(Debug, Serialize)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
    pub kernel: String,
    /// /proc/loadavg (1, 5, 15 min) when the bench started and when it ended: other work
    /// on the machine shows up in every figure.
    pub load_start: String,
    pub load_end: String,
}

pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

impl Machine {
    fn probe() -> Self {
        let cpu = std::process::Command::new("lscpu")
            .output()
            .ok()
            .and_then(|o| {
                String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .find_map(|l| l.strip_prefix("Model name:").map(|v| v.trim().to_string()))
            })
            .unwrap_or_else(|| "unknown".into());
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .map(|s| s.trim().to_string())
            .unwrap_or_default();
        Self {
            cpu,
            cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
            kernel,
            load_start: loadavg(),
            load_end: String::new(),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct Results {
    pub machine: Machine,
    pub unix_time: u64,
    pub quick: bool,
    pub total_s: f64,
    /// Where the latency tests' two processes ran.
    pub latency_placement: String,
    pub latency: Vec<SwarmLatency>,
    pub bare_pingpong: Option<BareResult>,
    pub uds_pingpong: Option<BareResult>,
    pub bare_scaling: Vec<BareResult>,
    /// The same bare loop woken by swarm's futex barrier: the floor of swarm's design.
    pub bare_barrier_scaling: Vec<BareResult>,
    pub swarm_scaling: Vec<SwarmScaling>,
    pub compute: Vec<Compute>,
    pub thesis: Vec<RunFigures>,
    /// User controllers: the goto-slot example in Rust and in Python, alternated.
    pub controllers: Vec<ControllerFigures>,
    pub e2e: Vec<RunFigures>,
    pub memory: Vec<MemFigures>,
    pub profile_cost: Vec<crate::e2e::ProfileCost>,
    pub record_cost: Vec<crate::e2e::RecordCost>,
    /// Realtime runs' tick lag (the `realtime` section).
    pub realtime_lag: Vec<crate::e2e::RealtimeLag>,
}

impl Results {
    pub fn new(quick: bool, unix_time: u64) -> Self {
        Self {
            machine: Machine::probe(),
            unix_time,
            quick,
            total_s: 0.0,
            latency_placement: String::new(),
            latency: Vec::new(),
            bare_pingpong: None,
            uds_pingpong: None,
            bare_scaling: Vec::new(),
            bare_barrier_scaling: Vec::new(),
            swarm_scaling: Vec::new(),
            compute: Vec::new(),
            thesis: Vec::new(),
            controllers: Vec::new(),
            profile_cost: Vec::new(),
            realtime_lag: Vec::new(),
            record_cost: Vec::new(),
            e2e: Vec::new(),
            memory: Vec::new(),
        }
    }
}

fn f(x: f64) -> String {
    if !x.is_finite() {
        "-".into()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.2}")
    }
}

fn row(md: &mut String, what: &str, mode: &str, p: &Pcts) {
    let _ = writeln!(
        md,
        "| {what} | {mode} | {} | {} | {} | {} |",
        f(p.p50_us),
        f(p.p99_us),
        f(p.p999_us),
        p.n
    );
}

fn mib(kib: f64) -> String {
    format!("{:.2}", kib / 1024.0)
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "met"
    } else {
        "**missed**"
    }
}

impl Results {
    /// The scaling run of `n` vehicles with `controllers` ("trivial", "trivial, events",
    /// "real"), if there is one.
    fn swarm_at(&self, n: usize, controllers: &str) -> Option<&SwarmScaling> {
        self.swarm_scaling
            .iter()
            .find(|s| s.n == n && s.controllers == controllers)
    }
}

pub fn markdown(r: &Results) -> String {
    let mut md = String::new();
    let m = &r.machine;
    let _ = writeln!(
        md,
        "Machine: {}, {} cores (`nproc`), Linux {}; load average {} at the start, {} at the end.{}\n",
        m.cpu,
        m.cores,
        m.kernel,
        m.load_start,
        m.load_end,
        if r.quick { " Quick run (`--quick`)." } else { "" }
    );

    if !r.latency.is_empty() || r.bare_pingpong.is_some() {
        let _ = writeln!(
            md,
            "#### Latency (µs; {}; lockstep and ping-pongs in 4 alternating rounds)\n",
            r.latency_placement
        );
        md += "| path | mode | p50 | p99 | p99.9 | samples |\n|---|---|---|---|---|---|\n";
        for l in &r.latency {
            row(&mut md, "swarm world → vehicle → world", &l.mode, &l.round_trip);
            row(&mut md, "  swarm world → vehicle", &l.mode, &l.to_vehicle);
            row(&mut md, "  swarm vehicle → world", &l.mode, &l.to_world);
            if let Some(p) = &l.publish_late {
                row(&mut md, "  world tick lateness vs wall clock", &l.mode, p);
            }
        }
        if let Some(b) = &r.bare_pingpong {
            row(
                &mut md,
                "bare iceoryx2 pub/sub + event round trip",
                "ping-pong",
                &b.tick,
            );
            row(&mut md, "  bare iceoryx2 one way out", "ping-pong", &b.to_child);
            row(&mut md, "  bare iceoryx2 one way back", "ping-pong", &b.to_world);
        }
        if let Some(u) = &r.uds_pingpong {
            row(&mut md, "Unix stream socket round trip", "ping-pong", &u.tick);
        }
        md += "\n";
        if let (Some(l), Some(b)) = (r.latency.iter().find(|l| l.mode == "lockstep"), &r.bare_pingpong) {
            let _ = writeln!(
                md,
                "Round trip swarm lockstep / bare iceoryx2: p50 {:.2}×, p99 {:.2}×, p99.9 {:.2}× \
                 ({} B in, 64 B back, one vehicle, blocking waits on both sides).\n",
                l.round_trip.p50_us / b.tick.p50_us,
                l.round_trip.p99_us / b.tick.p99_us,
                l.round_trip.p999_us / b.tick.p999_us,
                l.input_bytes
            );
        }
        if let (Some(l), Some(b)) = (
            r.latency.iter().find(|l| l.mode.starts_with("lockstep, polling")),
            &r.bare_pingpong,
        ) {
            let _ = writeln!(
                md,
                "Round trip swarm lockstep polling first ({}) / bare iceoryx2 (blocking): p50 {:.2}×, p99 {:.2}×, \
                 p99.9 {:.2}× (swarm polls only while each process has a core of its own; on these 2 cores \
                 that is a run of one vehicle).\n",
                l.mode,
                l.round_trip.p50_us / b.tick.p50_us,
                l.round_trip.p99_us / b.tick.p99_us,
                l.round_trip.p999_us / b.tick.p999_us,
            );
        }
    }

    if !r.bare_scaling.is_empty() {
        md += "#### Lockstep scaling (N vehicle processes, tick time in µs)\n\n";
        md += "Swarm's vehicles wait on the futex barrier (one broadcast per tick; `on events`: \
                `SWARM_BARRIER=0`, one event per vehicle per tick each way, as before the barrier). \
                Ratio: swarm trivial / bare, of the p50 tick and of the ticks per second.\n\n";
        md += "| N | bare ticks/s | bare p50 / p99 | swarm trivial ticks/s | trivial p50 / p99 | ratio to bare (p50, 1/ticks·s⁻¹) | trivial on events ticks/s | barrier / events (ticks/s) | swarm real ticks/s | real p50 / p99 | real × real time @ 50 Hz | start-up of N s |\n";
        md += "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for b in &r.bare_scaling {
            let t = r.swarm_at(b.n, "trivial");
            let re = r.swarm_at(b.n, "real");
            let ev = r.swarm_at(b.n, "trivial, events");
            let evs = ev.map(|e| f(e.ticks_per_s)).unwrap_or_else(|| "-".into());
            let speedup = match (t, ev) {
                (Some(t), Some(e)) => format!("{:.2}×", t.ticks_per_s / e.ticks_per_s),
                _ => "-".into(),
            };
            let startup = t.map(|t| format!("{:.2}", t.startup_s)).unwrap_or_else(|| "-".into());
            let cell = |s: Option<&SwarmScaling>| {
                s.map(|s| (f(s.ticks_per_s), format!("{} / {}", f(s.tick.p50_us), f(s.tick.p99_us))))
                    .unwrap_or_else(|| ("-".into(), "-".into()))
            };
            let (tt, tp) = cell(t);
            let (rt, rp) = cell(re);
            let ratio = t
                .map(|t| {
                    format!(
                        "{:.2}× / {:.2}×",
                        t.tick.p50_us / b.tick.p50_us,
                        b.ticks_per_s / t.ticks_per_s
                    )
                })
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(
                md,
                "| {} | {} | {} / {} | {tt} | {tp} | {ratio} | {evs} | {speedup} | {rt} | {rp} | {} | {startup} |",
                b.n,
                f(b.ticks_per_s),
                f(b.tick.p50_us),
                f(b.tick.p99_us),
                re.map(|s| f(s.realtime_factor)).unwrap_or_else(|| "-".into())
            );
        }
        md += "\n";
        if !r.bare_barrier_scaling.is_empty() {
            md += "The floor of swarm's design: the bare loop's samples (the same services and \
                   limits) woken as swarm's lockstep is, by its futex barrier (one broadcast per \
                   release group, the last reply wakes the world; children under `SCHED_BATCH`), \
                   with nothing else of swarm — no physics, no controller, no decoding: what a \
                   swarm tick with trivial controllers does at the least, on swarm's 16 reply \
                   shards. Swarm / floor is what swarm adds. Child timeouts: waits that ended by their timeout, not a wake-up (0: \
                   every wake-up arrived).\n\n";
            md += "| N | bare p50 (events) | floor p50 (barrier) | floor / bare (p50, 1/ticks·s⁻¹) | swarm trivial p50 | swarm / floor (p50, 1/ticks·s⁻¹) | child timeouts |\n";
            md += "|---|---|---|---|---|---|---|\n";
            for fl in &r.bare_barrier_scaling {
                let b = r.bare_scaling.iter().find(|b| b.n == fl.n);
                let t = r.swarm_at(fl.n, "trivial");
                let pair = |num: f64, den: f64, num_rate: f64, den_rate: f64| {
                    format!("{:.2}× / {:.2}×", num / den, den_rate / num_rate)
                };
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {} |",
                    fl.n,
                    b.map(|b| f(b.tick.p50_us)).unwrap_or_else(|| "-".into()),
                    f(fl.tick.p50_us),
                    b.map(|b| pair(fl.tick.p50_us, b.tick.p50_us, fl.ticks_per_s, b.ticks_per_s))
                        .unwrap_or_else(|| "-".into()),
                    t.map(|t| f(t.tick.p50_us)).unwrap_or_else(|| "-".into()),
                    t.map(|t| pair(t.tick.p50_us, fl.tick.p50_us, t.ticks_per_s, fl.ticks_per_s))
                        .unwrap_or_else(|| "-".into()),
                    fl.child_timeouts,
                );
            }
            md += "\n";
        }
        if !r.swarm_scaling.is_empty() {
            md += "CPU per tick (on-CPU time over the recorded ticks, `/proc/<pid>/schedstat` of \
                   every vehicle process and the world loop's thread; cores busy = all / mean \
                   tick: near the number of cores, the run is bound by CPU, not by waiting):\n\n";
            md += "| N | controllers | world µs | per vehicle µs | all processes µs | mean tick µs | cores busy |\n|---|---|---|---|---|---|---|\n";
            for s in &r.swarm_scaling {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {:.2} |",
                    s.n,
                    s.controllers,
                    f(s.cpu_world_us),
                    f(s.cpu_vehicles_us / s.n as f64),
                    f(s.cpu_world_us + s.cpu_vehicles_us),
                    f(1e6 / s.ticks_per_s),
                    s.cores_busy(),
                );
            }
        }
        md += "\n";
        if !r.compute.is_empty() {
            md += "Where a tick goes (µs per tick; in-process compute, one core, no IPC; \
                   IPC per vehicle = (tick p50 − world compute) / N):\n\n";
            md += "| N | bare p50 per vehicle | world, trivial answers | of which `advance` | trivial: IPC per vehicle | world, real answers | agents (sum) | real: IPC + agents per vehicle |\n|---|---|---|---|---|---|---|---|\n";
            for c in &r.compute {
                let b = r.bare_scaling.iter().find(|b| b.n == c.n);
                let t = r.swarm_at(c.n, "trivial");
                let re = r.swarm_at(c.n, "real");
                let n = c.n as f64;
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {} | {} |",
                    c.n,
                    b.map(|b| f(b.tick.p50_us / n)).unwrap_or_else(|| "-".into()),
                    f(c.world_trivial_us),
                    f(c.advance_trivial_us),
                    t.map(|t| f((t.tick.p50_us - c.world_trivial_us) / n))
                        .unwrap_or_else(|| "-".into()),
                    f(c.world_real_us),
                    f(c.agents_real_us),
                    re.map(|t| f((t.tick.p50_us - c.world_real_us) / n))
                        .unwrap_or_else(|| "-".into()),
                );
            }
            md += "\n";
            md += "The radio with the real agents (per tick, in-process; a copy is one sender → \
                   recipient delivery, a message is written once into the tick's frame whatever \
                   its number of recipients; radio cost per copy = (world, real − world, \
                   trivial) / copies sent):\n\n";
            md += "| N | copies sent | copies delivered | messages written | copies per message written | radio cost per copy (ns) |\n|---|---|---|---|---|---|\n";
            for c in &r.compute {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.1} | {} |",
                    c.n,
                    f(c.radio_sends_per_tick),
                    f(c.copies_per_tick),
                    f(c.frame_messages_per_tick),
                    c.copies_per_tick / c.frame_messages_per_tick,
                    c.radio_ns_per_copy().map(f).unwrap_or_else(|| "-".into()),
                );
            }
            md += "\n";
        }
    }

    if !r.controllers.is_empty() {
        md += "#### Users' controllers: the goto-slot example, its UGVs in Rust or in Python (lockstep, `swarm run`, rounds alternated; median)\n\n";
        md += "| controller | runs | ticks | wall s (start-up included) | µs per tick | × real time |\n|---|---|---|---|---|---|\n";
        for c in &r.controllers {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.2} | {:.0} | {} |",
                c.controller,
                c.runs,
                c.ticks,
                c.wall_s_median,
                c.us_per_tick_median,
                f(c.realtime_factor_median)
            );
        }
        if let [a, b] = r.controllers.as_slice() {
            let _ = writeln!(
                md,
                "\n{} / {}: {:.2}× the time per tick\n",
                b.controller,
                a.controller,
                b.us_per_tick_median / a.us_per_tick_median
            );
        }
    }

    if !r.thesis.is_empty() {
        md += "#### Thesis scenarios, `swarm run` in lockstep (wall time includes start-up)\n\n";
        md += "| scenario | processes | sim time s | ticks | wall s | × real time | success |\n|---|---|---|---|---|---|---|\n";
        for t in &r.thesis {
            let _ = writeln!(
                md,
                "| {} | {} | {:.1} | {} | {:.2} | {} | {} |",
                t.scenario,
                t.vehicles + 1,
                t.sim_time_s,
                t.ticks,
                t.wall_s,
                f(t.realtime_factor),
                t.success
            );
        }
        md += "\n";
    }

    if !r.e2e.is_empty() {
        md += "#### Memory during `swarm run` (real controllers, random starts; MiB)\n\n";
        md += "| N | sim s | wall s | × real time | world PSS | vehicle PSS mean / max | vehicle RSS mean | vehicle private mean |\n|---|---|---|---|---|---|---|---|\n";
        for e in &r.e2e {
            let mm = r.memory.iter().find(|m| m.vehicles == e.vehicles);
            let (w, pss, rss, pv) = mm
                .map(|m| {
                    (
                        mib(m.world.pss_kib as f64),
                        format!(
                            "{} / {}",
                            mib(m.vehicle_pss_mean_kib),
                            mib(m.vehicle_pss_max_kib as f64)
                        ),
                        mib(m.vehicle_rss_mean_kib),
                        mib(m.vehicle_private_mean_kib),
                    )
                })
                .unwrap_or_else(|| ("-".into(), "-".into(), "-".into(), "-".into()));
            let _ = writeln!(
                md,
                "| {} | {:.1} | {:.2} | {} | {w} | {pss} | {rss} | {pv} |",
                e.vehicles,
                e.sim_time_s,
                e.wall_s,
                f(e.realtime_factor)
            );
        }
        md += "\n";
    }

    // Targets.
    let mut tg = String::new();
    for b in &r.bare_scaling {
        if let Some(t) = r.swarm_at(b.n, "trivial") {
            let ratio = t.tick.p50_us / b.tick.p50_us;
            let per_s = b.ticks_per_s / t.ticks_per_s;
            if b.n >= 64 {
                let ok = ratio <= 0.5 && per_s <= 0.5;
                // the floor of the design beside it: a target below the floor is out of
                // reach of any swarm tick on this machine, and the table says so
                let floor = r
                    .bare_barrier_scaling
                    .iter()
                    .find(|fl| fl.n == b.n)
                    .map(|fl| (fl.tick.p50_us / b.tick.p50_us, b.ticks_per_s / fl.ticks_per_s));
                let floor_cell = floor
                    .map(|(p, q)| format!("; the floor of the design {p:.2}×, {q:.2}×"))
                    .unwrap_or_default();
                let v = match floor {
                    Some((p, q)) if !ok && (p > 0.5 || q > 0.5) => {
                        "**missed**: the floor of the design itself is above 0.5×"
                    }
                    _ => verdict(ok),
                };
                let _ = writeln!(
                    tg,
                    "| swarm lockstep tick ≤ 0.5× bare iceoryx2, N = {} (trivial controllers) | {ratio:.2}× (p50), {per_s:.2}× (1/ticks·s⁻¹){floor_cell} | {v} |",
                    b.n,
                );
            } else {
                let _ = writeln!(
                    tg,
                    "| swarm lockstep tick ≤ 1.3× bare iceoryx2, N = {} | {ratio:.2}× (p50) | {} |",
                    b.n,
                    verdict(ratio <= 1.3)
                );
            }
            if let Some(e) = r.swarm_at(b.n, "trivial, events") {
                if b.n <= 16 {
                    let slower = e.ticks_per_s / t.ticks_per_s;
                    let _ = writeln!(
                        tg,
                        "| N = {}: the barrier within 1.1× of the events (ticks/s events / barrier) | {slower:.2}× | {} |",
                        b.n,
                        verdict(slower <= 1.1)
                    );
                }
            }
        }
    }
    // Broadcasts: a UGV's status goes to the N − 2 other UGVs, the UAV's beacon to N − 1;
    // written once, the frames hold about one message per N − 2 copies.
    if let Some(c) = r.compute.iter().filter(|c| c.n >= 4).max_by_key(|c| c.n) {
        let per = c.copies_per_tick / c.frame_messages_per_tick;
        let want = 0.9 * (c.n - 2) as f64;
        let _ = writeln!(
            tg,
            "| broadcast content written once, not per recipient (N = {}: {} recipients per status) | {per:.1} copies per message written | {} |",
            c.n,
            c.n - 2,
            verdict(per >= want)
        );
    }
    let per_copy: Vec<(usize, f64)> = r
        .compute
        .iter()
        .filter(|c| c.n >= 16 && c.radio_sends_per_tick > 0.0)
        .map(|c| {
            (
                c.n,
                (c.world_real_us - c.world_trivial_us) * 1e3 / c.radio_sends_per_tick,
            )
        })
        .collect();
    if let (Some(a), Some(b)) = (per_copy.first(), per_copy.last()) {
        if a.0 != b.0 {
            let _ = writeln!(
                tg,
                "| the world's radio work grows with the copies it delivers, no faster (cost per copy, N = {} → {}) | {} → {} ns | {} |",
                a.0,
                b.0,
                f(a.1),
                f(b.1),
                verdict(b.1 <= 1.5 * a.1)
            );
        }
    }
    if let Some(k) = r.thesis.iter().find(|t| t.scenario == "kinematic-5") {
        let _ = writeln!(
            tg,
            "| kinematic-5 ≥ 150× real time in lockstep | {}× | {} |",
            f(k.realtime_factor),
            verdict(k.realtime_factor >= 150.0)
        );
    }
    if let Some(s) = r.swarm_at(256, "real") {
        let _ = writeln!(
            tg,
            "| 256 vehicle processes at 50 Hz ≥ 5× real time (world loop, real controllers) | {}× | {} |",
            f(s.realtime_factor),
            verdict(s.realtime_factor >= 5.0)
        );
    }
    if let Some(e) = r.e2e.iter().find(|e| e.vehicles == 256) {
        let _ = writeln!(
            tg,
            "| 256 vehicle processes at 50 Hz ≥ 5× real time (`swarm run`, start-up included) | {}× | {} |",
            f(e.realtime_factor),
            verdict(e.realtime_factor >= 5.0)
        );
    }
    for mm in &r.memory {
        let max = mm.vehicle_pss_max_kib as f64 / 1024.0;
        let _ = writeln!(
            tg,
            "| each vehicle ≤ 8 MiB PSS, N = {} | max {max:.2} MiB | {} |",
            mm.vehicles,
            verdict(max <= 8.0)
        );
    }
    if !r.record_cost.is_empty() {
        md += "#### Cost of recording run.mcap (lockstep, medians of runs in turn; `swarm plot` on the full recording)\n\n| scenario | ticks | rounds | recording | wall s | overhead | CPU s (all processes) | overhead | run.mcap | per sim second |\n|---|---|---|---|---|---|---|---|---|---|\n";
        for c in &r.record_cost {
            for (name, wall, cpu, bytes) in &c.variants {
                let (ow, oc) = c.overhead(name);
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.3} | {} | {:.3} | {} | {:.0} KiB | {:.1} KiB |",
                    c.scenario,
                    c.ticks,
                    c.pairs,
                    match name.as_str() {
                        "none" => "none (`--no-record`)",
                        "view" => "view (default)",
                        _ => "full (`--record`)",
                    },
                    wall,
                    if name == "none" {
                        "-".to_string()
                    } else {
                        format!("{:+.1} %", 100.0 * ow)
                    },
                    cpu,
                    if name == "none" {
                        "-".to_string()
                    } else {
                        format!("{:+.1} %", 100.0 * oc)
                    },
                    *bytes as f64 / 1024.0,
                    c.bytes_per_sim_s(name) / 1024.0,
                );
            }
            let _ = writeln!(
                md,
                "\n`swarm plot` (4 pictures, PNG and SVG): {:.2} s.\n",
                c.plot_wall_s
            );
            let (ow, oc) = c.overhead("view");
            let _ = writeln!(
                tg,
                "| the default recording costs ≤ 10 % of a lockstep run ({}) | wall {:+.1} % (CPU {:+.1} %) | {} |",
                c.scenario,
                100.0 * ow,
                100.0 * oc,
                verdict(ow <= 0.10)
            );
        }
    }
    if !r.realtime_lag.is_empty() {
        md += "#### Realtime tick lag (µs; `--profile`; how late each tick started after it was due)\n\n| scenario | run | ticks | world p50 | world p99 | world max | worst vehicle p50 / p99 | silences | world stalls |\n|---|---|---|---|---|---|---|---|---|\n";
        for l in &r.realtime_lag {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.0} | {:.0} | {:.0} | {} {:.0} / {:.0} | {} | {} |",
                l.scenario,
                l.run + 1,
                l.ticks,
                l.world_p50_us,
                l.world_p99_us,
                l.world_max_us,
                l.worst_vehicle,
                l.vehicle_p50_us,
                l.vehicle_p99_us,
                l.silences,
                l.world_stalls
            );
            let _ = writeln!(
                tg,
                "| the world's tick lag p99 ≤ 1 ms in realtime ({}, run {}) | {:.2} ms | {} |",
                l.scenario,
                l.run + 1,
                l.world_p99_us / 1e3,
                verdict(l.world_p99_us <= 1000.0)
            );
        }
        md += "\n";
    }
    if !r.profile_cost.is_empty() {
        md += "#### Cost of `--profile` (lockstep, medians of alternating runs)\n\n| scenario | ticks | pairs | wall plain / profiled s | overhead | CPU plain / profiled s | overhead |\n|---|---|---|---|---|---|---|\n";
        for c in &r.profile_cost {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.3} / {:.3} | {:+.1} % | {:.3} / {:.3} | {:+.1} % |",
                c.scenario,
                c.ticks,
                c.pairs,
                c.wall_plain_s,
                c.wall_profiled_s,
                100.0 * c.wall_overhead(),
                c.cpu_plain_s,
                c.cpu_profiled_s,
                100.0 * c.cpu_overhead()
            );
            let _ = writeln!(
                tg,
                "| `--profile` costs ≤ 3 % of the run time ({}; CPU of all processes beside it) | wall {:+.1} % (CPU {:+.1} %) | {} |",
                c.scenario,
                100.0 * c.wall_overhead(),
                100.0 * c.cpu_overhead(),
                verdict(c.wall_overhead() <= 0.03)
            );
        }
        md += "\n";
    }
    if !tg.is_empty() {
        md += "#### Targets\n\n| target | figure | |\n|---|---|---|\n";
        md += &tg;
        md += "\n";
    }
    let _ = writeln!(md, "Total bench time {:.0} s.", r.total_s);
    md
}

/// One controller's figures in the controllers section.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerFigures {
    pub controller: String,
    pub scenario: String,
    pub runs: usize,
    pub ticks: u64,
    pub wall_s_median: f64,
    /// Wall time over ticks: the world's tick with every vehicle's round trip, start-up
    /// spread over the run.
    pub us_per_tick_median: f64,
    pub realtime_factor_median: f64,
}
