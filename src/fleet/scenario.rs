//! Scenario files: the fleet, its graph, the gains and the leader's path, loaded and
//! validated once (docs/runtime.md §1).
//!
//! A scenario is a TOML file with the tables `[scenario]`, `[leader]`, `[disturbance]`,
//! `[observer]`, `[controller]`, `[ndo_dsc]` and one `[[follower]]` per follower. Every error
//! names the file, the field and the reason; nothing runs on a scenario that did not validate.
//! `--set key=value` overrides are applied to the parsed file before validation, so that a sweep
//! never edits a file.

use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};

use crate::fault::{FaultAction, FaultAt, FaultError, FaultPlan, THRUSTERS, ThrusterFault, ThrusterMode, overlapping};
use crate::link::encoding::Encoding;
use crate::link::mac::{MacParams, MacScheme};
use crate::link::{
    BroadcastParams, EdgeLinks, LinkOverride, LinkParams, LinksSection, MediumKind, Network, ReceiverParams,
};
use muv_paper::allocation::Allocation;
use muv_paper::control::{ControlParams, ControllerKind, ControllerParams, Edge, NdoDscParams};
use muv_paper::disturbance::Disturbance;
use muv_paper::math::Num;
use muv_paper::math::{Gain, Vector6};
use muv_paper::model::{PITCH_SINGULARITY_COS, Vehicle, VehicleParams};
use muv_paper::observer::AfxdoParams;
use muv_paper::trajectory::Trajectory;

/// The shortest sample period a scenario may ask for, s: below it the number of samples of any
/// useful duration exceeds [`MAX_SAMPLES`] and rounding of t = k·dt stops meaning anything.
pub const MIN_DT: f64 = 1e-6;
/// The most samples a run may have (10⁸: 150 s at 1.5 µs); the recordings' size is checked
/// against the output's free space separately.
pub const MAX_SAMPLES: u64 = 100_000_000;
/// The most followers a scenario may have: what one machine's processes and memory afford.
pub const MAX_FOLLOWERS: usize = 1024;

/// A scenario file that cannot be used: which file, which field, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {reason}")]
pub struct ScenarioError {
    /// The file (or `--set` for a command-line override).
    pub file: String,
    /// The dotted path of the field, `follower[1].eta0` for the second `[[follower]]`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl ScenarioError {
    fn new(file: &Path, field: impl Into<String>, reason: impl Into<String>) -> Self {
        ScenarioError { file: file.display().to_string(), field: field.into(), reason: reason.into() }
    }
}

/// The `[scenario]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSection {
    /// Name used for run directories and reports.
    pub name: String,
    /// Sample period dt, s (the paper: 0.01).
    pub dt: f64,
    /// Simulated time, s (the paper: 150); the run has round(duration/dt) samples.
    pub duration: f64,
    /// The vehicle file, relative to the scenario file.
    pub vehicle: PathBuf,
    /// The physical envelope, position: a follower farther than this from the origin of the
    /// NED frame ends the run as diverged (docs/model.md §5), m (default
    /// [`DEFAULT_MAX_DISTANCE_M`], beyond any ocean; the paper's vehicles stay within 60 m).
    #[serde(default = "default_max_distance_m")]
    pub max_distance_m: f64,
    /// The physical envelope, velocity: a follower whose linear speed ‖ν₁‖ exceeds this ends the
    /// run as diverged, m/s (default [`DEFAULT_MAX_SPEED_MPS`]; ODIN flies below 3 m/s).
    #[serde(default = "default_max_speed_mps")]
    pub max_speed_mps: f64,
}

/// Default of `scenario.max_distance_m`, m: 1000 km, far beyond any valid run, so that only a
/// diverging one reaches it.
pub const DEFAULT_MAX_DISTANCE_M: f64 = 1e6;
/// Default of `scenario.max_speed_mps`, m/s: the fastest underwater vehicles (supercavitating
/// torpedoes) reach about 100 m/s; the paper's runs stay below 3 m/s.
pub const DEFAULT_MAX_SPEED_MPS: f64 = 100.0;

fn default_max_distance_m() -> f64 {
    DEFAULT_MAX_DISTANCE_M
}

fn default_max_speed_mps() -> f64 {
    DEFAULT_MAX_SPEED_MPS
}

/// One `[[follower]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerSpec {
    /// Vehicle id, 1…n (0 is the leader).
    pub id: u32,
    /// η_i(0) = [x y z φ θ ψ], m and rad (NED).
    pub eta0: [f64; 6],
    /// ν_i(0) = [u v w p q r], m/s and rad/s (body).
    pub nu0: [f64; 6],
    /// The vehicles this follower reads (a_ij = 1), each with its offset Δη_ij.
    pub neighbours: Vec<NeighbourSpec>,
    /// The program that runs this follower's controller instead of muv's own, as an argument
    /// vector (`command = ["python3", "ctrl.py"]`; relative paths from where `muv run` is
    /// started). Only `muv run` executes it (docs/protocol.md): a scenario with commands is a
    /// program. Absent: muv's built-in follower.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<Vec<String>>,
    /// On an agent of another host (`muv run --place`): the program its operator allowed under
    /// this name (`muv agent --allow-follower NAME=COMMAND`) runs this follower's controller.
    /// A name, never a command: an agent runs only what its operator listed. Absent: muv's
    /// built-in follower (or `command`, on the run's host).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<String>,
}

/// One neighbour j of a follower i.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeighbourSpec {
    /// The neighbour's id (0 = leader).
    pub id: u32,
    /// Δη_ij, the desired η_i − η_j, [m m m rad rad rad] (NED).
    pub offset: [f64; 6],
    /// The link this follower reads the neighbour over, where it differs from `[links]`
    /// (`link = { loss = "bernoulli", loss_p = 0.3 }`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkOverride>,
}

