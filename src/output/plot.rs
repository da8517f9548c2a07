//! `muv plot`: the figures of a run directory (docs/runtime.md §5), mirroring figures 5–12 and 14–21
//! of An et al. (JMSE 2023), written as PNG and SVG into `<run>/figures/`.
//!
//! Everything is read from the run's files: `report.json` (scenario, controller, dt, faults),
//! `states.bin`, `follower-<id>.bin`, `events.bin`, `scenario.toml` and its vehicle file (the
//! thruster limit and the communication graph). Long series are decimated per pixel column
//! (first, minimum, maximum and last sample of each column), so that no peak is lost and a
//! 150 s run draws in a fraction of a second. Text uses a bundled DejaVu Sans (no system font
//! needed). Faults of `report.json` are dashed vertical lines on every time axis, and so is the
//! sample where a run diverged (docs/model.md §5), which every title also names.
//!
//! Whatever the values, a figure costs memory bounded by its pixels: numbers that are not
//! finite are skipped, magnitudes beyond [`PLOT_LIMIT`] are drawn at it, and every line is cut
//! to its drawing area before it is rasterised into a mask of that area's size.
//!
//! Units everywhere: time s, positions m, angles rad, linear velocities m/s, angular velocities
//! rad/s, forces N, moments N·m. Positions are NED: z points down, and every axis showing z is
//! drawn with depth increasing downwards.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::{CoordTranslate, Shift};
use plotters::drawing::DrawingAreaErrorKind;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

use crate::fleet::engine::StateSample;
use crate::fleet::engine::divergence::short_time;
use crate::output::record::{EventRow, RecordError, read_bin};
use crate::output::report::{Fault, FaultKind, Report, formation_error};
use crate::output::run_dir::{SCENARIO_FILE, VEHICLE_FILE};
use crate::paper::control::FollowerSample;

/// The bundled font (DejaVu Sans, Bitstream Vera licence: `assets/DejaVuSans-LICENSE.txt`).
static FONT_TTF: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// The family name the bundled font is registered under.
pub const FAMILY: &str = "sans-serif";
/// Thruster limit when the vehicle file does not give one, N (the paper's ±150 N).
pub const DEFAULT_THRUST_LIMIT: f64 = 150.0;
/// Name of the figure directory inside a run directory.
pub const FIGURES_DIR: &str = "figures";
/// Values are drawn within ±this: an axis over a wider range would overflow f64 when padded
/// or rounded to decades (a diverging run reaches 1e308).
pub const PLOT_LIMIT: f64 = 1e300;

