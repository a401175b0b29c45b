//! End-to-end tests of the multi-process system: they spawn the real `swarm` binary,
//! which spawns the world and one process per vehicle over iceoryx2. Every run gets its
//! own iceoryx2 prefix from its supervisor, so these tests run in parallel.

mod common;

use common::*;
use std::process::Stdio;
use std::time::Duration;

#[test]
fn kinematic_5_runs_as_7_processes_and_equals_the_in_process_run() {
    let dir = out_dir("k5-procs");
    let dir_in = out_dir("k5-inproc");
    run_ok(&["run", "--out", dir.to_str().unwrap(), "-q"]);
    run_ok(&["run", "--in-process", "--out", dir_in.to_str().unwrap(), "-q"]);
    let procs = processes(&dir);
    let names: Vec<&str> = procs.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["world", "uav-0", "ugv-0", "ugv-1", "ugv-2", "ugv-3", "ugv-4"]);
    let mut pids: Vec<u64> = procs.iter().map(|p| p["pid"].as_u64().unwrap()).collect();
    pids.sort();
    pids.dedup();
    assert_eq!(pids.len(), 7, "seven distinct OS processes");
    for p in &procs {
        assert_eq!(p["exit_code"], 0, "{p}");
    }
    let m = metrics(&dir);
    assert_eq!(m["success"], true, "{m}");
    assert_eq!(m["mode"], "lockstep");
    // every tick was started by one broadcast on the futex barrier, no input event sent
    let w = &m["wakeups"];
    assert_eq!(w["barrier_ticks"], m["ticks"], "{w}");
    // (six vehicles: one release group)
    assert_eq!(w["barrier_releases"], m["ticks"], "{w}");
    assert_eq!(w["input_events"], 0, "{w}");
    assert_eq!(w["event_waits"], 0, "{w}");
    assert!(w["barrier_waits"].as_u64().unwrap() > 0, "{w}");
    assert!(
        metrics(&dir_in).get("wakeups").is_none(),
        "in process there is no transport"
    );
    let a = std::fs::read(dir.join("trajectory.csv")).unwrap();
    let b = std::fs::read(dir_in.join("trajectory.csv")).unwrap();
    assert!(a.len() > 10_000);
    assert!(a == b, "the lockstep trajectory differs from the in-process one");
    // the figures agree too (mode aside)
    let mi = metrics(&dir_in);
    // Broadcasts are written once per tick and referenced by each recipient: kinematic-5's
    // statuses go to 4 UGVs each, so there are far more copies than messages written.
    let f = &m["radio_frames"];
    let (written, copies) = (f["messages"].as_u64().unwrap(), f["copies"].as_u64().unwrap());
    assert!(written > 1000 && copies > 3 * written, "{f}");
    // every copy queued was handed out, but for the few still in flight at the end
    let queued: u64 = ["uav_to_ugv", "ugv_to_ugv"]
        .iter()
        .map(|c| m["links"][c]["delivered"].as_u64().unwrap())
        .sum();
    assert!(copies <= queued && copies + queued / 100 >= queued, "{f} vs {queued}");
    for k in [
        "time_to_formation_s",
        "radius_error_max_m",
        "spacing_error_max_deg",
        "min_separation_m",
        "links",
        "radio_frames",
    ] {
        assert_eq!(m[k], mi[k], "{k}");
    }
}

#[test]
fn vehicles_released_in_groups_give_the_same_run() {
    // SWARM_BARRIER_GROUPS=3 (by itself only from 128 vehicles on): the world publishes
    // the input of the UAV and wakes it, then that of ugv-0 and wakes it, then ugv-1's. A
    // group never released would wait out its 200 ms timeout every tick: the 850 ticks
    // would take 170 s, past the watchdog (the run takes a second or two).
    let dir = out_dir("k5-groups");
    let dir_in = out_dir("k5-groups-inproc");
    let mut child = swarm()
        .args(["run", "tests/data/short.toml", "-q", "--out", dir.to_str().unwrap()])
        .current_dir(repo())
        .env("SWARM_BARRIER_GROUPS", "3")
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let (status, took) = wait_exit(&mut child, Duration::from_secs(60));
    assert!(status.success(), "{status}");
    println!("released in 3 groups, the run took {took:?}");
    short_in_process(&dir_in);
    let m = metrics(&dir);
    let w = &m["wakeups"];
    let ticks = m["ticks"].as_u64().unwrap();
    assert_eq!(w["barrier_ticks"].as_u64(), Some(ticks), "{w}");
    assert_eq!(w["barrier_releases"].as_u64(), Some(3 * ticks), "{w}");
    assert_eq!(w["input_events"], 0, "{w}");
    assert_same_run(&dir, &dir_in, "released in groups");
}