/// A scenario file as written (and as written back, resolved, into a run directory).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// `[scenario]`.
    pub scenario: ScenarioSection,
    /// `[leader]`: the trajectory and its shape.
    pub leader: Trajectory,
    /// `[disturbance]`.
    pub disturbance: Disturbance,
    /// `[observer]`: the AFxDO.
    pub observer: AfxdoParams,
    /// `[controller]`: the fixed-time backstepping law and its trigger.
    pub controller: ControllerParams,
    /// `[ndo_dsc]`: the baseline.
    pub ndo_dsc: NdoDscParams,
    /// `[links]`: the acoustic channel of every neighbour edge (default: ideal).
    #[serde(default, skip_serializing_if = "is_default")]
    pub links: LinksSection,
    /// `[broadcast]`: when each vehicle sends its state (default: every sample).
    #[serde(default, skip_serializing_if = "is_default")]
    pub broadcast: BroadcastParams,
    /// `[receiver]`: what a follower makes of the states it received (default: hold).
    #[serde(default, skip_serializing_if = "is_default")]
    pub receiver: ReceiverParams,
    /// `[mac]`: who may start a transmission when on a shared channel (default: none).
    #[serde(default, skip_serializing_if = "is_default")]
    pub mac: MacParams,
    /// `[[follower]]`, in file order.
    #[serde(rename = "follower")]
    pub followers: Vec<FollowerSpec>,
    /// `[[thruster_fault]]`: thrusters that fail, stick or weaken during the run (with the
    /// `--thruster-fault` flags added, as the run directory's scenario.toml holds them).
    #[serde(rename = "thruster_fault", default, skip_serializing_if = "Vec::is_empty")]
    pub thruster_faults: Vec<ThrusterFault>,
}

/// The link tables are written back into a run directory only when they say something: the
/// resolved scenario of an ideal-link run stays as it was before links existed.
fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// A loaded, validated scenario with its vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Where it came from.
    pub path: PathBuf,
    /// The file, overrides applied.
    pub file: ScenarioFile,
    /// The vehicle file's contents.
    pub vehicle: VehicleParams,
    /// The thrust allocation of that vehicle (validated regular).
    pub allocation: Allocation,
}

/// A `--set key=value` override: a dotted key of the scenario file and a TOML value.
/// In `follower.<id>.<field>` the number is the follower's id.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted key, e.g. `observer.boundary_layer` or `follower.2.eta0`.
    pub key: String,
    /// The value, parsed as TOML (`0.2`, `[1, 2, 3, 0, 0, 0]`, `"name"`).
    pub value: toml::Value,
}

impl std::str::FromStr for Override {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (key, raw) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected key=value"))?;
        let key = key.trim();
        if key.is_empty() {
            return Err(format!("`{s}`: empty key"));
        }
        let raw = raw.trim();
        // A bare word that is not TOML (e.g. a name) is taken as a string.
        let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.to_string()));
        Ok(Override { key: key.to_string(), value })
    }
}

impl Scenario {
    /// Reads, overrides and validates a scenario file and its vehicle file.
    pub fn load(path: &Path, overrides: &[Override]) -> Result<Scenario, ScenarioError> {
        let mut table = read_table(path)?;
        fill_defaults(&mut table);
        let mut overridden = Vec::with_capacity(overrides.len());
        for o in overrides {
            overridden.push(apply_override(&mut table, o)?);
        }
        // An error in a field that an override wrote is the override's, not the file's.
        let blame = |mut e: ScenarioError| {
            if let Some((_, o)) = overridden.iter().rev().find(|(field, _)| covers(field, &e.field)) {
                e.file = "--set".into();
                if o.key != e.field {
                    e.reason = format!("{} (--set {})", e.reason, o.key);
                }
            }
            e
        };
        check_fleet_size(path, &table).map_err(blame)?;
        check_shape(path, &table).map_err(blame)?;
        check_finite(path, "", &toml::Value::Table(table.clone())).map_err(blame)?;
        let file: ScenarioFile = deserialize(path, table).map_err(blame)?;
        let vehicle_path = path.parent().unwrap_or(Path::new(".")).join(&file.scenario.vehicle);
        let vehicle_table = read_table(&vehicle_path)?;
        check_finite(&vehicle_path, "", &toml::Value::Table(vehicle_table.clone()))?;
        let vehicle: VehicleParams = deserialize(&vehicle_path, vehicle_table)?;
        let allocation = validate_vehicle(&vehicle_path, &vehicle)?;
        validate(path, &file).map_err(blame)?;
        Ok(Scenario { path: path.to_path_buf(), file, vehicle, allocation })
    }

    /// Checks a scenario built in memory (a generated fleet) as [`Scenario::load`] checks a
    /// file's tables (the vehicle file aside); `name` stands for the file in errors.
    pub fn check_file(name: &Path, file: &ScenarioFile) -> Result<(), ScenarioError> {
        let table = toml::Table::try_from(file).map_err(|e| ScenarioError::new(name, "(file)", e.to_string()))?;
        check_fleet_size(name, &table)?;
        check_finite(name, "", &toml::Value::Table(table))?;
        validate(name, file)
    }

    /// Number of samples, round(duration/dt).
    pub fn steps(&self) -> u64 {
        (self.file.scenario.duration / self.file.scenario.dt).round() as u64
    }

    /// Sample period, s.
    pub fn dt(&self) -> f64 {
        self.file.scenario.dt
    }

    /// The follower ids in file order.
    pub fn follower_ids(&self) -> Vec<u32> {
        self.file.followers.iter().map(|f| f.id).collect()
    }

    /// The edges into a follower (a_ij = 1 with Δη_ij).
    pub fn edges(&self, spec: &FollowerSpec) -> Vec<Edge> {
        spec.neighbours.iter().map(|n| Edge { neighbour: n.id, offset: Vector6::from(n.offset) }).collect()
    }

    /// The links of follower `spec`'s edges, in the order of its neighbours: `[links]` with
    /// each edge's `link = { … }` over it.
    pub fn edge_links(&self, spec: &FollowerSpec) -> EdgeLinks {
        let base = self.file.links.link();
        spec.neighbours.iter().map(|n| (n.id, self.sized(n.link.map_or(base, |o| o.over(&base))))).collect()
    }

