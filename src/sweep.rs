//! `muv sweep`: a grid of single-process runs of one scenario, in parallel, summarised as a CSV
//! of (parameters, events, savings, RMS error, settling time) and a trade-off figure (mean
//! transmission savings against mean formation error).
//!
//! Every grid point is the scenario with the fixed `--set` overrides and then the point's values
//! applied (so a grid key wins over a `--set` of the same key). Every point is validated before
//! anything runs; a bad key or value stops the sweep with [`Error::Scenario`] (exit code 2).
//! Each point runs its own [`Engine`] in memory, exactly as `muv sim` does, so its numbers are
//! the ones `muv sim --set …` reports and do not depend on the number of threads or on the
//! order in which points are run. At most `jobs` points are in memory at once, and a point
//! keeps only its followers' samples (no states), about 23 MB for a 150 s run of four
//! followers, until its report is built.
//!
//! A point that diverged (docs/model.md §5) is marked (`diverged` in the CSV and the table) and
//! never ranked: its fleet means are empty and the trade-off figure leaves it out, since its
//! numbers cover only the samples before it stopped.
//!
//! The sweep directory holds `sweep.csv` and `tradeoff.png` / `tradeoff.svg`; a grid over a
//! loss parameter (`links.loss_p`, `links.ge_*`, or the same key of a per-edge link: see
//! [`crate::output::plot::loss::is_loss_key`]) adds `error-vs-loss.png` / `.svg`, the mean
//! formation error against the share of packets the links lost (the first such axis is the
//! loss; the other axes make one curve each).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use crate::error::{Error, GridError};
use crate::fleet::engine::{Divergence, Engine, Recorder, StateSample};
use crate::fleet::fault::FaultPlan;
use crate::fleet::scenario::{Override, Scenario};
use crate::output::plot::loss::{self, LossPoint};
use crate::output::plot::tradeoff::{self, TradeoffPoint};
use crate::output::record::RunRecord;
use crate::output::report::{self, FollowerReport};
use crate::output::run_dir::{self, RunDirError};
use crate::paper::control::{ControllerKind, FollowerSample};

/// Name of the CSV file in a sweep directory.
pub const CSV_FILE: &str = "sweep.csv";
/// Stem of the trade-off figure in a sweep directory (`.png` and `.svg`).
pub const FIGURE_STEM: &str = "tradeoff";
/// Stem of the error-vs-loss figure, drawn for a grid over a loss parameter (`.png`, `.svg`).
pub const LOSS_FIGURE_STEM: &str = "error-vs-loss";

/// One axis of the grid: a dotted scenario key and the values it takes, `--grid key=v1,v2,…`.
#[derive(Debug, Clone, PartialEq)]
pub struct GridAxis {
    /// Dotted key of the scenario file, as for `--set` (e.g. `controller.mu1`).
    pub key: String,
    /// The values, parsed as TOML like `--set` values (numbers, booleans, bare words as strings).
    pub values: Vec<toml::Value>,
}

impl FromStr for GridAxis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        const EXPECTED: &str = "expected key=v1,v2,…";
        let (key, raw) = s.split_once('=').ok_or_else(|| format!("`{s}`: {EXPECTED}"))?;
        let key = key.trim();
        if key.is_empty() {
            return Err(format!("`{s}`: empty key ({EXPECTED})"));
        }
        if raw.contains(['[', ']', '{', '}']) {
            return Err(format!(
                "`{s}`: a --grid value cannot be a list or a table ({EXPECTED}); set a fixed list with --set"
            ));
        }
        let mut values = Vec::new();
        for part in raw.split(',') {
            let part = part.trim();
            if part.is_empty() {
                return Err(format!("`{s}`: empty value in the list ({EXPECTED})"));
            }
            // The same parsing as `--set key=value`.
            let o: Override = format!("{key}={part}").parse()?;
            values.push(o.value);
        }
        Ok(GridAxis { key: key.to_string(), values })
    }
}

impl std::fmt::Display for GridAxis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let values: Vec<String> = self.values.iter().map(value_text).collect();
        write!(f, "{}={}", self.key, values.join(","))
    }
}

/// Locks the sweep directory `out`, created if new, and empties it if it holds a previous
/// sweep and `force` says so; refuses a live sweep's directory, a file, and a directory of
/// other files ([`RunDirError`]: exit 2).
fn prepare(out: &Path, force: bool) -> Result<run_dir::DirLock, Error> {
    let (lock, names) = run_dir::DirLock::take(out)?;
    if !names.is_empty() {
        let usage = |reason: String| RunDirError::Unusable { path: out.to_path_buf(), reason };
        let is_sweep = out.join(CSV_FILE).is_file();
        if !force {
            return Err(usage(format!(
                "holds {} files already: give a new directory{}",
                names.len(),
                if is_sweep { ", or --force to replace that sweep" } else { "" }
            ))
            .into());
        }
        if !is_sweep {
            return Err(usage(format!("--force replaces only a sweep directory (one with {CSV_FILE})")).into());
        }
        run_dir::clear(out, names)?;
    }
    Ok(lock)
}

