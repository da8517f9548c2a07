//! `muv export RUN_DIR --parquet [DIR]`: the run's views as Parquet files, what pandas, polars
//! and MATLAB read for large time series — `states.parquet`, `events.parquet` and one
//! `follower-<id>.parquet` per follower (and `thrusters.parquet` for a run with thruster
//! faults), the columns, their names and their values those of the CSV views (docs/runtime.md
//! §5), typed: t and the quantities as DOUBLE, ids as INT32, sequence numbers as INT64, the
//! alive and event flags as BOOLEAN, an empty CSV cell (the first interval of a process, an age
//! not recorded) as a null.
//!
//! Written from the recordings as they stream (`record::Records`), in row groups of
//! [`ROW_GROUP_ROWS`] rows: memory bounded by one row group of one file, whatever the run's
//! length. The column writer of the `parquet` crate (no arrow), pages compressed with Snappy.

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use parquet::basic::Compression;
use parquet::data_type::{BoolType, DoubleType, Int32Type, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::parser::parse_message_type;

use super::record::{EventRow, RecordError, Records, ThrustRow};
use super::run_dir::{RunDir, RunDirError};
use muv_fleet::engine::StateSample;
use muv_fleet::link::LinkSample;
use muv_paper::control::FollowerSample;

/// Rows of a row group: a file holds at most this many rows of each of its columns in memory
/// (a follower's 42 columns: 22 MB) before it writes them out.
pub const ROW_GROUP_ROWS: usize = 1 << 16;

/// The type of a column.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// DOUBLE, never null.
    F64,
    /// DOUBLE, null where the CSV cell is empty.
    OptF64,
    /// INT32 (ids).
    I32,
    /// INT64 (sequence numbers).
    I64,
    /// BOOLEAN (flags).
    Bool,
}

impl Kind {
    fn schema(self) -> &'static str {
        match self {
            Kind::F64 => "REQUIRED DOUBLE",
            Kind::OptF64 => "OPTIONAL DOUBLE",
            Kind::I32 => "REQUIRED INT32",
            Kind::I64 => "REQUIRED INT64",
            Kind::Bool => "REQUIRED BOOLEAN",
        }
    }
}

/// One column's values of the row group being filled.
#[derive(Debug, Default)]
struct Values {
    f64s: Vec<f64>,
    i32s: Vec<i32>,
    i64s: Vec<i64>,
    bools: Vec<bool>,
    /// Definition levels of an optional column: 1 for a value, 0 for a null.
    defined: Vec<i16>,
}

/// A Parquet file written row by row, a row group at a time.
struct Table {
    path: PathBuf,
    writer: SerializedFileWriter<File>,
    kinds: Vec<Kind>,
    values: Vec<Values>,
    rows: usize,
}

fn parquet_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> RecordError + '_ {
    move |e| RecordError::Format { path: path.display().to_string(), reason: e.to_string() }
}

impl Table {
    /// Creates `path` for the columns (name, type), in order.
    fn create(path: &Path, columns: &[(String, Kind)]) -> Result<Self, RecordError> {
        let fields: String = columns.iter().map(|(name, kind)| format!("{} {name}; ", kind.schema())).collect();
        let schema = parse_message_type(&format!("message muv {{ {fields}}}")).map_err(parquet_err(path))?;
        let props = WriterProperties::builder().set_compression(Compression::SNAPPY).build();
        let file = File::create(path).map_err(|source| RecordError::io(path, source))?;
        let writer = SerializedFileWriter::new(file, Arc::new(schema), Arc::new(props)).map_err(parquet_err(path))?;
        Ok(Table {
            path: path.into(),
            writer,
            kinds: columns.iter().map(|c| c.1).collect(),
            values: columns.iter().map(|_| Values::default()).collect(),
            rows: 0,
        })
    }

    fn f64(&mut self, column: usize, v: f64) {
        self.values[column].f64s.push(v);
    }
    fn f64s(&mut self, first: usize, vs: &[f64]) {
        vs.iter().enumerate().for_each(|(k, v)| self.f64(first + k, *v));
    }
    fn opt(&mut self, column: usize, v: Option<f64>) {
        let c = &mut self.values[column];
        c.defined.push(i16::from(v.is_some()));
        c.f64s.extend(v);
    }
    fn i32(&mut self, column: usize, v: u32) {
        // Ids are at most 1024 (the scenario's limit): they fit.
        self.values[column].i32s.push(v as i32);
    }
    fn i64(&mut self, column: usize, v: u64) {
        self.values[column].i64s.push(v as i64);
    }
    fn bool(&mut self, column: usize, v: bool) {
        self.values[column].bools.push(v);
    }

