//! Generated scenarios: a fleet of N followers on a 3-D grid of formation slots, read through
//! a chain, a binary tree or a seeded random DAG (`muv gen`, and `--followers N` of `muv run`
//! and `muv sim`).
//!
//! Everything but the fleet (dt, duration, leader, disturbance, observer, controller and
//! NDO-DSC gains) comes from a base scenario. The default base is `topology/helix.toml`,
//! embedded in the library with `include_str!` (and so is its vehicle, `topology/odin.toml`):
//! `muv gen` then works from any working directory and from an installed binary, and a test
//! checks that the embedded text is the file of the source tree. A base given by path is loaded
//! and validated with [`Scenario::load`] first, so that a broken base is reported as such and
//! not as a broken generated file.
//!
//! # Slots and offsets
//! Follower i gets the slot s_i ∈ spacing·ℤ³ (m, NED), the i-th grid point other than the
//! origin in order of distance from the origin (the leader's own slot, never taken), so the
//! formation is a compact ball around the leader. The desired pose is η_i = η_0 + [s_i, 0, 0, 0]
//! (no attitude offset): Δη_i0 = [s_i, 0 0 0] for an edge from the leader and
//! Δη_ij = [s_i − s_j, 0 0 0] for an edge from follower j, so the offsets agree around every
//! cycle of the graph (they are differences of one potential).
//!
//! # Graphs
//! An edge j → i means that follower i reads vehicle j (a_ij = 1). Every graph is acyclic, with
//! edges only from lower to higher ids, and every follower reads at least one vehicle, so every
//! follower has a path from the leader (id 0):
//! - `chain`: i reads i − 1 (1 reads the leader); the depth is N.
//! - `tree`: a binary tree rooted at the leader: i reads ⌊(i − 1)/2⌋ (1 and 2 read the leader,
//!   3 and 4 read 1, …); the depth is ⌊log₂(N + 1)⌋.
//! - `random-dag`: i reads k distinct vehicles drawn uniformly from {0, …, i − 1} (the leader
//!   included), k uniform in 1…min(3, i).
//!
//! # Initial states
//! η_i(0) = η_0(0) + [s_i, 0 0 0] + δ_i, with δ_i uniform in ±0.5 m on x y z and ±0.1 rad on
//! φ θ ψ, rounded to 1 mm / 1 mrad so that the file reads well; ν_i(0) = 0.
//!
//! # Determinism
//! The random numbers come from ChaCha8 (`rand_chacha`, whose stream is part of its stability
//! promise), keyed by the seed's 8 little-endian bytes; they are turned into floats and indices
//! here, not by `rand`'s distributions (which may change between versions), so a seed gives the
//! same file on every platform and version. The graph and the perturbations use two separate
//! ChaCha streams: for a given seed, the initial perturbations do not depend on the graph kind.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

use crate::scenario::{FollowerSpec, NeighbourSpec, Scenario, ScenarioError, ScenarioFile};

/// The most followers `generate` accepts: the most any scenario may have.
pub use crate::scenario::MAX_FOLLOWERS;

/// The default distance between neighbouring grid slots, m.
pub const DEFAULT_SPACING: f64 = 2.0;

/// Half-width of the uniform perturbation of the initial position, m.
pub const POSITION_JITTER: f64 = 0.5;

/// Half-width of the uniform perturbation of the initial attitude φ θ ψ, rad.
pub const ATTITUDE_JITTER: f64 = 0.1;

/// The embedded default base, `topology/helix.toml`.
pub const HELIX_TOML: &str = include_str!("../../topology/helix.toml");

/// The embedded vehicle of the default base, `topology/odin.toml`.
pub const ODIN_TOML: &str = include_str!("../../topology/odin.toml");

/// Where the default base's vehicle file is in the source tree (absolute): the `vehicle` a
/// generated file names when neither `--base` nor `--vehicle` is given, so that the file can
/// be written anywhere on this machine.
pub fn odin_path() -> PathBuf {
    // This crate's manifest is src/fleet/Cargo.toml: the tree is two folders up.
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tree = crate_dir.parent().and_then(Path::parent).unwrap_or(crate_dir);
    tree.join("topology/odin.toml")
}

