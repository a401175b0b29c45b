//! The pictures of a run, drawn from its recording (`run.mcap`) and its `scenario.toml`,
//! each as PNG and SVG, with DejaVu Sans built in (no system font is needed):
//!
//! - `xy`: the X–Y picture of the UAV and every UGV with start (○) and end (×) markers, T,
//!   the formation circle and the obstacles (thesis Figs. 5.12 and 5.18);
//! - `uav`: the UAV's x, y, z and roll, pitch, yaw against their references (Figs.
//!   5.14–5.15); the references are the built-in UAV controller's, got by replaying the
//!   recorded inputs through it (none for a user's UAV controller);
//! - `formation`: each UGV's distance to its nearest neighbour, and the formation errors,
//!   over time;
//! - `radio`: radio copies sent, delivered and dropped (by reason) per second, with the
//!   faults marked.
//!
//! And [`sweep`]: a sweep's picture (success rate and time to formation per cell).

pub mod sweep;

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use swarm_model::VehicleId;
use swarm_record::schema::{FormationRec, InputRec, RadioStatsRec, StateRec};
use swarm_record::Recording;
use swarm_scenario::Scenario;

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
const SANS: &str = "sans-serif";

/// Why a run could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error(transparent)]
    Record(#[from] swarm_record::RecordError),
    #[error("{}: {message}", path.display())]
    Scenario { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("the built-in font does not load: {0}")]
    Font(String),
    #[error("{0}")]
    NoData(String),
}

/// Registers the built-in font (DejaVu Sans) as plotters' `sans-serif`, once per process:
/// a bitmap backend needs it before it draws any text.
pub fn register_font() -> Result<(), PlotError> {
    static ONCE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        plotters::style::register_font(SANS, FontStyle::Normal, FONT).map_err(|_| "DejaVu Sans".to_string())?;
        plotters::style::register_font(SANS, FontStyle::Bold, FONT).map_err(|_| "DejaVu Sans".to_string())
    })
    .clone()
    .map_err(PlotError::Font)
}

/// The time series a run's pictures are drawn from.
pub struct RunData {
    pub s: Scenario,
    /// Per vehicle (dense index): its sampled true states.
    pub states: Vec<(String, Vec<StateRec>)>,
    pub formation: Vec<FormationRec>,
    /// The radio's counters over time.
    pub radio: Vec<RadioStatsRec>,
    /// (t, vehicle, message) of every warning or error logged (faults, missed deadlines).
    pub faults: Vec<(f64, String, String)>,
    /// (t, position reference) of the UAV, when the built-in controller flew it.
    pub uav_pos_refs: Vec<(f64, [f64; 3])>,
    /// (t, attitude reference) of the UAV: the built-in controller replayed over the
    /// recorded inputs (a `--record` recording; else none).
    pub uav_att_refs: Vec<(f64, [f64; 3])>,
    /// Why the recording ends early, when it is an unfinished one.
    pub truncated: Option<String>,
    /// Per UGV: (t, distance to its nearest UGV, centre to centre) at each sample.
    pub nearest_ugv_m: Vec<Vec<(f64, f64)>>,
}

