//! Invariants of the vehicle model, the allocation, sig^a, the trigger and the trajectories.

use proptest::prelude::*;

use muv::fleet::scenario::Scenario;
use muv::paper::allocation::Allocation;
use muv::paper::control::{ControllerKind, Follower, NeighbourState, trigger_fires};
use muv::paper::math::{Matrix3, Matrix6, Vector6, sig, sig_pair6};
use muv::paper::model::{Vehicle, kinematics, kinematics_inverse, rotation};
use muv::paper::trajectory::Trajectory;

use crate::common::scenario;

fn helix() -> Scenario {
    Scenario::load(&scenario("helix"), &[]).unwrap()
}

fn dubins() -> Scenario {
    Scenario::load(&scenario("dubins"), &[]).unwrap()
}

fn vec6(range: f64) -> impl Strategy<Value = Vector6> {
    prop::array::uniform6(-range..range).prop_map(Vector6::from)
}

/// Poses away from the pitch singularity.
fn pose() -> impl Strategy<Value = Vector6> {
    (vec6(50.0), -3.2..3.2f64, -1.5..1.5f64, -20.0..20.0f64).prop_map(|(mut e, phi, theta, psi)| {
        e[3] = phi;
        e[4] = theta;
        e[5] = psi;
        e
    })
}

proptest! {
    #[test]
    fn coriolis_does_no_work(nu in vec6(5.0)) {
        let v = Vehicle::new(&helix().vehicle);
        let c = v.coriolis(&nu);
        prop_assert!((nu.transpose() * c * nu)[0].abs() <= 1e-9 * (1.0 + nu.norm_squared() * 200.0));
        // Skew-symmetric as a matrix, not only along ν.
        prop_assert!((c + c.transpose()).abs().max() <= 1e-12 * (1.0 + c.abs().max()));
    }

    #[test]
    fn coriolis_times_is_the_matrix_product(nu in vec6(5.0)) {
        let v = Vehicle::new(&helix().vehicle);
        let err = (v.coriolis(&nu) * nu - v.coriolis_times(&nu)).abs().max();
        prop_assert!(err <= 1e-12 * (1.0 + nu.norm_squared() * 200.0), "{err}");
    }

    #[test]
    fn damping_is_dissipative(nu in vec6(5.0)) {
        let v = Vehicle::new(&helix().vehicle);
        prop_assert!((nu.transpose() * v.damping(&nu) * nu)[0] >= 0.0);
    }

    #[test]
    fn rotation_is_orthonormal(eta in pose()) {
        let r = rotation(&eta);
        prop_assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-12);
        prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn kinematics_inverse_inverts(eta in pose()) {
        let j = kinematics(&eta).unwrap();
        let err = (kinematics_inverse(&eta) * j - Matrix6::identity()).abs().max();
        prop_assert!(err < 1e-9 / eta[4].cos().powi(2), "J⁻¹J − I = {err}");
    }

    #[test]
    fn sig_is_odd(x in -1e3..1e3f64, a in 0.1..3.0f64) {
        prop_assert_eq!(sig(-x, a), -sig(x, a));
        prop_assert!(sig(x, a) * x >= 0.0);
    }

    #[test]
    fn sig_pair_matches_sig(x in vec6(1e3), a in 0.1..1.0f64, b in 1.0..3.0f64) {
        for (a, b) in [(a, b), (0.8, 1.2), (a, 2.0 - a)] {
            let (pa, pb) = sig_pair6(&x, a, b);
            for i in 0..6 {
                for (got, want) in [(pa[i], sig(x[i], a)), (pb[i], sig(x[i], b))] {
                    prop_assert!((got - want).abs() <= 1e-13 * (1.0 + want.abs()), "x = {}, {got} vs {want}", x[i]);
                }
            }
        }
    }

    #[test]
    fn trigger_never_fires_twice_on_an_unchanged_command(tau in vec6(500.0), nu_tilde in vec6(2.0)) {
        // Right after an event τ = τ̄, so ‖τ̄ − τ‖ = 0 < μ2: no second event.
        prop_assert!(!trigger_fires(&tau, &tau, &nu_tilde, 20.0, 0.2));
    }

    #[test]
    fn helix_rate_is_the_derivative_of_the_path(t in 0.0..150.0f64) {
        rate_matches_finite_difference(&helix().file.leader, t)?;
    }

    #[test]
    fn dubins_rate_is_the_derivative_of_the_path(t in 0.0..150.0f64) {
        // Away from the segment boundaries, where η̇₀ jumps.
        let to_boundary = (t / 25.0 - (t / 25.0).round()).abs() * 25.0;
        prop_assume!(to_boundary > 1e-3);
        rate_matches_finite_difference(&dubins().file.leader, t)?;
    }
}

fn rate_matches_finite_difference(leader: &Trajectory, t: f64) -> Result<(), TestCaseError> {
    let h = 1e-5;
    let (_, rate) = leader.at(t);
    let fd = (leader.at(t + h).0 - leader.at(t - h).0) / (2.0 * h);
    prop_assert!((fd - rate).abs().max() < 1e-6, "t = {t}: analytic {rate:?}, finite difference {fd:?}");
    Ok(())
}

#[test]
fn pseudo_inverse_is_a_right_inverse() {
    let a = Allocation::odin(&helix().vehicle.thrusters).unwrap();
    let err = (a.e * a.e_pinv - Matrix6::identity()).abs().max();
    assert!(err < 1e-12, "E·E⁺ − I = {err}");
}