    /// `link` with a packet of the encoding's size where it leaves the size to muv
    /// (`packet_bytes` = 0 with an encoding other than `f64`, whose size is that of before).
    fn sized(&self, mut link: LinkParams) -> LinkParams {
        let encoding = self.file.broadcast.encoding;
        if link.packet_bytes == 0 && encoding != Encoding::F64 {
            link.packet_bytes = encoding.packet_bytes();
        }
        link
    }

    /// Every link of the fleet, ready to run.
    pub fn network(&self) -> Network {
        let ids = self.follower_ids();
        let links: Vec<EdgeLinks> = self.file.followers.iter().map(|f| self.edge_links(f)).collect();
        let network = Network::new(
            self.file.links.seed,
            self.file.broadcast,
            self.file.receiver,
            self.dt(),
            &ids,
            &neighbour_slots(self),
            &links,
        )
        .until(self.steps());
        match self.file.links.medium {
            MediumKind::Edges => network,
            MediumKind::Shared => {
                network.shared(self.file.links.seed, &self.sized(self.file.links.link()), &self.file.mac)
            }
        }
    }

    /// The followers whose controller is a program of the user's (`command`), with it, in file
    /// order.
    pub fn external_followers(&self) -> Vec<(u32, &[String])> {
        self.file.followers.iter().filter_map(|f| f.command.as_deref().map(|c| (f.id, c))).collect()
    }

    /// The followers whose controller is a program an agent's operator allowed (`program`),
    /// with its name, in file order.
    pub fn agent_programs(&self) -> Vec<(u32, &str)> {
        self.file.followers.iter().filter_map(|f| f.program.as_deref().map(|p| (f.id, p))).collect()
    }

    /// The command of follower `id`, if it runs a program of the user's.
    pub fn command_of(&self, id: u32) -> Option<&[String]> {
        self.follower(id).and_then(|f| f.command.as_deref())
    }

    /// The follower spec of an id.
    pub fn follower(&self, id: u32) -> Option<&FollowerSpec> {
        self.file.followers.iter().find(|f| f.id == id)
    }

    /// What every follower needs to run `kind`.
    pub fn control_params(&self, kind: ControllerKind) -> ControlParams {
        ControlParams {
            vehicle: Vehicle::new(&self.vehicle),
            allocation: self.allocation.clone(),
            kind,
            observer: self.file.observer.clone(),
            controller: self.file.controller.clone(),
            ndo_dsc: self.file.ndo_dsc.clone(),
            dt: self.file.scenario.dt,
        }
    }

    /// The disturbance f(t) the physics applies.
    pub fn disturbance(&self) -> Disturbance {
        self.file.disturbance.clone()
    }

    /// The resolved scenario as TOML, with the vehicle file named `vehicle` (a run directory
    /// keeps a copy of both, so that it can be run again as it is).
    pub fn resolved_toml(&self, vehicle: &str) -> String {
        let mut file = self.file.clone();
        file.scenario.vehicle = PathBuf::from(vehicle);
        toml::to_string(&file).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }

    /// The vehicle file as TOML.
    pub fn vehicle_toml(&self) -> String {
        toml::to_string(&self.vehicle).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }
}

/// Writes the fields that have a default into a file's table when it does not name them, before
/// the overrides: `--set scenario.max_speed_mps=…` then works on any scenario file.
fn fill_defaults(table: &mut toml::Table) {
    // Written out so that `--set links.loss_p=0.1` finds the key of a file that has no [links].
    let tables = [
        ("links", toml::Table::try_from(LinksSection::default())),
        ("broadcast", toml::Table::try_from(BroadcastParams::default())),
        ("receiver", toml::Table::try_from(ReceiverParams::default())),
        ("mac", toml::Table::try_from(MacParams::default())),
    ];
    for (name, defaults) in tables {
        let Ok(defaults) = defaults else { continue };
        if let toml::Value::Table(t) = table.entry(name).or_insert_with(|| toml::Value::Table(toml::Table::new())) {
            for (k, v) in defaults {
                t.entry(k).or_insert(v);
            }
        }
    }
    // Not written back when they are their defaults, so not in the defaults' tables above.
    if let Some(toml::Value::Table(l)) = table.get_mut("links") {
        l.entry("medium").or_insert(toml::Value::String("edges".into()));
    }
    if let Some(toml::Value::Table(b)) = table.get_mut("broadcast") {
        let d = BroadcastParams::default();
        b.entry("encoding").or_insert(toml::Value::String("f64".into()));
        b.entry("q16_position_m").or_insert(toml::Value::Float(d.q16_position_m));
        b.entry("q16_angle_rad").or_insert(toml::Value::Float(d.q16_angle_rad));
        b.entry("q16_speed_mps").or_insert(toml::Value::Float(d.q16_speed_mps));
        b.entry("q16_turn_rate_radps").or_insert(toml::Value::Float(d.q16_turn_rate_radps));
    }
    if let Some(toml::Value::Table(c)) = table.get_mut("controller") {
        c.entry("wrap_angles").or_insert(toml::Value::Boolean(false));
        c.entry("fault_aware").or_insert(toml::Value::Boolean(false));
        c.entry("diagnosis_delay_s").or_insert(toml::Value::Float(0.0));
    }
    if let Some(toml::Value::Table(s)) = table.get_mut("scenario") {
        s.entry("max_distance_m").or_insert(toml::Value::Float(DEFAULT_MAX_DISTANCE_M));
        s.entry("max_speed_mps").or_insert(toml::Value::Float(DEFAULT_MAX_SPEED_MPS));
    }
}

fn read_table(path: &Path) -> Result<toml::Table, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::new(path, "(file)", e.to_string()))?;
    text.parse::<toml::Table>().map_err(|e| {
        let reason = e.message().to_string();
        let at = e
            .span()
            .map(|s| {
                let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                format!("line {line}")
            })
            .unwrap_or_else(|| "(syntax)".into());
        ScenarioError::new(path, at, reason)
    })
}

fn deserialize<T: serde::de::DeserializeOwned>(path: &Path, table: toml::Table) -> Result<T, ScenarioError> {
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
        let field = e.path().to_string();
        let field = if field == "." { "(top level)".to_string() } else { field };
        ScenarioError::new(path, field, in_toml_words(e.into_inner().message()))
    })
}

