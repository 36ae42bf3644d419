//! PNG figures of the evaluation (plotters, with an embedded DejaVu font so
//! no system fonts are needed).

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// A curve with an optional ±std band.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// x values.
    pub x: Vec<f64>,
    /// Mean (or the value).
    pub y: Vec<f64>,
    /// Standard deviation, drawn as a band.
    pub std: Option<Vec<f64>>,
}

impl Series {
    /// A plain curve.
    pub fn line(label: &str, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            std: None,
        }
    }

    /// A curve with a ±std band.
    pub fn band(label: &str, x: Vec<f64>, y: Vec<f64>, std: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            std: Some(std),
        }
    }
}

/// A panel: title, axis labels, curves.
pub struct Panel {
    /// Title.
    pub title: String,
    /// x-axis label with unit.
    pub x_label: String,
    /// y-axis label with unit.
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
    /// Fixed y range, or fitted to the data.
    pub y_range: Option<(f64, f64)>,
}

/// Registers the embedded font as plotters' "sans-serif" (once).
pub fn register_fonts() {
    fonts();
}

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

const PALETTE: [RGBColor; 12] = [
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
    RGBColor(0, 0, 0),
    RGBColor(100, 100, 255),
];

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing a figure: {e:?}")
}

fn range(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &p.series {
        for (i, (&x, &y)) in s.x.iter().zip(&s.y).enumerate() {
            let sd = s
                .std
                .as_ref()
                .and_then(|v| v.get(i))
                .copied()
                .unwrap_or(0.0);
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y - sd);
                y1 = y1.max(y + sd);
            }
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if let Some(r) = p.y_range {
        return ((x0, x1), r);
    }
    let pad = 0.05 * (y1 - y0).max(1e-9);
    ((x0, x1), (y0 - pad, y1 + pad))
}

fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, p: &Panel, font: u32) -> Result<()> {
    let ((x0, x1), (y0, y1)) = range(p);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", font + 2))
        .margin(8)
        .x_label_area_size(font * 2 + 10)
        .y_label_area_size(font * 4 + 24)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", font))
        .axis_desc_style(("sans-serif", font))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    for (k, s) in p.series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        if let Some(sd) = &s.std {
            let mut poly: Vec<(f64, f64)> =
                s.x.iter()
                    .zip(&s.y)
                    .zip(sd)
                    .map(|((&x, &y), &d)| (x, y + d))
                    .collect();
            poly.extend(
                s.x.iter()
                    .zip(&s.y)
                    .zip(sd)
                    .rev()
                    .map(|((&x, &y), &d)| (x, y - d)),
            );
            chart
                .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18).filled())))
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(
                s.x.iter().copied().zip(s.y.iter().copied()),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    if p.series.len() > 1 || p.series.first().is_some_and(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", font))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// One panel in a `w`×`h` PNG.
pub fn single(path: &Path, p: &Panel, size: (u32, u32)) -> Result<()> {
    fonts();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    draw_panel(&root, p, 16)?;
    root.present().map_err(err)?;
    Ok(())
}

/// A grid of panels (`rows`×`cols`, row-major) under a title.
pub fn grid(path: &Path, title: &str, panels: &[Panel], rows: usize, cols: usize) -> Result<()> {
    fonts();
    let root =
        BitMapBackend::new(path, (cols as u32 * 420, rows as u32 * 300 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 24)).map_err(err)?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_panel(area, p, 13)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// One heat map: values on a regular grid, `values[row][col]` at
/// (`x[col]`, `y[row]`).
pub struct HeatMap {
    /// Title.
    pub title: String,
    /// Cell centres along x.
    pub x: Vec<f64>,
    /// Cell centres along y.
    pub y: Vec<f64>,
    /// Values, one row per y.
    pub values: Vec<Vec<f64>>,
}

/// A perceptually ordered colour for t ∈ [0, 1] (dark blue → yellow, after
/// the viridis map's end points and midpoint).
fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (68.0, 1.0, 84.0),
        (33.0, 145.0, 140.0),
        (253.0, 231.0, 37.0),
    ];
    let (a, b, f) = if t < 0.5 {
        (stops[0], stops[1], t / 0.5)
    } else {
        (stops[1], stops[2], (t - 0.5) / 0.5)
    };
    let mix = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Heat maps on a shared colour scale [`lo`, `hi`] in a `rows × cols`
/// grid, with axis labels and a colour bar of `unit`.
#[allow(clippy::too_many_arguments)]
pub fn heat_maps(
    path: &Path,
    title: &str,
    maps: &[HeatMap],
    rows: usize,
    cols: usize,
    (x_label, y_label): (&str, &str),
    (lo, hi): (f64, f64),
    unit: &str,
) -> Result<()> {
    fonts();
    let root = BitMapBackend::new(path, (cols as u32 * 330 + 120, rows as u32 * 280 + 50))
        .into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (top, rest) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22)).map_err(err)?;
    let (body, bar) = rest.split_horizontally(cols as u32 * 330);
    let span = (hi - lo).max(1e-12);
    for (area, m) in body.split_evenly((rows, cols)).iter().zip(maps) {
        let half = |v: &[f64]| {
            if v.len() > 1 {
                0.5 * (v[1] - v[0])
            } else {
                0.5
            }
        };
        let (hx, hy) = (half(&m.x), half(&m.y));
        let (x0, x1) = (m.x[0] - hx, m.x[m.x.len() - 1] + hx);
        let (y0, y1) = (m.y[0] - hy, m.y[m.y.len() - 1] + hy);
        let mut chart = ChartBuilder::on(area)
            .caption(&m.title, ("sans-serif", 16))
            .margin(6)
            .x_label_area_size(34)
            .y_label_area_size(44)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_labels(5)
            .y_labels(5)
            .draw()
            .map_err(err)?;
        chart
            .draw_series(m.y.iter().enumerate().flat_map(|(r, &y)| {
                m.x.iter().enumerate().map(move |(c, &x)| {
                    let v = m.values[r][c];
                    Rectangle::new(
                        [(x - hx, y - hy), (x + hx, y + hy)],
                        ramp((v - lo) / span).filled(),
                    )
                })
            }))
            .map_err(err)?;
    }
    // Colour bar.
    let mut chart = ChartBuilder::on(&bar)
        .margin(10)
        .margin_top(30)
        .y_label_area_size(60)
        .caption(unit, ("sans-serif", 14))
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.2}"))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    let n = 100;
    chart
        .draw_series((0..n).map(|k| {
            let (a, b) = (
                lo + span * k as f64 / n as f64,
                lo + span * (k + 1) as f64 / n as f64,
            );
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ramp((k as f64 + 0.5) / n as f64).filled(),
            )
        }))
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}
