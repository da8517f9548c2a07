//! The shared channel (docs/model.md §10; runs with `links.medium = "shared"`, which have
//! `medium.bin`): who transmits when, a lane per vehicle and a bar per transmission, and the
//! share of each second some vehicle was on the air.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::links::sender_colour;
use crate::plot::DResult;
use crate::plot::panel::*;
use crate::plot::run::Run;
use crate::plot::style::*;

/// The vehicles of the run, the leader first: the lanes of `channel-occupancy`, bottom up.
fn lanes(run: &Run) -> Vec<u32> {
    std::iter::once(0).chain(run.ids()).collect()
}

/// `channel-occupancy`: every transmission as a bar on its sender's lane (the leader at 0,
/// follower Fi at its place in the fleet), and below the channel's busy share per second.
pub(in crate::plot) fn occupancy<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let lanes = lanes(run);
    let mut legend: Vec<Entry> = lanes
        .iter()
        .map(|id| {
            entry(if *id == 0 { "leader".to_string() } else { format!("F{id}") }, sender_colour(run, *id), Mark::Bar)
        })
        .collect();
    legend.extend(fault_legend);
    let airtime = run.report.medium.as_ref().map_or(0.0, |m| m.packet_airtime_s);
    let scheme = run.report.medium.as_ref().map_or("?".to_string(), |m| format!("{:?}", m.scheme).to_lowercase());
    let what = format!("shared channel ({scheme}): who transmits when, {airtime:.3} s a packet");
    let body = frame(root, &title(run, &what), &legend)?;
    let x = run.t_range();
    let areas = body.split_evenly((2, 1));
    let mut p = Panel::new(
        format!("transmissions, a bar each ({} in all)", run.transmissions.len()),
        "vehicle (lane; 0 = leader)".into(),
        x,
        &faults,
    );
    p.y = Some((-0.6, lanes.len() as f64 - 0.4));
    for (lane, id) in lanes.iter().enumerate() {
        let bars: Vec<Vec<(f64, f64)>> = run
            .transmissions
            .iter()
            .filter(|t| t.from == *id)
            .map(|t| vec![(t.start_s, lane as f64), (t.end_s, lane as f64)])
            .collect();
        p.lines.push(Line::new(sender_colour(run, *id), bars).width(18));
    }
    draw_panel(&areas[0], &p, st)?;
    let busy = run.busy_bins();
    let mean = if busy.is_empty() { 0.0 } else { busy.iter().map(|b| b.1).sum::<f64>() / busy.len() as f64 };
    let mut p = Panel::new(
        format!("share of each second some vehicle was on the air (mean {mean:.2})"),
        "busy share".into(),
        x,
        &faults,
    );
    p.y = Some((0.0, 1.05));
    let steps: Vec<(f64, f64)> = busy.iter().flat_map(|(s, b)| [(*s as f64, *b), ((*s + 1) as f64, *b)]).collect();
    p.lines.push(Line::new(GRAY, vec![steps]));
    draw_panel(&areas[1], &p, st)
}
