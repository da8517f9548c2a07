//! The run directory of docs/runtime.md §5, shared by `muv sim` and `muv run`.

use std::path::{Path, PathBuf};

use crate::bounds;
use crate::control::ControllerKind;
use crate::error::Error;
use crate::record::{self, RunRecord};
use crate::report::{self, Report, RunInfo};
use crate::topology::Scenario;

/// Name of the vehicle file copied into a run directory.
pub const VEHICLE_FILE: &str = "vehicle.toml";
/// Name of the resolved scenario in a run directory.
pub const SCENARIO_FILE: &str = "scenario.toml";

/// `runs/<scenario>-<controller>-<UTC date-time>` unless the user named one.
pub fn run_dir(out: Option<&Path>, scenario: &Scenario, kind: ControllerKind) -> PathBuf {
    match out {
        Some(dir) => dir.to_path_buf(),
        None => {
            let stamp = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
            let stamp: String = stamp.chars().filter(|c| c.is_ascii_digit()).collect();
            let (date, time) = stamp.split_at(8.min(stamp.len()));
            PathBuf::from("runs").join(format!("{}-{}-{date}-{time}", scenario.file.scenario.name, kind.name()))
        }
    }
}

/// Creates the directory and writes the resolved scenario and the vehicle file into it, so
/// that `muv sim <dir>/scenario.toml` runs the same thing again.
pub fn prepare(dir: &Path, scenario: &Scenario) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
    let s = dir.join(SCENARIO_FILE);
    std::fs::write(&s, scenario.resolved_toml(VEHICLE_FILE)).map_err(Error::io(&s))?;
    let v = dir.join(VEHICLE_FILE);
    std::fs::write(&v, scenario.vehicle_toml()).map_err(Error::io(&v))?;
    Ok(())
}

/// ω of Lemma 2 for the bounds in the report (any value in (0, 1) gives a residual set).
pub const REPORT_OMEGA: f64 = 0.5;

/// Writes the CSV views and `report.json` of a finished (or interrupted) run.
pub fn finish(dir: &Path, scenario: &Scenario, record: &RunRecord, info: &RunInfo) -> Result<Report, Error> {
    record::write_csvs(dir, info.dt, record)?;
    let mut report = report::build(info, record);
    // The proofs' constants measured on a diverged run: over the samples before, as the metrics.
    let before = info.diverged.as_ref().map(|d| record.before(d.step));
    let constants =
        bounds::proof_constants_from_record(scenario, before.as_ref().unwrap_or(record), report::RMS_FROM_S);
    // JSON has no NaN or ∞: bounds that are not all finite numbers (gains at the edge of f64)
    // are left out rather than written as nulls that would read as "no bound".
    report.bounds = Some(bounds::fixed_time_bounds_with(scenario, REPORT_OMEGA, &constants)).filter(|b| b.is_finite());
    write_report(dir, &report)?;
    Ok(report)
}

/// Writes `report.json`.
pub fn write_report(dir: &Path, report: &Report) -> Result<(), Error> {
    let path = dir.join("report.json");
    let json = serde_json::to_string_pretty(report).map_err(|e| Error::Runtime(e.to_string()))?;
    std::fs::write(&path, json + "\n").map_err(Error::io(&path))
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
