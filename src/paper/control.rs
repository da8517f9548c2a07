//! The follower's controllers: the paper's distributed event-triggered fixed-time backstepping
//! law with its nonlinear filter (eq. 25–32) and the NDO-DSC baseline (docs/model.md §8).
//!
//! A [`Follower`] is everything one follower's process runs per sample: observer, virtual
//! control, filter, control law, trigger and allocation, in the order of docs/model.md §5. The
//! single-process engine and the multi-process follower call the same [`Follower::step`].

use serde::{Deserialize, Serialize};

use crate::allocation::Allocation;
use crate::math::{Gain, Vector6, sig_pair6};
use crate::model::{Attitude, ModelError, Vehicle, kinematics, kinematics_inverse_of};
use crate::observer::{Afxdo, AfxdoParams, Ndo};

/// Which law a follower runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The paper's AFxDO + fixed-time backstepping, event-triggered (eq. 32).
    #[default]
    AfxdoEt,
    /// The same law, time-triggered: a transmission every sample (the paper's Fig. 10b).
    AfxdoTt,
    /// The baseline NDO + dynamic surface control, time-triggered.
    NdoDsc,
}

impl ControllerKind {
    /// Every law, in the order of the help text.
    pub const ALL: [ControllerKind; 3] = [ControllerKind::AfxdoEt, ControllerKind::AfxdoTt, ControllerKind::NdoDsc];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::AfxdoEt => "afxdo-et",
            ControllerKind::AfxdoTt => "afxdo-tt",
            ControllerKind::NdoDsc => "ndo-dsc",
        }
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        ControllerKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown controller `{s}`: expected afxdo-et, afxdo-tt or ndo-dsc"))
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Gains of the fixed-time formation controller, the `[controller]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerParams {
    /// α1 ∈ (0.5, 1): exponent 2α1 − 1 of the finite-time terms, dimensionless.
    pub alpha1: f64,
    /// β1 > 1: exponent 2β1 − 1 of the far-field terms, dimensionless.
    pub beta1: f64,
    /// K11 (diagonal), gain of sig^(2α1−1)(η̃) in the virtual control (27), 1/s.
    pub k11: Gain,
    /// K21 (diagonal), gain of sig^(2β1−1)(η̃) in (27), 1/s.
    pub k21: Gain,
    /// K12 (diagonal), gain of sig^(2α1−1)(ν̃) in the control law (31), N·s/m.
    pub k12: Gain,
    /// K22 (diagonal), gain of sig^(2β1−1)(ν̃) in (31), N·s/m.
    pub k22: Gain,
    /// κ > 0, time constant of the nonlinear filter (28), s.
    pub kappa: f64,
    /// μ1 > 0, relative threshold of the trigger (32) on ‖ν̃‖, N·s/m.
    pub mu1: f64,
    /// μ2 > 0, absolute threshold of the trigger (32) and gain of tanh(ν̃/ϱ) in (31), N.
    pub mu2: f64,
    /// ϱ > 0, width of tanh(ν̃/ϱ) in (31), m/s.
    pub rho: f64,
    /// Whether the attitude components (φ, θ, ψ) of each neighbour term η_i − η_j − Δη_ij of
    /// (25) are wrapped to (−π, π], so that an error of a full turn is no error (default false,
    /// the paper: a follower restarted after a spin turns back through every lost turn).
    #[serde(default, skip_serializing_if = "is_false")]
    pub wrap_angles: bool,
    /// Whether the follower re-allocates around a failed thruster once it is told of it
    /// (default false, the paper: E⁺ of all eight thrusters, whatever they do).
    #[serde(default, skip_serializing_if = "is_false")]
    pub fault_aware: bool,
    /// Time from a thruster fault to the follower's knowledge of it (its diagnosis), s
    /// (default 0: told at the fault's sample); only with `fault_aware`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub diagnosis_delay_s: f64,
}

/// The optional fields are written back only when set: a resolved scenario of a run without
/// them stays byte for byte what it was before they existed.
fn is_false(b: &bool) -> bool {
    !*b
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// An angle wrapped to (−π, π], rad: x − 2π·⌈(x − π)/2π⌉.
#[inline]
pub fn wrap_angle(x: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    x - TAU * ((x - PI) / TAU).ceil()
}

/// Gains of the NDO-DSC baseline, the `[ndo_dsc]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NdoDscParams {
    /// K0 (diagonal), observer gain, 1/s.
    pub k0: Gain,
    /// K1 (diagonal), gain of η̃ in the virtual control α, 1/s.
    pub k1: Gain,
    /// K2 (diagonal), gain of ν − χ_d in τ, N·s/m.
    pub k2: Gain,
    /// T_f > 0, time constant of the first-order surface filter, s.
    pub tf: f64,
}