/// The tables of a scenario file (`[links]`) and its arrays of tables (`[[follower]]`): a file
/// that writes one as the other is told so in these words, before serde would say
/// `links[0]: invalid type: map, expected u64`.
const TABLES: [&str; 10] =
    ["scenario", "leader", "disturbance", "observer", "controller", "ndo_dsc", "links", "broadcast", "receiver", "mac"];
const ARRAYS_OF_TABLES: [&str; 2] = ["follower", "thruster_fault"];

fn check_shape(path: &Path, table: &toml::Table) -> Result<(), ScenarioError> {
    let shape = |v: &toml::Value| match v {
        toml::Value::Table(_) => "a table",
        toml::Value::Array(a) if a.iter().all(toml::Value::is_table) => "an array of tables",
        toml::Value::Array(_) => "an array",
        _ => "a value",
    };
    for (key, v) in table {
        if TABLES.contains(&key.as_str()) && !v.is_table() {
            let written = if v.is_array() { format!("`[[{key}]]`") } else { format!("`{key} = …`") };
            return Err(ScenarioError::new(path, key, format!("is a table `[{key}]`, not {} {written}", shape(v))));
        }
        if ARRAYS_OF_TABLES.contains(&key.as_str()) {
            let tables = v.as_array().is_some_and(|a| a.iter().all(toml::Value::is_table));
            if !tables {
                let written = if v.is_table() { format!("`[{key}]`") } else { format!("`{key} = …`") };
                return Err(ScenarioError::new(
                    path,
                    key,
                    format!("is an array of tables `[[{key}]]` (one per entry), not {} {written}", shape(v)),
                ));
            }
        }
    }
    let followers = table.get("follower").and_then(toml::Value::as_array).map_or(&[][..], Vec::as_slice);
    for (i, f) in followers.iter().enumerate() {
        let Some(n) = f.get("neighbours") else { continue };
        let at = format!("follower[{i}].neighbours");
        let Some(list) = n.as_array().filter(|a| a.iter().all(toml::Value::is_table)) else {
            let reason =
                format!("is an array of tables `[[follower.neighbours]]` (one per neighbour), not {}", shape(n));
            return Err(ScenarioError::new(path, at, reason));
        };
        for (m, link) in list.iter().enumerate().filter_map(|(m, x)| Some((m, x.get("link")?))) {
            if !link.is_table() {
                let reason = format!("is a table `link = {{ latency_s = … }}`, not {}", shape(link));
                return Err(ScenarioError::new(path, format!("{at}[{m}].link"), reason));
            }
        }
    }
    Ok(())
}

/// serde's words for a wrong type (`invalid type: map, expected u64`) in the file's words
/// (`a table, where a whole number ≥ 0 belongs`); other messages unchanged.
fn in_toml_words(message: &str) -> String {
    let Some(rest) = message.strip_prefix("invalid type: ") else { return message.to_string() };
    let Some((found, expected)) = rest.split_once(", expected ") else { return message.to_string() };
    let found = match found {
        "map" => "a table".to_string(),
        "sequence" => "an array".to_string(),
        other => other.to_string(),
    };
    let expected = match expected {
        "u8" | "u16" | "u32" | "u64" | "usize" => "a whole number ≥ 0",
        "i8" | "i16" | "i32" | "i64" | "isize" => "a whole number",
        "f32" | "f64" => "a number",
        "a sequence" => "an array",
        "a map" => "a table",
        e if e.starts_with("struct ") || e.starts_with("a map") => "a table",
        e if e.starts_with("an array of length ") || e.starts_with("a tuple") => {
            return format!("{found}, where {} belongs", e.replace("a tuple of size", "an array of length"));
        }
        e => e,
    };
    format!("{found}, where {expected} belongs")
}

/// Whether an error at `field` (`follower[1].eta0[4]`) lies within the overridden `path`.
fn covers(path: &str, field: &str) -> bool {
    field.strip_prefix(path).is_some_and(|rest| rest.is_empty() || rest.starts_with(['.', '[']))
}

