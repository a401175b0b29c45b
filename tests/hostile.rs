//! Hostile input and hostile neighbours: a rogue vehicle process, invalid and odd scenario files, other
//! users' files in /dev/shm, a second supervisor in another PID namespace. Nothing hangs,
//! nothing is silently corrupted.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

fn rogue_exe() -> PathBuf {
    // (cargo test builds the examples next to the binaries)
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_swarm"));
    exe.parent().unwrap().join("examples/rogue-vehicle")
}

/// The wake-up barrier file of the run of supervisor `sup`, once the world made it.
fn barrier_of(sup: u32) -> PathBuf {
    let mut found = None;
    assert!(wait_for(Duration::from_secs(20), || {
        found = shm_of_supervisor(sup)
            .into_iter()
            .find(|f| f.to_string_lossy().ends_with("swarm.barrier"));
        found.is_some()
    }));
    found.expect("the barrier file")
}

fn rows_of(dir: &Path, vehicle: &str) -> Vec<String> {
    std::fs::read_to_string(dir.join("trajectory.csv"))
        .unwrap()
        .lines()
        .filter(|l| l.split(',').nth(1) == Some(vehicle))
        .map(str::to_string)
        .collect()
}

#[test]
fn a_rogue_vehicle_can_ruin_only_its_own_body() {
    let rogue = rogue_exe();
    assert!(rogue.exists(), "{} is built by cargo test", rogue.display());
    let honest = out_dir("honest");
    run_ok(&["run", "tests/data/short.toml", "-q", "--out", honest.to_str().unwrap()]);
    let dir = out_dir("rogue");
    let mut child = swarm()
        .args(["run", "tests/data/short.toml", "-q", "--out", dir.to_str().unwrap()])
        .env("SWARM_VEHICLE_WRAPPER", format!("ugv-1:{}", rogue.display()))
        .current_dir(repo())
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let sup = child.id();
    let (status, took) = wait_exit(&mut child, Duration::from_secs(120));
    println!("rogue run: {took:?}");
    assert!(status.success(), "{status}");
    let m = metrics(&dir);
    let rejected = &m["rejected"];
    println!("rejected: {rejected}");
    // it spoke for the UAV, sent NaN commands, a flood and NaN statuses: each is rejected,
    // counted and recorded
    for kind in [
        "spoofed_sender",
        "nonfinite_command",
        "outbox_cap",
        "implausible_message",
    ] {
        assert!(rejected[kind].as_u64().unwrap_or(0) > 0, "no {kind} in {rejected}");
    }
    let events: Vec<String> = m["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["vehicle"] == "ugv-1")
        .map(|e| e["event"].as_str().unwrap().to_string())
        .collect();
    assert!(
        events.iter().any(|e| e.contains("sent a sample as uav-0")),
        "{events:?}"
    );
    // the UAV flew exactly as in a run without the rogue (it listens to no UGV): rotors at
    // 10⁴ rad/s from ugv-1's process never reached it
    let (a, b) = (rows_of(&dir, "uav-0"), rows_of(&honest, "uav-0"));
    let n = a.len().min(b.len());
    assert!(n > 100);
    assert_eq!(a[..n], b[..n], "the UAV was affected");
    // nothing of the run is left
    assert!(shm_of_supervisor(sup).is_empty());
}

/// Writes `text` as a scenario in a fresh directory and runs it; returns (exit code,
/// stderr, whether the run directory was created).
fn run_scenario(name: &str, text: &str) -> (Option<i32>, String, bool) {
    let d = out_dir(&format!("bad-{name}"));
    std::fs::create_dir_all(&d).unwrap();
    let f = d.join(format!("{name}.toml"));
    std::fs::write(&f, text).unwrap();
    let out_path = d.join("out");
    let mut child = swarm()
        .args(["run", f.to_str().unwrap(), "-q", "--out", out_path.to_str().unwrap()])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (st, _) = wait_exit(&mut child, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (st.code(), err, out_path.exists())
}

#[test]
fn invalid_numbers_are_refused_before_any_process_starts_naming_line_and_field() {
    let base = std::fs::read_to_string(thesis("kinematic-3")).unwrap();
    let with = |table: &str, line: &str| base.replace(&format!("[{table}]\n"), &format!("[{table}]\n{line}\n"));
    let faults = |body: &str| format!("{base}\n[[faults]]\n{body}\n");
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "target-nan",
            base.replace("x_m = 1.0\ny_m = -1.0", "x_m = nan\ny_m = -1.0"),
            "target.x_m",
        ),
        (
            "target-outside",
            base.replace("x_m = 1.0\ny_m = -1.0", "x_m = 500.0\ny_m = -1.0"),
            "target",
        ),
        (
            "timeout-negative",
            base.clone() + "\n[ugv.body]\ncommand_timeout_s = -1.0\n",
            "ugv.body.command_timeout_s",
        ),
        (
            "prm-huge",
            with("uav.agent", "via_points = true\nprm_samples = 200000"),
            "prm_samples",
        ),
        (
            "prm-absurd",
            with("uav.agent", "via_points = true\nprm_samples = 1000000000000"),
            "prm_samples",
        ),
        (
            "stuck-nan",
            faults("kind = \"stuck_wheel\"\nvehicle = \"ugv-0\"\nat_s = 1.0\nwheel = \"left\"\nspeed_mps = nan"),
            "faults[0].speed_mps",
        ),
        (
            "noise-inf",
            faults("kind = \"sensor_noise\"\nvehicle = \"ugv-0\"\nat_s = 1.0\nsigma_m = inf"),
            "faults[0].sigma_m",
        ),
        (
            "bias-huge",
            faults("kind = \"sensor_bias\"\nvehicle = \"ugv-0\"\nat_s = 1.0\nx_m = 1e9"),
            "faults[0].x_m",
        ),
        (
            "backoff-inf",
            base.clone() + "\n[restart]\npolicy = \"on-failure\"\nbackoff_s = inf\n",
            "restart.backoff_s",
        ),
        (
            "fault-after-limit",
            faults("kind = \"kill\"\nvehicle = \"ugv-0\"\nat_s = 1000.0"),
            "faults[0].at_s",
        ),
        (
            "obstacle-unknown-key",
            base.clone() + "\n[[obstacles]]\nx_m = 8.0\ny_m = 8.0\nradius_m = 0.5\nheight_m = 2.0\n",
            "height_m",
        ),
    ];
    for (name, text, field) in cases {
        let (code, err, wrote) = run_scenario(name, &text);
        assert_eq!(code, Some(2), "{name}: {err}");
        assert!(
            err.contains(field),
            "{name}: the message does not name `{field}`: {err}"
        );
        assert!(err.contains(&format!("{name}.toml:")), "{name}: no file:line in {err}");
        assert!(!wrote, "{name}: a run directory was written");
    }
}

