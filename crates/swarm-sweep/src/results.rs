//! A sweep's results: `results.csv` (one row per run), the statistics of each cell with
//! their 95 % intervals ([`crate::stats`]), `cells.csv` (one row per cell) and `summary.md`.

use super::*;

pub(super) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// One CSV line of `fields`, each quoted where it must be.
fn csv_line(fields: &[String]) -> String {
    fields.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(",") + "\n"
}

pub(super) fn end_reason(e: EndReason) -> String {
    // Its snake_case name, as metrics.json writes it.
    match serde_json::to_value(e) {
        Ok(serde_json::Value::String(s)) => s,
        _ => format!("{e:?}"),
    }
}

/// results.csv: one row per run, in grid order then by seed. (`done` is in plan order.)
pub fn results_csv(plan: &Plan, done: &[RunResult]) -> String {
    let params = &plan.file.parameters;
    let mut classes: BTreeSet<String> = LinkClass::ALL.iter().map(|c| c.name().to_string()).collect();
    for m in done.iter().flatten() {
        classes.extend(m.links.keys().cloned());
    }
    let mut head: Vec<String> = vec!["cell".into()];
    head.extend(params.iter().map(|p| p.path.clone()));
    head.extend(
        [
            "seed",
            "status",
            "success",
            "time_to_formation_s",
            "radius_error_max_m",
            "spacing_error_max_deg",
            "heading_error_max_deg",
            "min_separation_m",
            "sent",
            "delivered",
            "dropped",
        ]
        .map(String::from),
    );
    for c in &classes {
        for k in ["sent", "delivered", "dropped"] {
            head.push(format!("{c}.{k}"));
        }
    }
    head.extend(
        [
            "end_reason",
            "sim_time_s",
            "n_ugvs_alive",
            "overlaps",
            "faults_not_applied",
        ]
        .map(String::from),
    );
    let mut out = csv_line(&head);
    for (spec, r) in plan.runs.iter().zip(done) {
        let cell = &plan.cells[spec.cell];
        let mut row: Vec<String> = vec![cell.name.clone()];
        row.extend(params.iter().zip(&cell.values).map(|(p, &k)| show(&p.values[k])));
        row.push(spec.seed.to_string());
        match r {
            Ok(m) => {
                let sum = |f: fn(&swarm_world::radio::LinkStats) -> u64| m.links.values().map(f).sum::<u64>();
                row.extend([
                    "ok".to_string(),
                    m.success.to_string(),
                    m.time_to_formation_s.map(|t| format!("{t}")).unwrap_or_default(),
                    format!("{}", m.radius_error_max_m),
                    format!("{}", m.spacing_error_max_deg),
                    format!("{}", m.heading_error_max_deg),
                    format!("{}", m.min_separation_m),
                    sum(|l| l.sent).to_string(),
                    sum(|l| l.delivered).to_string(),
                    sum(|l| l.dropped).to_string(),
                ]);
                for c in &classes {
                    let l = m.links.get(c).copied().unwrap_or_default();
                    row.extend([l.sent, l.delivered, l.dropped].map(|n| n.to_string()));
                }
                row.extend([
                    end_reason(m.end_reason),
                    format!("{}", m.sim_time_s),
                    m.n_ugvs_alive.to_string(),
                    m.overlaps.to_string(),
                    m.faults_not_applied.to_string(),
                ]);
            }
            Err(_) => {
                row.push("failed".into());
                row.resize(head.len(), String::new());
            }
        }
        out += &csv_line(&row);
    }
    out
}

/// The figures of one grid cell.
#[derive(Debug, Clone, PartialEq)]
pub struct CellStats {
    pub runs: usize,
    pub failed: usize,
    pub successes: usize,
    /// The 95 % interval of the success rate (Clopper–Pearson; None without a completed run).
    pub success_ci: Option<(f64, f64)>,
    /// Median over the successful runs.
    pub median_ttf_s: Option<f64>,
    /// Its 95 % interval (order statistics; None below 6 successful runs).
    pub median_ttf_ci_s: Option<(f64, f64)>,
    /// Runs that ended before one of their faults was due (they ran without it).
    pub faults_missed: usize,
}

impl CellStats {
    /// Successes over runs that completed (failed runs do not count either way).
    pub fn success_rate(&self) -> Option<f64> {
        let n = self.runs - self.failed;
        (n > 0).then(|| self.successes as f64 / n as f64)
    }
}

pub(super) use swarm_profile::median;

pub fn cell_stats(plan: &Plan, done: &[RunResult]) -> Vec<CellStats> {
    (0..plan.cells.len())
        .map(|c| {
            let rs: Vec<&RunResult> = plan
                .runs
                .iter()
                .zip(done)
                .filter(|(s, _)| s.cell == c)
                .map(|(_, r)| r)
                .collect();
            let ok: Vec<&Metrics> = rs.iter().filter_map(|r| r.as_ref().ok()).collect();
            let successes = ok.iter().filter(|m| m.success).count();
            let ttf: Vec<f64> = ok.iter().filter_map(|m| m.time_to_formation_s).collect();
            CellStats {
                runs: rs.len(),
                failed: rs.len() - ok.len(),
                successes,
                success_ci: crate::stats::rate_interval(successes, ok.len()),
                median_ttf_ci_s: crate::stats::median_interval(&ttf),
                median_ttf_s: median(ttf),
                faults_missed: ok.iter().filter(|m| m.faults_not_applied > 0).count(),
            }
        })
        .collect()
}

