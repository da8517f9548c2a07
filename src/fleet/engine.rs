//! One sample of the whole fleet, in the order of docs/model.md §5, for both runtimes.
//!
//! The physics side is a [`Plant`]: it owns every follower's (η, ν), evaluates the leader's
//! path, publishes [`StateSample`]s, holds the latest thrust command of each follower and
//! integrates. The control side is one [`Follower`] per follower. [`Engine`] wires the two
//! together in one process (`muv sim`); the multi-process runtime calls the very same
//! [`Plant`] and [`Follower`] methods from separate processes, so both give the same bits.
//!
//! Every sample is checked for divergence on the way ([`divergence`]): a run that leaves the
//! model's domain stops there with a [`Divergence`], in both runtimes at the same sample.

pub mod divergence;

pub use divergence::{Departure, Divergence, Envelope, Quantity, check_sample};
// What the plant publishes and a recorder receives: the engine's own vocabulary.
pub use crate::sample::StateSample;
use crate::scenario::neighbour_slots;

use crate::fault::{DeathPolicy, FaultPlan, ThrusterFault};
use crate::link::medium::Transmission;
use crate::link::{LinkSample, Network};
use crate::scenario::Scenario;
use muv_paper::control::{ControlParams, ControllerKind, Follower, FollowerSample, NeighbourState};
use muv_paper::disturbance::{Disturbance, Waves};
use muv_paper::math::{Vector6, Vector8};
use muv_paper::model::{Attitude, kinematics_inverse, pose_rate_of};
use muv_paper::trajectory::Trajectory;

/// Everything fixed for a run.
#[derive(Debug, Clone)]
pub struct FleetParams {
    /// What the followers run.
    pub control: ControlParams,
    /// f(t) applied by the physics.
    pub disturbance: Disturbance,
    /// The same, ready to be evaluated every sample.
    pub waves: Waves,
    /// The leader's path.
    pub leader: Trajectory,
    /// Number of samples.
    pub steps: u64,
    /// The physical envelope of the followers (`scenario.max_distance_m`, `max_speed_mps`).
    pub envelope: Envelope,
}

impl FleetParams {
    /// The parameters of `scenario` run with `kind`.
    pub fn new(scenario: &Scenario, kind: ControllerKind) -> Self {
        FleetParams {
            control: scenario.control_params(kind),
            disturbance: scenario.disturbance(),
            waves: Waves::of(&scenario.disturbance()),
            leader: scenario.file.leader.clone(),
            steps: scenario.steps(),
            envelope: Envelope {
                max_distance_m: scenario.file.scenario.max_distance_m,
                max_speed_mps: scenario.file.scenario.max_speed_mps,
            },
        }
    }

    /// t_k = k·dt, computed (never accumulated) so that every process agrees on it.
    #[inline]
    pub fn time(&self, step: u64) -> f64 {
        step as f64 * self.control.dt
    }
}

/// The physics side: the followers' true states and their thrusters.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    /// Follower ids, in scenario order; index i below is the i-th follower.
    pub ids: Vec<u32>,
    /// η of each follower, NED.
    pub eta: Vec<Vector6>,
    /// ν of each follower, body.
    pub nu: Vec<Vector6>,
    /// Whether each follower's controller is alive.
    pub alive: Vec<bool>,
    /// The thruster command T of each follower, held from its last event, N (before clamp).
    pub commands: Vec<Vector8>,
    /// The attitude [`Plant::states`] evaluated for each follower, with the η it belongs to:
    /// the first RK4 stage of [`Plant::advance`] starts from the same η.
    attitudes: Vec<Option<(Vector6, Attitude)>>,
    /// θ of each follower at the last published sample: a pitch through ±π/2 between two
    /// samples is a divergence (docs/model.md §5).
    pitch: Vec<Option<f64>>,
    /// The forces each follower's thrusters gave in the last [`Plant::advance`], after the
    /// clamp and the thruster faults, N.
    pub applied: Vec<Vector8>,
    /// The scenario's `[[thruster_fault]]`s, resolved to samples.
    thruster_faults: Vec<ActiveFault>,
    /// The last two f(t) evaluated, by the bits of t: a sample's f(t_k) serves both its states
    /// and its first RK4 stage, and f(t_k + dt) the next sample when t_{k+1} has the same bits.
    recent_f: [Option<(u64, Vector6)>; 2],
}

