//! A sweep's `plot.svg` and `plot.png`: two panels (success rate, median time to
//! formation) over the first swept parameter, one line per combination of the others,
//! each point with its 95 % interval as an error bar.
//! The sweep (`swarm-sweep`) says what to draw ([`SweepChart`]); this module draws it.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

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

/// One line of a panel: its label, a y (or a gap) per x, and the 95 % interval of each
/// y where it has one (drawn as an error bar; empty: none).
pub struct Series {
    pub label: String,
    pub ys: Vec<Option<f64>>,
    pub bands: Vec<Option<(f64, f64)>>,
}

/// What a sweep's picture shows.
pub struct SweepChart {
    pub title: String,
    /// The x axis's name (the first parameter's path).
    pub x_desc: String,
    /// The x positions: the first parameter's values where they are all numbers, else
    /// 0, 1, 2 … with [`x_names`](Self::x_names) as their labels.
    pub xs: Vec<f64>,
    pub x_names: Vec<String>,
    /// Success rate (%) per x, one series per line.
    pub success: Vec<Series>,
    /// Median time to formation (s) per x, one series per line.
    pub ttf: Vec<Series>,
}

/// Draws a sweep's picture into `svg` and `png`, each whole or not at all.
pub fn draw_sweep(svg: &Path, png: &Path, chart: &SweepChart) -> Result<(), String> {
    // (both backends measure text with the registered font)
    crate::register_font().map_err(|e| e.to_string())?;
    let moved = |e: std::io::Error| format!("cannot move the drawn picture into place: {e}");
    crate::written_whole(
        svg,
        |p| draw(SVGBackend::new(p, (1200, 480)).into_drawing_area(), chart),
        moved,
    )?;
    crate::written_whole(
        png,
        |p| draw(BitMapBackend::new(p, (1200, 480)).into_drawing_area(), chart),
        moved,
    )
}

fn err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, c: &SweepChart) -> Result<(), String> {
    let e = err::<DB::ErrorType>;
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(&c.title, ("sans-serif", 20)).map_err(e)?;
    let (left, right) = root.split_horizontally(600);
    let ttf_max = c
        .ttf
        .iter()
        .flat_map(|s| s.ys.iter().flatten())
        .fold(0.0f64, |a, &b| a.max(b));
    let axis = Axis {
        xs: &c.xs,
        names: &c.x_names,
        desc: &c.x_desc,
    };
    panel(&left, "success rate", "success (%)", (0.0, 105.0), &axis, &c.success)?;
    panel(
        &right,
        "median time to formation (successful runs)",
        "time to formation (s)",
        (0.0, if ttf_max > 0.0 { ttf_max * 1.15 } else { 1.0 }),
        &axis,
        &c.ttf,
    )?;
    root.present().map_err(e)?;
    Ok(())
}

/// The x axis of both panels.
struct Axis<'a> {
    xs: &'a [f64],
    names: &'a [String],
    desc: &'a str,
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    y: (f64, f64),
    axis: &Axis,
    lines: &[Series],
) -> Result<(), String> {
    let (xs, x_names, x_desc) = (axis.xs, axis.names, axis.desc);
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
        // Each figure's interval, as an error bar in the line's colour.
        let bars = xs
            .iter()
            .zip(&s.ys)
            .zip(&s.bands)
            .filter_map(|((x, y), b)| Some((*x, (*y)?, (*b)?)));
        chart
            .draw_series(bars.map(|(x, y, (lo, hi))| {
                ErrorBar::new_vertical(x, lo.min(y), y, hi.max(y), colour.mix(0.6).stroke_width(1), 8)
            }))
            .map_err(e)?;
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