/// Applies one override; returns the field it wrote, in the form errors name fields
/// (`follower[1].eta0` for `follower.2.eta0`), with the override.
fn apply_override<'o>(table: &mut toml::Table, o: &'o Override) -> Result<(String, &'o Override), ScenarioError> {
    let err = |reason: String| ScenarioError { file: "--set".into(), field: o.key.clone(), reason };
    let parts: Vec<&str> = o.key.split('.').collect();
    let mut cur: &mut toml::Value =
        table.get_mut(parts[0]).ok_or_else(|| err(format!("the scenario has no table or field `{}`", parts[0])))?;
    let mut field = parts[0].to_string();
    for (n, part) in parts.iter().enumerate().skip(1) {
        cur = match cur {
            toml::Value::Table(t) => {
                // A neighbour's `link` and its keys may be absent: they override `[links]`.
                let in_link = parts[n - 1] == "link" && n >= 2 && parts[..n - 1].contains(&"neighbours");
                let is_link =
                    *part == "link" && parts[n - 1].parse::<usize>().is_ok() && parts[..n].contains(&"neighbours");
                // So may a follower's `command` or `program` (absent: muv's own follower).
                let is_command = (*part == "command" || *part == "program")
                    && n == parts.len() - 1
                    && n >= 2
                    && parts[n - 2] == "follower";
                if !t.contains_key(*part) && (is_link || in_link || is_command) {
                    let empty = if is_link { toml::Value::Table(toml::Table::new()) } else { o.value.clone() };
                    t.insert(part.to_string(), empty);
                }
                field = join_key(&field, part);
                t.get_mut(*part).ok_or_else(|| err(format!("no field `{part}` here")))?
            }
            toml::Value::Array(items) => {
                let len = items.len();
                let i: usize = if parts[n - 1] == "follower" {
                    let id: i64 = part.parse().map_err(|_| err(format!("`{part}` is not a follower id")))?;
                    items
                        .iter()
                        .position(|f| f.get("id").and_then(toml::Value::as_integer) == Some(id))
                        .ok_or_else(|| err(format!("there is no follower with id {id}")))?
                } else {
                    part.parse().map_err(|_| err(format!("`{part}` is not an index")))?
                };
                field = format!("{field}[{i}]");
                items.get_mut(i).ok_or_else(|| err(format!("index {i} is past the {len} elements")))?
            }
            _ => return Err(err(format!("`{}` is a value, not a table", parts[..n].join(".")))),
        };
    }
    // An integer where the file has a float (`--set controller.mu1=20`) is meant as the float.
    let value = match (&*cur, &o.value) {
        (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(*i as f64),
        _ => o.value.clone(),
    };
    *cur = value;
    Ok((field, o))
}

/// More followers than any run affords is refused before the file is deserialised, so that
/// a huge fleet costs no more than reading it.
fn check_fleet_size(path: &Path, table: &toml::Table) -> Result<(), ScenarioError> {
    match table.get("follower") {
        Some(toml::Value::Array(a)) if a.len() > MAX_FOLLOWERS => {
            Err(ScenarioError::new(path, "follower", format!("{} followers: at most {MAX_FOLLOWERS}", a.len())))
        }
        _ => Ok(()),
    }
}

fn check_finite(path: &Path, at: &str, v: &toml::Value) -> Result<(), ScenarioError> {
    match v {
        toml::Value::Float(x) if !x.is_finite() => {
            Err(ScenarioError::new(path, at, format!("{} is not a finite number", Num(*x))))
        }
        toml::Value::Table(t) => t.iter().try_for_each(|(k, v)| check_finite(path, &join_key(at, k), v)),
        toml::Value::Array(a) => {
            a.iter().enumerate().try_for_each(|(i, v)| check_finite(path, &format!("{at}[{i}]"), v))
        }
        _ => Ok(()),
    }
}

fn join_key(at: &str, k: &str) -> String {
    if at.is_empty() { k.to_string() } else { format!("{at}.{k}") }
}

fn validate_vehicle(path: &Path, v: &VehicleParams) -> Result<Allocation, ScenarioError> {
    let bad = |field: &str, reason: &str| Err(ScenarioError::new(path, field, reason));
    if v.mass <= 0.0 {
        return bad("mass", "must be > 0 kg");
    }
    if v.inertia.iter().any(|i| *i <= 0.0) {
        return bad("inertia", "every moment of inertia must be > 0 kg·m²");
    }
    let rigid = [v.mass, v.mass, v.mass, v.inertia[0], v.inertia[1], v.inertia[2]];
    if rigid.iter().zip(&v.added_mass).any(|(r, a)| r - a <= 0.0) {
        return bad("added_mass", "M = M_RB − diag(added_mass) must be positive definite");
    }
    if v.linear_damping.iter().chain(&v.quadratic_damping).any(|d| *d > 0.0) {
        return bad("linear_damping", "damping derivatives must be ≤ 0 (SNAME signs: D(ν) dissipative)");
    }
    if v.thrusters.limit <= 0.0 {
        return bad("thrusters.limit", "must be > 0 N");
    }
    if v.thrusters.vertical_arm <= 0.0 || v.thrusters.horizontal_arm <= 0.0 {
        return bad("thrusters", "vertical_arm and horizontal_arm must be > 0 m");
    }
    Allocation::odin(&v.thrusters)
        .map_err(|_| ScenarioError::new(path, "thrusters", "the thrust configuration has rank < 6"))
}

fn validate(path: &Path, f: &ScenarioFile) -> Result<(), ScenarioError> {
    let bad = |field: String, reason: String| Err(ScenarioError::new(path, field, reason));
    let s = &f.scenario;
    if s.name.is_empty() || s.name.starts_with('.') || !s.name.chars().all(|c| c.is_alphanumeric() || "-_.".contains(c))
    {
        return bad(
            "scenario.name".into(),
            format!("{:?}: it names the run directory, so only letters, digits, '-', '_' and '.' (not first)", s.name),
        );
    }
    if s.dt <= 0.0 {
        return bad("scenario.dt".into(), format!("{} s: the sample period must be > 0", Num(s.dt)));
    }
    if s.dt < MIN_DT {
        return bad("scenario.dt".into(), format!("{:?} s: the sample period must be at least {MIN_DT:?} s", s.dt));
    }
    if s.duration <= 0.0 {
        return bad("scenario.duration".into(), format!("{} s: must be > 0", Num(s.duration)));
    }
    let samples = (s.duration / s.dt).round();
    if samples < 1.0 {
        return bad("scenario.duration".into(), "shorter than one sample".into());
    }
    if samples > MAX_SAMPLES as f64 {
        return bad(
            "scenario.duration".into(),
            format!("{:?} s at dt = {:?} s is {samples:.3e} samples: at most {MAX_SAMPLES:.0e}", s.duration, s.dt),
        );
    }
    positive(path, "scenario", &[("max_distance_m", s.max_distance_m), ("max_speed_mps", s.max_speed_mps)])?;
    positive(path, "observer", &[("alpha0", f.observer.alpha0), ("beta0", f.observer.beta0)])?;
    exponent_pair(path, "observer", "alpha0", f.observer.alpha0, "beta0", f.observer.beta0)?;
    gains(path, "observer", &[("k10", &f.observer.k10), ("k20", &f.observer.k20)])?;
    non_negative(
        path,
        "observer",
        &[
            ("lambda0", f.observer.lambda0),
            ("lambda1", f.observer.lambda1),
            ("lambda2", f.observer.lambda2),
            ("boundary_layer", f.observer.boundary_layer),
        ],
    )?;
    let c = &f.controller;
    exponent_pair(path, "controller", "alpha1", c.alpha1, "beta1", c.beta1)?;
    gains(path, "controller", &[("k11", &c.k11), ("k21", &c.k21), ("k12", &c.k12), ("k22", &c.k22)])?;
    positive(path, "controller", &[("kappa", c.kappa), ("mu1", c.mu1), ("mu2", c.mu2), ("rho", c.rho)])?;
    if !(c.diagnosis_delay_s.is_finite() && c.diagnosis_delay_s >= 0.0) {
        return bad("controller.diagnosis_delay_s".into(), format!("{} s: must be ≥ 0", Num(c.diagnosis_delay_s)));
    }
    for (i, t) in f.thruster_faults.iter().enumerate() {
        if let Some((k, reason)) = t.invalid(f) {
            return bad(format!("thruster_fault[{i}].{k}"), reason);
        }
    }
    if let Some((i, j)) = crate::fault::overlapping(&f.thruster_faults, s.dt) {
        let t = &f.thruster_faults[j];
        return bad(
            format!("thruster_fault[{j}].at_s"),
            format!(
                "thruster {} of follower {} is failed then by thruster_fault[{i}]: two faults of one thruster may not overlap",
                t.thruster, t.follower
            ),
        );
    }
    gains(path, "ndo_dsc", &[("k0", &f.ndo_dsc.k0), ("k1", &f.ndo_dsc.k1), ("k2", &f.ndo_dsc.k2)])?;
    positive(path, "ndo_dsc", &[("tf", f.ndo_dsc.tf)])?;
    validate_leader(path, &f.leader)?;
    validate_links(path, f)?;
    validate_commands(path, f)?;
    validate_graph(path, &f.followers)
}

/// A follower's command as a shell would show it, for messages and reports.
pub fn shown(command: &[String]) -> String {
    shlex::try_join(command.iter().map(String::as_str)).unwrap_or_else(|_| command.join(" "))
}

/// A follower's `command` is a non-empty argument vector whose program is named, without NUL
/// bytes (which no `execve` argument can hold).
fn validate_commands(path: &Path, f: &ScenarioFile) -> Result<(), ScenarioError> {
    for (i, follower) in f.followers.iter().enumerate() {
        if let Some(name) = &follower.program {
            let bad = |reason: &str| ScenarioError::new(path, format!("follower[{i}].program"), reason.to_string());
            if follower.command.is_some() {
                return Err(bad("a follower runs either a `command` (on this host) or an agent's `program`, not both"));
            }
            if !is_program_name(name) {
                return Err(bad("a program's name is 1 to 32 ASCII letters, digits, '_', '-' or '.'"));
            }
        }
        let Some(command) = &follower.command else { continue };
        let bad = |reason: &str| Err(ScenarioError::new(path, format!("follower[{i}].command"), reason.to_string()));
        match command.first() {
            None => return bad("an empty command: name the program to run, e.g. [\"python3\", \"ctrl.py\"]"),
            Some(program) if program.trim().is_empty() => return bad("the program (its first element) is empty"),
            Some(_) if command.iter().any(|a| a.contains('\0')) => return bad("an argument holds a NUL byte"),
            Some(_) => {}
        }
    }
    Ok(())
}

/// A name an agent's operator gives a program (`--allow-follower NAME=COMMAND`), which a
/// scenario's `program` names.
pub fn is_program_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 32
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
}

