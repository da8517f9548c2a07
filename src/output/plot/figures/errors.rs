//! Errors (paper Fig. 6/15, 7/16), disturbance (8/17), γ̂ (9/18) and formation-error norms
//! (12/21), also against a second run.

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::panel::*;
use crate::plot::run::Run;
use crate::plot::series::Seg;
use crate::plot::style::*;
use crate::plot::{DResult, PANEL_FOLLOWERS};
use crate::report::Fault;

pub(in crate::plot) fn error_panels<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
    velocity: bool,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let mut legend = follower_entries(run, "follower F");
    legend.extend(fault_legend);
    let (what, names, units): (String, [&str; 6], [&str; 6]) = if velocity {
        (
            format!("linear and angular velocity errors {}ᵢ (paper Fig. 7/16)", st.tilde("ν")),
            ["u", "v", "w", "p", "q", "r"],
            ["m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s"],
        )
    } else {
        (
            format!("position and attitude errors {}ᵢ (paper Fig. 6/15)", st.tilde("η")),
            ["x", "y", "z", "φ", "θ", "ψ"],
            ["m", "m", "m", "rad", "rad", "rad"],
        )
    };
    let body = frame(root, &title(run, &what), &legend)?;
    let x = run.t_range();
    for (k, area) in body.split_evenly((2, 3)).iter().enumerate() {
        let sym = st.tilde(names[k]);
        let letter = (b'a' + k as u8) as char;
        let mut p = Panel::new(format!("({letter}) {sym}ᵢ"), format!("{sym}ᵢ ({})", units[k]), x, &faults);
        for (i, f) in run.followers.iter().enumerate() {
            let segs = if velocity { &f.nu_tilde[k] } else { &f.eta_tilde[k] };
            p.lines.push(Line::new(colour(i), segs.clone()));
        }
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

/// `f_hat`, `f`: per axis, follower `id`'s estimate and true disturbance, as read for this
/// figure.
pub(in crate::plot) fn disturbance<DB: DrawingBackend>(
    run: &Run,
    id: u32,
    f_hat: &[Vec<Seg>; 6],
    f: &[Vec<Seg>; 6],
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let fh = st.hat("f");
    let mut legend =
        vec![entry(format!("estimate {fh}"), PALETTE[0], Mark::Line), entry("true f", LEADER, Mark::Dashed)];
    legend.extend(fault_legend);
    let what = format!("true disturbance f and estimate {fh} of follower F{id}, body frame (paper Fig. 8/17)");
    let body = frame(root, &title(run, &what), &legend)?;
    let x = run.t_range();
    let axes = ["surge u", "sway v", "heave w", "roll p", "pitch q", "yaw r"];
    let units = ["N", "N", "N", "N·m", "N·m", "N·m"];
    let sub = ["u", "v", "w", "p", "q", "r"];
    for (k, area) in body.split_evenly((2, 3)).iter().enumerate() {
        let letter = (b'a' + k as u8) as char;
        let mut p = Panel::new(
            format!("({letter}) {}", axes[k]),
            format!("f_{}, {fh}_{} ({})", sub[k], sub[k], units[k]),
            x,
            &faults,
        );
        p.lines.push(Line::new(PALETTE[0], f_hat[k].clone()).width(LINE_W));
        p.lines.push(Line::new(LEADER, f[k].clone()).width(3).dashed());
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

pub(in crate::plot) fn gamma_hat<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let g = st.hat("γ");
    let ids = run.ids();
    // The followers usually feel the same f(t): then one ‖f‖ line stands for all.
    let same = run.same_disturbance;
    let mut legend: Vec<Entry> =
        ids.iter().enumerate().map(|(i, id)| entry(format!("{g} F{id}"), colour(i), Mark::Line)).collect();
    if same {
        legend.push(entry("true ‖f‖ (the same for every follower)", LEADER, Mark::Dashed));
    } else {
        legend.extend(ids.iter().enumerate().map(|(i, id)| entry(format!("true ‖f‖ F{id}"), colour(i), Mark::Dashed)));
    }
    legend.extend(fault_legend);
    let what = format!("adaptive bound {g}ᵢ of the AFxDO against the true ‖fᵢ‖ (paper Fig. 9/18)");
    let body = frame(root, &title(run, &what), &legend)?;
    let mut p = Panel::new(String::new(), format!("{g}ᵢ, ‖fᵢ‖ (N, N·m)"), run.t_range(), &faults);
    // Widest first, so that lines lying on each other stay visible as nested bands.
    let n = ids.len() as u32;
    for (i, f) in run.followers.iter().enumerate() {
        let w = LINE_W + 2 * (n - 1 - i as u32).min(3);
        p.lines.push(Line::new(colour(i), f.gamma_hat.clone()).width(w));
    }
    if same {
        if let Some(f) = run.followers.first() {
            p.lines.push(Line::new(LEADER, f.disturbance_norm.clone()).width(3).dashed());
        }
    } else {
        for (i, f) in run.followers.iter().enumerate() {
            p.lines.push(Line::new(colour(i), f.disturbance_norm.clone()).width(3).dashed());
        }
    }
    draw_panel(&body, &p, st)
}

pub(in crate::plot) fn formation_error_fig<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let mut legend = follower_entries(run, "follower F");
    legend.extend(fault_legend);
    let e = st.tilde("η");
    let body = frame(root, &title(run, &format!("formation error norm ‖{e}ᵢ‖ (paper Fig. 12/21)")), &legend)?;
    let areas = body.split_evenly((1, 2));
    for (k, area) in areas.iter().enumerate() {
        let log = k == 1;
        let name = if log { "(b) log scale" } else { "(a) linear scale" };
        let mut p = Panel::new(name.into(), format!("‖{e}ᵢ‖ (m, rad)"), run.t_range(), &faults);
        p.log_y = log;
        p.from_zero = true;
        for (i, f) in run.followers.iter().enumerate() {
            p.lines.push(Line::new(colour(i), f.formation_error.clone()));
        }
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

pub(in crate::plot) fn compare<DB: DrawingBackend>(
    run: &Run,
    other: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
    log: bool,
) -> DResult<DB> {
    let mut all: Vec<&Fault> = run.report.faults.iter().collect();
    all.extend(other.report.faults.iter().filter(|f| !run.report.faults.contains(f)));
    let (mut faults, mut fault_legend) = fault_marks(&all, &[&run.report, &other.report]);
    divergence_mark(&run.report, &mut faults, &mut fault_legend);
    divergence_mark(&other.report, &mut faults, &mut fault_legend);
    let name = |r: &Run| {
        if run.report.controller == other.report.controller {
            let dir = r.dir.path().file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            format!("{} ({dir})", r.report.controller)
        } else {
            r.report.controller.to_string()
        }
    };
    let (ca, cb) = (PALETTE[0], PALETTE[3]);
    let mut legend = vec![entry(name(run), ca, Mark::Line), entry(name(other), cb, Mark::Line)];
    legend.extend(fault_legend);
    let e = st.tilde("η");
    let scale = if log { ", log scale" } else { "" };
    let what = format!(
        "{} vs {}: formation error norm ‖{e}ᵢ‖{scale} (paper Fig. 12/21)",
        run.report.controller, other.report.controller
    );
    let ids = run.ids();
    let shown = shown_followers(ids.len());
    let body = frame(root, &format!("{} — {what}{shown}", run.report.scenario), &legend)?;
    let rows = ids.len().clamp(1, PANEL_FOLLOWERS).div_ceil(2);
    let x0 = run.t_range();
    let x1 = other.t_range();
    let x = (x0.0.min(x1.0), x0.1.max(x1.1));
    for (k, area) in body.split_evenly((rows, 2)).iter().enumerate() {
        let Some(id) = ids.get(k) else { break };
        let mut p = Panel::new(format!("follower F{id}"), format!("‖{e}{}‖ (m, rad)", subscript(*id)), x, &faults);
        p.log_y = log;
        p.from_zero = true;
        let norm = |r: &Run| r.follower(*id).map_or_else(Vec::new, |f| f.formation_error.clone());
        p.lines.push(Line::new(cb, norm(other)).width(3));
        p.lines.push(Line::new(ca, norm(run)).width(3));
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

/// What a figure with a panel per follower says when it shows only the first
/// [`PANEL_FOLLOWERS`]: nothing for a fleet that fits.
pub(in crate::plot) fn shown_followers(followers: usize) -> String {
    if followers > PANEL_FOLLOWERS {
        format!(" (the first {PANEL_FOLLOWERS} of {followers} followers)")
    } else {
        String::new()
    }
}
