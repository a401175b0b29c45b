//! The sweep file: TOML path editing of the scenario tree, the UGV starts of `n_ugvs`,
//! seeds, and the plan of every run (each resolved and validated before the first runs).

use super::*;
use swarm_scenario::layouts::StartLayout;

pub(super) fn show(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Integer(i) => i.to_string(),
        Value::Float(f) => format!("{f}"),
        Value::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

pub(super) fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    }
}

/// A short label of a path: its last segment (with the one before when that is an index).
pub(super) fn label(path: &str) -> String {
    let segs: Vec<&str> = path.split('.').collect();
    match segs.as_slice() {
        [.., a, b] if b.parse::<usize>().is_ok() => format!("{a}.{b}"),
        [.., b] => b.to_string(),
        [] => path.to_string(),
    }
}

pub(super) use swarm_supervisor::rundir::sanitise;

pub(super) fn value_kind(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

/// Sets `v` at the dotted `path` of `root`, creating missing tables.
pub fn set_path(root: &mut toml::Table, path: &str, v: Value) -> Result<(), String> {
    let segs: Vec<&str> = path.split('.').collect();
    if segs.iter().any(|s| s.trim().is_empty()) {
        return Err(format!("`{path}` has an empty segment"));
    }
    let Some((first, rest)) = segs.split_first() else {
        return Err("empty path".into());
    };
    if rest.is_empty() {
        root.insert((*first).to_string(), v);
        return Ok(());
    }
    let child = child_or_table(root, first, first, rest)?;
    set_in(child, rest, first, v)
}

/// The value at `key` of `t`, a new table where there is none (but not where the path goes
/// on with an index: an array the scenario lacks has no entries to set).
pub(super) fn child_or_table<'a>(
    t: &'a mut toml::Table,
    key: &str,
    here: &str,
    rest: &[&str],
) -> Result<&'a mut Value, String> {
    if !t.contains_key(key) {
        if let Some(i) = rest.first().and_then(|s| s.parse::<usize>().ok()) {
            return Err(format!("`{here}` is not in the scenario, so it has no entry {i}"));
        }
    }
    Ok(t.entry(key.to_string())
        .or_insert_with(|| Value::Table(toml::Table::new())))
}

pub(super) fn set_in(node: &mut Value, segs: &[&str], at: &str, v: Value) -> Result<(), String> {
    let Some((head, rest)) = segs.split_first() else {
        *node = v;
        return Ok(());
    };
    let here = format!("{at}.{head}");
    match node {
        Value::Table(t) => {
            if rest.is_empty() {
                t.insert((*head).to_string(), v);
                return Ok(());
            }
            let child = child_or_table(t, head, &here, rest)?;
            set_in(child, rest, &here, v)
        }
        Value::Array(a) => {
            let n = a.len();
            let i: usize = head
                .parse()
                .map_err(|_| format!("`{at}` is an array: `{head}` must be an index (0..{n})"))?;
            let Some(slot) = a.get_mut(i) else {
                return Err(format!("index {i} is out of range: `{at}` has {n} entries"));
            };
            set_in(slot, rest, &here, v)
        }
        other => Err(format!(
            "`{at}` is {} in the scenario, not a table: cannot set `{here}`",
            value_kind(other)
        )),
    }
}

