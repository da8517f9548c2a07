//! The Markdown tables docs/results.md and the README publish, printed by the program (`muv report
//! --markdown`) rather than assembled by scripts, so that a published number is always one a run
//! wrote. [`runtime`]: what runs cost, one line per run and the median of repetitions (`muv
//! report --runtime`).

use std::fmt::Write as _;

pub mod runtime;

use crate::report::Report;

/// One line per follower of every run, in the order given: events, transmission savings, the
/// longest inter-event interval, RMS ‖η̃_i‖ after 20 s, settling time (‖η̃_i‖ < 0.1 from then on)
/// and the final ‖η̃_i‖ (the table of the paper's scenarios in docs/results.md); `–` where a run
/// has no value. A run that diverged is named under the table: its numbers cover the samples
/// before; so are followers without a recording ([`missing_recordings`]).
pub fn results(reports: &[Report]) -> String {
    let mut s = String::from(
        "| scenario | controller | follower | events | savings % | max inter-event s | RMS ‖η̃‖ after 20 s \
         | settling s (‖η̃‖<0.1) | final ‖η̃‖ |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let fixed = |x: Option<f64>, prec: usize| x.map_or("–".to_string(), |v| format!("{v:.prec$}"));
    for r in reports {
        for f in &r.followers {
            // Without its recording a follower's savings are unknown (its events are the monitor's).
            let savings = match f.recording_missing {
                Some(_) => "–".to_string(),
                None => format!("{:.1}", f.savings_pct),
            };
            let _ = writeln!(
                s,
                "| {} | {} | F{} | {} | {} | {} | {} | {} | {} |",
                r.scenario,
                f.program.as_deref().map_or_else(|| r.controller.to_string(), |p| format!("`{p}`")),
                f.id,
                f.events,
                savings,
                fixed(f.inter_event_s.max, 2),
                fixed(f.rms_formation_error_after_20s, 4),
                fixed(f.settling_time_s, 2),
                f.final_formation_error.map_or("–".to_string(), |v| exponent(v, 1)),
            );
        }
    }
    for r in reports {
        if let Some(d) = &r.diverged {
            let _ = writeln!(
                s,
                "\n**Diverged:** {} {} ({}): {d}; its numbers cover the samples before.",
                r.scenario, r.controller, r.mode
            );
        }
    }
    s + &missing_recordings(reports)
}

/// The followers of `reports` whose recordings their run directories do not have, a line per
/// run under a table (nothing when every recording is there).
pub fn missing_recordings(reports: &[Report]) -> String {
    let mut s = String::new();
    for r in reports {
        let missing = r.missing_recordings();
        if !missing.is_empty() {
            let ids: Vec<String> = missing.iter().map(|id| format!("F{id}")).collect();
            let _ = writeln!(
                s,
                "\n**No recording:** {} {} ({}): {} (report.json's `recording_missing` says why); their messages \
                 are the monitor's counts, the numbers of their recordings unknown.",
                r.scenario,
                r.controller,
                r.mode,
                ids.join(", ")
            );
        }
    }
    s
}

/// `v` in scientific notation with `prec` digits after the point and an exponent of at least
/// two digits, as C's `%.*e` writes it (`9.8e-05`; Rust's `{:e}` writes `9.8e-5`).
pub fn exponent(v: f64, prec: usize) -> String {
    let rust = format!("{v:.prec$e}");
    match rust.split_once('e') {
        Some((mantissa, exp)) => {
            let (sign, digits) = exp.strip_prefix('-').map_or(("+", exp), |d| ("-", d));
            format!("{mantissa}e{sign}{digits:0>2}")
        }
        None => rust,
    }
}

/// One line per directed edge j → i of every run whose links are not all ideal (a run whose
/// every packet arrived in its own sample has nothing to say here): packets sent, delivered,
/// dropped and out of range, the longest run of losses, the age of the state the receiver used
/// (mean, p99, max), the load offered against the link's capacity. Empty when every run's
/// links were ideal.
pub fn links(reports: &[Report]) -> String {
    let lossy = |r: &&Report| r.links.iter().any(|l| l.delivered != l.sent || l.age_s.max > 0.0);
    let mut s = String::new();
    for r in reports.iter().filter(lossy) {
        if s.is_empty() {
            s += "| scenario | controller | edge | sent | delivered | dropped | out of range | max consecutive lost \
                  | age mean s | age p99 s | age max s | offered bit/s | capacity bit/s | utilisation |\n\
                  |---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
        }
        for l in &r.links {
            let capacity = if l.bitrate_bps > 0.0 { format!("{:.0}", l.bitrate_bps) } else { "∞".into() };
            let saturated = if l.saturated { " (saturated)" } else { "" };
            let _ = writeln!(
                s,
                "| {} | {} | {} → {} | {} | {} | {} | {} | {} | {:.3} | {:.2} | {:.2} | {:.0} | {capacity} | {:.2}{saturated} |",
                r.scenario,
                r.controller,
                l.from,
                l.to,
                l.sent,
                l.delivered,
                l.dropped,
                l.dropped_out_of_range,
                l.max_consecutive_dropped,
                l.age_s.mean,
                l.age_s.p99,
                l.age_s.max,
                l.offered_bps,
                l.utilisation,
            );
        }
    }
    s
}

/// One line per vehicle of every run whose vehicles shared one channel (`links.medium =
/// "shared"`): its transmissions and airtime, and as a receiver what it lost to collisions
/// and to its own transmissions; the channel's busy share on every line of its run. Empty when
/// no run shared one.
pub fn medium(reports: &[Report]) -> String {
    let mut s = String::new();
    for r in reports {
        let Some(m) = &r.medium else { continue };
        if s.is_empty() {
            s += "| scenario | controller | mac | vehicle | transmissions | airtime s | utilisation \
                  | collisions | half-duplex lost | channel busy |\n\
                  |---|---|---|---|---:|---:|---:|---:|---:|---:|\n";
        }
        for v in &m.vehicles {
            let lost = m.receivers.iter().find(|l| l.id == v.id);
            let (collisions, deaf) = lost.map_or(("–".to_string(), "–".to_string()), |l| {
                (l.collisions.to_string(), l.half_duplex.to_string())
            });
            let mac = match m.scheme {
                muv_fleet::link::mac::MacScheme::None => "none".to_string(),
                muv_fleet::link::mac::MacScheme::Aloha => "aloha".to_string(),
                muv_fleet::link::mac::MacScheme::Tdma => format!("tdma ({:.2} s slots)", m.slot_s),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {mac} | {} | {} | {:.2} | {:.3} | {collisions} | {deaf} | {:.3} |",
                r.scenario, r.controller, v.id, v.transmissions, v.airtime_s, v.utilisation, m.busy_share,
            );
        }
    }
    s
}

/// One line per agent of every run that had followers on other hosts (`muv run --place`,
/// `runtime.hosts`): what crossed each way, the round trip per sample, the real-time misses.
/// Empty when no run had any.
pub fn hosts(reports: &[Report]) -> String {
    let mut s = String::new();
    for r in reports {
        for h in r.runtime.iter().flat_map(|rt| &rt.hosts) {
            if s.is_empty() {
                s += "| scenario | controller | agent (host) | link | followers | messages to / from | kB to / from \
                      | round trip p50 / p99 / max µs | deadline misses |\n\
                      |---|---|---|---|---|---:|---:|---:|---:|\n";
            }
            let ids: Vec<String> = h.followers.iter().map(u32::to_string).collect();
            let [p50, p99, max] = h.round_trip_us;
            let link = match (h.authenticated && h.encrypted, h.agent_insecure) {
                (true, _) => "mutual TLS",
                (false, true) => "TCP, insecure",
                (false, false) => "TCP, loopback",
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} ({}) | {link} | {} | {} / {} | {:.1} / {:.1} | {p50:.0} / {p99:.0} / {max:.0} | {} |",
                r.scenario,
                r.controller,
                h.agent,
                h.host,
                ids.join(", "),
                h.messages_to,
                h.messages_from,
                h.bytes_to as f64 / 1e3,
                h.bytes_from as f64 / 1e3,
                h.deadline_misses,
            );
        }
    }
    s
}