/// Everything a follower needs besides its own state: the vehicle, the thrusters, the gains
/// of every law and the sample period.
#[derive(Debug, Clone)]
pub struct ControlParams {
    /// The vehicle model (the same for every follower).
    pub vehicle: Vehicle,
    /// E, E⁺ and the saturation.
    pub allocation: Allocation,
    /// Which law runs.
    pub kind: ControllerKind,
    /// AFxDO gains.
    pub observer: AfxdoParams,
    /// Fixed-time controller gains.
    pub controller: ControllerParams,
    /// Baseline gains.
    pub ndo_dsc: NdoDscParams,
    /// Sample period dt, s.
    pub dt: f64,
}

/// One edge j → i of the graph, as follower i sees it: a_ij = 1 and the desired offset Δη_ij.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The neighbour j (0 is the leader).
    pub neighbour: u32,
    /// Δη_ij: where i should be relative to j, [m m m rad rad rad] (NED).
    pub offset: Vector6,
}

/// What follower i reads of a neighbour j at t_k: η_j and η̇_j = J(η_j) ν_j.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourState {
    /// η_j, NED.
    pub eta: Vector6,
    /// η̇_j, NED (the leader's is the analytic derivative of its path).
    pub eta_dot: Vector6,
    /// Whether j's process is alive; a dead neighbour is dropped from the sums (h_i counts
    /// live neighbours).
    pub alive: bool,
}

/// The consensus terms of (25) and (27) for one follower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Consensus {
    /// η̃_i = Σ_j a_ij (η_i − η_j − Δη_ij).
    pub eta_tilde: Vector6,
    /// Σ_j a_ij η̇_j.
    pub rate_sum: Vector6,
    /// h_i = Σ_j a_ij over live neighbours.
    pub h: f64,
}

/// η̃_i, Σ a_ij η̇_j and h_i over the live neighbours; `neighbours[m]` belongs to `edges[m]`.
/// `None` when no neighbour is alive. With `wrap`, the attitude components of each term
/// η_i − η_j − Δη_ij are wrapped to (−π, π] ([`wrap_angle`], `controller.wrap_angles`).
#[doc(alias = "eq25")]
pub fn consensus(eta: &Vector6, edges: &[Edge], neighbours: &[NeighbourState], wrap: bool) -> Option<Consensus> {
    let mut c = Consensus { eta_tilde: Vector6::zeros(), rate_sum: Vector6::zeros(), h: 0.0 };
    for (edge, j) in edges.iter().zip(neighbours).filter(|(_, j)| j.alive) {
        let mut term = eta - j.eta - edge.offset;
        if wrap {
            for a in 3..6 {
                term[a] = wrap_angle(term[a]);
            }
        }
        c.eta_tilde += term;
        c.rate_sum += j.eta_dot;
        c.h += 1.0;
    }
    (c.h > 0.0).then_some(c)
}

/// The event trigger (32): a new event when ‖τ̄ − τ‖ ≥ μ1 ‖ν̃‖ + μ2.
#[inline]
#[doc(alias = "eq32")]
pub fn trigger_fires(tau_bar: &Vector6, tau: &Vector6, nu_tilde: &Vector6, mu1: f64, mu2: f64) -> bool {
    (tau_bar - tau).norm() >= mu1 * nu_tilde.norm() + mu2
}

/// χ_c of (27): (1/h) J⁻¹(η) [Σ η̇_j − K11 sig^(2α1−1)(η̃) − K21 sig^(2β1−1)(η̃)].
#[doc(alias = "eq27")]
pub fn virtual_control(p: &ControllerParams, attitude: &Attitude, c: &Consensus) -> Vector6 {
    let a = 2.0 * p.alpha1 - 1.0;
    let b = 2.0 * p.beta1 - 1.0;
    let (sa, sb) = sig_pair6(&c.eta_tilde, a, b);
    let inner = c.rate_sum - p.k11.apply(&sa) - p.k21.apply(&sb);
    kinematics_inverse_of(attitude) * inner / c.h
}