/// A validated `muv sweep` request.
#[derive(Debug, Clone)]
pub struct SweepConfig {
    /// The scenario file.
    pub scenario: PathBuf,
    /// The grid: every combination of the axes' values is one point (the first axis varies
    /// slowest).
    pub grid: Vec<GridAxis>,
    /// Fixed `--set` overrides, applied to every point before the point's values.
    pub overrides: Vec<Override>,
    /// The law of every follower.
    pub controller: ControllerKind,
    /// The sweep directory: new or empty (a previous sweep's is replaced only by
    /// [`run_with`] with `force`, a live sweep's never).
    pub out: PathBuf,
    /// Points run at once; 0 = one per core.
    pub jobs: usize,
    /// No progress bar, no table.
    pub quiet: bool,
    /// Kills and restarts, the same at every point (as `muv sim` applies them).
    pub faults: FaultPlan,
}

/// One grid point's result.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPoint {
    /// Index of the point, 0-based, in grid order (the CSV's `point` column).
    pub index: usize,
    /// The point's value of every grid axis, in axis order.
    pub params: Vec<(String, toml::Value)>,
    /// Per follower, in scenario order: the metrics `muv sim` reports for this point.
    pub followers: Vec<FollowerReport>,
    /// Samples run.
    pub steps: u64,
    /// Wall-clock time of the point's run, s.
    pub wall_s: f64,
    /// Why the run stopped before its end, when it failed; the metrics are then those of the
    /// samples run.
    pub error: Option<String>,
    /// Where the run diverged, if it did: it stopped there, its follower metrics cover the
    /// samples before, and it has no fleet means (it is never ranked).
    pub diverged: Option<crate::output::report::Diverged>,
    /// What each directed edge's link did (docs/model.md §10); with ideal links every packet
    /// arrives in its own sample.
    pub links: Vec<crate::output::report::LinkReport>,
    /// Whether every link of the point was ideal: then the link columns are left out.
    pub ideal_links: bool,
    /// What the shared channel did, when the point's vehicles shared one: then the channel's
    /// columns are added.
    pub medium: Option<crate::output::report::MediumReport>,
    /// Per follower, in scenario order: (RMS ‖η̃‖ after 20 s, settling time s) of the formation
    /// error computed from the true states (`TrueFormation`), where the followers' own are
    /// computed from the states they received.
    pub true_formation: Vec<(Option<f64>, Option<f64>)>,
}

impl SweepPoint {
    /// The overrides that reproduce this point with `muv sim --set …`: the fixed ones, then the
    /// point's values.
    pub fn overrides(&self, fixed: &[Override]) -> Vec<Override> {
        let mut all = fixed.to_vec();
        all.extend(self.params.iter().map(|(key, value)| Override { key: key.clone(), value: value.clone() }));
        all
    }

    /// `key=value` of every axis, comma-separated.
    pub fn label(&self) -> String {
        self.params.iter().map(|(k, v)| format!("{k}={}", value_text(v))).collect::<Vec<_>>().join(", ")
    }

    /// State packets sent per edge, the mean over the edges.
    pub fn packets_per_edge(&self) -> Option<f64> {
        (!self.links.is_empty())
            .then(|| self.links.iter().map(|l| l.sent as f64).sum::<f64>() / self.links.len() as f64)
    }

    /// The share of the packets sent that arrived, over every edge, %.
    pub fn delivered_pct(&self) -> Option<f64> {
        let sent: u64 = self.links.iter().map(|l| l.sent).sum();
        (sent > 0).then(|| 100.0 * self.links.iter().map(|l| l.delivered).sum::<u64>() as f64 / sent as f64)
    }

    /// The share of the packets sent that were lost, over every edge, %: by the loss model,
    /// out of range, replaced while waiting on a busy `latest` link, or on a shared channel
    /// to a collision or to the receiver's own transmission (packets still under way at the
    /// end are neither).
    pub fn lost_pct(&self) -> Option<f64> {
        let sent: u64 = self.links.iter().map(|l| l.sent).sum();
        let lost: u64 =
            self.links.iter().map(|l| l.dropped + l.dropped_out_of_range + l.collisions + l.half_duplex).sum();
        (sent > 0).then(|| 100.0 * lost as f64 / sent as f64)
    }

