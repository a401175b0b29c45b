//! `swarm-bench`: the benchmarks of swarm, in one run on one machine (see docs/BENCHMARKS.md;
//! `scripts/bench.sh` builds everything and runs this).
//!
//! 1. latency of swarm's world → vehicle → world path (lockstep, realtime) against a
//!    real `swarm vehicle` with a trivial controller;
//! 2. the same round trip over bare iceoryx2 (pub/sub + event) and a Unix socket;
//! 3. lockstep scaling at N vehicle processes: the real world loop with trivial and real
//!    controllers beside a bare iceoryx2 lockstep loop, plus the in-process compute;
//! 4. the real-time factor of each thesis scenario (`swarm run`, lockstep);
//! 5. memory (PSS) of the world and vehicle processes during a run.
//!
//! Prints a table and writes `results.json` and `results.md` into the output directory.

mod bare;
mod common;
mod e2e;
mod report;
mod scaling;
mod swarm_lat;
mod uds;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "swarm-bench",
    about = "Benchmarks of swarm: IPC latency, lockstep scaling, real-time factors, memory"
)]
struct Cli {
    #[command(subcommand)]
    child: Option<Sub>,
    /// A short run (about a quarter of the samples and ticks) to check that everything works.
    #[arg(long)]
    quick: bool,
    /// Where results.json / results.md go (default: runs/bench-<unix time>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Sections to run, comma-separated: latency, scaling, thesis, profile (the cost of
    /// `--profile`), record (the cost of run.mcap), memory (and, not by default: `bare`, the bare iceoryx2 lockstep loop
    /// alone; `controllers`, the example user controller in Rust and in Python, which needs
    /// `bash scripts/python-env.sh` first; `realtime`, the tick lag of realtime runs).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "latency,scaling,thesis,profile,record,memory"
    )]
    only: Vec<String>,
    /// Vehicle-process counts of the scaling section.
    #[arg(long, value_delimiter = ',', default_value = "4,16,64,256")]
    ns: Vec<usize>,
    /// Vehicle-process counts of the memory section.
    #[arg(long, value_delimiter = ',', default_value = "16,256")]
    mem_ns: Vec<usize>,
    /// Latency: run the world and its child on the same CPU (default: two CPUs).
    #[arg(long)]
    same_core: bool,
    /// The thesis scenarios.
    #[arg(long, default_value = "configs/thesis")]
    configs: PathBuf,
}

#[derive(Subcommand)]
enum Sub {
    /// (internal) a bare iceoryx2 child.
    #[command(hide = true)]
    BareChild {
        prefix: String,
        index: usize,
        /// events or barrier
        #[arg(default_value = "events")]
        wake: String,
    },
    /// (internal) a Unix-socket ping-pong child.
    #[command(hide = true)]
    UdsChild { path: String },
    /// Prints the scaling section's scenario of N vehicle processes (TOML), to run or
    /// profile it by hand: `swarm-bench scenario 256 --ticks 500 > s.toml`.
    Scenario {
        n: usize,
        #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
        ticks: u64,
    },
}