#[test]
fn only_a_regular_file_of_bounded_size_is_read_as_a_scenario() {
    let d = out_dir("not-a-file");
    std::fs::create_dir_all(&d).unwrap();
    let fifo = d.join("fifo.toml");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo reads the NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let big = d.join("big.toml");
    std::fs::write(&big, "#".repeat(2 << 20)).unwrap();
    for f in [fifo.to_str().unwrap(), "/dev/zero", big.to_str().unwrap()] {
        let mut child = swarm()
            .args(["run", f, "-q", "--out", d.join("out").to_str().unwrap()])
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (st, _) = wait_exit(&mut child, Duration::from_secs(30));
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert_eq!(st.code(), Some(2), "{f}: {err}");
        assert!(err.contains(f), "{err}");
        assert!(!d.join("out").exists());
    }
}

/// Runs `script` with `sh` in a private mount namespace whose /dev/shm is a tmpfs of its
/// own (root only: skipped, and said so, elsewhere).
fn in_private_shm(script: &str) -> Option<std::process::Output> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for a private mount namespace");
        return None;
    }
    let full = format!("mount -t tmpfs -o size=256m tmpfs /dev/shm && {script}");
    let out = Command::new("unshare")
        .args(["-m", "--propagation", "private", "sh", "-c", &full])
        .env("SWARM", env!("CARGO_BIN_EXE_swarm"))
        .current_dir(repo())
        .stdin(Stdio::null())
        .output()
        .expect("unshare");
    Some(out)
}

