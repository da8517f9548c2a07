//! The fixed-time bounds of Theorems 1 and 2 (src/fleet/bounds/) on the paper's scenarios: finite,
//! positive where the proofs close, checked against hand calculations, monotone in ω.

use muv::fleet::bounds::{
    FixedTimeBounds, ProofConstants, fixed_time_bounds, fixed_time_bounds_with, jacobian_norm, lemma2_settling_time,
    proof_constants_from_record, tau_bar_rate_bound,
};
use muv::fleet::engine::Engine;
use muv::fleet::scenario::Scenario;
use muv::output::record::RunRecord;
use muv::output::report::{SETTLING_THRESHOLD, formation_error};
use muv::paper::control::{ControllerKind, FollowerSample};

use crate::common::scenario;

fn load(name: &str) -> Scenario {
    Scenario::load(&scenario(name), &[]).unwrap()
}

fn run(scenario: &Scenario, steps: u64) -> RunRecord {
    let mut engine = Engine::new(scenario, ControllerKind::AfxdoEt);
    let mut record = RunRecord::new(&scenario.follower_ids(), steps);
    for k in 0..steps {
        engine.step(k, &mut record).unwrap();
    }
    record
}

fn finite_positive(what: &str, x: f64) {
    assert!(x.is_finite() && x > 0.0, "{what} = {x}: expected a finite positive number");
}

fn close(what: &str, mine: f64, hand: f64, rel: f64) {
    assert!((mine - hand).abs() <= rel * hand.abs(), "{what}: computed {mine}, by hand {hand}");
}

/// Every number of the paper's scenarios is finite, and positive wherever the proof closes.
fn check_paper_numbers(b: &FixedTimeBounds) {
    let s = &b.scenario;
    let (t1, t2, ie) = (&b.theorem1, &b.theorem2, &b.inter_event);
    for (what, x) in [
        ("theorem1.gamma", t1.gamma.value),
        ("theorem1.disturbance_rate_bound", t1.disturbance_rate_bound),
        ("theorem1.a0", t1.a0),
        ("theorem1.b0", t1.b0),
        ("theorem1.omega0", t1.omega0),
        ("theorem1.t_max_s", t1.t_max_s.unwrap()),
        ("theorem1.t_max_omega_s", t1.t_max_omega_s.unwrap()),
        ("theorem1.residual_v0", t1.residual_v0.unwrap()),
        ("theorem1.residual_error", t1.residual_error.unwrap()),
        ("theorem1.delta_a_priori", t1.delta_a_priori.unwrap()),
        ("theorem2.j_bar", t2.j_bar.value),
        ("gains.mass_max_eigenvalue", b.gains.mass_max_eigenvalue),
        ("theorem2.omega1_known_part", t2.omega1_known_part),
        ("inter_event.epsilon", ie.epsilon.value.unwrap()),
        ("inter_event.t_star_s", ie.t_star_s.unwrap()),
        ("inter_event.sample_period_s", ie.sample_period_s),
    ] {
        finite_positive(&format!("{s}: {what}"), x);
    }
    let g = &b.gains;
    [g.k10, g.k20, g.k11, g.k21, g.k12, g.k22].iter().for_each(|g| finite_positive(&format!("{s}: gain minimum"), *g));
    assert_eq!((t1.p, t1.q, t2.p, t2.q), (0.9, 1.1, 0.9, 1.1));
    assert!(t2.j_bar.value >= 1.0, "‖J‖ ≥ 1 always (R is orthogonal)");
    assert!(!b.notes().is_empty());
    for c in &t2.followers {
        let rest = [c.a1_bar, c.a1, c.b1_bar, c.b1, c.b1_tight];
        let all = c.a1_bar_terms.iter().chain(&c.b1_bar_terms).chain(&rest);
        assert!(all.clone().all(|x| x.is_finite()), "{s}: follower {} has a non-finite constant", c.follower);
        if c.in_degree == 1.0 {
            // One neighbour: σmin(K11) − J̄ = 1.5 − J̄ > 0 for the attitudes of the paper's
            // scenarios, so Theorem 2 closes and every constant is positive.
            assert!(c.conditions_hold, "{s}: follower {}", c.follower);
            all.for_each(|x| finite_positive(&format!("{s}: follower {} constant", c.follower), *x));
            finite_positive(&format!("{s}: F{} t_max_s", c.follower), c.t_max_s.unwrap());
            finite_positive(&format!("{s}: F{} t_max_omega_s", c.follower), c.t_max_omega_s.unwrap());
        } else {
            // Two neighbours: σmin(K11) − h_i J̄ = 1.5 − 2 J̄ ≤ 1.5 − 2 < 0 whatever the attitude
            // (J̄ ≥ 1), so the paper's Theorem 2 gives these followers no bound with its gains.
            assert_eq!(c.in_degree, 2.0);
            assert!(!c.conditions_hold && c.a1_bar < 0.0 && c.t_max_s.is_none(), "{s}: F{}", c.follower);
            assert!(c.a1_bar_terms[0] <= 1.5 - 2.0);
        }
    }
    // In both scenarios F2 and F4 have two neighbours.
    assert_eq!(t2.followers_without_bound, vec![2, 4], "{s}");
    assert!(t2.t_max_s.is_none() && b.t_max_total_s.is_none());
    assert!(t2.omega1.is_none(), "{s}: Ω1 needs ς, which is not estimated a priori");
    assert!(t2.a1 < 0.0 && t2.b1 < 0.0, "{s}: the fleet's A1, B1 are those of F2/F4");
}

