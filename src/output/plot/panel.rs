//! The parts of a figure: its frame (title and legend strip), time-axis panels of lines,
//! and the marks of faults and of a divergence.

use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::DResult;
use super::raster::polyline;
use super::run::Run;
use super::series::{Seg, decimate, finite_range, padded};
use super::style::*;
use crate::report::{Fault, FaultKind, Report};

/// One line of a panel.
pub(super) struct Line {
    pub(super) color: RGBColor,
    pub(super) width: u32,
    pub(super) dashed: bool,
    pub(super) segs: Vec<Seg>,
}

impl Line {
    pub(super) fn new(color: RGBColor, segs: Vec<Seg>) -> Self {
        Line { color, width: LINE_W, dashed: false, segs }
    }
    pub(super) fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
    pub(super) fn width(mut self, w: u32) -> Self {
        self.width = w;
        self
    }
}

/// One time-axis panel.
pub(super) struct Panel {
    pub(super) title: String,
    pub(super) y_label: String,
    pub(super) x: (f64, f64),
    pub(super) lines: Vec<Line>,
    /// Horizontal reference lines (value, colour), dashed.
    pub(super) hlines: Vec<(f64, RGBColor)>,
    /// Fixed y range; else fitted to the lines.
    pub(super) y: Option<(f64, f64)>,
    /// A linear axis fitted to the lines but starting at 0 (norms).
    pub(super) from_zero: bool,
    pub(super) log_y: bool,
    /// Faults to mark: (time s, colour).
    pub(super) faults: Vec<(f64, RGBColor)>,
}

impl Panel {
    pub(super) fn new(title: String, y_label: String, x: (f64, f64), faults: &[(f64, RGBColor)]) -> Self {
        Panel {
            title,
            y_label,
            x,
            lines: Vec::new(),
            hlines: Vec::new(),
            y: None,
            from_zero: false,
            log_y: false,
            faults: faults.to_vec(),
        }
    }
}

/// Legend sample kinds.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Mark {
    Line,
    Dashed,
    Dot,
    Bar,
}

pub(super) struct Entry {
    pub(super) label: String,
    pub(super) color: RGBColor,
    pub(super) mark: Mark,
}

pub(super) fn entry(label: impl Into<String>, color: RGBColor, mark: Mark) -> Entry {
    Entry { label: label.into(), color, mark }
}

pub(super) fn fault_colour(kind: FaultKind) -> RGBColor {
    match kind {
        FaultKind::Kill => RGBColor(200, 0, 0),
        FaultKind::Restart => RGBColor(0, 150, 0),
        FaultKind::Thruster => THRUSTER_FAULT,
        _ => RGBColor(90, 0, 130),
    }
}

/// The colour of a thruster fault's mark, and of its recovery's.
pub(super) const THRUSTER_FAULT: RGBColor = RGBColor(230, 120, 0);
/// See [`THRUSTER_FAULT`].
pub(super) const THRUSTER_RECOVERY: RGBColor = RGBColor(0, 130, 200);

/// Fault marks (time s, colour) and their legend entries: each fault at its `at_s`, and a
/// thruster fault that recovers also at its end (`at_s + duration_s`), its thrusters named from
/// the `reports` the faults come from; marks that say the same (several thrusters of one
/// follower failing at one sample) are drawn once.
pub(super) fn fault_marks(faults: &[&Fault], reports: &[&Report]) -> (Vec<(f64, RGBColor)>, Vec<Entry>) {
    let mut marks: Vec<(f64, RGBColor)> = Vec::new();
    let mut entries: Vec<Entry> = Vec::new();
    let mut add = |t: f64, colour: RGBColor, label: String| {
        if t.is_finite() && !entries.iter().any(|e| e.label == label) {
            marks.push((t, colour));
            entries.push(entry(label, colour, Mark::Dashed));
        }
    };
    for f in faults {
        if f.kind != FaultKind::Thruster {
            add(f.at_s, fault_colour(f.kind), format!("{} F{} at {:.2} s", f.kind, f.follower, f.at_s));
            continue;
        }
        // The thrusters of this follower that fail at this time (and recover at `until`), from
        // the reports' per-follower lists: " T1,T2", or nothing if the reports do not say.
        let names = |until: Option<f64>| {
            let mut v: Vec<String> = Vec::new();
            let of = reports.iter().flat_map(|r| r.followers.iter().filter(|x| x.id == f.follower));
            for t in of.flat_map(|x| x.thruster_faults.iter()) {
                let recovers = until.is_none_or(|u| t.until_s.is_some_and(|e| (e - u).abs() < 1e-9));
                let name = format!("T{}", t.thruster);
                if t.at_s == f.at_s && recovers && !v.contains(&name) {
                    v.push(name);
                }
            }
            if v.is_empty() { String::new() } else { format!(" {}", v.join(",")) }
        };
        add(f.at_s, THRUSTER_FAULT, format!("thruster F{}{} at {:.2} s", f.follower, names(None), f.at_s));
        if let Some(d) = f.duration_s {
            let end = f.at_s + d;
            add(end, THRUSTER_RECOVERY, format!("thruster F{}{} back at {end:.2} s", f.follower, names(Some(end))));
        }
    }
    (marks, entries)
}