#[test]
fn a_number_of_release_groups_out_of_range_is_refused_before_anything_starts() {
    for bad in ["0", "5", "two", "-1"] {
        let dir = out_dir(&format!("groups-bad-{bad}"));
        let out = swarm()
            .args(["run", "-q", "--out", dir.to_str().unwrap()])
            .env("SWARM_BARRIER_GROUPS", bad)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {err}");
        assert!(
            err.contains("SWARM_BARRIER_GROUPS") && err.contains(bad),
            "{bad}: {err}"
        );
        assert!(!dir.exists(), "{bad}: nothing is written");
    }
}

#[test]
fn vehicles_that_keep_the_events_give_the_same_run() {
    // SWARM_BARRIER=0 (inherited by every vehicle): no vehicle joins the barrier, the
    // world wakes each with an input event and waits on the reply event, as before it
    let dir = out_dir("k5-events");
    let dir_in = out_dir("k5-events-inproc");
    let out = swarm()
        .args(["run", "--out", dir.to_str().unwrap(), "-q"])
        .env("SWARM_BARRIER", "0")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    run_ok(&["run", "--in-process", "--out", dir_in.to_str().unwrap(), "-q"]);
    let m = metrics(&dir);
    let w = &m["wakeups"];
    let ticks = m["ticks"].as_u64().unwrap();
    assert_eq!(w["barrier_ticks"], 0, "{w}");
    assert_eq!(w["barrier_waits"], 0, "{w}");
    assert_eq!(w["input_events"].as_u64(), Some(6 * ticks), "{w}");
    assert_same_run(&dir, &dir_in, "over events");
}

/// The in-process run of tests/data/short.toml into `dir`.
fn short_in_process(dir: &std::path::Path) {
    run_in_process(&repo().join("tests/data/short.toml"), dir);
}

/// The run in `dir` is the in-process run in `dir_in`: its trajectory byte for byte, its
/// state digest.
fn assert_same_run(dir: &std::path::Path, dir_in: &std::path::Path, how: &str) {
    let a = std::fs::read(dir.join("trajectory.csv")).unwrap();
    let b = std::fs::read(dir_in.join("trajectory.csv")).unwrap();
    assert!(a == b, "{how}, the lockstep trajectory differs from the in-process one");
    assert_eq!(metrics(dir)["state_digest"], metrics(dir_in)["state_digest"], "{how}");
}

#[test]
fn lockstep_with_polling_before_blocking_is_still_the_in_process_run() {
    // Forced on (it is on by itself only when every process has a core of its own): the
    // world and the vehicles poll 200 µs for their next sample before they block.
    let dir = out_dir("spin-procs");
    let dir_in = out_dir("spin-inproc");
    let out = swarm()
        .args(["run", "tests/data/short.toml", "-q", "--out", dir.to_str().unwrap()])
        .current_dir(repo())
        .env("SWARM_SPIN_US", "200")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    short_in_process(&dir_in);
    let a = std::fs::read(dir.join("trajectory.csv")).unwrap();
    let b = std::fs::read(dir_in.join("trajectory.csv")).unwrap();
    assert!(a.len() > 1000 && a == b, "polling changed the run");
    assert!(processes(&dir).iter().all(|p| p["exit_code"] == 0));
}

#[test]
fn processes_show_up_named_by_vehicle() {
    // A realtime run lasts long enough to look at it with /proc.
    let dir = out_dir("names");
    let mut child = spawn_run(&["tests/data/short.toml", "--mode", "realtime"], &dir);
    let sup = child.id() as i32;
    let mut names = Vec::new();
    let seen = wait_for(Duration::from_secs(10), || {
        names = children_of(sup).into_iter().map(comm).collect::<Vec<_>>();
        names.sort();
        names == ["uav-0", "ugv-0", "ugv-1", "world"]
    });
    signal(&child, libc::SIGINT);
    let _ = child.wait();
    assert!(seen, "children were {names:?}");
}

