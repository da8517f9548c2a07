//! The run directory as the figures read it: its report, events and links, and of its
//! recordings only what the figures draw, read in one streaming pass and decimated per pixel
//! column (`series::Reducer`): memory bounded by the figures' pixels, whatever the run's length.
//! A figure that draws one follower (its thrusters, its disturbance) or every vehicle's path
//! (the trajectories) streams the recordings again when it is drawn.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Mutex;

use super::series::{Reducer, Seg};
use super::{Fig, PlotError, record_err};
use crate::record::{EventRow, Records, read_bin};
use crate::report::{Report, formation_error};
use crate::run_dir::{RunDir, RunDirError};
use muv_fleet::engine::StateSample;
use muv_fleet::link::LinkSample;
use muv_fleet::link::medium::Transmission;
use muv_paper::control::FollowerSample;

/// One vehicle of `states.bin`: how much of it there is (its samples themselves are streamed
/// when a figure draws them).
#[derive(Debug, Clone, Default)]
pub struct Track {
    /// Vehicle id (0 = leader).
    pub id: u32,
    /// Its samples.
    pub samples: u64,
    /// The step of its last sample.
    pub last_step: Option<u64>,
}

/// What the figures draw of one follower over the whole run, decimated to the pixel columns of
/// the panels that draw it (docs/runtime.md §5).
#[derive(Debug, Clone, Default)]
pub struct FollowerSeries {
    /// The follower's id.
    pub id: u32,
    /// Samples it ran (records of `follower-<id>.bin`).
    pub ran: u64,
    /// The step of its last sample.
    pub last_step: Option<u64>,
    /// η̃ per axis (m, m, m, rad, rad, rad), for `position-attitude-errors`.
    pub(super) eta_tilde: [Vec<Seg>; 6],
    /// ν̃ per axis (m/s, m/s, m/s, rad/s, rad/s, rad/s), for `velocity-errors`.
    pub(super) nu_tilde: [Vec<Seg>; 6],
    /// γ̂ (N, N·m), for `gamma-hat`.
    pub(super) gamma_hat: Vec<Seg>,
    /// ‖η̃‖ (m, rad), for `formation-error` and `compare-formation-error`.
    pub(super) formation_error: Vec<Seg>,
    /// ‖f‖ of its true disturbance (`states.bin`; N, N·m), for `gamma-hat`.
    pub(super) disturbance_norm: Vec<Seg>,
}

/// A run directory, loaded: everything but the recordings' samples, which are read as series
/// decimated to the figures' pixels.
#[derive(Debug)]
pub struct Run {
    /// The directory.
    pub dir: RunDir,
    /// `report.json`.
    pub report: Report,
    /// Per vehicle, leader first, then in order of appearance in `states.bin`.
    pub tracks: Vec<Track>,
    /// Per follower, in report order.
    pub followers: Vec<FollowerSeries>,
    /// Every transmission, sorted by (step, follower).
    pub events: Vec<EventRow>,
    /// Thruster saturation, N (`thrusters.limit` of the run's vehicle file).
    pub thrust_limit: f64,
    /// Communication graph edges (follower, neighbour) of the resolved scenario, in file order.
    pub edges: Vec<(u32, u32)>,
    /// What every directed edge did at every sample (`links.bin`); empty when the run's links
    /// are ideal (no file).
    pub links: Vec<LinkSample>,
    /// Every transmission on the shared channel (`medium.bin`), in the order they started;
    /// empty when the vehicles did not share one (no file).
    pub transmissions: Vec<Transmission>,
    /// Every follower feels the same true disturbance at every sample (one ‖f‖ line stands
    /// for all in `gamma-hat`).
    pub same_disturbance: bool,
    /// The range of every finite η₁, η₂, η₃ of `states.bin` (m), at ±[`super::PLOT_LIMIT`]:
    /// the trajectories' axes.
    pub(super) eta_range: [Option<(f64, f64)>; 3],
    /// Every state's step, vehicle and position, while they fit in [`POSITIONS_BYTES`] (the
    /// trajectories then draw from memory instead of reading `states.bin` again, four figures
    /// at a time); `None` for a larger run.
    positions: Option<Vec<Position>>,
    /// A recording that failed to read while a figure was drawn (drawing cannot say why).
    failure: Mutex<Option<PlotError>>,
}

/// What the trajectories draw of a state.
#[derive(Debug, Clone, Copy)]
struct Position {
    step: u64,
    id: u32,
    /// η₁, η₂, η₃ (m, NED).
    eta: [f64; 3],
}

/// The positions of a run are kept in memory up to this many bytes (a million states: 64
/// followers × 150 s); beyond, the trajectories stream `states.bin`.
pub const POSITIONS_BYTES: usize = 32 << 20;