fn validate_links(path: &Path, f: &ScenarioFile) -> Result<(), ScenarioError> {
    if let Some((k, reason)) = f.links.link().invalid() {
        return Err(ScenarioError::new(path, format!("links.{k}"), reason));
    }
    if let Some((k, reason)) = f.broadcast.invalid() {
        return Err(ScenarioError::new(path, format!("broadcast.{k}"), reason));
    }
    let base = f.links.link();
    for (i, follower) in f.followers.iter().enumerate() {
        for (m, n) in follower.neighbours.iter().enumerate() {
            if let Some((k, reason)) = n.link.and_then(|o| o.over(&base).invalid()) {
                return Err(ScenarioError::new(path, format!("follower[{i}].neighbours[{m}].link.{k}"), reason));
            }
        }
    }
    validate_medium(path, f)
}

/// The shared channel's keys: a transmission takes time, is one for all its receivers, and a
/// MAC needs a channel to share.
fn validate_medium(path: &Path, f: &ScenarioFile) -> Result<(), ScenarioError> {
    let bad = |field: String, reason: &str| Err(ScenarioError::new(path, field, reason.to_string()));
    let ids: Vec<u32> = std::iter::once(0).chain(f.followers.iter().map(|f| f.id)).collect();
    let mut read: Vec<u32> = f.followers.iter().flat_map(|f| f.neighbours.iter().map(|n| n.id)).collect();
    read.sort_unstable();
    read.dedup();
    if let Some((k, reason)) = f.mac.invalid(&ids, &read) {
        return Err(ScenarioError::new(path, format!("mac.{k}"), reason));
    }
    let links = &f.links;
    if links.medium == MediumKind::Edges {
        if f.mac.scheme != MacScheme::None {
            return bad(
                "mac.scheme".into(),
                "a MAC shares one channel: it needs links.medium = \"shared\" (independent edges never collide)",
            );
        }
        return Ok(());
    }
    if links.bitrate_bps <= 0.0 {
        return bad(
            "links.bitrate_bps".into(),
            "0: a shared channel needs a bit rate > 0 (a transmission occupies it for packet_bytes·8 / bitrate_bps)",
        );
    }
    if f.mac.scheme == MacScheme::Tdma && links.sound_speed_mps > 0.0 && links.max_range_m == 0.0 {
        return bad(
            "links.max_range_m".into(),
            "0 (unlimited): a TDMA slot covers the largest propagation delay in range, so with sound_speed_mps > 0 it needs a range > 0",
        );
    }
    for (i, follower) in f.followers.iter().enumerate() {
        for (m, n) in follower.neighbours.iter().enumerate() {
            let Some(o) = &n.link else { continue };
            let channel_keys = [
                ("latency_s", o.latency_s.is_some()),
                ("sound_speed_mps", o.sound_speed_mps.is_some()),
                ("bitrate_bps", o.bitrate_bps.is_some()),
                ("packet_bytes", o.packet_bytes.is_some()),
                ("queue", o.queue.is_some()),
                ("max_range_m", o.max_range_m.is_some()),
            ];
            if let Some((k, _)) = channel_keys.iter().find(|(_, set)| *set) {
                return bad(
                    format!("follower[{i}].neighbours[{m}].link.{k}"),
                    "on a shared channel a transmission is one for all its receivers: an edge may set only the loss keys (loss, loss_p, ge_*)",
                );
            }
        }
    }
    Ok(())
}

