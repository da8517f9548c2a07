//! The channels a run is shown on in Foxglove, defined once: `muv export --mcap` writes them
//! into a file ([`crate::mcap`]) and `muv run --foxglove` serves them live (the monitor,
//! `src/runtime/foxglove.rs`), so that a recorded and a live run look the same: the same
//! topics, schemas and JSON messages, only the [`Sink`] differs.
//!
//! Every channel is JSON with a JSON schema (schema encoding `jsonschema`, message encoding
//! `json`); log times are the simulation time t_k = k·dt in nanoseconds.
//!
//! | topic | schema | one message per |
//! | --- | --- | --- |
//! | `/tf` | `foxglove.FrameTransform` | `world` (ENU) → `ned`: at t = 0 (live: again now and then, for a late viewer) |
//! | `/vehicle/<id>/pose` | `foxglove.PoseInFrame` | vehicle and sample: frame `ned`, states.csv's x, y, z, the ZYX quaternion of φ, θ, ψ |
//! | `/vehicle/<id>/stats` | `muv.FollowerStats` | follower sample: ‖η̃‖, events per second over the last second, savings % so far |
//! | `/scene` | `foxglove.SceneUpdate` | sample shown: the vehicles (a body and its heading), the graph's edges, the leader's path, a pulse on a follower whose trigger fired |
//! | `/log` | `foxglove.Log` | fault, at its simulated time |
//!
//! and, in an MCAP file only (the recordings hold them, shared memory does not carry them):
//! `/vehicle/<id>/{errors,disturbance,gamma_hat,tau,thrusters,events}` and `/faults`
//! (`muv.Fault`, report.json's faults as they are).

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::json;

use muv_paper::control::FollowerSample;

/// A JSON schema for a channel: its name and its bytes (encoding `jsonschema`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// The schema's name (`foxglove.PoseInFrame`, `muv.FollowerStats`, …).
    pub name: &'static str,
    /// The JSON schema, UTF-8.
    pub data: Vec<u8>,
}

/// Where the channels go: an MCAP file or a live server. A channel is opened once per topic;
/// a message is JSON bytes at a log time.
pub trait Sink {
    /// A channel as the sink knows it.
    type Channel: Copy;
    /// Opens the channel of `topic` with `schema` (called once per topic).
    fn channel(&mut self, topic: &str, schema: &Schema) -> Result<Self::Channel, String>;
    /// `msg` (JSON) on `channel` at log time `stamp`, ns of simulated time.
    fn message(&mut self, channel: Self::Channel, stamp: u64, msg: &[u8]) -> Result<(), String>;
}

/// The schema name Foxglove's 3-D panel recognises for a pose.
pub const POSE_SCHEMA: &str = "foxglove.PoseInFrame";
/// The schema name Foxglove's 3-D panel recognises for a transform.
pub const TRANSFORM_SCHEMA: &str = "foxglove.FrameTransform";
/// The schema name of Foxglove's log panel.
pub const LOG_SCHEMA: &str = "foxglove.Log";
/// The schema name of Foxglove's scene entities.
pub const SCENE_SCHEMA: &str = "foxglove.SceneUpdate";
/// The schema of the per-follower plot topic.
pub const STATS_SCHEMA: &str = "muv.FollowerStats";
/// The frame of every pose: the paper's NED.
pub const NED_FRAME: &str = "ned";
/// The root frame: ENU, so that the 3-D panel (z up) shows the fleet upright.
pub const WORLD_FRAME: &str = "world";
/// The transform topic.
pub const TF_TOPIC: &str = "/tf";
/// The faults' log topic.
pub const LOG_TOPIC: &str = "/log";
/// The scene topic.
pub const SCENE_TOPIC: &str = "/scene";

/// The pose topic of a vehicle.
pub fn pose_topic(id: u32) -> String {
    format!("/vehicle/{id}/pose")
}

/// The plot topic of a follower.
pub fn stats_topic(id: u32) -> String {
    format!("/vehicle/{id}/stats")
}

/// Simulated time of sample `step`, ns (log and publish time); `dt` in s.
pub fn step_ns(step: u64, dt: f64) -> u64 {
    seconds_ns(step as f64 * dt)
}

