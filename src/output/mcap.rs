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
//! | `/faults` | `muv.Fault` | fault of report.json, at its simulated time |
//!
//! The file is written to a temporary file beside FILE and renamed over it once complete, so a
//! failed export never leaves a partial file.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::json;

use crate::record::RunRecord;
use crate::report::Report;
use crate::run_dir::{RunDir, RunDirError};
use muv_fleet::engine::StateSample;
use muv_paper::control::FollowerSample;

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The run directory is not a run or its recordings do not read.
    #[error(transparent)]
    RunDir(#[from] RunDirError),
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
            ExportError::Output { .. } => true,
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

/// The schema name Foxglove's 3-D panel recognises for a pose.
pub const POSE_SCHEMA: &str = "foxglove.PoseInFrame";
/// The schema name Foxglove's 3-D panel recognises for a transform.
pub const TRANSFORM_SCHEMA: &str = "foxglove.FrameTransform";
/// The frame of every pose: the paper's NED.
pub const NED_FRAME: &str = "ned";
/// The root frame: ENU, so that the 3-D panel (z up) shows the fleet upright.
pub const WORLD_FRAME: &str = "world";

/// The pose topic of a vehicle.
pub fn pose_topic(id: u32) -> String {
    format!("/vehicle/{id}/pose")
}

/// Foxglove's `Time`.
#[derive(Serialize)]
struct Stamp {
    sec: u64,
    nsec: u32,
}

impl Stamp {
    fn of(ns: u64) -> Stamp {
        Stamp { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Serialize)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct Pose {
    position: Vec3,
    orientation: Quat,
}

#[derive(Serialize)]
struct PoseInFrame<'a> {
    timestamp: Stamp,
    frame_id: &'a str,
    pose: Pose,
}

/// Six components by the paper's names: a pose or pose error (x … ψ), a velocity (u … r), a
/// force and moment (X … N).
fn six(names: [&str; 6], v: &[f64; 6]) -> serde_json::Map<String, serde_json::Value> {
    names.iter().zip(v).map(|(n, x)| (n.to_string(), json!(x))).collect()
}

const POSE: [&str; 6] = ["x", "y", "z", "phi", "theta", "psi"];
const VELOCITY: [&str; 6] = ["u", "v", "w", "p", "q", "r"];
const WRENCH: [&str; 6] = ["X", "Y", "Z", "K", "M", "N"];

/// The orientation of a vehicle whose η has Euler angles φ, θ, ψ: R = Rz(ψ)Ry(θ)Rx(φ), the
/// paper's J₁(η) (eq. 1), as a unit quaternion (x, y, z, w).
pub fn orientation(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let q = nalgebra::UnitQuaternion::from_euler_angles(phi, theta, psi);
    [q.i, q.j, q.k, q.w]
}

/// World (ENU) → NED: the child's axes in the parent are north = y, east = x, down = −z, a
/// half turn about (x + y)/√2.
fn world_to_ned() -> Quat {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    Quat { x: s, y: s, z: 0.0, w: 0.0 }
}

/// A JSON schema of an object whose properties are all numbers (or objects of numbers).
fn number_schema(title: &str, fields: &[(&str, &[&str])]) -> Vec<u8> {
    let mut props = serde_json::Map::new();
    props.insert("timestamp".into(), time_schema());
    for (name, inner) in fields {
        let v = if inner.is_empty() {
            json!({"type": "number"})
        } else {
            let p: serde_json::Map<_, _> = inner.iter().map(|n| (n.to_string(), json!({"type": "number"}))).collect();
            json!({"type": "object", "properties": p})
        };
        props.insert(name.to_string(), v);
    }
    serde_json::to_vec(&json!({"title": title, "type": "object", "properties": props})).unwrap_or_default()
}

fn time_schema() -> serde_json::Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}})
}

fn vec3_schema() -> serde_json::Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quat_schema() -> serde_json::Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}})
}

/// Foxglove's `PoseInFrame` schema (its published JSON schema, the fields muv fills).
fn pose_schema() -> Vec<u8> {
    let s = json!({
        "title": POSE_SCHEMA,
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "properties": {"position": vec3_schema(), "orientation": quat_schema()}},
        }
    });
    serde_json::to_vec(&s).unwrap_or_default()
}