fn positive(path: &Path, table: &str, fields: &[(&str, f64)]) -> Result<(), ScenarioError> {
    match fields.iter().find(|(_, v)| *v <= 0.0) {
        Some((k, v)) => Err(ScenarioError::new(path, format!("{table}.{k}"), format!("{}: must be > 0", Num(*v)))),
        None => Ok(()),
    }
}

fn non_negative(path: &Path, table: &str, fields: &[(&str, f64)]) -> Result<(), ScenarioError> {
    match fields.iter().find(|(_, v)| *v < 0.0) {
        Some((k, v)) => Err(ScenarioError::new(path, format!("{table}.{k}"), format!("{}: must be ≥ 0", Num(*v)))),
        None => Ok(()),
    }
}

fn gains(path: &Path, table: &str, fields: &[(&str, &Gain)]) -> Result<(), ScenarioError> {
    match fields.iter().find(|(_, g)| g.0.iter().any(|x| *x <= 0.0)) {
        Some((k, _)) => {
            Err(ScenarioError::new(path, format!("{table}.{k}"), "a gain must be positive definite (every entry > 0)"))
        }
        None => Ok(()),
    }
}

/// The fixed-time laws need 0.5 < α < 1 < β, so that 2α − 1 ∈ (0, 1) and 2β − 1 > 1.
fn exponent_pair(path: &Path, table: &str, a: &str, alpha: f64, b: &str, beta: f64) -> Result<(), ScenarioError> {
    if !(alpha > 0.5 && alpha < 1.0) {
        return Err(ScenarioError::new(path, format!("{table}.{a}"), format!("{}: must lie in (0.5, 1)", Num(alpha))));
    }
    if beta <= 1.0 {
        return Err(ScenarioError::new(path, format!("{table}.{b}"), format!("{}: must be > 1", Num(beta))));
    }
    Ok(())
}

fn validate_leader(path: &Path, leader: &Trajectory) -> Result<(), ScenarioError> {
    match *leader {
        Trajectory::Helix { radius, .. } if radius <= 0.0 => {
            Err(ScenarioError::new(path, "leader.radius", format!("{} m: must be > 0", Num(radius))))
        }
        Trajectory::Dubins { segment_s, speed, turn_radius, .. } => {
            positive(path, "leader", &[("segment_s", segment_s), ("speed", speed), ("turn_radius", turn_radius)])
        }
        _ => Ok(()),
    }
}

fn validate_graph(path: &Path, followers: &[FollowerSpec]) -> Result<(), ScenarioError> {
    if followers.is_empty() {
        return Err(ScenarioError::new(path, "follower", "the scenario has no [[follower]]"));
    }
    let mut ids = BTreeMap::new();
    for (i, f) in followers.iter().enumerate() {
        let at = format!("follower[{i}].id");
        if f.id == 0 {
            return Err(ScenarioError::new(path, at, "id 0 is the leader; followers are numbered from 1"));
        }
        if let Some(first) = ids.insert(f.id, i) {
            return Err(ScenarioError::new(path, at, format!("id {} is used twice (also follower[{first}])", f.id)));
        }
        if (f.eta0[4]).cos().abs() < PITCH_SINGULARITY_COS {
            return Err(ScenarioError::new(path, format!("follower[{i}].eta0"), "θ = ±π/2 is singular"));
        }
    }
    for (i, f) in followers.iter().enumerate() {
        if f.neighbours.is_empty() {
            return Err(ScenarioError::new(
                path,
                format!("follower[{i}].neighbours"),
                format!("follower {} reads no one: it needs at least one neighbour", f.id),
            ));
        }
        let mut seen = BTreeSet::new();
        for (m, n) in f.neighbours.iter().enumerate() {
            let at = format!("follower[{i}].neighbours[{m}].id");
            if n.id == f.id {
                return Err(ScenarioError::new(path, at, format!("follower {} cannot be its own neighbour", f.id)));
            }
            if n.id != 0 && !ids.contains_key(&n.id) {
                return Err(ScenarioError::new(path, at, format!("there is no vehicle with id {}", n.id)));
            }
            if !seen.insert(n.id) {
                return Err(ScenarioError::new(path, at, format!("neighbour {} is listed twice", n.id)));
            }
        }
    }
    // Every follower must be reached from the leader along the edges j → i (a breadth-first
    // search over the readers of each vehicle: linear in the edges).
    let mut readers: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for f in followers {
        for n in &f.neighbours {
            readers.entry(n.id).or_default().push(f.id);
        }
    }
    let mut reached = BTreeSet::from([0u32]);
    let mut queue = VecDeque::from([0u32]);
    while let Some(j) = queue.pop_front() {
        for &i in readers.get(&j).map_or(&[][..], Vec::as_slice) {
            if reached.insert(i) {
                queue.push_back(i);
            }
        }
    }
    if let Some((i, f)) = followers.iter().enumerate().find(|(_, f)| !reached.contains(&f.id)) {
        return Err(ScenarioError::new(
            path,
            format!("follower[{i}].neighbours"),
            format!("follower {} has no path to the leader (id 0) through the graph", f.id),
        ));
    }
    Ok(())
}

/// Where each follower's neighbours stand in the state list of [`Plant::states`](crate::engine::Plant::states).
pub fn neighbour_slots(scenario: &Scenario) -> Vec<Vec<usize>> {
    let ids = scenario.follower_ids();
    let slot = |id: u32| if id == 0 { 0 } else { 1 + ids.iter().position(|x| *x == id).unwrap_or(0) };
    scenario.file.followers.iter().map(|f| f.neighbours.iter().map(|n| slot(n.id)).collect()).collect()
}

// A fault plan checked against the scenario, and the scenario's own thruster faults: here
// rather than in `fault`, so that the fault types know nothing of the scenario and the
// fleet's modules import each other in one direction.

