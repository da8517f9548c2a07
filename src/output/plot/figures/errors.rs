//! Errors (paper Fig. 6/15, 7/16), disturbance (8/17), γ̂ (9/18) and formation-error norms
//! (12/21), also against a second run.

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::fleet::engine::StateSample;
use crate::output::plot::DResult;
use crate::output::plot::panel::*;
use crate::output::plot::run::{Run, Track};
use crate::output::plot::series::*;
use crate::output::plot::style::*;
use crate::output::report::{Fault, formation_error};

pub(in crate::output::plot) fn error_panels<DB: DrawingBackend>(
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
        for (i, id) in run.ids().iter().enumerate() {
            let segs = follower_series(run, *id, |s| if velocity { s.nu_tilde[k] } else { s.eta_tilde[k] });
            p.lines.push(Line::new(colour(i), segs));
        }
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

pub(in crate::output::plot) fn disturbance<DB: DrawingBackend>(
    run: &Run,
    id: u32,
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
        p.lines.push(Line::new(PALETTE[0], follower_series(run, id, |s| s.f_hat[k])).width(LINE_W));
        p.lines.push(Line::new(LEADER, state_series(run, id, |s| s.disturbance[k])).width(3).dashed());
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

pub(in crate::output::plot) fn gamma_hat<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let g = st.hat("γ");
    let ids = run.ids();
    // The followers usually feel the same f(t): then one ‖f‖ line stands for all.
    let tracks: Vec<&Track> = ids.iter().filter_map(|id| run.track(*id)).collect();
    let same = tracks.windows(2).all(|w| {
        w[0].samples.len() == w[1].samples.len()
            && w[0].samples.iter().zip(&w[1].samples).all(|(a, b)| a.disturbance == b.disturbance)
    });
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
    for (i, id) in ids.iter().enumerate() {
        let w = LINE_W + 2 * (n - 1 - i as u32).min(3);
        p.lines.push(Line::new(colour(i), follower_series(run, *id, |s| s.gamma_hat)).width(w));
    }
    let norm = |s: &StateSample| s.disturbance.iter().map(|v| v * v).sum::<f64>().sqrt();
    if same {
        if let Some(id) = ids.first() {
            p.lines.push(Line::new(LEADER, state_series(run, *id, norm)).width(3).dashed());
        }
    } else {
        for (i, id) in ids.iter().enumerate() {
            p.lines.push(Line::new(colour(i), state_series(run, *id, norm)).width(3).dashed());
        }
    }
    draw_panel(&body, &p, st)
}

pub(in crate::output::plot) fn formation_error_fig<DB: DrawingBackend>(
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
        for (i, id) in run.ids().iter().enumerate() {
            p.lines.push(Line::new(colour(i), follower_series(run, *id, formation_error)));
        }
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

pub(in crate::output::plot) fn compare<DB: DrawingBackend>(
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
            let dir = r.dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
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
    let body = frame(root, &format!("{} — {what}", run.report.scenario), &legend)?;
    let ids = run.ids();
    let rows = ids.len().max(1).div_ceil(2);
    let x0 = run.t_range();
    let x1 = other.t_range();
    let x = (x0.0.min(x1.0), x0.1.max(x1.1));
    for (k, area) in body.split_evenly((rows, 2)).iter().enumerate() {
        let Some(id) = ids.get(k) else { break };
        let mut p = Panel::new(format!("follower F{id}"), format!("‖{e}{}‖ (m, rad)", subscript(*id)), x, &faults);
        p.log_y = log;
        p.from_zero = true;
        p.lines.push(Line::new(cb, follower_series(other, *id, formation_error)).width(3));
        p.lines.push(Line::new(ca, follower_series(run, *id, formation_error)).width(3));
        draw_panel(area, &p, st)?;
    }
    Ok(())
}