/// Foxglove's `FrameTransform` schema.
fn transform_schema() -> Vec<u8> {
    let s = json!({
        "title": TRANSFORM_SCHEMA,
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vec3_schema(),
            "rotation": quat_schema(),
        }
    });
    serde_json::to_vec(&s).unwrap_or_default()
}

/// Simulated time of sample `step`, ns (log and publish time).
fn ns(step: u64, dt: f64) -> u64 {
    seconds_ns(step as f64 * dt)
}

fn seconds_ns(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

/// The follower topics and their schemas: (suffix, schema name, schema).
fn follower_channels() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    vec![
        ("errors", "muv.Errors", number_schema("muv.Errors", &[("eta_tilde", &POSE), ("nu_tilde", &VELOCITY)])),
        ("disturbance", "muv.Disturbance", number_schema("muv.Disturbance", &[("f", &WRENCH), ("f_hat", &WRENCH)])),
        ("gamma_hat", "muv.GammaHat", number_schema("muv.GammaHat", &[("gamma_hat", &[])])),
        ("tau", "muv.Tau", number_schema("muv.Tau", &[("tau_bar", &WRENCH), ("tau", &WRENCH)])),
        (
            "thrusters",
            "muv.Thrusters",
            number_schema("muv.Thrusters", &[("thrust", &["t1", "t2", "t3", "t4", "t5", "t6", "t7", "t8"])]),
        ),
        ("events", "muv.Event", number_schema("muv.Event", &[("seq", &[])])),
    ]
}

/// The messages of one follower sample, in the order of [`follower_channels`] but the event.
fn follower_messages(s: &FollowerSample, f: &[f64; 6], stamp: u64) -> [serde_json::Value; 5] {
    let ts = || json!(Stamp::of(stamp));
    let thrust: serde_json::Map<_, _> =
        s.thrust.iter().enumerate().map(|(i, t)| (format!("t{}", i + 1), json!(t))).collect();
    [
        json!({"timestamp": ts(), "eta_tilde": six(POSE, &s.eta_tilde), "nu_tilde": six(VELOCITY, &s.nu_tilde)}),
        json!({"timestamp": ts(), "f": six(WRENCH, f), "f_hat": six(WRENCH, &s.f_hat)}),
        json!({"timestamp": ts(), "gamma_hat": s.gamma_hat}),
        json!({"timestamp": ts(), "tau_bar": six(WRENCH, &s.tau_bar), "tau": six(WRENCH, &s.tau)}),
        json!({"timestamp": ts(), "thrust": thrust}),
    ]
}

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
        let mut out = Out { w: writer, summary: ExportSummary::default(), buf: Vec::with_capacity(512) };
        // The channels in this order: the frame, the vehicles' poses, the followers', the faults.
        out.transform().map_err(output)?;
        out.poses(&record, report.dt).map_err(output)?;
        out.followers(&record, report.dt).map_err(output)?;
        out.faults(&report).map_err(output)?;
        out.w.finish().map_err(|e| output(e.to_string()))?;
        out.summary
    };
    tmp.persist(file).map_err(|e| output(e.error.to_string()))?;
    Ok(summary)
}

/// An MCAP file being written: its writer, what it holds so far, a buffer for one message.
struct Out<W: std::io::Write + std::io::Seek> {
    w: ::mcap::Writer<W>,
    summary: ExportSummary,
    buf: Vec<u8>,
}

impl<W: std::io::Write + std::io::Seek> Out<W> {
    /// A new channel of `schema` on `topic` (JSON messages).
    fn channel(&mut self, schema: u16, topic: &str) -> Result<u16, String> {
        let c = self.w.add_channel(schema, topic, "json", &BTreeMap::new()).map_err(|e| e.to_string())?;
        self.summary.channels += 1;
        Ok(c)
    }