#[test]
fn paper_scenarios_give_finite_positive_numbers() {
    for name in ["helix", "dubins"] {
        let b = fixed_time_bounds(&load(name), 0.5, Some(1000.0));
        check_paper_numbers(&b);
        // The JSON of report.json round-trips.
        let json = serde_json::to_string(&b).unwrap();
        let back: FixedTimeBounds = serde_json::from_str(&json).unwrap();
        assert_eq!(back.theorem1.a0, b.theorem1.a0);
    }
}

/// report.json is `muv-report/2`: its bounds nest by theorem, every constant the paper leaves
/// open carries its note, and the notes read in the order of the proofs.
#[test]
fn report_schema_2_nests_the_bounds_by_theorem() {
    assert_eq!(muv::output::report::SCHEMA, "muv-report/2");
    let b = fixed_time_bounds(&load("helix"), 0.5, Some(1000.0));
    let v = serde_json::to_value(&b).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    let top = ["scenario", "omega", "gains", "theorem1", "theorem2", "t_max_total_s", "t_max_total_omega_s"];
    assert_eq!(keys.len(), top.len() + 1, "{keys:?}");
    assert!(top.iter().chain(&["inter_event"]).all(|k| keys.contains(k)), "{keys:?}");
    for (pointer, number) in [
        ("/gains/k10", b.gains.k10),
        ("/gains/k22", b.gains.k22),
        ("/theorem1/a0", b.theorem1.a0),
        ("/theorem1/gamma/value", b.theorem1.gamma.value),
        ("/theorem1/t_max_omega_s", b.theorem1.t_max_omega_s.unwrap()),
        ("/theorem1/delta_a_priori", b.theorem1.delta_a_priori.unwrap()),
        ("/theorem2/j_bar/value", b.theorem2.j_bar.value),
        ("/theorem2/followers/0/t_max_s", b.theorem2.followers[0].t_max_s.unwrap()),
        ("/theorem2/delta/value", b.theorem2.delta.value.unwrap()),
        ("/theorem2/omega1_known_part", b.theorem2.omega1_known_part),
        ("/inter_event/epsilon/value", 1000.0),
        ("/inter_event/t_star_s", b.inter_event.t_star_s.unwrap()),
        ("/inter_event/sample_period_s", 0.01),
    ] {
        assert_eq!(v.pointer(pointer).and_then(|x| x.as_f64()), Some(number), "{pointer}");
    }
    assert!(v.pointer("/theorem2/varsigma/value").unwrap().is_null(), "ς is not estimated a priori");
    for noted in ["/gains/note", "/theorem1/gamma/note", "/theorem2/j_bar/note", "/theorem2/varsigma/note"] {
        assert!(v.pointer(noted).and_then(|x| x.as_str()).is_some_and(|n| !n.is_empty()), "{noted}");
    }
    let notes = b.notes();
    assert_eq!(notes.len(), 2 + b.theorem1.notes.len() + 1 + b.theorem2.notes.len() + 3);
    assert!(notes[0].starts_with("σmin/λ_min of a gain") && notes[1].starts_with("γ (Assumption A2"));
    assert!(notes.last().unwrap().starts_with("ε (‖dτ̄/dt‖ < ε, eq. 42) = 1000"), "{notes:?}");
}