pub(super) fn get_path<'a>(root: &'a toml::Table, path: &str) -> Option<&'a Value> {
    let mut segs = path.split('.');
    let mut node = root.get(segs.next()?)?;
    for s in segs {
        node = match node {
            Value::Table(t) => t.get(s)?,
            Value::Array(a) => a.get(s.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(node)
}

/// What the special paths of a run ask for: the UGV count, their layout and the number
/// of generated obstacles (see the module docs).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Generate {
    pub n: Option<usize>,
    pub layout: Option<StartLayout>,
    pub obstacles: Option<usize>,
}

/// Replaces the UGV starts (and, when asked, the obstacles) with
/// [`swarm_scenario::layouts::generated`]'s (see the module docs).
pub(super) fn place_ugvs(tree: &mut toml::Table, g: Generate, seed: u64, keep_d_t: bool) -> Result<(), String> {
    let model: ModelKind = tree
        .get("model")
        .cloned()
        .ok_or_else(|| "the scenario has no `model`".to_string())?
        .try_into()
        .map_err(|e: toml::de::Error| format!("model: {}", e.message()))?;
    let n = match g.n {
        Some(n) => n,
        None => match tree.get("ugvs") {
            Some(Value::Array(a)) => a.len(),
            _ => return Err("the scenario has no `ugvs` to count: sweep `n_ugvs` too".into()),
        },
    };
    let r = swarm_scenario::layouts::generated(
        model,
        n,
        g.layout.unwrap_or(StartLayout::Clustered),
        g.obstacles.unwrap_or(0),
        seed,
    )?;
    let coord = |k: &str| get_path(tree, k).and_then(number).unwrap_or(0.0);
    let (tx, ty) = (coord("target.x_m"), coord("target.y_m"));
    let z = get_path(tree, "uav.start_m.2")
        .and_then(number)
        .unwrap_or(r.uav.start_m[2]);
    let ugvs: Vec<Value> = r
        .ugvs
        .iter()
        .map(|u| {
            let mut t = toml::Table::new();
            t.insert("x_m".into(), Value::Float(u.x_m + tx));
            t.insert("y_m".into(), Value::Float(u.y_m + ty));
            t.insert("heading_deg".into(), Value::Float(u.heading_deg));
            Value::Table(t)
        })
        .collect();
    tree.insert("ugvs".into(), Value::Array(ugvs));
    // the scenario's own description would speak of its own UGVs
    let layout = g.layout.unwrap_or(StartLayout::Clustered).name();
    let description = match g.obstacles {
        Some(k) => format!("generated by the sweep: {n} UGVs, {layout} starts, {k} seeded obstacles"),
        None => format!("generated by the sweep: {n} UGVs, {layout} starts, the scenario's obstacles"),
    };
    tree.insert("description".into(), Value::String(description));
    if g.obstacles.is_some() {
        let obstacles: Vec<Value> = r
            .obstacles
            .iter()
            .map(|o| {
                let mut t = toml::Table::new();
                t.insert("x_m".into(), Value::Float(o.x_m + tx));
                t.insert("y_m".into(), Value::Float(o.y_m + ty));
                t.insert("radius_m".into(), Value::Float(o.radius_m));
                Value::Table(t)
            })
            .collect();
        tree.insert("obstacles".into(), Value::Array(obstacles));
    }
    let start = Value::Array(vec![
        Value::Float(r.uav.start_m[0] + tx),
        Value::Float(r.uav.start_m[1] + ty),
        Value::Float(z),
    ]);
    set_path(tree, "uav.start_m", start)?;
    if !keep_d_t {
        set_path(tree, "target.d_t_m", Value::Float(r.target.d_t_m))?;
    }
    Ok(())
}

/// The scenario of one run: `base` with `assignment` (parameter index → value) applied.
pub(super) fn resolve(
    base: &toml::Table,
    params: &[Parameter],
    assignment: &[(usize, &Value)],
    seed: u64,
    origin: &str,
) -> Result<Scenario, String> {
    let mut tree = base.clone();
    let mut g = Generate::default();
    let mut generate = false;
    for &(p, v) in assignment {
        let path = params[p].path.as_str();
        match path {
            N_UGVS => {
                generate = true;
                g.n = Some(
                    v.as_integer()
                        .and_then(|n| usize::try_from(n).ok())
                        .filter(|n| (1..=1024).contains(n))
                        .ok_or_else(|| format!("n_ugvs must be an integer in 1..=1024, got {v}"))?,
                );
            }
            STARTS => {
                generate = true;
                g.layout = Some(v.as_str().and_then(StartLayout::parse).ok_or_else(|| {
                    format!("starts must be \"random\", \"clustered\", \"line\" or \"ring\", got {v}")
                })?);
            }
            OBSTACLES => {
                generate = true;
                g.obstacles = Some(
                    v.as_integer()
                        .and_then(|n| usize::try_from(n).ok())
                        .filter(|&n| n <= swarm_scenario::layouts::MAX_OBSTACLES)
                        .ok_or_else(|| {
                            format!(
                                "obstacles must be an integer in 0..={}, got {v}",
                                swarm_scenario::layouts::MAX_OBSTACLES
                            )
                        })?,
                );
            }
            _ => set_path(&mut tree, path, v.clone())?,
        }
    }
    if generate {
        let keep_d_t = params.iter().any(|p| p.path == "target.d_t_m");
        place_ugvs(&mut tree, g, seed, keep_d_t)?;
    }
    let mut s: Scenario = Value::Table(tree)
        .try_into()
        .map_err(|e: toml::de::Error| format!("{origin}: {}", e.message().trim_end()))?;
    s.seed = seed;
    s.validate(origin).map_err(|e| e.to_string())?;
    Ok(s)
}

pub(super) fn seeds_of(v: &Value) -> Result<Vec<u64>, String> {
    let bad = |m: String| Err(format!("field `seeds`: {m}"));
    match v {
        Value::Integer(n) if (1..=100_000).contains(n) => Ok((1..=*n as u64).collect()),
        Value::Integer(n) => bad(format!("a count must be 1..=100000, got {n}")),
        Value::Array(a) if a.is_empty() => bad("needs at least one seed".into()),
        Value::Array(a) => {
            let mut out = Vec::with_capacity(a.len());
            for (i, x) in a.iter().enumerate() {
                let Some(s) = x.as_integer().and_then(|s| u64::try_from(s).ok()) else {
                    return bad(format!("seeds[{i}] must be an integer ≥ 0, got {x}"));
                };
                if let Some(j) = out.iter().position(|&o| o == s) {
                    return bad(format!("seeds[{i}] repeats seeds[{j}] ({s})"));
                }
                out.push(s);
            }
            Ok(out)
        }
        other => bad(format!("must be a list of seeds or a count, got {}", value_kind(other))),
    }
}

/// The most runs a sweep may have (every one is resolved and validated up front).
pub const MAX_RUNS: usize = 100_000;

/// Reads and checks a sweep file and resolves every run (nothing runs yet).
pub fn plan(sweep_path: &Path) -> Result<Plan, SweepError> {
    let at = sweep_path.display().to_string();
    let invalid = |message: String| SweepError::Invalid {
        at: at.clone(),
        message,
    };
    let text = swarm_scenario::read_text(sweep_path, swarm_scenario::MAX_FILE_BYTES).map_err(|e| {
        invalid(match e {
            swarm_scenario::ReadError::Io(e) => format!("cannot read: {e}"),
            swarm_scenario::ReadError::Not(why) => format!("cannot read: {why}"),
        })
    })?;
    let file: SweepFile = toml::from_str(&text).map_err(|e| invalid(e.to_string().trim_end().to_string()))?;
    if file.name.trim().is_empty() {
        return Err(invalid("field `name`: must not be empty".to_string()));
    }
    let seeds = seeds_of(&file.seeds).map_err(invalid)?;
    if file.in_process && file.mode != Mode::Lockstep {
        return Err(invalid(
            "field `in_process`: only lockstep runs can run in-process (the realtime mode needs a process per vehicle)"
                .to_string(),
        ));
    }
    let scenario_path = sweep_path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&file.scenario);
    let (base, origin) = base_scenario(&scenario_path, &at).map_err(invalid)?;
    let params = &file.parameters;
    // Each parameter on its own: the path, the values, then the scenario with that value.
    for i in 0..params.len() {
        check_parameter(&base, params, i, seeds[0], &origin).map_err(invalid)?;
    }
    let cells = grid(params, seeds.len(), &at).map_err(invalid)?;
    let runs = resolve_runs(&base, params, &cells, &seeds, &origin, file.in_process).map_err(invalid)?;
    let mode = file.mode;
    Ok(Plan {
        file,
        sweep_path: sweep_path.to_path_buf(),
        sweep_text: text,
        mode,
        seeds,
        cells,
        runs,
    })
}

