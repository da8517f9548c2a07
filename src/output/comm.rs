//! Communication load at a glance: the savings of the event trigger against time-triggered
//! transmission (one message per sample), from the monitor's counts of real messages.

use std::fmt::Write;

use crate::report::{FaultKind, Report};
use muv_paper::control::ControllerKind;

/// One follower's line of the savings table.
#[derive(Debug, Clone, PartialEq)]
pub struct CommRow {
    /// Scenario name.
    pub scenario: String,
    /// The law its followers ran.
    pub controller: ControllerKind,
    /// Follower id.
    pub id: u32,
    /// Thrust messages that crossed shared memory (the monitor's count).
    pub messages: u64,
    /// What a time-triggered scheme sends over the same samples.
    pub time_triggered: u64,
    /// 100·(1 − messages/time_triggered), %.
    pub savings_pct: f64,
    /// Inter-event intervals, s: min, mean, max.
    pub intervals_s: [Option<f64>; 3],
    /// Payload bytes sent.
    pub bytes: u64,
}

/// The savings rows of a run.
pub fn rows(report: &Report) -> Vec<CommRow> {
    report
        .followers
        .iter()
        .map(|f| CommRow {
            scenario: report.scenario.clone(),
            controller: report.controller,
            id: f.id,
            messages: f.messages_sent,
            time_triggered: f.steps_run,
            savings_pct: if f.steps_run > 0 {
                100.0 * (1.0 - f.messages_sent as f64 / f.steps_run as f64)
            } else {
                0.0
            },
            intervals_s: [f.inter_event_s.min, f.inter_event_s.mean, f.inter_event_s.max],
            bytes: f.bytes_sent,
        })
        .collect()
}

/// A Markdown table of the savings of several runs, plus their per-service totals; a run that
/// diverged is named under the table, with where and what, and so are followers without a
/// recording (`-` for what only it would say).
pub fn table(reports: &[Report]) -> String {
    let mut s = String::new();
    s += "| scenario | controller | mode | follower | messages | time-triggered | savings % | interval min / mean / max s | bytes |\n";
    s += "|---|---|---|---|---|---|---|---|---|\n";
    let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
    let mut caveat = false;
    for r in reports {
        // A run whose monitor died has the followers' own counts: marked, and said below.
        let mark = if monitor_died(r) { "*" } else { "" };
        caveat |= !mark.is_empty();
        for row in rows(r) {
            // Without its recording a follower's samples are unknown: no savings to show.
            let (time_triggered, savings) =
                match r.followers.iter().any(|f| f.id == row.id && f.recording_missing.is_some()) {
                    true => ("-".to_string(), "-".to_string()),
                    false => (row.time_triggered.to_string(), format!("{:.2}", row.savings_pct)),
                };
            let _ = writeln!(
                s,
                "| {} | {} | {}{mark} | F{} | {} | {} | {} | {} / {} / {} | {} |",
                row.scenario,
                row.controller,
                r.mode,
                row.id,
                row.messages,
                time_triggered,
                savings,
                opt(row.intervals_s[0]),
                opt(row.intervals_s[1]),
                opt(row.intervals_s[2]),
                row.bytes
            );
        }
    }
    // A diverged run's counts end where it stopped: said under the table, never left to be read
    // as a result comparable with the others.
    for r in reports.iter() {
        if let Some(d) = &r.diverged {
            let _ = writeln!(
                s,
                "\n**Diverged:** {} {} ({}): {d}; its numbers cover the samples before.",
                r.scenario, r.controller, r.mode
            );
        }
    }
    s += &crate::table::missing_recordings(reports);
    if caveat {
        s += "\n\\* the monitor process died during this run: its messages are each follower's own count of the \
              commands it sent (the event flags of follower-<i>.bin), not counts of what crossed shared memory.\n";
    }
    s += "\n| run | service | messages | bytes |\n|---|---|---|---|\n";
    for r in reports {
        for (name, c) in &r.messages {
            let _ = writeln!(s, "| {} {} | {} | {} | {} |", r.scenario, r.controller, name, c.count, c.bytes);
        }
    }
    s
}

/// Whether the monitor of a run died before its end (its counts were not its own).
pub fn monitor_died(report: &Report) -> bool {
    report.runtime.as_ref().is_some_and(|r| r.monitor_incomplete)
        || report.faults.iter().any(|f| f.kind == FaultKind::MonitorDeath)
}