/// A failure to read a run directory or to write its figures. Every variant names the path.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The directory is not a run directory.
    #[error("{}: not a run directory ({reason})", .path.display())]
    NotARun {
        /// The directory.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// The file system said no.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file of the run could not be decoded.
    #[error("{}: {reason}", .path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Drawing or encoding a figure failed.
    #[error("{}: could not draw the figure: {reason}", .path.display())]
    Draw {
        /// The figure file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

impl PlotError {
    fn format(path: &Path, reason: impl ToString) -> Self {
        PlotError::Format { path: path.to_path_buf(), reason: reason.to_string() }
    }
}

fn record_err(path: &Path, e: RecordError) -> PlotError {
    match e {
        RecordError::Io { source, .. } => PlotError::Io { path: path.to_path_buf(), source },
        RecordError::Format { reason, .. } => PlotError::format(path, reason),
    }
}

/// One vehicle's recorded states, in sample order.
#[derive(Debug, Clone, Default)]
pub struct Track {
    /// Vehicle id (0 = leader).
    pub id: u32,
    /// Its samples.
    pub samples: Vec<StateSample>,
}

impl Track {
    /// The sample of step `k`, if recorded.
    fn at(&self, k: u64) -> Option<&StateSample> {
        self.samples.binary_search_by_key(&k, |s| s.step).ok().map(|i| &self.samples[i])
    }
}

/// A run directory, loaded.
#[derive(Debug, Clone)]
pub struct Run {
    /// The directory.
    pub dir: PathBuf,
    /// `report.json`.
    pub report: Report,
    /// Per vehicle, leader first, then in order of appearance in `states.bin`.
    pub tracks: Vec<Track>,
    /// Per follower (report order): its id and its samples.
    pub followers: Vec<(u32, Vec<FollowerSample>)>,
    /// Every transmission, sorted by (step, follower).
    pub events: Vec<EventRow>,
    /// Thruster saturation, N (`thrusters.limit` of the vehicle file, default 150).
    pub thrust_limit: f64,
    /// Communication graph edges (follower, neighbour) from `scenario.toml`.
    pub edges: Vec<(u32, u32)>,
}

impl Run {
    /// Reads a run directory. Fails with [`PlotError::NotARun`] when `dir` has no `report.json`.
    pub fn load(dir: &Path) -> Result<Run, PlotError> {
        if !dir.is_dir() {
            return Err(PlotError::NotARun { path: dir.into(), reason: "no such directory".into() });
        }
        let report_path = dir.join("report.json");
        if !report_path.is_file() {
            return Err(PlotError::NotARun { path: dir.into(), reason: "no report.json".into() });
        }
        let text = std::fs::read_to_string(&report_path)
            .map_err(|source| PlotError::Io { path: report_path.clone(), source })?;
        let report: Report = serde_json::from_str(&text).map_err(|e| PlotError::format(&report_path, e))?;
        if !(report.dt.is_finite() && report.dt > 0.0) {
            return Err(PlotError::format(&report_path, format!("dt = {} is not a positive number", report.dt)));
        }
        let states_path = dir.join("states.bin");
        let states: Vec<StateSample> = read_bin(&states_path).map_err(|e| record_err(&states_path, e))?;
        let mut tracks: Vec<Track> = Vec::new();
        let mut index: BTreeMap<u32, usize> = BTreeMap::new();
        for s in states {
            let i = *index.entry(s.id).or_insert_with(|| {
                tracks.push(Track { id: s.id, samples: Vec::new() });
                tracks.len() - 1
            });
            tracks[i].samples.push(s);
        }
        tracks.sort_by_key(|t| t.id != 0);
        for t in &mut tracks {
            t.samples.sort_by_key(|s| s.step);
        }
        let mut followers = Vec::with_capacity(report.followers.len());
        for f in &report.followers {
            let path = dir.join(format!("follower-{}.bin", f.id));
            let samples: Vec<FollowerSample> = read_bin(&path).map_err(|e| record_err(&path, e))?;
            followers.push((f.id, samples));
        }
        let events_path = dir.join("events.bin");
        let events = if events_path.is_file() {
            read_bin(&events_path).map_err(|e| record_err(&events_path, e))?
        } else {
            derive_events(&followers)
        };
        let (thrust_limit, edges) = scenario_info(dir)?;
        Ok(Run { dir: dir.into(), report, tracks, followers, events, thrust_limit, edges })
    }

    fn dt(&self) -> f64 {
        self.report.dt
    }

    /// The time axis of the run, s.
    fn t_range(&self) -> (f64, f64) {
        let last = self.followers.iter().filter_map(|(_, s)| s.last()).map(|s| s.step).max().unwrap_or(0);
        let end = (last as f64 * self.dt()).max(self.report.duration_s);
        (0.0, if end > 0.0 { end } else { 1.0 })
    }

    fn samples(&self, id: u32) -> &[FollowerSample] {
        self.followers.iter().find(|(i, _)| *i == id).map_or(&[], |(_, s)| s.as_slice())
    }

    fn track(&self, id: u32) -> Option<&Track> {
        self.tracks.iter().find(|t| t.id == id)
    }

    fn ids(&self) -> Vec<u32> {
        self.followers.iter().map(|(id, _)| *id).collect()
    }
}

fn derive_events(followers: &[(u32, Vec<FollowerSample>)]) -> Vec<EventRow> {
    let mut events: Vec<EventRow> = followers
        .iter()
        .flat_map(|(id, s)| s.iter().filter(|s| s.event).map(|s| EventRow { step: s.step, follower: *id, seq: s.seq }))
        .collect();
    events.sort();
    events
}

/// The thruster limit (N) and the graph edges of the run's `scenario.toml`; a missing file or
/// key gives the defaults, a file that is not TOML an error.
fn scenario_info(dir: &Path) -> Result<(f64, Vec<(u32, u32)>), PlotError> {
    let read_table = |path: &Path| -> Result<Option<toml::Table>, PlotError> {
        match std::fs::read_to_string(path) {
            Ok(text) => text.parse::<toml::Table>().map(Some).map_err(|e| PlotError::format(path, e.message())),
            Err(_) => Ok(None),
        }
    };
    let scenario_path = dir.join(SCENARIO_FILE);
    let scenario = read_table(&scenario_path)?;
    let vehicle_name = scenario
        .as_ref()
        .and_then(|t| t.get("scenario"))
        .and_then(|s| s.get("vehicle"))
        .and_then(|v| v.as_str())
        .unwrap_or(VEHICLE_FILE)
        .to_string();
    let vehicle = read_table(&dir.join(vehicle_name))?;
    let limit = vehicle
        .as_ref()
        .and_then(|t| t.get("thrusters"))
        .and_then(|t| t.get("limit"))
        .and_then(|l| l.as_float().or_else(|| l.as_integer().map(|i| i as f64)))
        .filter(|l| l.is_finite() && *l > 0.0)
        .unwrap_or(DEFAULT_THRUST_LIMIT);
    let mut edges = Vec::new();
    let followers = scenario.as_ref().and_then(|t| t.get("follower")).and_then(|f| f.as_array());
    for f in followers.into_iter().flatten() {
        let id = f.get("id").and_then(|v| v.as_integer());
        let neighbours = f.get("neighbours").and_then(|n| n.as_array());
        if let (Some(id), Some(neighbours)) = (id, neighbours) {
            for n in neighbours {
                if let Some(j) = n.get("id").and_then(|v| v.as_integer()) {
                    edges.push((id as u32, j as u32));
                }
            }
        }
    }
    Ok((limit, edges))
}

// ---------------------------------------------------------------------------------------------
// Figures

/// The figures, in the order they are written.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fig {
    Traj3d,
    TrajXy,
    TrajXz,
    TrajYz,
    EtaErrors,
    NuErrors,
    Disturbance(u32),
    GammaHat,
    FormationError,
    Intervals,
    Counts,
    Thrusters(u32),
    Compare,
    CompareLog,
}

impl Fig {
    fn name(self) -> String {
        match self {
            Fig::Traj3d => "trajectory-3d".into(),
            Fig::TrajXy => "trajectory-xy".into(),
            Fig::TrajXz => "trajectory-xz".into(),
            Fig::TrajYz => "trajectory-yz".into(),
            Fig::EtaErrors => "position-attitude-errors".into(),
            Fig::NuErrors => "velocity-errors".into(),
            Fig::Disturbance(id) => format!("disturbance-f{id}"),
            Fig::GammaHat => "gamma-hat".into(),
            Fig::FormationError => "formation-error".into(),
            Fig::Intervals => "inter-event-intervals".into(),
            Fig::Counts => "trigger-counts".into(),
            Fig::Thrusters(id) => format!("thrusters-f{id}"),
            Fig::Compare => "compare-formation-error".into(),
            Fig::CompareLog => "compare-formation-error-log".into(),
        }
    }

    /// Pixel size (PNG) and user units (SVG).
    fn size(self, followers: usize) -> (u32, u32) {
        match self {
            Fig::Traj3d => (1400, 1200),
            Fig::TrajXy | Fig::TrajXz | Fig::TrajYz => (1400, 1050),
            Fig::EtaErrors | Fig::NuErrors | Fig::Disturbance(_) => (1800, 1050),
            Fig::GammaHat | Fig::Counts => (1400, 850),
            Fig::FormationError => (1800, 800),
            Fig::Intervals => (1600, 260 + 220 * followers.max(1) as u32),
            Fig::Thrusters(_) => (1800, 1300),
            Fig::Compare | Fig::CompareLog => {
                let rows = followers.max(1).div_ceil(2) as u32;
                (1800, 200 + 380 * rows)
            }
        }
    }
}

/// Writes the figures of the run in `dir` into `dir/figures/` as PNG and SVG and returns the
/// files written. With `compare`, a second run directory (e.g. the NDO-DSC baseline of the same
/// scenario) whose formation-error norms are drawn against this run's (paper Fig. 12/21).
pub fn plot_run(dir: &Path, compare: Option<&Path>) -> Result<Vec<PathBuf>, PlotError> {
    init_font()?;
    let run = Run::load(dir)?;
    let other = compare.map(Run::load).transpose()?;
    let out = dir.join(FIGURES_DIR);
    std::fs::create_dir_all(&out).map_err(|source| PlotError::Io { path: out.clone(), source })?;
    let ids = run.ids();
    let mut figs = vec![Fig::Traj3d, Fig::TrajXy, Fig::TrajXz, Fig::TrajYz, Fig::EtaErrors, Fig::NuErrors];
    if let Some(first) = ids.iter().copied().find(|i| *i == 1).or(ids.first().copied()) {
        figs.push(Fig::Disturbance(first));
    }
    figs.extend([Fig::GammaHat, Fig::FormationError, Fig::Intervals, Fig::Counts]);
    figs.extend(ids.iter().map(|i| Fig::Thrusters(*i)));
    if other.is_some() {
        figs.extend([Fig::Compare, Fig::CompareLog]);
    }
    let ctx = Ctx { run: &run, other: other.as_ref() };
    let jobs: Vec<(Fig, PathBuf, bool)> = figs
        .iter()
        .flat_map(|f| {
            let name = f.name();
            [(*f, out.join(format!("{name}.png")), true), (*f, out.join(format!("{name}.svg")), false)]
        })
        .collect();
    // Heaviest first, so that the threads finish together.
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by_key(|i| !jobs[*i].2);
    let results: Vec<OnceLock<Result<(), PlotError>>> = jobs.iter().map(|_| OnceLock::new()).collect();
    let next = AtomicUsize::new(0);
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 8);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&i) = order.get(k) else { break };
                    let (fig, path, png) = &jobs[i];
                    let _ = results[i].set(render_file(*fig, &ctx, path, *png));
                }
            });
        }
    });
    let mut written = Vec::with_capacity(jobs.len());
    for ((_, path, _), result) in jobs.into_iter().zip(results) {
        match result.into_inner() {
            Some(Ok(())) => written.push(path),
            Some(Err(e)) => return Err(e),
            None => return Err(PlotError::Draw { path, reason: "a drawing thread panicked".into() }),
        }
    }
    Ok(written)
}

/// Registers the bundled font (once per process) under [`FAMILY`]; every figure of muv draws
/// with it, so that a fresh machine without system fonts draws the same pictures.
pub fn init_font() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT_TTF).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError::format(Path::new("assets/DejaVuSans.ttf"), "the bundled font could not be loaded"))
    }
}

