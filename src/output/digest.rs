//! A run's record streamed in and out: [`RunWriter`] writes the recordings as the run goes (the
//! engine's [`Recorder`] in `muv sim`), and [`finish`] derives the CSV views, the report's
//! metrics and the proofs' measured constants from the recordings on disk in one pass.
//!
//! Memory depends on the fleet, not on the run's length: the writer maps its files and hands the
//! written pages back ([`RELEASE_BYTES`](crate::record::RELEASE_BYTES)), the pass reads each recording through a small
//! buffer ([`Records`]) and keeps one sample per vehicle and a few numbers per follower
//! ([`FollowerMeters`], [`ConstantsMeter`]). The report's numbers are bit for bit those of the
//! in-memory [`report::build`] (which `muv sweep` uses) on the same record.

use std::collections::HashMap;
use std::iter::Peekable;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

use crate::record::{
    BinWriter, EVENT_RECORD_MAX, EventRow, EventsCsv, FOLLOWER_RECORD_MAX, FollowerCsv, LINK_RECORD_MAX, RecordError,
    Records, STATE_RECORD_MAX, StatesCsv, THRUST_RECORD_MAX, TRANSMISSION_RECORD_MAX, ThrustRow, ThrustersCsv,
};
use crate::report::{self, FollowerCount, FollowerMeters, Report, RunInfo};
use crate::run_dir::{REPORT_OMEGA, RunDir, RunDirError};
use muv_fleet::bounds::{self, measured::ConstantsMeter};
use muv_fleet::engine::{Divergence, Plant, Recorder, StateSample};
use muv_fleet::link::LinkSample;
use muv_fleet::link::medium::Transmission;
use muv_fleet::scenario::Scenario;
// The `--csv` choice, which [`finish`] takes.
pub use crate::room::{AUTO_CSV_BYTES, CsvViews};
use muv_paper::control::FollowerSample;

/// The recordings of a one-process run, written as it goes: `states.bin`, `follower-<i>.bin`,
/// `events.bin` (each sample's events in (step, follower) order), and `thrusters.bin` /
/// `links.bin` / `medium.bin` when the engine reports applied thrust, link samples or a shared
/// channel's transmissions.
///
/// The run's thread only copies each sample's records into a batch; a writer thread of its own
/// encodes the batches into the memory-mapped files ([`BinWriter`]), so that the loop of
/// `muv sim` pays for neither the encoding nor the page cache (BENCHMARKS.md §5.4). The queue
/// between them is bounded (about [`BATCH_BYTES`] a batch, [`QUEUED_BATCHES`] of them): memory
/// does not grow with the run, and a process killed at any sample leaves the samples written
/// before the last few batches, each whole in every file up to the sample being written.
///
/// Every file's room for a sample is allocated before the sample's states come in (the writer
/// allocates room for samples ahead of those it has written, counted at the most bytes a
/// record takes, [`BinWriter::reserve`]): a disk that fills stops the run at the first sample
/// without room, with the recordings holding the samples before it whole ([`Halt::Record`]).
pub struct RunWriter {
    /// The samples gathered since the last batch went to the writer.
    batch: Batch,
    /// Samples a batch holds before it goes.
    batch_samples: u64,
    /// Full batches to the writer; `None` once the writer is told there are no more.
    to_writer: Option<SyncSender<Batch>>,
    /// Written batches, back from the writer to be filled again.
    spare: Receiver<Batch>,
    room: Arc<Room>,
    writer: Option<JoinHandle<Result<(), RecordError>>>,
    /// This sample's events, sorted before they go into the batch.
    pending: Vec<EventRow>,
    /// Whether applied thrust, link samples and transmissions are recorded (the files exist for
    /// them).
    thrust_expected: bool,
    links_expected: bool,
    medium_expected: bool,
    /// Samples whose states came in.
    samples: u64,
    /// Follower ids, scenario order.
    ids: Vec<u32>,
    /// The run directory, as its errors name it.
    dir: String,
    /// Per follower (scenario order): samples recorded, and of them events.
    pub counts: Vec<FollowerCount>,
}

/// A batch aims at this many bytes of records (at least one sample): the writer is woken once
/// a batch, not once a sample.
pub const BATCH_BYTES: usize = 128 << 10;

/// Full batches that may wait for the writer; the run's thread waits beyond them.
pub const QUEUED_BATCHES: usize = 2;