#[test]
fn observer_t_max_matches_a_hand_calculation() {
    let b = fixed_time_bounds(&load("helix"), 1.0, None).theorem1;
    // Theorem 1, eq. 23, with α0 = 0.9, β0 = 1.1, K10 = K20 = 5·I6, λ0 = 35, λ1 = λ2 = 0.1:
    //   A0 = min{2^0.9 · 5, λ1} = min{1.866066 · 5 = 9.330330, 0.1} = 0.1
    close("A0", b.a0, 0.1, 1e-12);
    //   B0 = 2^(1−β0) · min{2 · 5 · 3^(1−β0), (2λ0)^(β0−1) λ2 (2β0−1)/β0}
    //      = 2^−0.1 · min{10 · 3^−0.1, 70^0.1 · 0.1 · 1.2/1.1}
    //      = 0.9330330 · min{10 · 0.8959585 = 8.959585, 1.5293603 · 0.1090909 = 0.1668393}
    //      = 0.9330330 · 0.1668393 = 0.1556666
    close("B0", b.b0, 0.1556666, 1e-6);
    //   T_max (Lemma 2, ω = 1) = 1/(A0 (1 − α0)) + 1/(B0 (β0 − 1))
    //      = 1/(0.1 · 0.1) + 1/(0.1556666 · 0.1) = 100 + 64.2399 = 164.2399 s
    close("T_max observer", b.t_max_s.unwrap(), 164.2399, 1e-6);
    close("lemma 2", lemma2_settling_time(0.1, 0.1556666, 0.9, 1.1, 1.0).unwrap(), 164.2399, 1e-6);
    // ω = 1 leaves no residual set.
    assert!(b.residual_v0.is_none() && b.delta_a_priori.is_none());
    //   Ω0 = λ1γ²/(2λ0) + λ2(2β0−1)γ^(2β0)/(2β0λ0) + λ1(1−α0)α0^(α0/(1−α0))
    //   with γ as computed: the last term is 0.1 · 0.1 · 0.9^9 = 0.01 · 0.3874205 = 0.003874205.
    let g = b.gamma.value;
    let hand = 0.1 * g * g / 70.0 + 0.1 * 1.2 * g.powf(2.2) / (2.2 * 35.0) + 0.003874205;
    close("Omega0", b.omega0, hand, 1e-6);
}

#[test]
fn a1_matches_a_hand_calculation_for_a_unit_jacobian_bound() {
    let c = ProofConstants { j_bar: Some(1.0), origin: "the test".into(), ..Default::default() };
    let b = fixed_time_bounds_with(&load("helix"), 1.0, &c).theorem2;
    let f1 = b.followers.iter().find(|c| c.follower == 1).unwrap();
    assert_eq!(f1.in_degree, 1.0);
    // Theorem 2, eq. 41, F1 (h = 1), J̄ = 1, K11 = K21 = 1.5, K12 = K22 = 10, κ = 0.1,
    // σmax(M) = 187.5, α1 = 0.9, β1 = 1.1:
    //   Ā1 = min{1.5 − 1·1 = 0.5, 1/0.1 − ½(1 + 1) = 9, (10 − 1)/187.5^0.9 = 9/111.09670 = 0.0810105}
    //      = 0.0810105;  A1 = 2^0.9 · Ā1 = 1.8660660 · 0.0810105 = 0.1511710
    close("Ā1", f1.a1_bar, 0.0810105, 1e-6);
    close("A1", f1.a1, 0.1511710, 1e-6);
    //   B̄1 = min{0.5, 9, 9/187.5^1.1 = 9/316.44730 = 0.02844075} = 0.02844075
    //   B1 = 18^−0.1 · B̄1 = 0.7489844 · 0.02844075 = 0.02130168
    close("B̄1", f1.b1_bar, 0.02844075, 1e-6);
    close("B1", f1.b1, 0.02130168, 1e-6);
    //   T_max = 1/(0.1511710 · 0.1) + 1/(0.02130168 · 0.1) = 66.1503 + 469.4465 = 535.5968 s
    close("T_max F1", f1.t_max_s.unwrap(), 535.5968, 1e-6);
    // F2 (h = 2): σmin(K11) − 2·1 = −0.5 < 0.
    let f2 = b.followers.iter().find(|c| c.follower == 2).unwrap();
    close("F2 first term", f2.a1_bar_terms[0], -0.5, 1e-12);
    assert!(f2.t_max_s.is_none());
}