pub(super) fn rate_text(c: &CellStats) -> String {
    let n = c.runs - c.failed;
    match (c.success_rate(), c.success_ci) {
        (Some(r), Some((lo, hi))) => format!(
            "{}/{n} ({:.0} %, 95 % CI {:.0}–{:.0} %)",
            c.successes,
            r * 100.0,
            lo * 100.0,
            hi * 100.0
        ),
        (Some(r), None) => format!("{}/{n} ({:.0} %)", c.successes, r * 100.0),
        _ => "-".into(),
    }
}

pub(super) fn ttf_text(c: &CellStats) -> String {
    match (c.median_ttf_s, c.median_ttf_ci_s) {
        (Some(t), Some((lo, hi))) => format!("{t:.1} s ({lo:.1}–{hi:.1})"),
        (Some(t), None) => format!("{t:.1} s"),
        (None, _) => "-".into(),
    }
}

/// cells.csv: one row per cell in grid order: its parameters, runs, completed runs,
/// successes, the success rate with its 95 % interval, the median time to formation
/// with its 95 % interval (empty where there is none).
pub fn cells_csv(plan: &Plan, stats: &[CellStats]) -> String {
    let params = &plan.file.parameters;
    let mut head: Vec<String> = params.iter().map(|p| p.path.clone()).collect();
    head.extend(
        [
            "runs",
            "completed",
            "successes",
            "success_rate",
            "success_ci_low",
            "success_ci_high",
            "median_ttf_s",
            "median_ttf_ci_low_s",
            "median_ttf_ci_high_s",
        ]
        .map(String::from),
    );
    let mut out = csv_line(&head);
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    for (cell, c) in plan.cells.iter().zip(stats) {
        let mut row: Vec<String> = params
            .iter()
            .zip(&cell.values)
            .map(|(p, &k)| show(&p.values[k]))
            .collect();
        row.push(c.runs.to_string());
        row.push((c.runs - c.failed).to_string());
        row.push(c.successes.to_string());
        row.push(opt(c.success_rate()));
        row.push(opt(c.success_ci.map(|i| i.0)));
        row.push(opt(c.success_ci.map(|i| i.1)));
        row.push(opt(c.median_ttf_s));
        row.push(opt(c.median_ttf_ci_s.map(|i| i.0)));
        row.push(opt(c.median_ttf_ci_s.map(|i| i.1)));
        out += &csv_line(&row);
    }
    out
}

/// summary.md: success rate and median time to formation per cell.
pub fn summary_md(plan: &Plan, stats: &[CellStats]) -> String {
    let params = &plan.file.parameters;
    let mut s = format!("# Sweep `{}`\n\n", plan.file.name);
    if !plan.file.description.trim().is_empty() {
        s += &format!("{}\n\n", plan.file.description.trim());
    }
    let seeds = if plan.seeds.len() == 1 {
        format!("seed {}", plan.seeds[0])
    } else {
        format!("{} seeds", plan.seeds.len())
    };
    let cells = match plan.cells.len() {
        1 => "1 cell".to_string(),
        n => format!("{n} cells"),
    };
    s += &format!(
        "Scenario `{}`, {cells} × {seeds} = {} runs, {} mode. Success: runs that succeeded \
         out of those that completed, with its exact (Clopper–Pearson) 95 % interval; time to \
         formation: the median over the successful runs, with its distribution-free 95 % \
         interval in brackets (order statistics; none below 6 runs). cells.csv has the same \
         figures per cell.\n\n",
        plan.file.scenario,
        plan.runs.len(),
        plan.mode.name()
    );
    let any_failed = stats.iter().any(|c| c.failed > 0);
    let missed: usize = stats.iter().map(|c| c.faults_missed).sum();
    if missed > 0 {
        s += &format!(
            "**{missed} of {} runs ended before one of their faults was due: they ran without it** \
             (column \"runs without their fault\"; `faults_not_applied` in results.csv).\n\n",
            plan.runs.len()
        );
    }
    let mut head: Vec<String> = params.iter().map(|p| format!("`{}`", p.path)).collect();
    head.extend(["success", "median time to formation"].map(String::from));
    if any_failed {
        head.push("failed runs".into());
    }
    if missed > 0 {
        head.push("runs without their fault".into());
    }
    s += &format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
    for (cell, c) in plan.cells.iter().zip(stats) {
        let mut row: Vec<String> = params
            .iter()
            .zip(&cell.values)
            .map(|(p, &k)| show(&p.values[k]))
            .collect();
        row.push(rate_text(c));
        row.push(ttf_text(c));
        if any_failed {
            row.push(c.failed.to_string());
        }
        if missed > 0 {
            row.push(c.faults_missed.to_string());
        }
        s += &format!("| {} |\n", row.join(" | "));
    }
    if let [p0, p1] = params.as_slice() {
        s += &format!(
            "\nSuccess and median time to formation, `{}` down, `{}` across:\n\n| `{}` \\ `{}` |",
            p0.path,
            p1.path,
            label(&p0.path),
            label(&p1.path)
        );
        for v in &p1.values {
            s += &format!(" {} |", show(v));
        }
        s += &format!("\n|{}\n", "---|".repeat(p1.values.len() + 1));
        for (i, v0) in p0.values.iter().enumerate() {
            s += &format!("| {} |", show(v0));
            for j in 0..p1.values.len() {
                let c = &stats[i * p1.values.len() + j];
                let n = c.runs - c.failed;
                s += &format!(" {}/{n}, {} |", c.successes, ttf_text(c));
            }
            s += "\n";
        }
    }
    s
}
