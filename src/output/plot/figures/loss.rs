//! The error-vs-loss figure of `muv sweep` (`error-vs-loss.png` / `.svg`): mean formation error
//! against the share of state packets the links lost, one dot per grid point, joined into a
//! curve per combination of the other grid axes. A sweep draws it when one of its grid axes is a
//! loss parameter ([`is_loss_key`]).
//!
//! The x axis is the loss *measured* on the run (every edge's packets that did not arrive, out
//! of those sent), so that Bernoulli and Gilbert–Elliott grids, whose parameters mean different
//! things, share one axis; each dot is labelled with its value of the loss axis. As in the
//! trade-off figure, a diverged point or one without both numbers is counted and said, never
//! drawn.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::tradeoff::{font, padded, short_keys};
use crate::plot::style::PALETTE;
use crate::plot::{DResult, PlotError, init_font};

/// Size of the figure, pixels (PNG) and user units (SVG).
const FIGURE_SIZE: (u32, u32) = (1400, 1000);

/// The `[links]` keys that set how packets are lost: a grid over one of them (or over the same
/// key of a per-edge `link = { … }`) draws this figure.
pub const LOSS_KEYS: [&str; 5] = ["loss_p", "ge_p_good_bad", "ge_p_bad_good", "ge_loss_good", "ge_loss_bad"];

/// Whether the dotted scenario key `key` is a loss parameter: `links.<k>` or
/// `follower.<i>.neighbours.<m>.link.<k>` with `k` one of [`LOSS_KEYS`].
pub fn is_loss_key(key: &str) -> bool {
    let mut parts = key.rsplitn(2, '.');
    let (last, head) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    LOSS_KEYS.contains(&last) && (head == "links" || (head.starts_with("follower.") && head.ends_with(".link")))
}

/// One grid point as the figure needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct LossPoint {
    /// Index of the point in grid order.
    pub index: usize,
    /// The point's value of every grid axis, as text, in axis order.
    pub values: Vec<String>,
    /// Share of the state packets sent on every edge that did not arrive (lost, out of range,
    /// replaced in a queue), %; `None` without a packet sent.
    pub lost_pct: Option<f64>,
    /// Mean over the followers of the RMS ‖η̃_i‖ after 20 s (m and rad mixed, as η̃ is).
    pub rms: Option<f64>,
    /// The point's run diverged: it is not drawn.
    pub diverged: bool,
}

/// A drawn point: x = lost %, y = mean RMS error, and its label.
type Dot = (f64, f64, String);

struct Figure {
    title: String,
    x_desc: String,
    curves: Vec<(String, Vec<Dot>)>,
    missing: usize,
    diverged: usize,
}

fn figure(title: &str, keys: &[String], loss_axis: usize, points: &[LossPoint]) -> Figure {
    let names = short_keys(keys);
    let mut curves: Vec<(String, Vec<Dot>)> = Vec::new();
    let (mut missing, mut diverged) = (0, 0);
    for p in points {
        if p.diverged {
            diverged += 1;
            continue;
        }
        let group: Vec<String> = (0..keys.len())
            .filter(|a| *a != loss_axis)
            .filter_map(|a| Some(format!("{}={}", names.get(a)?, p.values.get(a)?)))
            .collect();
        let group = group.join(", ");
        let label = p.values.get(loss_axis).cloned().unwrap_or_else(|| format!("point {}", p.index));
        let (Some(x), Some(y)) = (p.lost_pct, p.rms) else {
            missing += 1;
            continue;
        };
        if !(x.is_finite() && y.is_finite()) {
            missing += 1;
            continue;
        }
        match curves.iter_mut().find(|(g, _)| *g == group) {
            Some((_, pts)) => pts.push((x, y, label)),
            None => curves.push((group, vec![(x, y, label)])),
        }
    }
    for (_, pts) in &mut curves {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let axis = names.get(loss_axis).cloned().unwrap_or_default();
    let x_desc = format!("state packets lost on the links, measured (% of those sent; dots labelled with {axis})");
    Figure { title: title.into(), x_desc, curves, missing, diverged }
}

/// Draws the figure of the grid `keys` (dotted scenario keys, in axis order), whose axis
/// `loss_axis` is the loss parameter, and its `points` into `png` and `svg`.
pub fn draw(
    title: &str,
    keys: &[String],
    loss_axis: usize,
    points: &[LossPoint],
    png: &Path,
    svg: &Path,
) -> Result<(), PlotError> {
    init_font()
        .map_err(|_| PlotError::Draw { path: png.into(), reason: "the bundled font could not be loaded".into() })?;
    let fig = figure(title, keys, loss_axis, points);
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

/// Draws the figure; `bitmap`: the combining tilde of η̃ goes before its base letter there.
fn render<DB: DrawingBackend>(fig: &Figure, root: &DrawingArea<DB, Shift>, bitmap: bool) -> DResult<DB> {
    root.fill(&WHITE)?;
    let all = || fig.curves.iter().flat_map(|(_, pts)| pts.iter());
    let (x_lo, x_hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    let (y_lo, y_hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let (x_lo, x_hi) = padded(x_lo, x_hi, 0.08, 0.12);
    // Room above for the legend, which sits in the upper left corner.
    let (y_lo, y_hi) = padded(y_lo, y_hi, 0.08, 0.3);
    let eta_tilde = if bitmap { "\u{303}η" } else { "η\u{303}" };
    let mut chart = ChartBuilder::on(root)
        .caption(&fig.title, font(28))
        .margin(20)
        .margin_right(40)
        .x_label_area_size(70)
        .y_label_area_size(110)
        .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
    chart
        .configure_mesh()
        .x_desc(fig.x_desc.as_str())
        .y_desc(format!("mean RMS ‖{eta_tilde}‖ after 20 s (m, rad)"))
        .axis_desc_style(font(22))
        .label_style(font(18))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(10)
        .y_labels(8)
        .draw()?;
    for (i, (group, pts)) in fig.curves.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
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
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(font(19))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .margin(12)
            .draw()?;
    }
    if fig.missing > 0 {
        let (w, h) = root.dim_in_pixel();
        let note = format!("{} points without an RMS error after 20 s or without packets are not drawn", fig.missing);
        let style = font(20).pos(Pos::new(HPos::Center, VPos::Center));
        root.draw(&Text::new(note, (w as i32 / 2, h as i32 / 2), style))?;
    }
    if fig.diverged > 0 {
        let (w, _) = root.dim_in_pixel();
        let note = format!("{} diverged points (sweep.csv, column diverged) are not drawn", fig.diverged);
        let style = font(20).color(&RGBColor(200, 0, 0)).pos(Pos::new(HPos::Center, VPos::Top));
        root.draw(&Text::new(note, (w as i32 / 2, 62), style))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_keys() {
        assert!(is_loss_key("links.loss_p"));
        assert!(is_loss_key("links.ge_p_bad_good"));
        assert!(is_loss_key("follower.2.neighbours.1.link.loss_p"));
        assert!(!is_loss_key("links.latency_s"));
        assert!(!is_loss_key("controller.loss_p"));
        assert!(!is_loss_key("loss_p"));
    }
}