/// The sweep's scenario file, checked as a scenario (located errors) and as the TOML
/// tree the parameters are set in; and its name for messages.
fn base_scenario(scenario_path: &Path, at: &str) -> Result<(toml::Table, String), String> {
    swarm_scenario::load(scenario_path).map_err(|e| format!("field `scenario`: {e}"))?;
    let origin = scenario_path.display().to_string();
    let scenario_text = swarm_scenario::read_text(scenario_path, swarm_scenario::MAX_FILE_BYTES).map_err(|e| {
        let why = match e {
            swarm_scenario::ReadError::Io(e) => e.to_string(),
            swarm_scenario::ReadError::Not(why) => why,
        };
        format!("field `scenario`: {origin}: {why}")
    })?;
    let base: toml::Table = toml::from_str(&scenario_text)
        .map_err(|e| format!("{at}: field `scenario`: {origin}: {}", e.to_string().trim_end()))?;
    Ok((base, origin))
}

/// Checks parameter `i` on its own: its path, its values, and the scenario with each of
/// its values.
fn check_parameter(base: &toml::Table, params: &[Parameter], i: usize, seed: u64, origin: &str) -> Result<(), String> {
    let p = &params[i];
    let field = format!("parameters[{i}] (path `{}`)", p.path);
    if p.path.trim().is_empty() || p.path.split('.').any(|s| s.trim().is_empty()) {
        return Err(format!("{field}: the path must be dotted keys, none empty"));
    }
    if p.path == "seed" {
        return Err(format!("{field}: sweep seeds with the `seeds` field"));
    }
    if let Some(j) = params[..i].iter().position(|q| q.path == p.path) {
        return Err(format!("{field}: the same path as parameters[{j}]"));
    }
    let generating = [N_UGVS, STARTS, OBSTACLES].contains(&p.path.as_str());
    if generating && params.iter().any(|q| q.path == "ugvs" || q.path.starts_with("ugvs.")) {
        return Err(format!(
            "{field}: cannot be combined with a parameter under `ugvs` ({} regenerates them)",
            p.path
        ));
    }
    if p.path == OBSTACLES && params.iter().any(|q| q.path.starts_with("obstacles.")) {
        return Err(format!(
            "{field}: cannot be combined with a parameter under `obstacles.` (it generates them)"
        ));
    }
    if p.values.is_empty() {
        return Err(format!("{field}: `values` needs at least one value"));
    }
    for (k, v) in p.values.iter().enumerate() {
        if let Some(j) = p.values[..k].iter().position(|w| w == v) {
            return Err(format!("{field}: values[{k}] repeats values[{j}] ({v})"));
        }
        if p.path == "model" && !matches!(v.as_str(), Some("kinematic" | "dynamic")) {
            return Err(format!(
                "{field}: values[{k}] = {v}: must be \"kinematic\" or \"dynamic\""
            ));
        }
        resolve(base, params, &[(i, v)], seed, origin).map_err(|m| format!("{field}: value {v}: {m}"))?;
    }
    Ok(())
}