/// Simulated time `t`, s, in ns (negative times at 0).
pub fn seconds_ns(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

/// Foxglove's `Time`.
#[derive(Serialize, Clone, Copy)]
pub(crate) struct Stamp {
    sec: u64,
    nsec: u32,
}

impl Stamp {
    pub(crate) fn of(ns: u64) -> Stamp {
        Stamp { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

/// The orientation of a vehicle whose η has Euler angles φ, θ, ψ (rad): R = Rz(ψ)Ry(θ)Rx(φ),
/// the paper's J₁(η) (eq. 1), as a unit quaternion (x, y, z, w).
pub fn orientation(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let q = nalgebra::UnitQuaternion::from_euler_angles(phi, theta, psi);
    [q.i, q.j, q.k, q.w]
}

/// World (ENU) → NED: the child's axes in the parent are north = y, east = x, down = −z, a
/// half turn about (x + y)/√2.
fn world_to_ned() -> serde_json::Value {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    json!({"x": s, "y": s, "z": 0.0, "w": 0.0})
}

/// What a follower's plot topic says at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FollowerStats {
    /// ‖η̃_i‖, the Euclidean norm of the consensus error (m and rad mixed, as the paper plots).
    pub eta_norm: f64,
    /// Transmissions in the last second of simulated time (up to this sample), 1/s.
    pub events_per_s: f64,
    /// Savings so far against one transmission per sample, %.
    pub savings_pct: f64,
}

impl FollowerStats {
    /// The stats at sample `step` (dt s) of a follower whose error is `eta_tilde` and whose
    /// transmissions were at the samples `events` (ascending; those after `step` are ignored).
    pub fn at(step: u64, dt: f64, eta_tilde: &[f64; 6], events: &[u64]) -> FollowerStats {
        let so_far = events.partition_point(|&e| e <= step);
        // The last second: samples (step − 1/dt, step].
        let window = ((1.0 / dt).round() as u64).max(1);
        let from = step.saturating_add(1).saturating_sub(window);
        let recent = so_far - events.partition_point(|&e| e < from);
        let span_s = ((step - from + 1) as f64 * dt).max(dt);
        FollowerStats {
            eta_norm: eta_tilde.iter().map(|x| x * x).sum::<f64>().sqrt(),
            events_per_s: recent as f64 / span_s,
            savings_pct: 100.0 * (1.0 - so_far as f64 / (step + 1) as f64),
        }
    }
}

/// How bad a log line is (foxglove.Log's levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Something planned (a kill, a restart, a thruster fault).
    Info = 2,
    /// Something that happened to the run (a death, a stall).
    Warning = 3,
    /// Something that ended or broke it (a divergence, a dead process of the runtime).
    Error = 4,
}

/// A fault as a log line: its level and text.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultLine {
    /// Its level.
    pub level: Level,
    /// What happened, in words (`kill: follower 2 at 3.000 s`).
    pub text: String,
}

impl FaultLine {
    /// The line of fault `kind` (report.json's name) of `follower` (0: the runtime) at `at_s`, s.
    pub fn new(kind: &str, follower: u32, at_s: f64) -> FaultLine {
        let level = match kind {
            "kill" | "restart" | "thruster" => Level::Info,
            "death" | "stall" => Level::Warning,
            _ => Level::Error,
        };
        let who = if follower == 0 { "the runtime".to_string() } else { format!("follower {follower}") };
        FaultLine { level, text: format!("{kind}: {who} at {at_s:.3} s") }
    }

    /// The line of a fault of report.json.
    pub fn of(f: &crate::report::Fault) -> FaultLine {
        FaultLine::new(f.kind.name(), f.follower, f.at_s)
    }

    /// The line of the run's divergence (`divergence: follower 2: ν not finite at t = 4.81 s`):
    /// it ended the run there.
    pub fn divergence(d: &crate::report::Diverged) -> FaultLine {
        FaultLine { level: Level::Error, text: format!("divergence: {d}") }
    }
}

/// What the scene shows at one sample.
#[derive(Debug, Clone, Default)]
pub struct Scene<'a> {
    /// Every vehicle's id, pose η (NED: m, rad) and whether its controller is alive.
    pub vehicles: Vec<(u32, [f64; 6], bool)>,
    /// The graph's edges j → i, as (i, j).
    pub edges: &'a [(u32, u32)],
    /// The leader's path so far, NED positions, m (a few hundred points at most).
    pub path: &'a [[f64; 3]],
    /// Followers whose trigger fired at this sample (drawn with a pulse).
    pub fired: Vec<u32>,
    /// With links that are not ideal: per edge of `edges`, the age of the state the receiver
    /// holds of the sender, s (the edge is drawn from green, fresh, to red, [`AGE_RED_S`] old or
    /// more); `None`: every edge in one colour (the ideal link: every state is fresh).
    pub ages: Option<Vec<f64>>,
}