/// Samples of records, in the order the engine gave them.
#[derive(Default)]
struct Batch {
    states: Vec<StateSample>,
    /// Follower index (scenario order) and its sample.
    followers: Vec<(usize, FollowerSample)>,
    events: Vec<EventRow>,
    thrusters: Vec<ThrustRow>,
    links: Vec<LinkSample>,
    transmissions: Vec<Transmission>,
    /// Where each sample's records end in the vectors above (states, followers, events,
    /// thrusters, links, transmissions): the writer writes the batch sample by sample, so that
    /// the files of a killed run are at most a sample apart.
    ends: Vec<[usize; 6]>,
    /// Samples whose states are in the batch.
    samples: u64,
}

impl Batch {
    fn lens(&self) -> [usize; 6] {
        [
            self.states.len(),
            self.followers.len(),
            self.events.len(),
            self.thrusters.len(),
            self.links.len(),
            self.transmissions.len(),
        ]
    }

    /// Ends the sample being gathered, if it has any record.
    fn close(&mut self) {
        let lens = self.lens();
        if lens != self.ends.last().copied().unwrap_or_default() {
            self.ends.push(lens);
        }
    }

    fn clear(&mut self) {
        self.states.clear();
        self.followers.clear();
        self.events.clear();
        self.thrusters.clear();
        self.links.clear();
        self.transmissions.clear();
        self.ends.clear();
        self.samples = 0;
    }
}

/// The room the writer has allocated, as the run's thread reads it.
struct Room {
    /// Samples whose records have room in every file: sample k may be recorded once k < until.
    until: AtomicU64,
    /// The writer stopped on an error (its thread's result says which).
    broken: AtomicBool,
    state: Mutex<RoomState>,
    changed: Condvar,
}

#[derive(Default)]
struct RoomState {
    /// Why there is no room past `until` (a full disk), for the run's thread to take.
    failed: Option<RecordError>,
    /// The run's thread waits for room.
    waiting: bool,
}

impl Room {
    /// Publishes a new `until`, or a failure, and wakes the run's thread if it waits.
    fn tell(&self, change: impl FnOnce(&Room, &mut RoomState)) {
        let mut state = self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        change(self, &mut state);
        if std::mem::take(&mut state.waiting) {
            self.changed.notify_one();
        }
    }
}

