//! Thruster forces against their limit (paper Fig. 11/20).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::trajectory::vehicle_colour;
use crate::plot::DResult;
use crate::plot::panel::*;
use crate::plot::run::Run;
use crate::plot::series::Seg;
use crate::plot::style::*;

/// `thrust`: per thruster, follower `id`'s force after the clamp (N), as read for this figure.
pub(in crate::plot) fn thrusters<DB: DrawingBackend>(
    run: &Run,
    id: u32,
    thrust: &[Vec<Seg>; 8],
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let limit = run.thrust_limit;
    let c = vehicle_colour(run, id);
    let mut legend =
        vec![entry("thrust (after the clamp)", c, Mark::Line), entry(format!("±{limit} N limit"), LIMIT, Mark::Dashed)];
    legend.extend(fault_legend);
    let what = format!("thruster forces of follower F{id}: horizontal 1–4, vertical 5–8 (paper Fig. 11/20)");
    let body = frame(root, &title(run, &what), &legend)?;
    let x = run.t_range();
    let areas = body.split_evenly((4, 2));
    for (k, area) in areas.iter().enumerate() {
        // Left column: thrusters 1–4 (horizontal); right column: 5–8 (vertical).
        let thruster = (k % 2) * 4 + k / 2;
        let kind = if thruster < 4 { "horizontal" } else { "vertical" };
        let mut p = Panel::new(format!("T{} ({kind})", thruster + 1), format!("T{} (N)", thruster + 1), x, &faults);
        p.lines.push(Line::new(c, thrust[thruster].clone()));
        p.hlines = vec![(limit, LIMIT), (-limit, LIMIT)];
        p.y = Some((-1.15 * limit, 1.15 * limit));
        draw_panel(area, &p, st)?;
    }
    Ok(())
}