/// The age of a held state, s, at which an edge is drawn all red (half of it: yellow).
pub const AGE_RED_S: f64 = 2.0;

/// An edge's colour by the age of the state its receiver holds: green at 0, yellow at
/// [`AGE_RED_S`]/2, red from [`AGE_RED_S`] on.
pub fn age_colour(age_s: f64) -> serde_json::Value {
    let x = (age_s / AGE_RED_S).clamp(0.0, 1.0);
    let (r, g) = if x < 0.5 { (2.0 * x, 1.0) } else { (1.0, 2.0 * (1.0 - x)) };
    json!({"r": r, "g": g, "b": 0.1, "a": 0.9})
}

/// The channels of a run going into a [`Sink`]: one method per kind of channel; the channel of
/// a topic is opened at its first message.
pub struct Out<S: Sink> {
    /// The sink.
    pub sink: S,
    channels: BTreeMap<String, S::Channel>,
    schemas: BTreeMap<&'static str, Schema>,
    buf: Vec<u8>,
    /// Messages written, all channels.
    pub messages: u64,
}

impl<S: Sink> Out<S> {
    /// Channels into `sink`.
    pub fn new(sink: S) -> Self {
        Out { sink, channels: BTreeMap::new(), schemas: BTreeMap::new(), buf: Vec::with_capacity(512), messages: 0 }
    }

    /// Channels opened so far.
    pub fn channels(&self) -> usize {
        self.channels.len()
    }

    /// Opens the channels of a fleet of `followers` before their first message (a live viewer
    /// subscribes to what is advertised, and would miss the first message of a channel opened
    /// with it).
    pub fn open_all(&mut self, followers: &[u32]) -> Result<(), String> {
        self.open(TF_TOPIC, TRANSFORM_SCHEMA, transform_schema)?;
        for id in std::iter::once(0).chain(followers.iter().copied()) {
            self.open(&pose_topic(id), POSE_SCHEMA, pose_schema)?;
        }
        for id in followers {
            self.open(&stats_topic(*id), STATS_SCHEMA, stats_schema)?;
        }
        self.open(SCENE_TOPIC, SCENE_SCHEMA, scene_schema)?;
        self.open(LOG_TOPIC, LOG_SCHEMA, log_schema).map(drop)
    }

