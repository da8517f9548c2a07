//! `muv plot`: the figures of a run directory (docs/runtime.md §5), mirroring figures 5–12 and 14–21
//! of An et al. (JMSE 2023), written as PNG and SVG into `<run>/figures/`.
//!
//! Everything is read from the run's files: `report.json` (scenario, controller, dt, faults),
//! `states.bin`, `follower-<id>.bin`, `events.bin`, `scenario.toml` and its vehicle file (the
//! thruster limit and the communication graph). The recordings are streamed, never held: each
//! series a figure draws is decimated as it is read to the pixel columns of its panel (per
//! column the first, smallest, largest and last sample; a segment of at most 4 samples per
//! column is kept whole), so that no spike is lost and memory is bounded by the figures'
//! pixels, not by the run's length; the points kept are those the drawing keeps of the whole
//! series, so the figures are the same as from a run held in memory. A trajectory keeps of each
//! vehicle's path only the samples that move it to another pixel (what the drawing keeps).
//! A figure with a panel per follower (inter-event intervals, the comparison, the links) shows
//! the first [`PANEL_FOLLOWERS`] of them and says so in its title. Text uses a bundled DejaVu Sans (no system font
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

//! | file | what |
//! | --- | --- |
//! | [`run`] | the run directory as the figures read it ([`Run`]) |
//! | [`style`] | font sizes, colours, the text of marks |
//! | `series` | time series: split, decimated, bounded, ranged |
//! | `raster` | lines as pixels: clipped, dashed, rasterised |
//! | `panel` | a figure's frame, legend and time-axis panels |
//! | `figures/` | one function per figure (the table of `Fig` says which file is which) |
//! | [`tradeoff`] | the savings-vs-error figure of `muv sweep` |
//! | [`replay`] | recorded against replayed outputs, the figure of `muv replay` |
//! | [`loss`] | the error-vs-loss figure of `muv sweep` (a grid over a loss parameter) |

mod figures;
mod panel;
mod raster;
pub mod run;
mod series;
pub mod style;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use plotters::coord::Shift;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::record::RecordError;
use crate::run_dir::RunDirError;
use figures::{errors, events, links, medium, thrusters, trajectory};
pub use figures::{loss, replay, tradeoff};
pub use run::{Run, Track};
pub use style::PALETTE;
use style::Style;

/// The bundled font (DejaVu Sans, Bitstream Vera licence: `assets/DejaVuSans-LICENSE.txt`).
static FONT_TTF: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
/// The family name the bundled font is registered under.
pub const FAMILY: &str = "sans-serif";
/// A figure with a panel per follower draws at most this many (the first, in report order):
/// 256 panels would be a bitmap of 1600 × 56 580 px (270 MB) that no viewer shows whole.
pub const PANEL_FOLLOWERS: usize = 32;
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
    /// The run directory could not be read otherwise (e.g. its resolved scenario).
    #[error(transparent)]
    RunDir(RunDirError),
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
    pub(crate) fn format(path: &Path, reason: impl ToString) -> Self {
        PlotError::Format { path: path.to_path_buf(), reason: reason.to_string() }
    }
}

impl From<RunDirError> for PlotError {
    fn from(e: RunDirError) -> Self {
        match e {
            RunDirError::NotARun { path, reason } => PlotError::NotARun { path, reason },
            RunDirError::Format { path, reason } | RunDirError::BadReport { path, reason, .. } => {
                PlotError::Format { path, reason }
            }
            RunDirError::Io { path, source } => PlotError::Io { path, source },
            other => PlotError::RunDir(other),
        }
    }
}

impl PlotError {
    /// Whether the user can fix it (exit code 2): a directory that is not a run, or whose
    /// files do not decode.
    pub fn is_usage(&self) -> bool {
        match self {
            PlotError::NotARun { .. } | PlotError::Format { .. } => true,
            PlotError::RunDir(e) => e.is_usage(),
            PlotError::Io { .. } | PlotError::Draw { .. } => false,
        }
    }
}

fn record_err(path: &Path, e: RecordError) -> PlotError {
    match e {
        RecordError::Io { source, .. } | RecordError::NoSpace { source, .. } => {
            PlotError::Io { path: path.to_path_buf(), source }
        }
        RecordError::Format { reason, .. } => PlotError::format(path, reason),
    }
}