    /// Shared channel: the share of the packets sent that were lost to collisions and to the
    /// receivers' own transmissions, over every edge, %.
    pub fn collided_pct(&self) -> Option<f64> {
        let sent: u64 = self.links.iter().map(|l| l.sent).sum();
        let lost: u64 = self.links.iter().map(|l| l.collisions + l.half_duplex).sum();
        (sent > 0 && self.medium.is_some()).then(|| 100.0 * lost as f64 / sent as f64)
    }

    /// Shared channel: the share of the run some transmission was on the air, %.
    pub fn busy_pct(&self) -> Option<f64> {
        self.medium.as_ref().map(|m| 100.0 * m.busy_share)
    }

    /// The largest 99th percentile of the age of information over the edges, s.
    pub fn age_p99_max(&self) -> Option<f64> {
        self.links.iter().map(|l| l.age_s.p99).reduce(f64::max)
    }

    /// The follower with this id.
    pub fn follower(&self, id: u32) -> Option<&FollowerReport> {
        self.followers.iter().find(|f| f.id == id)
    }

    /// The followers whose means rank the point: none for a diverged point (a run cut short
    /// would rank as saving nearly every transmission).
    fn ranked(&self) -> &[FollowerReport] {
        if self.diverged.is_some() { &[] } else { &self.followers }
    }

    /// Mean number of events (transmissions) over the followers; `None` without followers or
    /// for a diverged point.
    pub fn events_mean(&self) -> Option<f64> {
        mean(self.ranked().iter().map(|f| Some(f.events as f64)))
    }

    /// Mean transmission savings over the followers, %; `None` for a diverged point.
    pub fn savings_pct_mean(&self) -> Option<f64> {
        mean(self.ranked().iter().map(|f| Some(f.savings_pct)))
    }

    /// Mean over the followers of the RMS ‖η̃_i‖ after 20 s (m and rad mixed, as η̃ is); `None`
    /// if any follower has none (a run of at most 20 s) and for a diverged point.
    pub fn rms_mean(&self) -> Option<f64> {
        mean(self.ranked().iter().map(|f| f.rms_formation_error_after_20s))
    }

    /// Mean settling time over the followers, s; `None` if any follower never settles and for
    /// a diverged point.
    pub fn settling_mean(&self) -> Option<f64> {
        mean(self.ranked().iter().map(|f| f.settling_time_s))
    }

    /// Mean over the followers of the RMS of the true formation error after 20 s (from the
    /// true states, not the received ones), m; `None` for a diverged point.
    pub fn true_rms_mean(&self) -> Option<f64> {
        if self.diverged.is_some() { None } else { mean(self.true_formation.iter().map(|t| t.0)) }
    }

    /// Mean over the followers of the settling time of the true formation error, s; `None` if
    /// any follower's never settles and for a diverged point.
    pub fn true_settling_mean(&self) -> Option<f64> {
        if self.diverged.is_some() { None } else { mean(self.true_formation.iter().map(|t| t.1)) }
    }
}

/// What a finished sweep leaves.
#[derive(Debug, Clone)]
pub struct SweepOutcome {
    /// The sweep directory.
    pub dir: PathBuf,
    /// `<dir>/sweep.csv`.
    pub csv: PathBuf,
    /// `<dir>/tradeoff.png`.
    pub png: PathBuf,
    /// `<dir>/tradeoff.svg`.
    pub svg: PathBuf,
    /// `<dir>/error-vs-loss.png` and `.svg`, when the grid varies a loss parameter.
    pub loss_figure: Option<(PathBuf, PathBuf)>,
    /// The grid's keys, in axis order (the CSV's and the Markdown table's first columns).
    pub keys: Vec<String>,
    /// The follower ids of the CSV's per-follower columns, in order.
    pub follower_ids: Vec<u32>,
    /// Every point run, in grid order: all of them unless the sweep was interrupted.
    pub points: Vec<SweepPoint>,
    /// The points of the grid.
    pub total: usize,
    /// Stopped by a signal before every point ran: `points` are those that did (a point that
    /// had started ran to its end).
    pub interrupted: bool,
    /// Wall-clock time of the whole sweep (validation, runs, CSV and figure), s.
    pub wall_s: f64,
}

/// `runs/sweep-<scenario file stem>-<UTC date>-<time>`, the default sweep directory.
pub fn default_out(scenario: &Path) -> PathBuf {
    let stem = scenario.file_stem().map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned());
    let stamp = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
    let stamp: String = stamp.chars().filter(|c| c.is_ascii_digit()).collect();
    let (date, time) = stamp.split_at(8.min(stamp.len()));
    PathBuf::from("runs").join(format!("sweep-{stem}-{date}-{time}"))
}