impl ThrusterFault {
    /// The first field that does not fit the scenario `file`, with the reason.
    pub fn invalid(&self, file: &ScenarioFile) -> Option<(&'static str, String)> {
        let duration = file.scenario.duration;
        let dt = file.scenario.dt;
        // The samples run are 0 … steps − 1 (`Scenario::steps`).
        let last = ((duration / dt).round() as u64).saturating_sub(1);
        let after_last = |what: &str, t: f64, k: u64| {
            format!(
                "{} s is sample {k}, after the run's last sample (k = {last}, t = {} s){what}",
                Num(t),
                Num::sample_time(last, dt)
            )
        };
        if !(1..=THRUSTERS).contains(&self.thruster) {
            return Some(("thruster", format!("{}: ODIN's thrusters are 1…{THRUSTERS}", self.thruster)));
        }
        if !file.followers.iter().any(|f| f.id == self.follower) {
            return Some(("follower", format!("{}: the scenario has no such follower", self.follower)));
        }
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            return Some(("at_s", format!("{} s: must be ≥ 0", Num(self.at_s))));
        }
        if self.at_s >= duration {
            return Some((
                "at_s",
                format!("{} s: not before the end of the run ({} s)", Num(self.at_s), Num(duration)),
            ));
        }
        if self.start(dt) > last {
            return Some(("at_s", after_last("", self.at_s, self.start(dt))));
        }
        match (self.mode, self.scale) {
            (ThrusterMode::Scale, None) => return Some(("scale", "mode scale needs a scale".into())),
            (_, Some(x)) if !(x.is_finite() && x >= 0.0) => {
                return Some(("scale", format!("{}: must be ≥ 0", Num(x))));
            }
            _ => {}
        }
        if let Some(u) = self.until_s {
            if u.is_nan() || u <= self.at_s {
                return Some(("until_s", format!("{} s: must be after at_s ({} s)", Num(u), Num(self.at_s))));
            }
            if u > duration {
                return Some(("until_s", format!("{} s: after the end of the run ({} s)", Num(u), Num(duration))));
            }
            // A recovery on the fault's own sample leaves a window of no sample: nothing fails.
            if self.end(dt) <= self.start(dt) {
                return Some((
                    "until_s",
                    format!(
                        "{} s is sample {}, the sample of at_s ({} s): the fault would last no sample",
                        Num(u),
                        self.end(dt),
                        Num(self.at_s)
                    ),
                ));
            }
            if self.end(dt) > last {
                return Some(("until_s", after_last(": leave it out for a fault to the end", u, self.end(dt))));
            }
        }
        None
    }
}

impl FaultPlan {
    /// Adds the `--thruster-fault`s to the scenario (after [`FaultPlan::validate`]): the
    /// plant reads them from there, and the run directory's scenario.toml records them.
    pub fn into_scenario(&self, scenario: &mut Scenario) {
        scenario.file.thruster_faults.extend_from_slice(&self.thrusters);
    }

    /// Checks the plan against the scenario before anything runs: every follower exists, every
    /// time lies in the run, and each follower's faults alternate kill, restart, kill, … on
    /// distinct samples (a restart needs a dead follower, a kill a live one).
    pub fn validate(&self, scenario: &Scenario) -> Result<(), FaultError> {
        let duration = scenario.file.scenario.duration;
        let dt = scenario.dt();
        for fault in &self.thrusters {
            if let Some((field, reason)) = fault.invalid(&scenario.file) {
                return Err(FaultError::Thruster { fault: *fault, field, reason });
            }
        }
        // The flags' faults with the scenario's: the plant applies them all.
        let own = &scenario.file.thruster_faults;
        let all: Vec<ThrusterFault> = own.iter().chain(&self.thrusters).copied().collect();
        if let Some((i, j)) = overlapping(&all, dt) {
            // The message is about a flag: the scenario's faults do not overlap one another.
            let (flag, other) = if j >= own.len() { (j, i) } else { (i, j) };
            let named = if other < own.len() {
                format!("the scenario's thruster_fault[{other}]")
            } else {
                format!("--thruster-fault {}", all[other])
            };
            let f = &all[flag];
            return Err(FaultError::Thruster {
                fault: *f,
                field: "at_s",
                reason: format!(
                    "thruster {} of follower {} is failed then by {named}: two faults of one thruster may not overlap",
                    f.thruster, f.follower
                ),
            });
        }
        let last = scenario.steps().saturating_sub(1);
        let planned = self
            .kills
            .iter()
            .map(|f| (FaultAction::Kill, f))
            .chain(self.restarts.iter().map(|f| (FaultAction::Restart, f)));
        for (action, f) in planned {
            if scenario.follower(f.id).is_none() {
                return Err(FaultError::NoSuchFollower { action, at: *f });
            }
            if f.t >= duration {
                return Err(FaultError::AfterTheEnd { action, at: *f, duration_s: duration });
            }
            if f.step(dt) > last {
                return Err(FaultError::NoSample { action, at: *f, step: f.step(dt), last, dt_s: dt });
            }
        }
        for id in scenario.follower_ids() {
            let mut timeline: Vec<(u64, bool, &FaultAt)> = self
                .kills
                .iter()
                .filter(|f| f.id == id)
                .map(|f| (f.step(dt), true, f))
                .chain(self.restarts.iter().filter(|f| f.id == id).map(|f| (f.step(dt), false, f)))
                .collect();
            timeline.sort_by_key(|(step, is_kill, _)| (*step, !*is_kill));
            let mut dead_since: Option<&FaultAt> = None;
            let mut last_step: Option<u64> = None;
            for (step, is_kill, f) in timeline {
                if last_step == Some(step) {
                    return Err(FaultError::SameSample { at: *f });
                }
                last_step = Some(step);
                match (is_kill, dead_since) {
                    (true, Some(k)) => return Err(FaultError::AlreadyDead { at: *f, killed: *k }),
                    (false, None) => return Err(FaultError::NotDead { at: *f }),
                    (true, None) => dead_since = Some(f),
                    (false, Some(_)) => dead_since = None,
                }
            }
        }
        Ok(())
    }
}