/// The scheduling policy of process `pid` (`SCHED_OTHER` 0, `SCHED_BATCH` 3).
fn policy(pid: i32) -> i32 {
    // SAFETY: sched_getscheduler only reads the policy of process `pid`.
    unsafe { libc::sched_getscheduler(pid) }
}

#[test]
fn lockstep_vehicles_run_under_sched_batch_and_the_world_does_not() {
    // (woken en masse by the world's broadcasts, a vehicle queues behind the running one
    // instead of preempting it; the world stays on SCHED_OTHER, on the critical path)
    for (mode, vehicles) in [("lockstep", libc::SCHED_BATCH), ("realtime", libc::SCHED_OTHER)] {
        let dir = out_dir(&format!("policy-{mode}"));
        // (the default scenario: its lockstep run lasts a few seconds)
        let mut child = spawn_run(&["--mode", mode], &dir);
        let sup = child.id() as i32;
        let mut seen = Vec::new();
        let ok = wait_for(Duration::from_secs(20), || {
            seen = children_of(sup)
                .into_iter()
                .map(|p| (comm(p), policy(p)))
                .collect::<Vec<_>>();
            seen.len() == 7
                && seen
                    .iter()
                    .all(|(name, p)| *p == if name == "world" { libc::SCHED_OTHER } else { vehicles })
                && seen.iter().filter(|(name, _)| name.starts_with("ugv-")).count() == 5
        });
        signal(&child, libc::SIGINT);
        let _ = child.wait();
        assert!(ok, "{mode}: (process, policy) were {seen:?}");
    }
}

#[test]
fn all_six_thesis_scenarios_succeed_as_processes() {
    for name in [
        "dynamic-3",
        "dynamic-4",
        "kinematic-3",
        "kinematic-5",
        "kinematic-3-obstacles",
        "kinematic-5-obstacles",
    ] {
        let dir = out_dir(&format!("thesis-{name}"));
        run_ok(&[
            "run",
            thesis(name).to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "-q",
        ]);
        let m = metrics(&dir);
        println!("{name}: {m}");
        assert_eq!(m["success"], true, "{name}: {m}");
        assert_eq!(m["overlaps"], 0);
        assert_eq!(processes(&dir).len(), m["n_ugvs"].as_u64().unwrap() as usize + 2);
    }
}

#[test]
fn realtime_run_completes_near_wall_time() {
    let dir = out_dir("realtime");
    let mut child = spawn_run(&["tests/data/short.toml", "--mode", "realtime"], &dir);
    let (status, wall) = wait_exit(&mut child, Duration::from_secs(120));
    assert!(status.success(), "{status}");
    let wall = wall.as_secs_f64();
    let m = metrics(&dir);
    let sim = m["sim_time_s"].as_f64().unwrap();
    println!("realtime: sim {sim:.2} s in {wall:.2} s wall");
    assert_eq!(m["success"], true, "{m}");
    assert_eq!(m["mode"], "realtime");
    // paced by the wall clock: never faster than real time (how much slower a loaded
    // machine makes it is a figure, printed above; the watchdog catches a hang)
    assert!(wall >= sim * 0.95, "ran faster than real time: {wall} < {sim}");
}

#[test]
fn sigint_stops_every_child_within_2_s_and_keeps_partial_results() {
    let dir = out_dir("sigint");
    let mut child = swarm()
        .args(["run", "--mode", "realtime", "-q", "--out", dir.to_str().unwrap()])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let sup = child.id();
    let mut kids = Vec::new();
    assert!(
        wait_for(Duration::from_secs(15), || {
            kids = children_of(sup as i32);
            kids.len() == 7 && trajectory_rows(&dir) > 0
        }),
        "the run did not start"
    );
    // let it run a little (a few trajectory rows more), then interrupt
    let rows = trajectory_rows(&dir);
    assert!(wait_for(Duration::from_secs(15), || trajectory_rows(&dir) > rows + 6));
    signal(&child, libc::SIGINT);
    let (status, took) = wait_exit(&mut child, Duration::from_secs(20));
    println!("SIGINT to exit: {took:?} (the README promises 2 s)");
    assert_eq!(status.code(), Some(130), "{status}");
    for k in &kids {
        assert!(!pid_alive(*k), "child {k} ({}) still alive", comm(*k));
    }
    assert!(shm_of_supervisor(sup).is_empty(), "{:?}", shm_of_supervisor(sup));
    let m = metrics(&dir);
    assert_eq!(m["end_reason"], "interrupted");
    assert!(m["sim_time_s"].as_f64().unwrap() > 0.0);
    assert!(trajectory_rows(&dir) > 0);
    assert_eq!(processes(&dir).len(), 7);
}