/// Why a `muv sim` stops before its last sample: the model diverged, or a recording could not be
/// written (the engine's error with a [`RunWriter`]).
#[derive(Debug, thiserror::Error)]
pub enum Halt {
    /// The model left its domain.
    #[error(transparent)]
    Diverged(#[from] Divergence),
    /// A recording failed, [`RecordError::NoSpace`] when the disk filled.
    #[error(transparent)]
    Record(#[from] RecordError),
}

impl RunWriter {
    /// Creates the recordings of a run of `scenario` in `dir`, with room for the whole run
    /// reserved in the files (sparse: nothing is allocated until a sample is, see
    /// [`RunWriter`]), and starts their writer thread.
    pub fn create(dir: &RunDir, scenario: &Scenario) -> Result<Self, RecordError> {
        let steps = scenario.steps();
        let ids = scenario.follower_ids();
        let n = ids.len();
        let states = BinWriter::create(&dir.states_bin(), steps as usize * (n + 1) * STATE_RECORD_MAX)?;
        let followers = ids
            .iter()
            .map(|id| BinWriter::create(&dir.follower_bin(*id), steps as usize * FOLLOWER_RECORD_MAX))
            .collect::<Result<_, RecordError>>()?;
        let network = scenario.network();
        let thrust_expected = Plant::new(scenario).has_thruster_faults();
        let files = Files {
            states,
            followers,
            events: BinWriter::create(&dir.events_bin(), 1 << 16)?,
            thrusters: None,
            links: None,
            medium: None,
            medium_vehicles: network.is_shared().then_some(n + 1),
            thrust_expected,
            link_edges: (!network.is_ideal()).then(|| network.edges()),
            steps: steps as usize,
            dir: dir.clone(),
        };
        let per_sample = (n + 1) * std::mem::size_of::<StateSample>()
            + n * std::mem::size_of::<(usize, FollowerSample)>()
            + files.link_edges.unwrap_or(0) * std::mem::size_of::<LinkSample>()
            + files.medium_vehicles.unwrap_or(0) * std::mem::size_of::<Transmission>();
        let batch_samples = (BATCH_BYTES / per_sample.max(1)).max(1) as u64;
        // Room ahead of the samples written for every batch that may be on its way, and one.
        let ahead = batch_samples * (QUEUED_BATCHES as u64 + 3);
        let (to_writer, batches) = std::sync::mpsc::sync_channel(QUEUED_BATCHES);
        let (to_spare, spare) = std::sync::mpsc::sync_channel(QUEUED_BATCHES + 1);
        let room = Arc::new(Room {
            until: AtomicU64::new(0),
            broken: AtomicBool::new(false),
            state: Mutex::new(RoomState::default()),
            changed: Condvar::new(),
        });
        let writer = std::thread::Builder::new()
            .name("muv-recordings".into())
            .spawn({
                let room = room.clone();
                move || files.serve(batches, to_spare, &room, ahead, steps)
            })
            .map_err(|e| RecordError::io(dir.path(), e))?;
        Ok(RunWriter {
            batch: Batch::default(),
            batch_samples,
            to_writer: Some(to_writer),
            spare,
            room,
            writer: Some(writer),
            pending: Vec::with_capacity(n),
            thrust_expected,
            links_expected: !network.is_ideal(),
            medium_expected: network.is_shared(),
            samples: 0,
            counts: ids.iter().map(|id| FollowerCount { id: *id, samples: 0, events: 0 }).collect(),
            ids,
            dir: dir.path().display().to_string(),
        })
    }

    /// The sample's events, sorted, into the batch.
    fn flush_events(&mut self) {
        self.pending.sort();
        self.batch.events.append(&mut self.pending);
    }

    /// Hands the batch to the writer and takes an empty one.
    fn send(&mut self) -> Result<(), RecordError> {
        self.batch.close();
        if self.batch.ends.is_empty() {
            return Ok(());
        }
        let empty = self.spare.try_recv().unwrap_or_default();
        let full = std::mem::replace(&mut self.batch, empty);
        let sent = self.to_writer.as_ref().is_some_and(|w| w.send(full).is_ok());
        if sent { Ok(()) } else { Err(self.writer_error()) }
    }

    /// The error the writer stopped on (joined: it has stopped).
    fn writer_error(&mut self) -> RecordError {
        self.to_writer = None;
        let failed = match self.writer.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => Some(e),
            // A panic of the writer is a bug of muv: it stays a panic.
            Some(Err(panic)) => std::panic::resume_unwind(panic),
            Some(Ok(Ok(()))) | None => None,
        };
        failed.unwrap_or_else(|| RecordError::Format {
            path: self.dir.clone(),
            reason: "the recordings' writer stopped before the run".into(),
        })
    }

    /// Waits until sample `k` has room in every file, or returns why it has none.
    fn wait_room(&mut self, k: u64) -> Result<(), RecordError> {
        if k < self.room.until.load(Ordering::Acquire) {
            return Ok(());
        }
        // The writer allocates ahead of what it has written: what is gathered goes first.
        self.send()?;
        let room = self.room.clone();
        let mut state = room.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        loop {
            if k < room.until.load(Ordering::Acquire) {
                return Ok(());
            }
            if let Some(e) = state.failed.take() {
                return Err(e);
            }
            if room.broken.load(Ordering::Acquire) {
                drop(state);
                return Err(self.writer_error());
            }
            state.waiting = true;
            state = room.changed.wait(state).unwrap_or_else(|poisoned| poisoned.into_inner());
        }
    }

    /// Writes the last events and cuts every file to its records, once the writer has written
    /// every batch.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.flush_events();
        self.send()?;
        self.to_writer = None;
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(panic)) => std::panic::resume_unwind(panic),
            None => Ok(()),
        }
    }
}

impl Drop for RunWriter {
    /// A run that ends on an error: the writer writes what it was given and cuts the files.
    fn drop(&mut self) {
        self.to_writer = None;
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
    }
}