    /// Ends the row whose columns were set, writing a row group when it is full.
    fn end_row(&mut self) -> Result<(), RecordError> {
        self.rows += 1;
        if self.rows == ROW_GROUP_ROWS { self.flush() } else { Ok(()) }
    }

    /// Writes the rows held as one row group.
    fn flush(&mut self) -> Result<(), RecordError> {
        if self.rows == 0 {
            return Ok(());
        }
        let err = parquet_err(&self.path);
        let mut group = self.writer.next_row_group().map_err(&err)?;
        for (kind, v) in self.kinds.iter().zip(&mut self.values) {
            let Some(mut column) = group.next_column().map_err(&err)? else { break };
            let written = match kind {
                Kind::F64 => column.typed::<DoubleType>().write_batch(&v.f64s, None, None),
                Kind::OptF64 => column.typed::<DoubleType>().write_batch(&v.f64s, Some(&v.defined), None),
                Kind::I32 => column.typed::<Int32Type>().write_batch(&v.i32s, None, None),
                Kind::I64 => column.typed::<Int64Type>().write_batch(&v.i64s, None, None),
                Kind::Bool => column.typed::<BoolType>().write_batch(&v.bools, None, None),
            };
            written.map_err(&err)?;
            column.close().map_err(&err)?;
            *v = Values::default();
        }
        group.close().map_err(&err)?;
        self.rows = 0;
        Ok(())
    }

    /// Writes what is held and the file's footer.
    fn finish(mut self) -> Result<(), RecordError> {
        self.flush()?;
        let err = parquet_err(&self.path);
        self.writer.close().map_err(err)?;
        Ok(())
    }
}

/// Columns of the given type, by name.
fn columns(kind: Kind, names: &[&str]) -> Vec<(String, Kind)> {
    names.iter().map(|n| (n.to_string(), kind)).collect()
}

/// The files written and their rows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParquetSummary {
    /// (file, rows), in the order written.
    pub files: Vec<(PathBuf, u64)>,
}

/// `--parquet DIR`: a new or empty directory, or one that holds only Parquet files (an earlier
/// export, overwritten); a file or a directory of other files is refused, naming the path.
fn check_out(out: &Path) -> Result<(), RunDirError> {
    let usage = |why: String| RunDirError::Output {
        path: out.into(),
        reason: format!("{why}: --parquet DIR must be a new or empty directory"),
    };
    if out.exists() && !out.is_dir() {
        return Err(usage("exists and is not a directory".into()));
    }
    if let Ok(entries) = std::fs::read_dir(out) {
        let others = entries.flatten().filter(|e| e.path().extension().is_none_or(|x| x != "parquet")).count();
        if others > 0 {
            return Err(usage(format!("holds {others} files that are not Parquet files")));
        }
    }
    Ok(())
}

/// Writes the Parquet views of the run in `run` into `out` (the run directory itself when
/// `None`): what its CSV views hold, from its recordings.
pub fn export(run: &RunDir, out: Option<&Path>) -> Result<ParquetSummary, RunDirError> {
    let dir = run.path();
    let report = run.read_report()?;
    let scenario = run.load_scenario()?;
    // Into the run directory (named or not) the views go beside its other files.
    let same = |o: &Path| o.canonicalize().ok().is_some_and(|o| dir.canonicalize().is_ok_and(|d| d == o));
    if let Some(o) = out.filter(|o| !same(o)) {
        check_out(o)?;
    }
    let out = RunDir::new(out.unwrap_or(dir));
    std::fs::create_dir_all(out.path()).map_err(|e| RunDirError::Output {
        path: out.path().into(),
        reason: format!("cannot be created ({e}): --parquet DIR must be a new or empty directory"),
    })?;
    let dt = report.dt;
    let mut summary = ParquetSummary::default();
    let per_sample = scenario.file.followers.len() + 1;
    let path = out.parquet("states");
    summary.files.push((path.clone(), states(&run.states_bin(), &path, dt, per_sample)?));
    let path = out.parquet("events");
    summary.files.push((path.clone(), events(run, &scenario.follower_ids(), &path, dt)?));
    let ages = !scenario.network().is_ideal();
    for f in &scenario.file.followers {
        let neighbours: Vec<u32> = f.neighbours.iter().map(|n| n.id).collect();
        let path = out.parquet(&format!("follower-{}", f.id));
        let rows = follower(run, f.id, ages.then_some(&neighbours[..]), &path, dt)?;
        summary.files.push((path, rows));
    }
    if run.thrusters_bin().is_file() {
        let path = out.parquet("thrusters");
        summary.files.push((path.clone(), thrusters(&run.thrusters_bin(), &path, dt)?));
    }
    Ok(summary)
}