#[test]
fn t_max_decreases_as_omega_tends_to_one() {
    let s = load("helix");
    let omegas = [0.1, 0.3, 0.5, 0.7, 0.9, 0.99, 1.0];
    let all: Vec<FixedTimeBounds> = omegas.iter().map(|w| fixed_time_bounds(&s, *w, None)).collect();
    for w in all.windows(2) {
        assert!(w[1].theorem1.t_max_omega_s.unwrap() < w[0].theorem1.t_max_omega_s.unwrap());
        let f1 = |b: &FixedTimeBounds| b.theorem2.followers[0].t_max_omega_s.unwrap();
        assert!(f1(&w[1]) < f1(&w[0]));
    }
    // T_max(ω) = T_max(1)/ω.
    let t1 = |i: usize| &all[i].theorem1;
    close("T(0.5)", t1(2).t_max_omega_s.unwrap(), 2.0 * t1(6).t_max_s.unwrap(), 1e-12);
    assert_eq!(t1(6).t_max_omega_s, t1(6).t_max_s);
    // …while the residual set grows as ω → 1.
    assert!(t1(5).residual_v0.unwrap() > t1(0).residual_v0.unwrap());
}

#[test]
fn inter_event_bound_is_positive_when_epsilon_is_given() {
    let s = load("helix");
    assert!(fixed_time_bounds(&s, 0.5, None).inter_event.t_star_s.is_none());
    // μ2/ε = 0.2/1000 = 2e-4 s.
    close("t*", fixed_time_bounds(&s, 0.5, Some(1000.0)).inter_event.t_star_s.unwrap(), 2e-4, 1e-12);
    // ε measured on the first 2 s of the paper's run.
    let record = run(&s, 200);
    let eps = record.followers.iter().map(|(_, f)| tau_bar_rate_bound(f, s.dt())).fold(0.0, f64::max);
    finite_positive("measured ε", eps);
    finite_positive("t* from the run", fixed_time_bounds(&s, 0.5, Some(eps)).inter_event.t_star_s.unwrap());
}

fn sample(step: u64, tau_bar: [f64; 6]) -> FollowerSample {
    FollowerSample {
        step,
        eta_tilde: [0.0; 6],
        nu_tilde: [0.0; 6],
        f_hat: [0.0; 6],
        gamma_hat: 0.0,
        chi_c: [0.0; 6],
        tau_bar,
        tau: [0.0; 6],
        thrust: [0.0; 8],
        event: false,
        seq: 0,
    }
}

#[test]
fn tau_bar_rate_bound_is_the_largest_sampled_rate() {
    let samples = [
        sample(0, [0.0; 6]),
        sample(1, [3.0, 4.0, 0.0, 0.0, 0.0, 0.0]), // ‖Δ‖ = 5 → 500 N/s at dt = 0.01
        sample(2, [3.0, 4.0, 1.0, 0.0, 0.0, 0.0]), // ‖Δ‖ = 1 → 100 N/s
        sample(5, [100.0; 6]),                     // not consecutive (a restart): skipped
        sample(6, [100.0, 100.0, 100.0, 100.0, 100.0, 106.0]), // 6 → 600 N/s
    ];
    close("ε", tau_bar_rate_bound(&samples, 0.01), 600.0, 1e-12);
    assert_eq!(tau_bar_rate_bound(&samples[..1], 0.01), 0.0);
}