#[test]
fn finished_runs_leave_nothing_in_dev_shm_not_even_the_users_root() {
    // (two runs side by side: the one that ends first leaves the root to the other, the
    // last removes it; then one more run makes it again). The last process to let go of
    // the root may still be removing it for a few ms after its supervisor has been
    // reaped: the script waits up to 2 s for /dev/shm to empty before it looks.
    let (a, b, c) = (out_dir("root-a"), out_dir("root-b"), out_dir("root-c"));
    let settle =
        "n=0; while [ -n \"$(find /dev/shm -mindepth 1)\" ] && [ $n -lt 100 ]; do sleep 0.02; n=$((n+1)); done";
    let script = format!(
        "\"$SWARM\" run tests/data/short.toml -q --out {0} & \
         \"$SWARM\" run -q --out {1} && wait $! && {settle} && echo after-two: && find /dev/shm -mindepth 1 && \
         \"$SWARM\" run tests/data/short.toml -q --out {2} && {settle} && echo after-three: && find /dev/shm -mindepth 1",
        a.display(),
        b.display(),
        c.display()
    );
    let Some(o) = in_private_shm(&script) else { return };
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&o.stderr));
    for d in [&a, &b, &c] {
        assert_eq!(metrics(d)["success"], true, "{}", d.display());
    }
    assert_eq!(stdout.trim(), "after-two:\nafter-three:", "left in /dev/shm: {stdout}");
}

#[test]
fn symlink_loops_in_dev_shm_do_not_hang_a_run() {
    let out = out_dir("symlink-loop");
    let script = format!(
        "ln -s /dev/shm /dev/shm/loop-a && ln -s /dev/shm /dev/shm/loop-b && \
         timeout 60 \"$SWARM\" run tests/data/short.toml -q --out {0} && \
         ls /dev/shm",
        out.display()
    );
    let Some(o) = in_private_shm(&script) else { return };
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("processes.json").exists());
    assert!(!stdout.contains("swarm_"), "left behind: {stdout}");
}

#[test]
fn a_root_directory_that_another_user_planted_is_refused() {
    for (name, plant) in [
        ("owned", "mkdir /dev/shm/swarm-0 && chown 4242 /dev/shm/swarm-0"),
        (
            "link",
            "mkdir /tmp/elsewhere-$$ && ln -s /tmp/elsewhere-$$ /dev/shm/swarm-0",
        ),
    ] {
        let out = out_dir(&format!("planted-{name}"));
        let script = format!(
            "{plant} && timeout 60 \"$SWARM\" run tests/data/short.toml -q --out {0}; echo \"exit=$?\"",
            out.display()
        );
        let Some(o) = in_private_shm(&script) else { return };
        let stdout = String::from_utf8_lossy(&o.stdout);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stdout.contains("exit=1"), "{name}: {stdout} {stderr}");
        assert!(stderr.contains("/dev/shm/swarm-0"), "{name}: {stderr}");
    }
}

#[test]
fn every_file_of_a_run_is_private() {
    let dir = out_dir("modes");
    let mut child = spawn_run(&["tests/data/short.toml", "--mode", "realtime"], &dir);
    let sup = child.id();
    assert!(wait_for(Duration::from_secs(20), || trajectory_rows(&dir) > 3));
    use std::os::unix::fs::MetadataExt;
    // looked at while the run goes
    let files: Vec<(PathBuf, u32)> = shm_of_supervisor(sup)
        .into_iter()
        .filter_map(|f| std::fs::symlink_metadata(&f).ok().map(|m| (f, m.mode())))
        .collect();
    // (the root too, while the run holds it: the last run to end removes it)
    // SAFETY: getuid has no preconditions.
    let root_dir = PathBuf::from(format!("/dev/shm/swarm-{}", unsafe { libc::getuid() }));
    let root = std::fs::metadata(&root_dir).unwrap();
    // the run's prefix is on no command line of its processes (any user can read those)
    let barrier = files
        .iter()
        .map(|f| f.0.clone())
        .find(|f| f.to_string_lossy().ends_with("swarm.barrier"))
        .expect("the barrier");
    let prefix = barrier
        .file_name()
        .unwrap()
        .to_string_lossy()
        .replace("swarm.barrier", "");
    assert!(prefix.starts_with("swarm_"), "{prefix}");
    let mut kids = 0;
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        let ppid = stat.rsplit(')').next().and_then(|r| r.split_whitespace().nth(1));
        if ppid != Some(&sup.to_string()) {
            continue;
        }
        kids += 1;
        let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        assert!(
            !String::from_utf8_lossy(&cmdline).contains(&prefix),
            "the prefix is on the command line of pid {:?}",
            e.file_name()
        );
    }
    assert!(
        kids >= 2,
        "the world and the vehicles are the supervisor's children: {kids}"
    );
    // the barrier in the user's own root (no other user can make it first), the iceoryx2
    // command line's config (it names the prefix) readable by this user alone
    assert_eq!(barrier.parent(), Some(root_dir.as_path()), "{}", barrier.display());
    let cfg = std::fs::metadata(dir.join("config/iceoryx2.toml")).unwrap();
    assert_eq!(cfg.mode() & 0o777, 0o600);
    signal(&child, libc::SIGINT);
    let _ = wait_exit(&mut child, Duration::from_secs(20));
    assert!(files.len() > 10, "{files:?}");
    let mut seen_mgmt = false;
    let mut seen_barrier = false;
    for (f, mode) in &files {
        seen_mgmt |= f.to_string_lossy().ends_with("global_mgmt");
        seen_barrier |= f.to_string_lossy().ends_with("swarm.barrier");
        assert_eq!(mode & 0o077, 0, "{} is mode {:o}", f.display(), mode & 0o777);
    }
    assert!(seen_mgmt, "the global_mgmt counter was looked at");
    assert!(seen_barrier, "the wake-up barrier was looked at");
    assert_eq!(root.mode() & 0o777, 0o700);
}