/// One directed edge's packets in one second of the run (the figure `link-messages`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MessageBin {
    /// The second: the samples k with ⌊k·dt⌋ = `second` (t in [second, second + 1) s).
    pub second: u64,
    /// Packets offered to the link in that second.
    pub sent: u64,
    /// Packets that arrived in that second.
    pub delivered: u64,
}

impl Run {
    /// Reads a run directory through [`RunDir`]: `report.json`, the resolved scenario
    /// (thruster limit and graph), the events and links, and the recordings in one pass, each
    /// series decimated to the pixel columns of its panels. Fails with [`PlotError::NotARun`]
    /// when `dir` has no `report.json`.
    pub fn load(dir: &Path) -> Result<Run, PlotError> {
        let run_dir = RunDir::new(dir);
        let report = run_dir.read_report()?;
        let report_path = run_dir.report();
        if !(report.dt.is_finite() && report.dt > 0.0) {
            return Err(PlotError::format(&report_path, format!("dt = {} is not a positive number", report.dt)));
        }
        // The thruster limit and the graph are the run's own: its resolved scenario says them.
        let scenario = run_dir.load_scenario().map_err(RunDirError::from)?;
        let thrust_limit = scenario.vehicle.thrusters.limit;
        let edges = scenario.file.followers.iter().flat_map(|f| f.neighbours.iter().map(|n| (f.id, n.id))).collect();
        let links_path = run_dir.links_bin();
        let links = if links_path.is_file() {
            read_bin(&links_path).map_err(|e| record_err(&links_path, e))?
        } else {
            Vec::new()
        };
        let medium_path = run_dir.medium_bin();
        let transmissions = if medium_path.is_file() {
            read_bin(&medium_path).map_err(|e| record_err(&medium_path, e))?
        } else {
            Vec::new()
        };
        let mut run = Run {
            dir: run_dir,
            report,
            tracks: Vec::new(),
            followers: Vec::new(),
            events: Vec::new(),
            thrust_limit,
            edges,
            links,
            transmissions,
            same_disturbance: true,
            eta_range: [None; 3],
            positions: None,
            failure: Mutex::new(None),
        };
        // The time axis is the report's duration unless a follower recorded past it (a file
        // not of this run): then the series are read again on the axis they need.
        let mut x = time_axis(run.report.duration_s, None, run.dt());
        for _ in 0..2 {
            run.read_followers(x)?;
            run.read_states(x)?;
            if run.t_range() == x {
                break;
            }
            x = run.t_range();
        }
        Ok(run)
    }

    /// Every follower's series, in one pass over each `follower-<id>.bin`; the events too when
    /// the run has no `events.bin` (a monitor that died): from the followers' flags.
    fn read_followers(&mut self, x: (f64, f64)) -> Result<(), PlotError> {
        let run_dir = &self.dir;
        let dt = self.dt();
        let errors = Fig::EtaErrors.panel_columns(0, 0);
        let gamma = Fig::GammaHat.first_panel_columns();
        // The linear and the log panel are as wide (the figure's halves).
        let formation = Fig::FormationError.first_panel_columns();
        let events_path = run_dir.events_bin();
        let derive_events = !events_path.is_file();
        let mut events = Vec::new();
        self.followers.clear();
        // A follower without a recording (report.json says why) has no series to draw.
        for f in self
            .report
            .followers
            .iter()
            .filter(|f| f.recording_missing.is_none() || run_dir.follower_bin(f.id).is_file())
        {
            let reducers = |k: usize| Reducer::new(dt, x, errors[k % errors.len()]);
            let mut eta: [Reducer; 6] = std::array::from_fn(reducers);
            let mut nu: [Reducer; 6] = std::array::from_fn(reducers);
            let mut gamma_hat = Reducer::new(dt, x, gamma);
            let mut norm = Reducer::new(dt, x, formation);
            let mut series = FollowerSeries { id: f.id, ..FollowerSeries::default() };
            let path = run_dir.follower_bin(f.id);
            for s in Records::<FollowerSample>::open(&path).map_err(|e| record_err(&path, e))? {
                let s = s.map_err(|e| record_err(&path, e))?;
                for k in 0..6 {
                    eta[k].push(s.step, s.eta_tilde[k]);
                    nu[k].push(s.step, s.nu_tilde[k]);
                }
                gamma_hat.push(s.step, s.gamma_hat);
                norm.push(s.step, formation_error(&s));
                if derive_events && s.event {
                    events.push(EventRow::of(f.id, &s));
                }
                series.ran += 1;
                series.last_step = Some(s.step);
            }
            series.eta_tilde = eta.map(Reducer::finish);
            series.nu_tilde = nu.map(Reducer::finish);
            series.gamma_hat = gamma_hat.finish();
            series.formation_error = norm.finish();
            self.followers.push(series);
        }
        self.events = if derive_events {
            events.sort();
            events
        } else {
            read_bin(&events_path).map_err(|e| record_err(&events_path, e))?
        };
        Ok(())
    }