struct Ctx<'a> {
    run: &'a Run,
    other: Option<&'a Run>,
}

type DResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn render_file(fig: Fig, ctx: &Ctx, path: &Path, png: bool) -> Result<(), PlotError> {
    let size = fig.size(ctx.run.followers.len());
    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw { path: path.into(), reason: e.to_string() };
    if png {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        render(fig, ctx, &root, &Style { bitmap: true }).map_err(|e| draw_err(&e))?;
        root.present().map_err(|e| draw_err(&e))
    } else {
        let root = SVGBackend::new(path, size).into_drawing_area();
        render(fig, ctx, &root, &Style { bitmap: false }).map_err(|e| draw_err(&e))?;
        root.present().map_err(|e| draw_err(&e))
    }
}

fn render<DB: DrawingBackend>(fig: Fig, ctx: &Ctx, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
    root.fill(&WHITE)?;
    match fig {
        Fig::Traj3d => trajectory_3d(ctx.run, root, st),
        Fig::TrajXy => trajectory_2d(ctx.run, root, st, Plane::Xy),
        Fig::TrajXz => trajectory_2d(ctx.run, root, st, Plane::Xz),
        Fig::TrajYz => trajectory_2d(ctx.run, root, st, Plane::Yz),
        Fig::EtaErrors => error_panels(ctx.run, root, st, false),
        Fig::NuErrors => error_panels(ctx.run, root, st, true),
        Fig::Disturbance(id) => disturbance(ctx.run, id, root, st),
        Fig::GammaHat => gamma_hat(ctx.run, root, st),
        Fig::FormationError => formation_error_fig(ctx.run, root, st),
        Fig::Intervals => intervals(ctx.run, root, st),
        Fig::Counts => counts(ctx.run, root, st),
        Fig::Thrusters(id) => thrusters(ctx.run, id, root, st),
        Fig::Compare | Fig::CompareLog => match ctx.other {
            Some(other) => compare(ctx.run, other, root, st, fig == Fig::CompareLog),
            None => Ok(()),
        },
    }
}

// ---------------------------------------------------------------------------------------------
// Style

const FS_TITLE: u32 = 30;
const FS_PANEL: u32 = 24;
const FS_AXIS: u32 = 21;
const FS_TICK: u32 = 18;
const FS_LEGEND: u32 = 21;
const LINE_W: u32 = 2;

/// The colours of followers 1, 2, … in every figure.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const LEADER: RGBColor = RGBColor(0, 0, 0);
const GRAY: RGBColor = RGBColor(110, 110, 110);
const LIMIT: RGBColor = RGBColor(200, 0, 0);

fn colour(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// Backend-specific text: plotters' bitmap text ignores glyph bearings, so a combining mark
/// goes before its base letter there (it is then drawn over it) and after it in SVG.
struct Style {
    bitmap: bool,
}

impl Style {
    /// `base` with a combining tilde (U+0303).
    fn tilde(&self, base: &str) -> String {
        self.mark(base, '\u{303}')
    }
    /// `base` with a combining circumflex (U+0302).
    fn hat(&self, base: &str) -> String {
        self.mark(base, '\u{302}')
    }
    fn mark(&self, base: &str, mark: char) -> String {
        let mut chars = base.chars();
        let Some(first) = chars.next() else { return String::new() };
        let rest: String = chars.collect();
        if !self.bitmap {
            return format!("{first}{mark}{rest}");
        }
        // A mark placed at x-height disappears into a tall letter: those get the spacing
        // modifier letter after them instead (f˜ style).
        if first.is_uppercase() || "bdfhkltθδλϑ".contains(first) {
            let spacing = if mark == '\u{303}' { '\u{2dc}' } else { '\u{2c6}' };
            format!("{first}{spacing}{rest}")
        } else {
            format!("{mark}{first}{rest}")
        }
    }
}

/// A number in Unicode subscript digits (η̃₁₂).
fn subscript(n: u32) -> String {
    n.to_string().chars().map(|c| char::from_u32(0x2080 + c.to_digit(10).unwrap_or(0)).unwrap_or(c)).collect()
}

fn title(run: &Run, what: &str) -> String {
    let diverged =
        run.report.diverged.as_ref().map_or(String::new(), |d| format!(" · DIVERGED at t = {} s", short_time(d.at_s)));
    format!("{} · {}{diverged} — {}", run.report.scenario, run.report.controller, what)
}

// ---------------------------------------------------------------------------------------------
// Data helpers

type Seg = Vec<(f64, f64)>;

/// (step, value) points as (t, value) segments, split where samples are missing (a dead
/// follower), t in s.
fn split_series(dt: f64, points: impl Iterator<Item = (u64, f64)>) -> Vec<Seg> {
    let mut segs: Vec<Seg> = Vec::new();
    let mut last: Option<u64> = None;
    for (step, value) in points {
        if last.is_none_or(|l| step != l + 1) {
            segs.push(Vec::new());
        }
        last = Some(step);
        if let Some(seg) = segs.last_mut() {
            // NaN stays NaN (skipped when drawn); ±∞ and huge values are drawn at the limit.
            seg.push((step as f64 * dt, at_limit(value)));
        }
    }
    segs
}

/// A follower's computed series (one value per sample it ran).
fn follower_series(run: &Run, id: u32, f: impl Fn(&FollowerSample) -> f64) -> Vec<Seg> {
    split_series(run.dt(), run.samples(id).iter().map(|s| (s.step, f(s))))
}

/// A vehicle's state series.
fn state_series(run: &Run, id: u32, f: impl Fn(&StateSample) -> f64) -> Vec<Seg> {
    let Some(track) = run.track(id) else { return Vec::new() };
    split_series(run.dt(), track.samples.iter().map(|s| (s.step, f(s))))
}

/// Min/max decimation of a time series into `columns` buckets over `x`: each bucket keeps its
/// first, smallest, largest and last point in time order, so peaks survive and the line stays
/// connected. Non-finite values are dropped.
fn decimate(seg: &[(f64, f64)], x: (f64, f64), columns: usize) -> Seg {
    let columns = columns.max(1);
    if seg.len() <= 4 * columns {
        return seg.iter().copied().filter(|p| p.1.is_finite()).collect();
    }
    let span = (x.1 - x.0).max(f64::MIN_POSITIVE);
    let bucket = |t: f64| (((t - x.0) / span * columns as f64).floor().max(0.0) as usize).min(columns);
    let mut out = Vec::with_capacity(4 * columns + 2);
    let mut i = 0;
    while i < seg.len() {
        let b = bucket(seg[i].0);
        let start = i;
        let (mut lo, mut hi) = (usize::MAX, usize::MAX);
        let mut last = usize::MAX;
        while i < seg.len() && bucket(seg[i].0) == b {
            let y = seg[i].1;
            if y.is_finite() {
                if lo == usize::MAX || y < seg[lo].1 {
                    lo = i;
                }
                if hi == usize::MAX || y > seg[hi].1 {
                    hi = i;
                }
                last = i;
            }
            i += 1;
        }
        let first = (start..i).find(|j| seg[*j].1.is_finite());
        let mut keep: Vec<usize> =
            [first.unwrap_or(usize::MAX), lo, hi, last].into_iter().filter(|j| *j != usize::MAX).collect();
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|j| seg[j]));
    }
    out
}