/// The name of the vehicle copy that [`write_fleet`] writes next to the scenario (the name a
/// run directory uses too).
pub const FLEET_VEHICLE_FILE: &str = "vehicle.toml";

/// The shape of the communication graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GraphKind {
    /// Follower i reads follower i − 1; follower 1 reads the leader.
    Chain,
    /// Binary tree rooted at the leader: follower i reads ⌊(i − 1)/2⌋.
    Tree,
    /// Seeded random DAG: follower i reads 1–3 random vehicles with lower ids (leader included).
    RandomDag,
}

impl GraphKind {
    /// Every kind, in the order of the help text.
    pub const ALL: [GraphKind; 3] = [GraphKind::Chain, GraphKind::Tree, GraphKind::RandomDag];

    /// The name on the command line and in scenario names.
    pub fn name(self) -> &'static str {
        match self {
            GraphKind::Chain => "chain",
            GraphKind::Tree => "tree",
            GraphKind::RandomDag => "random-dag",
        }
    }

    fn describe(self) -> &'static str {
        match self {
            GraphKind::Chain => "chain: follower i reads i-1 (follower 1 reads the leader)",
            GraphKind::Tree => "binary tree rooted at the leader: follower i reads (i-1)/2 rounded down",
            GraphKind::RandomDag => "random DAG: follower i reads 1-3 random vehicles with lower ids (leader = 0)",
        }
    }
}

impl std::fmt::Display for GraphKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for GraphKind {
    type Err = GenError;
    fn from_str(s: &str) -> Result<Self, GenError> {
        GraphKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| GenError::UnknownGraph(s.to_string()))
    }
}

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct GenRequest {
    /// Number of followers N, 1…[`MAX_FOLLOWERS`].
    pub followers: usize,
    /// The graph.
    pub graph: GraphKind,
    /// Seed of the initial perturbations and of the random DAG.
    pub seed: u64,
    /// Distance between neighbouring grid slots, m (> 0, finite).
    pub spacing: f64,
    /// The scenario that gives dt, duration, leader, disturbance and gains (its followers are
    /// dropped); `None` is the embedded `topology/helix.toml`.
    pub base: Option<PathBuf>,
    /// The `[scenario] vehicle` to write. `None`: the base's vehicle, as a path joined to the
    /// base's directory and made absolute ([`odin_path`] for the embedded base), so that the
    /// file can be written anywhere; give a relative path for a file that travels with its
    /// vehicle (it is taken relative to the generated file, as in any scenario).
    pub vehicle: Option<PathBuf>,
}

impl GenRequest {
    /// N followers on `graph`, seed 0, [`DEFAULT_SPACING`], the embedded helix base.
    pub fn new(followers: usize, graph: GraphKind) -> Self {
        GenRequest { followers, graph, seed: 0, spacing: DEFAULT_SPACING, base: None, vehicle: None }
    }

    /// The `muv gen` command line that generates this request's file (every value explicit).
    pub fn command_line(&self) -> String {
        let mut s = format!(
            "muv gen --followers {} --graph {} --seed {} --spacing {}",
            self.followers, self.graph, self.seed, self.spacing
        );
        if let Some(base) = &self.base {
            let _ = write!(s, " --base {}", base.display());
        }
        if let Some(vehicle) = &self.vehicle {
            let _ = write!(s, " --vehicle {}", vehicle.display());
        }
        s
    }

    /// The checks on N and the spacing.
    pub fn check(&self) -> Result<(), GenError> {
        if self.followers == 0 {
            return Err(GenError::NoFollowers);
        }
        if self.followers > MAX_FOLLOWERS {
            return Err(GenError::TooManyFollowers(self.followers));
        }
        if !(self.spacing.is_finite() && self.spacing > 0.0) {
            return Err(GenError::BadSpacing(self.spacing));
        }
        Ok(())
    }
}

