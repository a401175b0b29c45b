//! Vehicles on several hosts (`swarm agent`, `swarm run --hosts`), with hosts made on this
//! machine: network namespaces joined to the world's by veth pairs with addresses of the
//! test's own, each process in a mount namespace with a private tmpfs on /dev/shm, so
//! that nothing passes between "hosts" through shared memory. Needs root (`ip netns`),
//! as CI runs; built with `--features hosts` (`cargo test --release --features hosts
//! --test hosts`).

#![cfg(feature = "hosts")]

mod common;

use common::*;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

static NETS: AtomicU32 = AtomicU32::new(0);

/// The world's namespace and one per host, each joined to the world's by a veth pair
/// (host k: 10.<r>.<k>.1 on the world's side, 10.<r>.<k>.2 on the host's). Removed when
/// dropped (which removes the veth pairs too).
struct Net {
    tag: String,
    hosts: Vec<String>,
    net: u32,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("run ip (iproute2)");
    assert!(
        out.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Net {
    fn new(hosts: &[&str]) -> Net {
        // SAFETY: geteuid has no preconditions.
        assert_eq!(
            unsafe { libc::geteuid() },
            0,
            "this test makes network namespaces (ip netns): run it as root, as CI does"
        );
        let k = NETS.fetch_add(1, Ordering::Relaxed);
        let tag = format!("sw{}{}", std::process::id() % 100_000, k);
        let net = 100 + (std::process::id() * 7 + k) % 150;
        let n = Net {
            tag: tag.clone(),
            hosts: hosts.iter().map(|h| h.to_string()).collect(),
            net,
        };
        ip(&["netns", "add", &n.ns("w")]);
        ip(&["-n", &n.ns("w"), "link", "set", "lo", "up"]);
        for (i, h) in hosts.iter().enumerate() {
            let ns = n.ns(h);
            ip(&["netns", "add", &ns]);
            ip(&["-n", &ns, "link", "set", "lo", "up"]);
            let (a, b) = (n.veth_w(h), n.veth_h(h));
            ip(&["link", "add", &a, "type", "veth", "peer", "name", &b]);
            ip(&["link", "set", &a, "netns", &n.ns("w")]);
            ip(&["link", "set", &b, "netns", &ns]);
            ip(&[
                "-n",
                &n.ns("w"),
                "addr",
                "add",
                &format!("10.{net}.{}.1/24", i + 1),
                "dev",
                &a,
            ]);
            ip(&["-n", &ns, "addr", "add", &format!("10.{net}.{}.2/24", i + 1), "dev", &b]);
            ip(&["-n", &n.ns("w"), "link", "set", &a, "up"]);
            ip(&["-n", &ns, "link", "set", &b, "up"]);
        }
        n
    }
    fn ns(&self, h: &str) -> String {
        format!("{}{h}", self.tag)
    }
    fn veth_w(&self, h: &str) -> String {
        format!("{}w{h}", self.tag)
    }
    fn veth_h(&self, h: &str) -> String {
        format!("{}h{h}", self.tag)
    }
    fn addr(&self, h: &str) -> String {
        let i = self.hosts.iter().position(|x| x == h).expect("a host of the net") + 1;
        format!("10.{}.{i}.2", self.net)
    }
    /// `args` run in host `h`'s namespace with a private /dev/shm; when the command ends,
    /// what is left in that /dev/shm is listed in `shm_list`.
    fn command(&self, h: &str, shm_list: &Path, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        let script = format!(
            "mount -t tmpfs -o size=512m swarm-test /dev/shm || exit 97; \"$@\" & p=$!; echo \"pid $p\"; wait $p; rc=$?; find /dev/shm -mindepth 1 > '{}'; exit $rc",
            shm_list.display()
        );
        c.args([
            "netns",
            "exec",
            &self.ns(h),
            "unshare",
            "-m",
            "--propagation",
            "private",
            "sh",
            "-c",
            &script,
            "sh",
        ]);
        c.arg(env!("CARGO_BIN_EXE_swarm")).args(args);
        c
    }
    /// `swarm run SCENARIO --hosts HOSTS --out RUN --no-plot -q EXTRA…` in the world's
    /// namespace, its /dev/shm listed in `shm_list` at the end.
    fn supervisor(&self, shm_list: &Path, scenario: &Path, hosts: &Path, run: &Path, extra: &[&str]) -> Command {
        let mut args = vec![
            "run",
            scenario.to_str().unwrap(),
            "--hosts",
            hosts.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--no-plot",
            "-q",
        ];
        args.extend_from_slice(extra);
        let mut c = self.command("w", shm_list, &args);
        c.stdin(Stdio::null());
        c
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for h in self.hosts.iter().map(String::as_str).chain(["w"]) {
            let _ = Command::new("ip").args(["netns", "del", &self.ns(h)]).output();
        }
    }
}

/// A `swarm agent` in a host's namespace.
struct Agent {
    sh: Child,
    pid: i32,
    stderr: PathBuf,
    shm_list: PathBuf,
}

impl Agent {
    fn start(net: &Net, h: &str, dir: &Path) -> Agent {
        let stderr = dir.join(format!("agent-{h}.err"));
        let shm_list = dir.join(format!("agent-{h}.shm"));
        let endpoint = format!("tcp/{}:7447", net.addr(h));
        let agent_dir = dir.join(format!("agent-{h}"));
        let mut sh = net
            .command(
                h,
                &shm_list,
                &[
                    "agent",
                    "--name",
                    h,
                    "--listen",
                    &endpoint,
                    "--dir",
                    agent_dir.to_str().unwrap(),
                ],
            )
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("start an agent");
        let mut lines = BufReader::new(sh.stdout.take().unwrap()).lines();
        let first = lines.next().and_then(Result::ok).unwrap_or_default();
        let pid: i32 = first
            .strip_prefix("pid ")
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| {
                panic!(
                    "agent {h}: {first:?}; {}",
                    std::fs::read_to_string(&stderr).unwrap_or_default()
                )
            });
        let ready = lines.next().and_then(Result::ok).unwrap_or_default();
        assert!(
            ready.contains("listening on"),
            "agent {h} did not start: {ready:?}; {}",
            std::fs::read_to_string(&stderr).unwrap_or_default()
        );
        Agent {
            sh,
            pid,
            stderr,
            shm_list,
        }
    }
    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
    /// SIGTERM; its exit status and what its host's /dev/shm still holds.
    fn stop(mut self) -> (std::process::ExitStatus, Vec<String>) {
        // SAFETY: a signal to the agent we started (its shell has not reaped it yet).
        unsafe {
            libc::kill(self.pid, libc::SIGTERM);
        }
        let (st, _) = wait_exit(&mut self.sh, Duration::from_secs(10));
        (st, shm_left(&self.shm_list))
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        if pid_alive(self.pid) {
            // SAFETY: as in stop.
            unsafe {
                libc::kill(self.pid, libc::SIGKILL);
            }
        }
        let _ = self.sh.wait();
    }
}

/// What a private /dev/shm held at the end, but the per-user root's empty directories.
fn shm_left(list: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(list).unwrap_or_else(|e| panic!("{}: {e}", list.display()));
    text.lines()
        .filter(|l| {
            ![
                "/dev/shm/swarm-0",
                "/dev/shm/swarm-0/nodes",
                "/dev/shm/swarm-0/services",
            ]
            .contains(l)
        })
        .map(str::to_string)
        .collect()
}

fn write_hosts(dir: &Path, net: &Net, placement: &[(&str, &[&str])]) -> PathBuf {
    let mut t = String::from("lease_s = 2.0\n");
    for (h, vehicles) in placement {
        let list: Vec<String> = vehicles.iter().map(|v| format!("{v:?}")).collect();
        t.push_str(&format!(
            "[[hosts]]\nname = \"{h}\"\nendpoint = \"tcp/{}:7447\"\nvehicles = [{}]\n",
            net.addr(h),
            list.join(", ")
        ));
    }
    let p = dir.join("hosts.toml");
    std::fs::write(&p, t).unwrap();
    p
}

#[test]
fn a_lockstep_run_across_three_hosts_is_the_one_host_run_bit_for_bit() {
    let dir = out_dir("hosts-lockstep");
    std::fs::create_dir_all(&dir).unwrap();
    let net = Net::new(&["b", "c"]);
    let b = Agent::start(&net, "b", &dir);
    let c = Agent::start(&net, "c", &dir);
    let hosts = write_hosts(&dir, &net, &[("b", &["ugv-1", "ugv-3"]), ("c", &["uav-0", "ugv-4"])]);
    let run = dir.join("run");
    let world_shm = dir.join("world.shm");
    let scenario = thesis("kinematic-5");
    let out = net
        .supervisor(&world_shm, &scenario, &hosts, &run, &[])
        .output()
        .expect("run the supervisor");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{}: {stderr}\nagent b: {}\nagent c: {}",
        out.status,
        b.stderr(),
        c.stderr()
    );
    let m = metrics(&run);
    assert_eq!(m["success"], true, "{m}");
    // the same run on one host (no namespaces)
    let reference = dir.join("reference");
    run_ok(&[
        "run",
        scenario.to_str().unwrap(),
        "--out",
        reference.to_str().unwrap(),
        "--no-plot",
        "-q",
    ]);
    let a = std::fs::read(run.join("trajectory.csv")).unwrap();
    let r = std::fs::read(reference.join("trajectory.csv")).unwrap();
    assert!(a.len() > 10_000);
    assert!(a == r, "the trajectory across hosts differs from the one-host run");
    assert_eq!(m["time_to_formation_s"], metrics(&reference)["time_to_formation_s"]);
    // every process on its host, every one ended cleanly
    let procs = processes(&run);
    let host_of = |name: &str| {
        procs
            .iter()
            .find(|p| p["name"] == name)
            .map(|p| {
                (
                    p["host"].as_str().unwrap().to_string(),
                    p["exit_status"].as_str().unwrap().to_string(),
                )
            })
            .unwrap_or_else(|| panic!("{name} not in processes.json"))
    };
    for (name, host) in [
        ("world", "local"),
        ("uav-0", "c"),
        ("ugv-0", "local"),
        ("ugv-1", "b"),
        ("ugv-2", "local"),
        ("ugv-3", "b"),
        ("ugv-4", "c"),
    ] {
        assert_eq!(host_of(name), (host.to_string(), "exited 0".to_string()), "{name}");
    }
    // remote vehicles woke on events (no barrier across hosts); the world still used it
    // for its own
    assert!(m["wakeups"]["input_events"].as_u64().unwrap() > 0, "{}", m["wakeups"]);
    assert_eq!(
        shm_left(&world_shm),
        Vec::<String>::new(),
        "the world's host kept files"
    );
    for (h, agent) in [("b", b), ("c", c)] {
        assert!(
            agent.stderr().contains("ended (2 processes)"),
            "{h}: {}",
            agent.stderr()
        );
        let (st, left) = agent.stop();
        assert!(st.success(), "agent {h}: {st}");
        assert_eq!(left, Vec::<String>::new(), "host {h} kept files");
    }
}