/// A value as drawn: within ±[`PLOT_LIMIT`], inside every axis fitted to the data (plotters
/// maps a point far outside an axis with an overflowing integer addition); NaN stays NaN.
fn at_limit(v: f64) -> f64 {
    v.clamp(-PLOT_LIMIT, PLOT_LIMIT)
}

fn finite_range<'a>(values: impl IntoIterator<Item = &'a f64>) -> Option<(f64, f64)> {
    values.into_iter().filter(|v| v.is_finite()).map(|v| at_limit(*v)).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A padded axis range around `lo..hi`.
fn padded(r: Option<(f64, f64)>, frac: f64) -> (f64, f64) {
    match r {
        None => (-1.0, 1.0),
        Some((lo, hi)) => {
            let span = hi - lo;
            if span <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
                let d = lo.abs().max(1e-3) * 0.1;
                (lo - d, hi + d)
            } else {
                (lo - frac * span, hi + frac * span)
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Drawing helpers

/// One line of a panel.
struct Line {
    color: RGBColor,
    width: u32,
    dashed: bool,
    segs: Vec<Seg>,
}

impl Line {
    fn new(color: RGBColor, segs: Vec<Seg>) -> Self {
        Line { color, width: LINE_W, dashed: false, segs }
    }
    fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
    fn width(mut self, w: u32) -> Self {
        self.width = w;
        self
    }
}

/// One time-axis panel.
struct Panel {
    title: String,
    y_label: String,
    x: (f64, f64),
    lines: Vec<Line>,
    /// Horizontal reference lines (value, colour), dashed.
    hlines: Vec<(f64, RGBColor)>,
    /// Fixed y range; else fitted to the lines.
    y: Option<(f64, f64)>,
    /// A linear axis fitted to the lines but starting at 0 (norms).
    from_zero: bool,
    log_y: bool,
    /// Faults to mark: (time s, colour).
    faults: Vec<(f64, RGBColor)>,
}

impl Panel {
    fn new(title: String, y_label: String, x: (f64, f64), faults: &[(f64, RGBColor)]) -> Self {
        Panel {
            title,
            y_label,
            x,
            lines: Vec::new(),
            hlines: Vec::new(),
            y: None,
            from_zero: false,
            log_y: false,
            faults: faults.to_vec(),
        }
    }
}

/// Legend sample kinds.
#[derive(Clone, Copy, PartialEq)]
enum Mark {
    Line,
    Dashed,
    Dot,
    Bar,
}

struct Entry {
    label: String,
    color: RGBColor,
    mark: Mark,
}

fn entry(label: impl Into<String>, color: RGBColor, mark: Mark) -> Entry {
    Entry { label: label.into(), color, mark }
}

fn fault_colour(kind: FaultKind) -> RGBColor {
    match kind {
        FaultKind::Kill => RGBColor(200, 0, 0),
        FaultKind::Restart => RGBColor(0, 150, 0),
        _ => RGBColor(90, 0, 130),
    }
}

/// Fault marks (time s, colour) and their legend entries.
fn fault_marks(faults: &[&Fault]) -> (Vec<(f64, RGBColor)>, Vec<Entry>) {
    let marks = faults.iter().filter(|f| f.at_s.is_finite()).map(|f| (f.at_s, fault_colour(f.kind))).collect();
    let entries = faults
        .iter()
        .filter(|f| f.at_s.is_finite())
        .map(|f| entry(format!("{} F{} at {:.2} s", f.kind, f.follower, f.at_s), fault_colour(f.kind), Mark::Dashed))
        .collect();
    (marks, entries)
}

fn run_faults(run: &Run) -> (Vec<(f64, RGBColor)>, Vec<Entry>) {
    let (mut marks, mut entries) = fault_marks(&run.report.faults.iter().collect::<Vec<_>>());
    divergence_mark(&run.report, &mut marks, &mut entries);
    (marks, entries)
}

/// The colour of the line where a run diverged.
const DIVERGED: RGBColor = RGBColor(170, 0, 60);

/// Where `report`'s run diverged, if it did: a mark on every time axis and a legend entry that
/// says what (the numbers after it were never computed).
fn divergence_mark(report: &Report, marks: &mut Vec<(f64, RGBColor)>, entries: &mut Vec<Entry>) {
    if let Some(d) = report.diverged.as_ref().filter(|d| d.at_s.is_finite()) {
        marks.push((d.at_s, DIVERGED));
        entries.push(entry(format!("diverged: {d}"), DIVERGED, Mark::Dashed));
    }
}

/// Fills the figure, draws its title and legend strip and returns the area left for panels.
fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    legend: &[Entry],
) -> Result<DrawingArea<DB, Shift>, DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = root.dim_in_pixel();
    let title_style = font(FS_TITLE).pos(Pos::new(HPos::Center, VPos::Top));
    root.draw(&Text::new(title.to_string(), (w as i32 / 2, 12), title_style))?;
    let body = root.margin(52, 0, 0, 0);
    if legend.is_empty() {
        return Ok(body);
    }
    // Lay the entries out in rows centred on the figure.
    let style = font(FS_LEGEND);
    let sample_w = 44;
    let gap = 28;
    let mut rows: Vec<Vec<(usize, i32)>> = vec![Vec::new()];
    let mut row_w = 0;
    let max_w = w as i32 - 80;
    for (i, e) in legend.iter().enumerate() {
        let (tw, _) = body.estimate_text_size(&e.label, &style)?;
        let ew = sample_w + 8 + tw as i32;
        if row_w > 0 && row_w + gap + ew > max_w {
            rows.push(Vec::new());
            row_w = 0;
        }
        if row_w > 0 {
            row_w += gap;
        }
        if let Some(r) = rows.last_mut() {
            r.push((i, ew));
        }
        row_w += ew;
    }
    let row_h = 32;
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(_, ew)| ew).sum::<i32>() + gap * (row.len() as i32 - 1).max(0);
        let mut x = (w as i32 - total) / 2;
        let y = 6 + r as i32 * row_h + row_h / 2;
        for (i, ew) in row {
            let e = &legend[*i];
            let stroke = e.color.stroke_width(3);
            match e.mark {
                Mark::Line => body.draw(&PathElement::new(vec![(x, y), (x + sample_w, y)], stroke))?,
                Mark::Dashed => {
                    for k in 0..3 {
                        let x0 = x + k * 16;
                        body.draw(&PathElement::new(vec![(x0, y), (x0 + 10, y)], stroke))?;
                    }
                }
                Mark::Dot => body.draw(&Circle::new((x + sample_w / 2, y), 6, e.color.filled()))?,
                Mark::Bar => {
                    body.draw(&Rectangle::new([(x + 8, y - 10), (x + sample_w - 8, y + 10)], e.color.filled()))?
                }
            }
            let ts = style.clone().pos(Pos::new(HPos::Left, VPos::Center));
            body.draw(&Text::new(e.label.clone(), (x + sample_w + 8, y), ts))?;
            x += ew + gap;
        }
    }
    Ok(body.margin(rows.len() as u32 * row_h as u32 + 10, 0, 0, 0))
}