/// χ̇_d of the nonlinear filter (28): κ χ̇_d = −sig^(2α1−1)(χ_d − χ_c) − sig^(2β1−1)(χ_d − χ_c).
#[doc(alias = "eq28")]
pub fn filter_rate(p: &ControllerParams, chi_d: &Vector6, chi_c: &Vector6) -> Vector6 {
    let d = chi_d - chi_c;
    let (sa, sb) = sig_pair6(&d, 2.0 * p.alpha1 - 1.0, 2.0 * p.beta1 - 1.0);
    -(sa + sb) / p.kappa
}

/// τ̄ of (31): n(η,ν) − f̂ + M χ̇_d − K12 sig^(2α1−1)(ν̃) − K22 sig^(2β1−1)(ν̃)
/// − μ2 tanh(ν̃/ϱ) − ½ ν̃ ‖ν̃‖², with n = C(ν)ν + D(ν)ν + g(η).
#[doc(alias = "eq29", alias = "eq30", alias = "eq31")]
pub fn control_law(
    p: &ControllerParams,
    vehicle: &Vehicle,
    n: &Vector6,
    f_hat: &Vector6,
    chi_d_dot: &Vector6,
    nu_tilde: &Vector6,
) -> Vector6 {
    let a = 2.0 * p.alpha1 - 1.0;
    let b = 2.0 * p.beta1 - 1.0;
    let (sa, sb) = sig_pair6(nu_tilde, a, b);
    n - f_hat + vehicle.mass_matrix * chi_d_dot
        - p.k12.apply(&sa)
        - p.k22.apply(&sb)
        - nu_tilde.map(|x| (x / p.rho).tanh()) * p.mu2
        - nu_tilde * (0.5 * nu_tilde.norm_squared())
}

/// What a follower computed at one sample: a row of `follower-<i>.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FollowerSample {
    /// Sample index k (t = k·dt).
    pub step: u64,
    /// η̃_i (25), [m m m rad rad rad].
    pub eta_tilde: [f64; 6],
    /// ν̃_i = ν_i − χ_d (29), [m/s … rad/s].
    pub nu_tilde: [f64; 6],
    /// f̂, the disturbance estimate, body frame, [N … N·m].
    pub f_hat: [f64; 6],
    /// γ̂, the AFxDO's adaptive gain, N (0 for NDO-DSC).
    pub gamma_hat: f64,
    /// χ_c, the virtual control (27) or α of the baseline, [m/s … rad/s].
    pub chi_c: [f64; 6],
    /// τ̄, the continuous control law (31) (the baseline's τ), body frame, [N … N·m].
    pub tau_bar: [f64; 6],
    /// τ, the command held since the last event, body frame, [N … N·m].
    pub tau: [f64; 6],
    /// T = E⁺τ, the eight thruster commands before saturation, N.
    pub thrust: [f64; 8],
    /// Whether this sample was an event (τ ← τ̄ and a transmission).
    pub event: bool,
    /// Number of events so far, this one included (the command's sequence number).
    pub seq: u64,
}

/// The law-specific state of a follower.
#[derive(Debug, Clone, PartialEq)]
enum Law {
    Afxdo(Afxdo),
    NdoDsc(Ndo),
}

/// One follower: its edges, its observer and filter states and its held command.
#[derive(Debug, Clone, PartialEq)]
pub struct Follower {
    /// Vehicle id (1…n).
    pub id: u32,
    /// The edges into this follower, in the order of the scenario file.
    pub edges: Vec<Edge>,
    law: Law,
    /// χ_d, the filter state; `None` until the first sample sets it to χ_c.
    chi_d: Option<Vector6>,
    /// τ held since the last event; `None` before the first sample.
    tau: Option<Vector6>,
    /// Events so far.
    seq: u64,
    /// Where to hold position once no neighbour is alive.
    hold: Option<Vector6>,
    /// The fault-aware allocation, once told of failed thrusters (`controller.fault_aware`).
    reallocation: Option<Reallocation>,
}

