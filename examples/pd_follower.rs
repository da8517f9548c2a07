//! A follower of your own in Rust: a consensus PD law (with an integral) and a threshold trigger, run as one
//! follower's process of a `muv run` through the library's follower runner.
//!
//! ```sh
//! cargo build --release --example pd_follower
//! muv run topology/helix.toml --follower-cmd 2=target/release/examples/pd_follower
//! ```

use muv::error::Error;
use muv::paper::math::Vector6;
use muv::runtime::controller::{Command, Controller, Decision, Input};

/// Formation error gain, N per m (N·m per rad).
const KP: f64 = 300.0;
/// Gain of the formation error's integral, N per m·s: what holds against the disturbance's
/// steady part.
const KI: f64 = 60.0;
/// Formation-rate error gain, N per m/s (N·m per rad/s).
const KD: f64 = 300.0;
/// Send when the wrench moved this far from the one held, N.
const THRESHOLD: f64 = 5.0;

struct PdFollower {
    // T = E⁺τ of the vehicle's thrusters (paper eq. 45) and its net weight (N, down).
    allocation: muv::paper::allocation::Allocation,
    net_weight: f64,
    dt: f64,
    integral: Vector6,
    held: Option<Vector6>,
}

impl Controller for PdFollower {
    fn step(&mut self, input: &Input<'_>) -> Result<Decision, Error> {
        let (mut e, mut de, mut h) = (Vector6::zeros(), Vector6::zeros(), 0.0);
        for (edge, j) in input.edges.iter().zip(input.neighbours).filter(|(_, j)| j.alive) {
            e += input.eta - j.eta - edge.offset;
            de += input.eta_dot - j.eta_dot;
            h += 1.0;
        }
        if h == 0.0 {
            return Ok(Decision::hold());
        }
        self.integral += e / h * self.dt;
        let wrench = -(e * KP + de * KD) / h - self.integral * KI;
        let (phi, theta, psi) = (input.eta[3], input.eta[4], input.eta[5]);
        let r = nalgebra::Rotation3::from_euler_angles(phi, theta, psi);
        let force = nalgebra::Vector3::new(wrench[0], wrench[1], wrench[2] - self.net_weight);
        let body = r.inverse() * force;
        let tau = Vector6::new(body[0], body[1], body[2], wrench[3], wrench[4], wrench[5]);
        if self.held.is_some_and(|held| (tau - held).norm() < THRESHOLD) {
            return Ok(Decision::hold());
        }
        self.held = Some(tau);
        let thrust = self.allocation.allocate(&tau);
        Ok(Decision::send(Command { tau: tau.into(), thrust: thrust.into() }))
    }
}

fn main() -> std::process::ExitCode {
    let setup = || -> Result<PdFollower, Error> {
        let cfg = muv::runtime::follower::FollowerConfig::from_env()?;
        let scenario = muv::runtime::load_run_scenario(&cfg.dir)?;
        let params = scenario.control_params(cfg.controller);
        Ok(PdFollower {
            allocation: params.allocation.clone(),
            net_weight: scenario.vehicle.weight - scenario.vehicle.buoyancy,
            dt: scenario.dt(),
            integral: Vector6::zeros(),
            held: None,
        })
    };
    match setup().and_then(muv::runtime::controller::run) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pd_follower: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