/// The grid's cells: every combination of the parameters' values, the first parameter
/// varying slowest, each named after its index and values.
fn grid(params: &[Parameter], n_seeds: usize, at: &str) -> Result<Vec<Cell>, String> {
    let n_cells = params
        .iter()
        .try_fold(1usize, |n, p| n.checked_mul(p.values.len()))
        .filter(|n| n.checked_mul(n_seeds).is_some_and(|r| r <= MAX_RUNS))
        .ok_or_else(|| {
            format!(
                "{at}: the grid of {} parameter values × {n_seeds} seeds is more than the {MAX_RUNS} runs a sweep may have",
                params.iter().map(|p| p.values.len().to_string()).collect::<Vec<_>>().join(" × "),
            )
        })?;
    let width = n_cells.saturating_sub(1).to_string().len().max(2);
    let mut cells = Vec::with_capacity(n_cells);
    for c in 0..n_cells {
        let mut rem = c;
        let mut values = vec![0; params.len()];
        for (i, p) in params.iter().enumerate().rev() {
            values[i] = rem % p.values.len();
            rem /= p.values.len();
        }
        let mut name = format!("{c:0width$}");
        for (p, &k) in params.iter().zip(&values) {
            let _ = write!(
                name,
                "_{}={}",
                sanitise(&label(&p.path), 24),
                sanitise(&show(&p.values[k]), 24)
            );
        }
        cells.push(Cell { values, name });
    }
    Ok(cells)
}

/// Every run of the grid: each cell with each seed, its scenario resolved and checked.
fn resolve_runs(
    base: &toml::Table,
    params: &[Parameter],
    cells: &[Cell],
    seeds: &[u64],
    origin: &str,
    in_process: bool,
) -> Result<Vec<RunSpec>, String> {
    let mut runs = Vec::with_capacity(cells.len() * seeds.len());
    for (ci, cell) in cells.iter().enumerate() {
        let assignment: Vec<(usize, &Value)> = cell
            .values
            .iter()
            .enumerate()
            .map(|(i, &k)| (i, &params[i].values[k]))
            .collect();
        for &seed in seeds {
            let dir_name = format!("{}-s{seed}", cell.name);
            let s = resolve(base, params, &assignment, seed, origin).map_err(|m| {
                let what: Vec<String> = assignment
                    .iter()
                    .map(|(i, v)| format!("{} = {}", params[*i].path, show(v)))
                    .collect();
                format!("run {dir_name} ({}): {m}", what.join(", "))
            })?;
            if in_process {
                if let Some(key) = s.controllers.keys().next() {
                    return Err(format!(
                        "field `in_process`: run {dir_name} names a user controller (controllers.{key}), which runs only as a process of its own"
                    ));
                }
            }
            let toml = s.to_toml();
            runs.push(RunSpec {
                cell: ci,
                seed,
                dir_name,
                scenario: s,
                toml,
            });
        }
    }
    Ok(runs)
}