/// One line per follower of every run that had a thruster fault or a restart of its own, with
/// what followed it (`runs`: each report with the name of its run directory, which tells the
/// runs apart): the faults, how the follower allocated (`unaware`, `weighted`, `least-squares`;
/// with several faults, the allocation once they are all active), and from the first thruster
/// fault (or the last restart) on: RMS ‖η̃_i‖, the time until ‖η̃_i‖ < 0.1 to the end, the
/// saturated samples and the largest applied thrust; and the savings over the whole run. Empty
/// when no run had such a fault.
pub fn faults(runs: &[(String, &Report)]) -> String {
    use crate::report::AfterFault;
    let mut s = String::new();
    let fixed = |x: Option<f64>, prec: usize| x.map_or("–".to_string(), |v| format!("{v:.prec$}"));
    let row = |s: &mut String, run: &str, id: u32, what: &str, allocation: &str, a: &AfterFault, savings: f64| {
        if s.is_empty() {
            *s += "| run | follower | faults | allocation | RMS ‖η̃‖ after the fault | settling after the fault s \
                   | saturated samples after | max applied thrust after N | savings % |\n\
                   |---|---|---|---|---:|---:|---:|---:|---:|\n";
        }
        let _ = writeln!(
            s,
            "| {run} | F{id} | {what} | {allocation} | {} | {} | {} | {} | {savings:.1} |",
            fixed(a.rms_formation_error_after, 4),
            fixed(a.settling_after_s, 2),
            a.saturated_steps,
            fixed(a.max_applied_thrust_n, 1),
        );
    };
    for (run, r) in runs {
        for f in &r.followers {
            if let (Some(first), Some(last)) = (
                f.thruster_faults.iter().min_by(|a, b| a.at_s.total_cmp(&b.at_s)),
                f.thruster_faults.iter().max_by(|a, b| a.at_s.total_cmp(&b.at_s)),
            ) {
                let what: Vec<String> = f
                    .thruster_faults
                    .iter()
                    .map(|t| {
                        let mode = t.scale.map_or(t.mode.name().to_string(), |x| format!("{}:{x}", t.mode.name()));
                        let until = t.until_s.map_or(String::new(), |u| format!("–{u}"));
                        format!("T{} {mode} at {}{until} s", t.thruster, t.at_s)
                    })
                    .collect();
                let allocation = if last.spans_6dof {
                    last.allocation.name().to_string()
                } else {
                    format!("{} (does not span 6 DOF)", last.allocation.name())
                };
                row(&mut s, run, f.id, &what.join(", "), &allocation, &first.after, f.savings_pct);
            }
            if let (Some(a), Some(at)) = (&f.after_restart, f.restarted_at_s) {
                let what = match f.died_at_s {
                    Some(d) => format!("killed at {d} s, restarted at {at} s"),
                    None => format!("restarted at {at} s"),
                };
                row(&mut s, run, f.id, &what, "–", a, f.savings_pct);
            }
        }
    }
    s
}

