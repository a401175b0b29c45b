//! Sweeps on a cluster: `swarm sweep FILE --shard I/N` runs one deterministic slice of the
//! grid (runs k with k mod N = I, in grid order) and writes `manifest-I-of-N.json` (grid
//! hash, version, the sweep file, its runs) instead of the results; `swarm sweep merge
//! DIR…` checks the manifests against the grid, finds every run exactly once, and writes
//! `results.csv`, `summary.md` and `plot.svg` exactly as an unsharded sweep does.
//!
//! `--shard env` takes the slice from a job array: Slurm's `SLURM_ARRAY_TASK_ID` (less
//! `SLURM_ARRAY_TASK_MIN`) of `SLURM_ARRAY_TASK_COUNT`, or a Kubernetes Indexed Job's
//! `JOB_COMPLETION_INDEX` of `SWARM_SHARD_COUNT` (set it to the job's `completions`).
//! A retried shard resumes as any sweep does: its finished runs are not run again.

use super::*;
use serde::Serialize;
use xxhash_rust::xxh3::Xxh3;

/// One slice of a sweep's grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// The most shards a sweep may be cut into.
pub const MAX_SHARDS: usize = 100_000;

impl Shard {
    /// Parses `I/N` (0 ≤ I < N ≤ [`MAX_SHARDS`]) or `env` (see the module doc).
    pub fn parse(s: &str) -> Result<Self, String> {
        if s == "env" {
            return Self::from_env(|k| std::env::var(k).ok());
        }
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected I/N (e.g. 3/10) or env"))?;
        let num = |v: &str, what: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: {what} `{v}` is not a whole number"))
        };
        Self::new(num(i, "the shard index")?, num(n, "the shard count")?)
    }

    fn new(index: usize, count: usize) -> Result<Self, String> {
        if count == 0 || count > MAX_SHARDS {
            return Err(format!("the shard count must be 1 to {MAX_SHARDS}, got {count}"));
        }
        if index >= count {
            return Err(format!(
                "the shard index must be below the count {count} (0 … {}), got {index}",
                count - 1
            ));
        }
        Ok(Self { index, count })
    }

    /// The slice a job array gives this task (`var` reads the environment).
    pub fn from_env(var: impl Fn(&str) -> Option<String>) -> Result<Self, String> {
        let num = |k: &str| -> Result<Option<usize>, String> {
            match var(k) {
                None => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| format!("{k}={v:?} is not a whole number")),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let count =
                num("SLURM_ARRAY_TASK_COUNT")?.ok_or("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not")?;
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let index = id
                .checked_sub(min)
                .ok_or_else(|| format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}"))?;
            return Self::new(index, count).map_err(|e| format!("from Slurm's job array: {e}"));
        }
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let count = num("SWARM_SHARD_COUNT")?.ok_or(
                "JOB_COMPLETION_INDEX is set but SWARM_SHARD_COUNT is not (set it to the Indexed Job's completions)",
            )?;
            return Self::new(index, count).map_err(|e| format!("from the Indexed Job: {e}"));
        }
        Err("--shard env: neither SLURM_ARRAY_TASK_ID (a Slurm job array) nor JOB_COMPLETION_INDEX (a Kubernetes Indexed Job) is set".into())
    }

    /// Whether run `k` of the grid (grid order) is this shard's.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// The manifest's file name.
    pub fn manifest_name(&self) -> String {
        format!("manifest-{}-of-{}.json", self.index, self.count)
    }
}

/// What a shard ran, for `swarm sweep merge`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub sweep: String,
    /// The sweep file, absolute (merge plans the grid from it again).
    pub sweep_file: PathBuf,
    /// XXH3-64 of every run's directory name and resolved scenario, in grid order, and
    /// the mode: equal hashes, equal grids.
    pub grid_hash: String,
    pub version: String,
    pub shard_index: usize,
    pub shard_count: usize,
    pub total_runs: usize,
    /// This shard's runs (their directories under `runs/`).
    pub runs: Vec<String>,
}

/// The grid's hash (see [`Manifest::grid_hash`]).
pub fn grid_hash(plan: &Plan) -> String {
    let mut h = Xxh3::new();
    h.update(plan.mode.name().as_bytes());
    for r in &plan.runs {
        h.update(&[0]);
        h.update(r.dir_name.as_bytes());
        h.update(&[0]);
        h.update(r.toml.as_bytes());
    }
    format!("{:016x}", h.digest())
}

pub fn manifest(plan: &Plan, shard: Shard) -> Result<Manifest, SweepError> {
    let sweep_file = std::fs::canonicalize(&plan.sweep_path).map_err(io_err(&plan.sweep_path))?;
    Ok(Manifest {
        sweep: plan.file.name.clone(),
        sweep_file,
        grid_hash: grid_hash(plan),
        version: env!("CARGO_PKG_VERSION").to_string(),
        shard_index: shard.index,
        shard_count: shard.count,
        total_runs: plan.runs.len(),
        runs: plan
            .runs
            .iter()
            .enumerate()
            .filter(|(k, _)| shard.owns(*k))
            .map(|(_, r)| r.dir_name.clone())
            .collect(),
    })
}

/// A run's result as its directory holds it: finished metrics, or the failure it wrote.
pub(super) fn read_result(dir: &Path, toml: &str, mode: &str) -> Option<RunResult> {
    if let Some(m) = finished(dir, toml, mode) {
        return Some(Ok(m));
    }
    let same = std::fs::read_to_string(dir.join("scenario.toml")).is_ok_and(|t| t == toml);
    let err = std::fs::read_to_string(dir.join("error.txt")).ok()?;
    same.then(|| Err(err.trim_end().to_string()))
}