pub(super) fn run_faults(run: &Run) -> (Vec<(f64, RGBColor)>, Vec<Entry>) {
    let (mut marks, mut entries) = fault_marks(&run.report.faults.iter().collect::<Vec<_>>(), &[&run.report]);
    divergence_mark(&run.report, &mut marks, &mut entries);
    (marks, entries)
}

/// The colour of the line where a run diverged.
pub(super) const DIVERGED: RGBColor = RGBColor(170, 0, 60);

/// Where `report`'s run diverged, if it did: a mark on every time axis and a legend entry that
/// says what (the numbers after it were never computed).
pub(super) fn divergence_mark(report: &Report, marks: &mut Vec<(f64, RGBColor)>, entries: &mut Vec<Entry>) {
    if let Some(d) = report.diverged.as_ref().filter(|d| d.at_s.is_finite()) {
        marks.push((d.at_s, DIVERGED));
        entries.push(entry(format!("diverged: {d}"), DIVERGED, Mark::Dashed));
    }
}

/// Fills the figure, draws its title and legend strip and returns the area left for panels.
pub(super) fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    legend: &[Entry],
) -> Result<DrawingArea<DB, Shift>, DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = root.dim_in_pixel();
    let title_style = font(FS_TITLE).pos(Pos::new(HPos::Center, VPos::Top));
    root.draw(&Text::new(title.to_string(), (w as i32 / 2, 12), title_style))?;
    let body = root.margin(52, 0, 0, 0);
    if legend.is_empty() {
        return Ok(body);
    }
    // Lay the entries out in rows centred on the figure.
    let style = font(FS_LEGEND);
    let sample_w = 44;
    let gap = 28;
    let mut rows: Vec<Vec<(usize, i32)>> = vec![Vec::new()];
    let mut row_w = 0;
    let max_w = w as i32 - 80;
    for (i, e) in legend.iter().enumerate() {
        let (tw, _) = body.estimate_text_size(&e.label, &style)?;
        let ew = sample_w + 8 + tw as i32;
        if row_w > 0 && row_w + gap + ew > max_w {
            rows.push(Vec::new());
            row_w = 0;
        }
        if row_w > 0 {
            row_w += gap;
        }
        if let Some(r) = rows.last_mut() {
            r.push((i, ew));
        }
        row_w += ew;
    }
    let row_h = 32;
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(_, ew)| ew).sum::<i32>() + gap * (row.len() as i32 - 1).max(0);
        let mut x = (w as i32 - total) / 2;
        let y = 6 + r as i32 * row_h + row_h / 2;
        for (i, ew) in row {
            let e = &legend[*i];
            let stroke = e.color.stroke_width(3);
            match e.mark {
                Mark::Line => body.draw(&PathElement::new(vec![(x, y), (x + sample_w, y)], stroke))?,
                Mark::Dashed => {
                    for k in 0..3 {
                        let x0 = x + k * 16;
                        body.draw(&PathElement::new(vec![(x0, y), (x0 + 10, y)], stroke))?;
                    }
                }
                Mark::Dot => body.draw(&Circle::new((x + sample_w / 2, y), 6, e.color.filled()))?,
                Mark::Bar => {
                    body.draw(&Rectangle::new([(x + 8, y - 10), (x + sample_w - 8, y + 10)], e.color.filled()))?
                }
            }
            let ts = style.clone().pos(Pos::new(HPos::Left, VPos::Center));
            body.draw(&Text::new(e.label.clone(), (x + sample_w + 8, y), ts))?;
            x += ew + gap;
        }
    }
    Ok(body.margin(rows.len() as u32 * row_h as u32 + 10, 0, 0, 0))
}

pub(super) fn log_fmt(v: &f64) -> String {
    if *v >= 0.01 && *v < 1000.0 { format!("{v}") } else { format!("{v:.0e}") }
}

pub(super) fn lin_fmt(v: &f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.to_string() }
    }
}

/// The frame of a time-axis panel: margins and label areas (its caption only takes height).
fn panel_builder<'a, 'b, DB: DrawingBackend>(area: &'a DrawingArea<DB, Shift>) -> ChartBuilder<'a, 'b, DB> {
    let mut builder = ChartBuilder::on(area);
    builder.margin(10).margin_right(24).x_label_area_size(52).y_label_area_size(96);
    builder
}