/// The short table printed after a run.
pub fn summary_table(report: &Report) -> String {
    let mut s = format!(
        "{} / {} / {}: {} samples in {:.3} s wall ({:.0}x real time)\n",
        report.scenario, report.controller, report.mode, report.steps, report.wall_s, report.realtime_factor
    );
    if let Some(d) = &report.diverged {
        s += &format!("diverged: {d}; the numbers below cover the samples before\n");
    }
    s += "follower  events  savings%  max interval s  RMS err >20s  settling s  final err\n";
    let opt = |x: Option<f64>, prec: usize| x.map_or("-".to_string(), |v| format!("{v:.prec$}"));
    for f in &report.followers {
        s += &format!(
            "{:>8}  {:>6}  {:>8.2}  {:>14}  {:>12}  {:>10}  {:>9}\n",
            f.id,
            f.events,
            f.savings_pct,
            opt(f.inter_event_s.max, 2),
            opt(f.rms_formation_error_after_20s, 4),
            opt(f.settling_time_s, 2),
            opt(f.final_formation_error, 5),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::exponent;

    #[test]
    fn exponents_as_c_prints_them() {
        assert_eq!(exponent(9.8e-5, 1), "9.8e-05");
        assert_eq!(exponent(1.6e-3, 1), "1.6e-03");
        assert_eq!(exponent(1234.0, 2), "1.23e+03");
        assert_eq!(exponent(1e-123, 0), "1e-123");
        assert_eq!(exponent(f64::INFINITY, 1), "inf");
    }
}