/// The figures, in the order they are written; each is `figures/<name>.png` and `.svg`:
///
/// | figure | file stem | paper | drawn by |
/// | --- | --- | --- | --- |
/// | `Traj3d` | `trajectory-3d` | Fig. 5a/14a | `figures/trajectory.rs` |
/// | `TrajXy`, `TrajXz`, `TrajYz` | `trajectory-xy`, `-xz`, `-yz` | Fig. 5b–d/14b–d | `figures/trajectory.rs` |
/// | `EtaErrors` | `position-attitude-errors` | Fig. 6/15 | `figures/errors.rs` |
/// | `NuErrors` | `velocity-errors` | Fig. 7/16 | `figures/errors.rs` |
/// | `Disturbance(id)` | `disturbance-f<id>` | Fig. 8/17 | `figures/errors.rs` |
/// | `GammaHat` | `gamma-hat` | Fig. 9/18 | `figures/errors.rs` |
/// | `FormationError` | `formation-error` | Fig. 12/21 | `figures/errors.rs` |
/// | `Intervals` | `inter-event-intervals` | Fig. 10a/19a | `figures/events.rs` |
/// | `Counts` | `trigger-counts` | Fig. 10b/19b | `figures/events.rs` |
/// | `Thrusters(id)` | `thrusters-f<id>` | Fig. 11/20 | `figures/thrusters.rs` |
/// | `Compare`, `CompareLog` | `compare-formation-error`, `-log` | Fig. 12/21 | `figures/errors.rs` |
/// | `LinkAge` | `link-age` (links not ideal only) | — | `figures/links.rs` |
/// | `LinkMessages` | `link-messages` (links not ideal only) | — | `figures/links.rs` |
/// | `ChannelOccupancy` | `channel-occupancy` (a shared channel only) | — | `figures/medium.rs` |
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
    LinkAge,
    LinkMessages,
    ChannelOccupancy,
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
            Fig::LinkAge => "link-age".into(),
            Fig::LinkMessages => "link-messages".into(),
            Fig::ChannelOccupancy => "channel-occupancy".into(),
        }
    }

    /// Pixel size (PNG) and user units (SVG); `receivers`: the followers with a neighbour.
    fn size(self, followers: usize, receivers: usize) -> (u32, u32) {
        let (followers, receivers) = (followers.min(PANEL_FOLLOWERS), receivers.min(PANEL_FOLLOWERS));
        match self {
            Fig::LinkAge | Fig::LinkMessages => (1800, 260 + 300 * receivers.max(1) as u32),
            Fig::ChannelOccupancy => (1800, 260 + 2 * 300),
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

impl Fig {
    /// The pixel columns of each time-axis panel of the figure, in panel order: what its
    /// series are decimated to as they are read.
    fn panel_columns(self, followers: usize, receivers: usize) -> Vec<usize> {
        let grid = match self {
            Fig::EtaErrors | Fig::NuErrors | Fig::Disturbance(_) => (2, 3),
            Fig::FormationError => (1, 2),
            Fig::Thrusters(_) => (4, 2),
            Fig::Compare | Fig::CompareLog => (followers.clamp(1, PANEL_FOLLOWERS).div_ceil(2), 2),
            Fig::LinkAge | Fig::LinkMessages => (receivers.clamp(1, PANEL_FOLLOWERS), 1),
            Fig::ChannelOccupancy => (2, 1),
            _ => (1, 1),
        };
        panel::panel_columns(self.size(followers, receivers), grid)
    }

    /// The pixel columns of the figure's first panel (of a figure that does not depend on the
    /// fleet's size).
    fn first_panel_columns(self) -> usize {
        self.panel_columns(0, 0).first().copied().unwrap_or(1)
    }
}

/// Writes the figures of the run in `dir` into `dir/figures/` as PNG and SVG and returns the
/// files written. With `compare`, a second run directory (e.g. the NDO-DSC baseline of the same
/// scenario) whose formation-error norms are drawn against this run's (paper Fig. 12/21).
pub fn plot_run(dir: &Path, compare: Option<&Path>) -> Result<Vec<PathBuf>, PlotError> {
    init_font()?;
    let run = Run::load(dir)?;
    let other = compare.map(Run::load).transpose()?;
    let out = run.dir.figures();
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
    if !run.links.is_empty() {
        figs.extend([Fig::LinkAge, Fig::LinkMessages]);
    }
    if !run.transmissions.is_empty() {
        figs.push(Fig::ChannelOccupancy);
    }
    let ctx = Ctx { run: &run, other: other.as_ref() };
    // One job per figure: its PNG, then its SVG, from what it read once.
    let jobs: Vec<(Fig, PathBuf, PathBuf)> = figs
        .iter()
        .map(|f| {
            let name = f.name();
            (*f, out.join(format!("{name}.png")), out.join(format!("{name}.svg")))
        })
        .collect();
    let results: Vec<OnceLock<Result<(), PlotError>>> = jobs.iter().map(|_| OnceLock::new()).collect();
    let next = AtomicUsize::new(0);
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 8);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some((fig, png, svg)) = jobs.get(k) else { break };
                    let _ = results[k].set(render_figure(*fig, &ctx, png, svg));
                }
            });
        }
    });
    let mut written = Vec::with_capacity(2 * jobs.len());
    for ((_, png, svg), result) in jobs.into_iter().zip(results) {
        match result.into_inner() {
            Some(Ok(())) => written.extend([png, svg]),
            Some(Err(e)) => return Err(e),
            None => return Err(PlotError::Draw { path: png, reason: "a drawing thread panicked".into() }),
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

pub(super) type DResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// What a figure of one follower draws of it, streamed from its recordings when the figure is
/// drawn (the other figures' series are read once, by [`Run::load`]).
enum Own {
    None,
    /// Per thruster, its force after the clamp (N).
    Thrusters([Vec<series::Seg>; 8]),
    /// Per axis, the estimate f̂ and the true f (N, N·m).
    Disturbance([Vec<series::Seg>; 6], [Vec<series::Seg>; 6]),
}

impl Own {
    fn load(fig: Fig, run: &Run) -> Result<Own, PlotError> {
        let (dt, x) = (run.dt(), run.t_range());
        let columns = fig.panel_columns(run.followers.len(), 0);
        let reducers = |k: usize| series::Reducer::new(dt, x, columns[k % columns.len()]);
        match fig {
            Fig::Thrusters(id) => {
                let limit = run.thrust_limit;
                // Panel k draws thruster (k % 2)·4 + k / 2 (left 1–4, right 5–8).
                let mut thrust: [series::Reducer; 8] = std::array::from_fn(|t| reducers((t % 4) * 2 + t / 4));
                run.stream_follower(id, |s| {
                    thrust.iter_mut().zip(&s.thrust).for_each(|(r, v)| r.push(s.step, v.clamp(-limit, limit)))
                })?;
                Ok(Own::Thrusters(thrust.map(series::Reducer::finish)))
            }
            Fig::Disturbance(id) => {
                let mut f_hat: [series::Reducer; 6] = std::array::from_fn(reducers);
                let mut f: [series::Reducer; 6] = std::array::from_fn(reducers);
                run.stream_follower(id, |s| f_hat.iter_mut().zip(&s.f_hat).for_each(|(r, v)| r.push(s.step, *v)))?;
                run.stream_states(|s| {
                    if s.id == id {
                        f.iter_mut().zip(&s.disturbance).for_each(|(r, v)| r.push(s.step, *v));
                    }
                });
                if let Some(e) = run.take_failure() {
                    return Err(e);
                }
                Ok(Own::Disturbance(f_hat.map(series::Reducer::finish), f.map(series::Reducer::finish)))
            }
            _ => Ok(Own::None),
        }
    }
}

/// A figure as PNG and SVG, from what it reads once.
fn render_figure(fig: Fig, ctx: &Ctx, png: &Path, svg: &Path) -> Result<(), PlotError> {
    let own = Own::load(fig, ctx.run)?;
    render_file(fig, ctx, &own, png, true)?;
    render_file(fig, ctx, &own, svg, false)
}

fn render_file(fig: Fig, ctx: &Ctx, own: &Own, path: &Path, png: bool) -> Result<(), PlotError> {
    let size = fig.size(ctx.run.followers.len(), links::receivers(ctx.run).len());
    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw { path: path.into(), reason: e.to_string() };
    let drawn = if png {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        render(fig, ctx, own, &root, &Style { bitmap: true }).and_then(|()| root.present()).map_err(|e| draw_err(&e))
    } else {
        let root = SVGBackend::new(path, size).into_drawing_area();
        render(fig, ctx, own, &root, &Style { bitmap: false }).and_then(|()| root.present()).map_err(|e| draw_err(&e))
    };
    // A recording that failed to read while the figure was drawn is the error to report.
    match ctx.run.take_failure() {
        Some(e) => Err(e),
        None => drawn,
    }
}

fn render<DB: DrawingBackend>(
    fig: Fig,
    ctx: &Ctx,
    own: &Own,
    root: &DrawingArea<DB, Shift>,
    st: &Style,
) -> DResult<DB> {
    root.fill(&WHITE)?;
    match (fig, own) {
        (Fig::Disturbance(id), Own::Disturbance(f_hat, f)) => {
            return errors::disturbance(ctx.run, id, f_hat, f, root, st);
        }
        (Fig::Thrusters(id), Own::Thrusters(thrust)) => return thrusters::thrusters(ctx.run, id, thrust, root, st),
        _ => {}
    }
    match fig {
        Fig::Traj3d => trajectory::trajectory_3d(ctx.run, root, st),
        Fig::TrajXy => trajectory::trajectory_2d(ctx.run, root, st, trajectory::Plane::Xy),
        Fig::TrajXz => trajectory::trajectory_2d(ctx.run, root, st, trajectory::Plane::Xz),
        Fig::TrajYz => trajectory::trajectory_2d(ctx.run, root, st, trajectory::Plane::Yz),
        Fig::EtaErrors => errors::error_panels(ctx.run, root, st, false),
        Fig::NuErrors => errors::error_panels(ctx.run, root, st, true),
        Fig::Disturbance(_) | Fig::Thrusters(_) => Ok(()),
        Fig::GammaHat => errors::gamma_hat(ctx.run, root, st),
        Fig::FormationError => errors::formation_error_fig(ctx.run, root, st),
        Fig::Intervals => events::intervals(ctx.run, root, st),
        Fig::Counts => events::counts(ctx.run, root, st),
        Fig::Compare | Fig::CompareLog => match ctx.other {
            Some(other) => errors::compare(ctx.run, other, root, st, fig == Fig::CompareLog),
            None => Ok(()),
        },
        Fig::LinkAge => links::age(ctx.run, root, st),
        Fig::LinkMessages => links::messages(ctx.run, root, st),
        Fig::ChannelOccupancy => medium::occupancy(ctx.run, root, st),
    }
}
