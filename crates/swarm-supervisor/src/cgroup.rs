//! CPU budgets of vehicle processes, through the kernel's cgroups.
//!
//! A run that gives a vehicle a budget (`[compute.*] cpu`, fault kind `cpu_throttle`) gets
//! one cgroup of its own, `<prefix>cpu`, beside the supervisor's, with a leaf per vehicle
//! (`ugv-3`); each vehicle process joins its leaf between fork and exec, so it never runs
//! outside it, and a restart joins the same leaf. A budget is a CPU quota per period of one
//! control period (`swarm_scenario::compute::cpu_period_us`). cgroup v2 (`cpu.max`) is
//! used where its cpu controller is available, else a cgroup v1 cpu hierarchy
//! (`cpu.cfs_quota_us`); where neither can be written (a container without them) the run
//! is refused before anything starts, saying so. Every cgroup of the run is removed when
//! it ends, and those of runs whose supervisor died by the orphan clean-up
//! ([`remove_orphans`]). The figures (`nr_periods`, `nr_throttled`, `throttled_usec`) go to
//! metrics.json's `cpu`.

use std::collections::{BTreeMap, VecDeque};
use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use swarm_model::VehicleId;
use swarm_scenario::compute::{compute_for, cpu_period_us};
use swarm_scenario::faults::Fault;
use swarm_scenario::Scenario;
use swarm_world::metrics::CpuStat;

/// The name of a run's cgroup after its prefix.
const SUFFIX: &str = "cpu";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    V2,
    V1,
}

/// Where runs' cgroups are made: beside the supervisor's own cgroup of the hierarchy
/// that has the cpu controller.
#[derive(Debug, Clone)]
struct Place {
    kind: Kind,
    parent: PathBuf,
}

/// What /proc/self/cgroup and /proc/self/mountinfo say: the cgroup with the cpu
/// controller this process is in, or why there is none.
fn locate() -> Result<Place, String> {
    if let Some(dir) = std::env::var_os(CGROUP_ENV) {
        return chosen(Path::new(&dir));
    }
    let cgroups =
        std::fs::read_to_string("/proc/self/cgroup").map_err(|e| format!("cannot read /proc/self/cgroup: {e}"))?;
    let mounts = std::fs::read_to_string("/proc/self/mountinfo")
        .map_err(|e| format!("cannot read /proc/self/mountinfo: {e}"))?;
    locate_in(&cgroups, &mounts, &|p: &Path| std::fs::read_to_string(p).ok())
}

/// The environment variable that names the cgroup under which runs' cgroups are made (a
/// subtree delegated to this user, say), instead of beside the supervisor's own.
pub const CGROUP_ENV: &str = "SWARM_CGROUP";

/// The cgroup `dir` that [`CGROUP_ENV`] names: v2 if it has `cgroup.controllers` with
/// cpu, v1 if it has `cpu.cfs_quota_us`.
fn chosen(dir: &Path) -> Result<Place, String> {
    let named = format!("{} (named by {CGROUP_ENV})", dir.display());
    if let Ok(c) = std::fs::read_to_string(dir.join("cgroup.controllers")) {
        if c.split_whitespace().any(|c| c == "cpu") {
            return Ok(Place {
                kind: Kind::V2,
                parent: dir.to_path_buf(),
            });
        }
        return Err(format!("{named} is a cgroup v2 without the cpu controller"));
    }
    if dir.join("cpu.cfs_quota_us").is_file() {
        return Ok(Place {
            kind: Kind::V1,
            parent: dir.to_path_buf(),
        });
    }
    Err(format!("{named} is no cgroup with the cpu controller"))
}