/// A thruster fault as the plant applies it: whose, which, the samples it spans, and the force
/// a stuck thruster stays at.
#[derive(Debug, Clone, PartialEq)]
struct ActiveFault {
    index: usize,
    thruster: usize,
    start: u64,
    end: u64,
    fault: ThrusterFault,
    stuck: f64,
}

impl Plant {
    /// Followers at their initial states, thrusters off until their first command.
    pub fn new(scenario: &Scenario) -> Self {
        let f = &scenario.file.followers;
        Plant {
            ids: f.iter().map(|s| s.id).collect(),
            eta: f.iter().map(|s| Vector6::from(s.eta0)).collect(),
            nu: f.iter().map(|s| Vector6::from(s.nu0)).collect(),
            alive: vec![true; f.len()],
            commands: vec![Vector8::zeros(); f.len()],
            attitudes: vec![None; f.len()],
            pitch: vec![None; f.len()],
            applied: vec![Vector8::zeros(); f.len()],
            thruster_faults: resolve_thruster_faults(scenario),
            recent_f: [None; 2],
        }
    }

    /// f(t) of `p`'s waves, evaluated once for each t (by its bits) of the last two.
    fn disturbance_at(&mut self, p: &FleetParams, t: f64) -> Vector6 {
        let bits = t.to_bits();
        if let Some((_, f)) = self.recent_f.iter().flatten().find(|(b, _)| *b == bits) {
            return *f;
        }
        let f = p.waves.at(t);
        self.recent_f = [Some((bits, f)), self.recent_f[0]];
        f
    }

    /// Whether any thruster of the fleet fails during the run.
    pub fn has_thruster_faults(&self) -> bool {
        !self.thruster_faults.is_empty()
    }

    /// Follower i's clamped forces `force` as its thrusters give them at sample `step`: each
    /// fault of the scenario from its sample to its recovery (a stuck thruster keeps the force
    /// it gave at its fault's sample).
    fn apply_thruster_faults(&mut self, index: usize, step: u64, force: &mut Vector8) {
        for f in self.thruster_faults.iter_mut().filter(|f| f.index == index) {
            if step == f.start {
                f.stuck = force[f.thruster];
            }
            if f.start <= step && step < f.end {
                force[f.thruster] = f.fault.force(force[f.thruster], f.stuck);
            }
        }
    }

    /// The states of sample `step`: `out[0]` is the leader, `out[1 + i]` follower i.
    ///
    /// Every state is checked before it is published ([`divergence::check_pose`],
    /// [`divergence::check_state`]); the first that fails is the run's [`Divergence`] at this
    /// sample, and nothing of the sample may be published or recorded then.
    pub fn states(&mut self, p: &FleetParams, step: u64, out: &mut Vec<StateSample>) -> Result<(), Divergence> {
        let t = p.time(step);
        let diverged = |follower: u32, what: Departure| Divergence { step, at_s: t, follower, what };
        out.clear();
        let (eta0, eta0_dot) = p.leader.at(t);
        let leader = StateSample {
            step,
            id: 0,
            alive: true,
            eta: eta0.into(),
            nu: (kinematics_inverse(&eta0) * eta0_dot).into(),
            eta_dot: eta0_dot.into(),
            disturbance: [0.0; 6],
        };
        if let Some(what) = divergence::check_state(&leader) {
            return Err(diverged(0, what));
        }
        out.push(leader);
        let f: [f64; 6] = self.disturbance_at(p, t).into();
        for i in 0..self.ids.len() {
            let (eta, nu) = (self.eta[i].into(), self.nu[i].into());
            // Before J(η) is evaluated: a NaN or a pitch at ±π/2 never reaches it.
            if let Some(what) = divergence::check_pose(&p.envelope, self.pitch[i], &eta, &nu) {
                return Err(diverged(self.ids[i], what));
            }
            let attitude = Attitude::of(&self.eta[i]);
            self.attitudes[i] = Some((self.eta[i], attitude));
            let eta_dot = pose_rate_of(&attitude, self.eta[i][4], &self.nu[i])
                .map_err(|e| Divergence::of_model(step, t, self.ids[i], e))?;
            let sample = StateSample {
                step,
                id: self.ids[i],
                alive: self.alive[i],
                eta,
                nu,
                eta_dot: eta_dot.into(),
                disturbance: f,
            };
            if let Some(what) = divergence::check_state(&sample) {
                return Err(diverged(self.ids[i], what));
            }
            self.pitch[i] = Some(eta[4]);
            out.push(sample);
        }
        Ok(())
    }

