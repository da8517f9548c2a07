//! The formation's trajectory in 3-D and in three planes (paper Fig. 5/14).

use std::collections::BTreeMap;

use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::DResult;
use crate::plot::panel::*;
use crate::plot::raster::polyline;
use crate::plot::run::Run;
use crate::plot::series::*;
use crate::plot::style::*;
use muv_fleet::engine::StateSample;

#[derive(Clone, Copy, PartialEq)]
pub(in crate::plot) enum Plane {
    Xy,
    Xz,
    Yz,
}

/// Times at which the formation is drawn as a snapshot (every quarter of the run), steps.
pub(in crate::plot) fn snapshot_steps(run: &Run) -> Vec<u64> {
    let last = run.tracks.iter().filter_map(|t| t.last_step).max().unwrap_or(0);
    let mut steps: Vec<u64> = (0..=4).map(|k| last * k / 4).collect();
    steps.dedup();
    steps
}

pub(in crate::plot) fn vehicle_label(id: u32) -> String {
    if id == 0 { "leader L0".into() } else { format!("follower F{id}") }
}

pub(in crate::plot) fn vehicle_colour(run: &Run, id: u32) -> RGBColor {
    if id == 0 { LEADER } else { colour(run.ids().iter().position(|i| *i == id).unwrap_or(id as usize)) }
}

pub(in crate::plot) fn trajectory_legend(run: &Run) -> Vec<Entry> {
    let mut legend: Vec<Entry> =
        run.tracks.iter().map(|t| entry(vehicle_label(t.id), vehicle_colour(run, t.id), Mark::Line)).collect();
    legend.push(entry("start", GRAY, Mark::Dot));
    legend.push(entry("formation every ¼ of the run", GRAY, Mark::Dashed));
    legend
}

pub(in crate::plot) fn trajectory_2d<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
    plane: Plane,
) -> DResult<DB> {
    // (horizontal, vertical) components of η; z is shown as depth (down) by plotting −z.
    let (h, v, name, fig, hl, vl) = match plane {
        Plane::Xy => (0, 1, "x-y plane", "b", "x (m, north)", "y (m, east)"),
        Plane::Xz => (0, 2, "x-z plane", "c", "x (m, north)", "z (m, NED: depth, down)"),
        Plane::Yz => (1, 2, "y-z plane", "d", "y (m, east)", "z (m, NED: depth, down)"),
    };
    let sign = if v == 2 { -1.0 } else { 1.0 };
    let project = |s: &StateSample| (at_limit(s.eta[h]), at_limit(sign * s.eta[v]));
    let body = frame(
        root,
        &title(run, &format!("formation trajectory, {name} (paper Fig. 5{fig}/14{fig})")),
        &trajectory_legend(run),
    )?;
    let hr = padded(eta_range(run, h, 1.0), 0.05);
    let vr = padded(eta_range(run, v, sign), 0.05);
    let mut chart = ChartBuilder::on(&body)
        .margin(16)
        .margin_right(40)
        .x_label_area_size(56)
        .y_label_area_size(90)
        .build_cartesian_2d(hr.0..hr.1, vr.0..vr.1)?;
    let neg = |x: &f64| lin_fmt(&-*x);
    let vfmt: &dyn Fn(&f64) -> String = if v == 2 { &neg } else { &lin_fmt };
    chart
        .configure_mesh()
        .x_desc(hl)
        .y_desc(vl)
        .axis_desc_style(font(FS_AXIS))
        .label_style(font(FS_TICK))
        .x_label_formatter(&lin_fmt)
        .y_label_formatter(vfmt)
        .light_line_style(RGBColor(238, 238, 238))
        .max_light_lines(1)
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    draw_tracks(chart.plotting_area(), run, project, finite, st)
}

/// The range of `sign`·η_`axis` over every vehicle's finite samples (m), as drawn.
fn eta_range(run: &Run, axis: usize, sign: f64) -> Option<(f64, f64)> {
    run.eta_range[axis].map(|(lo, hi)| if sign < 0.0 { (-hi, -lo) } else { (lo, hi) })
}

/// Every vehicle's path as the drawing keeps it, read from `states.bin` once the axes are
/// known: of the points `keep` accepts, those that move the path to another pixel of `area`
/// (the polyline drops the others), so memory is bounded by the path's length in pixels, not
/// by its samples; and every vehicle's state at the snapshot steps.
struct Paths<P> {
    /// Per track of the run, its points.
    points: Vec<Vec<P>>,
    /// Per track, its states at the snapshot steps, in step order.
    snapshots: Vec<Vec<StateSample>>,
}

impl<P: Clone> Paths<P> {
    fn read<DB, CT>(
        area: &DrawingArea<DB, CT>,
        run: &Run,
        project: impl Fn(&StateSample) -> P,
        keep: impl Fn(&P) -> bool,
    ) -> Option<Self>
    where
        DB: DrawingBackend,
        CT: CoordTranslate<From = P>,
    {
        let index: BTreeMap<u32, usize> = run.tracks.iter().enumerate().map(|(i, t)| (t.id, i)).collect();
        let steps = snapshot_steps(run);
        let mut paths =
            Paths { points: vec![Vec::new(); run.tracks.len()], snapshots: vec![Vec::new(); run.tracks.len()] };
        let mut pixel: Vec<Option<(i32, i32)>> = vec![None; run.tracks.len()];
        let read = run.stream_positions(|s| {
            let Some(&i) = index.get(&s.id) else { return };
            let p = project(s);
            if keep(&p) {
                let q = area.map_coordinate(&p);
                if pixel[i] != Some(q) {
                    pixel[i] = Some(q);
                    paths.points[i].push(p);
                }
            }
            if steps.binary_search(&s.step).is_ok() && paths.snapshots[i].last().is_none_or(|l| l.step != s.step) {
                paths.snapshots[i].push(*s);
            }
        });
        read.then_some(paths)
    }