/// [`locate`] over the files' texts (`read` reads a cgroup file).
fn locate_in(cgroups: &str, mounts: &str, read: &dyn Fn(&Path) -> Option<String>) -> Result<Place, String> {
    // mountinfo: "id parent maj:min root mountpoint opts ... - fstype source superopts"
    let mount_of = |want: &dyn Fn(&str, &str) -> bool| {
        mounts.lines().find_map(|l| {
            let (pre, post) = l.split_once(" - ")?;
            let mut post = post.split_whitespace();
            let (fstype, _, superopts) = (post.next()?, post.next()?, post.next().unwrap_or(""));
            let mut pre = pre.split_whitespace().skip(3);
            let (root, point) = (pre.next()?, pre.next()?);
            want(fstype, superopts).then(|| (PathBuf::from(point), root.to_string()))
        })
    };
    // a cgroup's path is from the hierarchy's root; a mount may show a subtree of it (a
    // container's): the part below the mount's root
    let below = |(point, root): (PathBuf, String), path: &str| {
        let rel = path.strip_prefix(root.as_str()).unwrap_or(path);
        point.join(rel.trim_start_matches('/'))
    };
    let mut why = Vec::new();
    // cgroup v2: "0::/path"
    if let Some(path) = cgroups.lines().find_map(|l| l.strip_prefix("0::")) {
        if let Some(mount) = mount_of(&|t, _| t == "cgroup2") {
            let parent = below(mount, path);
            let controllers = read(&parent.join("cgroup.controllers")).unwrap_or_default();
            if controllers.split_whitespace().any(|c| c == "cpu") {
                return Ok(Place { kind: Kind::V2, parent });
            }
            why.push(format!(
                "cgroup v2 at {} offers no cpu controller (it has: {})",
                parent.display(),
                if controllers.trim().is_empty() {
                    "none"
                } else {
                    controllers.trim()
                }
            ));
        }
    }
    // cgroup v1: "N:cpu,cpuacct:/path"
    let v1 = cgroups.lines().find_map(|l| {
        let mut f = l.splitn(3, ':');
        let (_, ctl, path) = (f.next()?, f.next()?, f.next()?);
        ctl.split(',').any(|c| c == "cpu").then_some(path)
    });
    if let Some(path) = v1 {
        if let Some(mount) = mount_of(&|t, opts| t == "cgroup" && opts.split(',').any(|o| o == "cpu")) {
            return Ok(Place {
                kind: Kind::V1,
                parent: below(mount, path),
            });
        }
    }
    why.push("no cgroup v1 cpu hierarchy is mounted".into());
    Err(why.join("; "))
}

/// Whether runs' cgroups can be made here: where, or why not.
pub fn available() -> Result<PathBuf, String> {
    let place = locate()?;
    let c = CString::new(place.parent.as_os_str().as_bytes()).map_err(|e| e.to_string())?;
    // SAFETY: access reads the NUL-terminated path we own.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK) } != 0 {
        return Err(format!(
            "{} is not writable: {}",
            place.parent.display(),
            std::io::Error::last_os_error()
        ));
    }
    Ok(place.parent)
}

/// The cgroups of one run.
pub struct RunCgroup {
    kind: Kind,
    dir: PathBuf,
    period_us: u64,
    /// Per vehicle (dense index): its leaf, its `[compute]` budget, and the budgets of its
    /// `cpu_throttle` faults still to come, in time order.
    leaves: Vec<PathBuf>,
    base: Vec<Option<f64>>,
    throttles: Vec<VecDeque<f64>>,
    /// Per vehicle: whether it has a budget at any time (its figures are reported).
    limited: Vec<bool>,
    /// Per vehicle: its leaf's `cgroup.procs`, for the child to join before exec.
    procs: Vec<CString>,
}

/// Why a run's budgets cannot be given.
fn refused(why: String) -> anyhow::Error {
    anyhow::anyhow!(
        "this scenario gives vehicles CPU budgets ([compute.*] cpu or a cpu_throttle fault), which need a writable cgroup with the cpu controller: {why}; nothing was started"
    )
}