/// A request that cannot be generated.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// N = 0.
    #[error("--followers 0: a formation needs at least one follower")]
    NoFollowers,
    /// N > [`MAX_FOLLOWERS`].
    #[error("--followers {0}: at most {MAX_FOLLOWERS} followers")]
    TooManyFollowers(usize),
    /// The spacing is ≤ 0, NaN or infinite.
    #[error("--spacing {}: the distance between slots must be a finite number of metres > 0", muv_paper::math::Num(*.0))]
    BadSpacing(f64),
    /// A graph name that is not one of [`GraphKind`].
    #[error("unknown graph `{0}`: expected chain, tree or random-dag")]
    UnknownGraph(String),
    /// The base scenario does not load.
    #[error("base scenario: {0}")]
    Base(ScenarioError),
    /// The embedded `topology/helix.toml` does not parse (a build that changed the file format
    /// without the file).
    #[error("the built-in helix scenario does not parse: {0}")]
    EmbeddedBase(String),
    /// The scenario could not be written as TOML.
    #[error("cannot write the scenario as TOML: {0}")]
    Serialise(String),
    /// The request gives a fleet that muv would refuse (slots out of any range, say).
    #[error("the fleet asked for is not a valid scenario: {0}")]
    Refused(ScenarioError),
    /// The generated file does not load back (a bug of this module).
    #[error("the generated scenario does not validate: {0}")]
    Generated(ScenarioError),
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

impl GenError {
    /// True for a request the user can fix (exit code 2); false for an I/O failure or a bug.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            GenError::NoFollowers
                | GenError::TooManyFollowers(_)
                | GenError::BadSpacing(_)
                | GenError::UnknownGraph(_)
                | GenError::Base(_)
                | GenError::Refused(_)
        )
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> GenError + '_ {
        move |source| GenError::Io { path: path.display().to_string(), source }
    }
}

/// The base scenario of a request and where its vehicle is.
struct Base {
    file: ScenarioFile,
    /// The vehicle file, joined to the base's directory and made absolute where possible.
    vehicle_path: PathBuf,
    /// The vehicle file's text when it is embedded.
    vehicle_text: Option<&'static str>,
}

fn load_base(req: &GenRequest) -> Result<Base, GenError> {
    match &req.base {
        None => {
            let file: ScenarioFile = toml::from_str(HELIX_TOML).map_err(|e| GenError::EmbeddedBase(e.to_string()))?;
            Ok(Base { file, vehicle_path: odin_path(), vehicle_text: Some(ODIN_TOML) })
        }
        Some(path) => {
            let scenario = Scenario::load(path, &[]).map_err(GenError::Base)?;
            let joined = path.parent().unwrap_or(Path::new(".")).join(&scenario.file.scenario.vehicle);
            let vehicle_path = std::path::absolute(&joined).unwrap_or(joined);
            Ok(Base { file: scenario.file, vehicle_path, vehicle_text: None })
        }
    }
}

/// The formation slots s_1 … s_N, m (NED, relative to the leader): the N grid points of
/// spacing·ℤ³ nearest the origin, origin excluded, ordered by distance, then by |z| (a level
/// ring before the vehicles above and below), then by x, y, z. Index i − 1 is follower i's.
pub fn slots(n: usize, spacing: f64) -> Vec<[f64; 3]> {
    // The smallest radius r (in grid units) whose ball holds n points besides the origin: every
    // point nearer than the n-th is then inside the cube [−r, r]³ that is searched.
    let in_ball = |r: i64| {
        let mut count = 0usize;
        for a in -r..=r {
            for b in -r..=r {
                for c in -r..=r {
                    if a * a + b * b + c * c <= r * r {
                        count += 1;
                    }
                }
            }
        }
        count - 1
    };
    let mut r = 1;
    while in_ball(r) < n {
        r += 1;
    }
    let mut points = Vec::new();
    for a in -r..=r {
        for b in -r..=r {
            for c in -r..=r {
                if (a, b, c) != (0, 0, 0) {
                    points.push([a, b, c]);
                }
            }
        }
    }
    points.sort_by_key(|&[a, b, c]| (a * a + b * b + c * c, c.abs(), a, b, c));
    points.truncate(n);
    points.into_iter().map(|p| p.map(|k| k as f64 * spacing)).collect()
}