/// Draws a polyline given in `area`'s coordinates, `width` px wide, optionally dashed
/// (`dash` = on, off lengths in px); bitmaps through [`rasterize`].
fn polyline<DB, CT>(
    area: &DrawingArea<DB, CT>,
    pts: &[CT::From],
    color: RGBColor,
    width: u32,
    dash: Option<(f64, f64)>,
    st: &Style,
) -> DResult<DB>
where
    DB: DrawingBackend,
    CT: CoordTranslate,
{
    let base = area.get_base_pixel();
    let raw = area.strip_coord_spec();
    let mut pix: Vec<(i32, i32)> = Vec::with_capacity(pts.len().min(1 << 16));
    for p in pts {
        let q = area.map_coordinate(p);
        let q = (q.0.saturating_sub(base.0), q.1.saturating_sub(base.1));
        if pix.last() != Some(&q) {
            pix.push(q);
        }
    }
    // The area and a margin for the pen: a point far outside (a coordinate maps to up to ±2³¹
    // px) is cut away here, so that what is drawn is bounded by the area, whatever the values.
    let (w, h) = area.dim_in_pixel();
    let m = 2 * width as i32 + 2;
    let rect = Rect { x0: -m, y0: -m, x1: w as i32 + m, y1: h as i32 + m };
    let pieces: Vec<Vec<(i32, i32)>> = clip(&pix, &rect)
        .into_iter()
        .flat_map(|piece| match dash {
            None => vec![piece],
            Some((on, off)) => dashes(&piece, on, off),
        })
        .collect();
    for piece in pieces.into_iter().filter(|p| !p.is_empty()) {
        if st.bitmap {
            for q in rasterize(&piece, width) {
                raw.draw_pixel(q, &color)?;
            }
        } else {
            raw.draw(&PathElement::new(piece, color.stroke_width(width)))?;
        }
    }
    Ok(())
}

/// A rectangle of pixels, bounds included.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
}

impl Rect {
    fn contains(&self, p: (i32, i32)) -> bool {
        (self.x0..=self.x1).contains(&p.0) && (self.y0..=self.y1).contains(&p.1)
    }
}

/// The part of the segment a–b inside `r` (Liang–Barsky), None if there is none.
fn clip_segment(a: (i32, i32), b: (i32, i32), r: &Rect) -> Option<((i32, i32), (i32, i32))> {
    let (x0, y0) = (f64::from(a.0), f64::from(a.1));
    let (dx, dy) = (f64::from(b.0) - x0, f64::from(b.1) - y0);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, x0 - f64::from(r.x0)),
        (dx, f64::from(r.x1) - x0),
        (-dy, y0 - f64::from(r.y0)),
        (dy, f64::from(r.y1) - y0),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| ((x0 + t * dx).round() as i32, (y0 + t * dy).round() as i32);
    Some((if t0 > 0.0 { at(t0) } else { a }, if t1 < 1.0 { at(t1) } else { b }))
}

/// A pixel polyline cut to `r`: the pieces inside it, in order (a polyline inside stays one
/// piece, unchanged).
fn clip(pix: &[(i32, i32)], r: &Rect) -> Vec<Vec<(i32, i32)>> {
    if let [only] = pix {
        return if r.contains(*only) { vec![vec![*only]] } else { Vec::new() };
    }
    let mut out: Vec<Vec<(i32, i32)>> = Vec::new();
    let mut current: Vec<(i32, i32)> = Vec::new();
    for w in pix.windows(2) {
        match clip_segment(w[0], w[1], r) {
            None => out.extend((!current.is_empty()).then(|| std::mem::take(&mut current))),
            Some((a, b)) => {
                if current.last() != Some(&a) {
                    out.extend((!current.is_empty()).then(|| std::mem::take(&mut current)));
                    current.push(a);
                }
                if current.last() != Some(&b) {
                    current.push(b);
                }
                if b != w[1] {
                    out.push(std::mem::take(&mut current));
                }
            }
        }
    }
    out.extend((!current.is_empty()).then_some(current));
    out
}

/// The pixels of a pixel polyline (cut to its area by [`clip`]) drawn with a round pen `width`
/// px wide (Bresenham), each once, in (x, y) order. plotters' own thick lines are mitred
/// polygons that grow spikes at the sharp turns of dense data, and its thin lines drop pixels
/// on short segments. The pen is stamped into a mask of the line's bounding box, so memory is
/// bounded by those pixels however often a dense line passes over them.
fn rasterize(pix: &[(i32, i32)], width: u32) -> Vec<(i32, i32)> {
    let w = width.max(1) as i32;
    let lo = -(w - 1) / 2;
    let r2 = (w as f64 / 2.0 + 0.25).powi(2);
    let c = (w - 1) as f64 / 2.0 + lo as f64;
    let pen: Vec<(i32, i32)> = (lo..lo + w)
        .flat_map(|dx| (lo..lo + w).map(move |dy| (dx, dy)))
        .filter(|(dx, dy)| w < 3 || (*dx as f64 - c).powi(2) + (*dy as f64 - c).powi(2) <= r2)
        .collect();
    let Some(first) = pix.first() else { return Vec::new() };
    let bbox = pix.iter().fold(Rect { x0: first.0, y0: first.1, x1: first.0, y1: first.1 }, |r, p| Rect {
        x0: r.x0.min(p.0),
        y0: r.y0.min(p.1),
        x1: r.x1.max(p.0),
        y1: r.y1.max(p.1),
    });
    let mask = Rect { x0: bbox.x0 - w, y0: bbox.y0 - w, x1: bbox.x1 + w, y1: bbox.y1 + w };
    let (cols, rows) = ((mask.x1 - mask.x0 + 1).max(0) as usize, (mask.y1 - mask.y0 + 1).max(0) as usize);
    // Column-major, so that reading it gives the (x, y) order of a sort.
    let mut set = vec![false; cols * rows];
    let mut stamp = |x: i32, y: i32| {
        for (dx, dy) in &pen {
            let (px, py) = (x + dx, y + dy);
            if mask.contains((px, py)) {
                set[(px - mask.x0) as usize * rows + (py - mask.y0) as usize] = true;
            }
        }
    };
    if let [only] = pix {
        stamp(only.0, only.1);
    }
    for seg in pix.windows(2) {
        let ((mut x, mut y), (x1, y1)) = (seg[0], seg[1]);
        let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
        let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        loop {
            stamp(x, y);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    set.iter()
        .enumerate()
        .filter(|(_, on)| **on)
        .map(|(i, _)| (mask.x0 + (i / rows) as i32, mask.y0 + (i % rows) as i32))
        .collect()
}

/// Cuts a pixel polyline into dashes `on` px long, `off` px apart.
fn dashes(pix: &[(i32, i32)], on: f64, off: f64) -> Vec<Vec<(i32, i32)>> {
    let mut out: Vec<Vec<(i32, i32)>> = Vec::new();
    let (on, off) = (on.max(1.0), off.max(1.0));
    let mut drawing = true;
    let mut left = on;
    let mut current: Vec<(i32, i32)> = pix.first().copied().into_iter().collect();
    for w in pix.windows(2) {
        let (a, b) = ((w[0].0 as f64, w[0].1 as f64), (w[1].0 as f64, w[1].1 as f64));
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        let mut pos = 0.0;
        while len - pos > left {
            pos += left;
            let q = ((a.0 + (b.0 - a.0) * pos / len).round() as i32, (a.1 + (b.1 - a.1) * pos / len).round() as i32);
            if drawing {
                current.push(q);
                out.push(std::mem::take(&mut current));
            } else {
                current = vec![q];
            }
            drawing = !drawing;
            left = if drawing { on } else { off };
        }
        left -= len - pos;
        if drawing {
            current.push(w[1]);
        }
    }
    if drawing && current.len() > 1 {
        out.push(current);
    }
    out
}

fn log_fmt(v: &f64) -> String {
    if *v >= 0.01 && *v < 1000.0 { format!("{v}") } else { format!("{v:.0e}") }
}

fn lin_fmt(v: &f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.to_string() }
    }
}