    /// The attitude of follower i's current η, if [`Plant::states`] evaluated it for this η.
    pub fn attitude(&self, index: usize) -> Option<Attitude> {
        let same = |a: &Vector6, b: &Vector6| a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits());
        self.attitudes[index].filter(|(eta, _)| same(eta, &self.eta[index])).map(|(_, a)| a)
    }

    /// A new thrust command of follower i (an event), held until the next one.
    pub fn command(&mut self, index: usize, thrust: &[f64; 8]) {
        self.commands[index] = Vector8::from(*thrust);
    }

    /// Marks follower i dead (its thrusters follow `policy`) or alive again.
    pub fn set_alive(&mut self, index: usize, alive: bool, policy: DeathPolicy) {
        self.alive[index] = alive;
        if !alive && policy == DeathPolicy::Zero {
            self.commands[index] = Vector8::zeros();
        }
    }

    /// Integrates every follower from t_k to t_{k+1} under E·clamp(T) and f(t). A command that
    /// is not finite, or an RK4 stage at the pitch singularity, is a [`Divergence`] at t_k.
    pub fn advance(&mut self, p: &FleetParams, step: u64) -> Result<(), Divergence> {
        let t = p.time(step);
        let dt = p.control.dt;
        // f(t) is the same for every follower (docs/model.md §2): evaluated once per stage time.
        let f = [self.disturbance_at(p, t), self.disturbance_at(p, t + 0.5 * dt), self.disturbance_at(p, t + dt)];
        for i in 0..self.ids.len() {
            // The clamp passes a NaN through: the thrusters would apply it.
            if !self.commands[i].iter().all(|x| x.is_finite()) {
                let what = Departure::NotFinite(Quantity::Command);
                return Err(Divergence { step, at_s: t, follower: self.ids[i], what });
            }
            // E · clamp(T), as `Allocation::applied`, with the failed thrusters in between.
            let mut force = p.control.allocation.clamp(&self.commands[i]);
            if !self.thruster_faults.is_empty() {
                self.apply_thruster_faults(i, step, &mut force);
            }
            self.applied[i] = force;
            let tau = p.control.allocation.e * force;
            let attitude = self.attitude(i).unwrap_or_else(|| Attitude::of(&self.eta[i]));
            p.control
                .vehicle
                .advance_with(&mut self.eta[i], &mut self.nu[i], &tau, &f, &attitude, dt)
                .map_err(|e| Divergence::of_model(step, t, self.ids[i], e))?;
        }
        Ok(())
    }
}

/// The scenario's thruster faults in samples (a validated scenario names existing followers and
/// thrusters 1…8).
fn resolve_thruster_faults(scenario: &Scenario) -> Vec<ActiveFault> {
    let dt = scenario.dt();
    let ids = scenario.follower_ids();
    scenario
        .file
        .thruster_faults
        .iter()
        .filter_map(|f| {
            let index = ids.iter().position(|id| *id == f.follower)?;
            let thruster = (f.thruster as usize).checked_sub(1)?;
            Some(ActiveFault { index, thruster, start: f.start(dt), end: f.end(dt), fault: *f, stuck: 0.0 })
        })
        .collect()
}

/// The weight of each of follower i's thrusters known at sample `step`, when the follower learns
/// of a fault `delay` samples after it happened: 1 for a working thruster, the fault's
/// [`ThrusterFault::weight`] for a failed one. `None` if all work.
pub fn known_weights(scenario_faults: &[ThrusterFault], id: u32, step: u64, delay: u64, dt: f64) -> Option<[f64; 8]> {
    let seen = step.checked_sub(delay)?;
    let mut w = [1.0; 8];
    let mut any = false;
    for f in scenario_faults.iter().filter(|f| f.follower == id) {
        if let Some(t) = (f.thruster as usize).checked_sub(1).filter(|t| *t < 8)
            && f.start(dt) <= seen
            && seen < f.end(dt)
        {
            w[t] = f.weight();
            any = true;
        }
    }
    any.then_some(w)
}