impl RunData {
    /// Reads `dir/run.mcap` and `dir/scenario.toml`.
    pub fn load(dir: &Path) -> Result<Self, PlotError> {
        let sp = dir.join("scenario.toml");
        let s = swarm_scenario::load(&sp).map_err(|e| PlotError::Scenario {
            path: sp.clone(),
            message: e.to_string(),
        })?;
        let rec = Recording::open_run(dir)?;
        let mut states = Vec::new();
        for i in 0..=s.ugvs.len() as u16 {
            let name = VehicleId::from_index(i).name();
            let st: Vec<StateRec> = rec
                .decode(&format!("/vehicle/{name}/state"))?
                .into_iter()
                .map(|(_, v)| v)
                .collect();
            states.push((name, st));
        }
        if states.iter().all(|(_, s)| s.is_empty()) {
            return Err(PlotError::NoData(format!(
                "{} holds no vehicle state",
                rec.path.display()
            )));
        }
        let formation = rec.decode("/formation")?.into_iter().map(|(_, v)| v).collect();
        let radio = rec.decode("/radio/stats")?.into_iter().map(|(_, v)| v).collect();
        let mut faults = Vec::new();
        for (t, v) in rec.decode::<serde_json::Value>("/log")? {
            let level = v.get("level").and_then(|l| l.as_u64()).unwrap_or(0);
            if level >= 3 {
                let name = v.get("name").and_then(|n| n.as_str()).unwrap_or("").to_string();
                let msg = v.get("message").and_then(|n| n.as_str()).unwrap_or("").to_string();
                faults.push((t, name, msg));
            }
        }
        let t_end = states
            .iter()
            .filter_map(|(_, s)| s.last().map(|r| r.t_s))
            .fold(0.0, f64::max);
        let (uav_pos_refs, uav_att_refs) = uav_references(&rec, &s, t_end)?;
        let truncated = rec.truncated.clone();
        let nearest_ugv_m = nearest_ugv(&states[1..]);
        Ok(Self {
            truncated,
            nearest_ugv_m,
            s,
            states,
            formation,
            radio,
            faults,
            uav_pos_refs,
            uav_att_refs,
        })
    }
}

/// Per UGV, (t, distance to its nearest UGV) at each sample that every UGV has: the
/// least squared distance, then one root. Each sample is swept in order of x (a UGV looks
/// on either side only while the gap in x alone is shorter than its nearest so far: at 255
/// UGVs a few pairs each instead of 65 000 pairs a sample); the same squares, hence the
/// same minimum, as comparing every pair, which a sample with a position that is not
/// finite still does.
fn nearest_ugv(ugvs: &[(String, Vec<StateRec>)]) -> Vec<Vec<(f64, f64)>> {
    let n = ugvs.len();
    let n_samples = ugvs.iter().map(|(_, s)| s.len()).min().unwrap_or(0);
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::with_capacity(n_samples); n];
    if n < 2 {
        return out;
    }
    let d2 = |a: &StateRec, b: &StateRec| {
        let (dx, dy) = (b.pos_m[0] - a.pos_m[0], b.pos_m[1] - a.pos_m[1]);
        dx * dx + dy * dy
    };
    let mut order: Vec<usize> = (0..n).collect();
    let mut best = vec![f64::INFINITY; n];
    for k in 0..n_samples {
        let at = |i: usize| &ugvs[i].1[k];
        if (0..n).all(|i| at(i).pos_m[0].is_finite() && at(i).pos_m[1].is_finite()) {
            order.sort_by(|&a, &b| at(a).pos_m[0].total_cmp(&at(b).pos_m[0]));
            for (r, &i) in order.iter().enumerate() {
                let me = at(i);
                // the nearest so far `b`, walking one side away from `me` in x until the
                // gap in x alone is as long
                let along = |mut b: f64, side: &mut dyn Iterator<Item = &usize>| {
                    for &j in side {
                        let dx = at(j).pos_m[0] - me.pos_m[0];
                        if dx * dx >= b {
                            break;
                        }
                        b = b.min(d2(me, at(j)));
                    }
                    b
                };
                let right = along(f64::INFINITY, &mut order[r + 1..].iter());
                best[i] = along(right, &mut order[..r].iter().rev());
            }
        } else {
            for (i, b) in best.iter_mut().enumerate() {
                *b = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| d2(at(i), at(j)))
                    .reduce(f64::min)
                    .unwrap_or(f64::NAN);
            }
        }
        for (i, o) in out.iter_mut().enumerate() {
            o.push((at(i).t_s, best[i].sqrt()));
        }
    }
    out
}