/// What `swarm sweep merge` was asked to do.
#[derive(Debug, Clone)]
pub struct MergeRequest {
    pub dirs: Vec<PathBuf>,
    /// Where the results go (default: the first directory).
    pub out: Option<PathBuf>,
}

/// `swarm sweep merge DIR…`: see the module doc. Returns the outcome as a sweep's.
pub fn merge(req: &MergeRequest) -> Result<SweepOutcome, SweepError> {
    let t0 = Instant::now();
    let invalid = |at: &Path, message: String| SweepError::Invalid {
        at: at.display().to_string(),
        message,
    };
    let first = req.dirs.first().ok_or_else(|| {
        invalid(
            Path::new("swarm sweep merge"),
            "needs at least one shard directory".into(),
        )
    })?;
    // every manifest of every directory
    let mut manifests: Vec<(PathBuf, Manifest)> = Vec::new();
    for d in &req.dirs {
        let rd = std::fs::read_dir(d).map_err(io_err(d))?;
        let mut names: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("manifest-") && n.ends_with(".json"))
            })
            .collect();
        names.sort();
        if names.is_empty() {
            return Err(invalid(d, "holds no shard manifest (manifest-I-of-N.json)".into()));
        }
        for p in names {
            let text = swarm_scenario::read_text(&p, swarm_scenario::MAX_FILE_BYTES)
                .map_err(|e| invalid(&p, format!("cannot read: {e:?}")))?;
            let m: Manifest =
                serde_json::from_str(&text).map_err(|e| invalid(&p, format!("not a shard manifest: {e}")))?;
            manifests.push((d.clone(), m));
        }
    }
    let (_, m0) = &manifests[0];
    let plan = plan(&m0.sweep_file)?;
    let hash = grid_hash(&plan);
    for (d, m) in &manifests {
        if m.grid_hash != hash {
            return Err(invalid(
                d,
                format!(
                    "shard {}/{} of sweep `{}` has grid hash {}, but {} plans to {hash} now: the shards ran a different grid (another sweep file, scenario or version) and cannot be merged",
                    m.shard_index,
                    m.shard_count,
                    m.sweep,
                    m.grid_hash,
                    m0.sweep_file.display()
                ),
            ));
        }
    }
    // where each run is: exactly once
    let mut at: Vec<Option<(usize, &Path)>> = vec![None; plan.runs.len()];
    let index: std::collections::HashMap<&str, usize> = plan
        .runs
        .iter()
        .enumerate()
        .map(|(k, r)| (r.dir_name.as_str(), k))
        .collect();
    for (mi, (d, m)) in manifests.iter().enumerate() {
        for name in &m.runs {
            let Some(&k) = index.get(name.as_str()) else {
                return Err(invalid(d, format!("lists run {name}, which is not in the grid")));
            };
            if let Some((other, od)) = at[k] {
                let (om, _) = (&manifests[other].1, od);
                return Err(invalid(
                    d,
                    format!(
                        "run {name} is in shard {}/{} ({}) and in shard {}/{} ({}): each run must be merged once",
                        om.shard_index,
                        om.shard_count,
                        od.display(),
                        m.shard_index,
                        m.shard_count,
                        d.display()
                    ),
                ));
            }
            at[k] = Some((mi, d.as_path()));
        }
    }
    let mut results = Vec::with_capacity(plan.runs.len());
    let mut missing = Vec::new();
    for (k, r) in plan.runs.iter().enumerate() {
        let got = at[k].and_then(|(_, d)| read_result(&d.join("runs").join(&r.dir_name), &r.toml, plan.run_mode()));
        match got {
            Some(res) => results.push(res),
            None => missing.push(r.dir_name.clone()),
        }
    }
    if !missing.is_empty() {
        let shown: Vec<&str> = missing.iter().take(20).map(String::as_str).collect();
        return Err(SweepError::Incomplete {
            missing: missing.len(),
            total: plan.runs.len(),
            first: shown.join(", "),
        });
    }
    let out = req.out.clone().unwrap_or_else(|| first.clone());
    std::fs::create_dir_all(&out).map_err(io_err(&out))?;
    let summary_md = write_results(&plan, &results, &out)?;
    let failed = results.iter().filter(|r| r.is_err()).count();
    Ok(SweepOutcome {
        name: plan.file.name.clone(),
        out,
        total: plan.runs.len(),
        resumed: plan.runs.len(),
        ran: 0,
        failed,
        wall_s: t0.elapsed().as_secs_f64(),
        summary_md,
        manifest: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_come_from_job_arrays() {
        assert_eq!(Shard::parse("3/10"), Ok(Shard { index: 3, count: 10 }));
        for bad in ["10/10", "1/0", "x/3", "3", "-1/4"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        assert_eq!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "7"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
                ("SLURM_ARRAY_TASK_MIN", "5")
            ])),
            Ok(Shard { index: 2, count: 4 })
        );
        assert_eq!(
            Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "0"), ("SWARM_SHARD_COUNT", "3")])),
            Ok(Shard { index: 0, count: 3 })
        );
        assert!(Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "0")]))
            .unwrap_err()
            .contains("SWARM_SHARD_COUNT"));
        assert!(Shard::from_env(env(&[])).is_err());
        assert!(Shard::from_env(env(&[("SLURM_ARRAY_TASK_ID", "4"), ("SLURM_ARRAY_TASK_COUNT", "4")])).is_err());
        // every run belongs to exactly one shard
        for n in 1..9 {
            for k in 0..30 {
                assert_eq!((0..n).filter(|&i| Shard { index: i, count: n }.owns(k)).count(), 1);
            }
        }
    }
}