    /// `msg` as the next message (`seq`) of `channel` at `stamp`, ns.
    fn message(&mut self, channel: u16, seq: &mut u32, stamp: u64, msg: &impl Serialize) -> Result<(), String> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).map_err(|e| e.to_string())?;
        *seq += 1;
        self.summary.messages += 1;
        let header = ::mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: stamp,
            publish_time: stamp,
        };
        self.w.write_to_known_channel(&header, &self.buf).map_err(|e| e.to_string())
    }

    /// `/tf`: world → ned, once at t = 0.
    fn transform(&mut self) -> Result<(), String> {
        let schema =
            self.w.add_schema(TRANSFORM_SCHEMA, "jsonschema", &transform_schema()).map_err(|e| e.to_string())?;
        let tf = self.channel(schema, "/tf")?;
        let msg = json!({
            "timestamp": Stamp::of(0),
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": NED_FRAME,
            "translation": Vec3 { x: 0.0, y: 0.0, z: 0.0 },
            "rotation": world_to_ned(),
        });
        self.message(tf, &mut 0, 0, &msg)
    }

    /// Every vehicle's pose, a channel per vehicle in order of first appearance in states.bin
    /// (leader first in both runtimes).
    fn poses(&mut self, record: &RunRecord, dt: f64) -> Result<(), String> {
        let schema = self.w.add_schema(POSE_SCHEMA, "jsonschema", &pose_schema()).map_err(|e| e.to_string())?;
        let mut poses: BTreeMap<u32, (u16, u32)> = BTreeMap::new();
        for s in &record.states {
            let (channel, mut seq) = match poses.get(&s.id) {
                Some(e) => *e,
                None => (self.channel(schema, &pose_topic(s.id))?, 0),
            };
            let stamp = ns(s.step, dt);
            self.message(channel, &mut seq, stamp, &pose_message(s, stamp))?;
            poses.insert(s.id, (channel, seq));
        }
        Ok(())
    }

    /// Each follower's channels (`follower_channels`) with its samples, then its events.
    fn followers(&mut self, record: &RunRecord, dt: f64) -> Result<(), String> {
        // The true disturbance of a follower's sample is in its state of the same sample.
        let truth: BTreeMap<(u32, u64), [f64; 6]> =
            record.states.iter().filter(|s| s.id != 0).map(|s| ((s.id, s.step), s.disturbance)).collect();
        let kinds = follower_channels();
        let mut schema_ids = Vec::with_capacity(kinds.len());
        for (_, name, schema) in &kinds {
            schema_ids.push(self.w.add_schema(name, "jsonschema", schema).map_err(|e| e.to_string())?);
        }
        let mut event_channels = BTreeMap::new();
        for (id, samples) in &record.followers {
            let mut channels = Vec::with_capacity(kinds.len());
            for ((suffix, _, _), schema) in kinds.iter().zip(&schema_ids) {
                channels.push(self.channel(*schema, &format!("/vehicle/{id}/{suffix}"))?);
            }
            event_channels.insert(*id, channels[5]);
            let mut seqs = [0u32; 5];
            for s in samples {
                let stamp = ns(s.step, dt);
                let f = truth.get(&(*id, s.step)).copied().unwrap_or([0.0; 6]);
                for (m, msg) in follower_messages(s, &f, stamp).iter().enumerate() {
                    self.message(channels[m], &mut seqs[m], stamp, msg)?;
                }
            }
        }
        let mut event_seq: BTreeMap<u32, u32> = BTreeMap::new();
        for e in &record.events {
            let Some(channel) = event_channels.get(&e.follower) else { continue };
            let stamp = ns(e.step, dt);
            let msg = json!({"timestamp": Stamp::of(stamp), "seq": e.seq});
            self.message(*channel, event_seq.entry(e.follower).or_default(), stamp, &msg)?;
        }
        Ok(())
    }

    /// `/faults`: every fault of the report at its time.
    fn faults(&mut self, report: &Report) -> Result<(), String> {
        let schema = self.w.add_schema("muv.Fault", "jsonschema", &fault_schema()).map_err(|e| e.to_string())?;
        let channel = self.channel(schema, "/faults")?;
        let mut seq = 0;
        for f in &report.faults {
            let stamp = seconds_ns(f.at_s);
            let mut msg = serde_json::to_value(f).map_err(|e| e.to_string())?;
            if let Some(o) = msg.as_object_mut() {
                o.insert("timestamp".into(), json!(Stamp::of(stamp)));
            }
            self.message(channel, &mut seq, stamp, &msg)?;
        }
        Ok(())
    }
}

fn fault_schema() -> Vec<u8> {
    let s = json!({
        "title": "muv.Fault",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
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

fn pose_message(s: &StateSample, stamp: u64) -> PoseInFrame<'static> {
    let [x, y, z, phi, theta, psi] = s.eta;
    let [qx, qy, qz, qw] = orientation(phi, theta, psi);
    PoseInFrame {
        timestamp: Stamp::of(stamp),
        frame_id: NED_FRAME,
        pose: Pose { position: Vec3 { x, y, z }, orientation: Quat { x: qx, y: qy, z: qz, w: qw } },
    }
}