    /// The vehicles of `states.bin`, the trajectories' ranges, whether the followers feel one
    /// disturbance, and each follower's ‖f‖, in one pass.
    fn read_states(&mut self, x: (f64, f64)) -> Result<(), PlotError> {
        let gamma = Fig::GammaHat.first_panel_columns();
        let follower: BTreeMap<u32, usize> = self.followers.iter().enumerate().map(|(i, f)| (f.id, i)).collect();
        let mut norms: Vec<Reducer> = self.followers.iter().map(|_| Reducer::new(self.dt(), x, gamma)).collect();
        let mut index: BTreeMap<u32, usize> = BTreeMap::new();
        let mut tracks: Vec<Track> = Vec::new();
        let mut ranges: [Option<(f64, f64)>; 3] = [None; 3];
        // The disturbance of the first follower seen at the step being read.
        let mut step_disturbance: Option<(u64, [f64; 6])> = None;
        let mut same = true;
        let mut positions = Some(Vec::new());
        let room = POSITIONS_BYTES / std::mem::size_of::<Position>();
        self.for_each_state_of(|s| {
            if let Some(p) = positions.as_mut() {
                if p.len() < room {
                    p.push(Position { step: s.step, id: s.id, eta: [s.eta[0], s.eta[1], s.eta[2]] });
                } else {
                    positions = None;
                }
            }
            let i = *index.entry(s.id).or_insert_with(|| {
                tracks.push(Track { id: s.id, ..Track::default() });
                tracks.len() - 1
            });
            tracks[i].samples += 1;
            tracks[i].last_step = Some(s.step);
            for (range, v) in ranges.iter_mut().zip(&s.eta) {
                if v.is_finite() {
                    let v = super::series::at_limit(*v);
                    *range = Some(range.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))));
                }
            }
            if let Some(&f) = follower.get(&s.id) {
                norms[f].push(s.step, s.disturbance.iter().map(|v| v * v).sum::<f64>().sqrt());
                match step_disturbance {
                    Some((k, d)) if k == s.step => same &= d == s.disturbance,
                    _ => step_disturbance = Some((s.step, s.disturbance)),
                }
            }
        })?;
        tracks.sort_by_key(|t| t.id != 0);
        let counts: Vec<u64> =
            self.followers.iter().filter_map(|f| tracks.iter().find(|t| t.id == f.id)).map(|t| t.samples).collect();
        self.same_disturbance = same && counts.windows(2).all(|w| w[0] == w[1]);
        for (f, norm) in self.followers.iter_mut().zip(norms) {
            f.disturbance_norm = norm.finish();
        }
        self.tracks = tracks;
        self.eta_range = ranges;
        self.positions = positions;
        Ok(())
    }

    fn for_each_state_of(&self, mut f: impl FnMut(&StateSample)) -> Result<(), PlotError> {
        let path = self.dir.states_bin();
        for s in Records::<StateSample>::open(&path).map_err(|e| record_err(&path, e))? {
            f(&s.map_err(|e| record_err(&path, e))?);
        }
        Ok(())
    }

    /// Every sample of `states.bin`, in file order (step by step), given to `f`. Drawing code
    /// cannot return a [`PlotError`]: a failure is kept for [`Run::take_failure`] and `false`
    /// returned.
    pub(super) fn stream_states(&self, f: impl FnMut(&StateSample)) -> bool {
        self.keep_failure(self.for_each_state_of(f))
    }

    /// Every state's step, vehicle and position (η₁…η₃; its other fields 0), in file order,
    /// given to `f`: from memory when the run's positions were kept, else from `states.bin`
    /// (failures as [`Run::stream_states`]).
    pub(super) fn stream_positions(&self, mut f: impl FnMut(&StateSample)) -> bool {
        let Some(positions) = &self.positions else { return self.stream_states(f) };
        for p in positions {
            let [x, y, z] = p.eta;
            let eta = [x, y, z, 0.0, 0.0, 0.0];
            f(&StateSample {
                step: p.step,
                id: p.id,
                alive: true,
                eta,
                nu: [0.0; 6],
                eta_dot: [0.0; 6],
                disturbance: [0.0; 6],
            });
        }
        true
    }

    /// Every sample of `follower-<id>.bin`, in file order, given to `f` (failures as
    /// [`Run::stream_states`]).
    pub(super) fn stream_follower(&self, id: u32, mut f: impl FnMut(&FollowerSample)) -> Result<(), PlotError> {
        let path = self.dir.follower_bin(id);
        for s in Records::<FollowerSample>::open(&path).map_err(|e| record_err(&path, e))? {
            f(&s.map_err(|e| record_err(&path, e))?);
        }
        Ok(())
    }

    fn keep_failure(&self, r: Result<(), PlotError>) -> bool {
        match r {
            Ok(()) => true,
            Err(e) => {
                if let Ok(mut slot) = self.failure.lock() {
                    slot.get_or_insert(e);
                }
                false
            }
        }
    }

    /// The failure to read a recording while a figure was drawn, if any ([`Run::stream_states`]).
    pub(super) fn take_failure(&self) -> Option<PlotError> {
        self.failure.lock().ok().and_then(|mut slot| slot.take())
    }

    /// Per second of the run (from 0 to the end of the last transmission), the share of it
    /// some vehicle was on the air: the union of the transmissions, cut at the seconds.
    pub fn busy_bins(&self) -> Vec<(u64, f64)> {
        let Some(end) = self.transmissions.iter().map(|t| t.end_s).reduce(f64::max) else { return Vec::new() };
        let mut bins = vec![0.0; end.ceil().max(1.0) as usize];
        // They start in time order: the union so far ends at `until`.
        let mut until = f64::NEG_INFINITY;
        for t in &self.transmissions {
            let (from, to) = (t.start_s.max(until), t.end_s);
            until = until.max(to);
            let mut a = from;
            while a < to {
                let second = a.floor();
                let b = to.min(second + 1.0);
                if let Some(bin) = bins.get_mut(second as usize) {
                    *bin += b - a;
                }
                a = b;
            }
        }
        bins.into_iter().enumerate().map(|(s, busy)| (s as u64, busy.min(1.0))).collect()
    }

    /// The directed edges (from, to) of `links.bin`, in its order (that of the report's
    /// `links`); empty with ideal links.
    pub fn link_edges(&self) -> Vec<(u32, u32)> {
        let first = self.links.first().map(|l| l.step);
        self.links.iter().take_while(|l| Some(l.step) == first).map(|l| (l.from, l.to)).collect()
    }

    /// The packets of edge `from` → `to` per second of the run, every second from 0 to the
    /// last recorded sample (seconds without a packet included): what `link-messages` draws.
    /// Their sums are the edge's `sent` and `delivered` of report.json.
    pub fn message_bins(&self, from: u32, to: u32) -> Vec<MessageBin> {
        let dt = self.dt();
        // ⌊k·dt⌋ with a slack, so that sample 100 of dt = 0.01 s is in second 1.
        let second = |step: u64| (step as f64 * dt + 1e-9).floor().max(0.0) as u64;
        let mut bins: Vec<MessageBin> = Vec::new();
        for l in self.links.iter().filter(|l| l.from == from && l.to == to) {
            let s = second(l.step);
            // A second past the records' count is not of this run (a foreign file): no bins
            // for it, so that memory stays bounded by the file.
            if s > self.links.len() as u64 {
                continue;
            }
            while bins.len() as u64 <= s {
                bins.push(MessageBin { second: bins.len() as u64, ..MessageBin::default() });
            }
            if let Some(b) = bins.get_mut(s as usize) {
                b.sent += u64::from(l.sent);
                b.delivered += u64::from(l.delivered);
            }
        }
        bins
    }

    /// The age of edge `from` → `to`'s state at every recorded sample, (step, age s): what
    /// `link-age` draws.
    pub fn link_ages(&self, from: u32, to: u32) -> Vec<(u64, f64)> {
        let dt = self.dt();
        self.links.iter().filter(|l| l.from == from && l.to == to).map(|l| (l.step, l.age as f64 * dt)).collect()
    }

    pub(super) fn dt(&self) -> f64 {
        self.report.dt
    }

    /// The time axis of the run, s.
    pub(super) fn t_range(&self) -> (f64, f64) {
        let last = self.followers.iter().filter_map(|f| f.last_step).max();
        time_axis(self.report.duration_s, last, self.dt())
    }

    pub(super) fn follower(&self, id: u32) -> Option<&FollowerSeries> {
        self.followers.iter().find(|f| f.id == id)
    }

    pub(super) fn ids(&self) -> Vec<u32> {
        self.followers.iter().map(|f| f.id).collect()
    }
}

/// The time axis (s) of a run of `duration_s` whose followers recorded up to step `last`.
fn time_axis(duration_s: f64, last: Option<u64>, dt: f64) -> (f64, f64) {
    let end = (last.unwrap_or(0) as f64 * dt).max(duration_s);
    (0.0, if end > 0.0 { end } else { 1.0 })
}