fn main() {
    let cli = Cli::parse();
    let r = match &cli.child {
        Some(Sub::BareChild { prefix, index, wake }) => {
            bare::BareWake::parse(wake).and_then(|w| bare::child(prefix, *index, w))
        }
        Some(Sub::UdsChild { path }) => uds::child(path),
        Some(Sub::Scenario { n, ticks }) => {
            print!("{}", scaling::scenario((*n).max(2), *ticks, 1).to_toml());
            Ok(())
        }
        None => run(&cli),
    };
    if let Err(e) = r {
        eprintln!("swarm-bench: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: &Cli) -> Result<()> {
    let started = Instant::now();
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/bench-{stamp}")));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let tmp = out.join("work");
    let want = |s: &str| cli.only.iter().any(|o| o == s);
    let mut res = report::Results::new(cli.quick, stamp);

    if want("latency") {
        bench_latency(cli, &tmp, &mut res)?;
    }

    if want("scaling") {
        bench_scaling(cli, &tmp, &mut res)?;
    }

    if want("bare") {
        bench_bare(cli, &mut res)?;
    }

    if want("controllers") {
        bench_controllers(cli, &tmp, &mut res)?;
    }

    if want("thesis") {
        bench_thesis(cli, &tmp, &mut res)?;
    }

    if want("profile") {
        bench_profile(cli, &tmp, &mut res)?;
    }

    if want("realtime") {
        bench_realtime(cli, &tmp, &mut res)?;
    }

    if want("record") {
        bench_record(cli, &tmp, &mut res)?;
    }

    if want("memory") {
        bench_memory(cli, &tmp, &mut res)?;
    }

    res.total_s = started.elapsed().as_secs_f64();
    res.machine.load_end = report::loadavg();
    let md = report::markdown(&res);
    print!("\n{md}");
    std::fs::write(out.join("results.md"), &md)?;
    std::fs::write(out.join("results.json"), serde_json::to_string_pretty(&res)?)?;
    let _ = std::fs::remove_dir_all(&tmp);
    eprintln!(
        "swarm-bench: done in {:.0} s; results in {}/results.{{md,json}}",
        res.total_s,
        out.display()
    );
    Ok(())
}

fn bench_latency(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let q = |full: u64| if cli.quick { (full / 4).max(50) } else { full };
    // The vehicle's scenario: kinematic-5 (50 Hz: in realtime the period is the
    // vehicle's own control timer, so the realtime test takes 20 s).
    let mut s = swarm_scenario::default_scenario();
    s.name = "bench-latency".into();
    let file = scaling::write_scenario(&s, tmp)?;
    // Where the two processes run decides the figures (a wake-up on the other core
    // costs tens of µs more than on the same one), so every ping-pong pins the world
    // (this thread) to CPU 0 and its child to CPU 1 (or both to CPU 0 with
    // `--same-core`), and runs in rounds alternating the three kinds.
    let (me, child) = match (common::n_cpus() >= 2, cli.same_core) {
        (true, false) => (Some(0), Some(1)),
        _ => (Some(0), Some(0)),
    };
    common::pin_self(me);
    let rounds = 4;
    let mut lock = Vec::new();
    let mut spin = Vec::new();
    let mut bare_pp = Vec::new();
    let mut uds_pp = Vec::new();
    for k in 0..rounds {
        step(&format!(
            "latency round {}/{rounds}: swarm lockstep (blocking, polling first), bare iceoryx2, Unix socket",
            k + 1
        ));
        lock.push(swarm_lat::run(&file, false, 0, q(20_000) / rounds, 200, child)?);
        // two processes, each with a core: what the supervisor picks on 2 cores for 1 vehicle
        spin.push(swarm_lat::run(
            &file,
            false,
            swarm_ipc::SPIN_US,
            q(20_000) / rounds,
            200,
            child,
        )?);
        bare_pp.push(bare::lockstep(
            1,
            q(20_000) / rounds,
            200,
            child,
            bare::BareWake::Events,
        )?);
        uds_pp.push(uds::pingpong(q(20_000) / rounds, 200, child)?);
    }
    step("latency: swarm realtime (50 Hz)");
    let rt = swarm_lat::run(&file, true, 0, q(1_000), 25, child)?;
    common::pin_self(None);
    res.latency_placement = format!("world on CPU {}, child on CPU {}", me.unwrap_or(0), child.unwrap_or(0));
    res.latency.push(swarm_lat::merge(lock));
    res.latency.push(swarm_lat::merge(spin));
    res.latency.push(rt);
    res.bare_pingpong = Some(bare::merge(bare_pp));
    res.uds_pingpong = Some(bare::merge(uds_pp));
    Ok(())
}

fn bench_scaling(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let q = |full: u64| if cli.quick { (full / 4).max(50) } else { full };
    for &n in &cli.ns {
        let ticks = q(match n {
            0..=8 => 3000,
            9..=32 => 2000,
            33..=128 => 1000,
            _ => 400,
        });
        let warmup = 50;
        let s = scaling::scenario(n, ticks + warmup + 1, 1);
        let file = scaling::write_scenario(&s, tmp)?;
        step(&format!("scaling N={n}: bare iceoryx2"));
        res.bare_scaling
            .push(bare::lockstep(n, ticks, warmup, None, bare::BareWake::Events)?);
        step(&format!(
            "scaling N={n}: bare iceoryx2 on swarm's futex barrier (the floor of swarm's design)"
        ));
        res.bare_barrier_scaling
            .push(bare::lockstep(n, ticks, warmup, None, bare::BareWake::Barrier)?);
        step(&format!("scaling N={n}: swarm, trivial controllers (futex barrier)"));
        res.swarm_scaling.push(scaling::swarm(&s, &file, true, false, warmup)?);
        step(&format!(
            "scaling N={n}: swarm, trivial controllers on events (SWARM_BARRIER=0, the protocol before the barrier)"
        ));
        res.swarm_scaling.push(scaling::swarm(&s, &file, true, true, warmup)?);
        step(&format!("scaling N={n}: swarm, real controllers"));
        res.swarm_scaling.push(scaling::swarm(&s, &file, false, false, warmup)?);
        step(&format!("scaling N={n}: in-process compute"));
        res.compute.push(scaling::compute(&s, ticks)?);
    }
    Ok(())
}

/// Diagnostic, not in the default list: the bare lockstep loop alone (its start-up time
/// is the cost of N iceoryx2 processes connecting).
fn bench_bare(cli: &Cli, res: &mut report::Results) -> Result<()> {
    let q = |full: u64| if cli.quick { (full / 4).max(50) } else { full };
    for &n in &cli.ns {
        step(&format!("bare iceoryx2 lockstep N={n}"));
        res.bare_scaling
            .push(bare::lockstep(n, q(1000), 50, None, bare::BareWake::Events)?);
        step(&format!("bare iceoryx2 on swarm's futex barrier N={n}"));
        res.bare_barrier_scaling
            .push(bare::lockstep(n, q(1000), 50, None, bare::BareWake::Barrier)?);
    }
    Ok(())
}

/// Not in the default list (it needs `bash scripts/python-env.sh` first): the example
/// user controller in Rust and in Python, side by side in one sitting.
fn bench_controllers(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let pairs = [
        ("Rust (target/release/goto-slot)", "configs/controllers/goto-slot.toml"),
        (
            "Python (python/examples/goto_slot.py)",
            "configs/controllers/python-goto-slot.toml",
        ),
    ];
    let rounds = if cli.quick { 1 } else { 3 };
    let mut figs: Vec<Vec<crate::e2e::RunFigures>> = vec![Vec::new(); pairs.len()];
    for k in 0..rounds {
        for (i, (name, file)) in pairs.iter().enumerate() {
            step(&format!("controllers round {}/{rounds}: {name}", k + 1));
            let (fig, _) = e2e::swarm_run(Path::new(file), &tmp.join(format!("controllers-{i}")), false)?;
            anyhow::ensure!(fig.success, "{file}: the run did not succeed");
            figs[i].push(fig);
        }
    }
    for ((name, file), f) in pairs.iter().zip(figs) {
        let med = |v: Vec<f64>| swarm_profile::median(v).unwrap_or(f64::NAN);
        res.controllers.push(report::ControllerFigures {
            controller: name.to_string(),
            scenario: file.to_string(),
            runs: f.len(),
            ticks: f.first().map(|x| x.ticks).unwrap_or(0),
            wall_s_median: med(f.iter().map(|x| x.wall_s).collect()),
            us_per_tick_median: med(f.iter().map(|x| x.wall_s * 1e6 / x.ticks.max(1) as f64).collect()),
            realtime_factor_median: med(f.iter().map(|x| x.realtime_factor).collect()),
        });
    }
    Ok(())
}

fn bench_thesis(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(&cli.configs)
        .with_context(|| format!("reading {}", cli.configs.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    for f in files {
        step(&format!("thesis: swarm run {}", f.display()));
        let name = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let (fig, _) = e2e::swarm_run(&f, &tmp.join(format!("thesis-{name}")), false)?;
        res.thesis.push(fig);
    }
    Ok(())
}

fn bench_profile(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let pairs = if cli.quick { 3 } else { 15 };
    let file = cli.configs.join("kinematic-5.toml");
    step(&format!(
        "cost of --profile: {pairs} alternating pairs of swarm run {}",
        file.display()
    ));
    res.profile_cost.push(e2e::profile_cost(&file, tmp, pairs)?);
    Ok(())
}

fn bench_realtime(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let runs = if cli.quick { 1 } else { 3 };
    // kinematic-5 for 15 s of realtime (750 ticks) a run
    let mut s = swarm_scenario::load(&cli.configs.join("kinematic-5.toml"))?;
    s.time.time_limit_s = 15.0;
    s.name = "kinematic-5-15s".into();
    let file = scaling::write_scenario(&s, tmp)?;
    step(&format!(
        "realtime tick lag: {runs} runs of {} in realtime with --profile",
        s.name
    ));
    res.realtime_lag = e2e::realtime_lag(&file, tmp, runs)?;
    Ok(())
}

fn bench_record(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let pairs = if cli.quick { 3 } else { 11 };
    let file = cli.configs.join("kinematic-5.toml");
    step(&format!(
        "cost of recording: {pairs} rounds of swarm run {} with --no-record, the default recording, --record",
        file.display()
    ));
    res.record_cost.push(e2e::record_cost(&file, tmp, pairs)?);
    Ok(())
}

fn bench_memory(cli: &Cli, tmp: &Path, res: &mut report::Results) -> Result<()> {
    let q = |full: u64| if cli.quick { (full / 4).max(50) } else { full };
    for &n in &cli.mem_ns {
        let ticks = q(if n > 64 { 500 } else { 5000 });
        let mut s = scaling::scenario(n, ticks, 1);
        s.name = format!("bench-mem-{n}");
        let file = scaling::write_scenario(&s, tmp)?;
        step(&format!("memory N={n}: swarm run (real controllers)"));
        let (fig, m) = e2e::swarm_run(&file, &tmp.join(format!("mem-{n}")), true)?;
        res.e2e.push(fig);
        if let Some(m) = m {
            res.memory.push(m);
        }
    }
    Ok(())
}

fn step(what: &str) {
    eprintln!("swarm-bench: {what}");
}