/// Tells a fault-aware follower what it knows of its thrusters at sample `step`: the diagnosis
/// reaches it `delay` samples after a fault (and after a recovery), and a restarted controller
/// is told at once. Only a change is told, so the allocation is rebuilt only when it changes.
/// The one rule for `muv sim`, `muv run` and `muv replay`.
pub fn tell_diagnosis(follower: &mut Follower, p: &ControlParams, faults: &[ThrusterFault], step: u64, delay: u64) {
    let known = known_weights(faults, follower.id, step, delay, p.dt);
    if known != follower.reallocation().map(|r| r.weights) {
        follower.diagnose(p, known);
    }
}

/// Receives what a run produces, sample by sample. A recorder may fail (a disk that fills): the
/// engine then stops the run at that sample with the recorder's error.
pub trait Recorder {
    /// Why a run recorded by this recorder stops early: the recorder's own failure, or a
    /// [`Divergence`] of the model, which it must hold too (a recorder that cannot fail uses
    /// `Divergence` itself).
    type Error: From<Divergence>;
    /// The states of one sample (leader first): the first of the sample's calls.
    fn states(&mut self, states: &[StateSample]) -> Result<(), Self::Error>;
    /// What follower `index` computed at one sample.
    fn follower(&mut self, index: usize, sample: &FollowerSample) -> Result<(), Self::Error>;
    /// The forces follower `index`'s thrusters gave over sample `step` (after the clamp and the
    /// thruster faults), N; told only in runs with thruster faults.
    fn thrust(&mut self, _step: u64, _index: usize, _applied: &[f64; 8]) -> Result<(), Self::Error> {
        Ok(())
    }
    /// What every directed edge did in one sample ([`LinkSample`], in the order of
    /// [`Network::stats`]); told only in runs whose links are not ideal.
    fn links(&mut self, _samples: &[LinkSample]) -> Result<(), Self::Error> {
        Ok(())
    }
    /// The transmissions started on the shared channel in one sample (who was on the air
    /// when); told only in runs whose vehicles share one channel.
    fn transmissions(&mut self, _started: &[Transmission]) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// The whole fleet in one process: the reference for the multi-process runtime.
#[derive(Debug, Clone)]
pub struct Engine {
    /// Fixed parameters.
    pub params: FleetParams,
    /// The physics side.
    pub plant: Plant,
    /// The control side, one per follower, in scenario order.
    pub followers: Vec<Follower>,
    /// Kills and restarts, applied at exactly their samples, and a dead follower's thrusters.
    pub faults: FaultPlan,
    /// The links between the vehicles: what each follower has received of its neighbours.
    pub network: Network,
    slots: Vec<Vec<usize>>,
    states: Vec<StateSample>,
    neighbours: Vec<NeighbourState>,
    /// What the links did in the sample (reused).
    link_samples: Vec<LinkSample>,
    /// The scenario's thruster faults, which a fault-aware follower learns of.
    thruster_faults: Vec<ThrusterFault>,
    /// `controller.diagnosis_delay_s` in samples.
    diagnosis_delay: u64,
}

impl Engine {
    /// A fleet at t = 0.
    pub fn new(scenario: &Scenario, kind: ControllerKind) -> Self {
        let params = FleetParams::new(scenario, kind);
        let followers = scenario
            .file
            .followers
            .iter()
            .map(|f| Follower::new(f.id, scenario.edges(f), &params.control, &Vector6::from(f.nu0)))
            .collect();
        Engine {
            plant: Plant::new(scenario),
            followers,
            network: scenario.network(),
            slots: neighbour_slots(scenario),
            states: Vec::with_capacity(scenario.file.followers.len() + 1),
            neighbours: Vec::new(),
            link_samples: Vec::new(),
            faults: FaultPlan::default(),
            thruster_faults: scenario.file.thruster_faults.clone(),
            diagnosis_delay: (scenario.file.controller.diagnosis_delay_s / params.control.dt).round() as u64,
            params,
        }
    }

    /// The same fleet with faults: at a kill's sample the follower no longer runs (its
    /// neighbours still see it alive in that sample's states, as a physics process would,
    /// and its thrusters follow `on_death` from then on); at a restart's sample a new
    /// controller starts from that sample's state and its command is applied at once.
    pub fn with_faults(mut self, plan: FaultPlan) -> Self {
        self.faults = plan;
        self
    }