#[test]
fn a_second_supervisor_in_another_pid_namespace_leaves_a_live_run_alone() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root for a PID namespace");
        return;
    }
    let a = out_dir("pidns-a");
    let mut run_a = spawn_run(&["tests/data/short.toml", "--mode", "realtime"], &a);
    assert!(wait_for(Duration::from_secs(20), || trajectory_rows(&a) > 3));
    let before = shm_of_supervisor(run_a.id()).len();
    // the second supervisor cannot see the first one's pid: kill(pid, 0) said "gone"
    let b = out_dir("pidns-b");
    let o = Command::new("unshare")
        .args([
            "-p",
            "-f",
            env!("CARGO_BIN_EXE_swarm"),
            "run",
            "tests/data/short.toml",
            "-q",
            "--out",
        ])
        .arg(&b)
        .current_dir(repo())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let after = shm_of_supervisor(run_a.id()).len();
    assert_eq!(before, after, "the second supervisor removed files of the live run");
    // the first run is untouched: it goes on and stops cleanly on SIGINT
    assert!(wait_for(Duration::from_secs(20), || trajectory_rows(&a) > 30));
    signal(&run_a, libc::SIGINT);
    let (st, _) = wait_exit(&mut run_a, Duration::from_secs(20));
    assert_eq!(st.code(), Some(130), "{st}");
    assert_eq!(metrics(&a)["end_reason"], "interrupted");
}

#[test]
fn a_dev_shm_too_small_for_the_run_is_said_before_the_vehicles_start() {
    let out = out_dir("small-shm");
    let script = format!(
        "mount -o remount,size=128k /dev/shm && \"$SWARM\" run -q --out {0}; echo \"exit=$?\"",
        out.display()
    );
    let Some(o) = in_private_shm(&script) else { return };
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stdout.contains("exit=1"), "{stdout} {stderr}");
    assert!(
        stderr.contains("/dev/shm has 128 KiB free") && stderr.contains("needs about"),
        "both figures: {stderr}"
    );
}

#[test]
fn a_full_disk_names_the_file_and_leaves_no_temporary_file() {
    let script = "mkdir -p /tmp/swarm-full-$$ && mount -t tmpfs -o size=64k tmpfs /tmp/swarm-full-$$ && \
         \"$SWARM\" run -q --in-process --out /tmp/swarm-full-$$/run; echo \"exit=$?\"; ls /tmp/swarm-full-$$/run; \
         umount /tmp/swarm-full-$$; rmdir /tmp/swarm-full-$$";
    let Some(o) = in_private_shm(script) else { return };
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stdout.contains("exit=1"), "{stdout} {stderr}");
    assert!(
        stderr.contains("run/trajectory.csv: No space left on device"),
        "{stderr}"
    );
    assert!(!stdout.contains(".tmp"), "{stdout}");
}