/// Every point of the grid, in order (the first axis varies slowest): each a list of
/// (key, value), one per axis. An empty grid has one point with no values.
pub fn grid_points(grid: &[GridAxis]) -> Vec<Vec<(String, toml::Value)>> {
    let mut points: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
    for axis in grid {
        points = points
            .iter()
            .flat_map(|p| {
                axis.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push((axis.key.clone(), v.clone()));
                    q
                })
            })
            .collect();
    }
    points
}

/// Runs the sweep: validates every point, runs them on `jobs` threads, writes `sweep.csv` and
/// the trade-off figure into `cfg.out`. `stop` (raised by Ctrl-C, SIGTERM or SIGHUP in `muv
/// sweep`) starts no further point: the points running finish, and the CSV and the figures hold
/// the points done ([`SweepOutcome::interrupted`]).
pub fn run(cfg: &SweepConfig, stop: &AtomicBool) -> Result<SweepOutcome, Error> {
    run_with(cfg, false, stop)
}

/// [`run`], with `force` replacing a previous sweep's directory (one with `sweep.csv`): the
/// rules of a run directory (`RunDir::prepare`), so that no sweep mixes its files with another's
/// and none replaces a live one.
pub fn run_with(cfg: &SweepConfig, force: bool, stop: &AtomicBool) -> Result<SweepOutcome, Error> {
    let start = Instant::now();
    check_grid(&cfg.grid)?;
    let params = grid_points(&cfg.grid);
    // Validate everything before anything runs or is written.
    let scenarios = point_scenarios(cfg, &params)?;
    let mut follower_ids: Vec<u32> = Vec::new();
    for id in scenarios.iter().flat_map(|s| s.follower_ids()) {
        if !follower_ids.contains(&id) {
            follower_ids.push(id);
        }
    }
    // Held to the end: no other sweep or run replaces the directory while this one writes it.
    let _dir_lock = prepare(&cfg.out, force)?;

    let points = run_points(&scenarios, &params, cfg.controller, &cfg.faults, cfg.jobs, cfg.quiet, stop);
    let interrupted = points.len() < scenarios.len();

    let csv = cfg.out.join(CSV_FILE);
    let keys: Vec<String> = cfg.grid.iter().map(|a| a.key.clone()).collect();
    std::fs::write(&csv, csv_text(&keys, cfg.controller, &follower_ids, &points)).map_err(Error::io(&csv))?;
    let name = scenarios.first().map_or("scenario", |s| s.file.scenario.name.as_str());
    let (png, svg, loss_figure) = figures(cfg, name, &keys, &points)?;
    let outcome = SweepOutcome {
        dir: cfg.out.clone(),
        csv,
        png,
        svg,
        loss_figure,
        keys,
        follower_ids,
        points,
        total: scenarios.len(),
        interrupted,
        wall_s: start.elapsed().as_secs_f64(),
    };
    if !cfg.quiet {
        eprint!("{}", summary_table(&outcome));
        eprintln!("sweep directory: {}", outcome.dir.display());
    }
    Ok(outcome)
}

/// The scenario of every grid point (`--set`s, then the point's values), each validated with
/// the sweep's faults and against the memory its threads hold; an error names the grid point.
fn point_scenarios(cfg: &SweepConfig, params: &[Vec<(String, toml::Value)>]) -> Result<Vec<Scenario>, Error> {
    let mut scenarios = params
        .iter()
        .map(|p| {
            let mut all = cfg.overrides.clone();
            all.extend(p.iter().map(|(key, value)| Override { key: key.clone(), value: value.clone() }));
            Scenario::load(&cfg.scenario, &all).map_err(|mut e| {
                if e.file == "--set" && p.iter().any(|(k, _)| *k == e.field) {
                    e.file = "--grid".into();
                }
                if !p.is_empty() {
                    let label: Vec<String> = p.iter().map(|(k, v)| format!("{k}={}", value_text(v))).collect();
                    e.reason = format!("{} (grid point {})", e.reason, label.join(", "));
                }
                Error::Scenario(e)
            })
        })
        .collect::<Result<Vec<Scenario>, Error>>()?;
    let threads = threads(cfg.jobs, scenarios.len()) as u64;
    for s in &mut scenarios {
        crate::sim::refuse_external(s, "muv sweep")?;
        cfg.faults.validate(s)?;
        cfg.faults.into_scenario(s);
        crate::output::room::check_room(None, s, crate::output::digest::CsvViews::None, threads)
            .map_err(crate::output::run_dir::RunDirError::from)?;
    }
    Ok(scenarios)
}