/// A fault-aware follower's allocation: what it knows its thrusters give, per unit of command.
#[derive(Debug, Clone, PartialEq)]
pub struct Reallocation {
    /// Each thruster's share of its command (1 working, 0 failed, X for a scale fault).
    pub weights: [f64; 8],
    /// (E·diag(w))⁺.
    pub pinv: crate::math::Matrix8x6,
    /// Whether the working thrusters span the six degrees of freedom; if not, `pinv` is the
    /// least-squares allocation.
    pub spans: bool,
}

impl Follower {
    /// A follower whose observer starts from the velocity `nu0` (its current one, at a start or
    /// a restart) and whose filter starts from the first virtual control.
    pub fn new(id: u32, edges: Vec<Edge>, p: &ControlParams, nu0: &Vector6) -> Self {
        let law = match p.kind {
            ControllerKind::AfxdoEt | ControllerKind::AfxdoTt => Law::Afxdo(Afxdo::new(&p.vehicle, nu0)),
            ControllerKind::NdoDsc => Law::NdoDsc(Ndo::new(&p.ndo_dsc.k0, &p.vehicle, nu0)),
        };
        Follower { id, edges, law, chi_d: None, tau: None, seq: 0, hold: None, reallocation: None }
    }

    /// Tells the follower what its thrusters give per unit of command (a diagnosis; `None`:
    /// all work again): it allocates with the pseudo-inverse of E without the failed ones.
    pub fn diagnose(&mut self, p: &ControlParams, weights: Option<[f64; 8]>) {
        self.reallocation = weights.map(|w| {
            let (pinv, spans) = p.allocation.weighted(&w.into());
            Reallocation { weights: w, pinv, spans }
        });
    }

    /// What the follower has been told of its thrusters ([`Follower::diagnose`]).
    pub fn reallocation(&self) -> Option<&Reallocation> {
        self.reallocation.as_ref()
    }

    /// Events so far (the sequence number of the last command).
    pub fn events(&self) -> u64 {
        self.seq
    }

    /// Goes on after samples it did not run (its process was stopped or starved while the
    /// plant flew on in real time): `nu_before` is the velocity of the last sample it ran,
    /// `nu_now` that of the sample it runs next.
    ///
    /// Stepping on as if one sample had passed winds the observer up: ξ was integrated for one
    /// dt, so the whole momentum change of the gap, M(ν_now − ν_before), appears as the
    /// observer's error e = Mν − ξ, and γ̂̇ = λ0‖e‖ − … takes γ̂ from ~12 to hundreds, which no
    /// later sample undoes (docs/runtime.md §4). Instead the change that nobody observed is
    /// taken out of the observer (ξ += M Δν for the AFxDO, z −= K0 M Δν for the NDO), so its
    /// estimate f̂ and γ̂ go on from where they were — the disturbance did not change because a
    /// process stopped — and the filter restarts at the current virtual control (χ_d = χ_c, as
    /// at a start), since its state lags a χ_c that moved during the gap. The held command, the
    /// sequence numbers and a held position are kept: the physics applied that command all along.
    pub fn resume(&mut self, p: &ControlParams, nu_before: &Vector6, nu_now: &Vector6) {
        let unobserved = p.vehicle.mass_matrix * (nu_now - nu_before);
        match &mut self.law {
            Law::Afxdo(observer) => observer.xi += unobserved,
            Law::NdoDsc(observer) => observer.z -= p.ndo_dsc.k0.apply(&unobserved),
        }
        self.chi_d = None;
    }

    /// One sample k of docs/model.md §5: reads its own (η, ν) and its neighbours' states at t_k
    /// (`neighbours[m]` for `edges[m]`), updates observer and filter, and returns what it
    /// computed; `sample.event` says whether the command changed and must be sent.
    pub fn step(
        &mut self,
        p: &ControlParams,
        step: u64,
        eta: &Vector6,
        nu: &Vector6,
        neighbours: &[NeighbourState],
    ) -> Result<FollowerSample, ModelError> {
        // One evaluation of the attitude's sines and cosines serves n(η, ν) and J⁻¹(η).
        self.step_with(p, step, eta, &Attitude::of(eta), nu, neighbours)
    }

