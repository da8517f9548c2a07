//! `muv report DIR…`: the reports of run directories as tables, each read from its report.json
//! or, for a run that was killed before writing one, rebuilt from its recordings; with
//! `--runtime`, what the runs cost and the medians of their repetitions.

use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::output::report::{FaultKind, Report, SCHEMA};
use crate::output::run_dir::{RunDir, RunDirError, Runner};
use crate::output::table::runtime::RuntimeTable;
use crate::output::{comm, table};

/// The report of the run in `dir`: read as [`RunDir::read_report`] reads it, or rebuilt (said on
/// stderr) when its `muv run` launcher or its `muv sim` died before writing it.
pub fn read_or_rebuild(dir: &Path) -> Result<Report, Error> {
    let run_dir = RunDir::new(dir);
    match run_dir.unfinished() {
        Some(Runner::Run) => {
            let report = crate::runtime::launch::rebuild(&run_dir)?;
            eprintln!(
                "{}: no report.json (its launcher did not finish); rebuilt it from the recordings",
                dir.display()
            );
            for w in crate::runtime::launch::warnings(&report) {
                eprintln!("muv: warning: {w}");
            }
            Ok(report)
        }
        Some(Runner::Sim) => {
            let report = crate::sim::rebuild(&run_dir)?;
            let death = report.faults.iter().find(|f| f.kind == FaultKind::PhysicsDeath);
            let when = death.map_or("after its last sample".into(), |f| format!("at t = {} s", f.at_s));
            eprintln!(
                "{}: no report.json (its muv sim was killed {when}); rebuilt it from the recordings",
                dir.display()
            );
            Ok(report)
        }
        None => {
            // Missing (the directory too) or unreadable: `muv report` says it in its own words.
            let bytes = run_dir.report_bytes().map_err(|_| Error::NotAReport {
                path: dir.display().to_string(),
                why: "not a run directory (no report.json)".into(),
            })?;
            // Read as text, bytes that are not UTF-8 replaced: a file cut inside a character is
            // still a broken report, not a missing one, and one with a stray byte in a name prints.
            let text = String::from_utf8_lossy(&bytes);
            run_dir.decode_report(text.as_bytes()).map_err(|e| match e {
                RunDirError::BadReport { path, reason, schema } => not_a_report(&path, schema, reason),
                other => other.into(),
            })
        }
    }
}

/// The error of a `report.json` that does not decode (`reason`): one of another schema (an
/// older muv's) says so and where the changes are listed, rather than which field is missing.
fn not_a_report(path: &Path, schema: Option<String>, reason: String) -> Error {
    let why = match schema {
        Some(schema) if schema != SCHEMA => {
            format!("schema {schema}; this muv reads {SCHEMA} (docs/report.md lists the changes)")
        }
        _ => format!("not a {SCHEMA} file: {reason}"),
    };
    Error::NotAReport { path: path.display().to_string(), why }
}

/// What `muv report` prints for the runs in `dirs`: the communication table (with `markdown`,
/// the results table and, where some run had a thruster fault or a restart, the faults'), then
/// the links' table where some run's links lost or delayed packets and the hosts' where some
/// run had followers on agents.
pub fn tables(dirs: &[PathBuf], markdown: bool) -> Result<String, Error> {
    let reports = dirs.iter().map(|d| read_or_rebuild(d)).collect::<Result<Vec<_>, _>>()?;
    let mut text = if markdown { table::results(&reports) } else { comm::table(&reports) };
    let links = table::links(&reports);
    if !links.is_empty() {
        text += &format!("\nlinks (docs/model.md §10):\n{links}");
    }
    let medium = table::medium(&reports);
    if !medium.is_empty() {
        text += &format!("\nshared channel (docs/model.md §10):\n{medium}");
    }
    let hosts = table::hosts(&reports);
    if !hosts.is_empty() {
        text += &format!("\nhosts (docs/runtime.md §7):\n{hosts}");
    }
    if markdown {
        let named: Vec<(String, &Report)> = dirs.iter().map(|d| name(d)).zip(&reports).collect();
        let faults = table::faults(&named);
        if !faults.is_empty() {
            text += &format!("\nfaults:\n{faults}");
        }
    }
    Ok(text)
}

/// The name of a run directory as the tables show it: its last component.
fn name(dir: &Path) -> String {
    dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// What `muv report --runtime` prints for the runs in `dirs`: a line per run (the loop's wall
/// time, µs per sample, the round trips, the real-time numbers) and, per label of several runs
/// (a directory's name without its trailing `-<digits>`), their median; then the agents' lines
/// where some run had followers on agents ([`RuntimeTable`]). `baseline` (`--baseline`): a
/// label whose median µs per sample a column divides each line's by; one no run has is an
/// error.
pub fn runtime_table(dirs: &[PathBuf], markdown: bool, baseline: Option<&str>) -> Result<String, Error> {
    let reports = dirs.iter().map(|d| read_or_rebuild(d)).collect::<Result<Vec<_>, _>>()?;
    let named: Vec<(String, &Report)> = dirs.iter().map(|d| name(d)).zip(&reports).collect();
    let table = RuntimeTable::new(&named);
    let base = match baseline {
        Some(l) => match table.baseline_us(l) {
            Some(us) => Some((l, us)),
            None => {
                let labels = table.labels().join(", ");
                return Err(Error::NoSuchLabel { flag: "--baseline", label: l.to_string(), labels });
            }
        },
        None => None,
    };
    Ok(table.render(markdown, base))
}