/// The sweep's figures in its directory: savings against formation error (PNG, SVG) and, when
/// an axis is a loss key, formation error against packets lost.
#[allow(clippy::type_complexity, reason = "the paths of two figures, one of them optional")]
fn figures(
    cfg: &SweepConfig,
    scenario: &str,
    keys: &[String],
    points: &[SweepPoint],
) -> Result<(PathBuf, PathBuf, Option<(PathBuf, PathBuf)>), Error> {
    let png = cfg.out.join(format!("{FIGURE_STEM}.png"));
    let svg = cfg.out.join(format!("{FIGURE_STEM}.svg"));
    let title = format!("{scenario} / {}: transmission savings vs formation error", cfg.controller.name());
    let dots: Vec<TradeoffPoint> = points
        .iter()
        .map(|p| TradeoffPoint {
            index: p.index,
            values: p.params.iter().map(|(_, v)| value_text(v)).collect(),
            savings_pct: p.savings_pct_mean(),
            rms: p.rms_mean(),
            diverged: p.diverged.is_some(),
        })
        .collect();
    tradeoff::draw(&title, keys, &dots, &png, &svg)?;
    let Some(axis) = keys.iter().position(|k| loss::is_loss_key(k)) else {
        return Ok((png, svg, None));
    };
    let files = (cfg.out.join(format!("{LOSS_FIGURE_STEM}.png")), cfg.out.join(format!("{LOSS_FIGURE_STEM}.svg")));
    let title = format!("{scenario} / {}: formation error vs state packets lost", cfg.controller.name());
    let dots: Vec<LossPoint> = points
        .iter()
        .map(|p| LossPoint {
            index: p.index,
            values: p.params.iter().map(|(_, v)| value_text(v)).collect(),
            lost_pct: p.lost_pct(),
            rms: p.rms_mean(),
            diverged: p.diverged.is_some(),
        })
        .collect();
    loss::draw(&title, keys, axis, &dots, &files.0, &files.1)?;
    Ok((png, svg, Some(files)))
}

/// The short table printed after a sweep: one line per point with the fleet means.
pub fn summary_table(outcome: &SweepOutcome) -> String {
    let opt = |x: Option<f64>, prec: usize| x.map_or("-".to_string(), |v| format!("{v:.prec$}"));
    let mut s = format!("{} points in {:.2} s wall\n", outcome.points.len(), outcome.wall_s);
    s += "point  events  savings%  RMS err >20s  settling s  diverged  parameters\n";
    for p in &outcome.points {
        let _ = writeln!(
            s,
            "{:>5}  {:>6}  {:>8}  {:>12}  {:>10}  {:>8}  {}{}{}",
            p.index,
            opt(p.events_mean(), 0),
            opt(p.savings_pct_mean(), 2),
            opt(p.rms_mean(), 4),
            opt(p.settling_mean(), 2),
            if p.diverged.is_some() { "yes" } else { "-" },
            p.label(),
            p.error.as_ref().map_or(String::new(), |e| format!("  (stopped: {e})")),
            p.diverged.as_ref().map_or(String::new(), |d| format!("  (diverged: {d})")),
        );
    }
    s
}