impl RunCgroup {
    /// Makes the cgroups of the run of `prefix` for `s`, each vehicle's budget set; or
    /// says why it cannot (before anything of the run has started).
    pub fn create(prefix: &str, s: &Scenario) -> anyhow::Result<Self> {
        let place = locate().map_err(refused)?;
        let n = s.ugvs.len() + 1;
        let dir = place.parent.join(format!("{prefix}{SUFFIX}"));
        if place.kind == Kind::V2 {
            enable_cpu(&place.parent).map_err(refused)?;
        }
        std::fs::create_dir(&dir).map_err(|e| {
            refused(format!(
                "cannot create {}: {e}{}",
                dir.display(),
                if e.raw_os_error() == Some(libc::EROFS) {
                    " (mounted read-only: a container without a writable cgroup?)"
                } else {
                    ""
                }
            ))
        })?;
        let mut cg = RunCgroup {
            kind: place.kind,
            dir: dir.clone(),
            period_us: cpu_period_us(s.time.dt_s()),
            leaves: Vec::new(),
            base: Vec::new(),
            throttles: vec![VecDeque::new(); n],
            limited: vec![false; n],
            procs: Vec::new(),
        };
        // (dropped on an error below: what was made is removed)
        if cg.kind == Kind::V2 {
            enable_cpu(&dir).map_err(refused)?;
        }
        for i in 0..n {
            let id = VehicleId::from_index(i as u16);
            let leaf = dir.join(id.name());
            std::fs::create_dir(&leaf).map_err(|e| refused(format!("cannot create {}: {e}", leaf.display())))?;
            let procs = CString::new(leaf.join("cgroup.procs").as_os_str().as_bytes())
                .map_err(|e| refused(format!("{}: {e}", leaf.display())))?;
            cg.leaves.push(leaf);
            cg.procs.push(procs);
            cg.base.push(compute_for(&s.compute, id).and_then(|c| c.cpu));
            cg.set(id, cg.base[i]).map_err(refused)?;
        }
        let mut throttles: Vec<(f64, usize, f64)> = s
            .faults
            .iter()
            .filter_map(|f| match f {
                Fault::CpuThrottle { vehicle, at_s, cpu, .. } => {
                    VehicleId::parse(vehicle).map(|id| (*at_s, id.index() as usize, *cpu))
                }
                _ => None,
            })
            .collect();
        throttles.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, i, cpu) in throttles {
            if let Some(q) = cg.throttles.get_mut(i) {
                q.push_back(cpu);
            }
        }
        for i in 0..n {
            cg.limited[i] = cg.base[i].is_some() || !cg.throttles[i].is_empty();
        }
        Ok(cg)
    }

    /// The `cgroup.procs` file vehicle `id`'s process joins (writing "0") before exec.
    pub fn procs_file(&self, id: VehicleId) -> Option<&CString> {
        self.procs.get(id.index() as usize)
    }

    /// Sets vehicle `id`'s budget (a share of one core; None: no limit).
    pub fn set(&self, id: VehicleId, cpu: Option<f64>) -> Result<(), String> {
        let Some(leaf) = self.leaves.get(id.index() as usize) else {
            return Ok(());
        };
        let quota = cpu.map(|c| ((c * self.period_us as f64).round() as u64).max(1000));
        let write = |file: &str, text: String| {
            std::fs::write(leaf.join(file), &text)
                .map_err(|e| format!("cannot write {text:?} to {}: {e}", leaf.join(file).display()))
        };
        match self.kind {
            Kind::V2 => write(
                "cpu.max",
                format!(
                    "{} {}",
                    quota.map_or("max".to_string(), |q| q.to_string()),
                    self.period_us
                ),
            ),
            Kind::V1 => {
                write("cpu.cfs_period_us", self.period_us.to_string())?;
                write("cpu.cfs_quota_us", quota.map_or("-1".to_string(), |q| q.to_string()))
            }
        }
    }

    /// A `cpu_throttle` fault of `id` starts: its next budget; returns it.
    pub fn throttle(&mut self, id: VehicleId) -> Result<Option<f64>, String> {
        let cpu = self
            .throttles
            .get_mut(id.index() as usize)
            .and_then(VecDeque::pop_front);
        if cpu.is_some() {
            self.set(id, cpu)?;
        }
        Ok(cpu)
    }

    /// `id`'s `cpu_throttle` window ended: its `[compute]` budget again; returns it.
    pub fn unthrottle(&mut self, id: VehicleId) -> Result<Option<f64>, String> {
        let base = self.base.get(id.index() as usize).copied().flatten();
        self.set(id, base)?;
        Ok(base)
    }

    /// Each vehicle's throttling so far (its leaf's `cpu.stat`).
    pub fn stats(&self) -> BTreeMap<String, CpuStat> {
        let mut out = BTreeMap::new();
        for (i, leaf) in self.leaves.iter().enumerate() {
            let id = VehicleId::from_index(i as u16);
            let text = std::fs::read_to_string(leaf.join("cpu.stat")).unwrap_or_default();
            let mut st = parse_stat(&text, self.kind);
            st.budget = self.base[i];
            if self.limited[i] {
                out.insert(id.name(), st);
            }
        }
        out
    }

    /// Removes the run's cgroups (its processes are gone); what could not be removed, in
    /// words.
    pub fn remove(&mut self) -> Vec<String> {
        remove_tree(&self.dir)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for RunCgroup {
    fn drop(&mut self) {
        if self.dir.exists() {
            let _ = remove_tree(&self.dir);
        }
    }
}

/// Turns the cpu controller on for the children of `dir` (cgroup v2).
fn enable_cpu(dir: &Path) -> Result<(), String> {
    let file = dir.join("cgroup.subtree_control");
    let on = std::fs::read_to_string(&file).unwrap_or_default();
    if on.split_whitespace().any(|c| c == "cpu") {
        return Ok(());
    }
    std::fs::write(&file, "+cpu").map_err(|e| {
        format!(
            "cannot turn on the cpu controller in {}: {e}{}",
            file.display(),
            if e.raw_os_error() == Some(libc::EBUSY) {
                " (that cgroup holds processes itself: start swarm from a cgroup of its own)"
            } else {
                ""
            }
        )
    })
}

/// A `cpu.stat` file's throttling figures (v1 gives `throttled_time` in ns).
fn parse_stat(text: &str, kind: Kind) -> CpuStat {
    let mut st = CpuStat::default();
    for l in text.lines() {
        let mut w = l.split_whitespace();
        let (Some(k), Some(v)) = (w.next(), w.next().and_then(|v| v.parse::<u64>().ok())) else {
            continue;
        };
        match (k, kind) {
            ("nr_periods", _) => st.nr_periods = v,
            ("nr_throttled", _) => st.nr_throttled = v,
            ("throttled_usec", Kind::V2) => st.throttled_usec = v,
            ("throttled_time", Kind::V1) => st.throttled_usec = v / 1000,
            _ => {}
        }
    }
    st
}

/// Removes a run's cgroup and its leaves (rmdir: a cgroup with no process; a process
/// just killed may take a moment to leave it).
fn remove_tree(dir: &Path) -> Vec<String> {
    let mut left = Vec::new();
    let leaves: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    for p in leaves.iter().chain(std::iter::once(&dir.to_path_buf())) {
        let mut result = std::fs::remove_dir(p);
        for _ in 0..50 {
            match &result {
                Err(e) if e.raw_os_error() == Some(libc::EBUSY) => {
                    std::thread::sleep(std::time::Duration::from_millis(10));
                    result = std::fs::remove_dir(p);
                }
                _ => break,
            }
        }
        match result {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => left.push(format!("{}: {e}", p.display())),
        }
    }
    left
}

/// Removes the cgroups of the run of `prefix`, if it has any (its world does, when its
/// supervisor died before it).
pub fn remove_run(prefix: &str) -> Vec<String> {
    match locate() {
        Ok(place) => remove_tree(&place.parent.join(format!("{prefix}{SUFFIX}"))),
        Err(_) => Vec::new(),
    }
}

/// Removes the cgroups of this user's runs whose supervisor is gone (their lock is free
/// or gone): part of the orphan clean-up before a run. Returns those removed.
pub fn remove_orphans() -> Vec<PathBuf> {
    let Ok(place) = locate() else {
        return Vec::new();
    };
    let Ok(rd) = std::fs::read_dir(&place.parent) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in rd.flatten().take(10_000) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(prefix) = name
            .strip_suffix(SUFFIX)
            .filter(|p| p.starts_with("swarm_") && p.ends_with('_'))
        else {
            continue;
        };
        if e.file_type().is_ok_and(|t| t.is_dir())
            && !swarm_ipc::cleanup::run_is_live(prefix)
            && remove_tree(&e.path()).is_empty()
        {
            removed.push(e.path());
        }
    }
    removed
}