/// `states.parquet`: the columns of states.csv, whole samples only (as states.csv).
fn states(bin: &Path, path: &Path, dt: f64, per_sample: usize) -> Result<u64, RecordError> {
    let mut cols = vec![("t".to_string(), Kind::F64), ("vehicle".into(), Kind::I32), ("alive".into(), Kind::Bool)];
    cols.extend(columns(
        Kind::F64,
        &["x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r", "f_u", "f_v", "f_w", "f_p", "f_q", "f_r"],
    ));
    let mut table = Table::create(path, &cols)?;
    let mut rows = 0;
    let mut push = |table: &mut Table, group: &[StateSample]| -> Result<(), RecordError> {
        for s in group {
            table.f64(0, s.step as f64 * dt);
            table.i32(1, s.id);
            table.bool(2, s.alive);
            table.f64s(3, &s.eta);
            table.f64s(9, &s.nu);
            table.f64s(15, &s.disturbance);
            table.end_row()?;
            rows += 1;
        }
        Ok(())
    };
    // A partial last sample (a physics killed while writing it) is no sample.
    let mut group: Vec<StateSample> = Vec::with_capacity(per_sample);
    for s in Records::<StateSample>::open(bin)? {
        let s = s?;
        if group.first().is_some_and(|g| g.step != s.step) {
            push(&mut table, &group)?;
            group.clear();
        }
        group.push(s);
    }
    if group.len() == per_sample {
        push(&mut table, &group)?;
    }
    table.finish()?;
    Ok(rows)
}

/// `events.parquet`: t, follower, seq and the interval since the follower's previous event
/// (null for the first command of a process), as events.csv; from events.bin, or from the
/// followers' flags when it holds none (a monitor that died; then the events, 24 bytes each,
/// are gathered and sorted in memory).
fn events(run: &RunDir, ids: &[u32], path: &Path, dt: f64) -> Result<u64, RecordError> {
    let mut recorded: Vec<EventRow> = Vec::new();
    let bin = run.events_bin();
    let from_bin = Records::<EventRow>::open(&bin).is_ok_and(|mut r| r.next().is_some());
    if !from_bin {
        for id in ids {
            let log = run.follower_bin(*id);
            if !log.is_file() {
                continue;
            }
            for s in Records::<FollowerSample>::open(&log)? {
                let s = s?;
                if s.event {
                    recorded.push(EventRow::of(*id, &s));
                }
            }
        }
        recorded.sort();
    }
    let mut cols = vec![("t".to_string(), Kind::F64), ("follower".into(), Kind::I32), ("seq".into(), Kind::I64)];
    cols.push(("interval".into(), Kind::OptF64));
    let mut table = Table::create(path, &cols)?;
    let mut last: HashMap<u32, u64> = HashMap::new();
    let mut rows = 0;
    let mut push = |e: &EventRow| -> Result<(), RecordError> {
        table.f64(0, e.step as f64 * dt);
        table.i32(1, e.follower);
        table.i64(2, e.seq);
        // As events.csv: none for the first command of a process (seq 1).
        let previous = last.insert(e.follower, e.step);
        table.opt(3, previous.filter(|_| e.seq != 1).map(|p| (e.step - p) as f64 * dt));
        rows += 1;
        table.end_row()
    };
    if from_bin {
        for e in Records::<EventRow>::open(&bin)? {
            push(&e?)?;
        }
    } else {
        recorded.iter().try_for_each(&mut push)?;
    }
    table.finish()?;
    Ok(rows)
}