/// The built-in UAV controller's references: its planned trajectory (from the scenario)
/// and, when the recording holds its inputs, the attitude it asked for at each step
/// (replayed). Both empty for a user's UAV controller.
type Refs = (Vec<(f64, [f64; 3])>, Vec<(f64, [f64; 3])>);

fn uav_references(rec: &Recording, s: &Scenario, t_end: f64) -> Result<Refs, PlotError> {
    if s.controller_for(VehicleId::Uav).is_some() {
        return Ok((Vec::new(), Vec::new()));
    }
    let Ok(mut v) = swarm_controller::Vehicle::build(s, VehicleId::Uav) else {
        return Ok((Vec::new(), Vec::new()));
    };
    let mut pos = Vec::new();
    if let swarm_controller::Vehicle::Uav(a) = &v {
        let n = (t_end * 10.0).ceil() as usize;
        for k in 0..=n {
            let t = k as f64 / 10.0;
            let p = a.trajectory().eval(t).pos;
            pos.push((t, [p.x, p.y, p.z]));
        }
    }
    let inputs: Vec<(f64, InputRec)> = rec.decode("/vehicle/uav-0/input")?;
    let dt = s.time.dt_s();
    let mut att = Vec::with_capacity(inputs.len());
    for (_, r) in &inputs {
        let Ok(input) = r.to_input() else { continue };
        if r.rebuilt {
            if let Ok(n) = swarm_controller::Vehicle::rejoin(s, VehicleId::Uav, input.t_s, Some(input.own)) {
                v = n;
            }
        }
        let _ = v.step(dt, &input);
        if let swarm_controller::Vehicle::Uav(a) = &v {
            let d = a.desired_attitude();
            att.push((input.t_s, [d.x, d.y, d.z]));
        }
    }
    Ok((pos, att))
}

/// What [`plot_run`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Plotted {
    /// The file names written into the run directory.
    pub files: Vec<String>,
    /// Set when the recording was an unfinished one (drawn as far as it goes).
    pub truncated: Option<String>,
}

/// Draws every picture of the run in `dir` into `dir` (`xy.png`, `xy.svg`, …).
pub fn plot_run(dir: &Path) -> Result<Plotted, PlotError> {
    register_font()?;
    let d = RunData::load(dir)?;
    let pictures = [
        ("xy", (900, 820)),
        ("uav", (1400, 820)),
        ("formation", (1200, 820)),
        ("radio", (1200, 560)),
    ];
    // each picture in each format on a thread of its own (they only read the run's data);
    // the first error in this order is the one told
    let results: Vec<Result<String, PlotError>> = std::thread::scope(|scope| {
        let d = &d;
        let handles: Vec<_> = pictures
            .iter()
            .flat_map(|&(name, size)| [(name, size, false), (name, size, true)])
            .map(|(name, size, svg)| {
                scope.spawn(move || {
                    let file = format!("{name}.{}", if svg { "svg" } else { "png" });
                    let path = dir.join(&file);
                    written_whole(
                        &path,
                        |p| {
                            if svg {
                                render(name, d, SVGBackend::new(p, size).into_drawing_area(), p)
                            } else {
                                render(name, d, BitMapBackend::new(p, size).into_drawing_area(), p)
                            }
                        },
                        |e| PlotError::Draw {
                            path: path.clone(),
                            message: format!("cannot move the drawn picture into place: {e}"),
                        },
                    )?;
                    Ok(file)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(PlotError::Draw {
                        path: dir.to_path_buf(),
                        message: "a drawing thread panicked".to_string(),
                    })
                })
            })
            .collect()
    });
    let written = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    Ok(Plotted {
        files: written,
        truncated: d.truncated,
    })
}

/// The name beside `path` that a picture is drawn into before it takes `path`'s name
/// (`.xy.part.png` for `xy.png`: a backend picks the format by the extension).
pub fn part_of(path: &Path) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy()).unwrap_or_default();
    let name = match path.extension() {
        Some(e) => format!(".{stem}.part.{}", e.to_string_lossy()),
        None => format!(".{stem}.part"),
    };
    path.with_file_name(name)
}