#[test]
fn a_recording_that_fills_the_disk_names_its_file_and_leaves_no_part() {
    // (as processes, the default scenario: the world's recording is what runs out of room)
    let script = "mkdir -p /tmp/swarm-full-$$ && mount -t tmpfs -o size=256k tmpfs /tmp/swarm-full-$$ && \
         \"$SWARM\" run -q --out /tmp/swarm-full-$$/run; echo \"exit=$?\"; ls -a /tmp/swarm-full-$$/run; \
         umount /tmp/swarm-full-$$; rmdir /tmp/swarm-full-$$";
    let Some(o) = in_private_shm(script) else { return };
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stdout.contains("exit=1"), "{stdout} {stderr}");
    // (the recording runs out of room first, or, in some runs, the trajectory beside it)
    assert!(
        (stderr.contains("run/run.mcap.part: ") || stderr.contains("run/trajectory.csv: "))
            && stderr.contains("No space left on device"),
        "{stderr}"
    );
    assert!(!stdout.contains(".part"), "a part was left: {stdout}");
    assert!(!stdout.contains("metrics.json"), "{stdout}");
}

#[test]
fn scribbling_on_the_wake_up_barrier_changes_no_result_and_hangs_nothing() {
    // Any process of the user can map the run's barrier file and write its words: that
    // may wake the world or a vehicle early or late, never change what the run computes.
    let dir = out_dir("scribble");
    let dir_in = out_dir("scribble-inproc");
    let file = thesis("kinematic-5");
    let mut child = spawn_run(&[file.to_str().unwrap()], &dir);
    let sup = child.id();
    let path = barrier_of(sup);
    let f = std::fs::OpenOptions::new().read(true).write(true).open(&path).unwrap();
    // (every word of the barrier: its magic, group count, generations, counts, stop)
    let len = 512usize;
    use std::os::unix::io::AsRawFd;
    // SAFETY: a fresh shared mapping of the first bytes of a file we hold open (its size is
    // a page); only written through volatile u32 stores below, unmapped at the end.
    let p = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            len,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            f.as_raw_fd(),
            0,
        )
    };
    assert_ne!(p, libc::MAP_FAILED);
    let words = p.cast::<u32>();
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut scribbles = 0;
    // a bounded number of scribbles (each may cost a tick one wait's timeout), paced
    while scribbles < 100 && child.try_wait().unwrap().is_none() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let k = (x % (len as u64 / 4)) as usize;
        let v = (x >> 32) as u32;
        // SAFETY: k < len / 4, inside the mapping; the words are shared u32s, written
        // whole; the futex wake only looks up waiters on that address.
        unsafe {
            std::ptr::write_volatile(words.add(k), v);
            libc::syscall(libc::SYS_futex, words.add(k), libc::FUTEX_WAKE, i32::MAX, 0, 0, 0);
        }
        scribbles += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: the mapping made above; nothing refers to it after this.
    unsafe {
        libc::munmap(p, len);
    }
    let (status, took) = wait_exit(&mut child, Duration::from_secs(120));
    println!("{scribbles} scribbles; the run took {took:?}");
    assert!(scribbles > 0);
    assert!(status.success(), "{status}");
    run_in_process(&file, &dir_in);
    let a = std::fs::read(dir.join("trajectory.csv")).unwrap();
    let b = std::fs::read(dir_in.join("trajectory.csv")).unwrap();
    assert!(a == b, "a scribbled barrier changed the run");
    let m = metrics(&dir);
    assert_eq!(m["state_digest"], metrics(&dir_in)["state_digest"]);
    assert_eq!(m["wakeups"]["barrier_ticks"], m["ticks"], "{}", m["wakeups"]);
    assert!(shm_of_supervisor(sup).is_empty(), "the barrier file is removed");
}

/// kinematic-5 with ugv-0 crashing at 15 s and restarted, and the rogue in ugv-1's place
/// trying to take over ugv-0's body (`ROGUE_TAKEOVER`, taking every port it can when
/// `greedy`): the exit status, metrics.json (if written), the supervisor's stderr and
/// the rogue's report.
fn takeover_run(name: &str, greedy: bool) -> (std::process::ExitStatus, Option<serde_json::Value>, String, String) {
    let rogue = rogue_exe();
    assert!(rogue.exists(), "{} is built by cargo test", rogue.display());
    let dir = out_dir(name);
    let report = dir.with_extension("rogue");
    let err = dir.with_extension("stderr");
    // greedy: a restart 5 s (sim) after the crash, so that the rogue has the time to take
    // every place of the dead node before the restart comes (a race otherwise, under load)
    let file = repo().join("configs/faults/kinematic-5-crash-restart.toml");
    let file = if greedy {
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(text.contains("backoff_s = 0.5"), "the restart's backoff moved");
        let slow = dir.with_extension("toml");
        std::fs::write(&slow, text.replace("backoff_s = 0.5", "backoff_s = 5.0")).unwrap();
        slow
    } else {
        file
    };
    let mut child = swarm()
        .arg("run")
        .arg(&file)
        .args(["-q", "--out"])
        .arg(&dir)
        .env("SWARM_VEHICLE_WRAPPER", format!("ugv-1:{}", rogue.display()))
        .env("ROGUE_TAKEOVER", "ugv-0")
        .env("ROGUE_REPORT", &report)
        .env("ROGUE_GREEDY", if greedy { "1" } else { "0" })
        .current_dir(repo())
        .stdin(Stdio::null())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let sup = child.id();
    let (status, took) = wait_exit(&mut child, Duration::from_secs(240));
    println!("{name}: {status} in {took:?}");
    assert!(shm_of_supervisor(sup).is_empty(), "the run left shared memory behind");
    let m = dir.join("metrics.json").exists().then(|| metrics(&dir));
    let stderr = std::fs::read_to_string(&err).unwrap();
    let report = std::fs::read_to_string(&report).unwrap_or_default();
    (status, m, stderr, report)
}

