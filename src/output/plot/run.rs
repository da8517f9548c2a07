//! The run directory as the figures read it: every recording, loaded and sorted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{PlotError, record_err};
use crate::fleet::engine::StateSample;
use crate::fleet::link::LinkSample;
use crate::output::record::{EventRow, read_bin};
use crate::output::report::Report;
use crate::output::run_dir::{RunDir, RunDirError};
use crate::paper::control::FollowerSample;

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
    pub(super) fn at(&self, k: u64) -> Option<&StateSample> {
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
    /// Thruster saturation, N (`thrusters.limit` of the run's vehicle file).
    pub thrust_limit: f64,
    /// Communication graph edges (follower, neighbour) of the resolved scenario, in file order.
    pub edges: Vec<(u32, u32)>,
    /// What every directed edge did at every sample (`links.bin`); empty when the run's links
    /// are ideal (no file).
    pub links: Vec<LinkSample>,
}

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
    /// Reads a run directory through [`RunDir`]: `report.json`, the recordings and the
    /// resolved scenario (thruster limit and graph). Fails with [`PlotError::NotARun`] when
    /// `dir` has no `report.json`.
    pub fn load(dir: &Path) -> Result<Run, PlotError> {
        let run_dir = RunDir::new(dir);
        let report = run_dir.read_report()?;
        let report_path = run_dir.report();
        if !(report.dt.is_finite() && report.dt > 0.0) {
            return Err(PlotError::format(&report_path, format!("dt = {} is not a positive number", report.dt)));
        }
        let states_path = run_dir.states_bin();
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
            let path = run_dir.follower_bin(f.id);
            let samples: Vec<FollowerSample> = read_bin(&path).map_err(|e| record_err(&path, e))?;
            followers.push((f.id, samples));
        }
        let events_path = run_dir.events_bin();
        let events = if events_path.is_file() {
            read_bin(&events_path).map_err(|e| record_err(&events_path, e))?
        } else {
            crate::output::record::events_of(&followers)
        };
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
        Ok(Run { dir: dir.into(), report, tracks, followers, events, thrust_limit, edges, links })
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
        let last = self.followers.iter().filter_map(|(_, s)| s.last()).map(|s| s.step).max().unwrap_or(0);
        let end = (last as f64 * self.dt()).max(self.report.duration_s);
        (0.0, if end > 0.0 { end } else { 1.0 })
    }

    pub(super) fn samples(&self, id: u32) -> &[FollowerSample] {
        self.followers.iter().find(|(i, _)| *i == id).map_or(&[], |(_, s)| s.as_slice())
    }

    pub(super) fn track(&self, id: u32) -> Option<&Track> {
        self.tracks.iter().find(|t| t.id == id)
    }

    pub(super) fn ids(&self) -> Vec<u32> {
        self.followers.iter().map(|(id, _)| *id).collect()
    }
}