    /// [`Follower::step`] with the attitude of `eta` already evaluated (the one-process engine
    /// shares the physics side's): the same numbers, bit for bit.
    pub fn step_with(
        &mut self,
        p: &ControlParams,
        step: u64,
        eta: &Vector6,
        attitude: &Attitude,
        nu: &Vector6,
        neighbours: &[NeighbourState],
    ) -> Result<FollowerSample, ModelError> {
        let vehicle = &p.vehicle;
        let attitude = *attitude;
        let n = vehicle.n_of(&attitude, nu);
        // With no live neighbour left, the follower holds the position it had at that moment.
        let c = match consensus(eta, &self.edges, neighbours, p.controller.wrap_angles) {
            Some(c) => {
                self.hold = None;
                c
            }
            None => {
                let target = *self.hold.get_or_insert(*eta);
                Consensus { eta_tilde: eta - target, rate_sum: Vector6::zeros(), h: 1.0 }
            }
        };
        // Steps 2–4 of docs/model.md §5: estimate, virtual control, filter, law, trigger.
        let (est, chi_c, chi_d, chi_d_dot, tau_bar, event) = match &self.law {
            Law::Afxdo(observer) => {
                let est = observer.estimate(&p.observer, vehicle, nu);
                let chi_c = virtual_control(&p.controller, &attitude, &c);
                let chi_d = *self.chi_d.get_or_insert(chi_c);
                let chi_d_dot = filter_rate(&p.controller, &chi_d, &chi_c);
                let tau_bar = control_law(&p.controller, vehicle, &n, &est.f_hat, &chi_d_dot, &(nu - chi_d));
                let event = match (self.tau, p.kind) {
                    (Some(tau), ControllerKind::AfxdoEt) => {
                        trigger_fires(&tau_bar, &tau, &(nu - chi_d), p.controller.mu1, p.controller.mu2)
                    }
                    _ => true,
                };
                (est, chi_c, chi_d, chi_d_dot, tau_bar, event)
            }
            Law::NdoDsc(observer) => {
                let g = &p.ndo_dsc;
                let est = observer.estimate(&g.k0, vehicle, nu);
                let alpha = kinematics_inverse_of(&attitude) * (c.rate_sum - g.k1.apply(&c.eta_tilde)) / c.h;
                let chi_d = *self.chi_d.get_or_insert(alpha);
                let chi_d_dot = (alpha - chi_d) / g.tf;
                let tau = vehicle.mass_matrix * chi_d_dot + n
                    - est.f_hat
                    - kinematics(eta)?.transpose() * c.eta_tilde * c.h
                    - g.k2.apply(&(nu - chi_d));
                (est, alpha, chi_d, chi_d_dot, tau, true)
            }
        };
        let nu_tilde = nu - chi_d;
        if event {
            self.tau = Some(tau_bar);
            self.seq += 1;
        }
        let tau = self.tau.unwrap_or(tau_bar);
        // Step 5: what the follower believes its thrusters produce.
        let (thrust, applied) = match &self.reallocation {
            None => {
                let thrust = p.allocation.allocate(&tau);
                (thrust, p.allocation.applied(&thrust))
            }
            Some(r) => {
                let thrust = r.pinv * tau;
                let given = p.allocation.clamp(&thrust).component_mul(&crate::math::Vector8::from(r.weights));
                (thrust, p.allocation.e * given)
            }
        };
        // Step 6: Euler updates with the values of this sample.
        let gamma_hat = match &mut self.law {
            Law::Afxdo(observer) => {
                let gamma_hat = observer.gamma_hat;
                observer.advance(&p.observer, &n, &applied, &est, p.dt);
                gamma_hat
            }
            Law::NdoDsc(observer) => {
                observer.advance(&p.ndo_dsc.k0, vehicle, nu, &n, &applied, p.dt);
                0.0
            }
        };
        self.chi_d = Some(chi_d + chi_d_dot * p.dt);
        Ok(FollowerSample {
            step,
            eta_tilde: c.eta_tilde.into(),
            nu_tilde: nu_tilde.into(),
            f_hat: est.f_hat.into(),
            gamma_hat,
            chi_c: chi_c.into(),
            tau_bar: tau_bar.into(),
            tau: tau.into(),
            thrust: thrust.into(),
            event,
            seq: self.seq,
        })
    }
}