impl Recorder for RunWriter {
    type Error = Halt;
    fn states(&mut self, states: &[StateSample]) -> Result<(), Halt> {
        if self.room.broken.load(Ordering::Relaxed) {
            return Err(self.writer_error().into());
        }
        // A new sample: the previous one's events are all in (their room was allocated with it).
        self.batch.close();
        if self.batch.samples >= self.batch_samples {
            self.send()?;
        }
        self.flush_events();
        self.wait_room(self.samples)?;
        self.batch.states.extend_from_slice(states);
        self.batch.samples += 1;
        self.samples += 1;
        Ok(())
    }
    fn follower(&mut self, index: usize, sample: &FollowerSample) -> Result<(), Halt> {
        self.batch.followers.push((index, *sample));
        self.counts[index].samples += 1;
        if sample.event {
            self.counts[index].events += 1;
            self.pending.push(EventRow::of(self.ids[index], sample));
        }
        Ok(())
    }
    fn thrust(&mut self, step: u64, index: usize, applied: &[f64; 8]) -> Result<(), Halt> {
        // Told without thruster faults in the scenario: not this engine's.
        if self.thrust_expected {
            self.batch.thrusters.push(ThrustRow { step, follower: self.ids[index], applied: *applied });
        }
        Ok(())
    }
    fn links(&mut self, samples: &[LinkSample]) -> Result<(), Halt> {
        if self.links_expected {
            self.batch.links.extend_from_slice(samples);
        }
        Ok(())
    }
    fn transmissions(&mut self, started: &[Transmission]) -> Result<(), Halt> {
        if self.medium_expected {
            self.batch.transmissions.extend_from_slice(started);
        }
        Ok(())
    }
}

/// The files of a [`RunWriter`], on its writer thread.
struct Files {
    states: BinWriter<StateSample>,
    followers: Vec<BinWriter<FollowerSample>>,
    events: BinWriter<EventRow>,
    thrusters: Option<BinWriter<ThrustRow>>,
    links: Option<BinWriter<LinkSample>>,
    /// The shared channel's transmissions (`medium.bin`), with the vehicles' count when they
    /// share one.
    medium: Option<BinWriter<Transmission>>,
    medium_vehicles: Option<usize>,
    /// Whether the engine will report applied thrust (a scenario with thruster faults), and the
    /// link samples of how many edges (links that are not ideal): their files are created with
    /// the first sample's room, as medium.bin is.
    thrust_expected: bool,
    link_edges: Option<usize>,
    /// Samples of the run (the capacity of the files created later).
    steps: usize,
    dir: RunDir,
}

impl Files {
    /// The writer thread: room for `ahead` samples past those written (up to the run's
    /// `steps`), published in `room`, then each batch written, until the run's thread hangs up.
    fn serve(
        mut self,
        batches: Receiver<Batch>,
        spare: SyncSender<Batch>,
        room: &Room,
        ahead: u64,
        steps: u64,
    ) -> Result<(), RecordError> {
        let (mut written, mut until, mut no_room) = (0u64, 0u64, false);
        loop {
            let target = (written + ahead).min(steps);
            if !no_room && target > until {
                match self.reserve(target - written) {
                    Ok(()) => {
                        until = target;
                        room.tell(|room, _| room.until.store(until, Ordering::Release));
                    }
                    // The samples with room are still written; the run stops at the first without.
                    Err(e) => {
                        no_room = true;
                        room.tell(|_, state| state.failed = Some(e));
                    }
                }
            }
            let Ok(mut batch) = batches.recv() else { break };
            if let Err(e) = self.write(&batch) {
                room.tell(|room, _| room.broken.store(true, Ordering::Release));
                return Err(e);
            }
            written += batch.samples;
            batch.clear();
            let _ = spare.try_send(batch);
        }
        self.finish()
    }

    /// Allocates every file's room for `samples` samples past those written: their states, a
    /// record per follower, an event per follower (and the events of the last sample written,
    /// which come with the next), their link samples and applied thrust, each at the most
    /// bytes its record takes.
    fn reserve(&mut self, samples: u64) -> Result<(), RecordError> {
        let samples = samples as usize;
        let n = self.followers.len();
        if self.thrust_expected && self.thrusters.is_none() {
            self.thrusters = Some(BinWriter::create(&self.dir.thrusters_bin(), self.steps * n * THRUST_RECORD_MAX)?);
        }
        if let Some(edges) = self.link_edges
            && self.links.is_none()
        {
            self.links = Some(BinWriter::create(&self.dir.links_bin(), self.steps * edges * LINK_RECORD_MAX)?);
        }
        self.states.reserve(samples * (n + 1) * STATE_RECORD_MAX)?;
        for w in &mut self.followers {
            w.reserve(samples * FOLLOWER_RECORD_MAX)?;
        }
        self.events.reserve((samples + 1) * n * EVENT_RECORD_MAX)?;
        if let Some(w) = self.thrusters.as_mut() {
            w.reserve(samples * n * THRUST_RECORD_MAX)?;
        }
        if let (Some(w), Some(edges)) = (self.links.as_mut(), self.link_edges) {
            w.reserve(samples * edges * LINK_RECORD_MAX)?;
        }
        if let Some(vehicles) = self.medium_vehicles {
            if self.medium.is_none() {
                let bytes = self.steps * vehicles * TRANSMISSION_RECORD_MAX;
                self.medium = Some(BinWriter::create(&self.dir.medium_bin(), bytes)?);
            }
            if let Some(w) = self.medium.as_mut() {
                w.reserve(samples * vehicles * TRANSMISSION_RECORD_MAX)?;
            }
        }
        Ok(())
    }