    /// Sample `step`: publish the states of t_k, run every live follower on them (after the
    /// kills and restarts of this sample, see [`Engine::with_faults`]), apply the events'
    /// commands, integrate to t_{k+1}.
    ///
    /// A [`Divergence`] ends the sample where `muv run` ends it: a state before anything of the
    /// sample is recorded; a follower's sample once every live follower has run and been
    /// recorded (the first in scenario order is the one reported); a command before the step.
    /// A recorder's error ends it at once.
    pub fn step<R: Recorder>(&mut self, step: u64, recorder: &mut R) -> Result<(), R::Error> {
        self.plant.states(&self.params, step, &mut self.states)?;
        recorder.states(&self.states)?;
        self.network.step(step, &self.states);
        let t = self.params.time(step);
        let mut diverged = None;
        let dt = self.params.control.dt;
        let faulty = !self.faults.is_empty();
        if faulty {
            // A controller restarted at this sample boots with its neighbours' states of it (as
            // the physics process hands them over before any follower runs).
            for (i, follower) in self.followers.iter().enumerate() {
                if !self.faults.kills_at(follower.id, step, dt) && self.faults.restarts_at(follower.id, step, dt) {
                    self.network.restart(i, &self.slots[i], &self.states);
                }
            }
        }
        if !self.network.is_ideal() {
            self.network.samples(step, &mut self.link_samples);
            recorder.links(&self.link_samples)?;
        }
        if self.network.is_shared() {
            recorder.transmissions(self.network.transmissions())?;
        }
        for (i, follower) in self.followers.iter_mut().enumerate() {
            let id = follower.id;
            let own = &self.states[1 + i];
            if faulty && self.faults.kills_at(id, step, dt) {
                // Killed before this sample: it never answers it.
                self.plant.set_alive(i, false, self.faults.on_death);
                continue;
            }
            if faulty && self.faults.restarts_at(id, step, dt) {
                *follower = Follower::new(id, follower.edges.clone(), &self.params.control, &own.nu.into());
                self.plant.set_alive(i, true, self.faults.on_death);
            }
            if !self.plant.alive[i] {
                continue;
            }
            if self.params.control.controller.fault_aware && !self.thruster_faults.is_empty() {
                tell_diagnosis(follower, &self.params.control, &self.thruster_faults, step, self.diagnosis_delay);
            }
            self.neighbours.clear();
            let network = &self.network;
            let states = &self.states;
            // A follower reads what its links delivered (with ideal links: this sample's states).
            self.neighbours.extend(
                self.slots[i]
                    .iter()
                    .enumerate()
                    .map(|(m, s)| network.neighbour(i, m, step).unwrap_or_else(|| states[*s].as_neighbour())),
            );
            let eta = Vector6::from(own.eta);
            let attitude = self.plant.attitude(i).unwrap_or_else(|| Attitude::of(&eta));
            let sample = follower
                .step_with(&self.params.control, step, &eta, &attitude, &own.nu.into(), &self.neighbours)
                .map_err(|e| Divergence::of_model(step, t, id, e))?;
            if sample.event {
                self.plant.command(i, &sample.thrust);
            }
            recorder.follower(i, &sample)?;
            if diverged.is_none()
                && let Some(q) = check_sample(&sample)
            {
                diverged = Some(Divergence { step, at_s: t, follower: id, what: Departure::NotFinite(q) });
            }
        }
        if let Some(d) = diverged {
            return Err(d.into());
        }
        self.plant.advance(&self.params, step)?;
        if self.plant.has_thruster_faults() {
            for (i, applied) in self.plant.applied.iter().enumerate() {
                recorder.thrust(step, i, &(*applied).into())?;
            }
        }
        Ok(())
    }

    /// Every sample of the run; `progress` is told each finished sample.
    pub fn run<R: Recorder>(&mut self, recorder: &mut R, mut progress: impl FnMut(u64)) -> Result<(), R::Error> {
        self.run_while(recorder, |k| {
            progress(k);
            true
        })
        .1
    }

    /// The samples of the run in order while `go_on`, told each finished sample, says yes: the
    /// number of samples finished, and what stopped the run at the next one, if anything did (a
    /// divergence, or the recorder's first error: the sample it failed in is not finished).
    pub fn run_while<R: Recorder>(
        &mut self,
        recorder: &mut R,
        mut go_on: impl FnMut(u64) -> bool,
    ) -> (u64, Result<(), R::Error>) {
        for step in 0..self.params.steps {
            if let Err(d) = self.step(step, recorder) {
                return (step, Err(d));
            }
            if !go_on(step) {
                return (step + 1, Ok(()));
            }
        }
        (self.params.steps, Ok(()))
    }
}