    /// The channel of `topic`, opened with `schema` (made by `make`) if it is not yet.
    fn open(
        &mut self,
        topic: &str,
        schema: &'static str,
        make: impl FnOnce() -> Vec<u8>,
    ) -> Result<S::Channel, String> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(*c);
        }
        let s = self.schemas.entry(schema).or_insert_with(|| Schema { name: schema, data: make() });
        let c = self.sink.channel(topic, s)?;
        self.channels.insert(topic.to_string(), c);
        Ok(c)
    }

    /// `msg` on `topic` (schema `schema`, made by `make` the first time) at `stamp`, ns.
    pub(crate) fn send(
        &mut self,
        topic: &str,
        schema: &'static str,
        make: impl FnOnce() -> Vec<u8>,
        stamp: u64,
        msg: &impl Serialize,
    ) -> Result<(), String> {
        let channel = self.open(topic, schema, make)?;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).map_err(|e| e.to_string())?;
        self.messages += 1;
        self.sink.message(channel, stamp, &self.buf)
    }

    /// `/tf`: world → ned at `stamp`, ns.
    pub fn transform(&mut self, stamp: u64) -> Result<(), String> {
        let msg = json!({
            "timestamp": Stamp::of(stamp),
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": NED_FRAME,
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "rotation": world_to_ned(),
        });
        self.send(TF_TOPIC, TRANSFORM_SCHEMA, transform_schema, stamp, &msg)
    }

    /// `/vehicle/<id>/pose`: vehicle `id` at pose `eta` (NED: m, rad) at `stamp`, ns.
    pub fn pose(&mut self, id: u32, eta: &[f64; 6], stamp: u64) -> Result<(), String> {
        let msg = pose_message(eta, stamp);
        self.send(&pose_topic(id), POSE_SCHEMA, pose_schema, stamp, &msg)
    }

    /// `/vehicle/<id>/stats`: follower `id`'s plot topic at `stamp`, ns.
    pub fn stats(&mut self, id: u32, stats: &FollowerStats, stamp: u64) -> Result<(), String> {
        let msg = json!({
            "timestamp": Stamp::of(stamp),
            "eta_norm": stats.eta_norm,
            "events_per_s": stats.events_per_s,
            "savings_pct": stats.savings_pct,
        });
        self.send(&stats_topic(id), STATS_SCHEMA, stats_schema, stamp, &msg)
    }

    /// `/log`: a fault's line at `stamp`, ns.
    pub fn log(&mut self, line: &FaultLine, stamp: u64) -> Result<(), String> {
        let msg = json!({
            "timestamp": Stamp::of(stamp),
            "level": line.level as u8,
            "message": line.text,
            "name": "muv",
            "file": "",
            "line": 0,
        });
        self.send(LOG_TOPIC, LOG_SCHEMA, log_schema, stamp, &msg)
    }

    /// `/scene`: the fleet drawn at `stamp`, ns.
    pub fn scene(&mut self, scene: &Scene<'_>, stamp: u64) -> Result<(), String> {
        let msg = scene_message(scene, stamp);
        self.send(SCENE_TOPIC, SCENE_SCHEMA, scene_schema, stamp, &msg)
    }

    /// The MCAP-only channels of one follower sample (`f`: the true disturbance, body frame).
    pub(crate) fn follower_sample(
        &mut self,
        id: u32,
        s: &FollowerSample,
        f: &[f64; 6],
        stamp: u64,
    ) -> Result<(), String> {
        for ((suffix, name, schema), msg) in follower_channels().into_iter().zip(follower_messages(s, f, stamp)) {
            self.send(&format!("/vehicle/{id}/{suffix}"), name, || schema, stamp, &msg)?;
        }
        Ok(())
    }
}

/// Six components by the paper's names: a pose or pose error (x … ψ), a velocity (u … r), a
/// force and moment (X … N).
fn six(names: [&str; 6], v: &[f64; 6]) -> serde_json::Map<String, serde_json::Value> {
    names.iter().zip(v).map(|(n, x)| (n.to_string(), json!(x))).collect()
}

const POSE: [&str; 6] = ["x", "y", "z", "phi", "theta", "psi"];
const VELOCITY: [&str; 6] = ["u", "v", "w", "p", "q", "r"];
const WRENCH: [&str; 6] = ["X", "Y", "Z", "K", "M", "N"];