    /// Writes a batch, sample by sample.
    fn write(&mut self, batch: &Batch) -> Result<(), RecordError> {
        let mut from = [0usize; 6];
        for end in &batch.ends {
            batch.events[from[2]..end[2]].iter().try_for_each(|e| self.events.push(e))?;
            batch.states[from[0]..end[0]].iter().try_for_each(|s| self.states.push(s))?;
            batch.followers[from[1]..end[1]].iter().try_for_each(|(i, s)| self.followers[*i].push(s))?;
            if let Some(w) = self.thrusters.as_mut() {
                batch.thrusters[from[3]..end[3]].iter().try_for_each(|r| w.push(r))?;
            }
            if let Some(w) = self.links.as_mut() {
                batch.links[from[4]..end[4]].iter().try_for_each(|s| w.push(s))?;
            }
            if let Some(w) = self.medium.as_mut() {
                batch.transmissions[from[5]..end[5]].iter().try_for_each(|t| w.push(t))?;
            }
            from = *end;
        }
        Ok(())
    }

    /// Cuts every file to its records.
    fn finish(self) -> Result<(), RecordError> {
        self.states.finish()?;
        for w in self.followers {
            w.finish()?;
        }
        self.events.finish()?;
        if let Some(w) = self.thrusters {
            w.finish()?;
        }
        if let Some(w) = self.links {
            w.finish()?;
        }
        if let Some(w) = self.medium {
            w.finish()?;
        }
        Ok(())
    }
}

/// A recording's records with the next one in view; an absent file has none.
type Stream<T> = Peekable<Records<T>>;

fn open<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<Option<Stream<T>>, RecordError> {
    if path.is_file() { Ok(Some(Records::open(path)?.peekable())) } else { Ok(None) }
}

/// The next record of `stream` if it is of sample `step`.
fn next_at<T: serde::de::DeserializeOwned>(
    stream: &mut Option<Stream<T>>,
    step: u64,
    at: impl Fn(&T) -> u64,
) -> Result<Option<T>, RecordError> {
    let Some(s) = stream.as_mut() else { return Ok(None) };
    match s.peek() {
        Some(Ok(x)) if at(x) == step => s.next().transpose(),
        Some(Ok(_)) | None => Ok(None),
        Some(Err(_)) => s.next().transpose(),
    }
}

/// The step of the next record of `stream`, if any (an error is reported by [`next_at`]).
fn peek_step<T: serde::de::DeserializeOwned>(stream: &mut Option<Stream<T>>, at: impl Fn(&T) -> u64) -> Option<u64> {
    match stream.as_mut()?.peek()? {
        Ok(x) => Some(at(x)),
        // The error is taken at the next read: report it at once.
        Err(_) => Some(0),
    }
}

/// Writes the CSV views and `report.json` of the run in `dir` from its recordings (states.bin,
/// `follower-<i>.bin`, events.bin, links.bin, thrusters.bin) in one pass, and returns the report.
/// `derive_events`: events.csv from the followers' event flags rather than from events.bin (a
/// `muv run` whose monitor died before it recorded any). A partial last sample of states.bin
/// (a physics killed while writing it) is left out, as the launcher leaves it.
/// `views`: the CSV views to write (resolved: [`CsvViews::resolve`]).
pub fn finish(
    dir: &RunDir,
    scenario: &Scenario,
    info: &RunInfo,
    derive_events: bool,
    views: CsvViews,
) -> Result<Report, RunDirError> {
    finish_with(dir, scenario, info, derive_events, views, |_| {})
}