/// The cgroups of runs left where runs' cgroups are made (for the tests and the
/// reliability loops): none after any run.
pub fn leftover_cgroups() -> Vec<PathBuf> {
    let Ok(place) = locate() else {
        return Vec::new();
    };
    std::fs::read_dir(&place.parent)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .map(|n| n.to_string_lossy())
                        .is_some_and(|n| n.starts_with("swarm_") && n.ends_with(&format!("_{SUFFIX}")))
                })
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MOUNTS_HYBRID: &str = "\
30 25 0:26 / /sys/fs/cgroup ro,nosuid - tmpfs tmpfs ro,mode=755
31 30 0:27 / /sys/fs/cgroup/unified rw,nosuid - cgroup2 cgroup2 rw
33 30 0:29 / /sys/fs/cgroup/cpu rw,relatime - cgroup cgroup rw,cpu
34 30 0:30 / /sys/fs/cgroup/memory rw,relatime - cgroup cgroup rw,memory
";

    #[test]
    fn the_cpu_cgroup_is_found_in_v2_then_v1_or_the_reason_is_said() {
        let none = |_: &Path| None;
        // pure v2 with the cpu controller
        let v2 = "29 1 0:25 / /sys/fs/cgroup rw - cgroup2 cgroup2 rw\n";
        let cpu = |p: &Path| {
            (p == Path::new("/sys/fs/cgroup/user.slice/cgroup.controllers")).then(|| "cpuset cpu io memory".to_string())
        };
        let p = locate_in("0::/user.slice\n", v2, &cpu).unwrap();
        assert_eq!(
            (p.kind, p.parent),
            (Kind::V2, PathBuf::from("/sys/fs/cgroup/user.slice"))
        );
        // hybrid: v2 without cpu, v1 cpu hierarchy
        let p = locate_in("1:cpu:/\n4:memory:/x\n0::/\n", MOUNTS_HYBRID, &|_| {
            Some("hugetlb\n".into())
        })
        .unwrap();
        assert_eq!((p.kind, p.parent), (Kind::V1, PathBuf::from("/sys/fs/cgroup/cpu")));
        let p = locate_in(
            "3:cpu,cpuacct:/run/a\n0::/\n",
            &MOUNTS_HYBRID.replace("rw,cpu", "rw,cpu,cpuacct"),
            &none,
        )
        .unwrap();
        assert_eq!(p.parent, PathBuf::from("/sys/fs/cgroup/cpu/run/a"));
        // a container's mount of its own subtree
        let mounts = "40 30 0:29 /docker/abc /sys/fs/cgroup/cpu rw - cgroup cgroup rw,cpu\n";
        let p = locate_in("2:cpu:/docker/abc\n", mounts, &none).unwrap();
        assert_eq!(p.parent, PathBuf::from("/sys/fs/cgroup/cpu"));
        // neither: the reason names both
        let e = locate_in("0::/\n", v2, &|_| Some("memory pids\n".into())).unwrap_err();
        assert!(
            e.contains("offers no cpu controller (it has: memory pids)") && e.contains("no cgroup v1"),
            "{e}"
        );
    }

    #[test]
    fn cpu_stat_is_read_in_either_version() {
        let v2 = parse_stat(
            "usage_usec 100\nnr_periods 50\nnr_throttled 7\nthrottled_usec 12345\n",
            Kind::V2,
        );
        assert_eq!((v2.nr_periods, v2.nr_throttled, v2.throttled_usec), (50, 7, 12345));
        let v1 = parse_stat("nr_periods 50\nnr_throttled 7\nthrottled_time 12345678\n", Kind::V1);
        assert_eq!((v1.nr_periods, v1.nr_throttled, v1.throttled_usec), (50, 7, 12345));
    }
}
