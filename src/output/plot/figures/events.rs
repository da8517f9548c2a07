//! The trigger: inter-event intervals and triggering numbers (paper Fig. 10/19).

use std::collections::BTreeMap;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::errors::shown_followers;
use crate::plot::panel::*;
use crate::plot::raster::polyline;
use crate::plot::run::Run;
use crate::plot::style::*;
use crate::plot::{DResult, PANEL_FOLLOWERS};

pub(in crate::plot) fn intervals<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let mut legend = vec![entry("event: time t_k, value t_k − t_(k−1)", GRAY, Mark::Dot)];
    legend.extend(fault_legend);
    let all = run.ids();
    let ids = &all[..all.len().min(PANEL_FOLLOWERS)];
    let what = format!("inter-event intervals of each follower (paper Fig. 10a/19a){}", shown_followers(all.len()));
    let body = frame(root, &title(run, &what), &legend)?;
    let dt = run.dt();
    let x = run.t_range();
    // The events of each follower and their intervals (not across a restart).
    let per: Vec<Vec<(f64, f64)>> = ids
        .iter()
        .map(|id| {
            let events = run.events.iter().filter(|e| e.follower == *id).map(|e| (e.step, e.seq));
            crate::record::intervals(dt, events).into_iter().map(|(k, i)| (k as f64 * dt, i)).collect()
        })
        .collect();
    let ymax = per.iter().flatten().map(|p| p.1).fold(dt, f64::max) * 1.12;
    for (k, area) in body.split_evenly((ids.len().max(1), 1)).iter().enumerate() {
        let Some(id) = ids.get(k) else { break };
        let pts = &per[k];
        let max = pts.iter().map(|p| p.1).fold(0.0, f64::max);
        let events = run.events.iter().filter(|e| e.follower == *id).count();
        let caption = format!("follower F{id}: {events} events, max interval {max:.2} s");
        let mut chart = ChartBuilder::on(area)
            .caption(caption, font(FS_PANEL - 2))
            .margin(6)
            .margin_right(24)
            .x_label_area_size(if k + 1 == ids.len() { 52 } else { 30 })
            .y_label_area_size(96)
            .build_cartesian_2d(x.0..x.1, 0.0..ymax)?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc("interval (s)")
            .axis_desc_style(font(FS_AXIS))
            .label_style(font(FS_TICK))
            .x_label_formatter(&lin_fmt)
            .y_label_formatter(&lin_fmt)
            .light_line_style(RGBColor(238, 238, 238))
            .max_light_lines(1)
            .bold_line_style(RGBColor(210, 210, 210))
            .x_labels(10)
            .y_labels(4);
        if k + 1 == ids.len() {
            mesh.x_desc("event time t (s)");
        }
        mesh.draw()?;
        // One point per pixel column and interval value (intervals are multiples of dt);
        // one stem per column, to the tallest.
        let columns = chart.plotting_area().dim_in_pixel().0.max(1) as f64;
        let col = |t: f64| ((t - x.0) / (x.1 - x.0) * columns).floor() as i64;
        let mut seen = std::collections::BTreeSet::new();
        let mut stems: BTreeMap<i64, (f64, f64)> = BTreeMap::new();
        let mut dots = Vec::new();
        for p in pts {
            let c = col(p.0);
            if seen.insert((c, (p.1 / dt).round() as i64)) {
                dots.push(*p);
            }
            let s = stems.entry(c).or_insert(*p);
            if p.1 > s.1 {
                *s = *p;
            }
        }
        let c = colour(k);
        chart
            .draw_series(stems.values().map(|p| PathElement::new(vec![(p.0, 0.0), *p], c.mix(0.35).stroke_width(1))))?;
        chart.draw_series(dots.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
        for (t, fc) in &faults {
            polyline(chart.plotting_area(), &[(*t, 0.0), (*t, ymax)], *fc, 2, Some((12.0, 8.0)), st)?;
        }
    }
    Ok(())
}

pub(in crate::plot) fn counts<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    _st: &Style,
) -> DResult<DB> {
    let tt_c = RGBColor(150, 150, 150);
    let et_c = PALETTE[0];
    let legend = vec![
        entry("time-triggered (one transmission per sample run)", tt_c, Mark::Bar),
        entry(format!("event-triggered ({})", run.report.controller), et_c, Mark::Bar),
    ];
    let body = frame(root, &title(run, "triggering numbers per follower (paper Fig. 10b/19b)"), &legend)?;
    let ids = run.ids();
    let data: Vec<(u32, u64, u64)> = ids
        .iter()
        .map(|id| {
            let ran = run.follower(*id).map_or(0, |f| f.ran);
            let events = run.events.iter().filter(|e| e.follower == *id).count() as u64;
            (*id, ran, events)
        })
        .collect();
    let ymax = data.iter().map(|d| d.1.max(d.2)).max().unwrap_or(1).max(1) as f64 * 1.15;
    let n = ids.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&body)
        .margin(16)
        .margin_right(40)
        .x_label_area_size(56)
        .y_label_area_size(100)
        .build_cartesian_2d(0.5..n + 0.5, 0.0..ymax)?;
    let id_fmt = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 1.0 && i <= n {
            format!("follower F{}", ids[i as usize - 1])
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("transmissions")
        .axis_desc_style(font(FS_AXIS))
        .label_style(font(FS_AXIS))
        .x_labels(ids.len().max(1))
        .x_label_formatter(&id_fmt)
        .y_label_formatter(&|v: &f64| format!("{v:.0}"))
        .light_line_style(RGBColor(238, 238, 238))
        .max_light_lines(1)
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()?;
    let centred = font(FS_TICK).pos(Pos::new(HPos::Center, VPos::Bottom));
    for (k, (_, ran, events)) in data.iter().enumerate() {
        let c = k as f64 + 1.0;
        let (tt, et) = (*ran as f64, *events as f64);
        chart.draw_series([
            Rectangle::new([(c - 0.34, 0.0), (c - 0.02, tt)], tt_c.filled()),
            Rectangle::new([(c + 0.02, 0.0), (c + 0.34, et)], et_c.filled()),
        ])?;
        let saving = if *ran > 0 { 100.0 * (1.0 - et / tt) } else { 0.0 };
        chart.draw_series([
            Text::new(format!("{ran}"), (c - 0.18, tt + ymax * 0.01), centred.clone()),
            Text::new(format!("{events} (−{saving:.1} %)"), (c + 0.18, et + ymax * 0.01), centred.clone()),
        ])?;
    }
    Ok(())
}