/// [`finish`], with `complete` adding to the report what only its runtime knows (the launcher
/// of `muv run`: its processes' statistics) before it is written: report.json is written once,
/// into the room the run reserved for it, which a second write on a full disk would not have.
pub fn finish_with(
    dir: &RunDir,
    scenario: &Scenario,
    info: &RunInfo,
    derive_events: bool,
    views: CsvViews,
    complete: impl FnOnce(&mut Report),
) -> Result<Report, RunDirError> {
    let (followers, constants, views_failed) = match pass(dir, scenario, info, derive_events, views) {
        // The views had no room: the report has its own (reserved by the run), and the views
        // wait for `muv export DIR --csv`.
        Err(e) if e.no_space_path().is_some() && views != CsvViews::None => {
            let (followers, constants) = pass(dir, scenario, info, derive_events, CsvViews::None)?;
            (followers, constants, Some(e))
        }
        other => other.map(|(f, c)| (f, c, None))?,
    };
    let mut report = report::build_with(info, followers);
    for f in &mut report.followers {
        let allowed = scenario.follower(f.id).and_then(|s| s.program.as_ref()).map(|name| format!("program {name}"));
        f.program = scenario.command_of(f.id).map(muv_fleet::scenario::shown).or(allowed);
    }
    // JSON has no NaN or ∞: bounds that are not all finite numbers (gains at the edge of f64)
    // are left out rather than written as nulls that would read as "no bound".
    report.bounds = Some(bounds::fixed_time_bounds_with(scenario, REPORT_OMEGA, &constants)).filter(|b| b.is_finite());
    complete(&mut report);
    dir.write_report(&report)?;
    match views_failed {
        Some(source) => Err(RunDirError::ViewsNoRoom { source, dir: dir.path().to_path_buf() }),
        None => Ok(report),
    }
}

/// The pass of [`finish`], which writes the views and returns the followers' metrics and the
/// measured constants.
fn pass(
    dir: &RunDir,
    scenario: &Scenario,
    info: &RunInfo,
    derive_events: bool,
    views: CsvViews,
) -> Result<(Vec<report::FollowerReport>, bounds::ProofConstants), RecordError> {
    std::thread::scope(|scope| {
        // Formatting text dominates: the states (half of the bytes) and the events go on a second
        // thread, which reads its own copy of states.bin.
        let other = scope.spawn(|| match views.vehicles() {
            true => states_and_events(dir, scenario, info, derive_events),
            false => Ok(()),
        });
        let pass = follower_pass(dir, scenario, info, derive_events, views);
        // A panic of the writer is a bug of muv: it stays a panic, not a file's format error.
        let other = other.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        other.and(pass)
    })
}

/// Writes the CSV views of the run in `dir` from its recordings (`muv export RUN_DIR --csv`),
/// report.json untouched: what a run with `--csv none` or a large fleet left out.
pub fn write_views(dir: &RunDir, views: CsvViews) -> Result<(), RunDirError> {
    let report = dir.read_report()?;
    let scenario = dir.load_scenario()?;
    let info = RunInfo::of_report(&report, &scenario);
    // A run whose monitor died before recording an event has its events in the followers' flags.
    let derive = Records::<EventRow>::open(&dir.events_bin()).map_or(true, |mut r| r.next().is_none());
    let views = match views {
        CsvViews::Auto => CsvViews::All,
        v => v,
    };
    pass(dir, &scenario, &info, derive, views)?;
    Ok(())
}

/// states.csv (whole samples only) and, unless they are derived, events.csv.
fn states_and_events(
    dir: &RunDir,
    scenario: &Scenario,
    info: &RunInfo,
    derive_events: bool,
) -> Result<(), RecordError> {
    let dt = info.dt;
    let per_sample = scenario.file.followers.len() + 1;
    let mut csv = StatesCsv::create(&dir.states_csv(), dt)?;
    let mut group: Vec<StateSample> = Vec::with_capacity(per_sample);
    // A run stopped before its first sample (interrupted during start-up) has no states.bin:
    // its views are empty. Any other run without it is a broken directory.
    let states = match info.steps {
        0 => open::<StateSample>(&dir.states_bin())?,
        _ => Some(Records::<StateSample>::open(&dir.states_bin())?.peekable()),
    };
    for s in states.into_iter().flatten() {
        let s = s?;
        if group.first().is_some_and(|g| g.step != s.step) {
            group.iter().try_for_each(|g| csv.push(g))?;
            group.clear();
        }
        group.push(s);
    }
    if group.len() == per_sample {
        group.iter().try_for_each(|g| csv.push(g))?;
    }
    csv.finish()?;
    if !derive_events {
        let mut csv = EventsCsv::create(&dir.events_csv(), dt)?;
        if dir.events_bin().is_file() {
            for e in Records::<EventRow>::open(&dir.events_bin())? {
                csv.push(&e?)?;
            }
        }
        csv.finish()?;
    }
    Ok(())
}

