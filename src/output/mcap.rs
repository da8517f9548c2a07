//! `muv export RUN_DIR --mcap FILE`: a run directory as one MCAP file that Foxglove (and the
//! rosbag2 tools, Rerun) open.
//!
//! Every channel is JSON with a JSON schema (schema encoding `jsonschema`, message encoding
//! `json`); log and publish times are the simulation time t_k = k·dt in nanoseconds.
//!
//! | topic | schema | one message per |
//! | --- | --- | --- |
//! | `/tf` | `foxglove.FrameTransform` | run: `world` (ENU) → `ned`, at t = 0 |
//! | `/vehicle/<id>/pose` | `foxglove.PoseInFrame` | vehicle (leader 0 included) and sample: frame `ned`, position states.csv's x, y, z, orientation the ZYX quaternion of φ, θ, ψ |
//! | `/vehicle/<id>/errors` | `muv.Errors` | follower sample: η̃, ν̃ |
//! | `/vehicle/<id>/disturbance` | `muv.Disturbance` | follower sample: the true f and the estimate f̂, body frame |
//! | `/vehicle/<id>/gamma_hat` | `muv.GammaHat` | follower sample: γ̂ |
//! | `/vehicle/<id>/tau` | `muv.Tau` | follower sample: τ̄ and the held τ |
//! | `/vehicle/<id>/thrusters` | `muv.Thrusters` | follower sample: T = E⁺τ, before saturation |
//! | `/vehicle/<id>/events` | `muv.Event` | transmission: its sequence number |
//! | `/vehicle/<id>/stats` | `muv.FollowerStats` | follower sample: ‖η̃‖, events per second, savings % |
//! | `/scene` | `foxglove.SceneUpdate` | 0.1 s of simulated time: the vehicles, the graph, the leader's path, pulses |
//! | `/faults` | `muv.Fault` | fault of report.json, at its simulated time |
//! | `/log` | `foxglove.Log` | the same faults, as lines of Foxglove's log panel |
//!
//! The channels that `muv run --foxglove` serves live are written by the same
//! [`Out`] ([`crate::channels`]); metadata `muv` holds the scenario, the
//! controller and dt.
//!
//! The file is written to a temporary file beside FILE and renamed over it once complete, so a
//! failed export never leaves a partial file.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::channels::{
    self, FaultLine, FollowerStats, Out, SCENE_EVERY_S, Scene, Schema, Sink, Stamp, Trail, seconds_ns, step_ns,
};
use crate::record::RunRecord;
use crate::report::Report;
use crate::run_dir::{RunDir, RunDirError};
use muv_fleet::link::LinkSample;

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The run directory is not a run or its recordings do not read.
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    /// The run's scenario.toml does not load (its graph is drawn in the scene).
    #[error(transparent)]
    Scenario(#[from] muv_fleet::scenario::ScenarioError),
    /// FILE cannot be written (its directory is missing or read-only, it is a directory, …).
    #[error("{}: {reason}", .path.display())]
    Output {
        /// The MCAP file asked for.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

impl ExportError {
    /// Whether the user can fix it (exit code 2): every case but an I/O failure inside the run.
    pub fn is_usage(&self) -> bool {
        match self {
            ExportError::RunDir(e) => e.is_usage(),
            ExportError::Output { .. } | ExportError::Scenario(_) => true,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// Channels (topics).
    pub channels: usize,
    /// Messages, all channels.
    pub messages: u64,
}

pub use crate::channels::{NED_FRAME, POSE_SCHEMA, TRANSFORM_SCHEMA, WORLD_FRAME, orientation, pose_topic};

/// Writes the MCAP file of run directory `run` to `file` (see the module's table).
pub fn export(run: &RunDir, file: &Path) -> Result<ExportSummary, ExportError> {
    let (report, record) = run.read_record()?;
    let output = |reason: String| ExportError::Output { path: file.to_path_buf(), reason };
    if file.is_dir() {
        return Err(output("is a directory".into()));
    }
    let parent = match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    // A temporary file beside FILE: the rename that publishes it stays on one file system.
    // Created with the mode a plain create gives (0666 less the umask), not tempfile's 0600:
    // the published file is the user's like every other file muv writes.
    let mut tmp = tempfile::Builder::new()
        .prefix(".muv-export-")
        .suffix(".mcap.tmp")
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
        .tempfile_in(parent)
        .map_err(|e| output(format!("cannot write in {}: {e}", parent.display())))?;
    let summary = {
        let writer = ::mcap::Writer::new(BufWriter::new(tmp.as_file_mut())).map_err(|e| output(e.to_string()))?;
        let sink = McapSink { w: writer, schemas: BTreeMap::new(), seqs: BTreeMap::new() };
        let mut out = Out::new(sink);
        metadata(&mut out.sink.w, &report).map_err(output)?;
        // The channels in this order: the frame, the vehicles' poses, the followers', the
        // scene, the faults.
        out.transform(0).map_err(output)?;
        for s in &record.states {
            out.pose(s.id, &s.eta, step_ns(s.step, report.dt)).map_err(output)?;
        }
        followers(&mut out, &record, report.dt).map_err(output)?;
        let scenario = run.load_scenario()?;
        scene(&mut out, &record, &channels::edges(&scenario), report.dt).map_err(output)?;
        faults(&mut out, &report).map_err(output)?;
        let messages = out.messages;
        let channels = out.channels();
        out.sink.w.finish().map_err(|e| output(e.to_string()))?;
        ExportSummary { channels, messages }
    };
    tmp.persist(file).map_err(|e| output(e.error.to_string()))?;
    Ok(summary)
}

/// An MCAP file as a [`Sink`]: its writer, the schemas written, each channel's last sequence
/// number.
struct McapSink<W: std::io::Write + std::io::Seek> {
    w: ::mcap::Writer<W>,
    schemas: BTreeMap<&'static str, u16>,
    seqs: BTreeMap<u16, u32>,
}

impl<W: std::io::Write + std::io::Seek> Sink for McapSink<W> {
    type Channel = u16;

    fn channel(&mut self, topic: &str, schema: &Schema) -> Result<u16, String> {
        let id = match self.schemas.get(schema.name) {
            Some(id) => *id,
            None => {
                let id = self.w.add_schema(schema.name, "jsonschema", &schema.data).map_err(|e| e.to_string())?;
                self.schemas.insert(schema.name, id);
                id
            }
        };
        self.w.add_channel(id, topic, "json", &BTreeMap::new()).map_err(|e| e.to_string())
    }

    fn message(&mut self, channel: u16, stamp: u64, msg: &[u8]) -> Result<(), String> {
        let seq = self.seqs.entry(channel).or_insert(0);
        *seq += 1;
        let header = ::mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: stamp,
            publish_time: stamp,
        };
        self.w.write_to_known_channel(&header, msg).map_err(|e| e.to_string())
    }
}

/// The run's facts as MCAP metadata `muv` (live: the server's info): scenario, controller, dt.
fn metadata<W: std::io::Write + std::io::Seek>(w: &mut ::mcap::Writer<W>, report: &Report) -> Result<(), String> {
    let metadata = channels::metadata(&report.scenario, report.controller.name(), report.dt);
    w.write_metadata(&::mcap::records::Metadata { name: "muv".into(), metadata }).map_err(|e| e.to_string())
}

type File<'a> = Out<McapSink<BufWriter<&'a mut std::fs::File>>>;

/// Each follower's samples (the MCAP-only channels and the plot topic), then its events.
fn followers(out: &mut File<'_>, record: &RunRecord, dt: f64) -> Result<(), String> {
    // The true disturbance of a follower's sample is in its state of the same sample.
    let truth: BTreeMap<(u32, u64), [f64; 6]> =
        record.states.iter().filter(|s| s.id != 0).map(|s| ((s.id, s.step), s.disturbance)).collect();
    let events = events_by_follower(record);
    for (id, samples) in &record.followers {
        let steps = events.get(id).map_or(&[][..], Vec::as_slice);
        for s in samples {
            let stamp = step_ns(s.step, dt);
            let f = truth.get(&(*id, s.step)).copied().unwrap_or([0.0; 6]);
            out.follower_sample(*id, s, &f, stamp)?;
            out.stats(*id, &FollowerStats::at(s.step, dt, &s.eta_tilde, steps), stamp)?;
        }
    }
    let schema = || channels::number_schema("muv.Event", &[("seq", &[])]);
    for e in &record.events {
        if !record.followers.iter().any(|(id, _)| *id == e.follower) {
            continue;
        }
        let stamp = step_ns(e.step, dt);
        let msg = json!({"timestamp": Stamp::of(stamp), "seq": e.seq});
        out.send(&format!("/vehicle/{}/events", e.follower), "muv.Event", schema, stamp, &msg)?;
    }
    Ok(())
}

/// Each follower's transmissions, sample numbers ascending.
fn events_by_follower(record: &RunRecord) -> BTreeMap<u32, Vec<u64>> {
    let mut events: BTreeMap<u32, Vec<u64>> = BTreeMap::new();
    for e in &record.events {
        events.entry(e.follower).or_default().push(e.step);
    }
    events.values_mut().for_each(|v| v.sort_unstable());
    events
}

/// The scene every [`SCENE_EVERY_S`] of simulated time, a pulse on each follower that
/// transmitted since the previous one.
fn scene(out: &mut File<'_>, record: &RunRecord, edges: &[(u32, u32)], dt: f64) -> Result<(), String> {
    let every = ((SCENE_EVERY_S / dt).round() as u64).max(1);
    let events = events_by_follower(record);
    let mut trail = Trail::default();
    let mut at = 0;
    while at < record.states.len() {
        let step = record.states[at].step;
        let end = at + record.states[at..].iter().take_while(|s| s.step == step).count();
        let sample = &record.states[at..end];
        at = end;
        if let Some(leader) = sample.iter().find(|s| s.id == 0) {
            trail.push(step as f64 * dt, [leader.eta[0], leader.eta[1], leader.eta[2]]);
        }
        if !step.is_multiple_of(every) {
            continue;
        }
        let from = step.saturating_sub(every - 1);
        let fired = events.iter().filter(|(_, v)| v.iter().any(|e| (from..=step).contains(e))).map(|(id, _)| *id);
        let scene = Scene {
            vehicles: sample.iter().map(|s| (s.id, s.eta, s.alive)).collect(),
            edges,
            path: trail.points(),
            fired: fired.collect(),
            ages: ages(&record.links, step, edges, dt),
        };
        out.scene(&scene, step_ns(step, dt))?;
    }
    Ok(())
}

/// With links that are not ideal (`links.bin`): per edge (i, j) of `edges`, the age of the state
/// i held of j at `step`, s.
fn ages(links: &[LinkSample], step: u64, edges: &[(u32, u32)], dt: f64) -> Option<Vec<f64>> {
    if links.is_empty() {
        return None;
    }
    // Sample-major: this sample's records are one run of the list.
    let from = links.partition_point(|l| l.step < step);
    let to = links.partition_point(|l| l.step <= step);
    let held: BTreeMap<(u32, u32), u64> = links[from..to].iter().map(|l| ((l.to, l.from), l.age)).collect();
    Some(edges.iter().map(|e| held.get(e).map_or(0.0, |age| *age as f64 * dt)).collect())
}

/// `/faults` (report.json's faults as they are) and `/log` (each as a line), at their times.
fn faults(out: &mut File<'_>, report: &Report) -> Result<(), String> {
    for f in &report.faults {
        let stamp = seconds_ns(f.at_s);
        let mut msg = serde_json::to_value(f).map_err(|e| e.to_string())?;
        if let Some(o) = msg.as_object_mut() {
            o.insert("timestamp".into(), json!(Stamp::of(stamp)));
        }
        out.send("/faults", "muv.Fault", fault_schema, stamp, &msg)?;
    }
    for f in &report.faults {
        out.log(&FaultLine::of(f), seconds_ns(f.at_s))?;
    }
    if let Some(d) = &report.diverged {
        out.log(&FaultLine::divergence(d), seconds_ns(d.at_s))?;
    }
    Ok(())
}

fn fault_schema() -> Vec<u8> {
    let s = json!({
        "title": "muv.Fault",
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}},
            "kind": {"type": "string"},
            "follower": {"type": "integer"},
            "at_s": {"type": "number"},
            "detected_at_s": {"type": ["number", "null"]},
            "policy": {"type": ["string", "null"]},
            "duration_s": {"type": ["number", "null"]},
        }
    });
    serde_json::to_vec(&s).unwrap_or_default()
}