/// The sweep as a Markdown table, as docs/results.md publishes it (`muv sweep … --markdown`): one
/// column per grid key, then the fleet means of events, savings %, RMS ‖η̃‖ after 20 s and
/// settling time; `–` where a mean has no value, and a point that stopped early or diverged
/// marked so after its last cell (a diverged point has no means: it is never ranked).
pub fn markdown_table(outcome: &SweepOutcome) -> String {
    let mut s = String::from("|");
    let mut rule = String::from("|");
    for key in &outcome.keys {
        let _ = write!(s, " `{key}` |");
        rule += " ---: |";
    }
    // The link columns only when some point's links are not ideal: the tables of before stay.
    let links = outcome.points.iter().any(|p| !p.ideal_links);
    s += " events (mean) | savings % (mean) | RMS ‖η̃‖ after 20 s (mean) | settling s (mean) |";
    // And the shared channel's when some point's vehicles share one.
    let shared = outcome.points.iter().any(|p| p.medium.is_some());
    // With links that are not ideal the followers' own η̃ is of what they received: the true
    // formation error beside it.
    s += if links {
        " state packets per edge | delivered % | age p99 (s, worst edge) | true RMS ‖η̃‖ after 20 s (mean) \
         | true settling s (mean) |"
    } else {
        ""
    };
    s += if shared { " collided or deaf % | channel busy % |\n" } else { "\n" };
    s += &rule;
    s += if links {
        " ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    } else {
        " ---: | ---: | ---: | ---: |"
    };
    s += if shared { " ---: | ---: |\n" } else { "\n" };
    let cell = |x: Option<f64>, prec: usize| x.map_or("–".to_string(), |v| format!("{v:.prec$}"));
    for p in &outcome.points {
        s += "|";
        for (_, v) in &p.params {
            let _ = write!(s, " {} |", value_text(v));
        }
        let note = if p.diverged.is_some() {
            " (diverged)"
        } else if p.error.as_deref().is_some_and(|e| !e.is_empty()) {
            " (stopped early)"
        } else {
            ""
        };
        let _ = write!(
            s,
            " {} | {} | {} | {}{note} |",
            cell(p.events_mean(), 1),
            cell(p.savings_pct_mean(), 1),
            cell(p.rms_mean(), 4),
            cell(p.settling_mean(), 2)
        );
        if links {
            let _ = write!(
                s,
                " {} | {} | {} |",
                cell(p.packets_per_edge(), 0),
                cell(p.delivered_pct(), 1),
                cell(p.age_p99_max(), 2)
            );
            let _ = write!(s, " {} | {} |", cell(p.true_rms_mean(), 4), cell(p.true_settling_mean(), 2));
        }
        if shared {
            let _ = write!(s, " {} | {} |", cell(p.collided_pct(), 1), cell(p.busy_pct(), 1));
        }
        s += "\n";
    }
    s
}

fn check_grid(grid: &[GridAxis]) -> Result<(), GridError> {
    for (i, axis) in grid.iter().enumerate() {
        if axis.key.trim().is_empty() {
            return Err(GridError::EmptyKey);
        }
        if axis.values.is_empty() {
            return Err(GridError::NoValues { key: axis.key.clone() });
        }
        if grid[..i].iter().any(|a| a.key == axis.key) {
            return Err(GridError::KeyTwice { key: axis.key.clone() });
        }
    }
    Ok(())
}

/// A recorder that keeps the followers' samples only: the report needs nothing else, and a
/// point then holds about 60 % of a full record. It measures the true formation error of
/// every sample's states as they go by.
struct FollowersOnly(RunRecord, TrueFormation);

/// The formation error of each follower from the true states of every sample: η̃_i of
/// eq. (25) with its live neighbours' true η_j. Over links that are not ideal it differs from
/// the η̃ a follower computes (and records) from the states it received, which is what the
/// report's RMS and settling measure: a follower that never hears its leader again can track
/// its own prediction of it perfectly while the fleet falls apart.
struct TrueFormation {
    edges: Vec<Vec<crate::paper::control::Edge>>,
    slots: Vec<Vec<usize>>,
    wrap: bool,
    dt: f64,
    /// Per follower: Σ‖η̃‖² and samples after [`report::RMS_FROM_S`], the first sample measured,
    /// the last at or above [`report::SETTLING_THRESHOLD`], and whether the latest was.
    late: Vec<(f64, u64)>,
    first: Vec<Option<u64>>,
    last_above: Vec<Option<u64>>,
    above_now: Vec<bool>,
    neighbours: Vec<crate::paper::control::NeighbourState>,
}

impl TrueFormation {
    fn new(scenario: &Scenario) -> Self {
        let n = scenario.file.followers.len();
        TrueFormation {
            edges: scenario.file.followers.iter().map(|f| scenario.edges(f)).collect(),
            slots: crate::fleet::scenario::neighbour_slots(scenario),
            wrap: scenario.file.controller.wrap_angles,
            dt: scenario.dt(),
            late: vec![(0.0, 0); n],
            first: vec![None; n],
            last_above: vec![None; n],
            above_now: vec![false; n],
            neighbours: Vec::new(),
        }
    }

    /// One sample's states (leader first): every live follower with a live neighbour measured.
    fn push(&mut self, states: &[StateSample]) {
        for i in 0..self.edges.len() {
            let own = &states[1 + i];
            if !own.alive {
                continue;
            }
            self.neighbours.clear();
            self.neighbours.extend(self.slots[i].iter().map(|s| states[*s].as_neighbour()));
            let eta = nalgebra::Vector6::from(own.eta);
            let Some(c) = crate::paper::control::consensus(&eta, &self.edges[i], &self.neighbours, self.wrap) else {
                continue;
            };
            let e = c.eta_tilde.norm();
            if own.step as f64 * self.dt >= report::RMS_FROM_S {
                self.late[i].0 += e * e;
                self.late[i].1 += 1;
            }
            self.first[i].get_or_insert(own.step);
            self.above_now[i] = e >= report::SETTLING_THRESHOLD;
            if self.above_now[i] {
                self.last_above[i] = Some(own.step);
            }
        }
    }