/// The followers' CSVs, their metrics and the proofs' constants, sample by sample; with
/// `derive_events`, events.csv too.
fn follower_pass(
    dir: &RunDir,
    scenario: &Scenario,
    info: &RunInfo,
    derive_events: bool,
    views: CsvViews,
) -> Result<(Vec<report::FollowerReport>, bounds::ProofConstants), RecordError> {
    let fleet = PassFleet {
        ids: scenario.follower_ids(),
        neighbours: scenario.file.followers.iter().map(|f| f.neighbours.iter().map(|n| n.id).collect()).collect(),
        with_ages: !scenario.network().is_ideal(),
    };
    let per_sample = fleet.ids.len() + 1;
    let inputs = PassInputs::open(dir, &fleet)?;
    let applied = inputs.thrusters.is_some();
    let views = PassViews::create(dir, info.dt, &fleet, views, applied, derive_events)?;
    let mut pass = FollowerPass {
        end: info.end(),
        per_sample,
        derive_events,
        meters: fleet.ids.iter().map(|id| FollowerMeters::new(*id, info, applied)).collect(),
        constants: ConstantsMeter::new(scenario, report::RMS_FROM_S),
        index: fleet.ids.iter().copied().zip(0..).collect(),
        fleet,
        inputs,
        views,
        group: Vec::with_capacity(per_sample),
        ages: HashMap::new(),
        row: Vec::new(),
        step_events: Vec::new(),
    };
    while let Some(k) = pass.inputs.next_step() {
        pass.sample(k)?;
    }
    let FollowerPass { views, meters, constants, .. } = pass;
    views.finish()?;
    Ok((meters.into_iter().map(|m| m.finish(info)).collect(), constants.finish()))
}

/// The followers as [`follower_pass`] walks them, in scenario order: their ids, their
/// neighbours' ids, and whether the packets they got have ages (links that are not ideal).
struct PassFleet {
    ids: Vec<u32>,
    neighbours: Vec<Vec<u32>>,
    with_ages: bool,
}

/// The recordings [`follower_pass`] reads, each walked sample by sample (`None`: the run has no
/// such file).
struct PassInputs {
    states: Option<Stream<StateSample>>,
    // Per follower, in scenario order.
    samples: Vec<Option<Stream<FollowerSample>>>,
    links: Option<Stream<LinkSample>>,
    thrusters: Option<Stream<ThrustRow>>,
}

impl PassInputs {
    /// Opens the recordings of `fleet`'s run; links.bin only for the ages.
    fn open(dir: &RunDir, fleet: &PassFleet) -> Result<Self, RecordError> {
        let states = open::<StateSample>(&dir.states_bin())?;
        let samples = fleet.ids.iter().map(|id| open(&dir.follower_bin(*id))).collect::<Result<_, _>>()?;
        let links = if fleet.with_ages { open::<LinkSample>(&dir.links_bin())? } else { None };
        let thrusters = open::<ThrustRow>(&dir.thrusters_bin())?;
        Ok(PassInputs { states, samples, links, thrusters })
    }

    /// The next sample any recording has.
    fn next_step(&mut self) -> Option<u64> {
        [
            peek_step(&mut self.states, |s: &StateSample| s.step),
            peek_step(&mut self.links, |l: &LinkSample| l.step),
            peek_step(&mut self.thrusters, |r: &ThrustRow| r.step),
        ]
        .into_iter()
        .chain(self.samples.iter_mut().map(|s| peek_step(s, |x: &FollowerSample| x.step)))
        .flatten()
        .min()
    }
}

/// The views [`follower_pass`] writes, each `None` when not asked for.
struct PassViews {
    // Per follower, in scenario order.
    followers: Vec<Option<FollowerCsv>>,
    thrusters: Option<ThrustersCsv>,
    events: Option<EventsCsv>,
}