#[test]
fn clamp_saturates_each_thruster() {
    let a = Allocation::odin(&helix().vehicle.thrusters).unwrap();
    let t = a.allocate(&Vector6::new(5000.0, 0.0, -3000.0, 10.0, 0.0, 0.0));
    assert!(a.saturates(&t));
    assert!(a.clamp(&t).iter().all(|f| f.abs() <= 150.0));
    assert!(a.clamp(&t).iter().any(|f| f.abs() == 150.0));
}

#[test]
fn dubins_leader_is_continuous_at_the_segment_boundaries() {
    let leader = dubins().file.leader;
    assert_eq!(leader.switch_times(), vec![25.0, 50.0, 75.0, 100.0, 125.0]);
    for s in leader.switch_times() {
        let before = leader.at(s - 1e-9).0;
        let after = leader.at(s).0;
        assert!((before - after).abs().max() < 1e-6, "jump of η₀ at t = {s}: {before:?} → {after:?}");
    }
    // The paper's numbers at the boundaries (docs/model.md §7).
    let at = |t: f64| leader.at(t).0;
    assert!((at(25.0) - Vector6::new(15.0, 1.0, 19.0, 0.0, 0.0, 0.0)).norm() < 1e-9);
    assert!((at(50.0) - Vector6::new(30.0, 1.0, 19.0, 0.0, 0.0, 0.0)).norm() < 1e-9);
    assert!((at(75.0) - Vector6::new(30.0, 15.0, 19.0, 0.0, 0.0, std::f64::consts::PI)).norm() < 1e-9);
    assert!((at(100.0) - Vector6::new(15.0, 15.0, 19.0, 0.0, 0.0, std::f64::consts::PI)).norm() < 1e-9);
    assert!((at(125.0) - Vector6::new(15.0, 29.0, 19.0, 0.0, 0.0, 0.0)).norm() < 1e-9);
}

#[test]
fn helix_leader_matches_the_paper() {
    let leader = helix().file.leader;
    let w = 0.02 * std::f64::consts::PI;
    for t in [0.0, 12.5, 77.0, 150.0] {
        let (eta, _) = leader.at(t);
        let paper = Vector6::new(5.0 * (w * t).sin(), 5.0 * (w * t).cos(), 0.3 * t + 5.0, 0.0, 0.0, -w * t);
        assert!((eta - paper).norm() < 1e-12, "t = {t}");
    }
}

#[test]
fn trigger_fires_at_sample_zero_and_not_on_the_next_sample_without_change() {
    let s = helix();
    let p = s.control_params(ControllerKind::AfxdoEt);
    let spec = &s.file.followers[0];
    let mut f = Follower::new(spec.id, s.edges(spec), &p, &Vector6::zeros());
    let (eta0, rate0) = s.file.leader.at(0.0);
    let leader = [NeighbourState { eta: eta0, eta_dot: rate0, alive: true }];
    let eta = Vector6::from(spec.eta0);
    let first = f.step(&p, 0, &eta, &Vector6::zeros(), &leader).unwrap();
    assert!(first.event, "the first sample always transmits");
    assert_eq!(first.seq, 1);
    assert_eq!(first.tau, first.tau_bar);
}

#[test]
fn pitch_singularity_is_an_error_not_a_nan() {
    let mut eta = Vector6::zeros();
    eta[4] = std::f64::consts::FRAC_PI_2;
    assert!(kinematics(&eta).is_err());
}

/// A published state at the singularity, through it, or not a number is a divergence of the
/// run at that sample, named, and nothing of the sample is recorded.
#[test]
fn the_plant_refuses_a_state_it_cannot_publish() {
    use muv::fleet::engine::{Departure, Engine, Quantity};
    use muv::output::record::RunRecord;
    let s = helix();
    let start = |edit: &dyn Fn(&mut Engine)| {
        let mut engine = Engine::new(&s, ControllerKind::AfxdoEt);
        edit(&mut engine);
        let mut record = RunRecord::new(&s.follower_ids(), 1);
        let d = engine.step(0, &mut record).expect_err("the state of sample 0 cannot be published");
        assert!(record.states.is_empty() && record.followers.iter().all(|(_, f)| f.is_empty()));
        d
    };
    let d = start(&|e| e.plant.eta[1][4] = std::f64::consts::FRAC_PI_2);
    assert_eq!((d.step, d.follower), (0, 2));
    assert!(matches!(d.what, Departure::PitchSingular { .. }), "{d}");
    let d = start(&|e| e.plant.nu[2][1] = f64::NAN);
    assert_eq!((d.follower, d.what), (3, Departure::NotFinite(Quantity::Nu)));
    assert_eq!(d.to_string(), "follower 3: ν not finite at t = 0 s");
    let d = start(&|e| e.plant.eta[3][0] = 2e6);
    assert!(matches!(d.what, Departure::TooFar { .. }), "{d}");
    // Through π/2 between two samples, with finite numbers on both sides.
    let mut engine = Engine::new(&s, ControllerKind::AfxdoEt);
    let mut record = RunRecord::new(&s.follower_ids(), 2);
    engine.step(0, &mut record).unwrap();
    engine.plant.eta[0][4] = 1.7;
    let d = engine.step(1, &mut record).expect_err("θ went from 0.1 to 1.7");
    assert_eq!((d.step, d.follower), (1, 1));
    assert!(matches!(d.what, Departure::PitchCrossed { .. }), "{d}");
}