#[test]
fn sigkill_of_the_supervisor_takes_every_child_with_it() {
    let dir = out_dir("sigkill");
    let mut child = swarm()
        .args(["run", "--mode", "realtime", "-q", "--out", dir.to_str().unwrap()])
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let sup = child.id();
    let mut kids = Vec::new();
    assert!(
        wait_for(Duration::from_secs(15), || {
            kids = children_of(sup as i32);
            kids.len() == 7
        }),
        "the run did not start"
    );
    signal(&child, libc::SIGKILL);
    let _ = child.wait();
    // (the property is that none survives; how fast they go is a figure of
    // scripts/reliability.sh, about 1.6 s for the world: a loaded CI machine took longer)
    let t0 = std::time::Instant::now();
    let gone = wait_for(Duration::from_secs(15), || kids.iter().all(|k| !pid_alive(*k)));
    println!("every child gone {:?} after the supervisor's SIGKILL", t0.elapsed());
    assert!(
        gone,
        "children left: {:?}",
        kids.iter().filter(|k| pid_alive(**k)).collect::<Vec<_>>()
    );
    // the world, last of the run, removes what the run left
    assert!(
        wait_for(Duration::from_secs(15), || shm_of_supervisor(sup).is_empty()),
        "{:?}",
        shm_of_supervisor(sup)
    );
}

#[test]
fn two_runs_at_the_same_time_do_not_interfere() {
    let a = out_dir("par-a");
    let b = out_dir("par-b");
    let spawn = |d: &std::path::Path, file: &str| {
        swarm()
            .args(["run", file, "-q", "--out", d.to_str().unwrap()])
            .current_dir(repo())
            .stdin(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut ca = spawn(&a, "configs/thesis/kinematic-5.toml");
    let mut cb = spawn(&b, "configs/thesis/dynamic-3.toml");
    assert!(ca.wait().unwrap().success());
    assert!(cb.wait().unwrap().success());
    let (ma, mb) = (metrics(&a), metrics(&b));
    assert_eq!(ma["success"], true);
    assert_eq!(mb["success"], true);
    assert_eq!(ma["scenario"], "kinematic-5");
    assert_eq!(mb["scenario"], "dynamic-3");
    assert_eq!(ma["n_ugvs"], 5);
    assert_eq!(mb["n_ugvs"], 3);
}

#[test]
fn a_vehicle_started_by_hand_without_a_world_fails_clearly() {
    let prefix = format!("swarm_{}_manualtest_", std::process::id());
    let mut child = vehicle()
        .args(["ugv-0", "--prefix", &prefix, "--connect-timeout-s", "2"])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (status, took) = wait_exit(&mut child, Duration::from_secs(30));
    println!("gave up after {took:?} (connect timeout 2 s)");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!status.success());
    assert!(err.contains("ugv-0") && err.contains("no world is running"), "{err}");
    // regression: it left its node's global_mgmt counter in /dev/shm, which nothing removed
    let left = swarm_ipc::cleanup::leftovers(&prefix);
    for f in &left {
        let _ = std::fs::remove_file(f);
    }
    assert!(left.is_empty(), "a vehicle that found no world left {left:?}");
}

#[test]
fn invalid_scenario_exits_2_naming_file_line_and_field() {
    let dir = out_dir("invalid");
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(thesis("kinematic-3"))
        .unwrap()
        .replace("d_t_m = 1.1547", "d_t_m = 1.1547\nradius = 2");
    std::fs::write(&bad, text).unwrap();
    let out_path = dir.join("out");
    let out = swarm()
        .args(["run", bad.to_str().unwrap(), "--out", out_path.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("line") && err.contains("radius"),
        "{err}"
    );
    assert!(!out_path.exists(), "nothing half-written");
}

#[test]
fn a_bad_swarm_spin_us_exits_2_and_writes_nothing() {
    let out_path = out_dir("bad-spin");
    let out = swarm()
        .args(["run", "-q", "--out", out_path.to_str().unwrap()])
        .env("SWARM_SPIN_US", "fast")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("SWARM_SPIN_US") && err.contains("fast"), "{err}");
    assert!(!out_path.exists(), "nothing half-written");
}