impl PassViews {
    /// The follower CSVs (with the ages of their neighbours' packets, if any), thrusters.csv
    /// when thrust was `applied` (recorded) and events.csv when `derive_events`, as `views` asks.
    fn create(
        dir: &RunDir,
        dt: f64,
        fleet: &PassFleet,
        views: CsvViews,
        applied: bool,
        derive_events: bool,
    ) -> Result<Self, RecordError> {
        let followers = fleet
            .ids
            .iter()
            .zip(&fleet.neighbours)
            .map(|(id, n)| {
                views
                    .followers()
                    .then(|| FollowerCsv::create(&dir.follower_csv(*id), dt, fleet.with_ages.then_some(&n[..])))
                    .transpose()
            })
            .collect::<Result<_, _>>()?;
        let thrusters = match applied && views.vehicles() {
            true => Some(ThrustersCsv::create(&dir.thrusters_csv(), dt)?),
            false => None,
        };
        let events = match derive_events && views.vehicles() {
            true => Some(EventsCsv::create(&dir.events_csv(), dt)?),
            false => None,
        };
        Ok(PassViews { followers, thrusters, events })
    }

    fn finish(self) -> Result<(), RecordError> {
        self.followers.into_iter().flatten().try_for_each(FollowerCsv::finish)?;
        self.thrusters.map(ThrustersCsv::finish).transpose()?;
        self.events.map(EventsCsv::finish).transpose()?;
        Ok(())
    }
}

/// [`follower_pass`] between two samples: the run's shape, its recordings and views, what is
/// measured so far, and the buffers every sample reuses.
struct FollowerPass {
    fleet: PassFleet,
    // The metrics count the samples before it.
    end: u64,
    per_sample: usize,
    derive_events: bool,
    inputs: PassInputs,
    views: PassViews,
    meters: Vec<FollowerMeters>,
    constants: ConstantsMeter,
    // Follower id → its place in scenario order.
    index: HashMap<u32, usize>,
    // This sample's states, the ages of its packets (from, to), a follower's row of ages and
    // the events it derived.
    group: Vec<StateSample>,
    ages: HashMap<(u32, u32), u64>,
    row: Vec<Option<u64>>,
    step_events: Vec<EventRow>,
}

impl FollowerPass {
    /// Sample `k` of every recording: the states, the links' ages, the followers, the thrust,
    /// then the sample's derived events.
    fn sample(&mut self, k: u64) -> Result<(), RecordError> {
        self.states(k)?;
        self.links(k)?;
        self.followers(k)?;
        self.thrusters(k)?;
        self.events()
    }

    fn states(&mut self, k: u64) -> Result<(), RecordError> {
        self.group.clear();
        while let Some(s) = next_at(&mut self.inputs.states, k, |s: &StateSample| s.step)? {
            self.group.push(s);
        }
        // A partial sample (the last one of a killed physics) is no sample.
        if self.group.len() == self.per_sample && k < self.end {
            self.group.iter().for_each(|s| self.constants.state(s));
        }
        Ok(())
    }

    fn links(&mut self, k: u64) -> Result<(), RecordError> {
        self.ages.clear();
        while let Some(l) = next_at(&mut self.inputs.links, k, |l: &LinkSample| l.step)? {
            self.ages.insert((l.from, l.to), l.age);
        }
        Ok(())
    }

    fn followers(&mut self, k: u64) -> Result<(), RecordError> {
        let fleet = &self.fleet;
        for (f, id) in fleet.ids.iter().enumerate() {
            while let Some(s) = next_at(&mut self.inputs.samples[f], k, |x: &FollowerSample| x.step)? {
                if let Some(csv) = self.views.followers[f].as_mut() {
                    self.row.clear();
                    if fleet.with_ages {
                        self.row.extend(fleet.neighbours[f].iter().map(|j| self.ages.get(&(*j, *id)).copied()));
                    }
                    csv.push(&s, &self.row)?;
                }
                if k < self.end {
                    self.meters[f].push(&s);
                    self.constants.follower(f, *id, &s);
                }
                if self.derive_events && s.event {
                    self.step_events.push(EventRow::of(*id, &s));
                }
            }
        }
        Ok(())
    }

    fn thrusters(&mut self, k: u64) -> Result<(), RecordError> {
        while let Some(r) = next_at(&mut self.inputs.thrusters, k, |r: &ThrustRow| r.step)? {
            if let Some(csv) = self.views.thrusters.as_mut() {
                csv.push(&r)?;
            }
            if r.step < self.end
                && let Some(f) = self.index.get(&r.follower)
            {
                self.meters[*f].applied(&r);
            }
        }
        Ok(())
    }

    /// The events the followers' flags gave this sample, in (step, follower) order.
    fn events(&mut self) -> Result<(), RecordError> {
        if let Some(csv) = self.views.events.as_mut() {
            self.step_events.sort();
            self.step_events.iter().try_for_each(|e| csv.push(e))?;
            self.step_events.clear();
        }
        Ok(())
    }
}
