//! PNG figures (plotters, with the embedded DejaVu font so no system fonts
//! are needed).

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::AnalysisError;
use crate::human;
use crate::listing::ListingPlane;
use crate::saccade::Saccade;
use crate::trajectory::Trajectory;
use crate::Eye;

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A failure shows as a drawing error on the first text.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

const RIGHT: RGBColor = RGBColor(31, 119, 180);
const LEFT: RGBColor = RGBColor(214, 39, 40);
const HUMAN: RGBColor = RGBColor(90, 90, 90);
const TARGET: RGBColor = RGBColor(44, 160, 44);

fn eye_color(eye: Eye) -> RGBColor {
    match eye {
        Eye::Right => RIGHT,
        Eye::Left => LEFT,
    }
}

/// What a layer draws.
enum Kind {
    /// Filled dots, or rings (`true`) that show dots beneath them.
    Points(Vec<(f64, f64)>, bool),
    Line(Vec<(f64, f64)>),
    /// Upper and lower edges at the same x values.
    Band(Vec<(f64, f64)>, Vec<(f64, f64)>),
}

struct Layer {
    label: String,
    color: RGBColor,
    kind: Kind,
}

struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    layers: Vec<Layer>,
    /// The y axis spans at least this much (data units), so numerical
    /// noise about a constant is not blown up to fill the panel.
    min_y_span: f64,
    legend: SeriesLabelPosition,
}

impl Panel {
    fn new(title: String, x_label: String, y_label: String, layers: Vec<Layer>) -> Self {
        Self {
            title,
            x_label,
            y_label,
            layers,
            min_y_span: 0.0,
            legend: SeriesLabelPosition::UpperLeft,
        }
    }
}

/// Tick label text with as many decimals as the axis span needs.
fn tick(v: f64, span: f64) -> String {
    if span < 1e-3 || v.abs() >= 1e5 {
        return format!("{v:.2e}");
    }
    let decimals = (-(span / 5.0).log10()).ceil().clamp(0.0, 6.0) as usize;
    format!("{v:.decimals$}")
}

fn points(l: &Layer) -> Box<dyn Iterator<Item = &(f64, f64)> + '_> {
    match &l.kind {
        Kind::Points(p, _) | Kind::Line(p) => Box::new(p.iter()),
        Kind::Band(u, d) => Box::new(u.iter().chain(d)),
    }
}

