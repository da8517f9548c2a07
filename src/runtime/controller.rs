//! A follower's controller as the follower process sees it: a [`Controller`] is called once per
//! sample with what the follower knows ([`Input`]) and says whether it sends a command
//! ([`Decision`]). [`run`] makes any implementation follower `MUV_FOLLOWER` of the `muv run`
//! that started the process, keeping the whole follower protocol (docs/protocol.md): lockstep,
//! links, faults, the log. muv's own follower is [`PaperController`] on the same runner.
//!
//! A controller of your own, started by `muv run --follower-cmd 2='target/release/examples/pd_follower'`:
//!
//! ```no_run
//! use muv::runtime::controller::{Command, Controller, Decision, Input};
//!
//! struct Hover;
//!
//! impl Controller for Hover {
//!     fn step(&mut self, input: &Input<'_>) -> Result<Decision, muv::error::Error> {
//!         // Send one command at the first sample, then hold it: zero thrust.
//!         if input.step == 0 {
//!             return Ok(Decision::send(Command { tau: [0.0; 6], thrust: [0.0; 8] }));
//!         }
//!         Ok(Decision::hold())
//!     }
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     match muv::runtime::controller::run(Hover) {
//!         Ok(()) => std::process::ExitCode::SUCCESS,
//!         Err(e) => {
//!             eprintln!("hover: {e}");
//!             std::process::ExitCode::FAILURE
//!         }
//!     }
//! }
//! ```

use crate::error::Error;
use crate::paper::control::{ControlParams, Edge, Follower, FollowerSample, NeighbourState};
use crate::paper::math::Vector6;

/// What a follower knows at sample k, handed to [`Controller::step`].
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// Sample index k (t = k·dt).
    pub step: u64,
    /// Simulated time t_k, s.
    pub t: f64,
    /// Its own η = [x y z φ θ ψ], NED: m and rad.
    pub eta: Vector6,
    /// Its own ν = [u v w p q r], body: m/s and rad/s.
    pub nu: Vector6,
    /// Its own η̇ = J(η)ν, NED: m/s and rad/s.
    pub eta_dot: Vector6,
    /// Its neighbours as it sees them (through the links: held or predicted), `neighbours[m]`
    /// for `edges[m]`; the leader (id 0) among them where it is a neighbour.
    pub neighbours: &'a [NeighbourState],
    /// Its edges, in the scenario's order: each neighbour's id and the offset Δη_ij.
    pub edges: &'a [Edge],
}

/// A command a controller sends: it is applied from this sample on and held until the next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// τ = [X Y Z K M N], body frame: N and N·m (what the thrusters are asked for; logged).
    pub tau: [f64; 6],
    /// The eight thruster forces, N, thruster order of the vehicle file: what the physics
    /// applies (it clamps each to the thruster's limit).
    pub thrust: [f64; 8],
}

/// What a controller decided at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// `Some`: an event — the command is published (one message, counted by the monitor).
    /// `None`: nothing is sent, the held command stays.
    pub command: Option<Command>,
    /// The sample's log record (`follower-<id>.bin`), for a controller that computes the
    /// paper's quantities; `None`: the runner logs η̃ of eq. 25, the held command and zeros.
    /// Its `step`, `event` and `seq` are the runner's.
    pub log: Option<FollowerSample>,
}

impl Decision {
    /// No event: nothing sent.
    pub fn hold() -> Self {
        Decision { command: None, log: None }
    }

    /// An event: `command` is sent.
    pub fn send(command: Command) -> Self {
        Decision { command: Some(command), log: None }
    }
}

/// A follower's controller, called by the follower process once per sample it runs.
///
/// The order within a sample: [`start`](Self::start) (the first sample of this process only,
/// at a start or a restart), [`resume`](Self::resume) (after samples it missed, real time
/// only), [`diagnose`](Self::diagnose) (fault-aware runs, when what it knows of its thrusters
/// changes), then [`step`](Self::step).
pub trait Controller {
    /// The first sample this process runs (sample 0, or its restart sample).
    fn start(&mut self, _input: &Input<'_>) {}

    /// Samples were missed (the process was stopped or starved in a real-time run): `nu_before`
    /// is its velocity at the last sample it ran.
    fn resume(&mut self, _nu_before: &Vector6, _input: &Input<'_>) {}

    /// What its thrusters give per unit of command, from this sample on (`None`: all work).
    fn diagnose(&mut self, _weights: Option<[f64; 8]>) {}

    /// One sample. An error ends the follower's process (its death, in the report).
    fn step(&mut self, input: &Input<'_>) -> Result<Decision, Error>;
}

/// muv's own follower (the paper's AFxDO-ET, AFxDO-TT or NDO-DSC, [`Follower`]) as a
/// [`Controller`]: created at its first sample from the own ν of that sample.
#[derive(Debug, Clone)]
pub struct PaperController {
    id: u32,
    params: ControlParams,
    // Handed to the follower when it is created.
    edges: Vec<Edge>,
    follower: Option<Follower>,
}

impl PaperController {
    /// Follower `id` with its edges, running `params` (whose `kind` is the law).
    pub fn new(id: u32, params: ControlParams, edges: Vec<Edge>) -> Self {
        PaperController { id, params, edges, follower: None }
    }
}

impl Controller for PaperController {
    fn start(&mut self, input: &Input<'_>) {
        let edges = std::mem::take(&mut self.edges);
        self.follower = Some(Follower::new(self.id, edges, &self.params, &input.nu));
    }

    fn resume(&mut self, nu_before: &Vector6, input: &Input<'_>) {
        if let Some(f) = self.follower.as_mut() {
            f.resume(&self.params, nu_before, &input.nu);
        }
    }

    fn diagnose(&mut self, weights: Option<[f64; 8]>) {
        if let Some(f) = self.follower.as_mut()
            && weights != f.reallocation().map(|r| r.weights)
        {
            f.diagnose(&self.params, weights);
        }
    }

    fn step(&mut self, input: &Input<'_>) -> Result<Decision, Error> {
        let f = self
            .follower
            .get_or_insert_with(|| Follower::new(self.id, std::mem::take(&mut self.edges), &self.params, &input.nu));
        let s = f
            .step(&self.params, input.step, &input.eta, &input.nu, input.neighbours)
            .map_err(|source| Error::Model { t_s: input.t, source })?;
        let command = s.event.then_some(Command { tau: s.tau, thrust: s.thrust });
        Ok(Decision { command, log: Some(s) })
    }
}

/// Runs `controller` as the follower process the environment names (`MUV_RUN_DIR`,
/// `MUV_FOLLOWER`, set by `muv run` for a follower program; docs/protocol.md) until the run
/// ends. A process started by hand, outside a run, is refused with what is missing.
pub fn run<C: Controller>(controller: C) -> Result<(), Error> {
    let cfg = super::follower::FollowerConfig::from_env()?;
    let id = cfg.id;
    // A follower ends when the physics says so, never on a signal: nothing raises this flag.
    let stop = std::sync::atomic::AtomicBool::new(false);
    match super::lifecycle::run::<super::follower::FollowerProcess<C>>((cfg, controller), &stop)? {
        (super::follower::Ending::Stopped, _) => Ok(()),
        (super::follower::Ending::PhysicsGone, _) => Err(Error::PhysicsGone { follower: id }),
    }
}