    /// Vehicle `track`'s state at step `k`, if recorded.
    fn at(&self, track: Option<usize>, k: u64) -> Option<&StateSample> {
        self.snapshots.get(track?)?.iter().find(|s| s.step == k)
    }
}

/// Every vehicle's path (the points `keep` accepts), the formation's edges at the snapshot
/// times (dashed) and a marker on each vehicle there (filled at t = 0): the trajectory figures
/// in 2-D projections and in 3-D.
pub(in crate::plot) fn draw_tracks<DB, CT>(
    area: &DrawingArea<DB, CT>,
    run: &Run,
    project: impl Fn(&StateSample) -> CT::From,
    keep: impl Fn(&CT::From) -> bool,
    st: &Style,
) -> DResult<DB>
where
    DB: DrawingBackend,
    CT: CoordTranslate,
    CT::From: Clone + 'static,
{
    // A recording that fails to read leaves the failure with the run (the figure's error).
    let Some(paths) = Paths::read(area, run, &project, &keep) else { return Ok(()) };
    let track = |id: u32| run.tracks.iter().position(|t| t.id == id);
    for k in snapshot_steps(run) {
        for (i, j) in &run.edges {
            if let (Some(a), Some(b)) = (paths.at(track(*i), k), paths.at(track(*j), k)) {
                let pts = vec![project(a), project(b)];
                if pts.iter().all(&keep) {
                    polyline(area, &pts, GRAY, 2, Some((8.0, 6.0)), st)?;
                }
            }
        }
    }
    for (t, pts) in run.tracks.iter().zip(&paths.points) {
        let w = if t.id == 0 { 3 } else { LINE_W + 1 };
        polyline(area, pts, vehicle_colour(run, t.id), w, None, st)?;
    }
    for (i, t) in run.tracks.iter().enumerate() {
        let c = vehicle_colour(run, t.id);
        for k in snapshot_steps(run) {
            if let Some(s) = paths.at(Some(i), k).filter(|s| keep(&project(s))) {
                let start = k == 0;
                let style = if start { c.filled() } else { c.stroke_width(2) };
                area.draw(&Circle::new(project(s), if start { 7 } else { 6 }, style))?;
            }
        }
    }
    Ok(())
}

pub(in crate::plot) fn trajectory_3d<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let body = frame(root, &title(run, "formation trajectory in x-y-z (paper Fig. 5a/14a)"), &trajectory_legend(run))?;
    // plotters' 3-D axes: X = x (north), Z = y (east), Y (vertical) = −z (up), so depth grows
    // downwards; the tick labels show z itself.
    let xr = padded(eta_range(run, 0, 1.0), 0.04);
    let yr = padded(eta_range(run, 1, 1.0), 0.04);
    let zr = padded(eta_range(run, 2, -1.0), 0.04);
    let mut chart = ChartBuilder::on(&body).margin(40).build_cartesian_3d(xr.0..xr.1, zr.0..zr.1, yr.0..yr.1)?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.25;
        pb.scale = 0.82;
        pb.into_matrix()
    });
    let neg = |v: &f64| lin_fmt(&-*v);
    chart
        .configure_axes()
        .label_style(font(FS_TICK))
        .light_grid_style(RGBColor(232, 232, 232))
        .bold_grid_style(RGBColor(200, 200, 200))
        .axis_panel_style(RGBColor(248, 248, 248))
        .max_light_lines(1)
        .x_formatter(&lin_fmt)
        .y_formatter(&neg)
        .z_formatter(&lin_fmt)
        .draw()?;
    let project = |s: &StateSample| (at_limit(s.eta[0]), at_limit(-s.eta[2]), at_limit(s.eta[1]));
    let area = chart.plotting_area();
    let finite = |p: &(f64, f64, f64)| p.0.is_finite() && p.1.is_finite() && p.2.is_finite();
    draw_tracks(area, run, project, finite, st)?;
    // Axis names beside the axes that carry the tick labels: x along the front edge (at y
    // max), y along the right edge (at x max), z above the vertical edge at (x min, y max).
    let (sx, sy, sz) = (xr.1 - xr.0, yr.1 - yr.0, zr.1 - zr.0);
    let at = |h, v| font(FS_AXIS).pos(Pos::new(h, v));
    area.draw(&Text::new("x (m, north)", ((xr.0 + xr.1) / 2.0, zr.0, yr.1 + 0.24 * sy), at(HPos::Center, VPos::Top)))?;
    area.draw(&Text::new("y (m, east)", (xr.1 + 0.2 * sx, zr.0, (yr.0 + yr.1) / 2.0), at(HPos::Left, VPos::Top)))?;
    area.draw(&Text::new("z (m, NED: down)", (xr.0, zr.1 + 0.04 * sz, yr.1), at(HPos::Center, VPos::Bottom)))?;
    Ok(())
}
