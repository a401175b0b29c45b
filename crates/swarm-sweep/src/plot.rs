//! What a sweep's picture shows ([`swarm_plot::sweep::SweepChart`], drawn by swarm-plot):
//! the first parameter's values along x, one line per combination of the others.

use super::*;
use swarm_plot::sweep::{Series, SweepChart};

/// Draws the sweep's picture into `svg` and `png`.
pub(super) fn plot(svg: &Path, png: &Path, plan: &Plan, stats: &[CellStats]) -> Result<(), String> {
    swarm_plot::sweep::draw_sweep(svg, png, &chart(plan, stats))
}

/// The sweep's picture, from its plan and its cells' figures.
fn chart(plan: &Plan, stats: &[CellStats]) -> SweepChart {
    let params = &plan.file.parameters;
    // x: the first parameter's values (numbers where they all are, positions otherwise).
    let (xs, x_names, x_desc): (Vec<f64>, Vec<String>, String) = match params.first() {
        Some(p) => {
            let nums: Option<Vec<f64>> = p.values.iter().map(number).collect();
            let names = p.values.iter().map(show).collect();
            match nums {
                Some(n) => (n, Vec::new(), p.path.clone()),
                None => ((0..p.values.len()).map(|i| i as f64).collect(), names, p.path.clone()),
            }
        }
        None => (vec![0.0], vec!["all runs".into()], String::new()),
    };
    let per_line = params.first().map_or(1, |p| p.values.len());
    let n_lines = (stats.len() / per_line.max(1)).max(1);
    // Lines: one per combination of the other parameters (cells are first-parameter-slowest,
    // so line j takes cells j, j + n_lines, …).
    let line_label = |j: usize| -> String {
        if params.len() < 2 {
            return params.first().map(|p| p.path.clone()).unwrap_or_default();
        }
        let cell = &plan.cells[j];
        params
            .iter()
            .zip(&cell.values)
            .skip(1)
            .map(|(p, &k)| format!("{} = {}", label(&p.path), show(&p.values[k])))
            .collect::<Vec<_>>()
            .join(", ")
    };
    type Figure<'a> = &'a dyn Fn(&CellStats) -> (Option<f64>, Option<(f64, f64)>);
    let series = |f: Figure<'_>| -> Vec<Series> {
        (0..n_lines)
            .map(|j| {
                let (ys, bands) = (0..per_line).map(|i| f(&stats[i * n_lines + j])).unzip();
                Series {
                    label: line_label(j),
                    ys,
                    bands,
                }
            })
            .collect()
    };
    let percent = |(lo, hi): (f64, f64)| (lo * 100.0, hi * 100.0);
    let success = series(&|c| (c.success_rate().map(|r| r * 100.0), c.success_ci.map(percent)));
    let ttf = series(&|c| (c.median_ttf_s, c.median_ttf_ci_s));
    SweepChart {
        title: format!("sweep {}", plan.file.name),
        x_desc,
        xs,
        x_names,
        success,
        ttf,
    }
}