/// Polls the world's live status until the run's sim time reaches `t_s`.
fn wait_sim_time(run: &Path, t_s: f64) -> bool {
    wait_for(Duration::from_secs(60), || {
        std::fs::read_to_string(run.join("live-world.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["sim_t_s"].as_f64())
            .is_some_and(|t| t >= t_s)
    })
}

#[test]
fn a_host_whose_link_goes_down_is_a_partition_the_others_reform_and_nothing_is_orphaned() {
    let dir = out_dir("hosts-partition");
    std::fs::create_dir_all(&dir).unwrap();
    let net = Net::new(&["b"]);
    let b = Agent::start(&net, "b", &dir);
    let hosts = write_hosts(&dir, &net, &[("b", &["ugv-3", "ugv-4"])]);
    let run = dir.join("run");
    let world_shm = dir.join("world.shm");
    let scenario = thesis("kinematic-5");
    let stderr_path = dir.join("supervisor.err");
    let mut sup = net
        .supervisor(&world_shm, &scenario, &hosts, &run, &["--mode", "realtime", "--live"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .spawn()
        .expect("start the supervisor");
    assert!(
        wait_sim_time(&run, 3.0),
        "the run did not reach 3 s: {}",
        std::fs::read_to_string(&stderr_path).unwrap_or_default()
    );
    // the partition: host b's end of its only link goes down, early, so that the bodies
    // of the cut-off UGVs stay near the start, away from the circle round T (a body left
    // on a slot can stall the others: that run would say so, `stalled`)
    ip(&["-n", &net.ns("b"), "link", "set", &net.veth_h("b"), "down"]);
    let (st, _) = wait_exit(&mut sup, Duration::from_secs(150));
    let stderr = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    assert!(st.success(), "{st}: {stderr}");
    assert!(stderr.contains("host b unreachable"), "{stderr}");
    let m = metrics(&run);
    let events = m["events"].to_string();
    for v in ["ugv-3", "ugv-4"] {
        assert!(
            m["events"].as_array().unwrap().iter().any(|e| e["vehicle"] == v
                && e["event"]
                    .as_str()
                    .unwrap_or("")
                    .starts_with("lost: host b unreachable")),
            "{v} not lost: {events}"
        );
    }
    // the three on the world's host re-formed without them
    assert_eq!(m["success"], true, "{m}");
    assert_eq!(m["n_ugvs_alive"], 3, "{m}");
    let procs = processes(&run);
    for p in procs.iter().filter(|p| p["host"] == "b") {
        assert!(
            p["exit_status"]
                .as_str()
                .unwrap()
                .starts_with("unreachable: host b unreachable"),
            "{p}"
        );
    }
    for p in procs.iter().filter(|p| p["host"] == "local") {
        assert_eq!(p["exit_status"], "exited 0", "{p}");
    }
    assert_eq!(
        shm_left(&world_shm),
        Vec::<String>::new(),
        "the world's host kept files"
    );
    // the cut-off host ends the run by itself when it misses the supervisor: no orphan
    assert!(
        wait_for(Duration::from_secs(30), || b.stderr().contains("ended (2 processes")),
        "host b did not end the run: {}",
        b.stderr()
    );
    assert!(b.stderr().contains("is gone; ending the run here"), "{}", b.stderr());
    assert_eq!(children_of(b.pid), Vec::<i32>::new(), "the agent still has children");
    let (st, left) = b.stop();
    assert!(st.success(), "agent b: {st}");
    assert_eq!(left, Vec::<String>::new(), "host b kept files");
}

#[test]
fn faults_on_remote_vehicles_act_as_on_local_ones_bit_for_bit() {
    let dir = out_dir("hosts-faults");
    std::fs::create_dir_all(&dir).unwrap();
    let net = Net::new(&["b"]);
    let b = Agent::start(&net, "b", &dir);
    let hosts = write_hosts(&dir, &net, &[("b", &["ugv-0", "ugv-1", "ugv-2"])]);
    // crash + restart of ugv-0 (SIGKILL, then a rejoining process started by the agent),
    // a kill of ugv-2 (SIGKILL), a freeze of ugv-1 (SIGSTOP … SIGCONT)
    for (name, victim, statuses) in [
        (
            "kinematic-5-crash-restart",
            "ugv-0",
            &["killed by signal 9", "exited 0"][..],
        ),
        ("kinematic-5-kill-ugv2", "ugv-2", &["killed by signal 9"][..]),
        ("kinematic-5-freeze-ugv1", "ugv-1", &["exited 0"][..]),
    ] {
        let scenario = repo().join("configs/faults").join(format!("{name}.toml"));
        let run = dir.join(name);
        let shm = dir.join(format!("{name}.shm"));
        let out = net.supervisor(&shm, &scenario, &hosts, &run, &[]).output().unwrap();
        assert!(
            out.status.success(),
            "{name}: {}: {}\nagent: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr),
            b.stderr()
        );
        let reference = dir.join(format!("{name}-reference"));
        run_ok(&[
            "run",
            scenario.to_str().unwrap(),
            "--out",
            reference.to_str().unwrap(),
            "--no-plot",
            "-q",
        ]);
        assert!(
            std::fs::read(run.join("trajectory.csv")).unwrap()
                == std::fs::read(reference.join("trajectory.csv")).unwrap(),
            "{name}: the trajectory with {victim} on host b differs from the one-host run"
        );
        assert_eq!(metrics(&run)["events"], metrics(&reference)["events"], "{name}");
        let got: Vec<String> = processes(&run)
            .iter()
            .filter(|p| p["name"] == victim)
            .map(|p| {
                assert_eq!(p["host"], "b", "{name}: {p}");
                p["exit_status"].as_str().unwrap().to_string()
            })
            .collect();
        assert_eq!(got, statuses, "{name}: {victim}'s processes");
        assert_eq!(
            shm_left(&shm),
            Vec::<String>::new(),
            "{name}: the world's host kept files"
        );
    }
    let (st, left) = b.stop();
    assert!(st.success(), "agent b: {st}");
    assert_eq!(left, Vec::<String>::new(), "host b kept files");
}
