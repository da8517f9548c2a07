//! The trade-off figure of `muv sweep`: mean transmission savings against mean formation
//! error, one dot per grid point, joined into curves along the last grid axis.
//!
//! The sweep hands over plain numbers ([`TradeoffPoint`]), so this layer knows nothing of a
//! sweep. A diverged point, or one without both means, is counted and said on the figure, never
//! drawn (a run cut short would rank as saving nearly every transmission).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::style::PALETTE;
use crate::plot::{DResult, FAMILY, PlotError, init_font};

/// Size of the trade-off figure, pixels (PNG) and user units (SVG).
const FIGURE_SIZE: (u32, u32) = (1400, 1000);

/// One grid point as the figure needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffPoint {
    /// Index of the point in grid order (its label when the grid has no axis).
    pub index: usize,
    /// The point's value of every grid axis, as text, in axis order.
    pub values: Vec<String>,
    /// Mean transmission savings over the followers, %.
    pub savings_pct: Option<f64>,
    /// Mean over the followers of the RMS ‖η̃_i‖ after 20 s (m and rad mixed, as η̃ is).
    pub rms: Option<f64>,
    /// The point's run diverged: it is not drawn.
    pub diverged: bool,
}

pub(super) fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// A drawn point: x = mean savings %, y = mean RMS error, and its label.
type Dot = (f64, f64, String);

/// The figure's content: points grouped into curves along the last grid axis.
struct Figure {
    title: String,
    /// Per curve: its legend (the other axes' values; empty with one axis) and its points
    /// (x = mean savings %, y = mean RMS error, label = the last axis's value).
    curves: Vec<(String, Vec<Dot>)>,
    /// Points without both numbers (e.g. runs of at most 20 s), not drawn.
    missing: usize,
    /// Points that diverged, not drawn (never ranked).
    diverged: usize,
}

/// Short names of the keys: the last dotted segment, unless two axes share it.
pub(super) fn short_keys(keys: &[String]) -> Vec<String> {
    let last: Vec<&str> = keys.iter().map(|k| k.rsplit('.').next().unwrap_or(k)).collect();
    keys.iter()
        .zip(&last)
        .map(|(k, l)| if last.iter().filter(|m| *m == l).count() > 1 { k.clone() } else { l.to_string() })
        .collect()
}