/// The names of a follower's columns: those of `follower-<id>.csv`.
const FOLLOWER_COLUMNS: [&str; 39] = [
    "eta_tilde_x",
    "eta_tilde_y",
    "eta_tilde_z",
    "eta_tilde_phi",
    "eta_tilde_theta",
    "eta_tilde_psi",
    "nu_tilde_u",
    "nu_tilde_v",
    "nu_tilde_w",
    "nu_tilde_p",
    "nu_tilde_q",
    "nu_tilde_r",
    "f_hat_u",
    "f_hat_v",
    "f_hat_w",
    "f_hat_p",
    "f_hat_q",
    "f_hat_r",
    "gamma_hat",
    "tau_bar_x",
    "tau_bar_y",
    "tau_bar_z",
    "tau_bar_k",
    "tau_bar_m",
    "tau_bar_n",
    "tau_x",
    "tau_y",
    "tau_z",
    "tau_k",
    "tau_m",
    "tau_n",
    "thrust_1",
    "thrust_2",
    "thrust_3",
    "thrust_4",
    "thrust_5",
    "thrust_6",
    "thrust_7",
    "thrust_8",
];

/// `follower-<id>.parquet`: the columns of `follower-<id>.csv`; with `neighbours` (links not
/// ideal), `age_s_<j>` per neighbour j, the age of j's state the follower used (s; null where
/// links.bin does not say), read from links.bin alongside.
fn follower(run: &RunDir, id: u32, neighbours: Option<&[u32]>, path: &Path, dt: f64) -> Result<u64, RecordError> {
    let mut cols = vec![("t".to_string(), Kind::F64)];
    cols.extend(columns(Kind::F64, &FOLLOWER_COLUMNS));
    cols.push(("event".into(), Kind::Bool));
    cols.push(("seq".into(), Kind::I64));
    let neighbours = neighbours.unwrap_or_default();
    cols.extend(neighbours.iter().map(|j| (format!("age_s_{j}"), Kind::OptF64)));
    let mut table = Table::create(path, &cols)?;
    let log = run.follower_bin(id);
    let mut links = match neighbours.is_empty() || !run.links_bin().is_file() {
        true => None,
        false => Some(Records::<LinkSample>::open(&run.links_bin())?.peekable()),
    };
    // The ages of the sample being written, per neighbour.
    let mut ages: Vec<Option<u64>> = vec![None; neighbours.len()];
    let mut rows = 0;
    let samples = if log.is_file() { Some(Records::<FollowerSample>::open(&log)?) } else { None };
    for s in samples.into_iter().flatten() {
        let s = s?;
        if let Some(links) = links.as_mut() {
            ages.iter_mut().for_each(|a| *a = None);
            ages_at(links, s.step, id, neighbours, &mut ages)?;
        }
        table.f64(0, s.step as f64 * dt);
        table.f64s(1, &s.eta_tilde);
        table.f64s(7, &s.nu_tilde);
        table.f64s(13, &s.f_hat);
        table.f64(19, s.gamma_hat);
        table.f64s(20, &s.tau_bar);
        table.f64s(26, &s.tau);
        table.f64s(32, &s.thrust);
        table.bool(40, s.event);
        table.i64(41, s.seq);
        for (m, age) in ages.iter().enumerate() {
            table.opt(42 + m, age.map(|a| a as f64 * dt));
        }
        rows += 1;
        table.end_row()?;
    }
    table.finish()?;
    Ok(rows)
}

/// Reads links.bin up to sample `step` and sets the ages of the edges into `to` of that sample.
fn ages_at(
    links: &mut std::iter::Peekable<Records<LinkSample>>,
    step: u64,
    to: u32,
    neighbours: &[u32],
    ages: &mut [Option<u64>],
) -> Result<(), RecordError> {
    while let Some(l) = links.next_if(|l| l.as_ref().map_or(true, |l| l.step <= step)) {
        let l = l?;
        if l.step == step
            && l.to == to
            && let Some(m) = neighbours.iter().position(|j| *j == l.from)
        {
            ages[m] = Some(l.age);
        }
    }
    Ok(())
}

/// `thrusters.parquet`: t, follower and the eight applied forces (N), as thrusters.csv.
fn thrusters(bin: &Path, path: &Path, dt: f64) -> Result<u64, RecordError> {
    let mut cols = vec![("t".to_string(), Kind::F64), ("follower".into(), Kind::I32)];
    cols.extend(columns(Kind::F64, &["T1", "T2", "T3", "T4", "T5", "T6", "T7", "T8"]));
    let mut table = Table::create(path, &cols)?;
    let mut rows = 0;
    for r in Records::<ThrustRow>::open(bin)? {
        let r = r?;
        table.f64(0, r.step as f64 * dt);
        table.i32(1, r.follower);
        table.f64s(2, &r.applied);
        rows += 1;
        table.end_row()?;
    }
    table.finish()?;
    Ok(rows)
}