/// A JSON schema of an object whose properties are all numbers (or objects of numbers).
pub(crate) fn number_schema(title: &str, fields: &[(&str, &[&str])]) -> Vec<u8> {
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

fn stats_schema() -> Vec<u8> {
    number_schema(STATS_SCHEMA, &[("eta_norm", &[]), ("events_per_s", &[]), ("savings_pct", &[])])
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

fn pose_schema_value() -> serde_json::Value {
    json!({"type": "object", "properties": {"position": vec3_schema(), "orientation": quat_schema()}})
}

fn color_schema() -> serde_json::Value {
    json!({"type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}})
}

/// Foxglove's `PoseInFrame` schema (its published JSON schema, the fields muv fills).
fn pose_schema() -> Vec<u8> {
    let s = json!({
        "title": POSE_SCHEMA,
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {"timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema_value()}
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

/// Foxglove's `Log` schema.
fn log_schema() -> Vec<u8> {
    let s = json!({
        "title": LOG_SCHEMA,
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "level": {"type": "integer", "minimum": 0, "maximum": 5},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        }
    });
    serde_json::to_vec(&s).unwrap_or_default()
}

/// Foxglove's `SceneUpdate` schema, the entity fields muv fills (arrows, spheres, lines).
fn scene_schema() -> Vec<u8> {
    let point = vec3_schema();
    let arrow = json!({"type": "object", "properties": {
        "pose": pose_schema_value(), "shaft_length": {"type": "number"}, "shaft_diameter": {"type": "number"},
        "head_length": {"type": "number"}, "head_diameter": {"type": "number"}, "color": color_schema()}});
    let sphere = json!({"type": "object", "properties": {
        "pose": pose_schema_value(), "size": vec3_schema(), "color": color_schema()}});
    let line = json!({"type": "object", "properties": {
        "type": {"type": "integer"}, "pose": pose_schema_value(), "thickness": {"type": "number"},
        "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": point},
        "color": color_schema(), "colors": {"type": "array", "items": color_schema()},
        "indices": {"type": "array", "items": {"type": "integer"}}}});
    let duration = json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}});
    let entity = json!({"type": "object", "properties": {
        "timestamp": time_schema(), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": duration, "frame_locked": {"type": "boolean"},
        "arrows": {"type": "array", "items": arrow}, "spheres": {"type": "array", "items": sphere},
        "lines": {"type": "array", "items": line}}});
    let s = json!({
        "title": SCENE_SCHEMA,
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": {"type": "array", "items": {"type": "object"}},
            "entities": {"type": "array", "items": entity},
        }
    });
    serde_json::to_vec(&s).unwrap_or_default()
}

fn pose_message(eta: &[f64; 6], stamp: u64) -> serde_json::Value {
    let [x, y, z, phi, theta, psi] = *eta;
    let [qx, qy, qz, qw] = orientation(phi, theta, psi);
    json!({
        "timestamp": Stamp::of(stamp),
        "frame_id": NED_FRAME,
        "pose": {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}},
    })
}

/// A colour per vehicle: the leader gold, the followers around the hue circle; a dead one grey.
fn colour(id: u32, alive: bool) -> serde_json::Value {
    if !alive {
        return json!({"r": 0.5, "g": 0.5, "b": 0.5, "a": 0.8});
    }
    if id == 0 {
        return json!({"r": 1.0, "g": 0.8, "b": 0.1, "a": 1.0});
    }
    let h = (id as f64 * 0.618_034).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    json!({"r": r, "g": g, "b": b, "a": 1.0})
}

/// The scene as one SceneUpdate: an entity per vehicle (an arrow along its heading, 2 m, the
/// ODIN's size), one for the edges, one for the leader's path, a pulse per fired trigger
/// (a sphere that lives 0.3 s).
fn scene_message(scene: &Scene<'_>, stamp: u64) -> serde_json::Value {
    let ts = Stamp::of(stamp);
    let position: BTreeMap<u32, [f64; 3]> = scene.vehicles.iter().map(|(id, e, _)| (*id, [e[0], e[1], e[2]])).collect();
    let p = |v: &[f64; 3]| json!({"x": v[0], "y": v[1], "z": v[2]});
    let identity =
        json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let mut entities = Vec::with_capacity(scene.vehicles.len() + 3);
    for (id, eta, alive) in &scene.vehicles {
        let pose = pose_message(eta, stamp)["pose"].clone();
        entities.push(json!({
            "timestamp": ts, "frame_id": NED_FRAME, "id": format!("vehicle/{id}"),
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
            "arrows": [{"pose": pose, "shaft_length": 1.4, "shaft_diameter": 0.5, "head_length": 0.6,
                        "head_diameter": 0.8, "color": colour(*id, *alive)}],
        }));
    }
    let mut points = Vec::with_capacity(2 * scene.edges.len());
    // With ages, one colour per point (both ends of an edge alike).
    let mut colours = Vec::new();
    for (e, (i, j)) in scene.edges.iter().enumerate() {
        if let (Some(a), Some(b)) = (position.get(i), position.get(j)) {
            points.push(p(a));
            points.push(p(b));
            if let Some(age) = scene.ages.as_ref().and_then(|ages| ages.get(e)) {
                let c = age_colour(*age);
                colours.extend([c.clone(), c]);
            }
        }
    }
    let line = |kind: u8, points: Vec<serde_json::Value>, colour: serde_json::Value| {
        json!({"type": kind, "pose": identity, "thickness": 0.1, "scale_invariant": false,
               "points": points, "color": colour, "colors": [], "indices": []})
    };
    let mut graph = line(2, points, json!({"r": 0.6, "g": 0.8, "b": 1.0, "a": 0.6}));
    if !colours.is_empty() {
        graph["colors"] = json!(colours);
    }
    // Type 2: a line list (pairs); type 0: a line strip.
    entities.push(json!({"timestamp": ts, "frame_id": NED_FRAME, "id": "graph", "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false, "lines": [graph]}));
    let path: Vec<_> = scene.path.iter().map(p).collect();
    entities
        .push(json!({"timestamp": ts, "frame_id": NED_FRAME, "id": "leader/path", "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false, "lines": [line(0, path, json!({"r": 1.0, "g": 0.8, "b": 0.1, "a": 0.7}))]}));
    for id in &scene.fired {
        if let Some(at) = position.get(id) {
            entities.push(json!({"timestamp": ts, "frame_id": NED_FRAME, "id": format!("pulse/{id}"),
                "lifetime": {"sec": 0, "nsec": 300_000_000}, "frame_locked": false,
                "spheres": [{"pose": {"position": p(at), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                             "size": {"x": 3.0, "y": 3.0, "z": 3.0}, "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 0.35}}]}));
        }
    }
    json!({"deletions": [], "entities": entities})
}

/// The MCAP-only follower topics and their schemas: (suffix, schema name, schema).
fn follower_channels() -> [(&'static str, &'static str, Vec<u8>); 5] {
    [
        ("errors", "muv.Errors", number_schema("muv.Errors", &[("eta_tilde", &POSE), ("nu_tilde", &VELOCITY)])),
        ("disturbance", "muv.Disturbance", number_schema("muv.Disturbance", &[("f", &WRENCH), ("f_hat", &WRENCH)])),
        ("gamma_hat", "muv.GammaHat", number_schema("muv.GammaHat", &[("gamma_hat", &[])])),
        ("tau", "muv.Tau", number_schema("muv.Tau", &[("tau_bar", &WRENCH), ("tau", &WRENCH)])),
        (
            "thrusters",
            "muv.Thrusters",
            number_schema("muv.Thrusters", &[("thrust", &["t1", "t2", "t3", "t4", "t5", "t6", "t7", "t8"])]),
        ),
    ]
}

/// The messages of one follower sample, in the order of [`follower_channels`].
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

/// The graph's edges j → i of `scenario`, as (i, j): the lines of the scene.
pub fn edges(scenario: &muv_fleet::scenario::Scenario) -> Vec<(u32, u32)> {
    scenario.file.followers.iter().flat_map(|f| f.neighbours.iter().map(move |n| (f.id, n.id))).collect()
}

/// How often the scene is drawn in an MCAP file, s of simulated time (live: as often in wall
/// time at most); often enough to watch, a small part of the file.
pub const SCENE_EVERY_S: f64 = 0.1;

/// The leader's path so far: a point per [`Trail::EVERY_S`] of simulated time, the last
/// [`Trail::MAX`].
#[derive(Debug, Clone, Default)]
pub struct Trail {
    points: Vec<[f64; 3]>,
    next_s: f64,
}

impl Trail {
    /// Spacing of the points, s of simulated time.
    pub const EVERY_S: f64 = 1.0;
    /// Points kept: 10 min of path.
    pub const MAX: usize = 600;

    /// The leader at `t` s is at `p` (NED, m): a point when a spacing has passed.
    pub fn push(&mut self, t: f64, p: [f64; 3]) {
        if t + 1e-9 < self.next_s {
            return;
        }
        self.next_s = (t / Self::EVERY_S).floor() * Self::EVERY_S + Self::EVERY_S;
        if self.points.len() == Self::MAX {
            self.points.remove(0);
        }
        self.points.push(p);
    }

    /// The points, oldest first.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }
}

/// The run's facts for a viewer (MCAP metadata `muv`, the live server's info): scenario name,
/// controller name, dt in s.
pub fn metadata(scenario: &str, controller: &str, dt: f64) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("scenario".to_string(), scenario.to_string()),
        ("controller".to_string(), controller.to_string()),
        ("dt_s".to_string(), dt.to_string()),
    ])
}