/// The width in pixels (the pixel columns a series is decimated to) of the plotting area of
/// every time-axis panel of a figure of `size` px whose body is split into `grid` (rows,
/// columns) panels, in the order of `split_evenly`: what [`draw_panel`] will find, known before
/// the series are read (a panel's width does not depend on its data, its title or its legend).
pub(super) fn panel_columns(size: (u32, u32), grid: (usize, usize)) -> Vec<usize> {
    // Laid out on an SVG document that nothing is drawn on (no caption: it only takes height).
    let mut nothing = String::new();
    let root = SVGBackend::with_string(&mut nothing, size).into_drawing_area();
    root.split_evenly(grid)
        .iter()
        .map(|area| {
            panel_builder(area)
                .build_cartesian_2d(0.0..1.0, 0.0..1.0)
                .map_or(1, |chart| chart.plotting_area().dim_in_pixel().0.max(1) as usize)
        })
        .collect()
}

/// Draws one time-axis panel.
pub(super) fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel, st: &Style) -> DResult<DB> {
    let mut builder = panel_builder(area);
    builder.caption(&p.title, font(FS_PANEL));
    if p.log_y {
        let values = p.lines.iter().flat_map(|l| l.segs.iter().flatten()).map(|q| q.1).filter(|v| *v > 0.0);
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (lo, hi) = if lo.is_finite() && hi > lo { (lo, hi) } else { (1e-6, 1.0) };
        // Down to 1e-6 of the largest value at most: below it is numerical noise.
        let lo = lo.max(hi * 1e-7);
        // Whole decades within 1e±300: 10^309 is ∞, and plotters' decades of an infinite axis
        // exhaust memory.
        let exponent = |x: f64| x.log10().clamp(-300.0, 300.0);
        let (lo, hi) = (10f64.powf(exponent(lo).floor()), 10f64.powf(exponent(hi).ceil()));
        let hi = if hi > lo { hi } else { lo * 10.0 };
        let mut chart = builder.build_cartesian_2d(p.x.0..p.x.1, (lo..hi).log_scale())?;
        mesh(&mut chart, p, &log_fmt)?;
        panel_content(&mut chart, p, (lo, hi), st)
    } else {
        let all = p.lines.iter().flat_map(|l| l.segs.iter().flatten()).map(|q| &q.1);
        let range = finite_range(all.chain(p.hlines.iter().map(|h| &h.0)));
        let (lo, hi) = p.y.unwrap_or_else(|| match (p.from_zero, range) {
            (true, Some((_, hi))) if hi > 0.0 => (0.0, hi * 1.05),
            _ => padded(range, 0.05),
        });
        let mut chart = builder.build_cartesian_2d(p.x.0..p.x.1, lo..hi)?;
        // Tick values that are zero up to rounding (−5.6e-17) print as 0.
        let tiny = (hi - lo).abs() * 1e-9;
        let fmt = move |v: &f64| lin_fmt(&if v.abs() < tiny { 0.0 } else { *v });
        mesh(&mut chart, p, &fmt)?;
        panel_content(&mut chart, p, (lo, hi), st)
    }
}

pub(super) fn mesh<DB, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    p: &Panel,
    y_fmt: &dyn Fn(&f64) -> String,
) -> DResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(p.y_label.as_str())
        .axis_desc_style(font(FS_AXIS))
        .label_style(font(FS_TICK))
        .x_label_formatter(&lin_fmt)
        .y_label_formatter(y_fmt)
        .light_line_style(RGBColor(238, 238, 238))
        .max_light_lines(1)
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(10)
        .y_labels(7)
        .draw()
}

pub(super) fn panel_content<DB, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    p: &Panel,
    (lo, hi): (f64, f64),
    st: &Style,
) -> DResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let area = chart.plotting_area();
    let columns = area.dim_in_pixel().0 as usize;
    for (y, c) in &p.hlines {
        polyline(area, &[(p.x.0, *y), (p.x.1, *y)], *c, 2, Some((10.0, 6.0)), st)?;
    }
    for line in &p.lines {
        for seg in &line.segs {
            let mut pts = decimate(seg, p.x, columns);
            if p.log_y {
                pts.iter_mut().for_each(|q| q.1 = q.1.max(lo));
            }
            polyline(area, &pts, line.color, line.width, line.dashed.then_some((12.0, 8.0)), st)?;
        }
    }
    for (t, c) in &p.faults {
        polyline(area, &[(*t, lo), (*t, hi)], *c, 2, Some((12.0, 8.0)), st)?;
    }
    Ok(())
}

pub(super) fn follower_entries(run: &Run, prefix: &str) -> Vec<Entry> {
    run.ids().iter().enumerate().map(|(i, id)| entry(format!("{prefix}{id}"), colour(i), Mark::Line)).collect()
}