/// The neighbours (ids, ascending; 0 = the leader) that each follower 1…n reads; index i − 1 is
/// follower i's. `seed` is used by [`GraphKind::RandomDag`] only.
pub fn graph(kind: GraphKind, n: usize, seed: u64) -> Vec<Vec<u32>> {
    let mut rng = Stream::new(seed, GRAPH_STREAM);
    (1..=n as u32)
        .map(|i| match kind {
            GraphKind::Chain => vec![i - 1],
            GraphKind::Tree => vec![(i - 1) / 2],
            GraphKind::RandomDag => {
                let k = 1 + rng.below(i.min(3));
                let mut picked: Vec<u32> = Vec::with_capacity(k as usize);
                while picked.len() < k as usize {
                    let j = rng.below(i);
                    if !picked.contains(&j) {
                        picked.push(j);
                    }
                }
                picked.sort_unstable();
                picked
            }
        })
        .collect()
}

/// The generated scenario: the base's tables, the name `fleet-<graph>-<N>`, the vehicle of
/// [`GenRequest::vehicle`] and N followers.
pub fn generate(req: &GenRequest) -> Result<ScenarioFile, GenError> {
    req.check()?;
    let base = load_base(req)?;
    let file = build(req, base.file, req.vehicle.clone().unwrap_or(base.vehicle_path));
    // What muv would refuse to run is not written (a spacing of 1e308 puts slots at infinity).
    Scenario::check_file(Path::new("muv gen"), &file).map_err(GenError::Refused)?;
    Ok(file)
}

fn build(req: &GenRequest, mut file: ScenarioFile, vehicle: PathBuf) -> ScenarioFile {
    let n = req.followers;
    let slots = slots(n, req.spacing);
    let edges = graph(req.graph, n, req.seed);
    let leader = file.leader.eta0();
    let mut jitter = Stream::new(req.seed, JITTER_STREAM);
    let pose = |s: &[f64; 3]| [s[0], s[1], s[2], 0.0, 0.0, 0.0];
    file.followers = (0..n)
        .map(|k| {
            let slot = &slots[k];
            let mut eta0 = [0.0; 6];
            for (axis, e) in eta0.iter_mut().enumerate() {
                let (centre, half) = if axis < 3 {
                    (leader[axis] + slot[axis], POSITION_JITTER)
                } else {
                    (leader[axis], ATTITUDE_JITTER)
                };
                *e = round_milli(centre + half * (2.0 * jitter.unit() - 1.0));
            }
            let neighbours = edges[k]
                .iter()
                .map(|&j| {
                    let offset = if j == 0 {
                        pose(slot)
                    } else {
                        let other = &slots[j as usize - 1];
                        pose(&[slot[0] - other[0], slot[1] - other[1], slot[2] - other[2]])
                    };
                    NeighbourSpec { id: j, offset, link: None }
                })
                .collect();
            FollowerSpec { id: k as u32 + 1, eta0, nu0: [0.0; 6], neighbours, command: None, program: None }
        })
        .collect();
    file.scenario.name = format!("fleet-{}-{n}", req.graph);
    file.scenario.vehicle = vehicle;
    file
}

/// x rounded to 1e-3 (mm, mrad), with −0 written as 0.
fn round_milli(x: f64) -> f64 {
    let r = (x * 1000.0).round() / 1000.0;
    if r == 0.0 { 0.0 } else { r }
}