    /// Per follower: (RMS ‖η̃‖ after 20 s, settling time s), as the report defines them.
    fn finish(&self) -> Vec<(Option<f64>, Option<f64>)> {
        (0..self.edges.len())
            .map(|i| {
                let (sum, n) = self.late[i];
                let rms = (n > 0).then(|| (sum / n as f64).sqrt());
                let settling = match (self.first[i], self.above_now[i], self.last_above[i]) {
                    (None, _, _) | (_, true, _) => None,
                    (Some(k), false, None) => Some(k as f64 * self.dt),
                    (_, false, Some(k)) => Some((k + 1) as f64 * self.dt),
                };
                (rms, settling)
            })
            .collect()
    }
}

impl Recorder for FollowersOnly {
    type Error = Divergence;
    fn states(&mut self, states: &[StateSample]) -> Result<(), Divergence> {
        self.1.push(states);
        Ok(())
    }
    fn follower(&mut self, index: usize, sample: &FollowerSample) -> Result<(), Divergence> {
        self.0.follower(index, sample)
    }
    // The applied thrust, for the report's largest force after a thruster fault (runs with
    // thruster faults only).
    fn thrust(&mut self, step: u64, index: usize, applied: &[f64; 8]) -> Result<(), Divergence> {
        self.0.thrust(step, index, applied)
    }
}

/// Runs one point the way `muv sim` does, in memory, and keeps its report's follower metrics.
fn run_point(
    index: usize,
    scenario: &Scenario,
    params: &[(String, toml::Value)],
    kind: ControllerKind,
    faults: &FaultPlan,
) -> SweepPoint {
    let steps = scenario.steps();
    let mut engine = Engine::new(scenario, kind).with_faults(faults.clone());
    let ids = scenario.follower_ids();
    let mut rec = FollowersOnly(
        RunRecord {
            states: Vec::new(),
            followers: ids.iter().map(|id| (*id, Vec::with_capacity(steps as usize))).collect(),
            events: Vec::new(),
            thrusters: Vec::new(),
            links: Vec::new(),
        },
        TrueFormation::new(scenario),
    );
    let start = Instant::now();
    let (steps_run, result) = engine.run_while(&mut rec, |_| true);
    let wall_s = start.elapsed().as_secs_f64();
    let true_formation = rec.1.finish();
    let mut rec = rec.0;
    rec.derive_events();
    let mut info = crate::sim::run_info(scenario, kind, &report::follower_counts(&rec), steps_run, faults, wall_s);
    // As in `muv sim`: the metrics of a diverged point cover the samples before.
    info.diverged = result.err().map(Into::into);
    let report = report::build(&info, &rec);
    let links = report::link_reports(&engine.network.stats(), scenario.dt(), steps_run as f64 * scenario.dt());
    let medium =
        engine.network.medium_stats().map(|m| report::medium_report(&m, &links, steps_run as f64 * scenario.dt()));
    SweepPoint {
        index,
        params: params.to_vec(),
        followers: report.followers,
        steps: steps_run,
        wall_s,
        error: None,
        diverged: info.diverged,
        links,
        ideal_links: engine.network.is_ideal(),
        medium,
        true_formation,
    }
}

/// The threads a sweep of `points` points runs on: `jobs`, or one per core for 0.
fn threads(jobs: usize, points: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    if jobs == 0 { cores } else { jobs }.clamp(1, points.max(1))
}

/// Runs every point on `jobs` threads (0 = one per core), each taking the next point when it
/// is done with one, none once `stop` is raised; returns the points run, in grid order.
fn run_points(
    scenarios: &[Scenario],
    params: &[Vec<(String, toml::Value)>],
    kind: ControllerKind,
    faults: &FaultPlan,
    jobs: usize,
    quiet: bool,
    stop: &AtomicBool,
) -> Vec<SweepPoint> {
    let n = scenarios.len();
    let threads = threads(jobs, n);
    let bar = crate::progress::bar(n as u64, quiet);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} points ({eta})")
    {
        bar.set_style(style);
    }
    let results: Vec<OnceLock<SweepPoint>> = (0..n).map(|_| OnceLock::new()).collect();
    let next = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                while !stop.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(scenario) = scenarios.get(i) else { break };
                    let point = run_point(i, scenario, &params[i], kind, faults);
                    let _ = results[i].set(point);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let points: Vec<SweepPoint> = results.into_iter().filter_map(OnceLock::into_inner).collect();
    if !quiet {
        for p in &points {
            if let Some(e) = &p.error {
                eprintln!("warning: point {} ({}): {e}", p.index, p.label());
            }
            if let Some(d) = &p.diverged {
                eprintln!("warning: point {} ({}) diverged: {d}; it is not ranked", p.index, p.label());
            }
        }
    }
    points
}

fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let mut sum = 0.0;
    let mut n = 0usize;
    for v in values {
        sum += v?;
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}

/// A TOML value as written in a CSV cell or a label: strings bare, everything else as TOML.
fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A CSV cell, quoted if it must be.
fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

fn num(x: Option<f64>) -> String {
    x.map_or(String::new(), |v| v.to_string())
}

/// The CSV: one column per grid key, `point`, `controller`, per follower `events_<id>`,
/// `savings_pct_<id>`, `rms_after_20s_<id>`, `settling_s_<id>`, the fleet means, `error` and
/// `diverged` (where and what, e.g. `follower 2: ν not finite at t = 4.81 s`; empty when the run
/// did not diverge, and then the means are empty).
fn csv_text(keys: &[String], kind: ControllerKind, ids: &[u32], points: &[SweepPoint]) -> String {
    let mut header: Vec<String> = keys.iter().map(|k| cell(k)).collect();
    header.extend(["point".into(), "controller".into()]);
    for id in ids {
        header.extend([
            format!("events_{id}"),
            format!("savings_pct_{id}"),
            format!("rms_after_20s_{id}"),
            format!("settling_s_{id}"),
        ]);
    }
    header.extend(
        ["events_mean", "savings_pct_mean", "rms_mean", "settling_mean", "error", "diverged"].map(String::from),
    );
    let mut out = header.join(",") + "\n";
    for p in points {
        let mut row: Vec<String> = p.params.iter().map(|(_, v)| cell(&value_text(v))).collect();
        row.extend([p.index.to_string(), kind.name().to_string()]);
        for id in ids {
            match p.follower(*id) {
                Some(f) => row.extend([
                    f.events.to_string(),
                    f.savings_pct.to_string(),
                    num(f.rms_formation_error_after_20s),
                    num(f.settling_time_s),
                ]),
                None => row.extend(std::iter::repeat_n(String::new(), 4)),
            }
        }
        row.extend([num(p.events_mean()), num(p.savings_pct_mean()), num(p.rms_mean()), num(p.settling_mean())]);
        row.push(cell(p.error.as_deref().unwrap_or("")));
        row.push(cell(&p.diverged.as_ref().map_or(String::new(), ToString::to_string)));
        out += &row.join(",");
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_axis_parses_numbers_and_words() {
        let a: GridAxis = "controller.mu1 = 5, 10,20.5".parse().unwrap();
        assert_eq!(a.key, "controller.mu1");
        assert_eq!(a.values, vec![toml::Value::Integer(5), toml::Value::Integer(10), toml::Value::Float(20.5)]);
        let b: GridAxis = "scenario.name=a,b".parse().unwrap();
        assert_eq!(b.values, vec![toml::Value::String("a".into()), toml::Value::String("b".into())]);
        assert_eq!(b.to_string(), "scenario.name=a,b");
    }

    #[test]
    fn grid_axis_errors() {
        for bad in ["x", "=1,2", "k=1,,2", "k=", "k=[1,2]"] {
            let e = bad.parse::<GridAxis>().unwrap_err();
            assert!(e.contains("expected key=v1,v2,…"), "{bad}: {e}");
        }
    }

    #[test]
    fn grid_is_row_major() {
        let g: Vec<GridAxis> = vec!["a.x=1,2".parse().unwrap(), "a.y=3,4,5".parse().unwrap()];
        let p = grid_points(&g);
        assert_eq!(p.len(), 6);
        assert_eq!(p[1], vec![("a.x".into(), toml::Value::Integer(1)), ("a.y".into(), toml::Value::Integer(4))]);
        assert_eq!(p[3][0].1, toml::Value::Integer(2));
        assert_eq!(grid_points(&[]).len(), 1);
    }

    #[test]
    fn duplicate_keys_are_usage_errors() {
        let g: Vec<GridAxis> = vec!["a.x=1".parse().unwrap(), "a.x=2".parse().unwrap()];
        let e = Error::from(check_grid(&g).unwrap_err());
        assert_eq!(e.exit_code(), crate::error::EXIT_USAGE);
        assert_eq!(e.to_string(), "--grid a.x: the key is given twice");
    }

    #[test]
    fn csv_cells_are_quoted_when_needed() {
        assert_eq!(cell("a,b"), "\"a,b\"");
        assert_eq!(cell("x\"y"), "\"x\"\"y\"");
        assert_eq!(cell("0.2"), "0.2");
    }
}