#[test]
fn a_vehicle_process_cannot_take_over_another_vehicles_body_after_its_restart() {
    let (status, m, stderr, report) = takeover_run("takeover", false);
    println!("rogue: {} lines, stderr:\n{stderr}", report.lines().count());
    // the attack happened: it held ugv-0's ports, said hello as ugv-0 and answered its inputs
    for what in ["ports input", "ports output", "hello", "answered"] {
        assert!(report.contains(what), "the rogue never got to `{what}`:\n{report}");
    }
    // the real restart got its ports (a place beside the rogue's) and the run completed
    assert!(status.success(), "{status}\n{stderr}");
    let m = m.expect("metrics.json");
    let rejected = &m["rejected"];
    assert!(
        rejected["impostor"].as_u64().unwrap_or(0) > 0,
        "no impostor in {rejected}"
    );
    let events: Vec<String> = m["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            format!(
                "{} {}",
                e["vehicle"].as_str().unwrap_or(""),
                e["event"].as_str().unwrap_or("")
            )
        })
        .collect();
    assert!(
        events
            .iter()
            .any(|e| e.contains("without ugv-0's token") && e.contains("rogue-vehicle")),
        "no event names the impostor: {events:#?}"
    );
    // the rogue was never taken for ugv-0: the real restart was never refused as a
    // second claimant of a body that the rogue held
    assert!(
        !events.iter().any(|e| e.contains("a second process claims to be ugv-0")),
        "the rogue held ugv-0: {events:#?}"
    );
}

#[test]
fn a_restart_whose_ports_another_process_holds_fails_naming_that_process() {
    let (status, _, stderr, report) = takeover_run("takeover-greedy", true);
    assert!(
        report.contains("ports input"),
        "the rogue never held ugv-0's input:\n{report}"
    );
    // every place of ugv-0's input is the rogue's: its restart cannot connect, and says
    // who holds them; the run fails
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("ugv-0: no room for its") && stderr.contains("rogue-vehicle"),
        "the holder is not named:\n{stderr}"
    );
}