/// The scenario as a TOML file that [`Scenario::load`] reads back to the same value: a header
/// that says how it was generated (the `muv gen` command line of `req`), then the tables in
/// the order of the hand-written scenarios, each follower's neighbours as inline tables.
pub fn to_toml(file: &ScenarioFile, req: &GenRequest) -> Result<String, GenError> {
    let ser = |e: toml::ser::Error| GenError::Serialise(e.to_string());
    let base = match &req.base {
        Some(path) => path.display().to_string(),
        None => "the built-in topology/helix.toml".to_string(),
    };
    let mut out = String::new();
    let _ = writeln!(out, "# Generated by `{}`.", req.command_line());
    let _ = writeln!(out, "# Gains, leader, disturbance, dt and duration: {base}.");
    let _ = writeln!(out, "# Graph: {}.", req.graph.describe());
    let _ = writeln!(
        out,
        "# Slots: the {} grid points nearest the leader, {} m apart; offsets Δη_ij = slot_i − slot_j.",
        req.followers, req.spacing
    );
    let _ = writeln!(
        out,
        "# η_i(0) = leader η0 + slot_i + uniform noise (±{POSITION_JITTER} m, ±{ATTITUDE_JITTER} rad), ν_i(0) = 0."
    );
    // Each table under its own name, so that a table's own lists of tables (the disturbance's
    // waves) are written under it.
    fn section<T: serde::Serialize>(name: &str, value: &T) -> Result<String, toml::ser::Error> {
        toml::to_string(&std::collections::BTreeMap::from([(name, value)]))
    }
    let sections = [
        section("scenario", &file.scenario).map_err(ser)?,
        section("leader", &file.leader).map_err(ser)?,
        section("disturbance", &file.disturbance).map_err(ser)?,
        section("observer", &file.observer).map_err(ser)?,
        section("controller", &file.controller).map_err(ser)?,
        section("ndo_dsc", &file.ndo_dsc).map_err(ser)?,
    ];
    for body in sections {
        let _ = write!(out, "\n{body}");
    }
    let list = |v: &[f64; 6]| toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect()).to_string();
    for f in &file.followers {
        let _ = write!(
            out,
            "\n[[follower]]\nid = {}\neta0 = {}\nnu0 = {}\nneighbours = [\n",
            f.id,
            list(&f.eta0),
            list(&f.nu0)
        );
        for nb in &f.neighbours {
            let _ = writeln!(out, "  {{ id = {}, offset = {} }},", nb.id, list(&nb.offset));
        }
        out.push_str("]\n");
    }
    Ok(out)
}

/// Generates `req`, writes it to `path` with a copy of its vehicle file named
/// [`FLEET_VEHICLE_FILE`] in the same directory (overwriting one that is there; the scenario's
/// `vehicle` names the copy, [`GenRequest::vehicle`] is not used), and loads it back: what
/// `muv run --followers N` and `muv sim --followers N` need, a self-contained scenario file.
/// The directory is created if needed.
pub fn write_fleet(req: &GenRequest, path: &Path) -> Result<Scenario, GenError> {
    req.check()?;
    let base = load_base(req)?;
    let file = build(req, base.file, PathBuf::from(FLEET_VEHICLE_FILE));
    Scenario::check_file(path, &file).map_err(GenError::Refused)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    if !dir.as_os_str().is_empty() {
        std::fs::create_dir_all(dir).map_err(GenError::io(dir))?;
    }
    let vehicle_copy = dir.join(FLEET_VEHICLE_FILE);
    let vehicle_text = match base.vehicle_text {
        Some(text) => text.to_string(),
        None => std::fs::read_to_string(&base.vehicle_path).map_err(GenError::io(&base.vehicle_path))?,
    };
    std::fs::write(&vehicle_copy, vehicle_text).map_err(GenError::io(&vehicle_copy))?;
    let text = to_toml(&file, &GenRequest { vehicle: None, ..req.clone() })?;
    std::fs::write(path, text).map_err(GenError::io(path))?;
    Scenario::load(path, &[]).map_err(GenError::Generated)
}

/// ChaCha stream of the initial perturbations.
const JITTER_STREAM: u64 = 0;
/// ChaCha stream of the random DAG.
const GRAPH_STREAM: u64 = 1;

/// Uniform numbers from one ChaCha8 stream, converted here so that they never change.
struct Stream(ChaCha8Rng);

impl Stream {
    fn new(seed: u64, stream: u64) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(stream);
        Stream(rng)
    }

    /// Uniform in [0, 1), 53 random bits.
    fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in 0…n − 1 (n ≥ 1), by rejection so that it is exact.
    fn below(&mut self, n: u32) -> u32 {
        let n = u64::from(n.max(1));
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let x = self.0.next_u64();
            if x < zone {
                return (x % n) as u32;
            }
        }
    }
}
