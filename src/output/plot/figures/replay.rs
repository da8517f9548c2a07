//! The figure of `muv replay`: one follower's recorded outputs against its replayed ones, where
//! a changed gain or law makes them part.
//!
//! It takes plain samples, so this layer knows nothing of a replay: the caller hands over the
//! recorded and the replayed [`FollowerSample`]s of the same window.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::panel::*;
use crate::plot::series::split_series;
use crate::plot::style::*;
use crate::plot::{DResult, PlotError, init_font};
use muv_paper::control::FollowerSample;

/// Size of the replay figure, pixels.
const FIGURE_SIZE: (u32, u32) = (1800, 1300);

/// Colour of the recorded run's lines.
const RECORDED: RGBColor = RGBColor(31, 119, 180);
/// Colour of the replay's lines.
const REPLAYED: RGBColor = RGBColor(214, 39, 40);
/// Colour of the first divergent sample's mark.
const FIRST: RGBColor = RGBColor(90, 90, 90);

/// What the replay figure shows.
#[derive(Debug, Clone, Copy)]
pub struct ReplayFigure<'a> {
    /// The figure's title (scenario, controller, what changed).
    pub title: &'a str,
    /// The follower's id.
    pub follower: u32,
    /// The sampling period, s.
    pub dt: f64,
    /// The recorded samples of the window.
    pub recorded: &'a [FollowerSample],
    /// The replayed samples of the same window.
    pub replayed: &'a [FollowerSample],
    /// The first sample whose outputs differ in any bit, if any.
    pub first_divergent: Option<u64>,
}

/// Writes the figure as a PNG at `png`, through a file beside it renamed into place, so that an
/// interrupted drawing leaves no half-written figure.
pub fn draw(fig: &ReplayFigure, png: &Path) -> Result<(), PlotError> {
    init_font()?;
    let partial = png.with_extension("partial.png");
    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw { path: png.into(), reason: e.to_string() };
    {
        let root = BitMapBackend::new(&partial, FIGURE_SIZE).into_drawing_area();
        render(fig, &root, &Style { bitmap: true }).map_err(|e| draw_err(&e))?;
        root.present().map_err(|e| draw_err(&e))?;
    }
    std::fs::rename(&partial, png).map_err(|source| PlotError::Io { path: png.into(), source })
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn render<DB: DrawingBackend>(fig: &ReplayFigure, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
    root.fill(&WHITE)?;
    let i = fig.follower;
    let mut legend = vec![entry("recorded", RECORDED, Mark::Line), entry("replayed", REPLAYED, Mark::Dashed)];
    let mut marks = Vec::new();
    if let Some(k) = fig.first_divergent {
        marks.push((k as f64 * fig.dt, FIRST));
        legend.push(entry(format!("first divergent sample {k} (t = {:.2} s)", k as f64 * fig.dt), FIRST, Mark::Dashed));
    }
    let body = frame(root, fig.title, &legend)?;
    let t =
        |s: &[FollowerSample]| s.first().zip(s.last()).map(|(a, b)| (a.step as f64 * fig.dt, b.step as f64 * fig.dt));
    let x = match (t(fig.recorded), t(fig.replayed)) {
        (Some(a), Some(b)) => (a.0.min(b.0), a.1.max(b.1).max(a.0.min(b.0) + fig.dt)),
        (Some(a), None) | (None, Some(a)) => (a.0, a.1.max(a.0 + fig.dt)),
        (None, None) => (0.0, 1.0),
    };
    let series = |s: &[FollowerSample], f: &dyn Fn(&FollowerSample) -> f64| {
        split_series(fig.dt, s.iter().map(|x| (x.step, f(x))))
    };
    // Events as a running count: where the trigger decides differently the counts part.
    let counted = |s: &[FollowerSample]| {
        let mut n = 0u64;
        split_series(
            fig.dt,
            s.iter().map(|x| {
                n += x.event as u64;
                (x.step, n as f64)
            }),
        )
    };
    let tau_diff: Vec<(u64, f64)> = fig
        .recorded
        .iter()
        .zip(fig.replayed)
        .map(|(a, b)| (a.step, a.tau_bar.iter().zip(&b.tau_bar).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))))
        .collect();
    let areas = body.split_evenly((4, 1));
    let eta = st.tilde("η");
    let tau_bar = st.mark("τ", '\u{304}');
    let panels = [
        (
            format!("‖{eta}{}‖ of F{i}", subscript(i)),
            "(m, rad)".to_string(),
            &(|s: &FollowerSample| norm(&s.eta_tilde)) as &dyn Fn(&FollowerSample) -> f64,
        ),
        (format!("‖{tau_bar}{}‖ of F{i}", subscript(i)), "(N, N·m)".to_string(), &|s: &FollowerSample| {
            norm(&s.tau_bar)
        }),
    ];
    for (area, (title, unit, f)) in areas.iter().zip(panels) {
        let mut p = Panel::new(title, unit, x, &marks);
        p.lines.push(Line::new(RECORDED, series(fig.recorded, f)));
        p.lines.push(Line::new(REPLAYED, series(fig.replayed, f)).dashed());
        p.from_zero = true;
        draw_panel(area, &p, st)?;
    }
    let mut p = Panel::new("events sent (running count)".into(), "events".into(), x, &marks);
    p.lines.push(Line::new(RECORDED, counted(fig.recorded)));
    p.lines.push(Line::new(REPLAYED, counted(fig.replayed)).dashed());
    p.from_zero = true;
    draw_panel(&areas[2], &p, st)?;
    let mut p = Panel::new(
        format!("max over the components of |Δ{tau_bar}| (replayed − recorded)"),
        "(N, N·m)".into(),
        x,
        &marks,
    );
    // Zero differences have no logarithm: they are drawn at the axis's floor.
    let floor = tau_diff.iter().map(|d| d.1).filter(|d| *d > 0.0).fold(f64::INFINITY, f64::min);
    let floor = if floor.is_finite() { floor } else { 1e-12 };
    p.lines.push(Line::new(REPLAYED, split_series(fig.dt, tau_diff.iter().map(|(k, d)| (*k, d.max(floor))))));
    p.log_y = true;
    draw_panel(&areas[3], &p, st)?;
    Ok(())
}