/// Another user (uid 4242, as root in a private /dev/shm) that polls for iceoryx2's
/// `…global_mgmt` node counter from before the world starts, opens it writable whenever it
/// can and writes 0xff over it: iceoryx2 makes it 0666 for a moment, and the world then
/// replaces it by a private copy, so what the poller may hold is an orphan that no process
/// of the run opens again. Six runs in a row: each completes with the same state digest.
#[test]
fn another_user_polling_for_the_node_counter_never_holds_the_runs_file() {
    const POLL: &str = r#"
import json, os, sys
stop, ready = sys.argv[1], sys.argv[2]
open(ready, "w").close()
opened, seen, fds = [], {}, []
while not os.path.exists(stop):
    for n in os.listdir("/dev/shm"):
        if not n.endswith(".global_mgmt"):
            continue
        p = "/dev/shm/" + n
        try:
            ino = os.stat(p).st_ino
        except OSError:
            continue
        seen.setdefault(n, []).append(ino)
        if any(o[0] == n for o in opened):
            continue
        try:
            fd = os.open(p, os.O_RDWR)
        except OSError:
            continue
        os.pwrite(fd, b"\xff" * 16, 0)
        opened.append((n, os.fstat(fd).st_ino))
        fds.append(fd)
print(json.dumps({"opened": opened, "last": {n: v[-1] for n, v in seen.items()}}))
"#;
    let dirs: Vec<PathBuf> = (0..6).map(|k| out_dir(&format!("mgmt-poll-{k}"))).collect();
    let runs: Vec<String> = dirs
        .iter()
        .map(|d| {
            format!(
                "\"$SWARM\" run tests/data/short.toml -q --out {} || echo run-failed",
                d.display()
            )
        })
        .collect();
    let script = format!(
        "stop=/tmp/mgmt-stop-$$; ready=/tmp/mgmt-ready-$$; rm -f $stop $ready; \
         setpriv --reuid=4242 --regid=4242 --clear-groups /usr/bin/python3 -c '{POLL}' $stop $ready & \
         n=0; while [ ! -e $ready ] && [ $n -lt 500 ]; do sleep 0.01; n=$((n+1)); done; \
         {}; touch $stop; wait",
        runs.join("; ")
    );
    let Some(o) = in_private_shm(&script) else { return };
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stdout.contains("run-failed"), "a run failed:\n{stdout}\n{stderr}");
    let last_line = stdout.lines().last().unwrap_or("");
    let poll: serde_json::Value = serde_json::from_str(last_line).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    println!("the poller: {poll}");
    assert!(
        poll["last"].as_object().is_some_and(|l| !l.is_empty()),
        "it never saw a counter: {poll}"
    );
    // whatever it opened is not what the run's name led to afterwards
    for o in poll["opened"].as_array().unwrap() {
        let (name, ino) = (o[0].as_str().unwrap(), o[1].as_u64().unwrap());
        assert_ne!(poll["last"][name].as_u64(), Some(ino), "it holds the run's {name}");
    }
    let digest = metrics(&dirs[0])["state_digest"].clone();
    for d in &dirs {
        assert_eq!(metrics(d)["state_digest"], digest, "{}", d.display());
    }
}

#[test]
fn a_barrier_cut_short_by_another_process_is_named_as_the_cause_of_the_sigbus() {
    let dir = out_dir("barrier-cut");
    let err = dir.with_extension("stderr");
    let mut child = swarm()
        .args(["run", "-q", "--out"])
        .arg(&dir)
        .arg(thesis("kinematic-5"))
        .current_dir(repo())
        .stdin(Stdio::null())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let sup = child.id();
    let barrier = barrier_of(sup);
    // (once the run is under way: its processes have the barrier mapped)
    assert!(wait_for(Duration::from_secs(20), || trajectory_rows(&dir) > 3));
    std::fs::OpenOptions::new()
        .write(true)
        .open(&barrier)
        .unwrap()
        .set_len(0)
        .unwrap();
    let (status, took) = wait_exit(&mut child, Duration::from_secs(120));
    let stderr = std::fs::read_to_string(&err).unwrap();
    println!("{status} in {took:?}:\n{stderr}");
    assert_eq!(status.code(), Some(1), "{stderr}");
    let barrier = barrier.display().to_string();
    assert!(
        stderr.contains(&format!(
            "killed by SIGBUS: the run's wake-up barrier {barrier} is 0 bytes, not 4096"
        )),
        "the cause is not named:\n{stderr}"
    );
    assert!(!stderr.contains("shared memory ran out"), "{stderr}");
    assert!(shm_of_supervisor(sup).is_empty());
}

#[test]
fn a_vehicle_that_says_it_waits_on_the_barrier_but_never_arrives_is_polled_and_named() {
    let rogue = rogue_exe();
    assert!(rogue.exists(), "{} is built by cargo test", rogue.display());
    let dir = out_dir("barrier-liar");
    let mut child = swarm()
        .args(["run", "tests/data/short.toml", "-q", "--out"])
        .arg(&dir)
        .env("SWARM_VEHICLE_WRAPPER", format!("ugv-1:{}", rogue.display()))
        .env("ROGUE_BARRIER_LIAR", "1")
        .current_dir(repo())
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    // (without the polling each of its 4 000 ticks would wait 100 ms for an arrival)
    let (status, took) = wait_exit(&mut child, Duration::from_secs(150));
    println!("the run with a barrier liar took {took:?}");
    assert!(status.success(), "{status}");
    let m = metrics(&dir);
    let said: Vec<&serde_json::Value> = m["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["vehicle"] == "ugv-1" && e["event"].as_str().unwrap_or("").contains("without arriving on it"))
        .collect();
    assert_eq!(said.len(), 1, "{:#?}", m["events"]);
}