/// Draws one time-axis panel.
fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel, st: &Style) -> DResult<DB> {
    let mut builder = ChartBuilder::on(area);
    builder.caption(&p.title, font(FS_PANEL)).margin(10).margin_right(24).x_label_area_size(52).y_label_area_size(96);
    if p.log_y {
        let values = p.lines.iter().flat_map(|l| l.segs.iter().flatten()).map(|q| q.1).filter(|v| *v > 0.0);
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (lo, hi) = if lo.is_finite() && hi > lo { (lo, hi) } else { (1e-6, 1.0) };
        // Down to 1e-6 of the largest value at most: below it is numerical noise.
        let lo = lo.max(hi * 1e-7);
        // Whole decades within 1e±300: 10^309 is ∞, and plotters' decades of an infinite axis
        // exhaust memory.
        let exponent = |x: f64| x.log10().clamp(-300.0, 300.0);
        let (lo, hi) = (10f64.powf(exponent(lo).floor()), 10f64.powf(exponent(hi).ceil()));
        let hi = if hi > lo { hi } else { lo * 10.0 };
        let mut chart = builder.build_cartesian_2d(p.x.0..p.x.1, (lo..hi).log_scale())?;
        mesh(&mut chart, p, &log_fmt)?;
        panel_content(&mut chart, p, (lo, hi), st)
    } else {
        let all = p.lines.iter().flat_map(|l| l.segs.iter().flatten()).map(|q| &q.1);
        let range = finite_range(all.chain(p.hlines.iter().map(|h| &h.0)));
        let (lo, hi) = p.y.unwrap_or_else(|| match (p.from_zero, range) {
            (true, Some((_, hi))) if hi > 0.0 => (0.0, hi * 1.05),
            _ => padded(range, 0.05),
        });
        let mut chart = builder.build_cartesian_2d(p.x.0..p.x.1, lo..hi)?;
        // Tick values that are zero up to rounding (−5.6e-17) print as 0.
        let tiny = (hi - lo).abs() * 1e-9;
        let fmt = move |v: &f64| lin_fmt(&if v.abs() < tiny { 0.0 } else { *v });
        mesh(&mut chart, p, &fmt)?;
        panel_content(&mut chart, p, (lo, hi), st)
    }
}

fn mesh<DB, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    p: &Panel,
    y_fmt: &dyn Fn(&f64) -> String,
) -> DResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(p.y_label.as_str())
        .axis_desc_style(font(FS_AXIS))
        .label_style(font(FS_TICK))
        .x_label_formatter(&lin_fmt)
        .y_label_formatter(y_fmt)
        .light_line_style(RGBColor(238, 238, 238))
        .max_light_lines(1)
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(10)
        .y_labels(7)
        .draw()
}

fn panel_content<DB, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    p: &Panel,
    (lo, hi): (f64, f64),
    st: &Style,
) -> DResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let area = chart.plotting_area();
    let columns = area.dim_in_pixel().0 as usize;
    for (y, c) in &p.hlines {
        polyline(area, &[(p.x.0, *y), (p.x.1, *y)], *c, 2, Some((10.0, 6.0)), st)?;
    }
    for line in &p.lines {
        for seg in &line.segs {
            let mut pts = decimate(seg, p.x, columns);
            if p.log_y {
                pts.iter_mut().for_each(|q| q.1 = q.1.max(lo));
            }
            polyline(area, &pts, line.color, line.width, line.dashed.then_some((12.0, 8.0)), st)?;
        }
    }
    for (t, c) in &p.faults {
        polyline(area, &[(*t, lo), (*t, hi)], *c, 2, Some((12.0, 8.0)), st)?;
    }
    Ok(())
}

fn follower_entries(run: &Run, prefix: &str) -> Vec<Entry> {
    run.ids().iter().enumerate().map(|(i, id)| entry(format!("{prefix}{id}"), colour(i), Mark::Line)).collect()
}

// ---------------------------------------------------------------------------------------------
// Trajectories (Fig. 5/14)

#[derive(Clone, Copy, PartialEq)]
enum Plane {
    Xy,
    Xz,
    Yz,
}

/// Times at which the formation is drawn as a snapshot (every quarter of the run), steps.
fn snapshot_steps(run: &Run) -> Vec<u64> {
    let last = run.tracks.iter().filter_map(|t| t.samples.last()).map(|s| s.step).max().unwrap_or(0);
    let mut steps: Vec<u64> = (0..=4).map(|k| last * k / 4).collect();
    steps.dedup();
    steps
}

fn vehicle_label(id: u32) -> String {
    if id == 0 { "leader L0".into() } else { format!("follower F{id}") }
}

fn vehicle_colour(run: &Run, id: u32) -> RGBColor {
    if id == 0 { LEADER } else { colour(run.ids().iter().position(|i| *i == id).unwrap_or(id as usize)) }
}

fn trajectory_legend(run: &Run) -> Vec<Entry> {
    let mut legend: Vec<Entry> =
        run.tracks.iter().map(|t| entry(vehicle_label(t.id), vehicle_colour(run, t.id), Mark::Line)).collect();
    legend.push(entry("start", GRAY, Mark::Dot));
    legend.push(entry("formation every ¼ of the run", GRAY, Mark::Dashed));
    legend
}

fn trajectory_2d<DB: DrawingBackend>(
    run: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
    plane: Plane,
) -> DResult<DB> {
    // (horizontal, vertical) components of η; z is shown as depth (down) by plotting −z.
    let (h, v, name, fig, hl, vl) = match plane {
        Plane::Xy => (0, 1, "x-y plane", "b", "x (m, north)", "y (m, east)"),
        Plane::Xz => (0, 2, "x-z plane", "c", "x (m, north)", "z (m, NED: depth, down)"),
        Plane::Yz => (1, 2, "y-z plane", "d", "y (m, east)", "z (m, NED: depth, down)"),
    };
    let sign = if v == 2 { -1.0 } else { 1.0 };
    let project = |s: &StateSample| (at_limit(s.eta[h]), at_limit(sign * s.eta[v]));
    let body = frame(
        root,
        &title(run, &format!("formation trajectory, {name} (paper Fig. 5{fig}/14{fig})")),
        &trajectory_legend(run),
    )?;
    let all_h: Vec<f64> = run.tracks.iter().flat_map(|t| t.samples.iter().map(|s| s.eta[h])).collect();
    let all_v: Vec<f64> = run.tracks.iter().flat_map(|t| t.samples.iter().map(|s| sign * s.eta[v])).collect();
    let hr = padded(finite_range(all_h.iter()), 0.05);
    let vr = padded(finite_range(all_v.iter()), 0.05);
    let mut chart = ChartBuilder::on(&body)
        .margin(16)
        .margin_right(40)
        .x_label_area_size(56)
        .y_label_area_size(90)
        .build_cartesian_2d(hr.0..hr.1, vr.0..vr.1)?;
    let neg = |x: &f64| lin_fmt(&-*x);
    let vfmt: &dyn Fn(&f64) -> String = if v == 2 { &neg } else { &lin_fmt };
    chart
        .configure_mesh()
        .x_desc(hl)
        .y_desc(vl)
        .axis_desc_style(font(FS_AXIS))
        .label_style(font(FS_TICK))
        .x_label_formatter(&lin_fmt)
        .y_label_formatter(vfmt)
        .light_line_style(RGBColor(238, 238, 238))
        .max_light_lines(1)
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    draw_tracks(chart.plotting_area(), run, project, finite, st)
}