/// Writes picture `path` whole or not at all ([`swarm_world::output::replace_whole`]
/// through [`part_of`] `path`): a failed draw leaves no part and the picture of before,
/// one killed on the way a part file, never a picture cut short.
pub fn written_whole<E>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
    moved: impl FnOnce(std::io::Error) -> E,
) -> Result<(), E> {
    swarm_world::output::replace_whole(path, &part_of(path), write, moved)
}

/// Draws picture `name` of `d` on `root` and writes it to `path`.
fn render<DB: DrawingBackend>(
    name: &str,
    d: &RunData,
    root: DrawingArea<DB, Shift>,
    path: &Path,
) -> Result<(), PlotError> {
    draw(name, d, &root).map_err(|message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    })?;
    root.present().map_err(|e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn draw<DB: DrawingBackend>(name: &str, d: &RunData, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    match name {
        "xy" => xy(d, root),
        "uav" => uav(d, root),
        "formation" => formation(d, root),
        _ => radio(d, root),
    }
    .map_err(|e| e.to_string())
}

type R<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// A time series: (t, value) points.
type Series = Vec<(f64, f64)>;

/// One line of a panel: its legend, colour, dashed or not, points.
type PanelLine = (String, RGBColor, bool, Series);

fn vehicle_color(i: usize) -> RGBColor {
    if i == 0 {
        RGBColor(200, 40, 30)
    } else {
        let c = Palette99::pick(i + 1).to_rgba();
        RGBColor(c.0, c.1, c.2)
    }
}

fn range_of(values: impl Iterator<Item = f64>, pad_frac: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    // (a recording is input like any other: figures too large to draw are clipped, never
    // handed to the plotting library as infinities)
    const LIMIT: f64 = 1e12;
    let (lo, hi) = (lo.clamp(-LIMIT, LIMIT), hi.clamp(-LIMIT, LIMIT));
    let span = (hi - lo).max(1e-3);
    (lo - pad_frac * span, hi + pad_frac * span)
}

fn t_end(d: &RunData) -> f64 {
    d.states
        .iter()
        .filter_map(|(_, s)| s.last().map(|r| r.t_s))
        .fold(1.0, f64::max)
}

fn xy<DB: DrawingBackend>(d: &RunData, root: &DrawingArea<DB, Shift>) -> R<DB> {
    let tg = &d.s.target;
    let xs = d
        .states
        .iter()
        .flat_map(|(_, s)| s.iter().map(|r| r.pos_m[0]))
        .chain([tg.x_m - tg.d_t_m, tg.x_m + tg.d_t_m])
        .chain(
            d.s.obstacles
                .iter()
                .flat_map(|o| [o.x_m - o.radius_m, o.x_m + o.radius_m]),
        );
    let ys = d
        .states
        .iter()
        .flat_map(|(_, s)| s.iter().map(|r| r.pos_m[1]))
        .chain([tg.y_m - tg.d_t_m, tg.y_m + tg.d_t_m])
        .chain(
            d.s.obstacles
                .iter()
                .flat_map(|o| [o.y_m - o.radius_m, o.y_m + o.radius_m]),
        );
    let (x0, x1) = range_of(xs, 0.06);
    let (y0, y1) = range_of(ys, 0.06);
    // equal scales on both axes
    let (w, h) = root.dim_in_pixel();
    let (pw, ph) = (w as f64 - 90.0, h as f64 - 110.0);
    let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (x0, x1) = (cx - scale * pw / 2.0, cx + scale * pw / 2.0);
    let (y0, y1) = (cy - scale * ph / 2.0, cy + scale * ph / 2.0);
    let mut c = ChartBuilder::on(root)
        .caption(
            format!("{}: paths in the plane (UAV's ground track, UGVs)", d.s.name),
            (SANS, 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    c.configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((SANS, 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let circle: Vec<(f64, f64)> = (0..=120)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 120.0;
            (tg.x_m + tg.d_t_m * a.cos(), tg.y_m + tg.d_t_m * a.sin())
        })
        .collect();
    c.draw_series(LineSeries::new(circle, GREEN.stroke_width(1)))?
        .label(format!("formation circle, d_T = {} m", tg.d_t_m))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], GREEN));
    for o in &d.s.obstacles {
        let pts: Vec<(f64, f64)> = (0..48)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 48.0;
                (o.x_m + o.radius_m * a.cos(), o.y_m + o.radius_m * a.sin())
            })
            .collect();
        c.draw_series(std::iter::once(Polygon::new(
            pts,
            RGBColor(140, 100, 70).mix(0.7).filled(),
        )))?;
    }
    c.draw_series(std::iter::once(Cross::new((tg.x_m, tg.y_m), 8, GREEN.stroke_width(3))))?
        .label("T")
        .legend(|(x, y)| Cross::new((x + 9, y), 5, GREEN.stroke_width(2)));
    for (i, (name, st)) in d.states.iter().enumerate() {
        let col = vehicle_color(i);
        let pts: Vec<(f64, f64)> = st.iter().map(|r| (r.pos_m[0], r.pos_m[1])).collect();
        c.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
        if let (Some(a), Some(b)) = (pts.first(), pts.last()) {
            c.draw_series(std::iter::once(Circle::new(*a, 5, col.stroke_width(2))))?;
            c.draw_series(std::iter::once(Cross::new(*b, 6, col.stroke_width(3))))?;
        }
    }
    c.configure_series_labels()
        .label_font((SANS, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.draw(&Text::new(
        "○ start   × end",
        (70, root.dim_in_pixel().1 as i32 - 18),
        (SANS, 13).into_font(),
    ))?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn series_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y_desc: &str,
    t1: f64,
    lines: &[PanelLine],
    markers: &[f64],
    from_zero: bool,
) -> R<DB> {
    let (y0, y1) = range_of(
        lines
            .iter()
            .flat_map(|l| l.3.iter().map(|p| p.1))
            .chain(from_zero.then_some(0.0)),
        0.08,
    );
    let y0 = if from_zero { y0.max(0.0) } else { y0 };
    let mut c = ChartBuilder::on(area)
        .caption(title, (SANS, 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..t1, y0..y1)?;
    c.configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .label_style((SANS, 12))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for t in markers {
        c.draw_series(LineSeries::new(
            vec![(*t, y0), (*t, y1)],
            RGBColor(230, 120, 0).stroke_width(1),
        ))?;
    }
    for (label, col, dashed, pts) in lines {
        let col = *col;
        let style = col.stroke_width(if *dashed { 1 } else { 2 });
        if *dashed {
            c.draw_series(DashedLineSeries::new(pts.clone(), 6, 4, style))?
        } else {
            c.draw_series(LineSeries::new(pts.clone(), style))?
        }
        .label(label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
    }
    if !lines.is_empty() {
        c.configure_series_labels()
            .label_font((SANS, 11))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

fn uav<DB: DrawingBackend>(d: &RunData, root: &DrawingArea<DB, Shift>) -> R<DB> {
    let (title, rest) = root.split_vertically(32);
    title.draw(&Text::new(
        format!("{}: UAV position and attitude against their references", d.s.name),
        (12, 6),
        (SANS, 20).into_font(),
    ))?;
    let panels = rest.split_evenly((2, 3));
    let st = &d.states[0].1;
    let t1 = t_end(d);
    let markers: Vec<f64> = d.faults.iter().filter(|f| f.1 == "uav-0").map(|f| f.0).collect();
    let truth = RGBColor(200, 40, 30);
    let refc = RGBColor(30, 30, 30);
    let axes = ["x", "y", "z"];
    for (k, p) in panels.iter().enumerate() {
        let (title, unit, real, reference): (String, &str, Series, Series) = if k < 3 {
            (
                format!("{} (m)", axes[k]),
                "m",
                st.iter().map(|r| (r.t_s, r.pos_m[k])).collect(),
                d.uav_pos_refs.iter().map(|r| (r.0, r.1[k])).collect(),
            )
        } else {
            let names = ["roll φ", "pitch θ", "yaw ψ"];
            let get = |r: &StateRec| match k {
                3 => r.roll_rad,
                4 => r.pitch_rad,
                _ => r.yaw_rad,
            };
            (
                format!("{} (°)", names[k - 3]),
                "°",
                st.iter().map(|r| (r.t_s, get(r).to_degrees())).collect(),
                d.uav_att_refs.iter().map(|r| (r.0, r.1[k - 3].to_degrees())).collect(),
            )
        };
        let mut lines = vec![(format!("{title}, actual"), truth, false, real)];
        if !reference.is_empty() {
            lines.push(("reference".to_string(), refc, true, reference));
        } else if k >= 3 {
            lines.push(("(reference: record with --record)".to_string(), refc, true, Vec::new()));
        }
        series_panel(p, &title, unit, t1, &lines, &markers, false)?;
    }
    Ok(())
}

fn formation<DB: DrawingBackend>(d: &RunData, root: &DrawingArea<DB, Shift>) -> R<DB> {
    let (title, rest) = root.split_vertically(32);
    title.draw(&Text::new(
        format!("{}: UGV spacing and formation errors", d.s.name),
        (12, 6),
        (SANS, 20).into_font(),
    ))?;
    let panels = rest.split_evenly((3, 1));
    let t1 = t_end(d);
    let markers: Vec<f64> = d.faults.iter().map(|f| f.0).collect();
    let mut lines = Vec::new();
    for (i, ((name, _), pts)) in d.states[1..].iter().zip(&d.nearest_ugv_m).enumerate() {
        lines.push((name.clone(), vehicle_color(i + 1), false, pts.clone()));
    }
    let two_r = 2.0 * d.s.ugv.body.radius_m;
    lines.push((
        format!("contact ({two_r:.2} m)"),
        RGBColor(0, 0, 0),
        true,
        vec![(0.0, two_r), (t1, two_r)],
    ));
    series_panel(
        &panels[0],
        "distance to the nearest UGV (centres)",
        "m",
        t1,
        &lines,
        &markers,
        true,
    )?;
    let f = &d.formation;
    let radius_th = d.s.thresholds.radius_frac * d.s.target.d_t_m;
    series_panel(
        &panels[1],
        "radius and hover errors",
        "m",
        t1,
        &[
            (
                "radius error, max over UGVs".into(),
                RGBColor(30, 90, 200),
                false,
                f.iter().map(|r| (r.t_s, r.radius_error_max_m)).collect(),
            ),
            (
                "UAV hover error".into(),
                RGBColor(200, 40, 30),
                false,
                f.iter().map(|r| (r.t_s, r.uav_hover_error_m)).collect(),
            ),
            (
                format!("radius threshold ({:.0} % of d_T)", 100.0 * d.s.thresholds.radius_frac),
                RGBColor(0, 0, 0),
                true,
                vec![(0.0, radius_th), (t1, radius_th)],
            ),
        ],
        &markers,
        true,
    )?;
    series_panel(
        &panels[2],
        "spacing and heading errors",
        "°",
        t1,
        &[
            (
                "spacing error, max".into(),
                RGBColor(30, 150, 60),
                false,
                f.iter().map(|r| (r.t_s, r.spacing_error_max_deg)).collect(),
            ),
            (
                "heading error, max".into(),
                RGBColor(150, 60, 160),
                false,
                f.iter().map(|r| (r.t_s, r.heading_error_max_deg)).collect(),
            ),
        ],
        &markers,
        true,
    )?;
    Ok(())
}

fn radio<DB: DrawingBackend>(d: &RunData, root: &DrawingArea<DB, Shift>) -> R<DB> {
    // per-second rates from the cumulative counters, summed over the link classes
    let total = |r: &RadioStatsRec, f: &dyn Fn(&swarm_world::radio::LinkStats) -> u64| -> f64 {
        r.links.values().map(f).sum::<u64>() as f64
    };
    type Counter = fn(&swarm_world::radio::LinkStats) -> u64;
    let counters: [(&str, Counter, RGBColor); 9] = [
        ("sent (copies)", |l| l.sent, RGBColor(30, 90, 200)),
        ("delivered", |l| l.delivered, RGBColor(30, 150, 60)),
        ("dropped: loss", |l| l.dropped_loss, RGBColor(200, 40, 30)),
        ("dropped: burst", |l| l.dropped_burst, RGBColor(230, 120, 0)),
        ("dropped: range", |l| l.dropped_range, RGBColor(150, 60, 160)),
        ("dropped: partition", |l| l.dropped_partition, RGBColor(120, 80, 40)),
        ("rate limited", |l| l.rate_limited, RGBColor(90, 90, 90)),
        ("duplicated", |l| l.duplicated, RGBColor(0, 160, 170)),
        ("lies (rewritten by the world)", |l| l.lies, RGBColor(220, 0, 140)),
    ];
    let mut lines = Vec::new();
    for (k, (label, f, col)) in counters.iter().enumerate() {
        let pts: Vec<(f64, f64)> = d
            .radio
            .windows(2)
            .map(|w| {
                let dt = (w[1].t_s - w[0].t_s).max(1e-9);
                (w[1].t_s, (total(&w[1], f) - total(&w[0], f)) / dt)
            })
            .collect();
        // the dropped kinds that never happened are left out of the legend
        if k >= 2 && pts.iter().all(|p| p.1 == 0.0) {
            continue;
        }
        lines.push((label.to_string(), *col, false, smooth(&pts, 10)));
    }
    let markers: Vec<f64> = d.faults.iter().map(|f| f.0).collect();
    series_panel(
        root,
        &format!(
            "{}: radio copies per second, over 1 s (orange lines: faults and missed deadlines)",
            d.s.name
        ),
        "copies / s",
        t_end(d),
        &lines,
        &markers,
        true,
    )
}

/// A moving mean over `n` samples (the counters' rates per sample are lumpy: broadcasts
/// come at a few Hz).
fn smooth(pts: &[(f64, f64)], n: usize) -> Vec<(f64, f64)> {
    (0..pts.len())
        .map(|i| {
            let lo = i.saturating_sub(n - 1);
            let w = &pts[lo..=i];
            (pts[i].0, w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn at(t_s: f64, x: f64, y: f64) -> StateRec {
        StateRec {
            t_s,
            pos_m: [x, y, 0.0],
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
            speed_mps: 0.0,
            turn_radps: 0.0,
            phase: None,
            alive: true,
        }
    }

    /// Every pair compared, as the picture did before the sweep.
    fn every_pair(ugvs: &[(String, Vec<StateRec>)]) -> Vec<Vec<(f64, f64)>> {
        let n_samples = ugvs.iter().map(|(_, s)| s.len()).min().unwrap_or(0);
        (0..ugvs.len())
            .map(|i| {
                (0..n_samples)
                    .filter_map(|k| {
                        let me = &ugvs[i].1[k];
                        (0..ugvs.len())
                            .filter(|&j| j != i)
                            .map(|j| {
                                let o = &ugvs[j].1[k];
                                let (dx, dy) = (o.pos_m[0] - me.pos_m[0], o.pos_m[1] - me.pos_m[1]);
                                dx * dx + dy * dy
                            })
                            .reduce(f64::min)
                            .map(|d2| (me.t_s, d2.sqrt()))
                    })
                    .collect()
            })
            .collect()
    }

    fn same(a: &[Vec<(f64, f64)>], b: &[Vec<(f64, f64)>]) -> bool {
        a.len() == b.len()
            && a.iter().zip(b).all(|(p, q)| {
                p.len() == q.len()
                    && p.iter()
                        .zip(q)
                        .all(|(x, y)| x.0.to_bits() == y.0.to_bits() && x.1.to_bits() == y.1.to_bits())
            })
    }

    #[test]
    fn a_picture_is_written_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("swarm-plot-whole-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("xy.png");
        let part = part_of(&path);
        assert_eq!(part, dir.join(".xy.part.png"));
        assert_eq!(part_of(&dir.join("plot")), dir.join(".plot.part"));
        std::fs::write(&path, b"the picture of before").unwrap();
        let moved = |e: std::io::Error| e.to_string();
        // a draw that fails half-way: the picture of before stays, no part is left
        let failed = written_whole(
            &path,
            |p| {
                std::fs::write(p, b"half a pic").unwrap();
                Err("stopped".to_string())
            },
            moved,
        );
        assert_eq!(failed, Err("stopped".to_string()));
        assert_eq!(std::fs::read(&path).unwrap(), b"the picture of before");
        assert!(!part.exists());
        // a whole one takes the name
        written_whole(
            &path,
            |p| std::fs::write(p, b"the new picture").map_err(|e| e.to_string()),
            moved,
        )
        .unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"the new picture");
        assert!(!part.exists());
        // one that cannot take the name says why and leaves no part
        let into_a_dir = dir.join("a-dir.png");
        std::fs::create_dir_all(into_a_dir.join("inside")).unwrap();
        let r = written_whole(
            &into_a_dir,
            |p| std::fs::write(p, b"x").map_err(|e| e.to_string()),
            moved,
        );
        assert!(r.is_err(), "{r:?}");
        assert!(!part_of(&into_a_dir).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_nearest_ugv_swept_in_x_is_that_of_every_pair_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in [0usize, 1, 2, 3, 17, 120, 255] {
            for spread in [0.5, 30.0, 1e4] {
                let ugvs: Vec<(String, Vec<StateRec>)> = (0..n)
                    .map(|i| {
                        let st = (0..6)
                            .map(|k| {
                                // a few on one spot, a few on one x, the rest anywhere
                                let (x, y) = match i % 7 {
                                    0 => (1.0, 2.0),
                                    1 => (-3.0, rng.gen_range(-spread..spread)),
                                    _ => (rng.gen_range(-spread..spread), rng.gen_range(-spread..spread)),
                                };
                                at(k as f64 * 0.5, x, y)
                            })
                            .collect();
                        (format!("ugv-{i}"), st)
                    })
                    .collect();
                let swept = nearest_ugv(&ugvs);
                assert!(same(&swept, &every_pair(&ugvs)), "{n} UGVs over {spread} m");
                assert_eq!(swept.len(), n);
            }
        }
        // a position that is not finite: that sample compares every pair
        let mut ugvs: Vec<(String, Vec<StateRec>)> = (0..5)
            .map(|i| {
                (
                    format!("ugv-{i}"),
                    vec![at(0.0, i as f64, 0.0), at(0.5, i as f64 * 2.0, 1.0)],
                )
            })
            .collect();
        ugvs[2].1[1].pos_m[0] = f64::NAN;
        ugvs[4].1[0].pos_m[1] = f64::INFINITY;
        assert!(same(&nearest_ugv(&ugvs), &every_pair(&ugvs)));
        // UGVs with fewer samples: as many points as the shortest has
        ugvs[3].1.pop();
        let swept = nearest_ugv(&ugvs);
        assert!(swept.iter().all(|p| p.len() == 1));
        assert!(same(&swept, &every_pair(&ugvs)));
    }
}