fn range(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in p.layers.iter().flat_map(points) {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |a: f64, b: f64| {
        let w = b - a;
        if w > 1e-12 * (a.abs() + b.abs()).max(1e-300) {
            (a - 0.05 * w, b + 0.05 * w)
        } else {
            let h = (0.5 * a.abs()).max(1e-6);
            (a - h, b + h)
        }
    };
    (pad(x0, x1), pad(y0, y1))
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    p: &Panel,
    file: &str,
) -> Result<(), AnalysisError> {
    let err = |e: &dyn std::fmt::Display| AnalysisError::Plot {
        file: file.to_owned(),
        message: e.to_string(),
    };
    let ((x0, x1), (mut y0, mut y1)) = range(p);
    if y1 - y0 < p.min_y_span {
        let c = 0.5 * (y0 + y1);
        y0 = c - 0.5 * p.min_y_span;
        y1 = c + 0.5 * p.min_y_span;
    }
    let (xs, ys) = (x1 - x0, y1 - y0);
    let font = 15;
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", font + 2))
        .margin(10)
        .x_label_area_size(font * 2 + 12)
        .y_label_area_size(font * 4 + 20)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", font))
        .axis_desc_style(("sans-serif", font))
        .light_line_style(WHITE.mix(0.0))
        .x_label_formatter(&|v| tick(*v, xs))
        .y_label_formatter(&|v| tick(*v, ys))
        .draw()
        .map_err(|e| err(&e))?;
    for l in &p.layers {
        let c = l.color;
        match &l.kind {
            Kind::Band(up, down) => {
                let poly: Vec<(f64, f64)> = up.iter().chain(down.iter().rev()).copied().collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18).filled())))
                    .map_err(|e| err(&e))?
                    .label(l.label.clone())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 18, y + 5)], c.mix(0.18).filled())
                    });
            }
            Kind::Line(pts) => {
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                    .map_err(|e| err(&e))?
                    .label(l.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
            }
            Kind::Points(pts, ring) => {
                let (r, style) = if *ring {
                    (5, c.stroke_width(2))
                } else {
                    (3, c.filled())
                };
                chart
                    .draw_series(pts.iter().map(|&q| Circle::new(q, r, style)))
                    .map_err(|e| err(&e))?
                    .label(l.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 9, y), r, style));
            }
        }
    }
    if !p.layers.is_empty() {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", font - 2))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .position(p.legend.clone())
            .draw()
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

/// Panels in a `rows`×`cols` grid (row-major) under a title.
fn grid(
    path: &Path,
    title: &str,
    panels: &[Panel],
    rows: usize,
    cols: usize,
) -> Result<(), AnalysisError> {
    fonts();
    let file = path
        .file_name()
        .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
    let err = |e: &dyn std::fmt::Display| AnalysisError::Plot {
        file: file.clone(),
        message: e.to_string(),
    };
    let size = (cols as u32 * 520, rows as u32 * 380 + 40);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| err(&e))?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_panel(area, p, &file)?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// At most `max` evenly spaced items of `v`.
fn thin<T: Copy>(v: &[T], max: usize) -> Vec<T> {
    let step = v.len().div_ceil(max.max(1)).max(1);
    v.iter().step_by(step).copied().collect()
}

/// Peak velocity and duration against amplitude, with the human band.
pub(crate) fn main_sequence(path: &Path, saccades: &[Saccade]) -> Result<(), AnalysisError> {
    let a_max = saccades
        .iter()
        .map(|s| s.amplitude_deg)
        .fold(30.0f64, f64::max)
        * 1.05;
    let amps: Vec<f64> = (0..=100)
        .map(|i| 0.5 + (a_max - 0.5) * i as f64 / 100.0)
        .collect();
    let curve = |f: &dyn Fn(f64) -> f64| amps.iter().map(|&a| (a, f(a))).collect::<Vec<_>>();
    let human_layers = |mid: &dyn Fn(f64) -> f64, band: &dyn Fn(f64) -> (f64, f64)| {
        vec![
            Layer {
                label: "human ±25 %".into(),
                color: HUMAN,
                kind: Kind::Band(curve(&|a| band(a).1), curve(&|a| band(a).0)),
            },
            Layer {
                label: "human".into(),
                color: HUMAN,
                kind: Kind::Line(curve(mid)),
            },
        ]
    };
    let eye_points = |f: &dyn Fn(&Saccade) -> f64| {
        Eye::BOTH
            .into_iter()
            .map(|eye| Layer {
                label: format!("{eye} eye"),
                color: eye_color(eye),
                kind: Kind::Points(
                    saccades
                        .iter()
                        .filter(|s| s.eye == eye)
                        .map(|s| (s.amplitude_deg, f(s)))
                        .collect(),
                    eye == Eye::Right,
                ),
            })
            .collect::<Vec<_>>()
    };
    let mut v = human_layers(
        &human::peak_velocity_deg_s,
        &human::peak_velocity_band_deg_s,
    );
    v.extend(eye_points(&|s| s.peak_velocity_deg_s));
    let mut d = human_layers(&human::duration_ms, &human::duration_band_ms);
    d.extend(eye_points(&|s| s.duration_ms));
    let mut panels = [
        Panel::new(
            "Peak velocity".into(),
            "amplitude (deg)".into(),
            "peak velocity (deg/s)".into(),
            v,
        ),
        Panel::new(
            "Duration".into(),
            "amplitude (deg)".into(),
            "duration (ms)".into(),
            d,
        ),
    ];
    // The human band fills the upper left.
    for p in &mut panels {
        p.legend = SeriesLabelPosition::LowerRight;
    }
    grid(path, "Main sequence", &panels, 1, 2)
}

/// Torsional component of the rotation vectors against the horizontal and
/// vertical ones, with each fitted plane's trace.
pub(crate) fn listing(
    path: &Path,
    eyes: &[(Eye, Vec<[f64; 3]>, ListingPlane)],
) -> Result<(), AnalysisError> {
    let mut panels = Vec::new();
    for (axis, name) in [(1, "horizontal (about y)"), (2, "vertical (about z)")] {
        let mut layers = Vec::new();
        for (eye, rv, plane) in eyes {
            let pts = thin(rv, 2000);
            let n = rv.len().max(1) as f64;
            let mean = |k: usize| rv.iter().map(|r| r[k]).sum::<f64>() / n;
            let (lo, hi) = rv
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
                    (a.min(r[axis]), b.max(r[axis]))
                });
            layers.push(Layer {
                label: format!("{eye} eye"),
                color: eye_color(*eye),
                kind: Kind::Points(
                    pts.iter().map(|r| (r[axis], r[0])).collect(),
                    *eye == Eye::Right,
                ),
            });
            // The trace at the other component's mean.
            let other = mean(3 - axis);
            let at = |u: f64| {
                if axis == 1 {
                    plane.torsion_at_deg(u, other)
                } else {
                    plane.torsion_at_deg(other, u)
                }
            };
            if let (Some(a), Some(b)) = (at(lo), at(hi)) {
                layers.push(Layer {
                    label: format!("{eye} plane, {:.3}° thick", plane.thickness_deg),
                    color: eye_color(*eye),
                    kind: Kind::Line(vec![(lo, a), (hi, b)]),
                });
            }
        }
        let mut panel = Panel::new(
            format!("Torsion vs {name}"),
            format!("rotation vector, {name} (deg)"),
            "rotation vector, torsional (deg)".into(),
            layers,
        );
        panel.min_y_span = 0.01;
        panels.push(panel);
    }
    grid(path, "Listing's plane", &panels, 1, 2)
}

/// Eye and target horizontal and vertical angles against time, per eye.
pub(crate) fn pursuit(path: &Path, traj: &Trajectory) -> Result<(), AnalysisError> {
    let t = traj.time_s();
    let mut panels = Vec::new();
    for (k, name) in [(0, "horizontal"), (1, "vertical")] {
        for eye in Eye::BOTH {
            let Some((gaze, tgt)) = crate::pursuit::angle_series(traj, eye) else {
                continue;
            };
            let series = |x: &[[f64; 2]]| {
                thin(
                    &t.iter().zip(x).map(|(&t, a)| (t, a[k])).collect::<Vec<_>>(),
                    4000,
                )
            };
            panels.push(Panel::new(
                format!("{eye} eye, {name}"),
                "time (s)".into(),
                format!("{name} angle (deg)"),
                vec![
                    Layer {
                        label: "target".into(),
                        color: TARGET,
                        kind: Kind::Line(series(&tgt)),
                    },
                    Layer {
                        label: format!("{eye} eye"),
                        color: eye_color(eye),
                        kind: Kind::Line(series(&gaze)),
                    },
                ],
            ));
        }
    }
    grid(path, "Pursuit", &panels, 2, 2)
}