/// Draws the graph edges between vehicles at the snapshot times with `draw`.
/// Every vehicle's path (the points `keep` accepts), the formation's edges at the snapshot
/// times (dashed) and a marker on each vehicle there (filled at t = 0): the trajectory figures
/// in 2-D projections and in 3-D.
fn draw_tracks<DB, CT>(
    area: &DrawingArea<DB, CT>,
    run: &Run,
    project: impl Fn(&StateSample) -> CT::From,
    keep: impl Fn(&CT::From) -> bool,
    st: &Style,
) -> DResult<DB>
where
    DB: DrawingBackend,
    CT: CoordTranslate,
    CT::From: Clone + 'static,
{
    draw_snapshots(run, &project, |pts| {
        if pts.iter().all(&keep) { polyline(area, &pts, GRAY, 2, Some((8.0, 6.0)), st) } else { Ok(()) }
    })?;
    for t in &run.tracks {
        let pts: Vec<CT::From> = t.samples.iter().map(&project).filter(|p| keep(p)).collect();
        let w = if t.id == 0 { 3 } else { LINE_W + 1 };
        polyline(area, &pts, vehicle_colour(run, t.id), w, None, st)?;
    }
    for t in &run.tracks {
        let c = vehicle_colour(run, t.id);
        for k in snapshot_steps(run) {
            if let Some(s) = t.at(k).filter(|s| keep(&project(s))) {
                let start = k == 0;
                let style = if start { c.filled() } else { c.stroke_width(2) };
                area.draw(&Circle::new(project(s), if start { 7 } else { 6 }, style))?;
            }
        }
    }
    Ok(())
}

fn draw_snapshots<C, E>(
    run: &Run,
    project: impl Fn(&StateSample) -> C,
    mut draw: impl FnMut(Vec<C>) -> Result<(), E>,
) -> Result<(), E> {
    for k in snapshot_steps(run) {
        for (i, j) in &run.edges {
            if let (Some(a), Some(b)) = (run.track(*i).and_then(|t| t.at(k)), run.track(*j).and_then(|t| t.at(k))) {
                draw(vec![project(a), project(b)])?;
            }
        }
    }
    Ok(())
}

fn trajectory_3d<DB: DrawingBackend>(run: &Run, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
    let body = frame(root, &title(run, "formation trajectory in x-y-z (paper Fig. 5a/14a)"), &trajectory_legend(run))?;
    // plotters' 3-D axes: X = x (north), Z = y (east), Y (vertical) = −z (up), so depth grows
    // downwards; the tick labels show z itself.
    let range = |f: &dyn Fn(&StateSample) -> f64| {
        let v: Vec<f64> = run.tracks.iter().flat_map(|t| t.samples.iter().map(f)).collect();
        padded(finite_range(v.iter()), 0.04)
    };
    let xr = range(&|s| s.eta[0]);
    let yr = range(&|s| s.eta[1]);
    let zr = range(&|s| -s.eta[2]);
    let mut chart = ChartBuilder::on(&body).margin(40).build_cartesian_3d(xr.0..xr.1, zr.0..zr.1, yr.0..yr.1)?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.25;
        pb.scale = 0.82;
        pb.into_matrix()
    });
    let neg = |v: &f64| lin_fmt(&-*v);
    chart
        .configure_axes()
        .label_style(font(FS_TICK))
        .light_grid_style(RGBColor(232, 232, 232))
        .bold_grid_style(RGBColor(200, 200, 200))
        .axis_panel_style(RGBColor(248, 248, 248))
        .max_light_lines(1)
        .x_formatter(&lin_fmt)
        .y_formatter(&neg)
        .z_formatter(&lin_fmt)
        .draw()?;
    let project = |s: &StateSample| (at_limit(s.eta[0]), at_limit(-s.eta[2]), at_limit(s.eta[1]));
    let area = chart.plotting_area();
    let finite = |p: &(f64, f64, f64)| p.0.is_finite() && p.1.is_finite() && p.2.is_finite();
    draw_tracks(area, run, project, finite, st)?;
    // Axis names beside the axes that carry the tick labels: x along the front edge (at y
    // max), y along the right edge (at x max), z above the vertical edge at (x min, y max).
    let (sx, sy, sz) = (xr.1 - xr.0, yr.1 - yr.0, zr.1 - zr.0);
    let at = |h, v| font(FS_AXIS).pos(Pos::new(h, v));
    area.draw(&Text::new("x (m, north)", ((xr.0 + xr.1) / 2.0, zr.0, yr.1 + 0.24 * sy), at(HPos::Center, VPos::Top)))?;
    area.draw(&Text::new("y (m, east)", (xr.1 + 0.2 * sx, zr.0, (yr.0 + yr.1) / 2.0), at(HPos::Left, VPos::Top)))?;
    area.draw(&Text::new("z (m, NED: down)", (xr.0, zr.1 + 0.04 * sz, yr.1), at(HPos::Center, VPos::Bottom)))?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Errors (Fig. 6/15, 7/16), disturbance (8/17), γ̂ (9/18), formation-error norms (12/21)