fn figure(title: &str, keys: &[String], points: &[TradeoffPoint]) -> Figure {
    let names = short_keys(keys);
    let label = |p: &TradeoffPoint, range: std::ops::Range<usize>| -> String {
        p.values[range.clone()]
            .iter()
            .zip(&names[range])
            .map(|(v, k)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let axes = keys.len();
    let mut curves: Vec<(String, Vec<Dot>)> = Vec::new();
    let mut missing = 0;
    let mut diverged = 0;
    for p in points {
        if p.diverged {
            diverged += 1;
            continue;
        }
        let group = if axes > 1 { label(p, 0..axes - 1) } else { String::new() };
        let text = if axes > 0 { label(p, axes - 1..axes) } else { format!("point {}", p.index) };
        let (Some(x), Some(y)) = (p.savings_pct, p.rms) else {
            missing += 1;
            continue;
        };
        if !(x.is_finite() && y.is_finite()) {
            missing += 1;
            continue;
        }
        match curves.iter_mut().find(|(g, _)| *g == group) {
            Some((_, pts)) => pts.push((x, y, text)),
            None => curves.push((group, vec![(x, y, text)])),
        }
    }
    Figure { title: title.into(), curves, missing, diverged }
}

pub(super) fn padded(lo: f64, hi: f64, below: f64, above: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let span = if hi > lo { hi - lo } else { lo.abs().max(1e-3) * 0.2 };
    (lo - below * span, hi + above * span)
}

/// Draws the trade-off figure of the grid `keys` (dotted scenario keys, in axis order) and its
/// `points` into `png` and `svg`.
pub fn draw(title: &str, keys: &[String], points: &[TradeoffPoint], png: &Path, svg: &Path) -> Result<(), PlotError> {
    init_font()
        .map_err(|_| PlotError::Draw { path: png.into(), reason: "the bundled font could not be loaded".into() })?;
    let fig = figure(title, keys, points);
    let draw_err =
        |path: &Path, e: &dyn std::fmt::Display| PlotError::Draw { path: path.into(), reason: e.to_string() };
    {
        let root = BitMapBackend::new(png, FIGURE_SIZE).into_drawing_area();
        render(&fig, &root, true).map_err(|e| draw_err(png, &e))?;
        root.present().map_err(|e| draw_err(png, &e))?;
    }
    let root = SVGBackend::new(svg, FIGURE_SIZE).into_drawing_area();
    render(&fig, &root, false).map_err(|e| draw_err(svg, &e))?;
    root.present().map_err(|e| draw_err(svg, &e))
}

/// Draws the figure; `bitmap`: plotters' bitmap text ignores glyph bearings, so the combining
/// tilde of η̃ goes before its base letter there (it is then drawn over it), after it in SVG.
fn render<DB: DrawingBackend>(fig: &Figure, root: &DrawingArea<DB, Shift>, bitmap: bool) -> DResult<DB> {
    root.fill(&WHITE)?;
    let all = || fig.curves.iter().flat_map(|(_, pts)| pts.iter());
    let (x_lo, x_hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    let (y_lo, y_hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    // Room on the right and above for the labels.
    let (x_lo, x_hi) = padded(x_lo, x_hi, 0.08, 0.2);
    let (y_lo, y_hi) = padded(y_lo, y_hi, 0.08, 0.12);
    let eta_tilde = if bitmap { "\u{303}η" } else { "η\u{303}" };
    let y_desc = format!("mean RMS ‖{eta_tilde}‖ after 20 s (m, rad)");
    let mut chart = ChartBuilder::on(root)
        .caption(&fig.title, font(28))
        .margin(20)
        .margin_right(40)
        .x_label_area_size(70)
        .y_label_area_size(110)
        .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
    chart
        .configure_mesh()
        .x_desc("mean transmission savings over the followers (%)")
        .y_desc(y_desc)
        .axis_desc_style(font(22))
        .label_style(font(18))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(10)
        .y_labels(8)
        .draw()?;
    for (i, (group, pts)) in fig.curves.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        // Labels above the points of even curves and below those of odd ones, so that
        // neighbouring curves do not write over each other.
        let offset = if i % 2 == 0 { -24 } else { 8 };
        if pts.len() > 1 {
            chart.draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), c.stroke_width(2)))?;
        }
        let series = chart.draw_series(pts.iter().map(|(x, y, label)| {
            EmptyElement::at((*x, *y))
                + Circle::new((0, 0), 7, c.filled())
                + Text::new(label.clone(), (10, offset), font(17).color(&c))
        }))?;
        if !group.is_empty() {
            series.label(group.clone()).legend(move |(x, y)| Circle::new((x + 10, y), 7, c.filled()));
        }
    }
    if fig.curves.iter().any(|(g, _)| !g.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(font(19))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .margin(12)
            .draw()?;
    }
    if fig.missing > 0 {
        let (w, h) = root.dim_in_pixel();
        let note = if fig.curves.is_empty() {
            format!("no point has both numbers ({} points; the RMS error needs a run longer than 20 s)", fig.missing)
        } else {
            format!("{} points without an RMS error after 20 s are not drawn", fig.missing)
        };
        let style = font(20).pos(Pos::new(HPos::Center, VPos::Center));
        root.draw(&Text::new(note, (w as i32 / 2, h as i32 / 2), style))?;
    }
    if fig.diverged > 0 {
        // Below the caption, in the colour of a fault: where a ranking would look first.
        let (w, _) = root.dim_in_pixel();
        let note = format!("{} diverged points (sweep.csv, column diverged) are not drawn", fig.diverged);
        let style = font(20).color(&RGBColor(200, 0, 0)).pos(Pos::new(HPos::Center, VPos::Top));
        root.draw(&Text::new(note, (w as i32 / 2, 62), style))?;
    }
    Ok(())
}