#[test]
fn disturbance_and_jacobian_bounds_are_sensible() {
    let helix = fixed_time_bounds(&load("helix"), 0.5, None);
    let dubins = fixed_time_bounds(&load("dubins"), 0.5, None);
    let (gamma_h, gamma_d) = (helix.theorem1.gamma.value, dubins.theorem1.gamma.value);
    // ‖f(0)‖ = ‖[6, 3, 4, 2, 5, 7]‖ = √139 = 11.79 ≤ γ ≤ ‖[9, 6.5, 7, 3, 7, 7]‖ = √279.25 = 16.71
    // (each component bounded by the sum of its amplitudes).
    assert!(gamma_h >= 139f64.sqrt() && gamma_h <= 279.25f64.sqrt(), "γ = {gamma_h}");
    close("γ of scenario 2 = 2γ", gamma_d, 2.0 * gamma_h, 1e-9);
    assert_eq!(jacobian_norm(0.0, 0.0), 1.0);
    assert!(jacobian_norm(0.3, 0.3) > jacobian_norm(0.2, 0.2));
    // The a-priori J̄ covers the followers' initial attitudes: 0.2 rad (helix), 0.3 rad (Dubins).
    assert!(
        helix.theorem2.j_bar.value >= jacobian_norm(0.2, 0.2) && dubins.theorem2.j_bar.value >= jacobian_norm(0.3, 0.3)
    );
}

#[test]
fn constants_measured_on_a_run_make_omega1_computable() {
    let s = load("helix");
    let record = run(&s, 500);
    let c = proof_constants_from_record(&s, &record.states, &record.followers, 2.0);
    for (what, x) in [("J̄", c.j_bar), ("ς", c.varsigma), ("δ", c.delta), ("ε", c.epsilon)] {
        finite_positive(what, x.unwrap());
    }
    assert!(c.j_bar.unwrap() >= 1.0);
    let b = fixed_time_bounds_with(&s, 0.5, &c).theorem2;
    let o1 = b.omega1.unwrap();
    // Ω1 = 1.671 μ2 ϱ + μ1²/2 + δ²/2 + ς²/2 = 0.03342 + 200 + …
    close("Ω1 known part", b.omega1_known_part, 1.671 * 0.2 * 0.1 + 200.0, 1e-12);
    close("Ω1", o1, 200.03342 + 0.5 * c.delta.unwrap().powi(2) + 0.5 * c.varsigma.unwrap().powi(2), 1e-9);
    let f1 = &b.followers[0];
    if f1.conditions_hold {
        finite_positive("residual V1 of F1", f1.residual_v1.unwrap());
        finite_positive("residual ‖η̃‖ of F1", f1.residual_formation_error.unwrap());
    }
}

/// The numbers of both scenarios over full 150 s runs:
/// `cargo test --test numerics bounds:: -- --ignored --nocapture`.
#[test]
#[ignore]
fn print_bounds_of_full_runs() {
    for name in ["helix", "dubins"] {
        let s = load(name);
        let a_priori = fixed_time_bounds(&s, 0.5, None);
        println!("=== {name}, a priori ===\n{}", serde_json::to_string_pretty(&a_priori).unwrap());
        let record = run(&s, s.steps());
        let c = proof_constants_from_record(&s, &record.states, &record.followers, 20.0);
        let b = fixed_time_bounds_with(&s, 0.5, &c);
        println!("=== {name}, constants from the run ===\n{}", serde_json::to_string_pretty(&b).unwrap());
        let dt = s.dt();
        for (id, f) in &record.followers {
            let settled = f.iter().rposition(|x| formation_error(x) >= SETTLING_THRESHOLD).map(|i| (i + 1) as f64 * dt);
            let events: Vec<u64> = f.iter().filter(|x| x.event).map(|x| x.step).collect();
            let gaps: Vec<f64> = events.windows(2).map(|w| (w[1] - w[0]) as f64 * dt).collect();
            let late: Vec<FollowerSample> = f.iter().filter(|x| x.step as f64 * dt >= 20.0).copied().collect();
            println!(
                "F{id}: ε_i = {:.3} N/s (t ≥ 20 s: {:.3}), settling (‖η̃‖ < {SETTLING_THRESHOLD}) {settled:?} s, \
                 inter-event min {:.2} max {:.2} s",
                tau_bar_rate_bound(f, dt),
                tau_bar_rate_bound(&late, dt),
                gaps.iter().copied().fold(f64::INFINITY, f64::min),
                gaps.iter().copied().fold(0.0, f64::max),
            );
        }
    }
}
