//! The golden values of `tests/data/golden-helix.json`, computed
//! by an independent implementation of docs/model.md: a mismatch means a sign or an ordering differs
//! from the spec.

use std::collections::BTreeMap;

use muv::fleet::engine::Engine;
use muv::fleet::scenario::Scenario;
use muv::output::record::RunRecord;
use muv::paper::control::ControllerKind;

use crate::common::{scenario, source};

#[derive(serde::Deserialize)]
struct Golden {
    samples: Vec<u64>,
    eta: BTreeMap<String, Vec<f64>>,
    nu: BTreeMap<String, Vec<f64>>,
    chi_c: BTreeMap<String, Vec<f64>>,
    fhat: BTreeMap<String, Vec<f64>>,
    gamma_hat: BTreeMap<String, f64>,
    tau_bar: BTreeMap<String, Vec<f64>>,
    events_up_to_sample_99: BTreeMap<String, u64>,
}

fn tolerance(sample: u64) -> f64 {
    if sample <= 1 { 1e-9 } else { 1e-6 }
}

fn check(what: &str, key: &str, sample: u64, mine: &[f64], golden: &[f64]) {
    assert_eq!(mine.len(), golden.len(), "{what} {key}: length");
    for (i, (m, g)) in mine.iter().zip(golden).enumerate() {
        let tol = tolerance(sample) * (1.0 + g.abs());
        assert!((m - g).abs() <= tol, "{what} {key}[{i}]: mine {m}, golden {g}, |diff| {} > {tol}", (m - g).abs());
    }
}

#[test]
fn helix_reproduces_the_golden_values() {
    let golden: Golden =
        serde_json::from_str(&std::fs::read_to_string(source("tests/data/golden-helix.json")).unwrap()).unwrap();
    let scenario = Scenario::load(&scenario("helix"), &[]).unwrap();
    let mut engine = Engine::new(&scenario, ControllerKind::AfxdoEt);
    let mut record = RunRecord::new(&scenario.follower_ids(), 101);
    for k in 0..=100 {
        engine.step(k, &mut record).unwrap();
    }
    let mut compared = 0;
    for &k in &golden.samples {
        for (index, (id, samples)) in record.followers.iter().enumerate() {
            let key = format!("{id}@{k}");
            let state = record.states.iter().find(|s| s.step == k && s.id == *id).unwrap();
            let s = &samples[k as usize];
            assert_eq!(s.step, k, "follower index {index}");
            check("eta", &key, k, &state.eta, &golden.eta[&key]);
            check("nu", &key, k, &state.nu, &golden.nu[&key]);
            check("chi_c", &key, k, &s.chi_c, &golden.chi_c[&key]);
            check("fhat", &key, k, &s.f_hat, &golden.fhat[&key]);
            check("gamma_hat", &key, k, &[s.gamma_hat], &[golden.gamma_hat[&key]]);
            check("tau_bar", &key, k, &s.tau_bar, &golden.tau_bar[&key]);
            compared += 1;
        }
    }
    assert_eq!(compared, 12);
    for (id, samples) in &record.followers {
        let events = samples.iter().take(100).filter(|s| s.event).count() as u64;
        assert_eq!(events, golden.events_up_to_sample_99[&id.to_string()], "events of follower {id} up to sample 99");
    }
}