fn error_panels<DB: DrawingBackend>(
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

fn disturbance<DB: DrawingBackend>(run: &Run, id: u32, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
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

fn gamma_hat<DB: DrawingBackend>(run: &Run, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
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

fn formation_error_fig<DB: DrawingBackend>(run: &Run, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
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

fn compare<DB: DrawingBackend>(
    run: &Run,
    other: &Run,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
    log: bool,
) -> DResult<DB> {
    let mut all: Vec<&Fault> = run.report.faults.iter().collect();
    all.extend(other.report.faults.iter().filter(|f| !run.report.faults.contains(f)));
    let (mut faults, mut fault_legend) = fault_marks(&all);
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

// ---------------------------------------------------------------------------------------------
// Events (Fig. 10/19)

fn intervals<DB: DrawingBackend>(run: &Run, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
    let (faults, fault_legend) = run_faults(run);
    let mut legend = vec![entry("event: time t_k, value t_k − t_(k−1)", GRAY, Mark::Dot)];
    legend.extend(fault_legend);
    let body = frame(root, &title(run, "inter-event intervals of each follower (paper Fig. 10a/19a)"), &legend)?;
    let dt = run.dt();
    let ids = run.ids();
    let x = run.t_range();
    // The events of each follower and their intervals (not across a restart).
    let per: Vec<Vec<(f64, f64)>> = ids
        .iter()
        .map(|id| {
            let events = run.events.iter().filter(|e| e.follower == *id).map(|e| (e.step, e.seq));
            crate::output::record::intervals(dt, events).into_iter().map(|(k, i)| (k as f64 * dt, i)).collect()
        })
        .collect();
    let ymax = per.iter().flatten().map(|p| p.1).fold(dt, f64::max) * 1.12;
    for (k, area) in body.split_evenly((ids.len().max(1), 1)).iter().enumerate() {
        let Some(id) = ids.get(k) else { break };
        let pts = &per[k];
        let max = pts.iter().map(|p| p.1).fold(0.0, f64::max);
        let events = run.events.iter().filter(|e| e.follower == *id).count();
        let caption = format!("follower F{id}: {events} events, max interval {max:.2} s");
        let mut chart = ChartBuilder::on(area)
            .caption(caption, font(FS_PANEL - 2))
            .margin(6)
            .margin_right(24)
            .x_label_area_size(if k + 1 == ids.len() { 52 } else { 30 })
            .y_label_area_size(96)
            .build_cartesian_2d(x.0..x.1, 0.0..ymax)?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc("interval (s)")
            .axis_desc_style(font(FS_AXIS))
            .label_style(font(FS_TICK))
            .x_label_formatter(&lin_fmt)
            .y_label_formatter(&lin_fmt)
            .light_line_style(RGBColor(238, 238, 238))
            .max_light_lines(1)
            .bold_line_style(RGBColor(210, 210, 210))
            .x_labels(10)
            .y_labels(4);
        if k + 1 == ids.len() {
            mesh.x_desc("event time t (s)");
        }
        mesh.draw()?;
        // One point per pixel column and interval value (intervals are multiples of dt);
        // one stem per column, to the tallest.
        let columns = chart.plotting_area().dim_in_pixel().0.max(1) as f64;
        let col = |t: f64| ((t - x.0) / (x.1 - x.0) * columns).floor() as i64;
        let mut seen = std::collections::BTreeSet::new();
        let mut stems: BTreeMap<i64, (f64, f64)> = BTreeMap::new();
        let mut dots = Vec::new();
        for p in pts {
            let c = col(p.0);
            if seen.insert((c, (p.1 / dt).round() as i64)) {
                dots.push(*p);
            }
            let s = stems.entry(c).or_insert(*p);
            if p.1 > s.1 {
                *s = *p;
            }
        }
        let c = colour(k);
        chart
            .draw_series(stems.values().map(|p| PathElement::new(vec![(p.0, 0.0), *p], c.mix(0.35).stroke_width(1))))?;
        chart.draw_series(dots.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
        for (t, fc) in &faults {
            polyline(chart.plotting_area(), &[(*t, 0.0), (*t, ymax)], *fc, 2, Some((12.0, 8.0)), st)?;
        }
    }
    Ok(())
}

fn counts<DB: DrawingBackend>(run: &Run, root: &DrawingArea<DB, Shift>, _st: &Style) -> DResult<DB> {
    let tt_c = RGBColor(150, 150, 150);
    let et_c = PALETTE[0];
    let legend = vec![
        entry("time-triggered (one transmission per sample run)", tt_c, Mark::Bar),
        entry(format!("event-triggered ({})", run.report.controller), et_c, Mark::Bar),
    ];
    let body = frame(root, &title(run, "triggering numbers per follower (paper Fig. 10b/19b)"), &legend)?;
    let ids = run.ids();
    let data: Vec<(u32, u64, u64)> = ids
        .iter()
        .map(|id| {
            let ran = run.samples(*id).len() as u64;
            let events = run.events.iter().filter(|e| e.follower == *id).count() as u64;
            (*id, ran, events)
        })
        .collect();
    let ymax = data.iter().map(|d| d.1.max(d.2)).max().unwrap_or(1).max(1) as f64 * 1.15;
    let n = ids.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&body)
        .margin(16)
        .margin_right(40)
        .x_label_area_size(56)
        .y_label_area_size(100)
        .build_cartesian_2d(0.5..n + 0.5, 0.0..ymax)?;
    let id_fmt = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 1.0 && i <= n {
            format!("follower F{}", ids[i as usize - 1])
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("transmissions")
        .axis_desc_style(font(FS_AXIS))
        .label_style(font(FS_AXIS))
        .x_labels(ids.len().max(1))
        .x_label_formatter(&id_fmt)
        .y_label_formatter(&|v: &f64| format!("{v:.0}"))
        .light_line_style(RGBColor(238, 238, 238))
        .max_light_lines(1)
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()?;
    let centred = font(FS_TICK).pos(Pos::new(HPos::Center, VPos::Bottom));
    for (k, (_, ran, events)) in data.iter().enumerate() {
        let c = k as f64 + 1.0;
        let (tt, et) = (*ran as f64, *events as f64);
        chart.draw_series([
            Rectangle::new([(c - 0.34, 0.0), (c - 0.02, tt)], tt_c.filled()),
            Rectangle::new([(c + 0.02, 0.0), (c + 0.34, et)], et_c.filled()),
        ])?;
        let saving = if *ran > 0 { 100.0 * (1.0 - et / tt) } else { 0.0 };
        chart.draw_series([
            Text::new(format!("{ran}"), (c - 0.18, tt + ymax * 0.01), centred.clone()),
            Text::new(format!("{events} (−{saving:.1} %)"), (c + 0.18, et + ymax * 0.01), centred.clone()),
        ])?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Thrusters (Fig. 11/20)

fn thrusters<DB: DrawingBackend>(run: &Run, id: u32, root: &DrawingArea<DB, Shift>, st: &Style) -> DResult<DB> {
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
        p.lines.push(Line::new(c, follower_series(run, id, |s| s.thrust[thruster].clamp(-limit, limit))));
        p.hlines = vec![(limit, LIMIT), (-limit, LIMIT)];
        p.y = Some((-1.15 * limit, 1.15 * limit));
        draw_panel(area, &p, st)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_peaks_and_order() {
        let seg: Seg =
            (0..10_000).map(|i| (i as f64 * 0.01, if i == 4321 { 50.0 } else { (i as f64).sin() })).collect();
        let d = decimate(&seg, (0.0, 100.0), 200);
        assert!(d.len() <= 4 * 201);
        assert!(d.iter().any(|p| p.1 == 50.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        let lo = seg.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert!(d.iter().any(|p| p.1 == lo));
    }

    #[test]
    fn padded_ranges_are_never_empty() {
        let (lo, hi) = padded(Some((0.0, 0.0)), 0.05);
        assert!(hi > lo);
        let (lo, hi) = padded(None, 0.05);
        assert!(hi > lo);
    }

    #[test]
    fn far_points_cost_only_the_pixels_of_the_area() {
        // A value near the edge of f64 maps to ±2³¹ px: the line to it is cut at the area.
        let r = Rect { x0: -6, y0: -6, x1: 106, y1: 56 };
        let pieces = clip(&[(10, 10), (i32::MAX, i32::MAX), (20, 20), (i32::MIN, 30)], &r);
        assert!(!pieces.is_empty());
        assert!(pieces.iter().flatten().all(|p| r.contains(*p)), "{pieces:?}");
        let drawn: usize = pieces.iter().map(|p| rasterize(p, 3).len()).sum();
        assert!(drawn < 3 * 113 * 63, "{drawn} pixels");
        // A polyline inside stays one piece, unchanged.
        let inside = vec![(0, 0), (50, 20), (100, 50)];
        assert_eq!(clip(&inside, &r), vec![inside.clone()]);
        // A dense line over the same pixels again and again: each pixel once.
        let zigzag: Vec<(i32, i32)> = (0..10_000).map(|i| (i % 100, if i % 2 == 0 { 0 } else { 50 })).collect();
        let px = rasterize(&zigzag, 2);
        assert!(px.len() <= 103 * 53, "{}", px.len());
        assert!(px.windows(2).all(|w| w[0] < w[1]), "sorted, each pixel once");
    }

    #[test]
    fn subscripts() {
        assert_eq!(subscript(12), "₁₂");
    }

    #[test]
    fn marks_go_before_the_letter_in_bitmaps() {
        assert_eq!(Style { bitmap: true }.tilde("x"), "\u{303}x");
        assert_eq!(Style { bitmap: false }.tilde("x"), "x\u{303}");
    }
}
