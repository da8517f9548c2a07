//! The links between vehicles (docs/model.md §10; not in the paper): the age of the state each
//! follower holds of each neighbour over time, and the packets per edge per second. Drawn only
//! for runs whose links are not ideal (they have `links.bin`).
//!
//! One panel per receiving follower, one line per incoming edge, coloured by its sender (the
//! leader black, follower Fj in Fj's colour of every other figure).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::errors::shown_followers;
use crate::plot::panel::*;
use crate::plot::run::Run;
use crate::plot::series::split_series;
use crate::plot::style::*;
use crate::plot::{DResult, PANEL_FOLLOWERS};

/// The colour of sender `id` (0 = the leader), as in the other figures.
pub(super) fn sender_colour(run: &Run, id: u32) -> RGBColor {
    if id == 0 {
        return LEADER;
    }
    run.ids().iter().position(|i| *i == id).map_or(GRAY, colour)
}

fn sender_name(id: u32) -> String {
    if id == 0 { "leader".into() } else { format!("F{id}") }
}

/// The receivers of the run's edges, in scenario order, each with its senders in edge order;
/// the first [`PANEL_FOLLOWERS`] of them (a panel each).
pub(in crate::plot) fn receivers(run: &Run) -> Vec<(u32, Vec<u32>)> {
    let mut all = all_receivers(run);
    all.truncate(PANEL_FOLLOWERS);
    all
}

fn all_receivers(run: &Run) -> Vec<(u32, Vec<u32>)> {
    let edges = run.link_edges();
    let mut out: Vec<(u32, Vec<u32>)> = Vec::new();
    for (from, to) in edges {
        match out.iter_mut().find(|(r, _)| *r == to) {
            Some((_, senders)) => senders.push(from),
            None => out.push((to, vec![from])),
        }
    }
    out
}

/// One legend entry per sender, in id order, then the faults.
fn sender_legend(run: &Run, fault_legend: Vec<Entry>, mark: Mark) -> Vec<Entry> {
    let mut senders: Vec<u32> = run.link_edges().into_iter().map(|(from, _)| from).collect();
    senders.sort_unstable();
    senders.dedup();
    let mut legend: Vec<Entry> =
        senders.iter().map(|j| entry(format!("from {}", sender_name(*j)), sender_colour(run, *j), mark)).collect();
    legend.extend(fault_legend);
    legend
}

/// `link-age`: the age of information, per edge over time: how old (s) the state follower i
/// uses of neighbour j is at every sample (0 with an ideal link).
pub(in crate::plot) fn age<DB: DrawingBackend>(run: &Run, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let legend = sender_legend(run, fault_legend, Mark::Line);
    let what = "age of information: how old the state each follower uses of each neighbour is";
    let body = frame(root, &title(run, &format!("{what}{}", shown_followers(all_receivers(run).len()))), &legend)?;
    let rows = receivers(run);
    let x = run.t_range();
    for (area, (to, senders)) in body.split_evenly((rows.len().max(1), 1)).iter().zip(&rows) {
        let worst = senders.iter().flat_map(|j| run.link_ages(*j, *to)).map(|(_, a)| a).fold(0.0, f64::max);
        let mut p = Panel::new(
            format!("follower F{to}: age of each neighbour's state (max {worst:.2} s)"),
            "age (s)".into(),
            x,
            &faults,
        );
        p.from_zero = true;
        for j in senders {
            let segs = split_series(run.dt(), run.link_ages(*j, *to).into_iter());
            p.lines.push(Line::new(sender_colour(run, *j), segs));
        }
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

/// `link-messages`: packets per edge per second, sent (dashed) and delivered (solid), as steps
/// over each second of the run.
pub(in crate::plot) fn messages<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let mut legend = vec![entry("delivered", GRAY, Mark::Line), entry("sent", GRAY, Mark::Dashed)];
    legend.extend(sender_legend(run, fault_legend, Mark::Bar));
    let what = format!("state packets per edge per second{}", shown_followers(all_receivers(run).len()));
    let body = frame(root, &title(run, &what), &legend)?;
    let rows = receivers(run);
    let x = run.t_range();
    // A step per second: (s, n) and (s + 1, n).
    let steps = |values: Vec<(u64, u64)>| -> Vec<Vec<(f64, f64)>> {
        vec![values.iter().flat_map(|(s, n)| [(*s as f64, *n as f64), ((*s + 1) as f64, *n as f64)]).collect()]
    };
    for (area, (to, senders)) in body.split_evenly((rows.len().max(1), 1)).iter().zip(&rows) {
        let (mut sent, mut delivered) = (0, 0);
        let mut p = Panel::new(String::new(), "packets per second".into(), x, &faults);
        p.from_zero = true;
        for j in senders {
            let bins = run.message_bins(*j, *to);
            sent += bins.iter().map(|b| b.sent).sum::<u64>();
            delivered += bins.iter().map(|b| b.delivered).sum::<u64>();
            let c = sender_colour(run, *j);
            p.lines.push(Line::new(c, steps(bins.iter().map(|b| (b.second, b.sent)).collect())).width(3).dashed());
            p.lines.push(Line::new(c, steps(bins.iter().map(|b| (b.second, b.delivered)).collect())));
        }
        p.title = format!("follower F{to}: packets it was sent and received, per edge ({delivered} of {sent} arrived)");
        draw_panel(area, &p, st)?;
    }
    Ok(())
}
