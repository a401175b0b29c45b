//! A sweep's `plot.svg` and `plot.png`: success rate and time to formation per cell (the
//! PNG with the font swarm-plot builds in).

use super::*;

const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One line of a panel: its label and a y (or a gap) per value of the first parameter.
pub(super) struct Series {
    label: String,
    ys: Vec<Option<f64>>,
}

/// Draws the sweep's picture into `svg` and `png`.
pub(super) fn plot(svg: &Path, png: &Path, plan: &Plan, stats: &[CellStats]) -> Result<(), String> {
    // (both backends measure text with the registered font)
    swarm_plot::register_font().map_err(|e| e.to_string())?;
    // each whole or not at all (drawn beside, then renamed)
    let moved = |e: std::io::Error| format!("cannot move the drawn picture into place: {e}");
    swarm_plot::written_whole(
        svg,
        |p| draw(SVGBackend::new(p, (1200, 480)).into_drawing_area(), plan, stats),
        moved,
    )?;
    swarm_plot::written_whole(
        png,
        |p| draw(BitMapBackend::new(p, (1200, 480)).into_drawing_area(), plan, stats),
        moved,
    )
}

fn err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, plan: &Plan, stats: &[CellStats]) -> Result<(), String> {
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
    let series = |f: &dyn Fn(&CellStats) -> Option<f64>| -> Vec<Series> {
        (0..n_lines)
            .map(|j| Series {
                label: line_label(j),
                ys: (0..per_line).map(|i| f(&stats[i * n_lines + j])).collect(),
            })
            .collect()
    };
    let success = series(&|c| c.success_rate().map(|r| r * 100.0));
    let ttf = series(&|c| c.median_ttf_s);
    let e = err::<DB::ErrorType>;
    root.fill(&WHITE).map_err(e)?;
    let root = root
        .titled(&format!("sweep {}", plan.file.name), ("sans-serif", 20))
        .map_err(e)?;
    let (left, right) = root.split_horizontally(600);
    let ttf_max = ttf
        .iter()
        .flat_map(|s| s.ys.iter().flatten())
        .fold(0.0f64, |a, &b| a.max(b));
    panel(
        &left,
        "success rate",
        "success (%)",
        (0.0, 105.0),
        &xs,
        &x_names,
        &x_desc,
        &success,
    )?;
    panel(
        &right,
        "median time to formation (successful runs)",
        "time to formation (s)",
        (0.0, if ttf_max > 0.0 { ttf_max * 1.15 } else { 1.0 }),
        &xs,
        &x_names,
        &x_desc,
        &ttf,
    )?;
    root.present().map_err(e)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(super) fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    y: (f64, f64),
    xs: &[f64],
    x_names: &[String],
    x_desc: &str,
    lines: &[Series],
) -> Result<(), String> {
    let e = err::<DB::ErrorType>;
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = if hi > lo { (hi - lo) * 0.06 } else { 0.5 };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((lo - pad)..(hi + pad), y.0..y.1)
        .map_err(e)?;
    let name_of = |x: &f64| -> String {
        if x_names.is_empty() {
            return format!("{}", (x * 1e6).round() / 1e6);
        }
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < x_names.len() {
            x_names[i as usize].clone()
        } else {
            String::new()
        }
    };
    let mut mesh = chart.configure_mesh();
    let y_fmt = |y: &f64| format!("{y:.0}");
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&name_of)
        .y_label_formatter(&y_fmt)
        .light_line_style(RGBColor(238, 238, 238));
    if !x_names.is_empty() {
        mesh.x_labels(x_names.len() * 2 + 1);
    }
    mesh.draw().map_err(e)?;
    for (j, s) in lines.iter().enumerate() {
        let colour = COLOURS[j % COLOURS.len()];
        let style = colour.stroke_width(2);
        // The legend entry.
        chart
            .draw_series(LineSeries::new(std::iter::empty::<(f64, f64)>(), style))
            .map_err(e)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        // Lines with gaps where a cell has no figure.
        let mut segment: Vec<(f64, f64)> = Vec::new();
        for (x, v) in xs.iter().zip(&s.ys) {
            match v {
                Some(v) => segment.push((*x, *v)),
                None if !segment.is_empty() => {
                    chart
                        .draw_series(LineSeries::new(std::mem::take(&mut segment), style))
                        .map_err(e)?;
                }
                None => {}
            }
        }
        if !segment.is_empty() {
            chart.draw_series(LineSeries::new(segment, style)).map_err(e)?;
        }
        let points = xs.iter().zip(&s.ys).filter_map(|(x, v)| v.map(|v| (*x, v)));
        chart
            .draw_series(PointSeries::of_element(points, 4, colour.filled(), &|c, s, st| {
                Circle::new(c, s, st)
            }))
            .map_err(e)?;
    }
    if lines.len() > 1 || lines.first().is_some_and(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}
